"""2D flow fields on triangle meshes, and how subunits sample them (thesis section 6.3.2).

A :class:`FlowField` is a velocity field on a 2D triangle mesh in its own (finite-element) units:
node coordinates, triangles (3-node linear or 6-node quadratic, VTK node order: three corners,
then the mid-edge nodes of edges 0-1, 1-2, 2-0) and the velocity at every node. It also carries
the strain rate by which strain is measured in it (``reference_rate``; for example
inner-wall speed / inner radius for the Couette cell) and, for channels, the x-period over which
the field repeats.

:class:`MeshSampler` evaluates a field exactly as its elements define it (point location, then the
element's own shape functions; quadratic elements with curved edges are inverted by Newton's
method), with the velocity gradient. It is the ground truth against which the tabulated field
used by the engines (:mod:`openmm_fibre.flows.fieldflow`) is measured.
"""

from __future__ import annotations

from dataclasses import dataclass, field as dc_field

import numpy as np

from openmm_fibre.errors import FieldError

__all__ = ["FlowField", "FieldError", "MeshSampler"]


@dataclass(frozen=True, eq=False)
class FlowField:
    """A 2D velocity field on a triangle mesh, in finite-element units.

    Parameters
    ----------
    points : (N, 2) float
        Node coordinates.
    cells : (M, 3) or (M, 6) int
        Triangles; 6-node triangles list three corners, then the mid-edge nodes of edges
        (0, 1), (1, 2), (2, 0) (VTK ``triangle6`` order).
    velocity : (N, 2) float
        Velocity at every node.
    name : str
        A label ("couette", "diverging", the file name, ...).
    reference_rate : float
        The strain rate (1 / FE time) by which strain is counted in this field.
    reference : str
        What ``reference_rate`` is, in words.
    periodic_x : (x0, x1) or None
        The field repeats with period x1 - x0 along x (a channel with re-entry).
    metadata : dict
        Geometry parameters and anything else worth keeping (stored in field files).
    """

    points: np.ndarray
    cells: np.ndarray
    velocity: np.ndarray
    name: str = "field"
    reference_rate: float = 1.0
    reference: str = "unit strain rate"
    periodic_x: tuple | None = None
    metadata: dict = dc_field(default_factory=dict)

    def __post_init__(self):
        p = np.asarray(self.points, dtype=float)
        if p.ndim != 2 or p.shape[1] not in (2, 3) or len(p) < 3:
            raise FieldError(f"points must be an (N, 2) array of at least 3 nodes, got shape {p.shape}")
        if p.shape[1] == 3:
            if np.any(p[:, 2] != 0):
                raise FieldError("points have non-zero z: a field must be planar (2D, extruded along z)")
            p = p[:, :2]
        if not np.all(np.isfinite(p)):
            raise FieldError("points have non-finite coordinates")
        c = np.asarray(self.cells)
        if c.ndim != 2 or c.shape[1] not in (3, 6) or len(c) == 0:
            raise FieldError(f"cells must be 3-node or 6-node triangles, got an array of shape {c.shape}")
        if not np.issubdtype(c.dtype, np.integer):
            raise FieldError("cells must hold integer node indices")
        c = c.astype(np.int64)
        if c.min() < 0 or c.max() >= len(p):
            raise FieldError(f"cells refer to nodes outside 0..{len(p) - 1}")
        v = np.asarray(self.velocity, dtype=float)
        if v.ndim == 2 and v.shape[1] == 3 and len(v) == len(p):
            if np.any(np.abs(v[:, 2]) > 1e-12 * max(1.0, np.abs(v).max())):
                raise FieldError("velocity has a non-zero z component: a field must be planar")
            v = v[:, :2]
        if v.shape != (len(p), 2):
            raise FieldError(f"velocity must be one 2-vector per node, shape ({len(p)}, 2); got {v.shape}")
        if not np.all(np.isfinite(v)):
            n = int(np.sum(~np.all(np.isfinite(v), axis=1)))
            raise FieldError(f"velocity is not finite at {n} node(s)")
        corners = p[c[:, :3]]
        area2 = ((corners[:, 1, 0] - corners[:, 0, 0]) * (corners[:, 2, 1] - corners[:, 0, 1])
                 - (corners[:, 2, 0] - corners[:, 0, 0]) * (corners[:, 1, 1] - corners[:, 0, 1]))
        if np.any(area2 == 0):
            raise FieldError(f"{int(np.sum(area2 == 0))} triangle(s) have zero area")
        if np.any(area2 < 0):
            # Orient every triangle counter-clockwise (swap corners 1, 2 and the matching mid-edge nodes).
            c = c.copy()
            neg = area2 < 0
            c[neg, 1], c[neg, 2] = c[neg, 2].copy(), c[neg, 1].copy()
            if c.shape[1] == 6:
                c[neg, 3], c[neg, 5] = c[neg, 5].copy(), c[neg, 3].copy()
        if not (np.isfinite(self.reference_rate) and self.reference_rate > 0):
            raise FieldError(f"reference_rate must be > 0, got {self.reference_rate}")
        if self.periodic_x is not None:
            x0, x1 = map(float, self.periodic_x)
            if not x1 > x0:
                raise FieldError(f"periodic_x must be (x0, x1) with x1 > x0, got {self.periodic_x}")
            object.__setattr__(self, "periodic_x", (x0, x1))
        for a in (p, c, v):
            a.setflags(write=False)
        object.__setattr__(self, "points", p)
        object.__setattr__(self, "cells", c)
        object.__setattr__(self, "velocity", v)
        object.__setattr__(self, "reference_rate", float(self.reference_rate))

    @property
    def order(self) -> int:
        """1 for linear (3-node) triangles, 2 for quadratic (6-node)."""
        return 1 if self.cells.shape[1] == 3 else 2

    @property
    def bounds(self) -> tuple:
        """((xmin, ymin), (xmax, ymax)) of the nodes."""
        return tuple(self.points.min(axis=0)), tuple(self.points.max(axis=0))

    def with_velocity(self, velocity, **changes) -> "FlowField":
        kw = dict(points=self.points, cells=self.cells, velocity=velocity, name=self.name,
                  reference_rate=self.reference_rate, reference=self.reference, periodic_x=self.periodic_x,
                  metadata=dict(self.metadata))
        kw.update(changes)
        return FlowField(**kw)


