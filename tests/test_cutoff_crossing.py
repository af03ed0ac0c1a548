"""Steps split where a gap crosses the lubrication cutoff (``Interactions.resolve_cutoff``).

The thesis's resistance jumps from 0 to 3 pi eta a^2 / L_lub at the cutoff, so a fixed step
across it is first-order accurate at best. Checked here against independent results: the
closed-form gap of two spheres on the compression axis of planar extension (an exact solution
with the jump in it), a brute-force re-evaluation of which pairs are within the cutoff along
the straight-line motion, agreement of the plugin's crossing mode with the NumPy engine, and
time reversal of Stokes flow."""

import numpy as np
import openmm as mm
import pytest

from openmm_fibre.particles import builders
from openmm_fibre.particles.layout import SubunitLayout
from openmm_fibre.flows.cell import PeriodicCell
from openmm_fibre.flows.linear import PlanarExtension, SimpleShear
from openmm_fibre.interactions.pairs import (CROSSING_MARGIN, LUBRICATION_CROSSING, LUBRICATION_GROUP, Interactions,
                                       cutoff_crossing_time, cutoff_substep, lubrication_force, lubrication_pairs)
from openmm_fibre.engines.simulation import FibreSimulation
from openmm_fibre.particles.species import Species
from openmm_fibre.engines.stability import stable_time_step
from openmm_fibre.particles.suspension import random_suspension

PLATFORMS = [mm.Platform.getPlatform(i).getName() for i in range(mm.Platform.getNumPlatforms())]

ETA, L_LUB, H0, STRAIN = 2.0, 0.5, 2.6, 0.6


def exact_gap(t):
    """Centre distance of two unit spheres on the compression axis of planar extension (rate 1,
    thesis law): dh/dt = -h beyond the cutoff, so h = H0 exp(-t) until h = 2 + L_lub at
    t* = ln(H0 / (2 + L_lub)); within it dh/dt = -h zeta / (zeta + 2 c), c = 3 pi eta / (h - 2),
    i.e. dh/dt = -h (h - 2) / (h - 1), whose solution is h = 1 + sqrt(1 + K exp(-2 (t - t*))),
    K = (2 + L_lub) L_lub."""
    t_star = np.log(H0 / (2 + L_LUB))
    if t <= t_star:
        return H0 * np.exp(-t)
    return 1 + np.sqrt(1 + (2 + L_LUB) * L_LUB * np.exp(-2 * (t - t_star)))


def _sphere():
    return Species("sphere", np.zeros((1, 3)), np.zeros((0, 2), int), np.zeros(0), np.zeros(0), mass=0.01)


def _two_sphere_error(engine, scheme, dt, resolve):
    parts = [_sphere().centred_at([0, H0 / 2, 0]), _sphere().centred_at([0, -H0 / 2, 0])]
    inter = Interactions(lubrication=True, cutoff=L_LUB, contact_gap=1e-3, resolve_cutoff=resolve)
    kw = {"platform": "Reference"} if engine == "openmm" else {}
    sim = FibreSimulation(parts, PlanarExtension(), ETA, dt, scheme, engine=engine, interactions=inter, **kw)
    sim.run_to(STRAIN)
    x = sim.state()[0]
    return abs((x[0, 1] - x[1, 1]) - exact_gap(sim.strain))


def test_the_exact_two_sphere_gap_is_the_closed_form_of_its_equation():
    # the closed form against a numerical quadrature of the same two-phase equation
    from scipy.integrate import solve_ivp

    def rate(t, y):
        gap = y[0] - 2
        c = 3 * np.pi * ETA / gap if gap <= L_LUB else 0.0
        return [-y[0] * 6 * np.pi * ETA / (6 * np.pi * ETA + 2 * c)]

    t_star = np.log(H0 / (2 + L_LUB))
    first = solve_ivp(rate, (0, t_star), [H0], rtol=1e-12, atol=1e-14)
    second = solve_ivp(rate, (t_star, STRAIN), [2 + L_LUB - 1e-14], rtol=1e-12, atol=1e-14)
    assert abs(first.y[0, -1] - (2 + L_LUB)) < 1e-9
    assert abs(second.y[0, -1] - exact_gap(STRAIN)) < 1e-9
    assert 0.1 < exact_gap(STRAIN) - 2 < 0.3          # the pair crossed the cutoff and closed in


