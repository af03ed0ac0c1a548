"""The chain method's two engines: the NumPy ChainEngine (the readable reference) and the OpenMM
engine, the beads as OpenMM particles and the fibre-level step compiled in the plugin
(FibreChainIntegrator). Independent reference: the other engine, written separately in another
language; they must agree to round-off (acceptance 3: 1e-9 relative on a 16-fibre suspension with
lubrication and the wake over 200 steps). Also: the wake's sources (the drag of the undisturbed
motion, or with lubrication, which blows up), checkpoints, and what the compiled step refuses."""

import numpy as np
import pytest

pytest.importorskip("openmm_fibre_plugin")

from openmm_fibre.chain.compiled import CompiledChainEngine  # noqa: E402
from openmm_fibre.chain.engine import ChainEngine, ChainMethod  # noqa: E402
from openmm_fibre.chain.geometry import ChainFibre, fibres_from_species  # noqa: E402
from openmm_fibre.chain.hydro import bead_pairs  # noqa: E402
from openmm_fibre.errors import CapabilityError, ParameterError  # noqa: E402
from openmm_fibre.flows.cell import PeriodicCell  # noqa: E402
from openmm_fibre.flows.linear import PlanarExtension, SimpleShear, UniaxialExtension  # noqa: E402
from openmm_fibre.interactions.pairs import Interactions  # noqa: E402
from openmm_fibre.particles.builders import BUILDERS  # noqa: E402
from openmm_fibre.particles.suspension import random_suspension  # noqa: E402

SIDE = 33.8
CELL = PeriodicCell((SIDE,) * 3)


def _suspension(nf=16, seed=1, curvature=0.0, side=SIDE):
    chain = BUILDERS["chain"](n=16, shape="arc", curvature_deg=curvature) if curvature else BUILDERS["chain"](n=16)
    ps = random_suspension(chain, (side,) * 3, count=nf, seed=seed, margin=0.1)
    return fibres_from_species(ps, 16.9, None, None)


def _pair(args, platform="Reference"):
    return ChainEngine(*args), CompiledChainEngine(*args, platform=platform)


def _relative(a, b):
    return np.abs(a - b).max() / max(np.abs(a).max(), 1e-300)


def _agree(numpy_engine, compiled, tol):
    xa, va = numpy_engine.state()
    xb, vb = compiled.state()
    assert _relative(xa, xb) < tol
    assert _relative(va, vb) < 1e3 * tol
    assert _relative(numpy_engine.fluid_forces(), compiled.fluid_forces()) < 1e3 * tol
    assert numpy_engine.strain == compiled.strain and numpy_engine.shear == compiled.shear


def test_engines_agree_on_a_16_fibre_suspension_with_lubrication_and_the_wake_over_200_steps():
    """Acceptance 3: the thesis's NF 16 cell (phi 0.028), lubrication 0.2 a implicit, the hard
    core, the wake (window l, one layer), Lees-Edwards: 200 steps of d_gamma 0.01, through
    contacts and hard-core moves (counted alike), to 1e-9 relative."""
    fibres, com, frames = _suspension(seed=2)
    inter = Interactions(lubrication=True, wake=True, wake_window=SIDE)
    a, b = _pair((fibres, com, frames, SimpleShear(), 1.0, 0.01, ChainMethod(), inter, CELL))
    a.step(200)
    b.step(200)
    _agree(a, b, 1e-9)
    sa, sb = a.lubrication_statistics(), b.lubrication_statistics()
    assert sa == sb and sa["contact_events"] > 50 and sa["hard_core_moves"] > 50
    assert _relative(a.wake_v.reshape(-1, 3), b.wake_velocities()) < 1e-6
    assert _relative(a.f_int.reshape(-1, 3), b.interaction_forces()) < 1e-6
    com, frame = b.fibre_states()
    assert _relative(a.com, com) < 1e-9 and np.abs(a.frame - frame).max() < 1e-9


