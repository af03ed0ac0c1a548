"""The largest stable time step for given particles, drag, mass and scheme.

Linearised about the starting configuration, each vibration mode of a particle with stiffness
eigenvalue lambda (of the Hessian of its bond energy) obeys m x'' = -lambda x - zeta x'. A scheme
is stable for a step dt when the spectral radius of its one-step (or two-step) amplification
matrix is at most 1 for every mode 0 <= lambda <= lambda_max. We compute lambda_max per particle
with Lanczos iterations on Hessian-vector products (finite differences of the analytic forces),
then find the limiting dt by bisection. Particles do not interact in the core engine, so the
limit is the smallest over particles; identical particles are computed once.
"""

from __future__ import annotations

import numpy as np
import scipy.sparse.linalg as spla

from openmm_fibre.errors import ParameterError, TimeStepError
from openmm_fibre.engines.reference.engine import _ForceField
from openmm_fibre.particles.species import Species
from openmm_fibre.particles.layout import bending_stiffness, extension_stiffness, stokes_drag

__all__ = ["max_stiffness_eigenvalue", "scheme_limit", "stable_time_step", "TimeStepError", "wake_factor",
           "exact_wake_factor", "oseen_coupling_range"]


def _hessian_vector_product(species: Species):
    """(n, hv): n = 3 N and hv(v), the Hessian of the bond + bending energy at the species'
    geometry times v, by central differences of the analytic forces; None if nothing is stiff."""
    k_bond = extension_stiffness(species.radius, species.E)
    k_angle = bending_stiffness(species.radius, species.bending_E)
    if not (np.any(k_bond > 0) or np.any(k_angle > 0)):
        return None
    ff = _ForceField(species.n_subunits, species.bonds, species.rest_lengths, k_bond,
                     species.angles, species.rest_angles, k_angle)
    x0 = np.array(species.positions, float)
    # Finite-difference step on the scale of the shortest bond, so small particles work too.
    scale = float(np.min(species.rest_lengths)) if len(species.rest_lengths) else float(np.ptp(x0)) or 1.0
    h = 1e-6 * scale

    def hess_vec(v):
        dv = v.reshape(-1, 3) * h
        return (-(ff.forces(x0 + dv) - ff.forces(x0 - dv)) / (2 * h)).reshape(-1)

    return 3 * len(x0), hess_vec


def _hessian(species: Species) -> np.ndarray:
    """The Hessian of the bond + bending energy at the species' geometry (dense, symmetrised)."""
    hv = _hessian_vector_product(species)
    if hv is None:
        return np.zeros((3 * species.n_subunits,) * 2)
    n, hess_vec = hv
    H = np.column_stack([hess_vec(e) for e in np.eye(n)])
    return 0.5 * (H + H.T)


def max_stiffness_eigenvalue(species: Species) -> float:
    """Largest eigenvalue of the Hessian of the bond + bending energy at the species' geometry."""
    hv = _hessian_vector_product(species)
    if hv is None:
        return 0.0
    n, hess_vec = hv
    if n <= 600:
        return float(np.linalg.eigvalsh(_hessian(species))[-1])
    op = spla.LinearOperator((n, n), matvec=hess_vec, dtype=float)
    vals = spla.eigsh(op, k=1, which="LA", tol=1e-8, return_eigenvectors=False, v0=np.ones(n))
    return float(vals[0])


def _amplification(scheme, dt, lam, zeta, m):
    """One-step amplification matrix of a mode m x'' = -lam x - zeta x' (zero flow)."""
    if scheme == "overdamped":
        return np.array([[1.0 - dt * lam / zeta]])
    if scheme == "heun":
        z = dt * lam / zeta
        return np.array([[1.0 - z + 0.5 * z * z]])
    if scheme == "exponential":
        e = np.exp(-dt * zeta / m)
        k = lam / zeta
        # state (x, v): v' = e v - (1 - e) k x ; x' = x + dt v'
        return np.array([[1.0 - dt * (1 - e) * k, dt * e], [-(1 - e) * k, e]])
    if scheme == "trapezoidal":
        a_x, a_v = -lam / m, -zeta / m
        # state (x_n, v_n, x_{n-1}, v_{n-1}), thesis eq. 5.16
        return np.array([
            [1.0, 0.5 * dt, 0.0, 0.5 * dt],
            [0.5 * dt * a_x, 1.0 + 0.5 * dt * a_v, 0.5 * dt * a_x, 0.5 * dt * a_v],
            [1.0, 0.0, 0.0, 0.0],
            [0.0, 1.0, 0.0, 0.0],
        ])
    raise ParameterError(f"unknown scheme {scheme!r}")


def _stable(scheme, dt, lam_max, zeta, m):
    lams = np.r_[0.0, lam_max * np.geomspace(1e-4, 1.0, 40)] if lam_max > 0 else np.r_[0.0]
    for lam in lams:
        rho = np.max(np.abs(np.linalg.eigvals(_amplification(scheme, dt, lam, zeta, m))))
        if rho > 1.0 + 1e-9:
            return False
    return True


