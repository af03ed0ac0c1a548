"""The stability check: the sparse stiffness Hessian and its largest eigenvalue, the cache by
shape, large particles, bonds that must hold, and the lagged wake's coupling between particles.

Independent results: a dense Hessian built here column by column from central differences of
the engine's forces (and its dense eigenvalues), the scheme limits of particles that differ only
in mass, and simulations run without the check (which blow up where the check now refuses)."""

from pathlib import Path

import numpy as np
import pytest

from openmm_fibre.analysis.observables import FrameObservables
from openmm_fibre.engines import stability
from openmm_fibre.engines.reference.engine import _ForceField
from openmm_fibre.engines.simulation import FibreSimulation
from openmm_fibre.engines.stability import (TimeStepError, blow_up_hint, max_stiffness_eigenvalue, scheme_limit,
                                            stable_time_step, stiffness_hessian)
from openmm_fibre.errors import ParameterError, PrimitiveFileError, SimulationBlowUp, StabilityStop
from openmm_fibre.flows.cell import PeriodicCell
from openmm_fibre.flows.linear import SimpleShear
from openmm_fibre.interactions.pairs import Interactions
from openmm_fibre.particles import builders
from openmm_fibre.particles.layout import SubunitLayout, bending_stiffness, extension_stiffness, stokes_drag
from openmm_fibre.particles.primitive import SLOTS, parse_primitive
from openmm_fibre.particles.species import MAX_SUBUNITS, Species
from openmm_fibre.particles.suspension import random_suspension


def dense_fd_hessian(sp):
    """Column by column: central differences of the engine's analytic forces (independent of the
    sparse assembly: no closed-form bonds, no colouring)."""
    ff = _ForceField(sp.n_subunits, sp.bonds, sp.rest_lengths, extension_stiffness(sp.radius, sp.E),
                     sp.angles, sp.rest_angles, bending_stiffness(sp.radius, sp.bending_E))
    x0 = sp.positions - sp.positions.mean(axis=0)
    n = 3 * sp.n_subunits
    h = 1e-6 * float(np.min(sp.rest_lengths))
    H = np.empty((n, n))
    for c in range(n):
        dx = np.zeros(n)
        dx[c] = h
        dx = dx.reshape(-1, 3)
        H[:, c] = (-(ff.forces(x0 + dx) - ff.forces(x0 - dx)) / (2 * h)).ravel()
    return 0.5 * (H + H.T)


SMALL = {
    "rod": lambda: builders.square_rod(levels=5, E=300.0),
    "arc": lambda: builders.chain(n=9, shape="arc", curvature_deg=120.0, bending_E=700.0),
    "straight chain": lambda: builders.chain(n=7, E=50.0, bending_E=9.0),
    "torus": lambda: builders.torus(sections=8),
    "pompom": lambda: builders.pompom(core=2, arms=3, arm_length=3, arm_E=40.0),
    "plate with joints": lambda: builders.plate(nx=4, ny=3).with_straight_joints(),
}


@pytest.mark.parametrize("name", list(SMALL))
def test_sparse_hessian_equals_the_dense_finite_difference_hessian(name):
    sp = SMALL[name]()
    H = stiffness_hessian(sp).toarray()
    D = dense_fd_hessian(sp)
    scale = np.abs(D).max()
    assert np.abs(H - D).max() < 1e-6 * scale
    dense_top = np.linalg.eigvalsh(D)[-1]
    stability._SHAPES.clear()
    assert max_stiffness_eigenvalue(sp) == pytest.approx(dense_top, rel=1e-7)


def test_lanczos_largest_eigenvalue_matches_the_dense_one_within_its_tolerance():
    """A rod above the dense size (1,560 degrees of freedom): the Lanczos estimate against the
    dense eigenvalue of the same matrix, to the stated 1e-5 (2e-5 allowed)."""
    sp = builders.square_rod(levels=130)
    assert 3 * sp.n_subunits > stability.DENSE_MAX_DOF
    dense = np.linalg.eigvalsh(stiffness_hessian(sp).toarray())[-1]
    stability._SHAPES.clear()
    assert max_stiffness_eigenvalue(sp) == pytest.approx(dense, rel=2e-5)


