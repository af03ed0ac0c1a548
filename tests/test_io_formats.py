"""What a run writes, read back by other programs' readers (mdtraj, MDAnalysis, gsd.hoomd, OpenMM's
XmlSerializer) and compared with independent values: the cell's Lees-Edwards box computed here
from the strain, the particles' bonds, the positions in the DCD file, a second integration."""

import warnings

import numpy as np
import openmm as mm
import pytest

from openmm_fibre.flows.cell import PeriodicCell
from openmm_fibre.io.output import read_observables
from openmm_fibre.io.writers import Frame, Periodic, Writer
from openmm_fibre.runner import run_scenario
from openmm_fibre.scenario import ScenarioError, parse_scenario
from run_texts import rod_text, run_text

PERIODIC_PARTICLES = """
[cell]
size = [20.0, 16.0, 18.0]
[[particles]]
species = "chain"
n = 4
orientation = [1.0, 0.0, 0.0]
position = [0.0, 6.0, 0.0]
[[particles]]
species = "chain"
n = 3
orientation = [0.0, 1.0, 0.0]
position = [3.0, -5.0, 4.0]
"""


CELL = PeriodicCell((20.0, 16.0, 18.0))


def periodic(strain=1.5):
    return parse_scenario(run_text(PERIODIC_PARTICLES, strain))


def test_periodic_dcd_carries_the_lees_edwards_box_and_strain_time(tmp_path):
    """mdtraj's unitcell_vectors equal the cell's box after each frame's strain (b_x = the shear
    offset gamma L_y wrapped into [-L_x/2, L_x/2)), computed here independently of the run; the
    header time step is the strain per frame, which MDAnalysis reports as time."""
    import MDAnalysis as mda
    import mdtraj as md

    run_scenario(periodic(), tmp_path, progress=False, plots=False)
    t = md.load(str(tmp_path / "trajectory.dcd"), top=str(tmp_path / "topology.pdb"))
    assert t.n_frames == 16
    strain = 0.1 * np.arange(16)
    offset = (strain * 16.0 + 10.0) % 20.0 - 10.0
    assert offset.min() < -8   # wrapped: the offset passed L_x / 2 = 10 at strain 0.625
    want = np.array([[[20.0, 0, 0], [d, 16.0, 0], [0, 0, 18.0]] for d in offset])
    np.testing.assert_allclose(t.unitcell_vectors, want, atol=2e-5)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        u = mda.Universe(str(tmp_path / "topology.pdb"), str(tmp_path / "trajectory.dcd"))
    np.testing.assert_allclose([ts.time for ts in u.trajectory], strain, atol=1e-5)


def test_periodic_resume_keeps_the_boxes(tmp_path):
    """A resumed periodic run (DCD frames with unit cells, cut back at the checkpoint) equals
    the uninterrupted one frame by frame, box included."""
    import mdtraj as md

    sc = periodic(1.5)
    run_scenario(sc, tmp_path / "whole", progress=False, plots=False)
    run_scenario(sc, tmp_path / "cut", progress=False, plots=False, max_frames=8)
    run_scenario(sc, tmp_path / "cut", resume=True, progress=False, plots=False)
    a, b = (md.load(str(tmp_path / k / "trajectory.dcd"), top=str(tmp_path / k / "topology.pdb"))
            for k in ("whole", "cut"))
    assert a.n_frames == b.n_frames == 16
    np.testing.assert_array_equal(a.xyz, b.xyz)
    np.testing.assert_array_equal(a.unitcell_vectors, b.unitcell_vectors)


