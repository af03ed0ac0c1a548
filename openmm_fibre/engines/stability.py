"""The largest stable time step for given particles, drag, mass and scheme.

Linearised about the starting configuration, each vibration mode of a particle with stiffness
eigenvalue lambda (of the Hessian of its bond energy) obeys m x'' = -lambda x - zeta x'. A scheme
is stable for a step dt when the spectral radius of its one-step (or two-step) amplification
matrix is at most 1 for every mode 0 <= lambda <= lambda_max. We compute lambda_max per particle
from its sparse Hessian (bonds in closed form, bending joints by coloured finite differences of
the analytic forces): a dense eigensolver for small particles, the Lanczos recursion for the
largest eigenvalue alone for large ones; then the limiting dt by bisection. Bonds do not join
particles, so the limit is the smallest over particles; copies of one shape are computed once
(whatever their position, orientation, name or mass). The lagged Oseen wake couples particles:
:func:`check_wake` covers each particle's own wake and the coupling between particles.
Particles above :data:`MAX_CHECK_SUBUNITS` are refused.
"""

from __future__ import annotations

import hashlib
import logging
import sys
import time

import numpy as np
import scipy.linalg as sla
import scipy.sparse as sp
import scipy.sparse.linalg as spla

from openmm_fibre.errors import ParameterError, StabilityStop, TimeStepError
from openmm_fibre.engines.reference.engine import _ForceField
from openmm_fibre.particles.species import MAX_SUBUNITS, Species
from openmm_fibre.particles.layout import bending_stiffness, extension_stiffness, stokes_drag
from openmm_fibre.interactions.pairs import image_separations, pairs_between

__all__ = ["max_stiffness_eigenvalue", "stiffness_hessian", "scheme_limit", "stable_time_step", "TimeStepError",
           "wake_factor", "exact_wake_factor", "oseen_coupling_range", "wake_coupling_between", "wake_between_factor",
           "check_wake", "wake_check_parts", "WakeWatch", "blow_up_hint", "MAX_CHECK_SUBUNITS"]


# Particles larger than this are refused (species.MAX_SUBUNITS): the check and the run would not
# finish in reasonable time or memory. Measured on 2 busy shared cores (square rods): 2.6 s at 3,200
# subunits, 15 s at 8,000, 19 s at 40,000 (the Lanczos count varies; the cost grows about linearly).
MAX_CHECK_SUBUNITS = MAX_SUBUNITS
# Progress is reported (stderr by default) for particles at least this large.
PROGRESS_SUBUNITS = 5_000
# The dense eigensolver is exact and fast below this many degrees of freedom (above it, LAPACK on
# a busy machine took 10 s for 600; the Lanczos recursion takes milliseconds).
DENSE_MAX_DOF = 300
# Relative accuracy of the Lanczos estimate of lambda_max (well inside the 2 % margin SAFETY).
LANCZOS_RTOL = 1e-5

_LOG = logging.getLogger(__name__)


def _stderr_progress(message):
    print(f"openmm-fibre: {message}", file=sys.stderr, flush=True)


def _report(progress, message):
    _LOG.info(message)
    if progress:
        progress(message)


def _check_size(species, k=None):
    n = species.n_subunits
    if n > MAX_CHECK_SUBUNITS:
        which = f"particle {k} ({species.name})" if k is not None else f"particle {species.name!r}"
        raise ParameterError(f"{which} has {n} subunits, more than the {MAX_CHECK_SUBUNITS} the stability check "
                             "and the engines can handle in reasonable time and memory; use a smaller particle")


def _block_entries(rows, cols, blocks, n):
    """A sparse (3n x 3n) matrix from 3x3 blocks at block positions (rows, cols), summed."""
    a = np.arange(3)
    r = 3 * np.asarray(rows)[:, None, None] + a[None, :, None] + 0 * a[None, None, :]
    c = 3 * np.asarray(cols)[:, None, None] + a[None, None, :] + 0 * a[None, :, None]
    return sp.csr_matrix((np.asarray(blocks).ravel(), (r.ravel(), c.ravel())), shape=(3 * n, 3 * n))


def _bond_hessian(x, bonds, rest, k):
    """Exact Hessian of sum_b k_b (r_b - d_b)^2 / 2: per bond K = k [u u + (1 - d / r)(I - u u)]
    on the diagonal blocks of both ends and -K off the diagonal."""
    n = len(x)
    d = x[bonds[:, 1]] - x[bonds[:, 0]]
    r = np.linalg.norm(d, axis=1)
    u = d / r[:, None]
    uu = u[:, :, None] * u[:, None, :]
    K = k[:, None, None] * (uu + (1.0 - rest / r)[:, None, None] * (np.eye(3) - uu))
    i, j = bonds[:, 0], bonds[:, 1]
    return _block_entries(np.r_[i, j, i, j], np.r_[i, j, j, i], np.concatenate([K, K, -K, -K]), n)


def _greedy_colouring(S):
    """Colours of the nodes of the symmetric pattern S such that no two nodes of one colour share
    a neighbour in S (S includes the diagonal): a colouring of S^2, greedy in index order."""
    S2 = (S @ S).tocsr()
    n = S2.shape[0]
    colour = np.full(n, -1)
    for i in range(n):
        used = set(colour[S2.indices[S2.indptr[i]:S2.indptr[i + 1]]].tolist())
        c = 0
        while c in used:
            c += 1
        colour[i] = c
    return colour


