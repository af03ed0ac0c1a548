"""Defects of the run's files, each found by a test that failed before its fix: a trajectory
deleted under a running run, raw OS / h5py / numpy messages, a missing scenario.toml on resume.
The checks: one line naming the file and the problem (no errno, no library advice), and the
frames that could be kept equal those of an undisturbed run."""

import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

import openmm_fibre.runner as runner
from openmm_fibre.errors import RunError
from openmm_fibre.io.output import read_observables
from openmm_fibre.runner import run_scenario
from openmm_fibre.scenario import parse_scenario
from run_texts import rod_text

ROOT = Path(__file__).resolve().parents[1]




def scenario(strain=1.0):
    return parse_scenario(rod_text(strain))


def _one_line(msg, *names):
    assert "\n" not in msg and "Errno" not in msg and "allow_pickle" not in msg, msg
    for n in names:
        assert n in msg, msg


def test_deleted_trajectory_stops_the_run_and_is_written_back(tmp_path, monkeypatch):
    """trajectory.dcd deleted at frame 3: the run stops at its next flush (the checkpoint at
    frame 5) with a RunError naming the file, the file is back with the frames written through
    the open descriptor, and a resume ends with the same frames as an undisturbed run."""
    import mdtraj as md

    sc = scenario(1.0)
    run_scenario(sc, tmp_path / "whole", progress=False, plots=False)
    cut = tmp_path / "cut"

    class Deleting(runner.FibreSimulation):
        calls = 0

        def state(self):
            Deleting.calls += 1
            if Deleting.calls == 4:
                os.remove(cut / "trajectory.dcd")
            return super().state()

    monkeypatch.setattr(runner, "FibreSimulation", Deleting)
    with pytest.raises(RunError) as e:
        run_scenario(sc, cut, progress=False, plots=False)
    _one_line(str(e.value), "trajectory.dcd", "deleted during the run", "written back")
    t = md.load(str(cut / "trajectory.dcd"), top=str(cut / "topology.pdb"))
    assert t.n_frames == 6
    monkeypatch.undo()
    run_scenario(sc, cut, resume=True, progress=False, plots=False)
    a = md.load(str(tmp_path / "whole" / "trajectory.dcd"), top=str(tmp_path / "whole" / "topology.pdb"))
    b = md.load(str(cut / "trajectory.dcd"), top=str(cut / "topology.pdb"))
    np.testing.assert_array_equal(a.xyz, b.xyz)
    np.testing.assert_array_equal(read_observables(tmp_path / "whole" / "observables.h5")["orientation"],
                                  read_observables(cut / "observables.h5")["orientation"])


def test_output_at_an_existing_file_is_one_line(tmp_path):
    f = tmp_path / "file"
    f.write_text("x")
    with pytest.raises(RunError) as e:
        run_scenario(scenario(0.2), f, progress=False, plots=False)
    _one_line(str(e.value), str(f), "not a folder")


def test_output_that_cannot_be_created_is_one_line():
    with pytest.raises(RunError) as e:
        run_scenario(scenario(0.2), "/proc/openmm_fibre_x/run", progress=False, plots=False)
    _one_line(str(e.value), "/proc/openmm_fibre_x/run", "cannot create the output folder")


def test_cli_output_at_a_file_exits_2_with_one_line(tmp_path):
    cfg = tmp_path / "run.toml"
    cfg.write_text(rod_text(0.2))
    (tmp_path / "file").write_text("x")
    env = dict(os.environ, PYTHONPATH=str(ROOT) + os.pathsep + os.environ.get("PYTHONPATH", ""))
    p = subprocess.run([sys.executable, "-m", "openmm_fibre", "run", str(cfg), "--output", str(tmp_path / "file"),
                        "--quiet"], env=env, capture_output=True, text=True)
    assert p.returncode == 2
    lines = p.stderr.strip().splitlines()
    assert len(lines) == 1 and "not a folder" in lines[0] and "Errno" not in lines[0], p.stderr


def _interrupted(tmp_path):
    sc = scenario(1.0)
    run_scenario(sc, tmp_path, progress=False, plots=False, max_frames=7)
    return sc


def test_truncated_observables_on_resume_is_one_line(tmp_path):
    sc = _interrupted(tmp_path)
    path = tmp_path / "observables.h5"
    with open(path, "r+b") as f:
        f.truncate(path.stat().st_size // 2)
    with pytest.raises(RunError) as e:
        run_scenario(sc, tmp_path, resume=True, progress=False, plots=False)
    _one_line(str(e.value), str(path), "damaged or truncated")


def test_random_checkpoint_is_one_line(tmp_path):
    sc = _interrupted(tmp_path)
    path = tmp_path / "checkpoint.npz"
    path.write_bytes(np.random.default_rng(1).bytes(4000))
    with pytest.raises(RunError) as e:
        run_scenario(sc, tmp_path, resume=True, progress=False, plots=False)
    _one_line(str(e.value), str(path), "not a checkpoint")


def test_missing_scenario_copy_on_resume_says_missing(tmp_path):
    sc = _interrupted(tmp_path)
    (tmp_path / "scenario.toml").unlink()
    with pytest.raises(RunError) as e:
        run_scenario(sc, tmp_path, resume=True, progress=False, plots=False)
    _one_line(str(e.value), "scenario.toml", "missing")
    assert "differs" not in str(e.value)


def test_checkpoint_of_an_integrator_with_other_variables_is_refused(tmp_path):
    """A checkpoint written before the integrators gained their scheme global loads into the
    new integrator without an error but shifts its variables (measured: the scheme global read
    back the mobility 1/(6 pi eta a)); resume refuses it instead of continuing wrongly. The old
    checkpoint is imitated by one of an integrator without that global."""
    import openmm as mm

    from openmm_fibre.engines.openmm.integrators import OverdampedStokesIntegrator
    from openmm_fibre.engines.openmm.system import build_system
    from openmm_fibre.io.output import load_checkpoint, save_checkpoint

    sc = _interrupted(tmp_path)
    _, meta = load_checkpoint(tmp_path / "checkpoint.npz")

    class Older(OverdampedStokesIntegrator):
        def addGlobalVariable(self, name, value):
            return -1 if name == "stokes_scheme" else super().addGlobalVariable(name, value)

    psys = build_system(sc.particles)
    integ = Older(1e-3, sc.flow, 5.0, psys.layout.radius)
    ctx = mm.Context(psys.system, integ, mm.Platform.getPlatformByName("Reference"))
    ctx.setPositions(psys.layout.positions)
    save_checkpoint(tmp_path / "checkpoint.npz", ctx.createCheckpoint(), meta)
    with pytest.raises(RunError) as e:
        run_scenario(sc, tmp_path, resume=True, progress=False, plots=False)
    _one_line(str(e.value), "checkpoint.npz", "other variables")
