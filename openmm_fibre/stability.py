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

from .reference import _ForceField
from .species import Species

__all__ = ["max_stiffness_eigenvalue", "scheme_limit", "stable_time_step", "TimeStepError"]


class TimeStepError(ValueError):
    """A time step above the stability limit."""


def max_stiffness_eigenvalue(species: Species) -> float:
    """Largest eigenvalue of the Hessian of the bond + bending energy at the species' geometry."""
    k_bond = 0.5 * np.pi * species.radius * species.E
    k_angle = np.pi * species.radius**3 / 8.0 * species.bending_E
    ff = _ForceField(species.n_subunits, species.bonds, species.rest_lengths, k_bond,
                     species.angles, species.rest_angles, k_angle)
    x0 = np.array(species.positions, float)
    n = 3 * len(x0)
    if not (np.any(k_bond > 0) or np.any(k_angle > 0)):
        return 0.0
    # Finite-difference step on the scale of the shortest bond, so small particles work too.
    scale = float(np.min(species.rest_lengths)) if len(species.rest_lengths) else float(np.ptp(x0)) or 1.0
    h = 1e-6 * scale

    def hess_vec(v):
        dv = v.reshape(-1, 3) * h
        return (-(ff.forces(x0 + dv) - ff.forces(x0 - dv)) / (2 * h)).reshape(-1)

    if n <= 600:
        H = np.column_stack([hess_vec(e) for e in np.eye(n)])
        return float(np.linalg.eigvalsh(0.5 * (H + H.T))[-1])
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
    raise ValueError(f"unknown scheme {scheme!r}")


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
            zeta = 6.0 * np.pi * viscosity * p.radius
            cache[key] = SAFETY * scheme_limit(scheme, max_stiffness_eigenvalue(p), zeta, p.mass) * abs(rate)
        if cache[key] < best:
            best, which = cache[key], k
    return best, which


def oseen_coupling_range(species: Species) -> tuple[float, float]:
    """(smallest, largest) eigenvalue of zeta Omega over the particle's own subunits: the wake
    mobility of each mode relative to the free-draining 1/zeta (Omega the Oseen tensor of eq. 5.7
    between distinct subunits; independent of the viscosity)."""
    x = np.asarray(species.positions, float)
    n = len(x)
    if n < 2:
        return 0.0, 0.0
    d = x[:, None, :] - x[None, :, :]
    r2 = np.einsum("ijk,ijk->ij", d, d)
    np.fill_diagonal(r2, 1.0)
    r = np.sqrt(r2)
    blocks = (np.eye(3)[None, None] + d[..., :, None] * d[..., None, :] / r2[..., None, None]) \
        * (0.75 * species.radius / r)[..., None, None]            # zeta Omega = 6 pi eta a / (8 pi eta r) (I + r r)
    blocks[np.arange(n), np.arange(n)] = 0.0
    Z = blocks.transpose(0, 2, 1, 3).reshape(3 * n, 3 * n)
    if 3 * n <= 3000:
        ev = np.linalg.eigvalsh(0.5 * (Z + Z.T))
        return float(ev[0]), float(ev[-1])
    hi = spla.eigsh(Z, k=1, which="LA", return_eigenvectors=False)[0]
    lo = spla.eigsh(Z, k=1, which="SA", return_eigenvectors=False)[0]
    return float(lo), float(hi)


def wake_factor(species: Species, sign: str) -> float:
    """Fraction of the free-draining overdamped limit that stays stable with the wake lagged one
    step behind the forces it comes from.

    A mode of stiffness k and wake coupling g (an eigenvalue of zeta Omega) steps as
    x' = x - a x -+ a g x_prev, a = k dt / zeta (Euler; free-draining stable for a < 2). With the
    physical sign (mobility 1 + g) the Jury conditions give a < 2 / (1 - g) and a < 1 / g, so
    a < min(2 / (1 + |g_min|), 1 / g_max): a sufficient bound, taken whatever mode is stiffest.
    With the thesis's sign (mobility 1 - g) modes with g < 1 need a < 1 (half the limit), and a
    mode with g > 1 has a negative mobility: it grows at any time step.
    """
    g_min, g_max = oseen_coupling_range(species)
    if sign == "thesis":
        return 0.5
    bound = min(2.0 / (1.0 + max(0.0, -g_min)), 1.0 / g_max if g_max > 0 else np.inf)
    return min(1.0, bound / 2.0)