def _bending_hessian(species, x):
    """Hessian of the bending energy by central differences of its analytic forces, all columns
    of one colour at once (no two subunits of a colour share a bending joint's neighbourhood)."""
    n = len(x)
    k_angle = bending_stiffness(species.radius, species.bending_E)
    keep = k_angle > 0
    ang = species.angles[keep]
    ff = _ForceField(n, np.zeros((0, 2), int), np.zeros(0), np.zeros(0), ang, species.rest_angles[keep], k_angle[keep])
    pairs = np.concatenate([np.column_stack([ang[:, p], ang[:, q]]) for p in range(3) for q in range(3)])
    S = sp.csr_matrix((np.ones(len(pairs)), (pairs[:, 0], pairs[:, 1])), shape=(n, n))
    S.data[:] = 1.0
    S = S.tocoo()
    si, sj = S.row, S.col
    colour = _greedy_colouring(S.tocsr())
    lengths = np.linalg.norm(x[ang[:, 0]] - x[ang[:, 1]], axis=1)
    h = 1e-6 * float(lengths.min())
    rows, cols, vals = [], [], []
    for c in range(colour.max() + 1):
        nodes = np.flatnonzero(colour == c)
        mask = colour[sj] == c
        for dim in range(3):
            dx = np.zeros_like(x)
            dx[nodes, dim] = h
            col = -(ff.forces(x + dx) - ff.forces(x - dx)) / (2 * h)
            for a in range(3):
                rows.append(3 * si[mask] + a)
                cols.append(3 * sj[mask] + dim)
                vals.append(col[si[mask], a])
    H = sp.csr_matrix((np.concatenate(vals), (np.concatenate(rows), np.concatenate(cols))), shape=(3 * n, 3 * n))
    return 0.5 * (H + H.T)


def stiffness_hessian(species: Species):
    """The Hessian of the bond + bending energy at the species' geometry, sparse (3n x 3n, CSR).

    Bonds exactly (closed form); bending joints by central differences of their analytic forces,
    several subunits at once (a distance-2 colouring of the joints' graph), so the cost grows
    linearly with the particle instead of with its square.
    """
    x = np.array(species.positions, float)
    x = x - x.mean(axis=0)  # small coordinates: less round-off in the differences
    n = len(x)
    H = sp.csr_matrix((3 * n, 3 * n))
    k_bond = extension_stiffness(species.radius, species.E)
    if len(species.bonds):
        H = H + _bond_hessian(x, species.bonds, species.rest_lengths, k_bond)
    if len(species.angles) and np.any(species.bending_E > 0):
        H = H + _bending_hessian(species, x)
    return H.tocsr()


def _hessian(species: Species) -> np.ndarray:
    """The stiffness Hessian as a dense array (small particles: the wake's exact analysis)."""
    return stiffness_hessian(species).toarray()


def _lanczos_max(H, rtol=LANCZOS_RTOL, max_iter=5000):
    """Largest eigenvalue of the symmetric H by the Lanczos recursion (no reorthogonalisation: the
    extreme Ritz value converges all the same). The Ritz value rises towards lambda_max; where the
    top of the spectrum is a dense band (long periodic frames) it converges as 1 / k^2, so the
    remaining error is about k (theta_k - theta_{k-10}) / 20; twice that is added, so that the
    estimate tends to err on the high side (a smaller time step). It stops when that correction
    is below ``rtol`` theta."""
    n = H.shape[0]
    q = np.random.default_rng(12345).normal(size=n)
    q /= np.linalg.norm(q)
    q_prev = np.zeros(n)
    alpha, beta = [], []
    b = 0.0
    theta_old, theta = None, 0.0
    for k in range(1, max_iter + 1):
        w = H @ q - b * q_prev
        a = float(q @ w)
        w -= a * q
        alpha.append(a)
        b = float(np.linalg.norm(w))
        if k % 10 == 0 or b <= 1e-14 * abs(a) or k == max_iter:
            vals, vecs = sla.eigh_tridiagonal(np.array(alpha), np.array(beta), select="i", select_range=(k - 1, k - 1))
            theta = float(vals[0])
            residual = abs(b * vecs[-1, 0])
            if residual <= 1e-12 * abs(theta) or b <= 1e-14 * abs(a):
                return theta
            if theta_old is not None:
                rest = k * max(theta - theta_old, 0.0) / 10.0
                if rest <= rtol * abs(theta) or k == max_iter:
                    return theta + min(rest, residual)
            theta_old = theta
        beta.append(b)
        q_prev, q = q, w / b
    return theta


class _ShapeCache:
    """Values that depend on a particle's shape and bonds but not on where it is or how it is
    turned (or mirrored): the stiffness spectrum, the wake's stability factor.

    Entries are keyed by the topology, moduli, rest values and radius (a hash); within a key the
    subunit positions are compared after the best orthogonal superposition (Procrustes), so a moved,
    rotated or mirrored copy of a species finds its value in O(n). Name and mass are not part of
    the key: the stiffness does not depend on them.
    """

    def __init__(self):
        self._entries = {}

    @staticmethod
    def _key(species, extra):
        h = hashlib.sha1()
        for a in (species.bonds, species.E, species.rest_lengths, species.angles, species.bending_E,
                  species.rest_angles):
            h.update(np.ascontiguousarray(a).tobytes())
            h.update(b"|")
        return (species.n_subunits, float(species.radius), h.hexdigest()) + tuple(extra)

    @staticmethod
    def _centred(species):
        x = np.asarray(species.positions, float)
        return x - x.mean(axis=0)

    def get(self, species, extra=()):
        x = self._centred(species)
        scale = max(1.0, float(np.abs(x).max()))
        for ref, value in self._entries.get(self._key(species, extra), []):
            u, _, vt = np.linalg.svd(ref.T @ x)
            if np.abs(ref @ (u @ vt) - x).max() <= 1e-9 * scale:
                return value
        return None

    def put(self, species, value, extra=()):
        self._entries.setdefault(self._key(species, extra), []).append((self._centred(species), value))
        return value

    def clear(self):
        self._entries.clear()


