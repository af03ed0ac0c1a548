"""Closed-form and exact-limit theory that the simulations are compared with.

* Jeffery's equation for the orientation of an ellipsoid of revolution in a linear flow
  (thesis eq. 2.2), its orbit period (eqs. 2.3 and 5.17) and the Anczurowski-Mason number of
  spins about the particle's own axis per orbit (eqs. 5.18-5.21).
* The exact rotation of a perfectly rigid cluster of Stokes-drag subunits with no
  hydrodynamic interaction ("free-draining"), an independent check on the simulation engines.

All quantities are non-dimensional (thesis section 5.2.2): lengths in subunit radii, time in
units of strain for unit shear rate. A velocity-gradient tensor ``gradient`` is the (3, 3)
array ``gradient[i, j] = dv_i / dx_j``; simple shear along x with gradient along y,
v = (rate * y, 0, 0), is ``gradient[0, 1] = rate`` and has vorticity along -z (the fluid
rotates at angular velocity -rate/2 about z).
"""

from __future__ import annotations

import numpy as np
from scipy.integrate import solve_ivp
from scipy.special import ellipk

from openmm_fibre.errors import ParameterError
from openmm_fibre.particles.layout import stokes_drag

__all__ = [
    "LAMBDA_TREVELYAN_MASON",
    "LAMBDA_JOUNG",
    "bretherton_lambda",
    "jeffery_rhs",
    "integrate_jeffery",
    "jeffery_period",
    "spins_per_orbit",
    "fluid_angular_velocity",
    "rigid_free_draining_rotation",
    "integrate_rigid_free_draining",
    "free_draining_aspect_ratio",
    "oseen_rigid_aspect_ratio",
]

LAMBDA_TREVELYAN_MASON = 0.7
"""Shape correction a_e / a_r from cylinder to equivalent ellipsoid, measured by Trevelyan and
Mason (thesis section 5.3.1, used with eq. 5.17)."""

LAMBDA_JOUNG = 0.7124
"""The same correction refined by the thesis from its simulated orbit periods (Fig. 5.10)."""


def _gradient(gradient) -> np.ndarray:
    K = np.asarray(gradient, float)
    if K.shape != (3, 3) or not np.all(np.isfinite(K)):
        raise ParameterError(f"gradient must be a finite (3, 3) array dv_i/dx_j, got shape {K.shape}")
    return K


def _aspect_ratio(aspect_ratio, name="aspect_ratio") -> np.ndarray:
    r = np.asarray(aspect_ratio, float)
    if np.any(~(r > 0)):
        raise ParameterError(f"{name} must be positive, got {aspect_ratio!r}")
    return r


def bretherton_lambda(aspect_ratio):
    """Shape factor lambda = (r^2 - 1) / (r^2 + 1) of Jeffery's equation (eq. 2.2).

    Parameters
    ----------
    aspect_ratio : float or array_like
        Ratio r of the length along the symmetry axis to the diameter across it; r > 1 for
        rods (prolate), r < 1 for plates (oblate). ``inf`` gives lambda = 1.

    Returns
    -------
    float or ndarray
        lambda in (-1, 1]: 1 for an infinitely thin rod, 0 for a sphere, -1 for a flat disc.
    """
    r = _aspect_ratio(aspect_ratio)
    with np.errstate(invalid="ignore"):
        lam = np.where(np.isinf(r), 1.0, (r * r - 1.0) / (r * r + 1.0))
    return float(lam) if lam.ndim == 0 else lam


def jeffery_rhs(P, gradient, aspect_ratio) -> np.ndarray:
    """Rate of change of the orientation vector by Jeffery's equation (eq. 2.2).

    dP/dt = w.P + lambda (D.P - (D:PP) P), with w = (grad - grad^T) / 2 and
    D = (grad + grad^T) / 2.

    Parameters
    ----------
    P : array_like, shape (..., 3)
        Unit vector(s) along the particle's symmetry axis (the long axis of a rod, the normal
        of a plate).
    gradient : array_like, shape (3, 3)
        Velocity-gradient tensor ``gradient[i, j] = dv_i / dx_j``, in units of the shear rate.
    aspect_ratio : float
        Particle aspect ratio r (see :func:`bretherton_lambda`).

    Returns
    -------
    ndarray, shape (..., 3)
        dP/dt per unit non-dimensional time.
    """
    K = _gradient(gradient)
    lam = bretherton_lambda(aspect_ratio)
    w = 0.5 * (K - K.T)
    D = 0.5 * (K + K.T)
    P = np.asarray(P, float)
    DP = P @ D.T
    DPP = np.sum(DP * P, axis=-1, keepdims=True)
    return P @ w.T + lam * (DP - DPP * P)


