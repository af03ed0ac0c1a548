"""What the fluid does: imposed linear flows v_inf(r) = rate * K_hat . r (thesis eq. 5.6, section 5.2.6).

(Non-linear 2D fields from finite-element solutions are :class:`openmm_fibre.flows.fieldflow.FieldFlow`;
both kinds offer ``rate``, ``velocity``, ``unit_velocity``, ``with_rate``, ``velocity_expression``
and ``tabulated_functions``, which is all the engines use.)

A flow is a unit-rate velocity-gradient tensor ``K_hat`` (``gradient[i][j] = dv_i / dx_j``) and a
rate. Strain is measured as ``rate * time``, so with the thesis's shear rate of 1 a strain unit is
a time unit. The rate may change during a run (``Simulation.set_rate``); the tensor may not.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from openmm_fibre.errors import ParameterError

__all__ = ["LinearFlow", "SimpleShear", "PlanarExtension", "UniaxialExtension", "flow_from_gradient"]


@dataclass(frozen=True, eq=False)
class LinearFlow:
    """A homogeneous linear flow v(r) = rate * unit_gradient . r.

    Parameters
    ----------
    unit_gradient : (3, 3) array
        Velocity gradient at unit rate, ``[i][j] = dv_i/dx_j`` (1/strain).
    rate : float
        Rate multiplying the tensor (shear rate for shear, extension rate for extension).
        Time runs in units of 1/|rate|: strain = |rate| * t. Negative rates reverse the flow.
    name : str
        For reports.
    """

    unit_gradient: np.ndarray
    rate: float = 1.0
    name: str = "gradient"

    def __post_init__(self):
        K = np.array(self.unit_gradient, dtype=float)
        if K.shape != (3, 3) or not np.all(np.isfinite(K)):
            raise ParameterError("a velocity gradient must be a finite 3x3 tensor")
        if abs(np.trace(K)) > 1e-12 * max(1.0, np.abs(K).max()):
            raise ParameterError(f"the velocity gradient must be traceless (incompressible), trace = {np.trace(K):.6g}")
        if not np.isfinite(self.rate) or self.rate == 0:
            raise ParameterError(f"flow rate must be finite and non-zero, got {self.rate}")
        K.setflags(write=False)
        object.__setattr__(self, "unit_gradient", K)
        object.__setattr__(self, "rate", float(self.rate))

    @property
    def gradient(self) -> np.ndarray:
        """The velocity gradient rate * K_hat."""
        return self.rate * self.unit_gradient

    def velocity(self, x) -> np.ndarray:
        """Fluid velocity at positions x (..., 3)."""
        return np.asarray(x, float) @ self.gradient.T

    def unit_velocity(self, x) -> np.ndarray:
        """Velocity at unit rate, K_hat . x, at positions x (..., 3)."""
        return np.asarray(x, float) @ self.unit_gradient.T

    def with_rate(self, rate) -> "LinearFlow":
        return LinearFlow(self.unit_gradient, rate, self.name)

    def velocity_expression(self) -> str:
        """Per-DOF OpenMM expression of K_hat . x (non-zero entries only); the integrators
        multiply it by their global ``rate``."""
        comps = "_x(x)", "_y(x)", "_z(x)"
        rows = []
        for i in range(3):
            terms = [f"{float(self.unit_gradient[i, j])!r}*{comps[j]}" for j in range(3) if self.unit_gradient[i, j] != 0.0]
            rows.append(" + ".join(terms) if terms else "0")
        return f"vector({rows[0]}, {rows[1]}, {rows[2]})"

    def tabulated_functions(self) -> dict:
        return {}


def SimpleShear(rate: float = 1.0) -> LinearFlow:
    """Simple shear: flow along +x, gradient along y, vorticity along z (thesis section 5.2.6)."""
    K = np.zeros((3, 3))
    K[0, 1] = 1.0
    return LinearFlow(K, rate, "shear")


def PlanarExtension(rate: float = 1.0) -> LinearFlow:
    """Planar extension: stretching along x, compression along y: v = rate (x, -y, 0)."""
    return LinearFlow(np.diag([1.0, -1.0, 0.0]), rate, "planar_extension")


def UniaxialExtension(rate: float = 1.0) -> LinearFlow:
    """Uniaxial extension along x: v = rate (x, -y/2, -z/2)."""
    return LinearFlow(np.diag([1.0, -0.5, -0.5]), rate, "uniaxial_extension")


def flow_from_gradient(tensor, rate: float = 1.0) -> LinearFlow:
    """A general linear flow, gradient = rate * tensor."""
    return LinearFlow(np.asarray(tensor, float), rate, "gradient")
