"""How a chain fibre turns as a whole (thesis eqs. 3.28-3.31, section 3.3.3).

Its angular velocity is w = w_J + w_Delta (3.28): Jeffery's rate for the stated aspect ratio
(3.29), which carries no spin about P, plus a deviational rate from the moment of the
interaction forces about the centre of mass (3.30-3.31). Eq. 3.31 is linear in |w_Delta| and has
the closed form w_Delta = M / (zeta Mhat.I_g.Mhat), I_g = sum_nu (|R|^2 delta - R R), a
Rayleigh quotient of the full resistance solve (zeta I_g)^-1 M (offered as ``"tensor"``).
"""

from __future__ import annotations

import numpy as np

from openmm_fibre.chain.shape import rotation_matrices
from openmm_fibre.errors import ParameterError

__all__ = ["cross", "jeffery_angular_velocity", "gyration_tensors", "deviational_angular_velocity", "rotation_matrices",
           "DEVIATION_SOLVES", "GYRATION_FLOOR"]

DEVIATION_SOLVES = ("scalar", "tensor")
# Eq. 3.31's denominator is floored at this fraction of sum |R|^2 (A32): a moment nearly along a
# straight fibre's axis meets almost no rotational drag in the bead model.
GYRATION_FLOOR = 1e-6


def cross(a, b) -> np.ndarray:
    """a x b over the last axis (broadcasting); numpy.cross without its per-call overhead."""
    a0, a1, a2 = a[..., 0], a[..., 1], a[..., 2]
    b0, b1, b2 = b[..., 0], b[..., 1], b[..., 2]
    return np.stack([a1 * b2 - a2 * b1, a2 * b0 - a0 * b2, a0 * b1 - a1 * b0], axis=-1)


def jeffery_angular_velocity(P, gradient, aspect_ratio) -> np.ndarray:
    """Eq. 3.29: w_J = P x [ (a_r^2/(a_r^2+1)) K.P - (1/(a_r^2+1)) K^T.P ], for P (..., 3) unit
    vectors and the velocity gradient K (``K[i, j] = dv_i/dx_j``); dP/dt = w_J x P is Jeffery's
    equation (2.2) with lambda = (a_r^2-1)/(a_r^2+1). Perpendicular to P: no spin. ``aspect_ratio``
    is a number or an array broadcasting against P[..., :1] (one per fibre: shape (NF, 1))."""
    r2 = np.asarray(aspect_ratio, float) ** 2
    K = np.asarray(gradient, float)
    P = np.asarray(P, float)
    return cross(P, (r2 / (r2 + 1.0)) * (P @ K.T) - (1.0 / (r2 + 1.0)) * (P @ K))


def gyration_tensors(R) -> np.ndarray:
    """I_g = sum_nu (|R_nu|^2 delta - R_nu R_nu) per fibre, for offsets R (NF, NE, 3) from the
    centre of mass: (NF, 3, 3). zeta I_g is the rotational drag of a rigid free-draining chain."""
    R = np.asarray(R, float)
    r2 = np.einsum("fni,fni->f", R, R)
    return r2[:, None, None] * np.eye(3) - np.einsum("fni,fnj->fij", R, R)


def deviational_angular_velocity(R, moments, drag, solve="scalar") -> tuple[np.ndarray, int]:
    """w_Delta of eqs. 3.30-3.31 per fibre, and how many denominators hit the floor (A32).

    Parameters
    ----------
    R : (NF, NE, 3) bead offsets from each fibre's centre of mass
    moments : (NF, 3) moments M = sum R x F_int of the interaction forces (3.30)
    drag : float
        Bead drag zeta = 6 pi eta a.
    solve : {"scalar", "tensor"}
        "scalar": the closed form of 3.31, w = M / (zeta Mhat.I_g.Mhat), w = 0 where M = 0;
        "tensor": the full solve (zeta I_g)^-1 M, with I_g's eigenvalues floored (the spin of a
        straight chain has none).
    """
    if solve not in DEVIATION_SOLVES:
        raise ParameterError(f"deviation solve must be one of {DEVIATION_SOLVES}, got {solve!r}")
    R = np.asarray(R, float)
    M = np.asarray(moments, float)
    Ig = gyration_tensors(R)
    floor = GYRATION_FLOOR * np.einsum("fni,fni->f", R, R)
    if solve == "tensor":
        ev, vec = np.linalg.eigh(Ig)
        hits = int(np.sum(ev < floor[:, None]))
        ev = np.maximum(ev, floor[:, None])
        w = np.einsum("fij,fj,fkj,fk->fi", vec, 1.0 / ev, vec, M) / drag
        return w, hits
    norm = np.linalg.norm(M, axis=1)
    out = np.zeros_like(M)
    live = norm > 0
    if not np.any(live):
        return out, 0
    m = M[live] / norm[live, None]
    q = np.einsum("fi,fij,fj->f", m, Ig[live], m)
    hits = int(np.sum(q < floor[live]))
    q = np.maximum(q, floor[live])
    out[live] = M[live] / (drag * q[:, None])
    return out, hits