def integrate_jeffery(P0, strain, gradient, aspect_ratio, *, n_out=1001, t_eval=None,
                      rtol=1e-10, atol=1e-12):
    """Integrate Jeffery's equation (eq. 2.2) from P0 over ``strain`` units of time.

    Parameters
    ----------
    P0 : array_like, shape (3,)
        Initial orientation vector (normalised here).
    strain : float
        Final time; for unit shear rate this is the accumulated shear strain.
    gradient : array_like, shape (3, 3)
        Velocity-gradient tensor ``dv_i / dx_j``.
    aspect_ratio : float
        Particle aspect ratio r (r < 1 for plates).
    n_out : int, optional
        Number of equally spaced output times in [0, strain] when ``t_eval`` is not given.
    t_eval : array_like, optional
        Output times, increasing, within [0, strain].
    rtol, atol : float, optional
        Tolerances of the DOP853 integrator.

    Returns
    -------
    t : ndarray, shape (frames,)
    P : ndarray, shape (frames, 3)
        Orientation at each time, renormalised to unit length.
    """
    P0 = np.asarray(P0, float).reshape(-1)
    if P0.shape != (3,) or not np.all(np.isfinite(P0)) or np.linalg.norm(P0) == 0:
        raise ParameterError(f"P0 must be a non-zero 3-vector, got {P0!r}")
    if not strain > 0:
        raise ParameterError(f"strain must be positive, got {strain!r}")
    K = _gradient(gradient)
    if t_eval is None:
        t_eval = np.linspace(0.0, strain, int(n_out))
    sol = solve_ivp(lambda t, p: jeffery_rhs(p, K, aspect_ratio), (0.0, float(strain)),
                    P0 / np.linalg.norm(P0), method="DOP853", t_eval=t_eval, rtol=rtol, atol=atol)
    if not sol.success:
        raise RuntimeError(f"Jeffery integration failed: {sol.message}")
    P = sol.y.T
    return sol.t, P / np.linalg.norm(P, axis=1, keepdims=True)


def jeffery_period(aspect_ratio, rate=1.0, correction=1.0):
    """Period of a Jeffery orbit in simple shear (eqs. 2.3 and 5.17).

    T = 2 pi / rate * (a_e + 1 / a_e) with the effective aspect ratio a_e = correction * a_r.

    Parameters
    ----------
    aspect_ratio : float or array_like
        Geometric aspect ratio a_r of the particle.
    rate : float, optional
        Shear rate (1 in the thesis's non-dimensional units).
    correction : float, optional
        Shape correction lambda_corr = a_e / a_r from a cylinder to the equivalent ellipsoid,
        e.g. :data:`LAMBDA_TREVELYAN_MASON` (0.7) or :data:`LAMBDA_JOUNG` (0.7124); 1 for a
        true ellipsoid or when ``aspect_ratio`` is already effective.

    Returns
    -------
    float or ndarray
        Period in units of time (strain units for rate = 1): the time for the body-fixed
        orientation vector to turn through 360 degrees.
    """
    if not rate > 0 or not correction > 0:
        raise ParameterError(f"rate and correction must be positive, got {rate!r}, {correction!r}")
    ae = correction * _aspect_ratio(aspect_ratio)
    T = 2.0 * np.pi / rate * (ae + 1.0 / ae)
    return float(T) if np.ndim(T) == 0 else T