def test_the_stiffness_is_computed_once_per_shape_not_per_mass(monkeypatch):
    """Nine plates differing only in mass (systems/plate_reynolds.toml): one spectrum; each
    plate's inertial limit still uses its own mass (scheme_limit with that mass)."""
    stability._SHAPES.clear()
    calls = []
    real = stability.stiffness_hessian
    monkeypatch.setattr(stability, "stiffness_hessian", lambda sp: calls.append(sp.name) or real(sp))
    base = builders.plate(nx=3, ny=3)
    masses = np.geomspace(0.01, 100.0, 9)
    plates = [base.with_mass(m).translated([30.0 * k, 0, 0]) for k, m in enumerate(masses)]
    limit, which = stable_time_step(plates, 1.0, "exponential", progress=None)
    assert len(calls) == 1
    lam = real(base)
    lam = np.linalg.eigvalsh(lam.toarray())[-1]
    expected = [0.98 * scheme_limit("exponential", lam, float(stokes_drag(1.0, 1.0)), m) for m in masses]
    assert limit == pytest.approx(min(expected), rel=1e-9) and which == int(np.argmin(expected))
    # turned and mirrored copies share it; a different shape with the same bonds does not
    turned = base.rotated(np.array([[0, -1, 0], [1, 0, 0], [0, 0, 1.0]]))
    mirrored = base.replace(positions=base.positions * [1, 1, -1])
    max_stiffness_eigenvalue(turned), max_stiffness_eigenvalue(mirrored)
    assert len(calls) == 1
    straight = builders.chain(n=6, bending=False, E=100.0)
    bent = straight.replace(positions=builders.chain(n=6, shape="arc", curvature_deg=90.0).positions)
    assert max_stiffness_eigenvalue(straight) != pytest.approx(max_stiffness_eigenvalue(bent), rel=1e-3)
    assert len(calls) == 3


