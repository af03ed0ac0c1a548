"""How subunits interact inside a particle: bond extension and bending as OpenMM forces.

Extension (thesis eqs. 5.9a, 5.10a): F = k_e (|r_ij| - d_ij) along the bond, k_e = (pi a / 2) E,
i.e. a harmonic bond U = k_e (r - d)^2 / 2 (:class:`openmm.HarmonicBondForce`).

Bending (eqs. 5.9b, 5.10b): the thesis's bending torque is T = k_b (theta - theta_eq) with
k_b = (pi a^3 / 8) E, applied through an *equivalent force* built from the subunit velocities
over one step (eqs. 5.11-5.12). That form is not conservative and depends on the time step. We
use instead a conservative three-body potential whose torque for small deflections is exactly
the thesis's k_b (theta - theta_eq):

* straight joints (theta_eq = pi):  U = k_b (1 + cos theta)           ~ k_b (pi - theta)^2 / 2
* bent joints:  U = k_b (cos theta - cos theta_eq)^2 / (2 sin^2 theta_eq) ~ k_b (theta - theta_eq)^2 / 2

Both are smooth functions of the positions (no angle derivative singularity at theta = pi, which
matters for straight chains), with cos theta taken from the three pair distances (law of
cosines), so they also hold across periodic boundaries. Torsion (eq. 5.10c) is omitted, as in
the thesis: an arc-shaped chain therefore has no resistance to twisting out of its plane; build a
cross-braced spaceframe for a rigidly curved particle.
"""

from __future__ import annotations

import numpy as np
import openmm as mm

__all__ = ["bond_force", "bending_force", "STRAIGHT_TOLERANCE", "BENDING_EXPRESSION"]

# Rest angles within this of pi (radians) are treated as straight joints: the bent form divides
# by sin^2 of the rest angle, which rounding makes tiny but non-zero for collinear bonds.
STRAIGHT_TOLERANCE = 1e-5

BENDING_EXPRESSION = (
    "kb*select(straight, 1 + c, 0.5*(c - c0)^2/s0sq);"
    "c = (d12^2 + d32^2 - d13^2)/(2*d12*d32);"
    "d12 = distance(p1, p2); d32 = distance(p3, p2); d13 = distance(p1, p3)"
)


def bond_force(bonds, rest_lengths, k_bond, *, periodic=False) -> mm.HarmonicBondForce:
    """Harmonic extension bonds, U = k (r - d)^2 / 2 with k = (pi a / 2) E (eq. 5.9a)."""
    f = mm.HarmonicBondForce()
    for (i, j), d, k in zip(np.asarray(bonds), np.asarray(rest_lengths), np.asarray(k_bond)):
        if k > 0:
            f.addBond(int(i), int(j), float(d), float(k))
    f.setUsesPeriodicBoundaryConditions(periodic)
    f.setName("BondExtension")
    return f


def bending_parameters(rest_angles):
    """Per-triplet (straight, c0, s0sq) for :data:`BENDING_EXPRESSION`."""
    th = np.asarray(rest_angles, float)
    straight = (np.pi - th) < STRAIGHT_TOLERANCE
    c0 = np.where(straight, -1.0, np.cos(th))
    s0sq = np.where(straight, 1.0, np.sin(th) ** 2)
    return straight.astype(float), c0, s0sq


def bending_force(angles, rest_angles, k_angle, *, periodic=False) -> mm.CustomCompoundBondForce | None:
    """Conservative bending joints with small-deflection stiffness k_b = (pi a^3 / 8) E (eq. 5.9b)."""
    angles = np.asarray(angles)
    keep = np.asarray(k_angle) > 0
    if not np.any(keep):
        return None
    f = mm.CustomCompoundBondForce(3, BENDING_EXPRESSION)
    for name in ("kb", "straight", "c0", "s0sq"):
        f.addPerBondParameter(name)
    straight, c0, s0sq = bending_parameters(rest_angles)
    for t in np.flatnonzero(keep):
        f.addBond([int(v) for v in angles[t]], [float(k_angle[t]), straight[t], c0[t], s0sq[t]])
    f.setUsesPeriodicBoundaryConditions(periodic)
    f.setName("BondBending")
    return f