def spins_per_orbit(aspect_ratio, C):
    """Number of complete spins about the particle's own axis per Jeffery orbit (eqs. 5.18-5.20).

    n = g K(k), g = (r^2 + 1) / (pi r sqrt(C^2 r^2 + 1)), k = sqrt(C^2 (r^2 - 1) / (C^2 r^2 + 1)),
    with K the complete elliptic integral of the first kind of modulus k (Anczurowski and
    Mason, as paraphrased in the thesis). scipy's ``ellipk`` takes the parameter m = k^2.

    The "spin" counted here is the rotation about the body axis accumulated from the angular
    velocity component along P, (1 / 2 pi) * integral of Omega.P dt over one period (we
    checked numerically that g K(k) equals this integral along Jeffery's orbit). It is *not*
    the change of Euler's spin angle psi, which differs from it by the geometric term
    1 - (solid angle enclosed by P's orbit) / 2 pi (so by one whole spin as C -> 0); see
    :func:`openmm_fibre.analysis.orientation.axial_spin_angle`.

    Parameters
    ----------
    aspect_ratio : float or array_like
        Effective aspect ratio r > 1 (a rod; the thesis uses a_e = 0.7124 a_r).
    C : float or array_like
        Orbit constant of eq. 2.4, C >= 0 (0: the rod lies along the vorticity axis and only
        spins; infinity: it tumbles in the shear plane and does not spin).

    Returns
    -------
    float or ndarray
        Spins per orbit n >= 0; (r^2 + 1) / (2 r) at C = 0, -> 0 as C -> infinity.
    """
    r = _aspect_ratio(aspect_ratio)
    C = np.asarray(C, float)
    if np.any(r <= 1):
        raise ParameterError(f"spins_per_orbit (eqs. 5.18-5.20) holds for aspect_ratio > 1, got {aspect_ratio!r}")
    if np.any(~(C >= 0)):
        raise ParameterError(f"orbit constant C must be >= 0, got {C!r}")
    c2r2 = C * C * r * r
    g = (r * r + 1.0) / (np.pi * r * np.sqrt(c2r2 + 1.0))
    with np.errstate(invalid="ignore"):
        m = np.where(np.isinf(C), (r * r - 1.0) / (r * r), C * C * (r * r - 1.0) / (c2r2 + 1.0))
    n = np.where(np.isinf(C), 0.0, g * ellipk(m))
    return float(n) if n.ndim == 0 else n


def fluid_angular_velocity(gradient) -> np.ndarray:
    """Angular velocity of the fluid, half its vorticity: (curl v) / 2.

    Parameters
    ----------
    gradient : array_like, shape (3, 3)
        Velocity-gradient tensor ``dv_i / dx_j``.

    Returns
    -------
    ndarray, shape (3,)
        For v = (rate * y, 0, 0) this is (0, 0, -rate / 2).
    """
    K = _gradient(gradient)
    return 0.5 * np.array([K[2, 1] - K[1, 2], K[0, 2] - K[2, 0], K[1, 0] - K[0, 1]])


def _centred(r_rel) -> np.ndarray:
    r = np.asarray(r_rel, float)
    if r.ndim != 2 or r.shape[1] != 3 or len(r) == 0:
        raise ParameterError(f"subunit positions must have shape (n, 3), got {r.shape}")
    return r - r.mean(axis=0)


def rigid_free_draining_rotation(r_rel, gradient) -> np.ndarray:
    """Angular velocity of a rigid, free-draining cluster of equal-drag subunits.

    With equal Stokes drag on every subunit and no hydrodynamic interaction, force balance
    makes the centroid move with the fluid, and torque balance about it,
    sum_i r_i x (Omega x r_i - K r_i) = 0, gives Omega = J^-1 sum_i r_i x (K r_i) with
    J = sum_i (|r_i|^2 I - r_i r_i^T). Written as Omega = omega_f + J^-1 sum_i r_i x (D r_i),
    omega_f the fluid's angular velocity and D the rate of strain.

    If J is singular (all subunits on one line) the rotation about that line is undetermined
    by the torque balance; the pseudo-inverse is then used for the strain part, so that the
    spin about the line is set to the fluid's.

    Parameters
    ----------
    r_rel : array_like, shape (n, 3)
        Subunit positions; their centroid is subtracted.
    gradient : array_like, shape (3, 3)
        Velocity-gradient tensor ``dv_i / dx_j``.

    Returns
    -------
    ndarray, shape (3,)
        Angular velocity Omega of the body, per unit time.
    """
    r = _centred(r_rel)
    K = _gradient(gradient)
    D = 0.5 * (K + K.T)
    S = r.T @ r
    J = np.trace(S) * np.eye(3) - S
    b = np.cross(r, r @ D.T).sum(axis=0)
    w, V = np.linalg.eigh(J)
    keep = w > 1e-12 * max(w[-1], 1e-300)
    Omega_D = V[:, keep] @ ((V[:, keep].T @ b) / w[keep])
    return fluid_angular_velocity(K) + Omega_D