_SHAPES = _ShapeCache()


def max_stiffness_eigenvalue(species: Species, progress=None) -> float:
    """Largest eigenvalue of the Hessian of the bond + bending energy at the species' geometry.

    Computed once per shape (:class:`_ShapeCache`: copies that differ only in position,
    orientation, name or mass share it). The sparse Hessian (:func:`stiffness_hessian`) goes to a
    dense eigensolver up to :data:`DENSE_MAX_DOF` degrees of freedom, else to the Lanczos recursion
    for the largest eigenvalue alone (relative accuracy about :data:`LANCZOS_RTOL`).
    ``progress``: a callable taking one line of text, told when a large particle starts and ends.
    """
    cached = _SHAPES.get(species, ("lambda_max",))
    if cached is not None:
        return cached
    _check_size(species)
    n = 3 * species.n_subunits
    big = species.n_subunits >= PROGRESS_SUBUNITS
    t0 = time.perf_counter()
    if big:
        _report(progress, f"stability check: stiffness of {species.name} ({species.n_subunits} subunits)...")
    H = stiffness_hessian(species)
    if H.nnz == 0:
        lam = 0.0
    elif n <= DENSE_MAX_DOF:
        lam = float(np.linalg.eigvalsh(H.toarray())[-1])
    else:
        lam = _lanczos_max(H)
    if big:
        _report(progress, f"stability check: largest stiffness eigenvalue of {species.name} {lam:.6g} "
                          f"({time.perf_counter() - t0:.1f} s)")
    return _SHAPES.put(species, lam, ("lambda_max",))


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


def stable_time_step(particles, viscosity, scheme, rate=1.0, progress=_stderr_progress) -> tuple[float, int]:
    """The largest stable strain step for these particles at this flow rate (with a 2 % margin
    below the linear limit), and the index of the limiting particle.

    The stiffness lambda_max depends only on a particle's shape, bonds, moduli and radius, and is
    computed once for all copies of a shape (:func:`max_stiffness_eigenvalue`); the scheme's limit
    then uses each particle's own drag and mass. ``progress``: a callable taking one line of text
    (default: stderr), told about particles of :data:`PROGRESS_SUBUNITS` subunits or more; None
    for silence.
    """
    limits = {}
    best, which = np.inf, -1
    for k, p in enumerate(particles):
        _check_size(p, k)
        lam = max_stiffness_eigenvalue(p, progress)
        zeta = float(stokes_drag(viscosity, p.radius))
        key = (lam, zeta, float(p.mass))
        if key not in limits:
            limits[key] = SAFETY * scheme_limit(scheme, lam, zeta, p.mass) * abs(rate)
        if limits[key] < best:
            best, which = limits[key], k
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
    extra = ("wake", sign, scheme, float(window))
    cached = _SHAPES.get(species, extra)
    if cached is not None:
        return cached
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
    return _SHAPES.put(species, result, extra)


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
    if species.n_subunits > WAKE_COUPLING_MAX_SUBUNITS:
        raise TimeStepError(f"the Oseen wake of particle {species.name!r} ({species.n_subunits} subunits) cannot be "
                            f"checked: at most {WAKE_COUPLING_MAX_SUBUNITS} subunits (the check needs its dense Oseen "
                            "matrix); use a smaller particle, or wake = false")
    if species.n_subunits <= WAKE_EXACT_MAX_SUBUNITS:
        return min(1.0, exact_wake_factor(species, sign, scheme, window))
    g_min, g_max = oseen_coupling_range(species, window)
    if g_min <= -1.0:
        return 0.0
    bound = min(2.0 / (1.0 + max(0.0, -g_min)), 1.0 / g_max if g_max > 0 else np.inf)
    return min(1.0, bound / 2.0)


# The coupling between particles is computed from the dense matrix of all subunits (every pair
# and periodic image within the window): refused above this many subunits (a 3N x 3N matrix).
WAKE_COUPLING_MAX_SUBUNITS = 2000


def wake_coupling_between(layout, interactions, cell=None, shear=0.0) -> tuple[float, float]:
    """(smallest, largest) eigenvalue of the lagged wake's coupling between particles: zeta Omega
    over every pair of subunits of different particles, and every periodic image (of any subunit
    but itself), within the window of influence, as :func:`~openmm_fibre.interactions.pairs.oseen_velocity`
    sums them. Symmetrised as sqrt(zeta_i zeta_j) Omega_ij, which has the eigenvalues of zeta Omega.

    A point force q_j of another particle's subunit moves subunit i by Omega_ij q_j one step
    later; summed over the subunits within the window this is the gain of the wake's feedback
    between particles. Only the modes that bonds can push feed it (the point forces are bond
    forces, which do not move a particle as a rigid body), so the eigenvalues are those over the
    subunit motions orthogonal to every particle's rigid-body motions (a sphere has none left).
    (With lubrication the squeeze forces are point forces too; their feedback is the separate,
    dt-independent :func:`lubrication_wake_gain`.)
    An eigenvalue below -1 is then a negative mobility of a stiff mode: with x' = x - a x - a g x_prev
    (a = k dt / zeta) the root 1 - a (1 + g) exceeds 1 at every time step, as touching subunits of
    one particle give (:func:`oseen_coupling_range`).
    """
    x = np.asarray(layout.positions, float)
    n = len(x)
    if _windowed(interactions, cell):
        return _coupling_by_cluster(layout, interactions, cell, shear)
    if n > WAKE_COUPLING_MAX_SUBUNITS:
        raise TimeStepError(f"the Oseen wake between particles cannot be checked for {n} subunits (at most "
                            f"{WAKE_COUPLING_MAX_SUBUNITS}: the check needs their dense coupling matrix); use fewer "
                            "subunits, or wake = false")
    return _coupling_dense(x, np.asarray(layout.particle_of), np.asarray(layout.radius, float), layout.offsets,
                           interactions, cell, shear)