@pytest.mark.parametrize("engine", ["reference", "openmm"])
def test_split_steps_step_across_the_resistance_jump_at_the_scheme_order(engine):
    """Euler with split steps converges at first order (error ratio 2 on halving dt) and Heun
    stays within 2e-6 a, two orders of magnitude below its fixed-step error at the jump."""
    euler = [_two_sphere_error(engine, "overdamped", dt, True) for dt in (4e-3, 2e-3, 1e-3)]
    assert all(1.9 < euler[k] / euler[k + 1] < 2.1 for k in range(2)), euler
    heun = [_two_sphere_error(engine, "heun", dt, True) for dt in (4e-3, 2e-3, 1e-3)]
    assert max(heun) < 2e-6, heun
    fixed = _two_sphere_error(engine, "heun", 4e-3, False)
    assert fixed > 100 * heun[0]                       # the jump's first-order error, removed


def _crossing_case(periodic):
    rng = np.random.default_rng(5)
    n = 90
    if periodic:
        cell, shear, rate = PeriodicCell((8.0, 9.0, 8.5)), 0.37, -0.8
    else:
        cell, shear, rate = None, 0.0, 0.0
    x = rng.uniform(0, 1, (n, 3)) * np.array([8.0, 9.0, 8.5])
    w = rng.normal(size=(n, 3))                        # velocities relative to the flow
    G = rate * SimpleShear().unit_gradient
    return cell, shear, rate, G, x, w, np.arange(n) // 3


def _active(x, v, bodies, cell, shear, rate, s):
    """The set of pairs within the cutoff after time s of straight-line motion, the box moving
    with the flow (a sheared image of j moves at v_j + G (r_j' - r_j))."""
    i, j, _, _ = lubrication_pairs(x + s * v, bodies, np.ones(len(x)), L_LUB, cell, shear + s * rate)
    return set(zip(i.tolist(), j.tolist()))


@pytest.mark.parametrize("periodic", [False, True])
def test_the_crossing_time_is_where_the_set_of_lubricated_pairs_first_changes(periodic):
    cell, shear, rate, G, x, w, bodies = _crossing_case(periodic)
    v = w + x @ G.T
    horizon = 0.05
    s = cutoff_crossing_time(x, v, bodies, np.ones(len(x)), L_LUB, horizon, cell, shear, G)
    assert 0 < s < horizon
    start = _active(x, v, bodies, cell, shear, rate, 1e-12)
    assert len(start) > 5
    for t in np.linspace(1e-9, s * (1 - 1e-7), 25):
        assert _active(x, v, bodies, cell, shear, rate, t) == start
    assert _active(x, v, bodies, cell, shear, rate, s * (1 + 1e-7)) != start
    # nothing crosses within a horizon shorter than s
    assert cutoff_crossing_time(x, v, bodies, np.ones(len(x)), L_LUB, 0.5 * s, cell, shear, G) == 0.5 * s


def _crossing_context(x, w, bodies, platform, cell=None, shear=0.0, rate=0.0):
    n = len(x)
    layout = SubunitLayout.free_spheres(bodies)
    system = mm.System()
    for _ in range(n):
        system.addParticle(1.0)
    if cell is not None:
        system.setDefaultPeriodicBoxVectors(*(mm.Vec3(*r) for r in cell.box_vectors(shear)))
    system.addForce(lubrication_force(layout, Interactions(lubrication=True, cutoff=L_LUB), ETA,
                                      flow=SimpleShear() if cell is not None else None, periodic=cell is not None))
    ctx = mm.Context(system, mm.VerletIntegrator(1e-3), mm.Platform.getPlatformByName(platform))
    ctx.setPositions(x)
    ctx.setVelocities(w)
    ctx.setParameter("lubrication_flow_rate", rate)
    return ctx


