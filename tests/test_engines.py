"""The two engines against each other, against exact discrete solutions, and the stability limit."""

import numpy as np
import pytest

from openmm_fibre.flows.linear import PlanarExtension, SimpleShear, flow_from_gradient
from openmm_fibre.engines.simulation import FibreSimulation
from openmm_fibre.particles.species import Species
from openmm_fibre.engines.stability import TimeStepError, max_stiffness_eigenvalue, scheme_limit, stable_time_step


def flexible_particles():
    """A wavy chain with bending at bent joints and cross braces, and a straight chain (straight
    joints): every force term of the core engine is active."""
    n = 12
    s = np.arange(n) * 2.0
    pos = np.c_[1.5 * np.sin(s / 4), s, 0.3 * np.cos(s / 3)]
    bonds = [[i, i + 1] for i in range(n - 1)] + [[i, i + 2] for i in range(0, n - 2, 3)]
    wavy = Species("wavy", pos, bonds, 50.0, 10.0, angles=[[i - 1, i, i + 1] for i in range(1, n - 1)],
                   bending_E=40.0, mass=0.3, orientation_kind="end_to_end")
    line = np.c_[np.zeros(6), np.zeros(6), 2.0 * np.arange(6)] + [5.0, 0.0, 0.0]
    # Start the straight chain slightly bent so its straight-joint terms carry force.
    line[3, 0] += 0.2
    straight = Species("line", line, [[i, i + 1] for i in range(5)], 60.0, 0.0,
                       angles=[[i - 1, i, i + 1] for i in range(1, 5)], bending_E=60.0, mass=0.3,
                       rest_angles=np.full(4, np.pi), orientation_kind="end_to_end")
    return [wavy, straight]


GENERAL_FLOW = flow_from_gradient([[0.1, 1.0, 0.2], [0.0, -0.3, 0.1], [0.05, 0.0, 0.2]], 0.8)


@pytest.mark.parametrize("scheme", ["overdamped", "exponential", "trapezoidal"])
def test_reference_engine_matches_openmm_reference_platform(scheme):
    """Acceptance 4: two independent implementations of the same equations agree to 1e-8
    (relative) after 1,000 steps of flexible particles with every force term on."""
    parts = flexible_particles()
    sims = [FibreSimulation(parts, GENERAL_FLOW, 2.0, 1e-3, scheme, engine=e, platform="Reference")
            for e in ("openmm", "reference")]
    for s in sims:
        s.step(1000)
    (x1, v1), (x2, v2) = sims[0].state(), sims[1].state()
    x0 = np.concatenate([p.positions for p in parts])
    assert np.abs(x2 - x0).max() > 1.0  # the particles did move and deform
    assert np.abs(x1 - x2).max() <= 1e-8 * np.abs(x2).max()
    assert np.abs(v1 - v2).max() <= 1e-8 * np.abs(v2).max()
    # 1000 strain steps of 1e-3 (the time step is 1e-3 / 0.8 at rate 0.8)
    assert sims[0].strain == pytest.approx(1.0, rel=1e-12)


def test_bonded_forces_agree_between_engines():
    """Forces of the OpenMM System and the NumPy force field at a deformed configuration."""
    parts = flexible_particles()
    sims = [FibreSimulation(parts, SimpleShear(), 1.0, 1e-3, "overdamped", engine=e, platform="Reference")
            for e in ("openmm", "reference")]
    f1, f2 = sims[0].engine.forces(), sims[1].engine.forces()
    assert np.abs(f1).max() > 1.0
    np.testing.assert_allclose(f1, f2, rtol=0, atol=1e-10 * np.abs(f2).max())


def test_bending_stiffness_matches_thesis_for_small_deflection():
    """The conservative joint's torque for a small deflection d is k_b d, k_b = pi a^3 E / 8
    (thesis eqs. 5.9b, 5.10b): check the energy of a bent three-bead chain, both joint forms."""
    from openmm_fibre.engines.reference.engine import _ForceField

    E = 100.0
    kb = np.pi / 8 * E
    for theta0 in (np.pi, 2.5):
        d = 1e-3
        th = theta0 - d
        pos = np.array([[2.0, 0, 0], [0, 0, 0], [2 * np.cos(th), 2 * np.sin(th), 0]])
        ff = _ForceField(3, np.zeros((0, 2), int), [], [], [[0, 1, 2]], [theta0], [kb])
        assert ff.energy(pos) == pytest.approx(0.5 * kb * d**2, rel=2e-3)


@pytest.mark.parametrize("engine", ["openmm", "reference"])
def test_lone_subunit_follows_the_flow_exactly(engine):
    """Exact discrete solution: forward Euler on dr/dt = K r in planar extension gives
    x_n = x_0 (1 + dt)^n, y_n = y_0 (1 - dt)^n; then a rate reversal runs it back along y."""
    sp = Species("one", [[1.0, 2.0, 0.5]], np.zeros((0, 2), int), [], [])
    sim = FibreSimulation([sp], PlanarExtension(1.0), 1.0, 1e-3, "overdamped", engine=engine, platform="Reference")
    sim.step(500)
    x, v = sim.state()
    np.testing.assert_allclose(x[0], [1.0 * 1.001**500, 2.0 * 0.999**500, 0.5], rtol=1e-12)
    sim.set_rate(-1.0)
    sim.step(500)
    x2, _ = sim.state()
    np.testing.assert_allclose(x2[0], [1.0 * 1.001**500 * 0.999**500, 2.0 * 0.999**500 * 1.001**500, 0.5], rtol=1e-12)
    assert sim.strain == pytest.approx(1.0, rel=1e-12)