def scheme_limit(scheme, lam_max, zeta, m=1.0) -> float:
    """Largest stable step (time units) for stiffness lam_max, drag zeta and mass m."""
    if scheme in ("overdamped", "heun"):
        # |1 - z| <= 1 and |1 - z + z^2/2| <= 1 both hold exactly for 0 <= z <= 2.
        return np.inf if lam_max <= 0 else 2.0 * zeta / lam_max
    lo = 1e-9
    while not _stable(scheme, lo, lam_max, zeta, m):
        lo *= 0.5
        if lo < 1e-300:
            return 0.0
    hi = 2.0 * lo
    while _stable(scheme, hi, lam_max, zeta, m):
        lo, hi = hi, 2.0 * hi
        if hi > 1e6:
            return np.inf
    for _ in range(50):
        mid = 0.5 * (lo + hi)
        if _stable(scheme, mid, lam_max, zeta, m):
            lo = mid
        else:
            hi = mid
    return lo


# The limit is that of the linearised starting configuration; keep a small margin below it.
SAFETY = 0.98


def stable_time_step(particles, viscosity, scheme, rate=1.0) -> tuple[float, int]:
    """The largest stable strain step for these particles at this flow rate (with a 2 % margin
    below the linear limit), and the index of the limiting particle."""
    cache = {}
    best, which = np.inf, -1
    for k, p in enumerate(particles):
        # Rotated or moved copies of one species share their limit.
        key = (p.name, p.n_subunits, float(np.sum(p.E)), float(np.sum(p.rest_lengths)),
               float(np.sum(p.bending_E)), p.radius, p.mass)
        if key not in cache:
            zeta = float(stokes_drag(viscosity, p.radius))
            cache[key] = SAFETY * scheme_limit(scheme, max_stiffness_eigenvalue(p), zeta, p.mass) * abs(rate)
        if cache[key] < best:
            best, which = cache[key], k
    return best, which


def oseen_coupling_range(species: Species, window: float = np.inf) -> tuple[float, float]:
    """(smallest, largest) eigenvalue of zeta Omega over the particle's own subunits: the wake
    mobility of each mode relative to the free-draining 1/zeta (Omega the Oseen tensor of eq. 5.7
    between distinct subunits within the window of influence; independent of the viscosity)."""
    n = species.n_subunits
    if n < 2:
        return 0.0, 0.0
    Z = _zeta_oseen(species, window)
    if 3 * n <= 3000:
        ev = np.linalg.eigvalsh(0.5 * (Z + Z.T))
        return float(ev[0]), float(ev[-1])
    hi = spla.eigsh(Z, k=1, which="LA", return_eigenvectors=False)[0]
    lo = spla.eigsh(Z, k=1, which="SA", return_eigenvectors=False)[0]
    return float(lo), float(hi)


def _zeta_oseen(species: Species, window: float = np.inf) -> np.ndarray:
    """zeta Omega (3n x 3n) between distinct subunits of one particle closer than ``window``:
    6 pi eta a / (8 pi eta r) (I + r r / r^2)."""
    x = np.asarray(species.positions, float)
    n = len(x)
    d = x[:, None, :] - x[None, :, :]
    r2 = np.einsum("ijk,ijk->ij", d, d)
    np.fill_diagonal(r2, 1.0)
    r = np.sqrt(r2)
    blocks = (np.eye(3)[None, None] + d[..., :, None] * d[..., None, :] / r2[..., None, None]) \
        * (0.75 * species.radius / r)[..., None, None]
    blocks[np.arange(n), np.arange(n)] = 0.0
    blocks[r2 > window * window] = 0.0
    return blocks.transpose(0, 2, 1, 3).reshape(3 * n, 3 * n)


# Particles up to this many subunits get the exact linear bound (dense eigenvalues of a 6n x 6n
# two-step matrix, two to about twenty of them, once per particle shape; measured 41 s for the
# 560-subunit and 105 s for the 720-subunit rod of Table 5.2 on 2 cores); larger ones the
# sufficient modal bound (several times smaller steps).
WAKE_EXACT_MAX_SUBUNITS = 800


def _wake_recursion(scheme, dt, A, B):
    """Two-step matrix of the lagged wake, state (x_n, x_{n-1}): overdamped Euler
    x' = x - dt A x - dt B x_prev, with A = K / zeta and B = sign Omega K (Omega the Oseen tensor,
    K the Hessian); Heun with the wake velocity frozen over the step:
    x' = (I - dt A + dt^2 A^2 / 2) x - dt (I - dt A / 2) B x_prev."""
    n = len(A)
    eye = np.eye(n)
    if scheme == "overdamped":
        top = np.hstack([eye - dt * A, -dt * B])
    elif scheme == "heun":
        top = np.hstack([eye - dt * A + 0.5 * dt * dt * (A @ A), -dt * (eye - 0.5 * dt * A) @ B])
    else:
        raise ParameterError(f"the lagged wake runs with the overdamped schemes only, not {scheme!r}")
    return np.vstack([top, np.hstack([eye, np.zeros((n, n))])])