def test_h5md_positions_open_in_mdanalysis_and_equal_the_dcd(tmp_path):
    """MDAnalysis's H5MD reader opens observables.h5 beside topology.pdb: positions equal the
    DCD's (both float32, Angstrom after the readers' conversion), time = strain, and the
    periodic run's triclinic box equals the DCD's; read_observables still gives the flat dict."""
    import MDAnalysis as mda

    run_scenario(periodic(1.0), tmp_path, progress=False, plots=False)
    top = str(tmp_path / "topology.pdb")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        h = mda.Universe(top, str(tmp_path / "observables.h5"), format="H5MD")
        d = mda.Universe(top, str(tmp_path / "trajectory.dcd"))
    assert len(h.trajectory) == len(d.trajectory) == 11
    for th, td in zip(h.trajectory, d.trajectory):
        np.testing.assert_allclose(h.atoms.positions, d.atoms.positions, atol=1e-4)
        np.testing.assert_allclose(th.dimensions, td.dimensions, atol=1e-3)
        assert th.time == pytest.approx(0.1 * th.frame, abs=1e-9)
    obs = read_observables(tmp_path / "observables.h5")
    assert obs["strain"].shape == (11,) and obs["orientation"].shape == (11, 2, 3) and "config" in obs["attrs"]
    assert "particles" not in obs and "h5md" not in obs


def test_gsd_has_bonds_bodies_and_the_tilted_box(tmp_path):
    """trajectory.gsd read by gsd.hoomd: one frame per output frame, bonds = the particles'
    bonds, body = particle index, diameter 2a, and HOOMD's tilt xy = offset / L_y of the cell;
    positions equal the DCD's; a resume appends (after cutting back) to the same frames."""
    import gsd.hoomd
    import mdtraj as md

    sc = periodic(1.5)
    run_scenario(sc, tmp_path / "whole", progress=False, plots=False, formats=["dcd", "gsd"])
    run_scenario(sc, tmp_path / "cut", progress=False, plots=False, formats=["dcd", "gsd"], max_frames=8)
    run_scenario(sc, tmp_path / "cut", resume=True, progress=False, plots=False)
    bonds = set()
    offset = 0
    for p in sc.particles:
        bonds |= {tuple(sorted((int(i) + offset, int(j) + offset))) for i, j in p.bonds}
        offset += p.n_subunits
    t = md.load(str(tmp_path / "whole" / "trajectory.dcd"), top=str(tmp_path / "whole" / "topology.pdb"))
    for run in ("whole", "cut"):
        with gsd.hoomd.open(tmp_path / run / "trajectory.gsd", "r") as f:
            assert len(f) == 16
            f0 = f[0]
            assert {tuple(b) for b in f0.bonds.group.tolist()} == bonds
            np.testing.assert_array_equal(f0.particles.body, [0] * 4 + [1] * 3)
            np.testing.assert_allclose(f0.particles.diameter, 2.0)
            assert f0.particles.types == ["chain"]
            for k in range(16):
                fr = f[k]
                assert fr.configuration.step == k
                d = CELL.tilt(0.1 * k)
                np.testing.assert_allclose(fr.configuration.box, [20, 16, 18, d / 16, 0, 0], atol=1e-5)
                np.testing.assert_allclose(fr.particles.position, t.xyz[k], atol=1e-5)


def test_gsd_missing_is_one_line(tmp_path, monkeypatch):
    """Without the gsd package the format is refused on one line before any file is written."""
    import builtins

    real = builtins.__import__

    def no_gsd(name, *a, **k):
        if name == "gsd" or name.startswith("gsd."):
            raise ImportError(name)
        return real(name, *a, **k)

    monkeypatch.setattr(builtins, "__import__", no_gsd)
    with pytest.raises(ValueError, match=r"^output format 'gsd' needs the package gsd \(pip install gsd\)"):
        run_scenario(periodic(0.2), tmp_path / "r", progress=False, plots=False, formats=["gsd"])
    assert not (tmp_path / "r" / "topology.pdb").exists()


def test_unknown_format_names_the_valid_ones(tmp_path):
    with pytest.raises(ValueError, match=r"unknown output format 'xtc'; valid formats: dcd, gsd, h5md"):
        run_scenario(periodic(0.2), tmp_path, progress=False, plots=False, formats=["xtc"])


def test_topology_loads_in_mdanalysis_without_the_unknown_element_warning(tmp_path):
    """OpenMM writes element "EP" for element-less atoms, which MDAnalysis warns about for each
    atom; topology.pdb leaves the element blank, and mdtraj still loads it with its bonds."""
    import MDAnalysis as mda
    import mdtraj as md

    sc = parse_scenario(rod_text(0.2))
    run_scenario(sc, tmp_path, progress=False, plots=False)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        u = mda.Universe(str(tmp_path / "topology.pdb"))
    assert not [w for w in caught if "Unknown element" in str(w.message)]
    assert len(u.atoms) == sc.particles[0].n_subunits and len(u.bonds) == len(set(map(tuple, sc.particles[0].bonds)))
    t = md.load(str(tmp_path / "topology.pdb"))
    assert t.n_atoms == len(u.atoms) and t.topology.n_bonds == len(u.bonds)