@pytest.mark.parametrize("method, flow, cell, inter", [
    (dict(lubrication_solve="lagged", deviation_solve="tensor"), SimpleShear(), CELL,
     dict(lubrication=True, cutoff=0.5)),
    (dict(rotation="euler", translate_deviation=False), SimpleShear(), CELL,
     dict(lubrication=True, cutoff=0.5, form="shifted")),
    (dict(deviation="total"), SimpleShear(), CELL, dict(wake=True, wake_sign="thesis", wake_layers=2)),
    (dict(lubrication_coefficient=1.5 * np.pi), PlanarExtension(), None, dict(lubrication=True, wake=True)),
    (dict(), UniaxialExtension(), None, None),
], ids=["lagged-contact-rule-tensor", "euler-shifted-no-translation", "total-deviation-thesis-wake",
        "free-space-extension-wake", "free-space-lone-jeffery"])
def test_engines_agree_on_every_option(method, flow, cell, inter):
    """The options of ChainMethod and Interactions, each through both engines (60 steps; at
    NF 24, seed 4, the lagged case meets contacts and the contact rule removes components; at
    seed 3 it meets a near-contact at step 54 where the lagged force amplifies round-off, and the
    NumPy engine against itself from a start 1e-14 away parts by 2e-7 by step 60)."""
    fibres, com, frames = _suspension(nf=24, seed=4)
    interactions = None if inter is None else Interactions(**inter)
    a, b = _pair((fibres, com, frames, flow, 1.0, 0.01, ChainMethod(**method), interactions, cell))
    a.step(60)
    b.step(60)
    _agree(a, b, 1e-10)
    assert a.floor_hits == b.floor_hits
    if interactions is not None and interactions.lubrication:
        assert a.lubrication_statistics() == b.lubrication_statistics()
    if method.get("lubrication_solve") == "lagged":
        assert a.lubrication_statistics()["contact_removals"] > 10


def test_engines_agree_on_a_cluster_of_touching_fibres():
    """Ten fibres stacked 0.1 a apart along y, two of them crossed, in one lubrication cluster:
    the compiled step solves it block-sparse (minimum-degree order), the NumPy engine with SuperLU."""
    nf = 10
    com = np.array([[SIDE / 2, 5.0 + 2.1 * k, SIDE / 2] for k in range(nf)])
    P = np.tile([1.0, 0.0, 0.0], (nf, 1))
    P[3] = [0.8, 0.0, 0.6]
    P[7] = [0.6, 0.0, -0.8]
    inter = Interactions(lubrication=True, wake=True, wake_window=SIDE)
    a, b = _pair(([ChainFibre()] * nf, com, P, SimpleShear(), 1.0, 0.01, ChainMethod(), inter, CELL))
    a.step(40)
    b.step(40)
    _agree(a, b, 1e-10)
    assert a.lubrication_statistics() == b.lubrication_statistics()


def test_engines_agree_on_curved_fibres_on_the_cpu_platform():
    """Curved rigid fibres (ch. 4, 30 degrees): the chord is not a body axis."""
    fibres, com, frames = _suspension(nf=8, curvature=30.0)
    inter = Interactions(lubrication=True, wake=True, wake_window=SIDE)
    a, b = _pair((fibres, com, frames, SimpleShear(), 1.0, 0.01, ChainMethod(), inter, CELL), platform="CPU")
    a.step(60)
    b.step(60)
    _agree(a, b, 1e-10)


def test_the_threaded_wake_on_cpu_gives_the_reference_platforms_numbers():
    """The CPU platform splits the wake's target rows over threads; each row keeps its order, so
    the trajectory is the Reference platform's bit for bit."""
    import openmm as mm

    fibres, com, frames = _suspension(nf=8)
    inter = Interactions(lubrication=True, wake=True, wake_window=SIDE)
    args = (fibres, com, frames, SimpleShear(), 1.0, 0.01, ChainMethod(), inter, CELL)
    cpu = mm.Platform.getPlatformByName("CPU")
    old = cpu.getPropertyDefaultValue("Threads")
    cpu.setPropertyDefaultValue("Threads", "3")
    try:
        threaded = CompiledChainEngine(*args, platform="CPU")
    finally:
        cpu.setPropertyDefaultValue("Threads", old)
    serial = CompiledChainEngine(*args, platform="Reference")
    threaded.step(30)
    serial.step(30)
    assert np.array_equal(threaded.state()[0], serial.state()[0])
    assert np.array_equal(threaded.wake_velocities(), serial.wake_velocities())