def _shape(l1, l2, order):
    """Shape functions and their derivatives in (l1, l2) (l0 = 1 - l1 - l2), for M points."""
    l0 = 1.0 - l1 - l2
    if order == 1:
        N = np.stack([l0, l1, l2], axis=1)
        d1 = np.broadcast_to(np.array([-1.0, 1.0, 0.0]), N.shape)
        d2 = np.broadcast_to(np.array([-1.0, 0.0, 1.0]), N.shape)
        return N, d1, d2
    N = np.stack([l0 * (2 * l0 - 1), l1 * (2 * l1 - 1), l2 * (2 * l2 - 1), 4 * l0 * l1, 4 * l1 * l2, 4 * l2 * l0], axis=1)
    z = np.zeros_like(l1)
    d1 = np.stack([-(4 * l0 - 1), 4 * l1 - 1, z, 4 * (l0 - l1), 4 * l2, -4 * l2], axis=1)
    d2 = np.stack([-(4 * l0 - 1), z, 4 * l2 - 1, -4 * l1, 4 * l1, 4 * (l0 - l2)], axis=1)
    return N, d1, d2


class MeshSampler:
    """Evaluate a :class:`FlowField` at arbitrary points with its own element interpolation.

    Points are located in the straight-sided triangulation of the corner nodes (matplotlib's
    trapezoid-map finder); in a 6-node element whose edges are curved, the local coordinates are
    then refined by Newton's method on the isoparametric map. A point outside every triangle
    is "outside the mesh": :meth:`velocity` gives NaN there, never zero.
    """

    def __init__(self, field: FlowField):
        from matplotlib.tri import Triangulation

        self.field = field
        corners = field.cells[:, :3]
        used = np.unique(corners)
        # The triangulation needs only corner nodes; keep a compact numbering.
        remap = -np.ones(len(field.points), dtype=np.int64)
        remap[used] = np.arange(len(used))
        self._corner_ids = used
        pts = field.points[used]
        self._tri = Triangulation(pts[:, 0], pts[:, 1], remap[corners])
        self._finder = self._tri.get_trifinder()
        P = field.points[field.cells]  # (M, k, 2)
        self._P = P
        if field.order == 2:
            mid = 0.5 * (P[:, [0, 1, 2]] + P[:, [1, 2, 0]])
            scale = np.linalg.norm(P[:, 1] - P[:, 0], axis=1)[:, None]
            self._curved = np.any(np.linalg.norm(P[:, 3:] - mid, axis=2) > 1e-12 * scale, axis=1)
        else:
            self._curved = np.zeros(len(field.cells), dtype=bool)

    def _wrap(self, xy):
        if self.field.periodic_x is None:
            return xy
        x0, x1 = self.field.periodic_x
        out = xy.copy()
        out[:, 0] = x0 + np.mod(xy[:, 0] - x0, x1 - x0)
        return out

    def locate(self, points):
        """Element index (-1 outside) and local coordinates (l1, l2) of each point (M, 2)."""
        xy = self._wrap(np.asarray(points, float).reshape(-1, 2))
        e = np.asarray(self._finder(xy[:, 0], xy[:, 1]), dtype=np.int64)
        l1 = np.full(len(xy), np.nan)
        l2 = np.full(len(xy), np.nan)
        ok = e >= 0
        if np.any(ok):
            P = self._P[e[ok]]
            a, b, c = P[:, 0], P[:, 1], P[:, 2]
            J = np.stack([b - a, c - a], axis=2)  # columns d x / d l1, d x / d l2
            r = xy[ok] - a
            sol = np.linalg.solve(J, r[:, :, None])[:, :, 0]
            s1, s2 = sol[:, 0], sol[:, 1]
            curved = self._curved[e[ok]]
            if np.any(curved):
                Pc = P[curved]
                t1, t2 = s1[curved], s2[curved]
                target = xy[ok][curved]
                for _ in range(8):
                    N, d1, d2 = _shape(t1, t2, 2)
                    X = np.einsum("mk,mkd->md", N, Pc)
                    Jc = np.stack([np.einsum("mk,mkd->md", d1, Pc), np.einsum("mk,mkd->md", d2, Pc)], axis=2)
                    delta = np.linalg.solve(Jc, (target - X)[:, :, None])[:, :, 0]
                    t1, t2 = t1 + delta[:, 0], t2 + delta[:, 1]
                    if np.abs(delta).max() < 1e-14:
                        break
                s1 = s1.copy()
                s2 = s2.copy()
                s1[curved], s2[curved] = t1, t2
            l1[ok], l2[ok] = s1, s2
        return e, l1, l2

    def contains(self, points) -> np.ndarray:
        """True where a point lies inside the mesh (x wrapped for periodic fields)."""
        return self.locate(points)[0] >= 0

    def velocity(self, points) -> np.ndarray:
        """Velocity (M, 2) at points (M, 2); NaN outside the mesh."""
        return self.evaluate(points)[0]

    def evaluate(self, points):
        """(velocity (M, 2), gradient (M, 2, 2) with [i, j] = dv_i/dx_j), NaN outside the mesh."""
        pts = np.asarray(points, float).reshape(-1, 2)
        e, l1, l2 = self.locate(pts)
        vel = np.full((len(pts), 2), np.nan)
        grad = np.full((len(pts), 2, 2), np.nan)
        ok = e >= 0
        if np.any(ok):
            cells = self.field.cells[e[ok]]
            N, d1, d2 = _shape(l1[ok], l2[ok], self.field.order)
            V = self.field.velocity[cells]  # (m, k, 2)
            P = self._P[e[ok]]
            vel[ok] = np.einsum("mk,mkd->md", N, V)
            # dx/dl (m, 2, 2): columns are derivatives along l1, l2.
            Jx = np.stack([np.einsum("mk,mkd->md", d1, P), np.einsum("mk,mkd->md", d2, P)], axis=2)
            Jv = np.stack([np.einsum("mk,mkd->md", d1, V), np.einsum("mk,mkd->md", d2, V)], axis=2)
            grad[ok] = Jv @ np.linalg.inv(Jx)
        return vel, grad