@pytest.mark.parametrize("integrator", ["custom", "compiled"])
def test_system_and_integrator_xml_reproduce_the_run(tmp_path, integrator):
    """system.xml + integrator.xml, deserialized and the integrator restored as its class,
    stepped from the initial positions reproduce the run's DCD frames (float32 tolerance)."""
    import mdtraj as md

    from openmm_fibre.engines.openmm.integrators import OverdampedStokesIntegrator, restore_integrator

    text = rod_text(0.3, integrator=integrator)
    sc = parse_scenario(text)
    run_scenario(sc, tmp_path, progress=False, plots=False)
    system = mm.XmlSerializer.deserialize((tmp_path / "system.xml").read_text())
    integ = restore_integrator((tmp_path / "integrator.xml").read_text())
    if integrator == "custom":
        assert isinstance(integ, OverdampedStokesIntegrator) and integ.strain == 0.0
        strain = lambda: integ.strain
    else:
        # the XML is written at the start: the state it holds is the run's start
        assert type(integ).__name__ == "FibreStokesIntegrator" and integ.getStrain() == 0.0
        strain = integ.getStrain
    ctx = mm.Context(system, integ, mm.Platform.getPlatformByName("Reference"))
    ctx.setPositions(sc.particles[0].positions)
    t = md.load(str(tmp_path / "trajectory.dcd"), top=str(tmp_path / "topology.pdb"))
    for k in range(1, 4):
        integ.step(sc.steps_per_frame)
        x = ctx.getState(getPositions=True).getPositions(asNumpy=True).value_in_unit(mm.unit.nanometer)
        np.testing.assert_allclose(x, t.xyz[k], atol=2e-5)
    assert strain() == pytest.approx(0.3)


@pytest.mark.parametrize("scheme", ["overdamped", "heun", "exponential", "trapezoidal"])
def test_integrators_come_back_as_their_class_from_xml(scheme):
    """Serialize, deserialize, restore: the restored integrator is its class again, its
    set_rate / strain / sync_step_size work, and stepping it gives the same positions as
    the original bit for bit (same step program on the Reference platform)."""
    from openmm_fibre.engines.openmm.integrators import (InertialStokesIntegrator, OverdampedStokesIntegrator,
                                                         restore_integrator)
    from openmm_fibre.engines.openmm.system import build_system
    from openmm_fibre.flows.linear import SimpleShear
    from openmm_fibre.particles.builders import BUILDERS

    rod = BUILDERS["square_rod"](levels=3, mass=0.2).oriented([0.8, 0.0, 0.6])
    psys = build_system([rod])
    flow = SimpleShear(rate=1.0)
    radii = psys.layout.radius
    if scheme in ("overdamped", "heun"):
        make = lambda: OverdampedStokesIntegrator(1e-3, flow, 5.0, radii, scheme="euler" if scheme == "overdamped"
                                                  else "heun")
        cls = OverdampedStokesIntegrator
    else:
        make = lambda: InertialStokesIntegrator(2e-4, flow, 5.0, radii, scheme=scheme)
        cls = InertialStokesIntegrator
    a = make()
    b = restore_integrator(mm.XmlSerializer.deserialize(mm.XmlSerializer.serialize(a)))
    assert type(b) is cls and b.scheme == scheme
    out = []
    for integ in (a, b):
        ctx = mm.Context(psys.system, integ, mm.Platform.getPlatformByName("Reference"))
        ctx.setPositions(psys.layout.positions)
        ctx.setVelocities(flow.velocity(psys.layout.positions))
        integ.step(200)
        integ.set_rate(-2.0)   # a flow reversal at twice the rate: dt in time halves
        integ.step(100)
        assert integ.getStepSize().value_in_unit(mm.unit.picosecond) == pytest.approx(integ.getGlobalVariableByName("strain_step") / 2)
        out.append((ctx.getState(getPositions=True).getPositions(asNumpy=True)._value, integ.strain))
    np.testing.assert_array_equal(out[0][0], out[1][0])
    assert out[0][1] == out[1][1] == pytest.approx(200 * a.getGlobalVariableByName("strain_step") + 100 *
                                                   a.getGlobalVariableByName("strain_step"))


