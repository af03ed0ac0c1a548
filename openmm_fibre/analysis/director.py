"""The classical director model in a 2D field: Jeffery's equation (thesis eq. 2.2) for one
orientation vector carried along the streamline through its centre (the approach of Vincent and
Agassant that thesis chapter 7 compares with).

The centre moves with the fluid, dx/dt = v(x); the unit director p turns as

    dp/dt = W . p + lambda (D . p - (p . D . p) p),    lambda = (r_e^2 - 1) / (r_e^2 + 1),

with D and W the rate-of-strain and vorticity tensors of the velocity gradient at the centre only,
from the finite-element solution itself (:meth:`FieldFlow.exact_gradient`). Unlike the particle
simulation, the flow is sampled at one point and the particle has no width.
"""

from __future__ import annotations

import numpy as np
from scipy.integrate import solve_ivp

__all__ = ["director_path", "jeffery_rate"]


def jeffery_rate(p, L, lam):
    """dp/dt of Jeffery's equation for directors p (..., 3) in gradients L (..., 3, 3), [i, j] = dv_i/dx_j."""
    D = 0.5 * (L + np.swapaxes(L, -1, -2))
    W = 0.5 * (L - np.swapaxes(L, -1, -2))
    Dp = np.einsum("...ij,...j->...i", D, p)
    return np.einsum("...ij,...j->...i", W, p) + lam * (Dp - np.einsum("...i,...i->...", p, Dp)[..., None] * p)


def director_path(flow, position, orientation, strain, aspect_ratio, *, n_out=500, rtol=1e-9, atol=1e-9):
    """Integrate the director model from ``position`` (particle units) and ``orientation``.

    Parameters
    ----------
    flow : FieldFlow
        The field (its FE solution is sampled, not the tabulation).
    position : (3,) float
        Start of the centre, in particle units.
    orientation : (3,) float
        Initial director (normalised here).
    strain : float
        Strain to integrate to (time = strain / |rate|).
    aspect_ratio : float
        Effective aspect ratio r_e of the Jeffery particle (for example
        :attr:`Species.effective_aspect_ratio`, the free-draining value a rigid spaceframe follows).
    n_out : int
        Output points, equally spaced in strain.

    Returns
    -------
    dict with ``strain`` (n,), ``position`` (n, 3), ``orientation`` (n, 3), ``alpha`` (n,) the
    in-plane angle atan2(p_y, p_x) in degrees (unwrapped), and ``ended``: None, or why the
    integration stopped early (the centre left the mesh).
    """
    lam = (aspect_ratio**2 - 1.0) / (aspect_ratio**2 + 1.0)
    rate = abs(flow.rate)
    p0 = np.asarray(orientation, float)
    p0 = p0 / np.linalg.norm(p0)
    y0 = np.r_[np.asarray(position, float), p0]

    def rhs(t, y):
        x, p = y[:3], y[3:]
        v = flow.exact_velocity(x[None])[0]
        L = flow.exact_gradient(x[None])[0]
        if not np.all(np.isfinite(v)) or not np.all(np.isfinite(L)):
            raise _Outside(t)
        return np.r_[v, jeffery_rate(p, L, lam)]

    strains = np.linspace(0.0, float(strain), int(n_out))
    times = strains / rate
    out_t, out_y = [0.0], [y0]
    ended = None
    y = y0
    for a, b in zip(times[:-1], times[1:]):
        try:
            sol = solve_ivp(rhs, (a, b), y, rtol=rtol, atol=atol, method="DOP853")
        except _Outside as e:
            ended = f"the centre left the mesh at strain {e.t * rate:.6g}"
            break
        if not sol.success:
            ended = f"integration failed at strain {a * rate:.6g}: {sol.message}"
            break
        y = sol.y[:, -1].copy()
        y[3:] /= np.linalg.norm(y[3:])
        out_t.append(b)
        out_y.append(y)
    Y = np.array(out_y)
    P = Y[:, 3:]
    alpha = np.degrees(np.unwrap(np.arctan2(P[:, 1], P[:, 0])))
    return {"strain": np.array(out_t) * rate, "position": Y[:, :3], "orientation": P, "alpha": alpha, "ended": ended}


class _Outside(Exception):
    def __init__(self, t):
        super().__init__(t)
        self.t = t
