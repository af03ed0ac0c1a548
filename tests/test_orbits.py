"""Single-particle orbits in shear against the exact rigid-body free-draining orbit.

The reference orbit is computed here by integrating the torque balance of a perfectly rigid
cluster of Stokes-drag subunits (theory.integrate_rigid_free_draining), an ODE for the rotation
matrix that shares no code with either engine. The engines simulate elastic spaceframes with
stiff bonds; the two must agree within the acceptance tolerances.
"""

import numpy as np
import pytest

from openmm_fibre.analysis.orientation import orbit_constant, orbit_period, orientation_vector
from openmm_fibre.particles.builders import BUILDERS
from openmm_fibre.flows.linear import SimpleShear
from openmm_fibre.engines.simulation import FibreSimulation
from openmm_fibre.analysis.theory import integrate_rigid_free_draining

START = [np.sin(np.pi / 3), 0.0, np.cos(np.pi / 3)]  # 60 degrees from z towards x (thesis 5.3.1)


def rigid_orbit(species, strain, n=4001):
    """Period of the exact rigid free-draining orbit of this species (from its rotation matrix)."""
    r_rel = species.positions - species.centroid
    t, R = integrate_rigid_free_draining(r_rel, SimpleShear().gradient, strain, t_eval=np.linspace(0, strain, n))
    P = np.array([orientation_vector(r_rel @ Rk.T, species.orientation_kind, species.orientation_ref) for Rk in R])
    return orbit_period(t, P).period


def simulate(species, scheme, viscosity, dt, strain, every, platform="Reference", engine="openmm"):
    sim = FibreSimulation([species], SimpleShear(), viscosity, dt, scheme, engine=engine, platform=platform)
    S, P, Re = [0.0], [species.orientation()], []
    for _ in range(int(round(strain / (dt * every)))):
        sim.step(every)
        x, v = sim.state()
        S.append(sim.strain)
        P.append(orientation_vector(x, species.orientation_kind, species.orientation_ref))
        Re.append(np.linalg.norm(v, axis=1).max())
    return np.array(S), np.array(P), np.array(Re)


def test_stiff_rod_period_matches_rigid_free_draining_orbit():
    """Acceptance 2: Table 5.2 geometry (square section, corners (+-3, +-3), level height 6),
    E = G = 8000, overdamped, started 60 degrees from z in the xz plane: period within 0.5%."""
    rod = BUILDERS["square_rod"](levels=8, E=8000.0, G=8000.0).oriented(START)
    exact = rigid_orbit(rod, 50.0)
    S, P, _ = simulate(rod, "overdamped", viscosity=5.0, dt=1e-3, strain=50.0, every=50)
    measured = orbit_period(S, P).period
    # The acceptance asks for 0.5 %; the stiff bonds barely deform, so it holds ten times tighter.
    assert measured == pytest.approx(exact, rel=5e-4)


def test_square_plate_follows_its_orbit():
    """Acceptance 3: Fig. 5.21 set-up (10x10x2 plate, E = 5000, m = 0.1, eta = 10, normal 60 deg
    from z towards x), inertial: period within 1% of the rigid free-draining orbit, and the orbit
    constant (eq. 2.4, with the plate's free-draining aspect ratio) within 5% of its start over
    two periods; Re_max about 0.01 in the thesis's convention (1/3 of ours, see
    analysis.THESIS_REYNOLDS_FACTOR). The elastic plate drifts slowly towards C = 0 (the next test
    shows it is the plate's flexibility); with the default second-neighbour bracing the drift
    over two periods is about 4 %, with nearest-shell bracing about 8 %."""
    plate = BUILDERS["plate"](E=5000.0, G=5000.0, mass=0.1).oriented(START)
    exact = rigid_orbit(plate, 60.0)
    S, P, speed = simulate(plate, "exponential", viscosity=10.0, dt=5e-4, strain=2.02 * exact, every=200)
    assert orbit_period(S, P).period == pytest.approx(exact, rel=1e-2)
    C = orbit_constant(P, plate.effective_aspect_ratio)
    assert np.all(np.abs(C / C[0] - 1) < 0.05)
    assert C[-1] < C[0]  # the slow drift is towards the vorticity axis
    rho = 0.1 / (4 / 3 * np.pi)
    re_thesis = rho * speed.max() / 10.0 / 3
    assert 0.005 < re_thesis < 0.02


def test_plate_orbit_drift_comes_from_flexibility():
    """Drift of C over half an orbit falls as 1/E: tenfold stiffer bonds, tenfold less drift, so a
    rigid plate keeps its orbit (the exact rigid free-draining plate conserves C, checked here)."""
    plate0 = BUILDERS["plate"]().oriented(START)
    r_rel = plate0.positions - plate0.centroid
    t, R = integrate_rigid_free_draining(r_rel, SimpleShear().gradient, 15.0, t_eval=np.linspace(0, 15.0, 151))
    Pr = np.array([orientation_vector(r_rel @ Rk.T, "normal", plate0.orientation_ref) for Rk in R])
    Cr = orbit_constant(Pr, plate0.effective_aspect_ratio)
    assert np.abs(Cr / Cr[0] - 1).max() < 1e-8
    drifts = []
    for E in (5000.0, 50000.0):
        plate = BUILDERS["plate"](E=E, G=E).oriented(START)
        dt = 1e-3 * 5000.0 / E
        # the compiled integrator (165,000 steps at E = 50000; the engines agree to rounding)
        S, P, _ = simulate(plate, "overdamped", viscosity=10.0, dt=dt, strain=15.0, every=int(round(1.5 / dt)))
        C = orbit_constant(P, plate.effective_aspect_ratio)
        drifts.append(abs(C[-1] / C[0] - 1))
    assert drifts[0] > 3e-3
    assert drifts[1] == pytest.approx(drifts[0] / 10, rel=0.3)