def test_restore_refuses_a_foreign_integrator():
    from openmm_fibre.engines.openmm.integrators import restore_integrator

    with pytest.raises(ValueError, match="no openmm-fibre Stokes integrator"):
        restore_integrator(mm.CustomIntegrator(0.1))


def test_periodic_trigger_counts_match_its_firings():
    """The frames a file keeps on resume (count) are exactly those the trigger fired at."""
    for period, phase in ((1, 0), (3, 0), (4, 2)):
        trig = Periodic(period, phase)
        fired = [i for i in range(40) if trig(Frame(i, 0.0, None, None, {}))]
        for k in range(40):
            assert trig.count(k) == sum(1 for i in fired if i <= k)
        assert all(trig.next_after(i) == min(j for j in fired if j > i) for i in range(30))
    assert Periodic.every_strain(0.5, 0.1).period == 5
    with pytest.raises(ValueError, match="whole number"):
        Periodic.every_strain(0.25, 0.1)


class StrainLog(Writer):
    """A format registered by a test: one line "frame strain" every second frame, kept in
    memory until flushed, cut back to the checkpoint's frames on resume."""

    def __init__(self):
        self.trigger = Periodic(2)
        self.pending = []

    def start(self, run, resume_frame):
        self.path = run.folder / "strain.log"
        if resume_frame is None:
            self.path.write_text("")
        else:
            keep = self.path.read_text().splitlines(keepends=True)[:self.trigger.count(resume_frame)]
            self.path.write_text("".join(keep))

    def write(self, frame):
        self.pending.append(f"{frame.index} {frame.strain:.6f}\n")

    def flush(self):
        with open(self.path, "a") as f:
            f.writelines(self.pending)
        self.pending = []


def test_a_format_registered_by_one_line_writes_and_resumes(tmp_path, monkeypatch):
    """A writer added to FORMATS (one line) is imported, started, triggered every second frame
    and cut back on resume: an interrupted and resumed run's file equals the whole run's, frames
    0, 2, ..., 20 with strain 0.1 per frame."""
    from openmm_fibre.io import writers

    monkeypatch.setitem(writers.FORMATS, "strainlog", f"{__name__}:StrainLog")
    sc = parse_scenario(rod_text(2.0))
    run_scenario(sc, tmp_path / "whole", progress=False, plots=False, formats=["strainlog"])
    run_scenario(sc, tmp_path / "cut", progress=False, plots=False, formats=["strainlog"], max_frames=13)
    run_scenario(sc, tmp_path / "cut", resume=True, progress=False, plots=False)
    whole = (tmp_path / "whole" / "strain.log").read_text()
    assert (tmp_path / "cut" / "strain.log").read_text() == whole
    rows = np.loadtxt(tmp_path / "whole" / "strain.log")
    np.testing.assert_array_equal(rows[:, 0], np.arange(0, 21, 2))
    np.testing.assert_allclose(rows[:, 1], 0.1 * rows[:, 0], atol=1e-6)
    assert not (tmp_path / "whole" / "trajectory.dcd").exists()


def test_the_scenario_chooses_the_formats(tmp_path):
    """``[output] formats`` reaches the runner: GSD alone writes trajectory.gsd and no DCD; a
    format the package does not have is refused on one line naming the key."""
    text = rod_text(0.3).replace("[output]\n", '[output]\nformats = ["gsd"]\n')
    res = run_scenario(parse_scenario(text), tmp_path / "gsd", progress=False, plots=False)
    assert (tmp_path / "gsd" / "trajectory.gsd").is_file() and not (tmp_path / "gsd" / "trajectory.dcd").exists()
    assert res.frames > 1
    with pytest.raises(ScenarioError, match=r"\[output\] formats"):
        parse_scenario(rod_text(0.3).replace("[output]\n", '[output]\nformats = ["xyz"]\n'))
