"""What we measure: particle orientation, orbit constant, orbit period, spin, Reynolds numbers.

Conventions (non-dimensional, thesis section 5.2.2): shear flow along x with its gradient
along y, v = (rate * y, 0, 0), vorticity along -z; time in units of strain. The orientation
vector P is body-fixed (its sign never flips), so one Jeffery orbit is P turning through 360
degrees. The theory these measurements are compared with is in :mod:`openmm_fibre.analysis.theory`.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from openmm_fibre.errors import ParameterError

__all__ = [
    "orientation_vector",
    "orbit_constant",
    "crossing_times",
    "OrbitPeriod",
    "orbit_period",
    "spin_angle",
    "axial_spin_angle",
    "spins_per_orbit",
    "THESIS_REYNOLDS_FACTOR",
    "subunit_reynolds",
    "reynolds_max",
    "orientation_tensors",
    "principal_frame",
]


def orientation_vector(x, kind="axis", ref=(0, -1)) -> np.ndarray:
    """Orientation unit vector of one particle from its subunit positions ``x`` (n, 3).

    ``kind`` is "axis" (principal, longest axis of the gyration tensor: rods), "normal"
    (shortest axis: plates), "end_to_end" (from subunit ref[0] to ref[1]: chains) or "none" (a
    sphere: the orientation is undefined and returned as NaN, without a warning). The sign
    is body-fixed: "axis" points from ref[0] towards ref[1]; "normal" along
    (x[ref[1]] - x[ref[0]]) x (x[ref[2]] - x[ref[0]]). Where the gyration tensor has no distinct
    principal axis (a cube-like body) that reference vector itself is returned.
    """
    x = np.asarray(x, float)
    if kind == "none":
        return np.full(3, np.nan)
    if kind == "end_to_end":
        v = x[ref[1]] - x[ref[0]]
        return v / np.linalg.norm(v)
    r = x - x.mean(axis=0)
    w, vecs = np.linalg.eigh(r.T @ r)
    if kind == "axis":
        ref_vec = x[ref[1]] - x[ref[0]]
        v, gap = vecs[:, 2], w[2] - w[1]
    elif kind == "normal":
        ref_vec = np.cross(x[ref[1]] - x[ref[0]], x[ref[2]] - x[ref[0]])
        v, gap = vecs[:, 0], w[1] - w[0]
    else:
        raise ParameterError(f"unknown orientation kind {kind!r}")
    if gap <= 1e-6 * max(w[2], 1e-300):
        # No distinct principal axis (a cube, say): the body-fixed reference vector is the axis.
        return ref_vec / np.linalg.norm(ref_vec)
    return -v if np.dot(v, ref_vec) < 0 else v


# ---------------------------------------------------------------------------- orbits
def orbit_constant(P, aspect_ratio):
    """Jeffery orbit constant C of an orientation vector (thesis eq. 2.4).

    P_x^2 / r^2 + P_y^2 = C^2 P_z^2, i.e. C = sqrt(P_x^2 / r^2 + P_y^2) / |P_z|, for shear along x
    with gradient along y and vorticity along z. This is the quantity Jeffery's equation (2.2)
    conserves in that flow (for r < 1 too).

    Parameters
    ----------
    P : array_like, shape (..., 3)
        Orientation vector(s) (need not be normalised: C is homogeneous of degree 0).
    aspect_ratio : float
        The particle's (effective) aspect ratio r: r > 1 for rods, r < 1 for plates.

    Returns
    -------
    float or ndarray, shape (...)
        C >= 0; 0 when P lies along the vorticity axis, ``inf`` where P_z = 0 (an orbit in the
        shear plane).

    Notes
    -----
    The thesis quotes C = 0.1732 for its square plate (r = 1/10 in theory) started in the xz
    plane at 60 degrees from z. Eq. 2.4 gives C = tan(60 deg) / r = sqrt(3) / r for that start,
    which is 17.32 for r = 1/10; 0.1732 is what eq. 2.4 gives with r = 10, the reciprocal. We
    keep eq. 2.4 as printed (it is the conserved quantity); compare with the thesis's plate value
    through that reciprocal. Its rods, started the same way, are quoted with C_initial = 0.08
    for every aspect ratio, which eq. 2.4 (C = sqrt(3) / r) cannot give for all of them; treat
    that value as nominal.
    """
    P = np.asarray(P, float)
    if P.shape[-1:] != (3,):
        raise ParameterError(f"P must have shape (..., 3), got {P.shape}")
    r = float(aspect_ratio)
    if not r > 0:
        raise ParameterError(f"aspect_ratio must be positive, got {aspect_ratio!r}")
    num = np.sqrt(P[..., 0] ** 2 / r**2 + P[..., 1] ** 2)
    with np.errstate(divide="ignore", invalid="ignore"):
        C = num / np.abs(P[..., 2])
    C = np.where(P[..., 2] == 0, np.inf, C)
    return float(C) if C.ndim == 0 else C


def crossing_times(t, s, direction=0) -> np.ndarray:
    """Times at which a sampled signal crosses zero, by linear interpolation.

    Parameters
    ----------
    t : array_like, shape (frames,)
        Sample times, increasing (strain units).
    s : array_like, shape (frames,)
        Signal sampled at ``t``.
    direction : {0, 1, -1}
        +1: rising crossings only (s goes from negative to positive); -1: falling only;
        0: both.

    Returns
    -------
    ndarray
        Crossing times in increasing order. Samples exactly equal to zero are treated as part
        of the crossing between the neighbouring non-zero samples (a touch of zero without a
        sign change is not a crossing); a run of zero samples crosses at its midpoint.
    """
    t = np.asarray(t, float)
    s = np.asarray(s, float)
    if t.ndim != 1 or t.shape != s.shape:
        raise ParameterError(f"t and s must be 1-d arrays of equal length, got {t.shape} and {s.shape}")
    if direction not in (0, 1, -1):
        raise ParameterError(f"direction must be 0, 1 or -1, got {direction!r}")
    nz = np.flatnonzero(s != 0)
    if len(nz) < 2:
        return np.empty(0)
    a, b = nz[:-1], nz[1:]
    change = np.sign(s[a]) != np.sign(s[b])
    if direction:
        change &= np.sign(s[b]) == direction
    a, b = a[change], b[change]
    adjacent = b == a + 1
    out = np.empty(len(a))
    ia, ib = a[adjacent], b[adjacent]
    out[adjacent] = t[ia] - s[ia] * (t[ib] - t[ia]) / (s[ib] - s[ia])
    out[~adjacent] = 0.5 * (t[a[~adjacent] + 1] + t[b[~adjacent] - 1])
    return out


@dataclass(frozen=True)
class OrbitPeriod:
    """Result of :func:`orbit_period`.

    Attributes
    ----------
    period : float
        Mean Jeffery period (strain units).
    periods : ndarray
        Every measured period t_{k+2} - t_k, one per pair of same-direction crossings.
    crossings : ndarray
        The zero-crossing times of the chosen orientation component.
    """

    period: float
    periods: np.ndarray
    crossings: np.ndarray


def orbit_period(strain, P, component=1) -> OrbitPeriod:
    """Jeffery orbit period measured from the zero crossings of one component of P.

    In shear along x with gradient along y, P_y = 0 each time the body-fixed orientation vector
    passes the flow direction, twice per orbit and in alternating directions, so crossings k and
    k + 2 are one period apart (compare with eqs. 2.3 and 5.17, :func:`theory.jeffery_period`).

    Parameters
    ----------
    strain : array_like, shape (frames,)
        Accumulated strain (time) of each frame, increasing.
    P : array_like, shape (frames, 3)
        Body-fixed orientation vector of one particle at each frame.
    component : int, optional
        Which component of P to watch (1 = y, the gradient direction).

    Returns
    -------
    OrbitPeriod

    Raises
    ------
    ValueError
        If fewer than 3 crossings (less than one whole orbit) are found.
    """
    strain = np.asarray(strain, float)
    P = np.asarray(P, float)
    if P.ndim != 2 or P.shape[1] != 3 or len(P) != len(strain):
        raise ParameterError(f"P must have shape (frames, 3) matching strain {strain.shape}, got {P.shape}")
    tc = crossing_times(strain, P[:, component])
    if len(tc) < 3:
        covered = strain[-1] - strain[0] if len(strain) else 0.0
        raise ParameterError(
            f"found {len(tc)} zero crossings of P[:, {component}] over a strain of {covered:g} "
            f"(from {strain[0] if len(strain) else 0:g}); at least 3 are needed for one period"
        )
    periods = tc[2:] - tc[:-2]
    return OrbitPeriod(period=float(periods.mean()), periods=periods, crossings=tc)


# ---------------------------------------------------------------------------- spin
def _unit_rows(v, name):
    v = np.asarray(v, float)
    if v.ndim != 2 or v.shape[1] != 3:
        raise ParameterError(f"{name} must have shape (frames, 3), got {v.shape}")
    return v


def _perpendicular_part(P, x):
    P = P / np.linalg.norm(P, axis=1, keepdims=True)
    return P, x - np.sum(x * P, axis=1, keepdims=True) * P


def spin_angle(P, tracer_rel) -> np.ndarray:
    """Euler spin angle psi of a body about its own axis, from a tracer subunit.

    The tracer's position relative to the centroid is projected perpendicular to P and its
    angle measured in the frame (u1, u2), u1 the normalised projection of the lab z axis
    (the vorticity axis) perpendicular to P and u2 = P x u1. The line of nodes z x P lies along
    u2, so this is Euler's spin angle psi (z-x-z convention, polar axis z) up to a constant.
    The angle is positive for right-handed rotation about P.

    Note that the change of psi over one Jeffery orbit is not the number of spins of eqs.
    5.18-5.20: that counts the rotation about the body axis, :func:`axial_spin_angle`, and the
    two differ by the geometric term 1 - (solid angle enclosed by P's path) / 2 pi per orbit,
    which tends to one whole turn as C -> 0.

    Parameters
    ----------
    P : array_like, shape (frames, 3)
        Unit orientation vector of the body at each frame.
    tracer_rel : array_like, shape (frames, 3)
        Position of one body-fixed subunit relative to the particle centroid, same frames.

    Returns
    -------
    ndarray, shape (frames,)
        Unwrapped angle in radians (frames must be close enough that psi changes by less than
        pi between them).

    Notes
    -----
    The frame is degenerate when P is parallel to z (C = 0): u1 is then undefined and the angle
    is ``nan`` at those frames (and unreliable close to them, where u1 turns fast). Use
    :func:`axial_spin_angle` for a rod rolling about the vorticity axis.
    """
    P, b = _perpendicular_part(_unit_rows(P, "P"), _unit_rows(tracer_rel, "tracer_rel"))
    if len(P) != len(b):
        raise ParameterError(f"P and tracer_rel must have the same number of frames, got {len(P)} and {len(b)}")
    z = np.array([0.0, 0.0, 1.0])
    u1 = z - P[:, 2:3] * P
    n1 = np.linalg.norm(u1, axis=1, keepdims=True)
    with np.errstate(invalid="ignore", divide="ignore"):
        u1 = np.where(n1 > 1e-12, u1 / n1, np.nan)
    u2 = np.cross(P, u1)
    ang = np.arctan2(np.sum(b * u2, axis=1), np.sum(b * u1, axis=1))
    ok = np.isfinite(ang)
    ang[ok] = np.unwrap(ang[ok])
    return ang


def axial_spin_angle(P, tracer_rel) -> np.ndarray:
    """Rotation of a body about its own axis, accumulated frame by frame (integral of Omega.P dt).

    Between consecutive frames the tracer's perpendicular offset is carried from P_k to
    P_{k+1} by the smallest rotation (parallel transport along the great circle), and the
    remaining signed angle about P_{k+1} to the tracer's actual offset is added. For a rigid
    body this converges to the integral of the angular-velocity component along the axis,
    Omega.P, with error O(dt^2); it is the rotation whose count per orbit is the theory of
    eqs. 5.18-5.20 (:func:`theory.spins_per_orbit`). Unlike :func:`spin_angle` it has no
    degeneracy when P is along z.

    Parameters
    ----------
    P : array_like, shape (frames, 3)
        Unit orientation vector of the body at each frame.
    tracer_rel : array_like, shape (frames, 3)
        Position of one body-fixed subunit (not on the axis) relative to the centroid.

    Returns
    -------
    ndarray, shape (frames,)
        Angle in radians, 0 at the first frame, positive for right-handed rotation about P.
        The body must turn by less than pi about its axis between frames.
    """
    P, b = _perpendicular_part(_unit_rows(P, "P"), _unit_rows(tracer_rel, "tracer_rel"))
    if len(P) != len(b):
        raise ParameterError(f"P and tracer_rel must have the same number of frames, got {len(P)} and {len(b)}")
    a, c, v = P[:-1], P[1:], b[:-1]
    ac = a + c
    # Smallest rotation taking a onto c, applied to v (Rodrigues, closed form).
    vt = v - (np.sum(ac * v, axis=1) / (1.0 + np.sum(a * c, axis=1)))[:, None] * ac \
        + 2.0 * np.sum(a * v, axis=1)[:, None] * c
    d = np.arctan2(np.sum(c * np.cross(vt, b[1:]), axis=1), np.sum(vt * b[1:], axis=1))
    return np.concatenate([[0.0], np.cumsum(d)])


def spins_per_orbit(strain, P, tracer_rel, component=1, *, angle="axial") -> float:
    """Measured number of spins of a body about its own axis per Jeffery orbit.

    The spin angle is taken over a whole number of orbits, from the first zero crossing of
    P[:, component] to the last crossing in the same direction (see :func:`orbit_period`), and
    (|total angle| / 2 pi) / (number of orbits) is returned. This is the measurement behind
    thesis Figs. 5.11-5.12, to compare with eqs. 5.18-5.20 (:func:`theory.spins_per_orbit`).
    The thesis counted the high-frequency wiggles in the tracer subunit's y coordinate and
    divided by the number of orbits; we measure the same rotation about the axis directly,
    without reading wiggles off a plot.

    Parameters
    ----------
    strain : array_like, shape (frames,)
        Accumulated strain of each frame.
    P : array_like, shape (frames, 3)
        Body-fixed unit orientation vector.
    tracer_rel : array_like, shape (frames, 3)
        A tracer subunit's position relative to the centroid.
    component : int, optional
        Component of P whose zero crossings mark the orbits (1 = y).
    angle : {"axial", "euler"}
        "axial" (default): :func:`axial_spin_angle`, the quantity of eqs. 5.18-5.20.
        "euler": :func:`spin_angle`, Euler's psi, which per orbit differs from it by the
        geometric term described there.

    Returns
    -------
    float
        Spins per orbit (>= 0; the sense of rotation is dropped).
    """
    strain = np.asarray(strain, float)
    op = orbit_period(strain, P, component)
    if angle == "axial":
        psi = axial_spin_angle(P, tracer_rel)
    elif angle == "euler":
        psi = spin_angle(P, tracer_rel)
    else:
        raise ParameterError(f"angle must be 'axial' or 'euler', got {angle!r}")
    tc = op.crossings
    n_orbits = (len(tc) - 1) // 2
    t0, t1 = tc[0], tc[2 * n_orbits]
    ok = np.isfinite(psi)
    total = np.interp(t1, strain[ok], psi[ok]) - np.interp(t0, strain[ok], psi[ok])
    return float(abs(total) / (2.0 * np.pi) / n_orbits)


# ---------------------------------------------------------------------------- Reynolds
THESIS_REYNOLDS_FACTOR = 1.0 / 3.0
"""Ratio of the thesis's chapter 5 tabulated Re_max to :func:`subunit_reynolds`.

Table 5.2 (40-level square rod: m = 0.1, eta = 5, a = 1, V = L/2 = 120) lists Re_max = 0.1910,
but the stated definition Re = rho V a / eta with rho = m / (4/3 pi a^3) gives 0.573, three times
as much, as if rho = m / (4 pi a^3) had been used; every row of the table scales the same way
(V = 3 x levels). The plate (Re_max = 0.0107) and Hinch-thread (0.0119) values of section 5.3 are
consistent with the same factor for plausible tip speeds, but their speeds are not stated, so
only Table 5.2 is checked exactly. Multiply our Re by this factor to compare with chapter 5.
The chapter 6 channel-flow example (v_x = 19.44, m = eta = a = 1, Re_max = 4.641) matches the
stated definition *without* the factor.
"""


def subunit_reynolds(speed, mass, radius, viscosity):
    """Subunit Reynolds number Re = rho V a / eta with rho = m / (4/3 pi a^3) (section 5.3.1).

    Parameters
    ----------
    speed : float or array_like
        Subunit speed V (non-dimensional, shear rate x length).
    mass : float or array_like
        Subunit mass m (non-dimensional).
    radius : float or array_like
        Subunit radius a, also the characteristic length (1 in the thesis's units).
    viscosity : float
        Non-dimensional solvent viscosity eta_sim.

    Returns
    -------
    float or ndarray
        Re = 3 m V / (4 pi a^2 eta). See :data:`THESIS_REYNOLDS_FACTOR` for comparison with the
        thesis's tables.
    """
    m, a = np.asarray(mass, float), np.asarray(radius, float)
    if np.any(~(a > 0)) or not viscosity > 0 or np.any(m < 0):
        raise ParameterError(f"need radius > 0, viscosity > 0, mass >= 0; got {radius!r}, {viscosity!r}, {mass!r}")
    rho = m / (4.0 / 3.0 * np.pi * a**3)
    Re = rho * np.asarray(speed, float) * a / viscosity
    return float(Re) if np.ndim(Re) == 0 else Re


def reynolds_max(velocities, particle_of, n_particles, mass, radius, viscosity) -> np.ndarray:
    """Largest subunit Reynolds number of each particle.

    Uses the lab-frame speed |v| of each subunit, as the thesis estimates V_max from the tip
    speed of a tumbling rod (section 5.3.1).

    Parameters
    ----------
    velocities : array_like, shape (n_subunits, 3) or (frames, n_subunits, 3)
        Subunit velocities; with a frame axis the maximum is over frames as well.
    particle_of : array_like of int, shape (n_subunits,)
        Index of the particle each subunit belongs to, in [0, n_particles).
    n_particles : int
        Number of particles.
    mass, radius : float or array_like, shape (n_subunits,)
        Subunit mass and radius.
    viscosity : float
        Non-dimensional solvent viscosity.

    Returns
    -------
    ndarray, shape (n_particles,)
        Max Re over each particle's subunits (:func:`subunit_reynolds`); ``nan`` for a particle
        with no subunits.
    """
    v = np.asarray(velocities, float)
    if v.ndim not in (2, 3) or v.shape[-1] != 3:
        raise ParameterError(f"velocities must have shape (n, 3) or (frames, n, 3), got {v.shape}")
    speed = np.linalg.norm(v, axis=-1)
    if speed.ndim == 2:
        speed = speed.max(axis=0)
    owner = np.asarray(particle_of)
    if owner.shape != speed.shape or not np.issubdtype(owner.dtype, np.integer):
        raise ParameterError(f"particle_of must be {speed.shape[0]} integers, got {owner.shape} {owner.dtype}")
    if len(owner) and (owner.min() < 0 or owner.max() >= n_particles):
        raise ParameterError(f"particle_of entries must be in [0, {n_particles}), got [{owner.min()}, {owner.max()}]")
    Re = np.broadcast_to(subunit_reynolds(speed, mass, radius, viscosity), speed.shape)
    out = np.full(int(n_particles), np.nan)
    np.fmax.at(out, owner, Re)
    return out


# ---------------------------------------------------------------------------- ensembles
def orientation_tensors(orientations):
    """Second- and fourth-order orientation tensors a2 = <pp>, a4 = <pppp> (thesis eq. 2.7).

    The ensemble averages over particles that approximate the moments of the orientation
    distribution, a_ij = <p_i p_j> and a_ijkl = <p_i p_j p_k p_l>, one pair per frame.

    Parameters
    ----------
    orientations : array_like, shape (frames, particles, 3) or (particles, 3)
        Orientation vectors p of each particle at each frame; they are normalised first, so
        only their directions count. Without a frame axis the result has none either. A vector
        that is NaN throughout is a particle without an orientation (a sphere): the averages
        are over the other particles, and NaN where no particle has an orientation.

    Returns
    -------
    a2 : ndarray, shape (frames, 3, 3)
        Symmetric, trace(a2) = 1; I/3 for an isotropic distribution, pp for a perfectly
        aligned one.
    a4 : ndarray, shape (frames, 3, 3, 3, 3)
        Fully symmetric; contracting its last two indices gives a2 (a_ijkk = a_ij), as does
        contracting any other pair. Isotropic: a_xxxx = 1/5, a_xxyy = 1/15.

    Raises
    ------
    ValueError
        For a bad shape, no particles, or a zero, infinite or partly NaN vector (which has no
        direction).
    """
    p = np.asarray(orientations, float)
    if p.ndim not in (2, 3) or p.shape[-1] != 3 or p.shape[-2] == 0:
        raise ParameterError("orientations must have shape (frames, particles, 3) or (particles, 3) "
                         f"with at least one particle, got {p.shape}")
    undefined = np.all(np.isnan(p), axis=-1)
    norm = np.linalg.norm(p, axis=-1, keepdims=True)
    bad = ~(np.isfinite(norm[..., 0]) & (norm[..., 0] > 0)) & ~undefined
    if bad.any():
        where = tuple(int(i) for i in np.argwhere(bad)[0])
        raise ParameterError(f"orientation vector at index {where} is {p[where].tolist()}: "
                         "a zero or non-finite vector has no direction")
    p = np.where(undefined[..., None], 0.0, p / np.where(undefined[..., None], 1.0, norm))
    n = np.sum(~undefined, axis=-1).astype(float)
    with np.errstate(invalid="ignore", divide="ignore"):
        inv = np.where(n > 0, 1.0 / np.maximum(n, 1), np.nan)
    pp = p[..., :, None] * p[..., None, :]
    a2 = pp.sum(axis=-3) * inv[..., None, None]
    flat = pp.reshape(pp.shape[:-2] + (9,))
    a4 = (np.swapaxes(flat, -1, -2) @ flat).reshape(pp.shape[:-3] + (3, 3, 3, 3)) * inv[..., None, None, None, None]
    return a2, a4


def principal_frame(x):
    """Principal moments and axes of the gyration tensor of subunit positions.

    Parameters
    ----------
    x : array_like, shape (n, 3)
        Subunit positions (the centroid is subtracted).

    Returns
    -------
    eigenvalues : ndarray, shape (3,)
        Eigenvalues of S = sum r r^T / n, ascending (squared lengths).
    eigenvectors : ndarray, shape (3, 3)
        Column i is the axis of eigenvalue i.
    """
    x = np.asarray(x, float)
    if x.ndim != 2 or x.shape[1] != 3 or len(x) == 0:
        raise ParameterError(f"x must have shape (n, 3), got {x.shape}")
    r = x - x.mean(axis=0)
    return np.linalg.eigh(r.T @ r / len(r))
