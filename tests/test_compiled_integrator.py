"""The compiled Stokes integrator (the plugin's FibreStokesIntegrator) against the NumPy engine and
the CustomIntegrators: three implementations of the same equations written independently (NumPy
arrays, OpenMM per-DOF expressions, C++ loops). Each case checks that the motion is real (the
particles moved, the interactions acted) before comparing; resume after a checkpoint must be exact."""

import numpy as np
import openmm as mm
import pytest

from openmm_fibre.engines.openmm.compiled import compiled_integrator
from openmm_fibre.engines.openmm.system import build_system
from openmm_fibre.engines.simulation import FibreSimulation
from openmm_fibre.errors import CapabilityError, ParameterError
from openmm_fibre.flows.cell import PeriodicCell
from openmm_fibre.flows.fieldflow import FieldFlow
from openmm_fibre.flows.linear import SimpleShear
from openmm_fibre.flows.stokes import channel_field
from openmm_fibre.interactions.pairs import Interactions, plugin
from openmm_fibre.particles import builders
from openmm_fibre.particles.species import Species
from test_cli import GOOD
from test_engines import GENERAL_FLOW, flexible_particles

AVAILABLE = {mm.Platform.getPlatform(i).getName() for i in range(mm.Platform.getNumPlatforms())}


def _relative(a, b):
    return np.abs(a - b).max() / np.abs(b).max()


@pytest.mark.parametrize("platform", ["Reference", "CPU"])
@pytest.mark.parametrize("scheme", ["overdamped", "heun", "exponential"])
def test_compiled_steps_equal_the_numpy_engine_and_the_custom_integrator(scheme, platform):
    """Bent and straight joints, cross braces, a general linear flow, 1,000 steps: the same
    positions and velocities to rounding (1e-12 relative, as the platforms agree today)."""
    parts = flexible_particles()
    runs = {}
    for key, kw in (("numpy", {"engine": "reference"}),
                    ("custom", {"engine": "openmm", "platform": platform, "integrator": "custom"}),
                    ("compiled", {"engine": "openmm", "platform": platform, "integrator": "compiled"})):
        sim = FibreSimulation(parts, GENERAL_FLOW, 2.0, 1e-3, scheme, **kw)
        sim.step(1000)
        runs[key] = sim.state() + (sim.strain,)
        if key == "compiled":
            assert sim.engine.kind == "compiled"
            assert sim.engine.integrator.getNumFusedForces() == 3   # bonds, straight and bent joints in the step
    x0 = np.concatenate([p.positions for p in parts])
    assert np.abs(runs["numpy"][0] - x0).max() > 0.1
    for key in ("custom", "compiled"):
        assert _relative(runs[key][0], runs["numpy"][0]) < 1e-12, key
        assert _relative(runs[key][1], runs["numpy"][1]) < 1e-12, key
        assert runs[key][2] == pytest.approx(runs["numpy"][2], rel=1e-12)


def _direct(parts, flow, platform, threads, threshold, fuse=True, extra_force=None):
    """A Context on the compiled integrator built by hand (thread settings are not scenario keys)."""
    psys = build_system(parts)
    if extra_force is not None:
        psys.system.addForce(extra_force)
    integ = compiled_integrator(1e-3, flow, 2.0, psys.layout.radius, "overdamped", threads=threads)
    integ.setThreadingThreshold(threshold)
    integ.setFuseBondedForces(fuse)
    ctx = mm.Context(psys.system, integ, mm.Platform.getPlatformByName(platform))
    ctx.setPositions(psys.layout.positions)
    ctx.setVelocities(flow.velocity(psys.layout.positions))
    integ.step(300)
    x = ctx.getState(getPositions=True).getPositions(asNumpy=True).value_in_unit(mm.unit.nanometer)
    return x, integ, ctx


def test_threads_and_unfused_bonds_step_alike():
    """Two threads over bonds and subunits (per-thread force buffers), and the bonds left to
    OpenMM's own kernels, against one fused thread: the same motion to rounding."""
    parts = flexible_particles() + [p.centred_at(p.positions.mean(axis=0) + [0.0, 0.0, 40.0]) for p in flexible_particles()]
    one, integ1, _c1 = _direct(parts, GENERAL_FLOW, "CPU", 1, 10**9)
    two, integ2, _c2 = _direct(parts, GENERAL_FLOW, "CPU", 2, 0)
    unfused, integ3, _c3 = _direct(parts, GENERAL_FLOW, "Reference", 1, 10**9, fuse=False)
    assert (integ1.getNumThreadsUsed(), integ2.getNumThreadsUsed()) == (1, 2)
    assert (integ1.getNumFusedForces(), integ3.getNumFusedForces()) == (3, 0)
    assert _relative(two, one) < 1e-13
    assert _relative(unfused, one) < 1e-12
    # a force the step does not know in the bonds' group: the group goes to OpenMM, still exact
    zero = mm.CustomExternalForce("0*x")
    zero.addParticle(0, [])
    mixed, integ4, _c4 = _direct(parts, GENERAL_FLOW, "Reference", 1, 10**9, extra_force=zero)
    assert integ4.getNumFusedForces() == 0
    assert _relative(mixed, one) < 1e-12