def test_a_lone_fibre_on_openmm_follows_jefferys_orbit():
    """Independent of the NumPy engine: the orbit constant of a lone rigid fibre (eq. 2.2) is
    conserved to second order in the step over one period (a_r 16.9, period 2 pi (a_r + 1/a_r))."""
    from openmm_fibre.analysis.orientation import orbit_constant

    P0 = np.array([[0.3, 0.8, 0.52]]) / np.linalg.norm([0.3, 0.8, 0.52])
    b = CompiledChainEngine(ChainFibre(), [[0, 0, 0]], P0, SimpleShear(), 1.0, 0.01)
    c0 = orbit_constant(P0[0], 16.9)
    period = 2 * np.pi * (16.9 + 1 / 16.9)
    worst = 0.0
    for _ in range(20):
        b.step(int(round(period / 0.01 / 20)))
        x, _ = b.state()
        P = (x[-1] - x[0]) / np.linalg.norm(x[-1] - x[0])
        worst = max(worst, abs(orbit_constant(P, 16.9) - c0) / c0)
    assert worst < 1e-3


def test_wake_sources_with_lubrication_feed_back_and_blow_up():
    """The reading of spec A4 with lubrication in the wake's sources: in the thesis's cell the
    implicit lubrication cancels what the wake imposes between touching fibres, and that force
    is the next step's source (gain ~ zeta Omega between touching chains, ~3): the wake grows
    step by step, alternating. With the drag of the undisturbed motion only it stays bounded.
    The push hard core, as docs/validation/chain_wake_sources.md was measured (the contact solve
    caps the growth lower, near 60 times, by strain 2)."""
    fibres, com, frames = _suspension(seed=2)
    inter = Interactions(lubrication=True, wake=True, wake_window=SIDE)
    peak = {}
    for sources in ("drag", "drag+lubrication"):
        args = (fibres, com, frames, SimpleShear(), 1.0, 0.01, ChainMethod(wake_sources=sources, hard_core_solve="push"), inter, CELL)
        e = CompiledChainEngine(*args)
        if sources == "drag+lubrication":   # both engines read the option alike before the growth
            ref = ChainEngine(*args)
            ref.step(20)
            e.step(20)
            _agree(ref, e, 1e-10)
        worst = 0.0
        while e.strain < 2.0 - 1e-9:
            e.step(20)
            worst = max(worst, np.abs(e.wake_velocities()).max())
        peak[sources] = worst
    assert peak["drag"] < 20
    assert peak["drag+lubrication"] > 100 * peak["drag"]


def _resumed(args):
    """(a, b): a run 60 steps straight, b restored from a's checkpoint at step 30 and run 30 more."""
    a = CompiledChainEngine(*args)
    a.step(30)
    saved = a.checkpoint()
    a.step(30)
    b = CompiledChainEngine(*args)
    b.restore(saved)
    b.step(30)
    return a, b


def test_a_checkpoint_resumes_the_compiled_chain_bit_for_bit():
    """Context checkpoint: positions, velocities, frames, centres, forces, wake and counters."""
    fibres, com, frames = _suspension(nf=8)
    inter = Interactions(lubrication=True, wake=True, wake_window=SIDE)
    a, b = _resumed((fibres, com, frames, SimpleShear(), 1.0, 0.01, ChainMethod(), inter, CELL))
    assert np.array_equal(a.state()[0], b.state()[0]) and np.array_equal(a.fluid_forces(), b.fluid_forces())
    assert a.strain == b.strain and a.lubrication_statistics() == b.lubrication_statistics()


@pytest.mark.parametrize("mode", ["thesis", "consistent"])
def test_engines_agree_on_elastic_fibres_in_a_suspension(mode):
    """Elastic fibres (E = 1e8, G = 3.85e7: the softest of the thesis's stiffness grid) in the NF 16
    cell with lubrication, the hard core, the wake and Lees-Edwards, 200 steps: the joints of
    both modes (the thesis's lesser-moment rule with the chord carried forward, the consistent
    implicit step) through both engines, to 1e-9 relative, and the fibres do bend."""
    E, G = 1e8, 1e8 / 2.6
    fibres, com, frames = _suspension(seed=2)
    fibres = [ChainFibre(aspect_ratio=f.aspect_ratio, E=E, G=G) for f in fibres]
    inter = Interactions(lubrication=True, wake=True, wake_window=SIDE)
    a, b = _pair((fibres, com, frames, SimpleShear(), 1.0, 0.01, ChainMethod(mode=mode, E=E, G=G), inter, CELL),
                 platform="CPU")
    a.step(200)
    b.step(200)
    _agree(a, b, 1e-9)
    assert a.lubrication_statistics() == b.lubrication_statistics()
    bend = np.abs(a.rho).max()
    assert bend > 1e-5 and np.abs(a.rho - b.rho).max() < 1e-9 * bend
    com, frame = b.fibre_states()
    assert _relative(a.com, com) < 1e-9 and np.abs(a.frame - frame).max() < 1e-9