def _kernel_crossing(ctx, horizon):
    ctx.setParameter(LUBRICATION_CROSSING, horizon)
    state = ctx.getState(getEnergy=True, getForces=True, groups={LUBRICATION_GROUP})
    ctx.setParameter(LUBRICATION_CROSSING, 0.0)
    return state.getPotentialEnergy().value_in_unit(mm.unit.kilojoule_per_mole), state


@pytest.mark.parametrize("platform", ["Reference", "CPU"])
def test_entering_and_leaving_pairs_cross_when_the_closed_form_says(platform):
    # two unit spheres along x: gap 0.6 closing at speed 1 enters L_lub = 0.5 at s = 0.1; gap 0.4
    # opening at speed 2 leaves it at s = 0.05; each pair alone, then both (the earlier one wins)
    entering = (np.array([[0.0, 0, 0], [2.6, 0, 0]]), np.array([[0.5, 0, 0], [-0.5, 0, 0]]), 0.1)
    leaving = (np.array([[0.0, 0, 0], [2.4, 0, 0]]), np.array([[-1.0, 0, 0], [1.0, 0, 0]]), 0.05)
    for x, v, s in (entering, leaving):
        numpy_s = cutoff_crossing_time(x, v, [0, 1], np.ones(2), L_LUB, 1.0)
        kernel_s, _ = _kernel_crossing(_crossing_context(x, v, [0, 1], platform), 1.0)
        assert numpy_s == pytest.approx(s, rel=1e-12) and kernel_s == pytest.approx(s, rel=1e-12)
        # within a shorter horizon nothing crosses, and the same particle never counts
        assert cutoff_crossing_time(x, v, [0, 1], np.ones(2), L_LUB, 0.5 * s) == 0.5 * s
        assert cutoff_crossing_time(x, v, [0, 0], np.ones(2), L_LUB, 1.0) == 1.0
    x = np.vstack([entering[0], leaving[0] + [0, 20, 0]])
    v = np.vstack([entering[1], leaving[1]])
    kernel_s, _ = _kernel_crossing(_crossing_context(x, v, [0, 1, 2, 3], platform), 1.0)
    assert kernel_s == pytest.approx(0.05, rel=1e-12)


@pytest.mark.parametrize("platform", ["Reference", "CPU"])
@pytest.mark.parametrize("periodic", [False, True])
def test_the_plugin_crossing_mode_equals_the_numpy_crossing_time(platform, periodic):
    cell, shear, rate, G, x, w, bodies = _crossing_case(periodic)
    n = len(x)
    layout = SubunitLayout.free_spheres(bodies)
    inter = Interactions(lubrication=True, cutoff=L_LUB)
    system = mm.System()
    for _ in range(n):
        system.addParticle(1.0)
    if cell is not None:
        system.setDefaultPeriodicBoxVectors(*(mm.Vec3(*r) for r in cell.box_vectors(shear)))
    system.addForce(lubrication_force(layout, inter, ETA, flow=SimpleShear() if periodic else None,
                                      periodic=periodic))
    ctx = mm.Context(system, mm.VerletIntegrator(1e-3), mm.Platform.getPlatformByName(platform))
    ctx.setPositions(x)
    ctx.setVelocities(w)
    ctx.setParameter("lubrication_flow_rate", rate)
    for horizon in (0.002, 0.05, 0.3):
        ctx.setParameter(LUBRICATION_CROSSING, horizon)
        state = ctx.getState(getEnergy=True, getForces=True, groups={LUBRICATION_GROUP})
        kernel = state.getPotentialEnergy().value_in_unit(mm.unit.kilojoule_per_mole)
        expected = cutoff_crossing_time(x, w + x @ G.T, bodies, np.ones(n), L_LUB, horizon, cell, shear, G)
        assert abs(kernel - expected) < 1e-10 * horizon, (horizon, kernel, expected)
        if horizon == 0.3:
            assert expected < horizon                          # a crossing was found and compared
        # the crossing mode adds no forces
        assert np.abs(state.getForces(asNumpy=True)._value).max() == 0
    ctx.setParameter(LUBRICATION_CROSSING, 0.0)
    assert np.abs(ctx.getState(getForces=True).getForces(asNumpy=True)._value).max() > 0