@pytest.mark.parametrize("scheme", ["overdamped", "heun"])
def test_compiled_steps_in_a_tabulated_field_equal_the_other_engines(scheme):
    """A flexible chain in a periodic channel field (the x wrap of the tabulated spline included):
    the compiled spline is OpenMM's Continuous2DFunction, so the CustomIntegrator agrees to rounding."""
    flow = FieldFlow(channel_field(length=4.0, half_width=1.0, periodic=True), scale=40.0)
    chain = builders.chain(n=6, E=200, bending_E=200).oriented([1, 0.3, 0]).centred_at([157.0, 12.0, 0.0])
    runs = {}
    for key, kw in (("numpy", {"engine": "reference"}),
                    ("custom", {"engine": "openmm", "platform": "Reference", "integrator": "custom"}),
                    ("compiled", {"engine": "openmm", "platform": "Reference", "integrator": "compiled"})):
        sim = FibreSimulation([chain], flow, 1.0, 2e-3, scheme, **kw)
        sim.step(400)
        runs[key] = sim.state()[0]
    assert np.abs(runs["numpy"] - chain.positions).max() > 1.0
    assert _relative(runs["compiled"], runs["custom"]) < 1e-12
    assert _relative(runs["compiled"], runs["numpy"]) < 1e-9


def _cell_pair():
    cell = PeriodicCell((16.0, 16.0, 16.0))
    rod = builders.chain(n=3, E=500, bending_E=500)
    parts = [rod.oriented([1, 0, 0]).centred_at([4.0, 14.9, 8.0]), rod.oriented([0, 0, 1]).centred_at([6.0, 0.9, 8.2])]
    return cell, parts


@pytest.mark.parametrize("platform", ["Reference", "CPU", pytest.param("OpenCL", marks=pytest.mark.skipif(
    "OpenCL" not in AVAILABLE, reason="OpenMM platform OpenCL is not available here"))])
def test_compiled_lubrication_and_wake_in_a_sheared_cell_equal_the_numpy_engine(platform):
    """Two rods across the Lees-Edwards boundary with lubrication and the wake (one image layer):
    the box moved inside the compiled step, the lubrication solve (the force's on Reference and
    CPU, the step's conjugate gradients on OpenCL, with the images moved by the flow within Heun's
    step), the wake's sources kept by the integrator."""
    cell, parts = _cell_pair()
    inter = Interactions(lubrication=True, cutoff=1.0, wake=True, wake_layers=1)
    runs = {}
    gpu = {"precision": "double"} if platform == "OpenCL" else {}
    for key, kw in (("numpy", {"engine": "reference"}),
                    ("compiled", {"engine": "openmm", "platform": platform, "integrator": "compiled", **gpu})):
        sim = FibreSimulation(parts, SimpleShear(), 1.0, 2e-3, "heun", interactions=inter, cell=cell, **kw)
        sim.run_to(1.0)
        runs[key] = sim.state()
        if key == "compiled":
            assert sim.engine.lubrication_statistics()["solves"] == 1000
            assert sim.engine.shear == pytest.approx(1.0, rel=1e-12)
    alone = FibreSimulation(parts, SimpleShear(), 1.0, 2e-3, "heun", engine="reference", cell=cell)
    alone.run_to(1.0)
    assert np.abs(runs["numpy"][0] - alone.state()[0]).max() > 0.05          # the interactions did something
    tol = 1e-6 if platform == "OpenCL" else 1e-8   # (2^-32 fixed-point forces there)
    assert np.abs(runs["compiled"][0] - runs["numpy"][0]).max() < tol
    assert np.abs(runs["compiled"][1] - runs["numpy"][1]).max() < 10 * tol


@pytest.mark.parametrize("scheme", ["overdamped", "exponential"])
def test_compiled_dense_lubricated_suspension_equals_the_numpy_engine(scheme):
    """20 four-subunit rods in a sheared cell, every rod in lubrication range of others."""
    from test_interactions import _dense_rods

    ref = _dense_rods(scheme, "auto", "reference")
    sim = _dense_rods(scheme, "auto", "openmm", "CPU")
    assert sim.engine.kind == "compiled"
    x0 = ref.state()[0]
    ref.step(40)
    sim.step(40)
    assert np.abs(ref.state()[0] - x0).max() > 1e-3
    assert np.abs(sim.state()[0] - ref.state()[0]).max() < 1e-9
    assert sim.engine.lubrication_statistics()["iterations_max"] > 3


