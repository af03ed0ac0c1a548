"""How subunits interact inside a particle: bond extension and bending as OpenMM forces.

Extension (thesis eqs. 5.9a, 5.10a): F = k_e (|r_ij| - d_ij) along the bond, k_e = (pi a / 2) E,
i.e. a harmonic bond U = k_e (r - d)^2 / 2 (:class:`openmm.HarmonicBondForce`).

Bending (eqs. 5.9b, 5.10b): the thesis's bending torque is T = k_b (theta - theta_eq) with
k_b = (pi a^3 / 8) E, applied through an *equivalent force* built from the subunit velocities
over one step (eqs. 5.11-5.12). That form is not conservative and depends on the time step. We
use instead conservative three-body joints whose torque is the thesis's k_b (theta - theta_eq):

* straight joints (theta_eq = pi):  U = k_b (1 + cos theta)         ~ k_b (pi - theta)^2 / 2,
  smooth everywhere (no angle-derivative singularity at theta = pi, which matters for straight
  chains), with cos theta from the three pair distances (law of cosines);
* bent joints:  U = k_b (theta - theta_eq)^2 / 2, exactly the thesis's torque at any deflection.
  Without torsion the straight configuration of a bent joint is a cone point of U (the joint
  may bend towards any direction around the bond), as it must be.

Torsion (eq. 5.10c) is omitted, as in
the thesis: an arc-shaped chain therefore has no resistance to twisting out of its plane; build a
cross-braced spaceframe for a rigidly curved particle.
"""

from __future__ import annotations

import numpy as np
import openmm as mm

__all__ = ["bond_force", "bending_forces", "is_straight", "STRAIGHT_TOLERANCE"]

# Rest angles within this of pi (radians) are treated as straight joints: the bent form divides
# by sin^2 of the rest angle, which rounding makes tiny but non-zero for collinear bonds.
STRAIGHT_TOLERANCE = 1e-5

STRAIGHT_EXPRESSION = (
    "kb*(1 + c);"
    "c = (d12^2 + d32^2 - d13^2)/(2*d12*d32);"
    "d12 = distance(p1, p2); d32 = distance(p3, p2); d13 = distance(p1, p3)"
)
BENT_EXPRESSION = "0.5*kb*(angle(p1, p2, p3) - theta0)^2"


def bond_force(bonds, rest_lengths, k_bond, *, periodic=False) -> mm.HarmonicBondForce:
    """Harmonic extension bonds, U = k (r - d)^2 / 2 with k = (pi a / 2) E (eq. 5.9a)."""
    f = mm.HarmonicBondForce()
    for (i, j), d, k in zip(np.asarray(bonds), np.asarray(rest_lengths), np.asarray(k_bond)):
        if k > 0:
            f.addBond(int(i), int(j), float(d), float(k))
    f.setUsesPeriodicBoundaryConditions(periodic)
    f.setName("BondExtension")
    return f


def is_straight(rest_angles) -> np.ndarray:
    """Which joints are straight (rest angle within :data:`STRAIGHT_TOLERANCE` of pi)."""
    return (np.pi - np.asarray(rest_angles, float)) < STRAIGHT_TOLERANCE


def bending_forces(angles, rest_angles, k_angle, *, periodic=False) -> list:
    """Conservative bending joints, torque k_b (theta - theta_eq), k_b = (pi a^3 / 8) E (eq. 5.9b):
    one CustomCompoundBondForce for straight joints and one for bent joints (either may be absent)."""
    angles = np.asarray(angles).reshape(-1, 3)
    k_angle = np.asarray(k_angle, float)
    straight = is_straight(rest_angles)
    forces = []
    for name, expr, pick in (("BendingStraight", STRAIGHT_EXPRESSION, straight),
                             ("BendingBent", BENT_EXPRESSION, ~straight)):
        sel = np.flatnonzero(pick & (k_angle > 0))
        if not len(sel):
            continue
        f = mm.CustomCompoundBondForce(3, expr)
        f.addPerBondParameter("kb")
        if name == "BendingBent":
            f.addPerBondParameter("theta0")
        for t in sel:
            params = [float(k_angle[t])] + ([float(rest_angles[t])] if name == "BendingBent" else [])
            f.addBond([int(v) for v in angles[t]], params)
        f.setUsesPeriodicBoundaryConditions(periodic)
        f.setName(name)
        forces.append(f)
    return forces