def test_a_sub_step_stops_short_of_a_crossing_and_steps_just_past_it():
    dt, m = 1.0, CROSSING_MARGIN
    assert cutoff_substep(2.0, 0.7, dt) == 0.7                 # no crossing in the rest of the step
    assert cutoff_substep(0.5, 1.0, dt) == pytest.approx(0.5 - m)
    assert cutoff_substep(0.5 * m, 1.0, dt) == pytest.approx(1.5 * m)
    assert cutoff_substep(0.5 * m, 1.2 * m, dt) == pytest.approx(1.2 * m)


def _dumbbells(E=5000.0, side=14.0):
    cell = PeriodicCell((side, side, side))
    return random_suspension(builders.chain(n=2, E=E), cell.size, count=20, seed=1, margin=0.2), cell


@pytest.mark.parametrize("scheme,wake", [("overdamped", False), ("heun", False), ("heun", True)])
def test_engines_and_solvers_split_the_same_steps(scheme, wake):
    """20 dumbbells in a sheared cell, thesis law (and the wake): both OpenMM solvers on
    Reference and CPU and the NumPy engine take the same sub-steps and positions (1e-9 a)."""
    parts, cell = _dumbbells()
    inter_kw = dict(lubrication=True, cutoff=L_LUB, contact_gap=1e-3, resolve_cutoff=True, wake=wake)
    # With the wake, headroom below the start's limit (0.906 of the free-draining one): the
    # coupling between the dumbbells grows as they approach, and the run re-checks it
    # (stability.WakeWatch; at 0.9 it stopped the run at strain 0.49, g_min -0.104 -> -0.114).
    dt = (0.75 if wake else 0.9) * stable_time_step(parts, 1.0, scheme, 1.0)[0]
    runs, substeps = {}, {}
    cases = [("numpy", "reference", None, "auto"), ("force", "openmm", "Reference", "force"),
             ("cpu", "openmm", "CPU", "force"), ("integrator", "openmm", "Reference", "integrator")]
    for key, engine, platform, solver in cases[:2] if wake else cases:
        kw = {"platform": platform} if platform else {}
        sim = FibreSimulation(parts, SimpleShear(), 1.0, dt, scheme, engine=engine, cell=cell,
                              interactions=Interactions(solver=solver, **inter_kw), **kw)
        sim.run_to(3.0)
        runs[key] = sim.state()[0]
        substeps[key] = sim.engine.lubrication_statistics()["substeps"]
    steps = int(round(3.0 / dt))
    assert substeps["numpy"] > steps + 10                       # pairs crossed the cutoff
    for key in list(runs)[1:]:
        assert substeps[key] == substeps["numpy"], key
        assert np.abs(cell.minimum_image(runs[key] - runs["numpy"], 3.0)).max() < 1e-9, key


