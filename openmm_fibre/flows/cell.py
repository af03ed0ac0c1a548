"""Periodic cells, sheared by Lees-Edwards boundary conditions (thesis section 3.3.5).

A cell of edges (L_x, L_y, L_z) is repeated in space. Under simple shear (flow along x, gradient
along y, signed shear displacement gamma = integral of rate dt) the layer of images above the cell
moves with the flow: its lattice vectors are

    a = (L_x, 0, 0),   b = (delta, L_y, 0),   c = (0, 0, L_z),   delta = gamma L_y  (mod L_x),

with delta kept in OpenMM's reduced form -L_x/2 <= delta < L_x/2 (subtracting a from b leaves the
lattice unchanged). A subunit leaving through the top re-enters through the bottom shifted by
-delta along x and, because the flow velocity is rate * y there, with the velocity jump -rate L_y
of the boundary: its velocity relative to the local flow is continuous. Pair interactions use the
nearest image in this lattice. Positions are never wrapped in what a run stores: each particle
stays whole and its trajectory continuous.

The box is moved every step, in step with the flow (``OpenMMEngine``). OpenMM's neighbour lists
are rebuilt from particle displacements, so a tilt change alone would leave them stale.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from openmm_fibre.errors import CellError

__all__ = ["PeriodicCell", "CellError", "bond_tree"]

# Interactions must reach less than this fraction of the smallest edge: with |delta| <= L_x / 2
# the narrowest width of a cubic cell is L / sqrt(1.25) = 0.894 L, and the nearest image is
# unique within half of it.
MAX_REACH_FRACTION = 0.4


@dataclass(frozen=True)
class PeriodicCell:
    """A rectangular periodic cell, sheared along x with gradient along y (Lees-Edwards).

    Parameters
    ----------
    size : (3,) floats
        Edges L_x, L_y, L_z in subunit radii.
    """

    size: tuple

    def __post_init__(self):
        size = np.asarray(self.size, float).reshape(-1)
        if size.shape != (3,) or not np.all(np.isfinite(size)) or np.any(size <= 0):
            raise CellError(f"cell size must be three positive edges [Lx, Ly, Lz], got {self.size!r}")
        object.__setattr__(self, "size", tuple(float(s) for s in size))

    @property
    def edges(self) -> np.ndarray:
        return np.array(self.size)

    @property
    def volume(self) -> float:
        return float(np.prod(self.size))

    def tilt(self, shear: float) -> float:
        """The reduced x offset delta of the upper image layer after signed shear ``shear``."""
        lx, ly, _ = self.size
        return float((shear * ly + 0.5 * lx) % lx - 0.5 * lx)

    def box_vectors(self, shear: float) -> np.ndarray:
        """Rows a, b, c of the lattice after signed shear ``shear``."""
        lx, ly, lz = self.size
        return np.array([[lx, 0.0, 0.0], [self.tilt(shear), ly, 0.0], [0.0, 0.0, lz]])

    def stretched(self, rates, strain: float) -> "PeriodicCell":
        """This cell carried by a diagonal (extensional) flow: edges L_i exp(rates_i strain), rates
        the diagonal of the unit velocity gradient (the lattice deforms affinely with the fluid, so a
        lattice vector's image moves at K times it; a traceless gradient keeps the volume)."""
        return PeriodicCell(tuple(np.asarray(self.size) * np.exp(np.asarray(rates, float) * float(strain))))

    def stretch_limit(self, rates, reach: float) -> float:
        """The strain at which :meth:`stretched` (positive strain) narrows an edge to
        reach / MAX_REACH_FRACTION, the least an interaction of that reach needs (inf where no edge
        shrinks or nothing reaches)."""
        k = np.asarray(rates, float)
        size = np.asarray(self.size, float)
        shrink = k < 0
        if reach <= 0 or not np.any(shrink):
            return np.inf
        return float(np.min(np.log(MAX_REACH_FRACTION * size[shrink] / reach) / -k[shrink]))

    def minimum_image(self, d, shear: float) -> np.ndarray:
        """Displacements d (..., 3) replaced by their nearest lattice image (exact for
        |d| below half the narrowest width)."""
        a, b, c = self.box_vectors(shear)
        d = np.array(d, float)
        d = d - np.round(d[..., 2] / c[2])[..., None] * c
        d = d - np.round(d[..., 1] / b[1])[..., None] * b
        d = d - np.round(d[..., 0] / a[0])[..., None] * a
        return d

    def check_reach(self, reach: float, what: str):
        """Refuse an interaction reaching too far for a unique nearest image."""
        limit = MAX_REACH_FRACTION * min(self.size)
        if reach > limit:
            raise CellError(f"{what} reaches {reach:.4g} (centre distance), more than {MAX_REACH_FRACTION} of the "
                            f"smallest cell edge ({min(self.size):.4g}); use a larger cell or a shorter cutoff")

    def pairs_within(self, x, reach: float, shear: float):
        """All pairs (i < j) whose nearest-image distance is at most ``reach``: (i, j, d) with
        d = x_i - x_j' (j' the nearest image of j)."""
        from scipy.spatial import cKDTree

        x = np.asarray(x, float)
        lx, ly, lz = self.size
        t = self.tilt(shear) / ly
        # In sheared coordinates (x - t y, y, z) the lattice is rectangular; distances there are
        # at most sqrt(1 + |t| + t^2) times the true ones.
        s = np.column_stack([x[:, 0] - t * x[:, 1], x[:, 1], x[:, 2]])
        s = np.mod(s, self.edges)
        s = np.minimum(s, np.nextafter(self.edges, 0))       # mod can return the edge itself
        tree = cKDTree(s, boxsize=self.edges)
        pairs = tree.query_pairs(reach * np.sqrt(1 + abs(t) + t * t) * (1 + 1e-12), output_type="ndarray")
        if not len(pairs):
            return np.zeros(0, int), np.zeros(0, int), np.zeros((0, 3))
        i, j = pairs[:, 0], pairs[:, 1]
        d = self.minimum_image(x[i] - x[j], shear)
        keep = np.einsum("ij,ij->i", d, d) <= reach * reach
        return i[keep], j[keep], d[keep]

    def whole(self, x, tree, shear: float) -> np.ndarray:
        """Positions with every particle made whole: walking its bond tree (:func:`bond_tree`)
        from its first subunit, each subunit is moved to the image nearest its parent, so
        particles longer than half the cell stay whole too."""
        x = np.array(x, float)
        for children, parents in tree:
            x[children] = x[parents] + self.minimum_image(x[children] - x[parents], shear)
        return x


def bond_tree(layout) -> list:
    """Breadth-first levels [(children, parents), ...] of a spanning tree of every particle's
    bonds, rooted at its first subunit; subunits without a bonded path hang from the root."""
    import scipy.sparse as sp
    from scipy.sparse.csgraph import breadth_first_order

    n = len(layout.positions)
    bonds = np.asarray(layout.bonds).reshape(-1, 2)
    graph = sp.coo_matrix((np.ones(len(bonds)), (bonds[:, 0], bonds[:, 1])), shape=(n, n)).tocsr()
    parent = np.full(n, -1)
    depth = np.zeros(n, int)
    offsets = layout.offsets
    for start, stop in zip(offsets[:-1], offsets[1:]):
        order, pred = breadth_first_order(graph, int(start), directed=False, return_predecessors=True)
        for i in order[1:]:
            parent[i] = pred[i]
            depth[i] = depth[pred[i]] + 1
        rest = np.setdiff1d(np.arange(start, stop), order)
        parent[rest] = start
        depth[rest] = 1
    levels = []
    for d in range(1, depth.max() + 1 if n else 1):
        children = np.flatnonzero(depth == d)
        if len(children):
            levels.append((children, parent[children]))
    return levels
