"""The force of the fluid on each subunit, from an engine's state (for stresses and checks).

Overdamped schemes (euler, heun) carry no inertia, so at every configuration the fluid's force
on a subunit - Stokes drag relative to the flow and the wake, plus the lubrication films -
balances the bonds' force exactly: F_fluid = -F_bonds(x). With inertia (eq. 5.15) the fluid's
force follows from the velocities: F_fluid = -zeta (v - v_inf(x)) - L(x) v + g(x), where L and g
are the lubrication resistance and its flow term (:func:`openmm_fibre.interactions.pairs.lubrication_matrix`).
(The wake is refused with inertia, capability 'wake-needs-overdamped'.)
"""

from __future__ import annotations

import numpy as np

__all__ = ["fluid_forces", "OVERDAMPED_SCHEMES"]

OVERDAMPED_SCHEMES = ("overdamped", "euler", "heun")


def fluid_forces(scheme, x, v, conservative, layout, viscosity, flow, *, rate=None, interactions=None,
                 cell=None, shear=0.0):
    """(N, 3) force of the fluid on each subunit.

    Parameters
    ----------
    scheme : str
        The engine's scheme ("overdamped"/"euler", "heun", "exponential", "trapezoidal").
    x, v : (N, 3) arrays
        Positions (particles whole) and velocities.
    conservative : (N, 3) array
        Bond and bending forces at ``x``.
    layout : SubunitLayout
    viscosity : float
    flow : LinearFlow or FieldFlow
        The imposed flow; ``rate`` (default ``flow.rate``) scales its unit velocity.
    interactions, cell, shear
        Lubrication settings, the Lees-Edwards cell and its shear displacement (inertial only).
    """
    conservative = np.asarray(conservative, float)
    if scheme in OVERDAMPED_SCHEMES:
        return -conservative
    rate = flow.rate if rate is None else rate
    drag = layout.drag(viscosity)[:, None]
    out = -drag * (np.asarray(v, float) - rate * flow.unit_velocity(x))
    if interactions is not None and interactions.lubrication:
        from openmm_fibre.interactions.pairs import lubrication_matrix

        gradient = rate * flow.unit_gradient if hasattr(flow, "unit_gradient") else None
        L, g = lubrication_matrix(x, layout.particle_of, layout.radius, viscosity, interactions, cell, shear, gradient)
        if L.nnz:
            out += (-(L @ np.asarray(v, float).ravel()) + g).reshape(out.shape)
    return out