def _reversal(parts, cell, resolve, strain=10.0, frames=10, form="thesis"):
    """Strain ``strain`` and back with the lubrication law ``form``: (return error, contact
    events, closest gap, sub-steps beyond one a step)."""
    inter = Interactions(lubrication=True, cutoff=L_LUB, contact_gap=1e-3, resolve_cutoff=resolve, form=form)
    dt = 0.9 * stable_time_step(parts, 1.0, "heun", 1.0)[0]
    sim = FibreSimulation(parts, SimpleShear(), 1.0, dt, "heun", interactions=inter, cell=cell,
                          platform="Reference", rates=(-1.0,))
    x0 = sim.state()[0]
    contacts, gap = 0, np.inf
    for rate in (1.0, -1.0):
        sim.set_rate(rate)
        start = sim.strain
        for k in range(frames):
            sim.run_to(start + strain * (k + 1) / frames)
            n, g = sim.contacts()
            contacts, gap = contacts + n, min(gap, g)
    error = np.abs(cell.minimum_image(sim.state()[0] - x0, sim.engine.shear)).max()
    extra = sim.engine.lubrication_statistics().get("substeps", 0) - int(round(2 * strain / dt))
    return error, contacts, gap, extra


def test_with_the_shifted_law_the_time_reversal_error_is_the_particles_elasticity():
    """Strain 10 and back, the shifted (continuous) law and fixed steps: without contacts the
    dumbbells' return error is their elastic lag, proportional to 1/E (a stiffer pair halves it);
    E = 5e4 meets 1e-3 a (slow test below)."""
    e1, n1, g1, _ = _reversal(*_dumbbells(5000.0), False, form="shifted")
    e2, n2, g2, _ = _reversal(*_dumbbells(10000.0), False, form="shifted")
    assert n1 == n2 == 0 and min(g1, g2) < 0.1          # close approaches, but no contact events
    assert 1.8 < e1 / e2 < 2.2
    assert e1 * 5000.0 / 5e4 < 1e-3


@pytest.mark.slow
def test_time_reversal_of_twenty_stiff_dumbbells_with_the_shifted_law_within_1e_3():
    error, contacts, gap, _ = _reversal(*_dumbbells(5e4), False, form="shifted")
    assert contacts == 0 and gap < 0.1
    assert error < 1e-3


def test_with_split_steps_the_thesis_law_reverses_to_the_elastic_lag():
    """Thesis law, strain 10 and back, no contact events: with split steps the return error is
    the dumbbells' elastic lag, 1/E (ratio 2 for twice the modulus); with fixed steps the
    jump's error, several times larger, dominates."""
    e1, n1, g1, x1 = _reversal(*_dumbbells(5000.0), True)
    e2, n2, g2, x2 = _reversal(*_dumbbells(10000.0), True)
    fixed, _, _, _ = _reversal(*_dumbbells(5000.0), False)
    assert n1 == n2 == 0 and min(g1, g2) < 0.1 and min(x1, x2) > 50     # close approaches, crossings
    assert 1.8 < e1 / e2 < 2.2
    assert fixed > 3 * e1


@pytest.mark.slow
def test_time_reversal_of_twenty_stiff_three_subunit_rods_with_the_thesis_law_within_1e_3():
    cell = PeriodicCell((20.0, 20.0, 20.0))
    rods = random_suspension(builders.chain(n=3, E=1e5, bending_E=1e5), cell.size, count=20, seed=1, margin=0.2)
    error, contacts, gap, extra = _reversal(rods, cell, True)
    assert contacts == 0 and gap < 0.2 and extra > 50
    assert error < 1e-3


def test_split_steps_are_refused_where_they_cannot_run():
    parts, cell = _dumbbells()
    with pytest.raises(ValueError, match="needs lubrication"):
        Interactions(resolve_cutoff=True)
    inter = Interactions(lubrication=True, cutoff=L_LUB, resolve_cutoff=True)
    heavy = [p.with_mass(0.05) for p in parts]
    for engine in ("reference", "openmm"):
        with pytest.raises(ValueError, match="overdamped or heun"):
            FibreSimulation(heavy, SimpleShear(), 1.0, 1e-4, "exponential", engine=engine, interactions=inter, cell=cell)
    if "OpenCL" in PLATFORMS:
        with pytest.raises(ValueError, match="Reference and CPU"):
            FibreSimulation(parts, SimpleShear(), 1.0, 1e-4, "heun", interactions=inter, cell=cell, platform="OpenCL")
