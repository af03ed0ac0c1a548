"""The engine protocol: what every engine offers the driver, the writers and the analyses.

An engine integrates the equations of motion of the subunits of one set of particles in one
flow. The OpenMM engine (:class:`openmm_fibre.engines.openmm.engine.OpenMMEngine`) and the NumPy
reference engine (:class:`openmm_fibre.engines.reference.engine.ReferenceEngine`) implement it;
``FibreSimulation`` drives either. Strain is the time unit (the flow rate times time).
"""

from __future__ import annotations

from typing import Protocol, runtime_checkable

import numpy as np

__all__ = ["Engine"]


@runtime_checkable
class Engine(Protocol):
    """Attributes ``name`` (engine) and ``platform`` (OpenMM platform, or "numpy")."""

    name: str
    platform: str

    def step(self, n: int = 1) -> None:
        """Advance ``n`` steps of the strain step given at construction."""

    def state(self) -> tuple[np.ndarray, np.ndarray]:
        """(positions, velocities), each (N, 3): particles whole, velocities dr/dt of those
        positions (in a Lees-Edwards cell: relative velocity plus the local flow)."""

    @property
    def strain(self) -> float:
        """Strain reached (the integral of |rate| dt)."""

    @property
    def rate(self) -> float:
        """The flow rate now (negative: reversed)."""

    @property
    def shear(self) -> float:
        """Signed shear displacement the Lees-Edwards box has followed (0 in free space)."""

    def set_rate(self, rate: float) -> None:
        """Change the flow rate; the strain step stays, so the time step becomes dt / |rate|."""

    def checkpoint(self) -> bytes:
        """The whole dynamic state, as bytes that :meth:`restore` takes back exactly."""

    def restore(self, data: bytes) -> None:
        """Return to a :meth:`checkpoint`."""

    def conservative_forces(self) -> np.ndarray:
        """(N, 3) bond and bending forces on each subunit at the current positions."""

    def fluid_forces(self) -> np.ndarray:
        """(N, 3) force of the fluid on each subunit now: Stokes drag relative to the imposed flow
        (and the wake), plus the lubrication forces between particles (see
        :func:`openmm_fibre.engines.fluid.fluid_forces`)."""

    def lubrication_statistics(self) -> dict | None:
        """Velocity-solve diagnostics, or None without lubrication."""
