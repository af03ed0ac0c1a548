"""What a chain-of-spheres fibre is (thesis section 3.2, Table 3.1, eqs. 3.2-3.3).

A fibre of the chain method is NE beads of radius a joined by NE - 1 inextensible connectors of
length b, moved as a whole: its centre of mass with the flow, its orientation P (the unit
end-to-end vector) by Jeffery's equation for a *stated* aspect ratio a_r (eq. 3.29) plus a
deviational rotation from the moments of the interaction forces (eqs. 3.30-3.31). Its joints
are frozen (rigid) or elastic (moduli E and G, eq. 4.2). Unlike the subunit method, the beads
feel no bonds: the fibre-level step of :mod:`openmm_fibre.chain.engine` places them.

Bead numbering follows the thesis with 0-based indices: bead 0 is the "base" (bead 1 of the
thesis), connector k joins beads k and k + 1, and the interior joints sit at beads 1..NE-2.
The body frame has the chord (first to last bead) along +x and a curved fibre's plane of
curvature in x-y, centroid at the origin.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from openmm_fibre.errors import ParameterError

__all__ = ["ChainFibre", "connectivity", "fibres_from_species", "frames_on_axes", "straight_offsets", "THESIS_ASPECT_RATIO", "THESIS_BEADS"]

THESIS_BEADS = 16           # NE of every Part II run (L994)
THESIS_ASPECT_RATIO = 16.9  # a_r in (3.29) and TIF-PTG (L994, L1306, L1352)


def straight_offsets(n_beads: int, spacing: float) -> np.ndarray:
    """(NE, 3) bead offsets of a straight chain along +x about its centroid: (nu - (NE-1)/2) b."""
    return np.column_stack([(np.arange(n_beads) - 0.5 * (n_beads - 1)) * spacing,
                            np.zeros(n_beads), np.zeros(n_beads)])


def connectivity(n_beads: int) -> tuple[np.ndarray, np.ndarray]:
    """Bird's connectivity matrices of eq. 3.3: (B, B_tilde).

    B (NE-1, NE) gives the connector vectors Q = B r (Q_k = r_{k+1} - r_k); B_tilde (NE, NE-1)
    gives the bead offsets from the centroid, R = B_tilde Q, with (1-based) B_tilde_{nu,mu} =
    mu / NE for mu < nu and -(1 - mu / NE) for mu >= nu.
    """
    n = int(n_beads)
    if n < 2:
        raise ParameterError(f"a chain needs at least 2 beads, got {n_beads}")
    B = np.zeros((n - 1, n))
    B[np.arange(n - 1), np.arange(n - 1)] = -1.0
    B[np.arange(n - 1), np.arange(1, n)] = 1.0
    nu = np.arange(1, n + 1)[:, None]
    mu = np.arange(1, n)[None, :]
    Bt = np.where(mu < nu, mu / n, -(1.0 - mu / n))
    return B, Bt


@dataclass(frozen=True)
class ChainFibre:
    """One species of chain-of-spheres fibre (thesis section 3.2; ch. 4 for curvature).

    Parameters
    ----------
    n_beads : int
        NE, beads per fibre (>= 2; thesis 16).
    radius : float
        Bead radius a (the length unit; thesis 1).
    spacing : float
        Connector length b, centre to centre (>= 2a; default 2a, touching beads). The thesis's
        cell side l = 2 a a_r = 33.8 suggests b = l / NE = 2.1125 as an equally supported
        reading (PART2_SPEC errata, A11); both are runnable.
    aspect_ratio : float
        a_r of Jeffery's equation (3.29) and of TIF-PTG (2.11), an input not derived from the
        beads (> 1; thesis 16.9).
    curvature : float
        theta_fibre in degrees (ch. 4): the angle between the first and last connectors, spread
        equally over the NE - 2 interior joints in one plane, torsion 0 (A31); 0 is straight.
    E, G : float or None
        Young's and shear moduli of the joints, E_sim = E / (gammadot mu) (L957); None for both
        is the rigid fibre of the thesis (joints frozen). G defaults to E / (2 (1 + 0.35))
        (Poisson ratio 0.35, L957) when only E is given.
    name : str
    """

    n_beads: int = THESIS_BEADS
    radius: float = 1.0
    spacing: float | None = None
    aspect_ratio: float = THESIS_ASPECT_RATIO
    curvature: float = 0.0
    E: float | None = None
    G: float | None = None
    name: str = "chain fibre"

    def __post_init__(self):
        if isinstance(self.n_beads, bool) or int(self.n_beads) != self.n_beads or self.n_beads < 2:
            raise ParameterError(f"n_beads (NE) must be an integer >= 2, got {self.n_beads!r}")
        object.__setattr__(self, "n_beads", int(self.n_beads))
        if not (np.isfinite(self.radius) and self.radius > 0):
            raise ParameterError(f"radius must be > 0, got {self.radius!r}")
        b = 2.0 * self.radius if self.spacing is None else float(self.spacing)
        if not (np.isfinite(b) and b >= 2.0 * self.radius * (1 - 1e-12)):
            raise ParameterError(f"spacing (connector length b) must be >= 2 radius = {2 * self.radius:g} "
                                 f"(beads may touch, not overlap), got {self.spacing!r}")
        object.__setattr__(self, "spacing", b)
        if not (np.isfinite(self.aspect_ratio) and self.aspect_ratio > 1):
            raise ParameterError(f"aspect_ratio must be > 1 (a fibre, eq. 3.29), got {self.aspect_ratio!r}")
        max_curv = 180.0 * (self.n_beads - 2) if self.n_beads > 2 else 0.0
        if not (np.isfinite(self.curvature) and 0 <= self.curvature):
            raise ParameterError(f"curvature (theta_fibre, degrees) must be >= 0, got {self.curvature!r}")
        if self.curvature > 0 and self.n_beads < 3:
            raise ParameterError("a curved fibre needs at least 3 beads (one interior joint)")
        if self.curvature >= min(max_curv, 360.0) and self.curvature > 0:
            raise ParameterError(f"curvature must be below {min(max_curv, 360.0):g} degrees, got {self.curvature!r}")
        if self.E is None and self.G is not None:
            raise ParameterError("G is given without E: give E (and optionally G) for elastic joints, or neither for "
                                 "rigid fibres")
        if self.E is not None:
            if not (np.isfinite(self.E) and self.E >= 0):
                raise ParameterError(f"E must be >= 0 (0: the Hinch thread), got {self.E!r}")
            G = self.E / (2 * 1.35) if self.G is None else self.G
            if not (np.isfinite(G) and G >= 0):
                raise ParameterError(f"G must be >= 0, got {self.G!r}")
            object.__setattr__(self, "E", float(self.E))
            object.__setattr__(self, "G", float(G))

    @property
    def rigid(self) -> bool:
        """Joints frozen at their equilibrium (the thesis's "rigid" material)."""
        return self.E is None

    @property
    def length(self) -> float:
        """Contour length between the end bead centres, (NE - 1) b."""
        return (self.n_beads - 1) * self.spacing

    @property
    def volume(self) -> float:
        """Volume of the beads, NE (4/3) pi a^3 (the thesis's volume fraction counts this, A12)."""
        return self.n_beads * 4.0 / 3.0 * np.pi * self.radius ** 3

    def body_offsets(self) -> np.ndarray:
        """(NE, 3) bead positions in the body frame: chord along +x, curvature in x-y, centroid 0."""
        if self.curvature == 0:
            return straight_offsets(self.n_beads, self.spacing)
        from openmm_fibre.chain.shape import curved_offsets

        return curved_offsets(self.n_beads, self.spacing, self.curvature)


def frames_on_axes(P) -> np.ndarray:
    """Right-handed frames (NF, 3, 3) whose first column is the unit P (NF, 3): the body frame of
    a straight fibre along P (its other two axes are arbitrary, as the fibre has no spin)."""
    P = np.asarray(P, float)
    P = P / np.linalg.norm(P, axis=1, keepdims=True)
    helper = np.where(np.abs(P[:, 2:3]) < 0.9, np.array([[0.0, 0.0, 1.0]]), np.array([[1.0, 0.0, 0.0]]))
    e2 = np.cross(helper, P)
    e2 /= np.linalg.norm(e2, axis=1, keepdims=True)
    return np.stack([P, e2, np.cross(P, e2)], axis=2)


def fibres_from_species(particles, aspect_ratio=THESIS_ASPECT_RATIO, E=None, G=None):
    """(fibres, centres, frames) of chain-method fibres laid where bead chains (Species of the
    ``chain`` builder, straight or arc) lie: each fibre's body frame is the rotation that best
    maps its body offsets onto the beads (Kabsch), and the fit must be exact (1e-6 a), so a rigid
    chain of another shape (a sine thread, unequal spacing) is refused by name. Elastic fibres
    (E given) may start in any shape of equal spacing: they are straight at rest, and the engine
    reads their joint rotations from the beads (``ChainEngine(positions=...)``)."""
    fibres, centres, frames = [], [], []
    for k, sp in enumerate(particles):
        x = np.asarray(sp.positions, float)
        n = len(x)
        if n < 2:
            raise ParameterError(f"particle {k} ({sp.name}): the chain method needs chains of >= 2 beads, got {n}")
        gaps = np.linalg.norm(np.diff(x, axis=0), axis=1)
        if np.ptp(gaps) > 1e-9 * gaps.max():
            raise ParameterError(f"particle {k} ({sp.name}): the chain method needs equally spaced beads "
                                 "(species \"chain\")")
        # Total turning: the angle between the first and last connectors.
        q0, q1 = x[1] - x[0], x[-1] - x[-2]
        cosang = np.clip(np.dot(q0, q1) / (np.linalg.norm(q0) * np.linalg.norm(q1)), -1.0, 1.0)
        curvature = float(np.degrees(np.arccos(cosang))) if n > 2 else 0.0
        if curvature < 1e-9:
            curvature = 0.0
        if E is not None:
            curvature = 0.0   # elastic fibres are straight at rest (curved fibres are rigid, ch. 4)
        f = ChainFibre(n_beads=n, radius=float(sp.radius), spacing=float(gaps.mean()), aspect_ratio=aspect_ratio,
                       curvature=curvature, E=E, G=G, name=sp.name)
        body = f.body_offsets()
        c = x.mean(axis=0)
        H = body.T @ (x - c)
        U, _, Vt = np.linalg.svd(H)
        Rm = Vt.T @ np.diag([1.0, 1.0, np.sign(np.linalg.det(Vt.T @ U.T))]) @ U.T
        misfit = np.abs(body @ Rm.T + c - x).max()
        if misfit > 1e-6 * f.radius and E is not None:
            Rm = frames_on_axes((x[-1] - x[0])[None])[0]
        elif misfit > 1e-6 * f.radius:
            raise ParameterError(f"particle {k} ({sp.name}): not a straight chain or a circular arc of equal joint "
                                 f"angles (misfit {misfit:.3g}); the chain method lays fibres of those shapes only")
        fibres.append(f)
        centres.append(c)
        frames.append(Rm)
    return fibres, np.array(centres), np.array(frames)