def _windowed(interactions, cell):
    """Whether the window of influence is finite and under half the cell's smallest edge: then
    only the nearest image of a subunit can lie within it (a non-zero vector of the sheared lattice
    is at least the smallest edge long), so the coupling comes from the pairs within the window."""
    w = float(interactions.wake_window)
    return np.isfinite(w) and (cell is None or w < 0.5 * min(cell.size))


def _coupling_by_cluster(layout, interactions, cell, shear):
    """:func:`wake_coupling_between` for a window under half the cell (:func:`_windowed`): the pairs
    of subunits of different particles within the window (nearest images), and one dense
    eigenproblem per cluster of particles they join. Exact: the coupling matrix and the rigid-mode
    projection are block-diagonal over the clusters, and a particle that couples to none adds the
    eigenvalue 0 (where it has flexible modes). Measured on the 736 subunits of the phi = 0.08
    suspension (2 busy cores): milliseconds where the dense matrix took 4 to 30 s."""
    from scipy.sparse.csgraph import connected_components

    x = np.asarray(layout.positions, float)
    bodies = np.asarray(layout.particle_of)
    radius = np.asarray(layout.radius, float)
    offsets = np.asarray(layout.offsets)
    i, j, d = pairs_between(x, bodies, float(interactions.wake_window), cell, shear)
    if not len(i):
        return 0.0, 0.0
    if 3 * len(x) > COUPLING_DENSE_MAX_DOF:
        return _coupling_sparse(x, radius, offsets, i, j, d)
    P = len(offsets) - 1
    graph = sp.coo_matrix((np.ones(len(i)), (bodies[i], bodies[j])), shape=(P, P))
    _, label = connected_components(graph, directed=False)
    coupled = np.zeros(P, bool)
    coupled[bodies[i]] = True
    lo, hi = np.inf, -np.inf
    for c in np.unique(label[coupled]):
        members = np.flatnonzero(label == c)
        idx = np.concatenate([np.arange(offsets[k], offsets[k + 1]) for k in members])
        if len(idx) > WAKE_COUPLING_MAX_SUBUNITS:
            raise TimeStepError(f"the Oseen wake between particles cannot be checked: {len(members)} particles "
                                f"({len(idx)} subunits) are joined by pairs within the window of influence, more "
                                f"than the {WAKE_COUPLING_MAX_SUBUNITS} subunits its dense coupling matrix can take; "
                                "use a smaller wake_window, fewer subunits, or wake = false")
        sub_offsets = np.concatenate([[0], np.cumsum(offsets[members + 1] - offsets[members])])
        l, h = _coupling_dense(x[idx], bodies[idx], radius[idx], sub_offsets, interactions, cell, shear)
        lo, hi = min(lo, l), max(hi, h)
    sizes = np.diff(offsets)
    if np.any(~coupled & (sizes > 1)):   # particles coupled to none: their flexible modes see 0
        lo, hi = min(lo, 0.0), max(hi, 0.0)
    return float(lo), float(hi)


def _one_blas_thread():
    """A context with BLAS on one thread (threadpoolctl, where installed; otherwise as it is)."""
    try:
        from threadpoolctl import threadpool_limits
    except ImportError:
        import contextlib

        return contextlib.nullcontext()
    return threadpool_limits(1, user_api="blas")


def _coupling_sparse(x, radius, offsets, i, j, d):
    """The windowed coupling of many subunits by the Lanczos recursion (ARPACK) on the sparse matrix
    of the pairs and the rigid-mode projection as an operator: Q M Q + 3 top R R^T, R the (3N, r)
    rigid modes, each product O(pairs + N r). The same eigenvalues as the dense clusters (to the
    ARPACK tolerance, 1e-10); 0.2 to 0.3 s where their dense eigenproblems took 4 to 8 s at
    phi = 0.08 (2 busy cores)."""
    n = len(x)
    r = np.linalg.norm(d, axis=1)
    u = d / r[:, None]
    w = 0.75 * np.sqrt(radius[i] * radius[j]) / r
    blocks = w[:, None, None] * (np.eye(3) + u[:, :, None] * u[:, None, :])
    M = _block_entries(i, j, blocks, n)
    M = (M + M.T).tocsr()
    R = _rigid_modes(x, offsets)
    top = float(abs(M).sum(axis=1).max()) + 1.0

    def qmq(v):
        v = np.asarray(v).ravel()
        pv = v - R @ (R.T @ v)
        mv = M @ pv
        return mv - R @ (R.T @ mv) + 3.0 * top * (R @ (R.T @ v))

    op = spla.LinearOperator((3 * n, 3 * n), matvec=qmq, dtype=float)
    try:
        # A Krylov space of 20 (ARPACK's default for one eigenvalue, 3, took 5 times as long), and
        # one BLAS thread: the products are small, and threads on busy cores made them 10 times slower.
        with _one_blas_thread():
            lo = float(spla.eigsh(op, k=1, which="SA", ncv=20, tol=1e-10, return_eigenvectors=False)[0])
            hi = float(spla.eigsh(M, k=1, which="LA", ncv=20, tol=1e-10, return_eigenvectors=False)[0])
    except spla.ArpackNoConvergence:
        Md = M.toarray()
        lo = _extreme(Md - Md @ R @ R.T - R @ (R.T @ Md) + R @ (R.T @ Md @ R) @ R.T + 3.0 * top * (R @ R.T), "SA")
        hi = _extreme(Md, "LA")
    return lo, hi