def test_inertial_subunit_relaxes_to_flow_velocity():
    """A free subunit started at rest in shear relaxes to the fluid velocity with the
    drag time m / zeta (exact for the exponential scheme at a fixed position)."""
    sp = Species("one", [[0.0, 3.0, 0.0]], np.zeros((0, 2), int), [], [], mass=0.5)
    sim = FibreSimulation([sp], SimpleShear(), 1.0, 1e-3, "exponential", engine="openmm", platform="Reference")
    sim.engine.context.setVelocities(np.zeros((1, 3)))
    sim.step(1)
    x, v = sim.state()
    tau = 0.5 / (6 * np.pi)
    assert v[0, 0] == pytest.approx(3.0 * (1 - np.exp(-1e-3 / tau)), rel=1e-12)


def test_bent_joint_torque_is_the_thesis_law_at_large_deflection():
    """A bent joint's energy is k_b (theta - theta_eq)^2 / 2 exactly (torque k_b (theta - theta_eq),
    eq. 5.10b) even far from its rest angle, in both engines' force fields (energies and forces
    from the OpenMM System agree with the NumPy one)."""
    from openmm_fibre.engines.reference.engine import _ForceField

    kb = np.pi / 8 * 100.0
    theta0 = np.pi - 0.05  # a nearly straight rest angle, as on a slightly curved fibre
    for th in (theta0 - 0.6, theta0 - 0.15, theta0 + 0.03):
        pos = np.array([[2.0, 0, 0], [0, 0, 0], [2 * np.cos(th), 2 * np.sin(th), 0]])
        ff = _ForceField(3, np.zeros((0, 2), int), [], [], [[0, 1, 2]], [theta0], [kb])
        assert ff.energy(pos) == pytest.approx(0.5 * kb * (th - theta0) ** 2, rel=1e-9)
        # Bonds at their rest length (no force): a species needs E > 0 bonds to be one body.
        sp = Species("joint", pos, [[0, 1], [1, 2]], 1.0, 0.0, angles=[[0, 1, 2]], bending_E=100.0,
                     rest_angles=[theta0])
        sims = [FibreSimulation([sp], SimpleShear(), 1.0, 1e-4, "overdamped", engine=e, platform="Reference",
                                check_stability=False) for e in ("openmm", "reference")]
        f1, f2 = sims[0].engine.forces(), sims[1].engine.forces()
        np.testing.assert_allclose(f1, f2, atol=1e-9 * np.abs(f2).max())
        # torque about the vertex from the force on bead 3 equals k_b (theta - theta0)
        torque = np.cross(pos[2] - pos[1], f2[2])[2]
        assert torque == pytest.approx(-kb * (th - theta0), rel=1e-9)


def test_rate_schedule_is_part_of_the_stability_check():
    """dt is in strain: a slower rate later in the run means a longer time step. A rate the
    step would be unstable at is refused up front, and so is set_rate to it mid-run."""
    sp = dumbbell(1000.0)
    limit, _ = stable_time_step([sp], 1.0, "overdamped")
    dt = 0.5 * limit
    with pytest.raises(TimeStepError, match="slowest flow rate 0.25"):
        FibreSimulation([sp], SimpleShear(1.0), 1.0, dt, "overdamped", engine="reference", rates=[0.25])
    sim = FibreSimulation([sp], SimpleShear(1.0), 1.0, dt, "overdamped", engine="reference", rates=[-0.8])
    sim.set_rate(-0.8)
    with pytest.raises(TimeStepError, match="exceed the stability limit"):
        sim.set_rate(0.25)


def dumbbell(k_E=100.0, mass=1.0):
    return Species("db", [[0, 0, 0], [3.0, 0, 0]], [[0, 1]], k_E, 0.0, mass=mass)


def test_stiffness_eigenvalue_of_dumbbell():
    """Closed form: a dumbbell of bond stiffness k has Hessian eigenvalue 2k."""
    sp = dumbbell(100.0)
    k = 0.5 * np.pi * 100.0
    assert max_stiffness_eigenvalue(sp) == pytest.approx(2 * k, rel=1e-6)


def test_overdamped_limit_closed_form():
    """Forward Euler on x' = -(lam/zeta) x is stable for dt < 2 zeta / lam."""
    assert scheme_limit("overdamped", 10.0, 3.0) == pytest.approx(0.6)


@pytest.mark.parametrize("scheme", ["overdamped", "exponential", "trapezoidal"])
def test_time_step_limit_is_sharp(scheme):
    """Below the computed limit a perturbed dumbbell decays; 20% above it, it grows tenfold; the
    simulation refuses the larger step with a message giving the limit."""
    sp = dumbbell(1000.0, mass=0.05)
    eta = 1.0
    limit, _ = stable_time_step([sp], eta, scheme)

    def amplitude_after(dt, steps=400):
        sim = FibreSimulation([sp], SimpleShear(1.0), eta, dt, scheme, engine="reference", check_stability=False)
        sim.engine.x[1, 0] += 0.01
        sim.step(steps)
        return abs(np.linalg.norm(sim.engine.x[1] - sim.engine.x[0]) - 3.0)

    assert amplitude_after(0.9 * limit) < 0.01
    assert amplitude_after(1.2 * limit) > 0.1  # ten times the initial perturbation
    with pytest.raises(TimeStepError, match=f"{limit:.4g}"):
        FibreSimulation([sp], SimpleShear(1.0), eta, 1.2 * limit, scheme, engine="reference")
