"""The engine protocol: both engines implement it, and the force of the fluid on each subunit
(what the stress of a suspension is built from) matches an independent rigid-body calculation."""

import numpy as np
import pytest

from openmm_fibre.engines.base import Engine
from openmm_fibre.engines.simulation import FibreSimulation
from openmm_fibre.engines.stability import stable_time_step
from openmm_fibre.flows.linear import SimpleShear
from openmm_fibre.particles.builders import BUILDERS
from openmm_fibre.particles.layout import stokes_drag

ETA = 2.0


def _rigid_fluid_forces(x, gradient, viscosity, radius=1.0):
    """F_i = zeta (u(x_i) - U - w x r_i) for a rigid free-draining body: its velocity U and spin w
    make the drag force- and torque-free (sum F = 0, sum r x F = 0), solved from the positions."""
    c = x.mean(axis=0)
    r = x - c
    inertia = np.sum(np.einsum("ij,ij->i", r, r)) * np.eye(3) - r.T @ r
    w = np.linalg.solve(inertia, np.cross(r, r @ gradient.T).sum(axis=0))
    zeta = float(stokes_drag(viscosity, radius))
    return zeta * (r @ gradient.T - np.cross(w, r))


@pytest.mark.parametrize("engine", ["openmm", "reference"])
def test_both_engines_implement_the_protocol(engine):
    rod = BUILDERS["square_rod"](levels=3, E=1e3, G=1e3)
    sim = FibreSimulation([rod], SimpleShear(), ETA, 1e-3, engine=engine)
    assert isinstance(sim.engine, Engine)
    assert sim.engine.fluid_forces().shape == (rod.n_subunits, 3)


@pytest.mark.parametrize("scheme, mass, tol", [("heun", 1.0, 2e-3), ("exponential", 1e-4, 2e-3)])
def test_fluid_forces_of_a_stiff_rod_are_the_rigid_body_drag(scheme, mass, tol):
    """A stiff rod in shear (E = 2e4) moves as a rigid body to O(1/E); the fluid's force on each
    subunit is then the drag of that rigid motion, computed here from the positions alone. Both
    engines agree with each other to 1e-8 and with the rigid body to ``tol`` of the largest force."""
    rod = BUILDERS["square_rod"](levels=4, E=2e4, G=2e4).with_mass(mass).oriented([0.8, 0.6, 0.3])
    flow = SimpleShear()
    dt = 0.8 * stable_time_step([rod], ETA, scheme, 1.0)[0]
    results = {}
    for engine in ("openmm", "reference"):
        sim = FibreSimulation([rod], flow, ETA, dt, scheme, engine=engine)
        sim.run_to(0.3)
        results[engine] = (sim.state()[0], sim.fluid_forces())
    (xo, fo), (xr, fr) = results["openmm"], results["reference"]
    np.testing.assert_allclose(fo, fr, rtol=0, atol=1e-8 * np.abs(fr).max())
    rigid = _rigid_fluid_forces(xr, flow.rate * flow.unit_gradient, ETA)
    assert np.abs(fr - rigid).max() < tol * np.abs(rigid).max()
    assert np.abs(fr.sum(axis=0)).max() < 1e-6 * np.abs(fr).max()      # a free body: no net force