@pytest.mark.parametrize("E, G", [(0.0, 0.0), (1e3, 1e3)], ids=["hinch-thread", "soft"])
def test_engines_agree_on_a_lone_s_shaped_thread(E, G):
    """Fig. 3.17's Hinch thread (E = G = 0: the joint solve is singular, minimum norm) and a soft
    fibre from the same S, straightening in shear to strain 6 (300 steps of 0.02)."""
    from openmm_fibre.engines.simulation import FibreSimulation

    sp = BUILDERS["chain"](n=16, shape="sine")
    sims = [FibreSimulation([sp], SimpleShear(), 1.0, 0.02, engine=e, method=ChainMethod(E=E, G=G))
            for e in ("reference", "openmm")]
    assert sims[1].engine_name == "openmm"
    x0 = sims[0].state()[0]
    for s in sims:
        s.step(300)
    x = sims[0].state()[0]
    assert np.linalg.norm(x[-1] - x[0]) > 1.1 * np.linalg.norm(x0[-1] - x0[0])      # it did straighten
    assert _relative(x, sims[1].state()[0]) < 1e-9
    assert np.abs(sims[0].engine.rho - sims[1].engine.rho).max() < 1e-9


def test_a_checkpoint_resumes_elastic_fibres_bit_for_bit():
    """The joint rotations travel in the integrator's checkpoint."""
    E, G = 1e8, 1e8 / 2.6
    fibres, com, frames = _suspension(nf=8)
    fibres = [ChainFibre(aspect_ratio=f.aspect_ratio, E=E, G=G) for f in fibres]
    inter = Interactions(lubrication=True, wake=True, wake_window=SIDE)
    a, b = _resumed((fibres, com, frames, SimpleShear(), 1.0, 0.01, ChainMethod(E=E, G=G), inter, CELL))
    assert np.array_equal(a.state()[0], b.state()[0]) and np.array_equal(a.rho, b.rho)


def test_the_compiled_chain_step_refuses_what_it_does_not_run():
    import openmm_fibre_plugin as plugin

    fibres, com, frames = _suspension(nf=2)
    g = plugin.FibreChainIntegrator(0.01, 1.0, 1.0, 1.0, 16)
    g.addFibre(16.9, fibres[0].body_offsets().ravel().tolist(), [0.0] * 3, np.eye(3).ravel().tolist())
    with pytest.raises(Exception, match="3 \\(NE - 2\\) finite joint rotations"):
        g.setElasticFibre(0, 1.0, 1.0, 2.0, [0.0] * 3)
    with pytest.raises(ParameterError, match="mode = \"consistent\""):
        CompiledChainEngine([ChainFibre(E=0.0, G=0.0)] * 2, com, frames, SimpleShear(), 1.0, 0.01,
                            ChainMethod(mode="thesis", E=0.0, G=0.0))
    with pytest.raises(ParameterError, match="runs on"):
        CompiledChainEngine(fibres, com, frames, SimpleShear(), 1.0, 0.01, platform="OpenCL")
    with pytest.raises(ParameterError, match="wake_sources"):
        ChainMethod(wake_sources="lubrication")


def test_fibre_simulation_routes_the_chain_method_to_the_compiled_step():
    from openmm_fibre.engines.simulation import FibreSimulation

    ps = random_suspension(BUILDERS["chain"](n=16), CELL.size, count=4, seed=1, margin=0.1)
    sims = [FibreSimulation(ps, SimpleShear(), 1.0, 0.01, engine=e, cell=CELL, method=ChainMethod(),
                            interactions=Interactions(lubrication=True)) for e in ("openmm", "reference")]
    assert sims[0].engine_name == "openmm" and sims[0].platform == "CPU"
    assert sims[0].combination.integrator == "compiled"
    for s in sims:
        s.step(20)
    assert _relative(sims[1].state()[0], sims[0].state()[0]) < 1e-12
    with pytest.raises(CapabilityError, match="chain-compiled-step"):
        FibreSimulation(ps, SimpleShear(), 1.0, 0.01, engine="openmm", cell=CELL, method=ChainMethod(),
                        integrator="custom")


