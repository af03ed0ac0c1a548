"""Whole runs: files written, readers (mdtraj, MDAnalysis), checkpoint and resume, blow-up."""

import os
import signal
import subprocess
import sys
import time
import warnings
from pathlib import Path

import numpy as np
import pytest

from openmm_fibre.io.output import load_checkpoint, read_observables
from openmm_fibre.runner import SimulationBlowUp, run_scenario
from openmm_fibre.scenario import parse_scenario
from run_texts import ROD, run_text

ROOT = Path(__file__).resolve().parents[1]

PARTICLES = ROD.format(levels=6) + """
[[particles]]
species = "chain"
n = 8
shape = "arc"
curvature_deg = 60.0
E = 2000.0
position = [0.0, 0.0, 40.0]
"""


def scenario(strain=2.0, kind="overdamped", engine="openmm", platform="Reference", integrator="auto"):
    return parse_scenario(run_text(PARTICLES, strain, kind=kind, engine=engine, platform=platform,
                                   integrator=integrator if engine == "openmm" else None))


def test_run_writes_files_that_mdtraj_and_mdanalysis_read(tmp_path):
    """Acceptance 8: topology + trajectory load in both readers with one residue per particle and
    particles whole (every bond length in the loaded frames within 1% of its rest length)."""
    import MDAnalysis as mda
    import mdtraj as md

    sc = scenario(2.0)
    res = run_scenario(sc, tmp_path, progress=False)
    assert res.frames == 21
    for name in ("topology.pdb", "trajectory.dcd", "observables.h5", "orientation.png", "orbit.png",
                 "orbit_constant.png", "checkpoint.npz", "scenario.toml"):
        assert (tmp_path / name).is_file(), name
    obs = read_observables(tmp_path / "observables.h5")
    assert obs["strain"].shape == (21,)
    assert obs["center_of_mass"].shape == (21, 2, 3)
    assert obs["orientation"].shape == (21, 2, 3)
    assert obs["orbit_constant"].shape == (21, 2)
    assert obs["reynolds_max"].shape == (21, 2)
    for key in ("config", "version", "engine", "platform"):
        assert key in obs["attrs"]
    assert obs["attrs"]["engine"] == "openmm" and obs["attrs"]["platform"] == "Reference"
    np.testing.assert_allclose(obs["strain"], np.arange(21) * 0.1, atol=1e-9)

    t = md.load(str(tmp_path / "trajectory.dcd"), top=str(tmp_path / "topology.pdb"))
    assert t.n_frames == 21 and t.n_atoms == 32 and t.topology.n_residues == 2
    rod, chain = sc.particles
    assert t.topology.n_bonds == len(rod.bonds) + len(chain.bonds)
    # mdtraj reports nm = subunit radii; the DCD stores float32.
    np.testing.assert_allclose(t.xyz[:, :24].mean(axis=1), obs["center_of_mass"][:, 0], atol=1e-3)
    for (i, j), d in zip(rod.bonds, rod.rest_lengths):
        L = np.linalg.norm(t.xyz[:, j] - t.xyz[:, i], axis=1)
        assert np.all(np.abs(L / d - 1) < 0.01)

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        u = mda.Universe(str(tmp_path / "topology.pdb"), str(tmp_path / "trajectory.dcd"))
    assert len(u.trajectory) == 21 and len(u.residues) == 2 and len(u.bonds) == t.topology.n_bonds
    u.trajectory[-1]
    # MDAnalysis reports Angstrom: 10 x the non-dimensional lengths.
    np.testing.assert_allclose(u.residues[1].atoms.positions.mean(axis=0) / 10, obs["center_of_mass"][-1, 1], atol=1e-3)


@pytest.mark.parametrize("engine,platform,kind,integrator", [("openmm", "Reference", "inertial", "compiled"),
                                                             ("openmm", "Reference", "inertial", "custom"),
                                                             ("openmm", "CPU", "overdamped", "compiled"),
                                                             ("reference", "CPU", "overdamped", "auto")])
def test_interrupted_run_resumes_to_the_same_state(tmp_path, engine, platform, kind, integrator):
    """Acceptance 9 (in process): a run stopped after 12 frames, past its checkpoint at frame 10,
    then resumed, ends in the same state as an uninterrupted run, with the same frames (both
    OpenMM integrators: each writes its own checkpoints)."""
    sc = scenario(3.0, kind=kind, engine=engine, platform=platform, integrator=integrator)
    run_scenario(sc, tmp_path / "whole", progress=False, plots=False)
    r = run_scenario(sc, tmp_path / "cut", progress=False, plots=False, max_frames=12)
    assert r.frames == 13
    run_scenario(sc, tmp_path / "cut", resume=True, progress=False, plots=False)
    _assert_same_run(tmp_path / "whole", tmp_path / "cut")


def _assert_same_run(a, b):
    import mdtraj as md

    oa, ob = read_observables(a / "observables.h5"), read_observables(b / "observables.h5")
    assert oa["strain"].shape == ob["strain"].shape
    np.testing.assert_array_equal(oa["strain"], ob["strain"])
    for key in ("center_of_mass", "orientation", "tracer"):
        np.testing.assert_array_equal(oa[key], ob[key])
    ta = md.load(str(a / "trajectory.dcd"), top=str(a / "topology.pdb"))
    tb = md.load(str(b / "trajectory.dcd"), top=str(b / "topology.pdb"))
    assert ta.n_frames == tb.n_frames == len(oa["strain"])
    np.testing.assert_array_equal(ta.xyz, tb.xyz)
    assert load_checkpoint(a / "checkpoint.npz")[1]["frame"] == load_checkpoint(b / "checkpoint.npz")[1]["frame"]