def test_compiled_resume_from_a_checkpoint_is_exact():
    """Checkpoint mid-run (the wake's sources, rate, strain and shear are the integrator's own
    state), reverse the flow after it, and restore: the rerun is bit for bit the first."""
    cell, parts = _cell_pair()
    inter = Interactions(lubrication=True, cutoff=1.0, wake=True, wake_layers=1)
    sim = FibreSimulation(parts, SimpleShear(), 1.0, 2e-3, "heun", engine="openmm", platform="Reference",
                          interactions=inter, cell=cell, integrator="compiled", rates=[-1.0])
    sim.step(50)
    saved = sim.engine.checkpoint()
    sim.set_rate(-1.0)
    sim.step(50)
    first = sim.state()
    strain, shear = sim.strain, sim.engine.shear
    sim.engine.restore(saved)
    assert sim.engine.rate == 1.0
    sim.set_rate(-1.0)
    sim.step(50)
    again = sim.state()
    assert np.array_equal(first[0], again[0]) and np.array_equal(first[1], again[1])
    assert (sim.strain, sim.engine.shear) == (strain, shear)
    assert shear == pytest.approx(0.0, abs=1e-12) and strain == pytest.approx(0.2, rel=1e-12)


def test_the_compiled_integrator_survives_xml():
    """integrator.xml of a run: the settings and state come back in a FibreStokesIntegrator."""
    cell, parts = _cell_pair()
    sim = FibreSimulation(parts, SimpleShear(), 1.0, 2e-3, "exponential", engine="openmm", platform="Reference",
                          cell=cell, integrator="compiled")
    sim.step(10)
    P = plugin()
    raw = mm.XmlSerializer.deserialize(mm.XmlSerializer.serialize(sim.engine.integrator))
    assert P.FibreStokesIntegrator.isinstance(raw)
    back = P.FibreStokesIntegrator.cast(raw)   # (raw owns the object)
    assert (back.getScheme(), back.getNumParticles(), back.usesLeesEdwardsCell()) == (2, 6, True)
    assert back.getStrain() == pytest.approx(0.02, rel=1e-12) and back.getRate() == 1.0
    assert back.getFlowGradientComponent(1) == 1.0


def test_what_the_compiled_integrator_does_not_run_is_refused_by_name():
    one = Species("one", [[0.0, 0.0, 0.0]], np.zeros((0, 2), int), [], [], mass=0.1)
    with pytest.raises(CapabilityError, match="trapezoidal scheme .eq. 5.16. runs in the CustomIntegrator"):
        FibreSimulation([one], SimpleShear(), 1.0, 1e-3, "trapezoidal", engine="openmm", integrator="compiled")
    with pytest.raises(ParameterError, match="integrator must be one of"):
        FibreSimulation([one], SimpleShear(), 1.0, 1e-3, "overdamped", engine="openmm", integrator="fast")
    inter = Interactions(lubrication=True, cutoff=1.0, resolve_cutoff=True)
    with pytest.raises(CapabilityError, match="resolve_cutoff"):
        FibreSimulation([one, one.centred_at([3.0, 0, 0])], SimpleShear(), 1.0, 1e-3, "overdamped", engine="openmm",
                        integrator="compiled", interactions=inter)
    # auto falls back to the CustomIntegrator for them
    sim = FibreSimulation([one], SimpleShear(), 1.0, 1e-3, "trapezoidal", engine="openmm", platform="Reference")
    assert sim.engine.kind == "custom"


def test_the_command_line_chooses_the_integrator_and_resume_keeps_it(tmp_path, capsys):
    """--integrator custom runs the CustomIntegrator (recorded in observables.h5); a resume asking
    for the other integrator is one line and exit 2, and the run's frames are kept."""
    from openmm_fibre.cli import main
    from openmm_fibre.io.output import read_observables

    cfg = tmp_path / "rod.toml"
    cfg.write_text(GOOD.replace('interval = 0.1', 'interval = 0.1\n[engine]\nplatform = "Reference"'))
    out = tmp_path / "run"
    assert main(["run", str(cfg), "--output", str(out), "--quiet", "--integrator", "custom"]) == 0
    obs = read_observables(out / "observables.h5")
    assert obs["attrs"]["integrator"] == "custom" and len(obs["strain"]) == 3
    capsys.readouterr()
    assert main(["run", str(cfg), "--output", str(out), "--quiet", "--resume", "--integrator", "compiled"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "started with the custom integrator" in err[0] and "[engine] integrator" in err[0]
    assert len(read_observables(out / "observables.h5")["strain"]) == 3