def test_a_large_particle_reports_progress_and_a_too_large_one_is_refused():
    """5,000 subunits: the check tells the progress callback when it starts and ends (it used to
    stall silently for a minute at this size); above MAX_SUBUNITS a particle is refused, naming
    its size and the limit."""
    stability._SHAPES.clear()
    rod = builders.square_rod(levels=1250)
    told = []
    limit, _ = stable_time_step([rod], 1.0, "overdamped", progress=told.append)
    assert len(told) == 2 and "5000 subunits" in told[0] and "largest stiffness eigenvalue" in told[1]
    # the long rod's stiffest mode is its squares' (Table 5.2 rods: lambda_max 1.1729e5 at E = 5000)
    assert limit == pytest.approx(0.98 * 2 * 6 * np.pi / 117286.0, rel=1e-4)
    with pytest.raises(ParameterError, match=f"{MAX_SUBUNITS + 4} subunits.*{MAX_SUBUNITS}"):
        builders.square_rod(levels=MAX_SUBUNITS // 4 + 1)


def test_every_bond_must_hold_and_every_bond_is_measured():
    """E = 0 is refused (species, builders, files); the bond strain covers every bond of the
    layout, whatever its stiffness (a stretched bond of k = 0 is seen: 50 %)."""
    pos = [[0, 0, 0], [2.0, 0, 0]]
    with pytest.raises(ParameterError, match="E = 0"):
        Species("limp", pos, [[0, 1]], [0.0], [0.0])
    with pytest.raises(ParameterError, match="E=0"):
        builders.square_rod(levels=3, E=0.0)
    with pytest.raises(ParameterError, match="arm_E"):
        builders.pompom(arm_E=0.0)
    row = lambda sid, xyz, b: " ".join(str(f) for f in [sid, *xyz] + [p for p, _, _ in b] + [0] * (SLOTS - len(b))
                                       + [e for _, e, _ in b] + [0] * (SLOTS - len(b))
                                       + [g for _, _, g in b] + [0] * (SLOTS - len(b)))
    with pytest.raises(PrimitiveFileError, match=":1: bond to 2.*E = 0"):
        parse_primitive(row(1, (0, 0, 0), [(2, 0, 5)]) + "\n" + row(2, (2, 0, 0), []))
    layout = SubunitLayout(positions=pos, particle_of=[0, 0], offsets=[0, 2], bonds=[[0, 1]], rest_lengths=[2.0],
                           k_bond=[0.0], angles=np.zeros((0, 3)), rest_angles=[], k_angle=[], radius=[1, 1],
                           mass=[1, 1])
    sp = Species("pair", pos, [[0, 1]], [1.0], [0.0])
    out = FrameObservables([sp], layout, 1.0)(np.array([[0, 0, 0], [3.0, 0, 0]]), np.zeros((2, 3)))
    assert out["bond_strain_max"][0] == pytest.approx(0.5)


def test_a_particle_in_pieces_is_refused_with_the_file_and_the_reason():
    row = lambda sid, xyz, b=(): " ".join(str(f) for f in [sid, *xyz] + [p for p in b] + [0] * (SLOTS - len(b))
                                          + [5] * len(b) + [0] * (SLOTS - len(b)) + [5] * len(b)
                                          + [0] * (SLOTS - len(b)))
    unbonded = "\n".join([row(1, (0, 0, 0)), row(2, (3, 0, 0))])
    with pytest.raises(PrimitiveFileError, match=r"two\.txt:2: the 2 subunits form 2 separate pieces \(no bonds"):
        parse_primitive(unbonded, source="two.txt")
    halves = "\n".join([row(1, (0, 0, 0), [2]), row(2, (2, 0, 0)), row(3, (9, 0, 0), [4]), row(4, (11, 0, 0))])
    with pytest.raises(PrimitiveFileError, match="2 separate pieces"):
        parse_primitive(halves, source="halves.txt")
    with pytest.raises(ParameterError, match="separate pieces"):
        Species("two", [[0, 0, 0], [3, 0, 0]], np.zeros((0, 2), int), [], [])


def _dense_chains():
    """Twelve 8-sphere chains in a cell of side 17 (phi 0.08) with the wake between particles
    only: it blew up at strain ~0.2 at dt = 1e-3 although the check passed it."""
    cell = PeriodicCell((17.0,) * 3)
    parts = random_suspension(builders.chain(n=8, E=5000.0), cell.size, count=12, seed=1)
    inter = Interactions(lubrication=True, cutoff=0.2, contact_gap=1e-3, wake=True, wake_same_particle=False)
    return parts, cell, inter


def test_the_wake_coupling_between_particles_refuses_a_dense_case_that_blows_up():
    parts, cell, inter = _dense_chains()
    with pytest.raises(TimeStepError, match="coupling between particles"):
        FibreSimulation(parts, SimpleShear(), 1.0, 1e-3, "overdamped", cell=cell, interactions=inter, platform="CPU")
    # the same run without the check: its bonds stretch past 100 % (the blow-up the check prevents)
    sim = FibreSimulation(parts, SimpleShear(), 1.0, 1e-3, "overdamped", cell=cell, interactions=inter,
                          platform="CPU", check_stability=False)
    stretch = 0.0
    for strain in (0.2, 0.25, 0.3, 0.35):   # the blow-up is chaotic: its largest stretch, not one frame's
        sim.run_to(strain)
        x = sim.state()[0].reshape(12, 8, 3)
        now = np.abs(np.linalg.norm(x[:, 1:] - x[:, :-1], axis=2) / 2.0 - 1.0).max()
        stretch = now if not np.isfinite(now) else max(stretch, now)
    assert not np.isfinite(stretch) or stretch > 1.0
    assert "coupling between particles" in blow_up_hint(parts, inter)
    assert "time step" in blow_up_hint(parts, None)


def _rods_in_contact(same_particle):
    """Two tilted 3-subunit rods side by side at gap 0.02 in a sheared cell, at the same height, so
    the shear keeps them together; lubrication (cutoff 1) and the wake with one image layer."""
    cell = PeriodicCell((16.0, 16.0, 16.0))
    rod = builders.chain(n=3, E=500, bending_E=500).oriented([1, 0.6, 0])
    parts = [rod.centred_at([8.0, 8.0, 8.0]), rod.centred_at([8.0, 8.0, 10.02])]
    inter = Interactions(lubrication=True, cutoff=1.0, wake=True, wake_layers=1, wake_same_particle=same_particle)
    return parts, cell, inter


def _gap_and_stretch(sim):
    x = sim.state()[0].reshape(2, 3, 3)
    gap = np.linalg.norm(x[0][:, None] - x[1][None], axis=2).min() - 2.0
    return gap, np.abs(np.linalg.norm(x[:, 1:] - x[:, :-1], axis=2) / 2.0 - 1.0).max()


def test_the_wake_fed_back_through_lubrication_is_refused_where_it_grows():
    """Near contact the squeeze force cancels the relative velocity the wake imposes and becomes the
    next step's wake source (stability.lubrication_wake_gain): without the rods' own wake the gain
    is 1.40 and the run is refused; unchecked, the pair is thrown apart (the growth the check
    foresees). With their own wake the gain is 0.79: the run is offered and the pair stays together."""
    parts, cell, inter = _rods_in_contact(False)
    layout = SubunitLayout.from_particles(parts)
    assert stability.lubrication_wake_gain(layout.positions, layout.particle_of, layout.radius, inter,
                                           cell)[0] == pytest.approx(1.401, abs=1e-3)
    with pytest.raises(TimeStepError, match=r"feeds back through lubrication .* growth of 1\.401 per step"):
        FibreSimulation(parts, SimpleShear(), 1.0, 2e-3, "overdamped", engine="reference", interactions=inter,
                        cell=cell)
    unchecked = FibreSimulation(parts, SimpleShear(), 1.0, 2e-3, "overdamped", engine="reference",
                                interactions=inter, cell=cell, check_stability=False)
    unchecked.run_to(0.1)
    assert _gap_and_stretch(unchecked)[0] > 1.0          # from 0.02: the growing mode threw them apart
    parts, cell, inter = _rods_in_contact(True)
    layout = SubunitLayout.from_particles(parts)
    assert stability.lubrication_wake_gain(layout.positions, layout.particle_of, layout.radius, inter,
                                           cell)[0] == pytest.approx(0.786, abs=1e-3)
    sim = FibreSimulation(parts, SimpleShear(), 1.0, 2e-3, "overdamped", engine="reference", interactions=inter,
                          cell=cell)
    sim.run_to(0.5)
    gap, stretch = _gap_and_stretch(sim)
    assert gap < 0.05 and stretch < 0.03
    assert 0.7 < sim.wake_watch.lubrication_gain < 1.0


@pytest.mark.slow
def test_the_dense_windowed_wake_stops_before_it_blows_up():
    """The phi = 0.08 suspension of systems/suspension_phi008.toml with the wake between particles in
    a window of 2.5 at dt 2e-4 (issue 11's defect: the coupling check passed it, g_min -0.963, and its
    bonds stretched by 59 % at strain 0.2). The lubrication gain grows from 0.82 as particles close
    in and passes 1 near strain 0.175: the run stops there, bonds still within 5 % (about 80 s)."""
    from openmm_fibre.scenario import parse_scenario

    text = (Path(__file__).resolve().parents[1] / "systems" / "suspension_phi008.toml").read_text()
    text = text.replace("wake = false", "wake = true\nwake_window = 2.5\nwake_same_particle = false")
    sc = parse_scenario(text.replace("dt = 0.001", "dt = 0.0002"), source="phi008-wake")
    sim = FibreSimulation(sc.particles, sc.flow, sc.viscosity, sc.dt, sc.scheme, cell=sc.cell,
                          interactions=sc.interactions, platform="CPU")
    with pytest.raises(StabilityStop, match=r"run stopped at strain 0\.1[5-8]\d* before it would blow up: the "
                                            r"Oseen wake feeds back through lubrication"):
        sim.run_to(0.3)
    x = sim.state()[0].reshape(-1, 16, 3)
    assert np.abs(np.linalg.norm(x[:, 1:] - x[:, :-1], axis=2) / 2.0 - 1.0).max() < 0.05


def _passing_dumbbells():
    """Two stiff dumbbells along the vorticity axis (tilted a little, so that the shear loads their
    bonds), 6 apart in x and 2.04 in y: the shear brings them past each other within the wake's
    window (2.5), which holds no pair at the start."""
    u = np.array([0.4, 0.4, 2.0])
    u *= 2.0 / np.linalg.norm(u)
    mk = lambda x, y: Species("dumbbell", [[x, y, 0.0], [x + u[0], y + u[1], u[2]]], [[0, 1]], [5000.0], [0.0])
    return [mk(-3.0, 1.02), mk(3.0, -1.02)], Interactions(wake=True, wake_same_particle=False, wake_window=2.5)


@pytest.mark.parametrize("engine", ["reference", "openmm"])
def test_the_wake_coupling_is_rechecked_when_particles_come_close_and_stops_the_run_first(engine):
    """The start passes (no pair within the window), the coupling of the particles that came close
    lowers the limit below dt: the run stops with the cause, the strain and the new limit, before
    any blow-up; a dt below the new limit is not stopped."""
    parts, inter = _passing_dumbbells()
    free = stable_time_step(parts, 1.0, "overdamped")[0]
    sim = FibreSimulation(parts, SimpleShear(), 1.0, 0.9 * free, "overdamped", engine=engine, platform="CPU",
                          interactions=inter)
    assert sim.stable_dt == pytest.approx(free)          # the start vouches for dt
    with pytest.raises(StabilityStop, match=r"run stopped at strain 2\.\d+ before it would blow up: the Oseen "
                                            r"wake's coupling between particles that came close.*lowers the "
                                            r"stability limit to 0\.001[78]\d* strain, below dt") as stop:
        sim.run_to(4.0)
    assert isinstance(stop.value, SimulationBlowUp)      # the CLI's exit code 3, frames kept
    assert np.all(np.isfinite(sim.state()[0]))
    slow = FibreSimulation(parts, SimpleShear(), 1.0, 0.5 * free, "overdamped", engine=engine, platform="CPU",
                           interactions=inter)
    slow.run_to(3.0)
    watch = slow.wake_watch
    assert watch.screens >= 500 and watch.solves == 0     # screened as they passed, vouched for by the bound
    assert np.all(np.isfinite(slow.state()[0]))


def test_the_wake_coupling_by_clusters_equals_the_dense_matrix():
    """A finite window under half the cell: the pairs within it, one eigenproblem per cluster of
    particles (few subunits) or ARPACK on their sparse matrix (many), give the dense matrix's
    eigenvalues."""
    parts, cell, _ = _dense_chains()
    layout = SubunitLayout.from_particles(parts)
    for window in (2.5, 4.0):
        inter = Interactions(lubrication=True, cutoff=0.2, contact_gap=1e-3, wake=True, wake_same_particle=False,
                             wake_window=window)
        dense = stability._coupling_dense(np.asarray(layout.positions), np.asarray(layout.particle_of),
                                          np.asarray(layout.radius, float), layout.offsets, inter, cell, 0.0)
        assert stability.wake_coupling_between(layout, inter, cell) == pytest.approx(dense, rel=1e-9, abs=1e-12)
        x, bodies = np.asarray(layout.positions), np.asarray(layout.particle_of)
        i, j, d = stability.pairs_between(x, bodies, window, cell)
        sparse = stability._coupling_sparse(x, np.asarray(layout.radius, float), layout.offsets, i, j, d)
        assert sparse == pytest.approx(dense, rel=1e-8, abs=1e-10)   # many subunits: ARPACK on the pairs