@pytest.mark.parametrize("engine", [ChainEngine, CompiledChainEngine], ids=["numpy", "openmm"])
def test_lees_edwards_suspension_is_invariant_under_a_shift_in_y(engine):
    """Symmetry (independent of either engine): simple shear in a Lees-Edwards lattice looks the
    same from any height, so moving every fibre up by a third or half of the cell (wrapped) moves
    where pairs cross the boundary and changes nothing else. NF 16, lubrication and the hard core,
    200 steps: the orientations agree to round-off. With the lattice of the step's start between
    the new positions (images 0.34 a off along x) they parted by 2e-2."""
    fibres, com, frames = _suspension(seed=2)
    runs = []
    for c in (0.0, SIDE / 3, SIDE / 2):
        shifted = com + [0.0, c, 0.0]
        shifted[:, 1] %= SIDE
        e = engine(fibres, shifted, frames, SimpleShear(), 1.0, 0.01, ChainMethod(), Interactions(lubrication=True), CELL)
        e.step(200)
        runs.append((e.orientations, e.lubrication_statistics()))
    assert runs[0][1]["contact_events"] > 100 and runs[0][1]["hard_core_moves"] > 50
    for P, stats in runs[1:]:
        assert np.abs(P - runs[0][0]).max() < 1e-10 and stats == runs[0][1]


@pytest.mark.parametrize("E", [None, 1e5])
def test_engines_agree_through_the_contact_hard_core(E):
    """The contact solve (every overlap at once, fibres translated and turned, chain.resistance.
    contact_displacements by nnls; the compiled step by the active set on the contact forces) at
    NF 46 (phi 0.080) in shear, rigid and elastic (the turns carried into the joint rotations):
    both engines count the same overlaps and agree to 1e-8 relative over 150 steps, and leave no
    pair overlapping beyond 1e-6 a."""
    ps = random_suspension(BUILDERS["chain"](n=16), CELL.size, count=46, seed=2, margin=0.1)
    fibres, com, frames = fibres_from_species(ps, 16.9, E, None)
    a, b = _pair((fibres, com, frames, SimpleShear(), 1.0, 0.01, ChainMethod(E=E), Interactions(lubrication=True), CELL))
    a.step(150)
    b.step(150)
    _agree(a, b, 1e-8)
    sa, sb = a.lubrication_statistics(), b.lubrication_statistics()
    assert sa["hard_core_moves"] == sb["hard_core_moves"] > 20
    gap = bead_pairs(b.state()[0], 16, 1.0, 0.0, *b.lattice())[3]
    assert len(gap) == 0 or gap.min() > -1e-6


def test_engines_agree_where_the_contact_solve_falls_back_to_the_push():
    """Two fibres crossed through each other at their middles (overlaps with opposed normals, which
    no rigid move meets to first order): both engines push instead, alike, every pass."""
    import openmm_fibre.chain.resistance as resistance

    args = ([ChainFibre()] * 2, np.array([[20.0, 20, 20], [20, 20, 20]]), np.array([[1.0, 0, 0], [0, 1, 0]]),
            SimpleShear(), 1.0, 0.01, ChainMethod())
    inter, cell = Interactions(lubrication=True), PeriodicCell((40.0,) * 3)
    a = ChainEngine(*args, interactions=inter, cell=cell)
    b = CompiledChainEngine(*args, interactions=inter, cell=cell)
    solved = []
    original = resistance.contact_displacements
    try:
        resistance.contact_displacements = lambda *p: solved.append(original(*p)) or solved[-1]
        a.step(2)
    finally:
        resistance.contact_displacements = original
    b.step(2)
    assert len(solved) == 6 and all(s is None for s in solved)
    _agree(a, b, 1e-12)
    assert a.lubrication_statistics()["hard_core_moves"] == b.lubrication_statistics()["hard_core_moves"] == 20