def _cross_matrix(v) -> np.ndarray:
    return np.array([[0.0, -v[2], v[1]], [v[2], 0.0, -v[0]], [-v[1], v[0], 0.0]])


def _orthonormalised(R) -> np.ndarray:
    U, _, Vt = np.linalg.svd(R)
    return U @ Vt


def integrate_rigid_free_draining(r_rel0, gradient, strain, *, t_eval=None, rtol=1e-10, atol=1e-12):
    """Exact orientation history of a rigid, free-draining cluster in a linear flow.

    Integrates dR/dt = [Omega(R r_rel0)]_x R with Omega from
    :func:`rigid_free_draining_rotation`, R(0) = I. This is the orbit a perfectly rigid
    particle follows in a simulation without hydrodynamic interaction and without inertia;
    for a transversely isotropic gyration tensor it is Jeffery's orbit (eq. 2.2) with the
    aspect ratio of :func:`free_draining_aspect_ratio`, spin included.

    Parameters
    ----------
    r_rel0 : array_like, shape (n, 3)
        Initial subunit positions (centroid subtracted).
    gradient : array_like, shape (3, 3)
        Velocity-gradient tensor ``dv_i / dx_j``.
    strain : float
        Final time (accumulated strain for unit shear rate).
    t_eval : array_like, optional
        Output times in [0, strain]; default 1001 equally spaced.
    rtol, atol : float, optional
        Tolerances of the DOP853 integrator.

    Returns
    -------
    t : ndarray, shape (frames,)
    R : ndarray, shape (frames, 3, 3)
        Rotation matrices (re-orthonormalised); positions at time t are ``r_rel0 @ R.T``.
    """
    r0 = _centred(r_rel0)
    K = _gradient(gradient)
    if not strain > 0:
        raise ParameterError(f"strain must be positive, got {strain!r}")
    if t_eval is None:
        t_eval = np.linspace(0.0, strain, 1001)

    def rhs(t, y):
        R = y.reshape(3, 3)
        return (_cross_matrix(rigid_free_draining_rotation(r0 @ R.T, K)) @ R).ravel()

    sol = solve_ivp(rhs, (0.0, float(strain)), np.eye(3).ravel(), method="DOP853",
                    t_eval=t_eval, rtol=rtol, atol=atol)
    if not sol.success:
        raise RuntimeError(f"rigid-body integration failed: {sol.message}")
    R = np.array([_orthonormalised(y.reshape(3, 3)) for y in sol.y.T])
    return sol.t, R


def free_draining_aspect_ratio(r_rel, axis_kind="axis") -> float:
    """Aspect ratio of the ellipsoid whose Jeffery orbit a rigid free-draining cluster follows.

    sqrt(S_par / S_perp) from the eigenvalues of the gyration tensor S = sum r r^T / n: for a
    transversely isotropic S the torque balance of :func:`rigid_free_draining_rotation` is
    exactly Jeffery's equation (2.2) with lambda = (S_par - S_perp) / (S_par + S_perp) (see
    ``Species.effective_aspect_ratio``). For a body that is not transversely isotropic the two
    transverse eigenvalues are averaged and the result is only approximate.

    Parameters
    ----------
    r_rel : array_like, shape (n, 3)
        Subunit positions (centroid subtracted).
    axis_kind : {"axis", "normal"}
        "axis": the symmetry axis is the longest principal axis (rods, r > 1); "normal": the
        shortest (plates, r < 1).

    Returns
    -------
    float
        Effective aspect ratio; ``inf`` for collinear subunits.
    """
    r = _centred(r_rel)
    w = np.linalg.eigvalsh(r.T @ r / len(r))
    if axis_kind == "normal":
        s_par, s_perp = w[0], 0.5 * (w[1] + w[2])
    elif axis_kind == "axis":
        s_par, s_perp = w[2], 0.5 * (w[0] + w[1])
    else:
        raise ParameterError(f"axis_kind must be 'axis' or 'normal', got {axis_kind!r}")
    if s_perp <= 1e-15 * w[2]:
        return float("inf")
    return float(np.sqrt(s_par / s_perp))