def _coupling_dense(x, bodies, radius, offsets, interactions, cell, shear):
    """:func:`wake_coupling_between` from the dense matrix of all the subunits x (every pair and
    periodic image within the window)."""
    n = len(x)
    M = _wake_matrix(x, bodies, radius, interactions, cell, shear, between_only=True)
    if not np.any(M):
        return 0.0, 0.0
    R = _rigid_modes(x, offsets)
    if R.shape[1] >= 3 * n:
        return 0.0, 0.0
    # Q M Q on the flexible modes; the rigid ones are lifted far above the spectrum.
    MR = M @ R
    QMQ = M - MR @ R.T - R @ MR.T + R @ (R.T @ MR) @ R.T
    top = float(np.abs(M).sum(axis=1).max()) + 1.0
    QMQ += 3.0 * top * (R @ R.T)
    return _extreme(QMQ, "SA"), _extreme(M, "LA")


# Above this many degrees of freedom the extreme eigenvalues of the coupling come from the Lanczos
# recursion (ARPACK) instead of LAPACK: for the 2208 of the phi = 0.08 suspension without a
# window, 1.8 s instead of 22 s on 2 busy cores, the same to 10 digits.
COUPLING_DENSE_MAX_DOF = 1500


def _extreme(A, which):
    """The smallest ("SA") or largest ("LA") eigenvalue of the symmetric matrix A."""
    m = A.shape[0]
    if m > COUPLING_DENSE_MAX_DOF:
        try:
            return float(spla.eigsh(A, k=1, which=which, ncv=20, tol=1e-10, return_eigenvectors=False)[0])
        except spla.ArpackNoConvergence:
            pass
    k = 0 if which == "SA" else m - 1
    return float(sla.eigh(A, eigvals_only=True, subset_by_index=[k, k])[0])


def _rigid_modes(x, offsets):
    """(3N, r) orthonormal columns spanning every particle's rigid translations and rotations."""
    n = len(x)
    cols = []
    for a, b in zip(offsets[:-1], offsets[1:]):
        r = x[a:b] - x[a:b].mean(axis=0)
        m = b - a
        basis = np.zeros((3 * n, 6))
        for d in range(3):
            e = np.zeros(3)
            e[d] = 1.0
            t = np.zeros((m, 3))
            t[:] = e
            basis[3 * a:3 * b, d] = t.ravel()
            basis[3 * a:3 * b, 3 + d] = np.cross(e, r).ravel()
        u, sv, _ = np.linalg.svd(basis[3 * a:3 * b], full_matrices=False)
        keep = sv > 1e-9 * max(1.0, sv.max())
        block = np.zeros((3 * n, int(keep.sum())))
        block[3 * a:3 * b] = u[:, keep]
        cols.append(block)
    return np.hstack(cols)


def wake_between_factor(g_min: float) -> float:
    """The fraction of the free-draining limit that the wake's coupling between particles
    allows, from the smallest eigenvalue g_min of that coupling (:func:`wake_coupling_between`):
    the modal bound of :func:`wake_factor`, a mode stepping as x' = x - a x - a g x_prev being
    stable for a < 2 / (1 + |g|) when g < 0, i.e. 1 / (1 + |g_min|) of a < 2; 0 for g_min <= -1
    (a negative mobility: unstable at every step). The bound's other half, a < 1 / g for g > 0,
    is not applied between particles: its large positive couplings (hundreds, summed over a
    periodic lattice) belong to collective motions of many particles, which bonds do not stiffen.
    """
    if g_min <= -1.0:
        return 0.0
    return 1.0 / (1.0 + max(0.0, -g_min))


def check_wake(particles, layout, interactions, scheme, cell=None):
    """(factor, particle index) of the lagged wake's stability: the smallest over each
    particle's own wake (:func:`wake_factor`) and the coupling between particles and periodic
    images (:func:`wake_between_factor`); the index is -1 when the coupling between particles
    limits. Raises :class:`TimeStepError` where no time step is stable, naming the cause.

    This is the configuration given (a run's start); during a run :class:`WakeWatch` re-checks
    the coupling between particles as they come close."""
    factor, kw, _, _ = wake_check_parts(particles, layout, interactions, scheme, cell)
    return factor, kw


def wake_check_parts(particles, layout, interactions, scheme, cell=None):
    """:func:`check_wake` and its parts: (factor, index, own factor, g_min between particles or
    None where the coupling between particles is not checked)."""
    own = interactions.wake_window if interactions.wake_same_particle else 0.0
    factors = [wake_factor(p, interactions.wake_sign, scheme, own) for p in particles]
    kw = int(np.argmin(factors))
    if factors[kw] <= 0:
        g_min = oseen_coupling_range(particles[kw], own)[0]
        why = (f"between its nearby subunits the point-force Oseen tensor has a negative mobility (smallest "
               f"eigenvalue of zeta Omega {g_min:.3f}, below -1)" if g_min <= -1 else
               f"its linearised two-step recursion has a growing mode (smallest eigenvalue of zeta Omega "
               f"{g_min:.3f})")
        raise TimeStepError(
            f"the Oseen wake makes particle {kw} ({particles[kw].name}) unstable at any time step: "
            f"{why}, so one of its modes grows whatever dt. Subunits at centre distances of about 3a or "
            "more avoid it (e.g. chain spacing = 3); there is no Rotne-Prager regularisation here")
    factor = own_factor = factors[kw]
    g_min = None
    if couples_between(particles, interactions, cell):
        g_min, _ = wake_coupling_between(layout, interactions, cell)
        between = wake_between_factor(g_min)
        if between <= 0:
            raise TimeStepError(
                f"the Oseen wake's coupling between particles makes this run unstable at any time step: over the "
                f"subunits of different particles (and periodic images) within the window of influence "
                f"({interactions.wake_window:g}), zeta Omega has the eigenvalue {g_min:.3f}, below -1 (a negative "
                "mobility: the lagged wake of nearby particles feeds back with a gain above 1). Use a smaller "
                "wake_window, a more dilute suspension, or wake = false")
        if between < factor:
            factor, kw = between, -1
    if interactions.lubrication and (len(particles) > 1 or cell is not None):
        gain, i, j, gap = lubrication_wake_gain(layout.positions, layout.particle_of, layout.radius, interactions, cell)
        if gain > 1:
            raise TimeStepError(f"{_lubrication_wake_why(gain, i, j, gap, np.asarray(layout.particle_of))}. "
                                f"{_lubrication_wake_cure(interactions)}")
    return factor, kw, own_factor, g_min


