"""Suspension rheology of Part II: the TIF-PTG stress, shear and extensional viscosities, the
bead-force particle stress, steady-window averages and the interaction coefficient C_i.

Pure NumPy functions of orientation vectors, orientation tensors, bead positions and forces; no
engine is needed. Conventions (non-dimensional, as in Part II of the thesis, chapters 2-4): bead
radius a = 1, solvent viscosity eta_s = 1, rate 1, so stress is in units of eta_s * rate and a
viscosity is relative to the solvent's. A velocity-gradient tensor ``gradient`` is the (3, 3)
array K with ``K[i, j] = dv_i / dx_j`` (v = K.r); D = (K + K^T) / 2 and W = (K - K^T) / 2. Simple
shear is K = rate e_x e_y (v_x = rate * y), uniaxial extension K = rate diag(1, -1/2, -1/2),
planar extension K = rate diag(1, -1, 0). (D:A)_ij means D_kl A_klij for a fourth-order A, so
(D:PPPP)_ij = (P.D.P) P_i P_j.

The two stress routes are kept apart (spec A34): :func:`tif_stress` is the thesis's route for
every viscosity it reports; :func:`particle_stress` (eqs. 2.12-2.13, from bead forces) is a
diagnostic, and for a free-draining chain it differs from TIF by a factor of about 2.7.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

from openmm_fibre.analysis.orientation import orientation_tensors
from openmm_fibre.errors import ParameterError

__all__ = [
    "tif_G",
    "tif_coefficient",
    "volume_fraction",
    "tif_stress",
    "ShearFunctions",
    "shear_functions",
    "extensional_viscosity",
    "ParticleStress",
    "particle_stress",
    "SteadyMean",
    "steady_mean",
    "generalised_rate",
    "InteractionCoefficient",
    "interaction_coefficient",
    "batchelor_extensional_viscosity",
]

_LOG_FACTOR_MIN_ASPECT = float(np.exp(1.5) / 2.0)  # ln(2 a_r) - 1.5 = 0 here


def _gradient(gradient) -> np.ndarray:
    K = np.asarray(gradient, float)
    if K.shape != (3, 3) or not np.all(np.isfinite(K)):
        raise ParameterError(f"gradient must be a finite (3, 3) array dv_i/dx_j, got shape {K.shape}")
    return K


def _positive(value, name) -> float:
    v = float(value)
    if not (np.isfinite(v) and v > 0):
        raise ParameterError(f"{name} must be a positive finite number, got {value!r}")
    return v


def _stress(tau, name="tau") -> np.ndarray:
    t = np.asarray(tau, float)
    if t.ndim < 2 or t.shape[-2:] != (3, 3):
        raise ParameterError(f"{name} must have shape (..., 3, 3), got {t.shape}")
    return t


def _rate(rate) -> float:
    r = float(rate)
    if not np.isfinite(r) or r == 0:
        raise ParameterError(f"rate must be a non-zero finite number, got {rate!r}")
    return r


# ---------------------------------------------------------------------------- TIF-PTG
def tif_G(aspect_ratio) -> float:
    """G(a_r) = 0.53 - 0.013 a_r of the TIF-PTG fit (eq. 2.11), the volume fraction at which f diverges.

    Parameters
    ----------
    aspect_ratio : float
        Fibre aspect ratio a_r (length / diameter). The fit was made for 5 < a_r < 30.

    Returns
    -------
    float
        G; it is not positive for a_r >= 40.77, where eq. 2.11 has no valid volume fraction.
    """
    return 0.53 - 0.013 * float(aspect_ratio)


def tif_coefficient(phi, aspect_ratio):
    """Coefficient f(phi, a_r) of the TIF-PTG stress (eq. 2.11 = 4.9).

    f = a_r^2 phi (2 - phi/G) / (4 (ln(2 a_r) - 1.5) (1 - phi/G)^2),   G = 0.53 - 0.013 a_r.

    For a_r = 16.9: G = 0.3103 and f = 35.33971 phi (2 - phi/G) / (1 - phi/G)^2 (spec section
    1.12, f = 0.1237 at one fibre in the thesis's cell, phi = 0.001736).

    Parameters
    ----------
    phi : float or array_like
        Fibre volume fraction, in [0, G).
    aspect_ratio : float
        Fibre aspect ratio a_r. The fit's stated validity is 5 < a_r < 30; values outside it are
        accepted without a warning as long as the formula is defined, i.e. the slender-body factor
        ln(2 a_r) - 1.5 is positive (a_r > e^1.5 / 2 = 2.2408, which includes a_r > 1) and
        G > 0 (a_r < 40.77).

    Returns
    -------
    float or ndarray
        f >= 0 (0 at phi = 0); it diverges as phi -> G.

    Raises
    ------
    ParameterError
        If a_r <= 2.2408 (including every a_r <= 1), or phi is outside [0, G).
    """
    ar = float(aspect_ratio)
    if not (np.isfinite(ar) and ar > _LOG_FACTOR_MIN_ASPECT):
        raise ParameterError(
            f"aspect_ratio must exceed e^1.5/2 = {_LOG_FACTOR_MIN_ASPECT:.4f} (ln(2 a_r) - 1.5 > 0; "
            f"eq. 2.11 was fitted for 5 < a_r < 30), got {aspect_ratio!r}")
    G = tif_G(ar)
    p = np.asarray(phi, float)
    if np.any(~np.isfinite(p)) or np.any(p < 0) or np.any(p >= G):
        raise ParameterError(f"phi must lie in [0, G) = [0, {G:.6g}) for a_r = {ar:g} (eq. 2.11), got {phi!r}")
    x = p / G
    f = ar**2 * p * (2.0 - x) / (4.0 * (np.log(2.0 * ar) - 1.5) * (1.0 - x) ** 2)
    return float(f) if f.ndim == 0 else f


def volume_fraction(n_fibres, n_beads, radius, side) -> float:
    """Nominal fibre volume fraction phi = NF NE (4/3) pi a^3 / l^3 (spec section 1.3, A12).

    With the thesis's cell side l = 2 a a_r = 33.8 and NE = 16 this is 0.00173564 NF, which
    reproduces its pairs (NF 46, phi 0.0798) and (NF 90, phi 0.156).

    Parameters
    ----------
    n_fibres : int
        Number of fibres NF in the cell (>= 0).
    n_beads : int
        Beads per fibre NE (>= 1).
    radius : float
        Bead radius a (> 0).
    side : float
        Side l of the cubic cell (> 0), same length unit as ``radius``.

    Returns
    -------
    float
        phi, the volume of the beads over the volume of the cell.
    """
    if int(n_fibres) != n_fibres or n_fibres < 0:
        raise ParameterError(f"n_fibres must be a non-negative integer, got {n_fibres!r}")
    if int(n_beads) != n_beads or n_beads < 1:
        raise ParameterError(f"n_beads must be a positive integer, got {n_beads!r}")
    a = _positive(radius, "radius")
    l = _positive(side, "side")
    return float(n_fibres) * float(n_beads) * (4.0 / 3.0) * np.pi * a**3 / l**3


def tif_stress(P, gradient, phi, aspect_ratio, viscosity=1.0, *, a4=None) -> np.ndarray:
    """Deviatoric stress of the suspension by TIF-PTG (eq. 2.11 = 4.9).

    tau = 2 eta_s { D + f(phi, a_r) D:<PPPP> },   (D:<PPPP>)_ij = D_kl a4_klij.

    tau is the *whole* deviatoric stress: it already holds the solvent's 2 eta_s D, so the bulk
    stress is sigma = -p delta + tau, and eq. 2.10 must not be added again (spec A22). It gives
    eta_r -> 1 as phi -> 0.

    Parameters
    ----------
    P : array_like, shape (NF, 3) or (frames, NF, 3), or None
        Orientation vector of each fibre (the end-to-end vector for chains, the chord for curved
        ones); normalised here, so only directions count. None when ``a4`` is given.
    gradient : array_like, shape (3, 3)
        Velocity gradient K_ij = dv_i/dx_j, in units of the rate.
    phi : float
        Nominal volume fraction (:func:`volume_fraction`), in [0, G).
    aspect_ratio : float
        Fibre aspect ratio a_r (16.9 in every Part II run); see :func:`tif_coefficient`.
    viscosity : float, optional
        Solvent viscosity eta_s (1 in the thesis's units).
    a4 : array_like, shape (3, 3, 3, 3) or (frames, 3, 3, 3, 3), optional
        The fourth-order orientation tensor <PPPP> itself, instead of ``P``.

    Returns
    -------
    ndarray, shape (3, 3) or (frames, 3, 3)
        tau, symmetric, in units of eta_s * rate when eta_s = 1.
    """
    if (P is None) == (a4 is None):
        raise ParameterError("give exactly one of P (orientation vectors) and a4 (the orientation tensor)")
    if a4 is None:
        _, a4 = orientation_tensors(P)
    a4 = np.asarray(a4, float)
    if a4.ndim < 4 or a4.shape[-4:] != (3, 3, 3, 3):
        raise ParameterError(f"a4 must have shape (..., 3, 3, 3, 3), got {a4.shape}")
    K = _gradient(gradient)
    eta = _positive(viscosity, "viscosity")
    f = tif_coefficient(phi, aspect_ratio)
    D = 0.5 * (K + K.T)
    return 2.0 * eta * (D + f * np.einsum("kl,...klij->...ij", D, a4))


class ShearFunctions(NamedTuple):
    """Viscometric functions of a simple-shear stress (eq. 2.14 = 4.10)."""

    viscosity: np.ndarray
    """sigma_yx / rate: the relative viscosity eta_r when stress is in units of eta_s * rate."""
    psi1: np.ndarray
    """First normal-stress coefficient (sigma_xx - sigma_yy) / rate^2."""
    psi2: np.ndarray
    """Second normal-stress coefficient (sigma_yy - sigma_zz) / rate^2."""


def shear_functions(tau, rate) -> ShearFunctions:
    """Viscosity and normal-stress coefficients in simple shear K = rate e_x e_y (eq. 2.14).

    eta = sigma_yx / rate, Psi_1 = (sigma_xx - sigma_yy) / rate^2, Psi_2 = (sigma_yy - sigma_zz) / rate^2,
    with flow along x, gradient along y (v_x = rate * y), vorticity along z. The pressure cancels
    from every one, so the deviatoric stress ``tau`` serves for sigma. With TIF-PTG this is
    eta_r = 1 + 2 f <P_x^2 P_y^2>, Psi_1 = 2 f <P_x P_y (P_x^2 - P_y^2)> / rate and
    Psi_2 = 2 f <P_x P_y (P_y^2 - P_z^2)> / rate (spec section 1.12).

    Parameters
    ----------
    tau : array_like, shape (..., 3, 3)
        Stress tensor(s); the yx component is used, as eq. 2.14 writes it (pass the symmetric part
        of a non-symmetric particle stress to avoid the ambiguity).
    rate : float
        Shear rate (non-zero).

    Returns
    -------
    ShearFunctions
        (viscosity, psi1, psi2), each of shape (...).
    """
    t = _stress(tau)
    g = _rate(rate)
    return ShearFunctions(t[..., 1, 0] / g, (t[..., 0, 0] - t[..., 1, 1]) / g**2,
                          (t[..., 1, 1] - t[..., 2, 2]) / g**2)


def extensional_viscosity(tau, rate, kind="uniaxial"):
    """Extensional viscosity of an extensional-flow stress (spec section 1.12, Fig. 3.14).

    * "uniaxial", K = rate diag(1, -1/2, -1/2): eta_E = (sigma_xx - (sigma_yy + sigma_zz)/2) / rate.
      A Newtonian fluid gives 3 eta_s (the Trouton ratio); TIF-PTG with every fibre along x
      gives 3 + 2f exactly.
    * "planar", K = rate diag(1, -1, 0): eta_P = (sigma_xx - sigma_yy) / rate; 4 eta_s for a
      Newtonian fluid, 4 + 2f with the fibres along x.

    Parameters
    ----------
    tau : array_like, shape (..., 3, 3)
        Stress tensor(s); the pressure cancels.
    rate : float
        Extension rate epsdot (non-zero).
    kind : {"uniaxial", "planar"}

    Returns
    -------
    float or ndarray, shape (...)
    """
    t = _stress(tau)
    g = _rate(rate)
    if kind == "uniaxial":
        e = (t[..., 0, 0] - 0.5 * (t[..., 1, 1] + t[..., 2, 2])) / g
    elif kind == "planar":
        e = (t[..., 0, 0] - t[..., 1, 1]) / g
    else:
        raise ParameterError(f"kind must be 'uniaxial' or 'planar', got {kind!r}")
    return float(e) if np.ndim(e) == 0 else e


# ---------------------------------------------------------------------------- particle stress
@dataclass(frozen=True)
class ParticleStress:
    """Result of :func:`particle_stress`; every array has the frame axes of the input, if any.

    Attributes
    ----------
    tensor : ndarray, shape (..., 3, 3)
        tau^p_ij = (1/V) sum_particles sum_beads R_i F_j (eq. 2.12).
    stresslet : ndarray, shape (..., 3, 3)
        Its symmetric part, (1/V) sum S^(n), S = (1/2) sum (R F + F R) (eq. 2.13). Not made
        traceless: its isotropic part, (1/3) tr, is absorbed into the pressure of an incompressible
        suspension, and shear and extensional viscosities do not see it.
    antisymmetric : ndarray, shape (..., 3, 3)
        (1/2) eps_ijk torque_k, the part due to net torques on the particles; 0 for torque-free
        particles.
    torque : ndarray, shape (..., 3)
        (1/V) sum_particles T^(n), T = sum_beads R x F (eq. 2.13).
    """

    tensor: np.ndarray
    stresslet: np.ndarray
    antisymmetric: np.ndarray
    torque: np.ndarray


def particle_stress(positions, forces, offsets, volume) -> ParticleStress:
    """Particle contribution to the bulk stress from bead forces (eqs. 2.12-2.13), a diagnostic.

    tau^p_ij = (1/V) sum_n sum_nu R_nnu,i F_nnu,j,   R = r - r_c (particle centroid, eq. 3.2),

    = (1/V) sum_n [ S^(n) + (1/2) eps_ijk T_k^(n) ], S = (1/2) sum (R F + F R), T = sum R x F.

    Sign convention: **F is the force of the fluid on each bead** (drag, wake, lubrication),
    exactly as eq. 2.12 and spec section 1.12 define it, and tau^p is added with a plus sign:
    sigma = -p delta + 2 eta_s D + tau^p. This is Batchelor's particle stress (J. Fluid Mech. 41,
    545, 1970): (1/V) sum integral over the particle surface of the traction sigma.n (n out of the
    particle, so sigma.n is the fluid's force on the particle) times x. It is the tension a
    particle carries: a rigid rod along x in uniaxial extension moves with its centre, so the
    fluid drags its beads outwards, F_nu = +zeta rate s_nu e_x, and tau^p_xx = zeta sum s^2 / V > 0
    (25635 / V for 16 touching beads, zeta = 6 pi). Equivalently tau^p = -(1/V) sum R f with
    f = -F the force the beads exert on the fluid: a contractile force dipole on the fluid. The
    opposite sign (sum R times the force on the fluid) would make rigid rods lower the viscosity.
    The ordering R_i F_j is eq. 2.12's; Batchelor writes F_i x_j, the transpose, which has the
    same symmetric part and the opposite antisymmetric part.

    Closed form, free-draining rigid straight chain (no hydrodynamic interaction): beads at
    R_nu = s_nu P, moving force- and torque-free (centre with the flow, rotation from zero
    torque, i.e. Jeffery with lambda = 1). The fluid's force is F_nu = -zeta (V_nu - K.r_nu) =
    zeta s_nu (K.P - w x P), and zero torque gives w x P = K.P - (P.K.P) P, so
    F_nu = zeta s_nu (P.D.P) P and

        tau^p = (zeta sum_nu s_nu^2 / V) (P.D.P) P P,    antisymmetric part 0,

    whose traceless part is (zeta sum s^2 / V)(P.D.P)(PP - delta/3). It has the form of TIF's
    2 f (D:PPPP) with 2 f V / NF replaced by zeta sum s^2, and in shear its xy part,
    zeta sum s^2 rate P_x^2 P_y^2 / V, is a positive viscosity.

    Parameters
    ----------
    positions : array_like, shape (n, 3) or (frames, n, 3)
        Bead (subunit) centres, each particle unwrapped across periodic boundaries (a particle
        split by the cell has a wrong centroid).
    forces : array_like, same shape
        Force of the fluid on each bead (spec section 1.4: F = -zeta (V - V_inf) plus lubrication).
    offsets : array_like of int, shape (P + 1,)
        Particle k holds beads ``offsets[k]:offsets[k + 1]``, as
        :attr:`openmm_fibre.particles.layout.SubunitLayout.offsets`: strictly increasing, from
        0 to n.
    volume : float
        Volume V of the cell (l^3).

    Returns
    -------
    ParticleStress
    """
    x = np.asarray(positions, float)
    F = np.asarray(forces, float)
    if x.ndim not in (2, 3) or x.shape[-1] != 3:
        raise ParameterError(f"positions must have shape (n, 3) or (frames, n, 3), got {x.shape}")
    if F.shape != x.shape:
        raise ParameterError(f"forces must have the shape of positions {x.shape}, got {F.shape}")
    off = np.asarray(offsets)
    n = x.shape[-2]
    if (off.ndim != 1 or len(off) < 2 or not np.issubdtype(off.dtype, np.integer) or off[0] != 0
            or off[-1] != n or np.any(np.diff(off) <= 0)):
        raise ParameterError(f"offsets must be strictly increasing integers from 0 to {n} (beads of particle k "
                             f"are offsets[k]:offsets[k+1]), got {np.asarray(offsets).tolist()}")
    V = _positive(volume, "volume")
    counts = np.diff(off)
    centroid = np.add.reduceat(x, off[:-1], axis=-2) / counts[:, None]
    R = x - np.repeat(centroid, counts, axis=-2)
    tensor = np.einsum("...ni,...nj->...ij", R, F) / V
    torque = np.cross(R, F).sum(axis=-2) / V
    sym = 0.5 * (tensor + np.swapaxes(tensor, -1, -2))
    return ParticleStress(tensor=tensor, stresslet=sym, antisymmetric=tensor - sym, torque=torque)


# ---------------------------------------------------------------------------- steady window
class SteadyMean(NamedTuple):
    """Result of :func:`steady_mean`."""

    mean: np.ndarray
    """Mean over the samples used (the mean of the block means)."""
    stderr: np.ndarray
    """Standard error of the mean from the block means: std(ddof=1) / sqrt(n_blocks)."""
    window: tuple
    """(first, last) strain of the samples used."""
    n_blocks: int
    """Number of blocks."""


def steady_mean(strain, values, window=(200.0, 1000.0), n_blocks=10) -> SteadyMean:
    """Mean of a time series over a steady window, with a block-averaged standard error.

    The samples with lo <= strain <= hi are cut into ``n_blocks`` consecutive blocks of equal
    length m = (number in window) // n_blocks; the remainder is dropped from the start of the
    window (the part nearest the transient). The standard error is the spread of the block means,
    which stays honest for correlated samples as long as a block is longer than the correlation
    time (for an AR(1) series with coefficient rho it tends to sigma sqrt((1 + rho) / (1 - rho) / N)).
    The thesis states no window; spec A33 reads gamma in [200, 1000].

    Parameters
    ----------
    strain : array_like, shape (T,)
        Strain (time) of each sample, increasing.
    values : array_like, shape (T, ...)
        Samples; any trailing shape (e.g. a2 as (T, 3, 3)) is averaged element by element.
    window : (float, float), optional
        Strain interval [lo, hi], inclusive.
    n_blocks : int, optional
        Number of blocks (>= 2).

    Returns
    -------
    SteadyMean
        (mean, stderr, window, n_blocks); mean and stderr have the trailing shape of ``values``.

    Raises
    ------
    ParameterError
        If the window holds fewer samples than ``n_blocks``, or for bad shapes.
    """
    s = np.asarray(strain, float)
    v = np.asarray(values, float)
    if s.ndim != 1 or v.ndim < 1 or len(v) != len(s):
        raise ParameterError(f"strain must be 1-d and values (T, ...) with T = len(strain), got {s.shape}, {v.shape}")
    if np.any(np.diff(s) <= 0):
        raise ParameterError("strain must be strictly increasing")
    lo, hi = (float(w) for w in window)
    if not lo <= hi:
        raise ParameterError(f"window must be (lo, hi) with lo <= hi, got {window!r}")
    if int(n_blocks) != n_blocks or n_blocks < 2:
        raise ParameterError(f"n_blocks must be an integer >= 2, got {n_blocks!r}")
    n_blocks = int(n_blocks)
    idx = np.flatnonzero((s >= lo) & (s <= hi))
    if len(idx) < n_blocks:
        span = f"[{s[0]:g}, {s[-1]:g}]" if len(s) else "empty"
        raise ParameterError(f"the window [{lo:g}, {hi:g}] holds {len(idx)} samples, fewer than n_blocks = {n_blocks} "
                             f"(the series covers strain {span}); widen the window or use fewer blocks")
    m = len(idx) // n_blocks
    idx = idx[len(idx) - m * n_blocks:]
    blocks = v[idx].reshape((n_blocks, m) + v.shape[1:]).mean(axis=1)
    mean = blocks.mean(axis=0)
    err = blocks.std(axis=0, ddof=1) / np.sqrt(n_blocks)
    return SteadyMean(mean, err, (float(s[idx[0]]), float(s[idx[-1]])), n_blocks)


# ---------------------------------------------------------------------------- C_i
def generalised_rate(gradient) -> float:
    """Scalar rate gammadot = sqrt(gammadot_tensor : gammadot_tensor / 2) = sqrt(2 D:D) (spec A23).

    It equals the shear rate in simple shear and sqrt(3) epsdot in uniaxial extension; it is
    the gammadot of eqs. 2.6, 2.8 and 3.38.
    """
    K = _gradient(gradient)
    D = 0.5 * (K + K.T)
    return float(np.sqrt(2.0 * np.sum(D * D)))


@dataclass(frozen=True)
class InteractionCoefficient:
    """Result of :func:`interaction_coefficient`.

    Attributes
    ----------
    ci : float
        The isotropic least-squares C_i (primary estimator, spec section 1.13): the scalar that
        best fits flowterm = -2 C_i gammadot (delta - 3 a2) over all nine components.
    isotropic_residual : float
        |flowterm + 2 C_i gammadot (delta - 3 a2)| / |flowterm| (Frobenius norms): how far the
        orientation state is from an isotropic-diffusion (Folgar-Tucker) steady state.
    tensor : ndarray, shape (3, 3)
        The minimum-norm (Frobenius) symmetric solution C of eq. 3.38, in the least-squares sense.
    thesis_ci : float
        tr(tensor) / 3, the thesis-style C_i (L1122). **Gauge dependent**: eq. 3.38 does not fix
        the trace, since adding any multiple of ``null_vector`` changes it without changing the
        left side; the minimum-norm choice is one gauge among many.
    rank : int
        Rank of the 6-unknown linear system of eq. 3.38 for symmetric C (5 whenever a2 and a4
        satisfy tr a2 = 1 and a4_ijkk = a2_ij: the trace of the left side vanishes identically).
    null_vector : ndarray, shape (3, 3)
        Unit (Frobenius) symmetric tensor spanning the null space, sign chosen with tr >= 0 (the
        last right-singular vector when rank = 6).
    rate : float
        The generalised rate gammadot = sqrt(2 D:D) used.
    """

    ci: float
    isotropic_residual: float
    tensor: np.ndarray
    thesis_ci: float
    rank: int
    null_vector: np.ndarray
    rate: float


def _sym_basis():
    # Orthonormal under the Frobenius product, so the minimum-norm coefficients are the minimum-norm C.
    basis = []
    for i, j in ((0, 0), (1, 1), (2, 2), (0, 1), (0, 2), (1, 2)):
        E = np.zeros((3, 3))
        E[i, j] = E[j, i] = 1.0 if i == j else 1.0 / np.sqrt(2.0)
        basis.append(E)
    return np.array(basis)


def interaction_coefficient(a2, a4, gradient, aspect_ratio) -> InteractionCoefficient:
    """Interaction coefficient C_i from a steady orientation state (spec section 1.13, eq. 3.38).

    The flow term is flowterm = l.a2 + a2.l^T - 2 l:a4 with l = K - zeta_J (K + K^T),
    zeta_J = 1 / (a_r^2 + 1), (l:a4)_ij = l_kl a4_klij. Since l = W + lambda D, this is the
    Jeffery part W.a2 - a2.W + lambda (D.a2 + a2.D - 2 D:a4) of Advani-Tucker (eq. 2.8), whose
    steady state is

        flowterm + 2 C_i gammadot (delta - 3 a2) = 0.

    The primary estimate is the least-squares C_i of flowterm = -2 C_i gammadot (delta - 3 a2)
    over all nine components. The tensorial version, eq. 3.38,

        C.a2 + a2.C - 2 C:a4 - (2/3) C + (2/3) a2 tr(C) = flowterm / (3 gammadot),

    reduces to it for C = C_i delta; it is solved for symmetric C in the minimum-norm
    least-squares sense. Its rank is 5 of 6, so tr(C)/3 depends on the gauge (spec A23).

    Parameters
    ----------
    a2 : array_like, shape (3, 3)
        Second-order orientation tensor, time-averaged over a steady window (:func:`steady_mean`
        of :func:`~openmm_fibre.analysis.orientation.orientation_tensors`).
    a4 : array_like, shape (3, 3, 3, 3)
        Fourth-order orientation tensor, averaged over the same window.
    gradient : array_like, shape (3, 3)
        Velocity gradient K_ij = dv_i/dx_j.
    aspect_ratio : float
        The a_r of Jeffery's equation (16.9 in Part II), > 0; ``inf`` gives zeta_J = 0.

    Returns
    -------
    InteractionCoefficient
    """
    a2 = np.asarray(a2, float)
    a4 = np.asarray(a4, float)
    if a2.shape != (3, 3) or a4.shape != (3, 3, 3, 3) or not (np.all(np.isfinite(a2)) and np.all(np.isfinite(a4))):
        raise ParameterError("a2 must be a finite (3, 3) and a4 a finite (3, 3, 3, 3) array, "
                             f"got {a2.shape}, {a4.shape}")
    K = _gradient(gradient)
    ar = float(aspect_ratio)
    if not ar > 0:
        raise ParameterError(f"aspect_ratio must be positive, got {aspect_ratio!r}")
    gd = generalised_rate(K)
    if gd == 0:
        raise ParameterError("the gradient has no deformation (D = 0): C_i is undefined without a rate")
    zeta_j = 0.0 if np.isinf(ar) else 1.0 / (ar * ar + 1.0)
    ell = K - zeta_j * (K + K.T)
    flow = ell @ a2 + a2 @ ell.T - 2.0 * np.einsum("kl,klij->ij", ell, a4)
    X = -2.0 * gd * (np.eye(3) - 3.0 * a2)
    xx = float(np.sum(X * X))
    if xx == 0:
        raise ParameterError("a2 is isotropic (a2 = delta/3): the isotropic model cannot fix C_i")
    ci = float(np.sum(X * flow) / xx)
    nf = float(np.linalg.norm(flow))
    resid = float(np.linalg.norm(flow - ci * X) / nf) if nf > 0 else 0.0

    basis = _sym_basis()

    def lhs(C):
        return (C @ a2 + a2 @ C - 2.0 * np.einsum("kl,klij->ij", C, a4)
                - (2.0 / 3.0) * C + (2.0 / 3.0) * a2 * np.trace(C))

    M = np.array([lhs(B).ravel() for B in basis]).T  # (9 equations, 6 unknowns)
    u, sv, vt = np.linalg.svd(M, full_matrices=False)
    rank = int(np.sum(sv > 1e-10 * sv[0])) if sv[0] > 0 else 0
    coeff = np.linalg.lstsq(M, (flow / (3.0 * gd)).ravel(), rcond=1e-10)[0]
    C = np.einsum("k,kij->ij", coeff, basis)
    null = np.einsum("k,kij->ij", vt[-1], basis)
    if np.trace(null) < 0:
        null = -null
    return InteractionCoefficient(ci=ci, isotropic_residual=resid, tensor=C, thesis_ci=float(np.trace(C) / 3.0),
                                  rank=rank, null_vector=null, rate=gd)


# ---------------------------------------------------------------------------- Batchelor
def batchelor_extensional_viscosity(phi, aspect_ratio):
    """Batchelor's Trouton ratio for aligned slender fibres in uniaxial extension (eq. 3.33).

    eta_E / eta_s = 3 + (4/3) phi a_r^2 / ln(pi / phi),

    Batchelor's (1971) semi-dilute result for fibres aligned with the stretching axis, meant for
    1/a_r^2 << phi << 1. For a_r = 16.9 and the thesis's NF 1, 5, 16, 31, 46, 64, 90 it is
    3.088, 3.561, 5.237, 8.038, 11.279, 15.657, 22.820 (spec section 1.14).

    Parameters
    ----------
    phi : float or array_like
        Volume fraction in [0, 1); phi = 0 gives 3 (the Newtonian Trouton ratio).
    aspect_ratio : float
        Fibre aspect ratio a_r (> 0).

    Returns
    -------
    float or ndarray
    """
    ar = _positive(aspect_ratio, "aspect_ratio")
    p = np.asarray(phi, float)
    if np.any(~np.isfinite(p)) or np.any(p < 0) or np.any(p >= 1):
        raise ParameterError(f"phi must lie in [0, 1) for eq. 3.33, got {phi!r}")
    with np.errstate(divide="ignore"):
        term = np.where(p > 0, (4.0 / 3.0) * p * ar**2 / np.log(np.pi / np.where(p > 0, p, 1.0)), 0.0)
    e = 3.0 + term
    return float(e) if e.ndim == 0 else e


def thesis_viscosity_fit(phi, theta_deg=0.0):
    """The thesis's fitted relative viscosity of curved rigid fibres in shear (eqs. 4.12-4.13):
    eta = eps theta exp(-alpha theta - zeta_c) + delta tanh(beta theta) + gamma, theta in degrees,
    for a_r = 16.9 and 0.0017 <= phi <= 0.16 (the 1/phi terms diverge below NF = 1). At theta = 0 it
    is gamma(phi), the best numerical proxy the thesis gives for its straight rigid fibres (Figs.
    3.13, 4.6): 1.198, 1.657, 3.471 at NF 16, 46, 90 (PART2_SPEC 1.17). A reference to compare
    with, not a model."""
    phi = np.asarray(phi, float)
    t = np.asarray(theta_deg, float)
    alpha = 0.0007 / phi + 1.2 * phi + 0.005
    beta = 4.2828 * phi**2 - 0.1138 * phi + 0.0022
    gamma = 8904.6471 * phi**4 - 1716.2639 * phi**3 + 118.8461 * phi**2 + 5.2429 * phi + 0.9922
    delta = -747.8328 * phi**3 + 237.5086 * phi**2 - 8.4300 * phi + 0.3531
    eps = 0.01 / phi - 1.5 * phi + 2
    zeta_c = 153.3682 * phi**2 - 61.5718 * phi + 5.8786
    out = eps * t * np.exp(-alpha * t - zeta_c) + delta * np.tanh(beta * t) + gamma
    return float(out) if out.ndim == 0 else out