def oseen_rigid_aspect_ratio(r_rel, radius=1.0, wake_sign="physical") -> float:
    """Effective aspect ratio of a rigid bead cluster with the Oseen interaction between its
    beads (Kirkwood-Riseman), solved exactly, not lagged: an independent check of the wake.

    The beads (drag zeta = 6 pi eta a each) move rigidly, v_i = U + W x r_i, force- and torque-free,
    and v_i - u(r_i) = sum_j M_ij F_j with M_ii = I / zeta and M_ij = s Omega(r_i - r_j) (eq. 5.7;
    s = +1 physical, -1 the thesis's sign, 0 free-draining). With the symmetry axis along x and
    then along y in unit simple shear, Jeffery's equation gives the spins omega = -1 / (a_e^2 + 1)
    and -a_e^2 / (a_e^2 + 1), so a_e^2 = omega_y / omega_x (exact for a body with an n-fold axis,
    n >= 3, or a body of revolution).

    Parameters
    ----------
    r_rel : (n, 3) array
        Bead centres; the symmetry axis is the longest principal axis.
    radius : float
        Bead radius a (the result does not depend on eta).
    wake_sign : {"physical", "thesis", None}

    Returns
    -------
    float
        a_e, or nan when the spins give no orbit (possible with the thesis's sign).
    """
    r = _centred(r_rel)
    n = len(r)
    s = {"physical": 1.0, "thesis": -1.0, None: 0.0}[wake_sign]
    axis = np.linalg.eigh(r.T @ r)[1][:, -1]
    zeta = float(stokes_drag(1.0, radius))

    def spin(direction):
        # rotate the axis onto ``direction`` (in the shear plane), keeping the cross-section's
        # orientation arbitrary (it does not matter for an n-fold axis, n >= 3)
        R = _rotation_between(axis, direction)
        x = r @ R.T
        d = x[:, None, :] - x[None, :, :]
        r2 = np.einsum("ijk,ijk->ij", d, d)
        np.fill_diagonal(r2, 1.0)
        blocks = s * (np.eye(3)[None, None] + d[..., :, None] * d[..., None, :] / r2[..., None, None]) \
            / (8.0 * np.pi * np.sqrt(r2))[..., None, None]
        blocks[np.arange(n), np.arange(n)] = np.eye(3) / zeta
        A = np.zeros((3 * n + 6, 3 * n + 6))
        b = np.zeros(3 * n + 6)
        A[:3 * n, :3 * n] = blocks.transpose(0, 2, 1, 3).reshape(3 * n, 3 * n)
        for i in range(n):
            rows = slice(3 * i, 3 * i + 3)
            A[rows, 3 * n:3 * n + 3] = -np.eye(3)
            A[rows, 3 * n + 3:] = _cross_matrix(x[i])           # -(W x r_i) = r_i x W
            b[rows] = -np.array([x[i, 1], 0.0, 0.0])             # u = (y, 0, 0)
            A[3 * n:3 * n + 3, rows] = np.eye(3)                 # sum F = 0
            A[3 * n + 3:, rows] = _cross_matrix(x[i])            # sum r x F = 0
        return np.linalg.solve(A, b)[-1]

    ratio = spin(np.array([0.0, 1.0, 0.0])) / spin(np.array([1.0, 0.0, 0.0]))
    # A negative ratio (the spins about z along x and along y of opposite sign) means no Jeffery
    # orbit exists: nan.
    return float(np.sqrt(ratio)) if ratio > 0 else float("nan")


def _rotation_between(a, b) -> np.ndarray:
    a = np.asarray(a, float) / np.linalg.norm(a)
    b = np.asarray(b, float) / np.linalg.norm(b)
    v, c = np.cross(a, b), float(np.dot(a, b))
    if np.linalg.norm(v) < 1e-12:
        return np.eye(3) if c > 0 else np.diag([1.0, -1.0, -1.0]) if abs(a[0]) < 0.9 else np.diag([-1.0, 1.0, -1.0])
    K = _cross_matrix(v)
    return np.eye(3) + K + K @ K / (1.0 + c)