def lubrication_wake_gain(x, bodies, radius, interactions, cell=None, shear=0.0):
    """(gain, i, j, gap) of the lagged wake fed back through lubrication: the largest factor by
    which a wake disturbance grows per step, whatever dt, and the closest lubricated pair.

    Near contact the squeeze resistance C between subunits of different particles all but cancels
    the relative velocity the wake imposes along their line of centres; the squeeze force that does
    it, -C (Z + C)^-1 Z w, is part of the point forces that make the next step's wake. Linearised,
    the wake maps onto itself as w' = -sign Omega C (Z + C)^-1 Z w (Z the drags, sign +1 for the
    physical wake): its growth factor is the spectral radius of that map, the extreme eigenvalue of
    P^1/2 (Z^1/2 Omega Z^1/2) P^1/2 with P = C'(I + C')^-1, C' = Z^-1/2 C Z^-1/2 (eigenvalues in
    [0, 1): 1 for a locked pair). Only the subunits of lubricated pairs enter. Omega sums what the
    wake sums: every other subunit (of the same particle too where the wake includes it) and the
    periodic images within the window. A gain above 1 grows at any time step.

    Measured (tests/test_stability.py): two tilted 3-subunit rods side by side at gap 0.02, sheared
    together, gain 0.79 with the particles' own wake (stable) and 1.40 without it (the pair was
    thrown 1.5 apart within 0.1 strain); the phi = 0.08 suspension with a window of 2.5 and no
    own-particle wake, 0.82 at the start, 0.95 at strain 0.16 and 1.03 at 0.18, where its bonds
    began to stretch (59 % at 0.2).
    """
    x, bodies, radius = np.asarray(x, float), np.asarray(bodies), np.asarray(radius, float)
    none = (0.0, -1, -1, np.inf)
    if not (interactions.lubrication and interactions.wake) or len(x) < 2:
        return none
    cut = float(interactions.cutoff)
    i, j, d = pairs_between(x, bodies, 2 * float(radius.max()) + cut, cell, shear)
    r = np.linalg.norm(d, axis=1)
    gap = r - radius[i] - radius[j]
    near = gap <= cut
    if not np.any(near):
        return none
    i, j, u, gap = i[near], j[near], d[near] / r[near, None], gap[near]
    a = 2 * radius[i] * radius[j] / (radius[i] + radius[j])
    shift = 1.0 / cut if interactions.form == "shifted" else 0.0
    c = 3 * np.pi * a * a * (1.0 / np.maximum(gap, float(interactions.contact_gap)) - shift)   # (eta cancels)
    S, local = np.unique(np.r_[i, j], return_inverse=True)
    li, lj = local[:len(i)], local[len(i):]
    m = len(S)
    zeta = 6 * np.pi * radius[S]
    E = np.zeros((3 * m, len(i)))
    for k in range(3):
        E[3 * li + k, np.arange(len(i))] = u[:, k] / np.sqrt(zeta[li])
        E[3 * lj + k, np.arange(len(i))] = -u[:, k] / np.sqrt(zeta[lj])
    lam, V = np.linalg.eigh((E * c) @ E.T)
    lam = np.clip(lam, 0.0, None)
    half = V * np.sqrt(lam / (1.0 + lam))
    M = _wake_matrix(x[S], bodies[S], radius[S], interactions, cell, shear)
    g = np.linalg.eigvalsh(half.T @ M @ half)
    gain = float(-g[0] if interactions.wake_sign == "physical" else g[-1])
    k = int(np.argmin(gap))
    return gain, int(i[k]), int(j[k]), float(gap[k])


def _wake_matrix(x, bodies, radius, interactions, cell, shear, between_only=False):
    """sqrt(zeta_i zeta_j) Omega_ij (3n, 3n) over the pairs the wake sums among the subunits x:
    every other subunit (of another particle, or of the same one where the wake includes it and
    not ``between_only``) and every periodic image within the window."""
    n = len(x)
    a = np.sqrt(radius)
    d0, shifts = image_separations(x, cell, shear, interactions.wake_layers)
    excluded = np.eye(n, dtype=bool)
    if between_only or not interactions.wake_same_particle:
        excluded |= bodies[:, None] == bodies[None, :]
    window2 = float(interactions.wake_window) ** 2
    M = np.zeros((n, n, 3, 3))
    for s in shifts:
        d = d0 + s
        r2 = np.einsum("ijk,ijk->ij", d, d)
        skip = (excluded if not np.any(s) else (r2 == 0)) | (r2 > window2)
        r2 = np.where(skip, 1.0, r2)
        w = np.where(skip, 0.0, 0.75 * a[:, None] * a[None, :] / np.sqrt(r2))
        M += w[..., None, None] * (np.eye(3) + d[..., :, None] * d[..., None, :] / r2[..., None, None])
    M = M.transpose(0, 2, 1, 3).reshape(3 * n, 3 * n)
    return 0.5 * (M + M.T)