def test_killed_run_resumes_from_its_checkpoint(tmp_path):
    """Acceptance 9 (a real kill): SIGKILL the CLI mid-run, resume it; the observables, the
    trajectory frames and the final checkpointed frame equal those of an uninterrupted run."""
    # Long enough (1000 frames) that the kill surely lands mid-run on a fast machine.
    text = run_text(PARTICLES, 100.0)
    cfg = tmp_path / "run.toml"
    cfg.write_text(text)
    env = dict(os.environ, PYTHONPATH=str(ROOT) + os.pathsep + os.environ.get("PYTHONPATH", ""))
    cmd = [sys.executable, "-m", "openmm_fibre.cli", "run", str(cfg), "--quiet"]
    subprocess.run(cmd + ["--output", str(tmp_path / "whole")], check=True, env=env, capture_output=True)
    proc = subprocess.Popen(cmd + ["--output", str(tmp_path / "cut")], env=env,
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    ck = tmp_path / "cut" / "checkpoint.npz"
    deadline = time.time() + 120
    while time.time() < deadline:
        if ck.is_file() and load_checkpoint(ck)[1]["frame"] >= 50:
            break
        time.sleep(0.05)
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    frame_at_kill = load_checkpoint(ck)[1]["frame"]
    assert 50 <= frame_at_kill < 1000, "the run must be killed mid-way"
    out = subprocess.run(cmd + ["--output", str(tmp_path / "cut"), "--resume"], env=env, capture_output=True, text=True)
    assert out.returncode == 0, out.stderr
    _assert_same_run(tmp_path / "whole", tmp_path / "cut")


def test_resume_refuses_a_changed_scenario(tmp_path):
    run_scenario(scenario(0.5), tmp_path, progress=False, plots=False)
    with pytest.raises(ValueError, match="differs"):
        run_scenario(scenario(1.0), tmp_path, resume=True, progress=False)


def test_blow_up_names_strain_and_particle_and_keeps_frames(tmp_path):
    """Nearly bond-less chains in strong extension: bonds stretch past 100% and the run stops
    with a message naming the strain and the particle; earlier frames stay on disk."""
    sc = parse_scenario("""
[fluid]
viscosity = 1.0
[flow]
kind = "planar_extension"
[integrator]
kind = "overdamped"
dt = 1e-3
strain = 5.0
[output]
interval = 0.05
[[particles]]
species = "chain"
n = 5
E = 1e-6
bending = false
orientation = [1.0, 0.0, 0.0]
""")
    with pytest.raises(SimulationBlowUp, match=r"strain 0\.\d+: particle 0 \(chain\).*stretched"):
        run_scenario(sc, tmp_path, progress=False)
    obs = read_observables(tmp_path / "observables.h5")
    # extension by exp(strain) - 1 > 1 happens at strain ln 2 = 0.69: frames up to there are kept
    assert 0.6 < obs["strain"][-1] < 0.75 and len(obs["strain"]) >= 12


def test_resume_across_a_rate_change_with_the_trapezoidal_scheme(tmp_path):
    """A flow reversal scheduled between the last checkpoint and the interruption, with the
    thesis's two-level scheme (whose previous-step state must survive the checkpoint): the
    resumed run equals the uninterrupted one."""
    text = run_text(PARTICLES, 3.0, kind="inertial").replace("subunit_mass = 0.2\n",
                                                             'subunit_mass = 0.2\nscheme = "trapezoidal"\n')
    text = text.replace('kind = "shear"', 'kind = "shear"\nschedule = [[1.15, -1.0], [2.5, 1.0]]')
    text = text.replace("dt = 1e-3", "dt = 2.5e-4")  # the trapezoidal scheme needs dt < ~2 m / zeta
    sc = parse_scenario(text)
    run_scenario(sc, tmp_path / "whole", progress=False, plots=False)
    run_scenario(sc, tmp_path / "cut", progress=False, plots=False, max_frames=12)
    run_scenario(sc, tmp_path / "cut", resume=True, progress=False, plots=False)
    _assert_same_run(tmp_path / "whole", tmp_path / "cut")
    # the reversal really happened: the rod's centre of mass x stays put but its orientation
    # retraces its path between strain 1.15 and 2.3
    P = read_observables(tmp_path / "whole" / "observables.h5")["orientation"][:, 0]
    np.testing.assert_allclose(P[23], P[0], atol=2e-3)


def test_non_finite_positions_stop_the_run_with_files_consistent(tmp_path, monkeypatch):
    """A divergence that reaches NaN within one frame is reported as a blow-up (exit code 3 in
    the CLI), and the trajectory and observables keep the same frames."""
    import openmm_fibre.runner as runner

    class Diverging(runner.FibreSimulation):
        calls = 0

        def state(self):
            x, v = super().state()
            Diverging.calls += 1
            if Diverging.calls > 14:
                x = x.copy()
                x[30] = np.nan
            return x, v

    monkeypatch.setattr(runner, "FibreSimulation", Diverging)
    with pytest.raises(SimulationBlowUp, match=r"particle 1 \(chain\) has non-finite positions"):
        run_scenario(scenario(3.0), tmp_path, progress=False)
    import mdtraj as md

    obs = read_observables(tmp_path / "observables.h5")
    t = md.load(str(tmp_path / "trajectory.dcd"), top=str(tmp_path / "topology.pdb"))
    assert len(obs["strain"]) == t.n_frames == 14
