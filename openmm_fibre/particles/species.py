"""What a particle is: an immutable spaceframe of subunit spheres joined by elastic bonds.

A :class:`Species` holds the geometry (subunit centres), the bonds with their per-bond moduli
(thesis eq. 5.1, 5.9) and optional bending terms. It is plain data: transformations return
copies, and turning it into an OpenMM System is a separate step (:mod:`openmm_fibre.engines.openmm.system`).

All quantities are non-dimensional (thesis section 5.2.2): lengths in subunit radii a, moduli
E_sim = E / (shear rate * viscosity).
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field

import numpy as np

from openmm_fibre.errors import ParameterError

__all__ = ["Species", "rotation_between", "combine"]

ORIENTATION_KINDS = ("axis", "normal", "end_to_end", "none")

#: Largest number of subunits one particle may have: beyond it the stability check and the
#: engines do not finish in reasonable time or memory (engines/stability.py measures it).
MAX_SUBUNITS = 100_000


def _frozen(a, dtype, shape_tail, name):
    arr = np.array(a, dtype=dtype, copy=True)
    if arr.size == 0:
        arr = arr.reshape((0,) + shape_tail)
    if arr.shape[1:] != shape_tail:
        raise ParameterError(f"{name} must have shape (n, {', '.join(map(str, shape_tail))}), got {arr.shape}")
    arr.setflags(write=False)
    return arr


def _vector(a, n, name, dtype=float):
    arr = np.array(a, dtype=dtype, copy=True).reshape(-1)
    if arr.shape != (n,):
        raise ParameterError(f"{name} must have {n} entries, got {arr.shape[0]}")
    arr.setflags(write=False)
    return arr


def rotation_between(a, b) -> np.ndarray:
    """The smallest rotation matrix turning direction ``a`` onto direction ``b``."""
    a = np.asarray(a, float) / np.linalg.norm(a)
    b = np.asarray(b, float) / np.linalg.norm(b)
    v = np.cross(a, b)
    c = float(np.dot(a, b))
    s = np.linalg.norm(v)
    if s < 1e-12:
        if c > 0:
            return np.eye(3)
        # Half turn about any axis perpendicular to a.
        trial = np.eye(3)[np.argmin(np.abs(a))]
        axis = np.cross(a, trial)
        axis /= np.linalg.norm(axis)
        return 2.0 * np.outer(axis, axis) - np.eye(3)
    vx = np.array([[0, -v[2], v[1]], [v[2], 0, -v[0]], [-v[1], v[0], 0]])
    return np.eye(3) + vx + vx @ vx * ((1 - c) / s**2)


@dataclass(frozen=True, eq=False)
class Species:
    """A particle species: subunit centres, bonds and bending terms.

    A particle is one connected body: with two or more subunits, every subunit is joined to
    every other through a path of bonds (a body in two pieces is two particles). One subunit
    alone is a sphere.

    Parameters
    ----------
    name : str
        Builder or file name, for reports.
    positions : (n, 3) array
        Subunit centres, in subunit radii; 1 <= n <= :data:`MAX_SUBUNITS`.
    bonds : (nb, 2) int array
        Bonded subunit pairs (0-based). A pair may repeat: each copy is a bond of its own, as the
        thesis allows to double a bond's rigidity locally (section 5.2.1).
    E, G : (nb,) arrays
        Per-bond extensional and shear moduli E_sim, G_sim (thesis eq. 5.1). The extension
        stiffness is k_e = (pi a / 2) E (eq. 5.9a). Every listed bond must have E > 0: a bond
        of zero stiffness holds nothing, yet would be reported as a bond (its strain unbounded),
        so it is refused; leave such a pair out of ``bonds``. G is carried for files and future torsion;
        torsion is omitted as in the thesis (eq. 5.10c unused).
    rest_lengths : (nb,) array, optional
        Bond rest lengths d_ij; default the distances in ``positions``.
    angles : (na, 3) int array, optional
        Bending triplets (i, j, k) with the vertex j: the bending of bond j-k relative to
        bond j-i, stiffness k_b = (pi a^3 / 8) E_b (eq. 5.9b).
    bending_E : (na,) array, optional
        Bending modulus E_b of each triplet.
    rest_angles : (na,) array, optional
        Rest angle at the vertex (radians, pi for a straight chain); default from ``positions``.
    radius : float
        Subunit radius a (1 by default: the unit of length).
    mass : float
        Subunit mass m (used by the inertial integrator).
    orientation_kind : {"axis", "normal", "end_to_end", "none"}
        How the particle's orientation vector is measured: the principal (long) axis of the
        gyration tensor (rods), its normal (shortest axis: plates), or the unit vector from
        the first to the second reference subunit (chains). "none": a sphere (one subunit) has
        no orientation; it is set for every one-subunit particle, whatever is asked, and only
        for those.
    orientation_ref : tuple of int
        Subunits that fix the sign of the orientation vector: (a, b) for "axis" and
        "end_to_end" (the vector points from a towards b); (a, b, c) for "normal" (the vector
        points along (b - a) x (c - a)).
    aspect_ratio : float or None
        The thesis's geometric aspect ratio (equal-area diameter for rods, thickness over
        width for plates), for reports and theory curves.
    """

    name: str
    positions: np.ndarray
    bonds: np.ndarray
    E: np.ndarray
    G: np.ndarray
    rest_lengths: np.ndarray | None = None
    angles: np.ndarray | None = None
    bending_E: np.ndarray | None = None
    rest_angles: np.ndarray | None = None
    radius: float = 1.0
    mass: float = 1.0
    orientation_kind: str = "axis"
    orientation_ref: tuple = (0, -1)
    aspect_ratio: float | None = None
    metadata: dict = field(default_factory=dict)

    def __post_init__(self):
        set_ = lambda k, v: object.__setattr__(self, k, v)  # noqa: E731 (frozen dataclass)
        pos = _frozen(self.positions, float, (3,), "positions")
        n = len(pos)
        if n == 0:
            raise ParameterError("a species needs at least one subunit")
        if n > MAX_SUBUNITS:
            raise ParameterError(f"a particle of {n} subunits is more than the {MAX_SUBUNITS} allowed (the stability "
                                 "check and the engines would not finish in reasonable time or memory)")
        if not np.all(np.isfinite(pos)):
            raise ParameterError("subunit positions must be finite")
        set_("positions", pos)
        bonds = _frozen(self.bonds, np.int64, (2,), "bonds")
        if len(bonds):
            if bonds.min() < 0 or bonds.max() >= n:
                raise ParameterError(f"a bond names a subunit outside 0..{n - 1}")
            if np.any(bonds[:, 0] == bonds[:, 1]):
                raise ParameterError("a bond joins a subunit to itself")
            bonds = np.sort(bonds, axis=1)
            bonds.setflags(write=False)
        set_("bonds", bonds)
        nb = len(bonds)
        set_("E", _vector(np.broadcast_to(self.E, (nb,)) if np.ndim(self.E) == 0 else self.E, nb, "E"))
        set_("G", _vector(np.broadcast_to(self.G, (nb,)) if np.ndim(self.G) == 0 else self.G, nb, "G"))
        if np.any(self.E < 0) or np.any(self.G < 0):
            raise ParameterError("bond moduli E and G must be >= 0")
        if nb and not np.all(self.E > 0):
            k = int(np.flatnonzero(~(self.E > 0))[0])
            raise ParameterError(f"bond {k} (subunits {bonds[k, 0]}-{bonds[k, 1]}) has E = {self.E[k]:g}: every bond "
                                 "needs E > 0 (a bond of zero stiffness holds nothing; leave the pair unbonded)")
        pieces = _pieces(n, bonds)
        if pieces > 1:
            raise ParameterError(f"the {n} subunits form {pieces} separate pieces, not one connected body "
                                 f"({'no bonds' if nb == 0 else f'{nb} bonds'}): a particle must be one body joined "
                                 "by bonds (make each piece a particle of its own)")
        if self.rest_lengths is None:
            d = np.linalg.norm(pos[bonds[:, 1]] - pos[bonds[:, 0]], axis=1) if nb else np.zeros(0)
            set_("rest_lengths", _vector(d, nb, "rest_lengths"))
        else:
            set_("rest_lengths", _vector(self.rest_lengths, nb, "rest_lengths"))
        angles = _frozen(np.zeros((0, 3)) if self.angles is None else self.angles, np.int64, (3,), "angles")
        if len(angles) and (angles.min() < 0 or angles.max() >= n):
            raise ParameterError(f"a bending triplet names a subunit outside 0..{n - 1}")
        set_("angles", angles)
        na = len(angles)
        bE = np.zeros(na) if self.bending_E is None else self.bending_E
        set_("bending_E", _vector(np.broadcast_to(bE, (na,)) if np.ndim(bE) == 0 else bE, na, "bending_E"))
        if np.any(self.bending_E < 0):
            raise ParameterError("bending moduli must be >= 0")
        if self.rest_angles is None:
            set_("rest_angles", _vector(_angles_of(pos, angles), na, "rest_angles"))
        else:
            set_("rest_angles", _vector(self.rest_angles, na, "rest_angles"))
        if not (self.radius > 0):
            raise ParameterError(f"subunit radius must be > 0, got {self.radius}")
        if not (self.mass > 0):
            raise ParameterError(f"subunit mass must be > 0, got {self.mass}")
        if self.orientation_kind not in ORIENTATION_KINDS:
            raise ParameterError(f"orientation_kind must be one of {ORIENTATION_KINDS}")
        if n == 1:
            # A sphere has no orientation, whatever was asked (a primitive file's default "axis").
            set_("orientation_kind", "none")
        elif self.orientation_kind == "none":
            raise ParameterError(f"orientation_kind 'none' is for one-subunit particles (spheres), not {n} subunits")
        ref = tuple(int(i) % n for i in self.orientation_ref) if n > 1 else ()
        need = {"normal": 3, "none": 0}.get(self.orientation_kind, 2)
        if len(ref) != need:
            raise ParameterError(f"orientation_ref for {self.orientation_kind!r} needs {need} subunits")
        set_("orientation_ref", ref)
        set_("metadata", dict(self.metadata))

    # ------------------------------------------------------------------ properties
    @property
    def n_subunits(self) -> int:
        return len(self.positions)

    @property
    def centroid(self) -> np.ndarray:
        return self.positions.mean(axis=0)

    @property
    def gyration_tensor(self) -> np.ndarray:
        """Second moment S = sum_i r_i r_i^T / n about the centroid."""
        r = self.positions - self.centroid
        return r.T @ r / len(r)

    @property
    def has_orientation(self) -> bool:
        """False for a sphere (one subunit), whose orientation is undefined (NaN)."""
        return self.orientation_kind != "none"

    @property
    def effective_aspect_ratio(self) -> float:
        """Aspect ratio of the ellipsoid whose Jeffery orbit a rigid, free-draining copy follows.

        For a rigid cluster of Stokes-drag subunits without hydrodynamic interaction, the
        torque balance gives the rotation rate Omega = J^-1 sum_i r_i x (K r_i) with
        J = sum_i (|r_i|^2 I - r_i r_i^T). For a body whose gyration tensor is transversely
        isotropic (S_par along the symmetry axis, S_perp across) this is exactly Jeffery's
        equation (2.2) with lambda = (S_par - S_perp) / (S_par + S_perp), i.e. an ellipsoid of
        aspect ratio sqrt(S_par / S_perp). The symmetry axis is the one measured by
        ``orientation_kind`` (long axis, or the normal of a plate). A sphere: NaN (it has no
        orientation, hence no orbit; reports and plots skip it).
        """
        if not self.has_orientation:
            return float("nan")
        w = np.linalg.eigvalsh(self.gyration_tensor)
        if self.orientation_kind == "normal":
            s_par, s_perp = w[0], 0.5 * (w[1] + w[2])
        else:
            s_par, s_perp = w[2], 0.5 * (w[0] + w[1])
        if s_perp <= 0:
            return float("inf")
        return float(np.sqrt(s_par / s_perp))

    def orientation(self, positions=None) -> np.ndarray:
        """The orientation unit vector of this species for the given (n, 3) subunit positions
        (NaN for a sphere)."""
        from openmm_fibre.analysis.orientation import orientation_vector

        x = self.positions if positions is None else positions
        return orientation_vector(x, self.orientation_kind, self.orientation_ref)

    # ------------------------------------------------------------------ copies
    def replace(self, **changes) -> "Species":
        """A copy with fields changed; new bonds or angles get rest values from the geometry
        unless given."""
        if "bonds" in changes and "rest_lengths" not in changes:
            changes["rest_lengths"] = None
        if "angles" in changes and "rest_angles" not in changes:
            changes["rest_angles"] = None
        return dataclasses.replace(self, **changes)

    def translated(self, shift) -> "Species":
        return self.replace(positions=self.positions + np.asarray(shift, float))

    def centred_at(self, point) -> "Species":
        """A copy whose centroid is at ``point``."""
        return self.translated(np.asarray(point, float) - self.centroid)

    def rotated(self, matrix, about=None) -> "Species":
        """A copy rotated by ``matrix`` about ``about`` (default: the centroid)."""
        R = np.asarray(matrix, float)
        if R.shape != (3, 3) or not np.allclose(R @ R.T, np.eye(3), atol=1e-9) or np.linalg.det(R) < 0:
            raise ParameterError("rotation must be a proper 3x3 rotation matrix")
        c = self.centroid if about is None else np.asarray(about, float)
        return self.replace(positions=(self.positions - c) @ R.T + c)

    def oriented(self, direction) -> "Species":
        """A copy turned (about its centroid, by the smallest rotation) so that its orientation
        vector points along ``direction``. A sphere is returned as it is: turning it changes
        nothing."""
        d = np.asarray(direction, float).reshape(-1)
        if d.shape != (3,) or not np.all(np.isfinite(d)) or np.linalg.norm(d) == 0:
            raise ParameterError(f"orientation must be a non-zero 3-vector, got {direction!r}")
        if not self.has_orientation:
            return self
        return self.rotated(rotation_between(self.orientation(), d))

    def with_moduli(self, E=None, G=None, bending_E=None) -> "Species":
        """A copy with every bond's E and/or G (and bending modulus) set to a value."""
        ch = {}
        if E is not None:
            ch["E"] = np.full(len(self.bonds), float(E))
        if G is not None:
            ch["G"] = np.full(len(self.bonds), float(G))
        if bending_E is not None:
            ch["bending_E"] = np.full(len(self.angles), float(bending_E))
        return self.replace(**ch)

    def with_straight_joints(self, bending_E=None, tol=1e-6) -> "Species":
        """A copy with a bending joint wherever two bonds of a subunit continue in a straight line.

        The thesis applies bending (eqs. 5.10b-5.12, 5.15) to every bond; here every straight
        line of bonds through a subunit (a lattice row, a rod's edge) becomes a chain with the
        conservative bending joint of :mod:`openmm_fibre.engines.openmm.forces`, stiffness k_b = (pi a^3 / 8) E
        per joint (``bending_E`` default: the mean E of the two bonds). Joints already present
        are kept, not duplicated.
        """
        have = {(int(a), int(b), int(c)) for a, b, c in self.angles} | {(int(c), int(b), int(a)) for a, b, c in self.angles}
        nbrs = [[] for _ in range(self.n_subunits)]
        for k, (i, j) in enumerate(self.bonds):
            nbrs[i].append((j, k))
            nbrs[j].append((i, k))
        new, newE = [], []
        for j, lst in enumerate(nbrs):
            for a in range(len(lst)):
                for b in range(a + 1, len(lst)):
                    (i, ka), (k, kb) = lst[a], lst[b]
                    if i == k or (i, j, k) in have:
                        continue
                    u = self.positions[i] - self.positions[j]
                    w = self.positions[k] - self.positions[j]
                    c = np.dot(u, w) / (np.linalg.norm(u) * np.linalg.norm(w))
                    if c < -1.0 + tol:
                        new.append((i, j, k))
                        have.update({(i, j, k), (k, j, i)})
                        newE.append(0.5 * (self.E[ka] + self.E[kb]) if bending_E is None else float(bending_E))
        if not new:
            return self
        angles = np.concatenate([self.angles, np.array(new, dtype=np.int64)])
        bE = np.concatenate([self.bending_E, np.array(newE)])
        rest = np.concatenate([self.rest_angles, np.full(len(new), np.pi)])
        return self.replace(angles=angles, bending_E=bE, rest_angles=rest)

    def without_bending(self) -> "Species":
        """A copy with no bending terms (a limp thread)."""
        return self.replace(angles=np.zeros((0, 3), int), bending_E=None, rest_angles=None)

    def with_mass(self, mass) -> "Species":
        return self.replace(mass=float(mass))


def _pieces(n, bonds) -> int:
    """Number of connected pieces of n subunits joined by ``bonds``."""
    if n == 1:
        return 1
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import connected_components

    g = coo_matrix((np.ones(len(bonds)), (bonds[:, 0], bonds[:, 1])), shape=(n, n)) if len(bonds) else \
        coo_matrix((n, n))
    return int(connected_components(g, directed=False)[0])


def _angles_of(pos, angles):
    if len(angles) == 0:
        return np.zeros(0)
    b1 = pos[angles[:, 0]] - pos[angles[:, 1]]
    b2 = pos[angles[:, 2]] - pos[angles[:, 1]]
    c = np.einsum("ij,ij->i", b1, b2) / (np.linalg.norm(b1, axis=1) * np.linalg.norm(b2, axis=1))
    return np.arccos(np.clip(c, -1.0, 1.0))


def combine(particles) -> "SubunitLayout":
    """Global arrays for several particles (the thesis's global subunits matrix, section 5.2.1):
    a :class:`~openmm_fibre.particles.layout.SubunitLayout`."""
    from openmm_fibre.particles.layout import SubunitLayout

    return SubunitLayout.from_particles(particles)