def _lubrication_wake_why(gain, i, j, gap, bodies):
    return (f"the Oseen wake feeds back through lubrication between particles in near contact (closest: "
            f"subunits {i} and {j} of particles {int(bodies[i])} and {int(bodies[j])}, gap {gap:.3g}): the squeeze "
            f"force cancels the relative velocity the wake imposes and becomes the next step's wake source, a "
            f"growth of {gain:.3f} per step, above 1, at any time step (stability.lubrication_wake_gain)")


def _lubrication_wake_cure(interactions):
    same = "" if interactions.wake_same_particle else "wake_same_particle = true (it can lower the gain), "
    return (f"Use {same}a smaller wake_window (now {interactions.wake_window:g}), a more dilute suspension, or "
            "wake = false")


def couples_between(particles, interactions, cell=None) -> bool:
    """Whether the wake's coupling between particles (or periodic images) is checked."""
    return interactions.wake_sign == "physical" and (len(particles) > 1 or cell is not None)


# The run-time re-check of the wake's coupling between particles (WakeWatch). The positions are
# screened every WAKE_SCREEN_STRAIN of strain (a state read and the pairs within the window: a few
# milliseconds for the 736 subunits at phi = 0.08). With a finite window each screen bounds the
# coupling from below (Gershgorin; Weyl from the last eigenproblem) and solves the eigenproblem
# only where neither bound vouches for dt, and at least every WAKE_RECHECK_STRAIN while the bounds
# lean on it. Without a window every pair couples: the eigenproblem (the dense matrix) is solved
# when a pair of subunits of different particles closer than WAKE_SCREEN_GAP came WAKE_APPROACH
# (relatively) closer than at the last solve or entered that range, and every WAKE_RECHECK_STRAIN.
WAKE_SCREEN_STRAIN = 0.005
WAKE_APPROACH = 0.02
WAKE_RECHECK_STRAIN = 0.5
WAKE_SCREEN_GAP = 1.0