def exact_wake_factor(species: Species, sign: str = "physical", scheme: str = "overdamped",
                      window: float = np.inf) -> float:
    """The lagged wake's stability limit over the free-draining one, exactly for the linearised
    particle: the largest dt at which the spectral radius of :func:`_wake_recursion` stays 1 (the
    rigid modes sit at 1; a 1e-9 margin), relative to 2 zeta / lambda_max. For Euler the first
    crossing is at z = -1, dt = 2 / lambda_max((I - s zeta Omega) K / zeta), checked on the full
    matrix just below and above it; otherwise (Heun, or when the check fails) bisection. 0 if some
    mode grows at every step (a negative wake mobility: the thesis's sign, or touching subunits,
    where the bare Oseen tensor has eigenvalues of zeta Omega below -1)."""
    key = _species_key(species) + (sign, scheme, float(window))
    if key in _WAKE_CACHE:
        return _WAKE_CACHE[key]
    K = _hessian(species)
    lam = float(np.linalg.eigvalsh(K)[-1])
    if lam <= 0:
        return 1.0
    s = 1.0 if sign == "physical" else -1.0
    # In units where zeta = 1 (the factor does not depend on the viscosity): A = K, B = s zeta Omega K.
    A = K
    B = s * (_zeta_oseen(species, window) @ K)
    free = 2.0 / lam

    def stable(dt):
        return np.abs(np.linalg.eigvals(_wake_recursion(scheme, dt, A, B))).max() <= 1.0 + 1e-9

    result = None
    if not stable(1e-6 * free):
        result = 0.0
    elif stable(free):
        result = 1.0
    elif scheme == "overdamped":
        mu = np.linalg.eigvals(A - B).real.max()
        candidate = min(free, 2.0 / mu) if mu > 0 else free
        if stable(candidate * (1 - 1e-6)) and not stable(candidate * (1 + 1e-4)):
            result = candidate * (1 - 1e-6) / free
    if result is None:
        lo, hi = 1e-6 * free, free
        for _ in range(20):
            mid = 0.5 * (lo + hi)
            lo, hi = (mid, hi) if stable(mid) else (lo, mid)
        result = lo / free
    _WAKE_CACHE[key] = result
    return result


_WAKE_CACHE: dict = {}


def _species_key(species: Species) -> tuple:
    """The same for moved and rotated copies (the wake's stability does not change under rigid
    motions): topology, moduli, radius and the subunits' distances."""
    x = np.asarray(species.positions, float)
    d = np.sqrt(((x[:, None, :] - x[None, :, :]) ** 2).sum(-1))
    return (np.round(d, 9).tobytes(), np.asarray(species.bonds).tobytes(),
            np.asarray(species.E, float).tobytes(), np.asarray(species.angles).tobytes(),
            np.asarray(species.bending_E, float).tobytes(), float(species.radius))


def wake_factor(species: Species, sign: str, scheme: str = "overdamped", window: float = np.inf) -> float:
    """Fraction of the free-draining overdamped limit that stays stable with the wake lagged one
    step behind the forces it comes from; 0 if no step is stable. ``window``: the wake's window of
    influence (only subunits closer than it couple).

    Physical sign, particles of up to :data:`WAKE_EXACT_MAX_SUBUNITS` subunits: the exact linear
    limit, :func:`exact_wake_factor` (Euler: 0.71 for the square rods of Table 5.2, whatever their
    length; Heun: 1). Larger particles, a sufficient modal bound: a mode of stiffness k and wake
    coupling g (an eigenvalue of zeta Omega) steps as x' = x - a x - a g x_prev, a = k dt / zeta
    (Euler; free-draining stable for a < 2); the Jury conditions give a < 2 / (1 - g) and a < 1 / g,
    so a < min(2 / (1 + |g_min|), 1 / g_max), taken whatever mode is stiffest (0.11 for a rod of
    20 levels, whose stiff modes in fact see g near g_min). g_min < -1 (touching subunits, e.g.
    chains of 8 or more spheres at spacing 2a) is a negative mobility: 0.
    With the thesis's sign (mobility 1 - g) modes with g < 1 need a < 1 (half the limit), and a
    mode with g > 1 has a negative mobility: it grows at any time step (returned as 0.5 all the
    same, so that the thesis's variant can be run and seen to run away).
    """
    if sign == "thesis":
        return 0.5
    if species.n_subunits <= WAKE_EXACT_MAX_SUBUNITS:
        return min(1.0, exact_wake_factor(species, sign, scheme, window))
    g_min, g_max = oseen_coupling_range(species, window)
    if g_min <= -1.0:
        return 0.0
    bound = min(2.0 / (1.0 + max(0.0, -g_min)), 1.0 / g_max if g_max > 0 else np.inf)
    return min(1.0, bound / 2.0)