class WakeWatch:
    """Re-checks the lagged wake's coupling between particles during a run.

    :func:`check_wake` vouches for the start only; as particles approach, the coupling between
    them grows (g_min of :func:`wake_coupling_between` falls) and the step it allows with it.
    :meth:`screen` is given the positions every :attr:`steps` steps (by
    :meth:`FibreSimulation.step`; the engine steps in between without Python work).

    With a finite window (:func:`_windowed`) the coupling is a sum of 3x3 blocks
    B_ij = 0.75 sqrt(a_i a_j) / r (I + u u) over the pairs within it, and g_min is at least the
    smallest eigenvalue of that matrix, so at least -max_i sum_j |B_ij| (Gershgorin, |B_ij| = 1.5
    sqrt(a_i a_j) / r), and at least g_ref - max_i sum_j |B_ij - B_ij,ref| (Weyl: the change since
    the configuration of the last eigenproblem, pairs that entered or left included). A screen
    where either bound keeps dt within the limit costs no eigenproblem; otherwise (and when the
    last one is WAKE_RECHECK_STRAIN old) it is solved. A step above the new limit raises
    :class:`StabilityStop` before the run diverges.
    """

    def __init__(self, layout, interactions, cell, dt, free_time_limit, own_factor, g_min, x=None, shear=0.0):
        self.layout, self.interactions, self.cell = layout, interactions, cell
        self.dt = float(dt)
        self.free_time_limit = float(free_time_limit)   # the limit in time units without the wake
        self.own_factor = float(own_factor)
        self.g_start = self.g_last = float(g_min)
        self.steps = max(1, int(round(WAKE_SCREEN_STRAIN / self.dt)))
        self.windowed = _windowed(interactions, cell)
        self.bodies = np.asarray(layout.particle_of)
        self.radius = np.asarray(layout.radius, float)
        self.reach = (float(interactions.wake_window) if self.windowed else
                      2 * float(self.radius.max()) + WAKE_SCREEN_GAP)
        self.screens = 0
        self.lubrication_gain = 0.0   # the largest lubrication_wake_gain screened (lubrication on)
        self.checks = 0          # screens that had to bound or solve (did not pass on the Gershgorin bound)
        self.solves = 0          # eigenproblems solved
        self.screen_seconds = 0.0   # all of the screening, eigenproblems included
        self.solve_seconds = 0.0
        x = np.asarray(layout.positions if x is None else x, float)
        self._reference(self._pairs(x, shear), 0.0, self.g_start)

    def _pairs(self, x, shear):
        """(keys, i, j, r, blocks) of the pairs of different particles within reach."""
        n = len(x)
        i, j, d = pairs_between(x, self.bodies, self.reach, self.cell, shear)
        r = np.linalg.norm(d, axis=1)
        u = d / np.where(r > 0, r, 1.0)[:, None]
        w = 0.75 * np.sqrt(self.radius[i] * self.radius[j]) / np.where(r > 0, r, np.inf)
        blocks = w[:, None, None] * (np.eye(3) + u[:, :, None] * u[:, None, :])
        return i * n + j, i, j, r, blocks

    def _reference(self, pairs, strain, g):
        self.ref_pairs, self.ref_strain, self.g_last = pairs, strain, g

    def limit(self, g_min) -> float:
        """The time-step limit (time units) at this coupling between particles."""
        return self.free_time_limit * min(self.own_factor, wake_between_factor(g_min))

    def _rows(self, i, j, w, n):
        return np.bincount(np.r_[i, j], np.r_[w, w], minlength=n) if len(i) else np.zeros(1)

    def _change(self, now, n):
        """max_i sum_j |B_ij - B_ij,ref| (Frobenius norms, over the pairs of either)."""
        k1, i1, j1, _, b1 = now
        k0, i0, j0, _, b0 = self.ref_pairs
        both, a1, a0 = np.intersect1d(k1, k0, assume_unique=True, return_indices=True)
        diff = np.linalg.norm(b1[a1] - b0[a0], axis=(1, 2))
        only1 = np.setdiff1d(np.arange(len(k1)), a1, assume_unique=True)
        only0 = np.setdiff1d(np.arange(len(k0)), a0, assume_unique=True)
        norms1 = np.linalg.norm(b1[only1], axis=(1, 2))
        norms0 = np.linalg.norm(b0[only0], axis=(1, 2))
        return float(self._rows(np.r_[i1[a1], i1[only1], i0[only0]], np.r_[j1[a1], j1[only1], j0[only0]],
                                np.r_[diff, norms1, norms0], n).max())

    def screen(self, x, strain, shear, rate):
        """Look at the positions after a stretch of steps: vouch for the step or solve."""
        t0 = time.perf_counter()
        try:
            x = np.asarray(x, float)
            if not np.all(np.isfinite(x)):
                return   # diverged already: the run's own checks report it
            self.screens += 1
            if self.interactions.lubrication:
                gain, i, j, gap = lubrication_wake_gain(x, self.bodies, self.radius, self.interactions, self.cell,
                                                        shear)
                self.lubrication_gain = max(self.lubrication_gain, gain)
                if gain > 1:
                    raise StabilityStop(f"run stopped at strain {strain:.6g} before it would blow up: "
                                        f"{_lubrication_wake_why(gain, i, j, gap, self.bodies)}. "
                                        f"{_lubrication_wake_cure(self.interactions)}")
            step = self.dt / abs(rate)
            now = self._pairs(x, shear)
            fresh = abs(strain - self.ref_strain) < WAKE_RECHECK_STRAIN
            if self.windowed:
                _, i, j, r, _ = now
                if step <= self.limit(-float(self._rows(i, j, 1.5 * np.sqrt(self.radius[i] * self.radius[j]) / r,
                                                        len(x)).max())):
                    return
                self.checks += 1
                if fresh and step <= self.limit(self.g_last - self._change(now, len(x))):
                    return
            else:
                k1, _, _, r1, _ = now
                k0, _, _, r0, _ = self.ref_pairs
                _, a1, a0 = np.intersect1d(k1, k0, assume_unique=True, return_indices=True)
                if fresh and len(a1) == len(k1) and np.all(r1[a1] >= (1.0 - WAKE_APPROACH) * r0[a0]):
                    return
                self.checks += 1
            g = self._solve(x, shear)
            self._reference(now, strain, g)
            limit = self.limit(g)
            if step > limit:
                raise StabilityStop(self._message(strain, g, limit * abs(rate), now))
        finally:
            self.screen_seconds += time.perf_counter() - t0

    def _solve(self, x, shear):
        import dataclasses

        t0 = time.perf_counter()
        self.solves += 1
        try:
            g = wake_coupling_between(dataclasses.replace(self.layout, positions=x), self.interactions, self.cell,
                                      shear)[0]
        except TimeStepError as e:   # what the check cannot vouch for stops the run, frames kept
            raise StabilityStop(f"run stopped: {e}") from None
        finally:
            self.solve_seconds += time.perf_counter() - t0
        _LOG.info("wake coupling between particles re-checked: g_min %.4f (%.2f s)", g, time.perf_counter() - t0)
        return g

    def _message(self, strain, g, limit, pairs):
        _, i, j, r, _ = pairs
        where = ""
        if len(i):
            k = int(np.argmin(r))
            where = (f" (closest: subunits {int(i[k])} and {int(j[k])} of particles {int(self.bodies[i[k]])} and "
                     f"{int(self.bodies[j[k]])}, {float(r[k]):.4g} apart)")
        head = (f"run stopped at strain {strain:.6g} before it would blow up: the Oseen wake's coupling between "
                f"particles that came close{where} has grown to a smallest eigenvalue of zeta Omega of {g:.3f} "
                f"(it was {self.g_start:.3f} at the start)")
        if not np.isfinite(limit) or limit <= 0:
            return (f"{head}, below -1: a negative mobility, unstable at any time step. Use a smaller wake_window "
                    f"(now {self.interactions.wake_window:g}), a more dilute suspension, or wake = false")
        return (f"{head}, which lowers the stability limit to {limit:.4g} strain, below dt = {self.dt:.4g}. Use "
                f"dt <= {limit:.4g} (the coupling may grow further as particles approach), a smaller wake_window "
                f"(now {self.interactions.wake_window:g}), or wake = false")


def blow_up_hint(particles, interactions) -> str:
    """The likely cause of a blow-up, for the run's stop message."""
    if interactions is not None and getattr(interactions, "wake", False):
        if len(particles) > 1 and getattr(interactions, "lubrication", False):
            return ("likely the Oseen wake's coupling between particles, or its feedback through lubrication: "
                    "lagged point forces (squeeze forces of particles in near contact among them) feed back; try a "
                    "smaller wake_window, a more dilute suspension, or wake = false")
        if len(particles) > 1:
            return ("likely the Oseen wake's coupling between particles: lagged point forces of particles that came "
                    "close feed back; try a smaller wake_window, a more dilute suspension, or wake = false")
        return "likely the lagged Oseen wake: try a smaller dt, a smaller wake_window, or wake = false"
    return "time step too large, or bonds too soft?"
