"""``openmm-fibre sweep``: a scenario over a grid of its keys, the points as tasks on a local Dask
cluster; the table's rows against Jeffery's orbit and against the same point run directly, a
sweep killed and rerun without recomputing a finished point, and bad grids refused in one line."""

import csv
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("distributed")

from openmm_fibre import cli
from openmm_fibre.analysis.theory import integrate_jeffery
from openmm_fibre.io.output import read_observables
from openmm_fibre.runner import run_scenario
from openmm_fibre.scenario import parse_scenario
from openmm_fibre.sweep import RESULT, expand, load_grid, run_sweep, summarize

ROOT = Path(__file__).resolve().parent.parent
P0 = [0.8660254, 0.0, 0.5]
SHEAR = np.array([[0.0, 1.0, 0.0], [0.0, 0.0, 0.0], [0.0, 0.0, 0.0]])

# The quick-start rod cut short: a few thousand steps a point, a checkpoint every strain 0.5.
BASE = f"""\
[fluid]
viscosity = 5.0

[flow]
kind = "shear"
rate = 1.0

[integrator]
kind = "overdamped"
dt = 8e-4
strain = 3.0

[output]
interval = 0.1
checkpoint_interval = 0.5
formats = []

[[particles]]
species = "square_rod"
levels = 8
E = 8000.0
G = 8000.0
orientation = {P0}
"""
STRAINS = [1.0, 2.0, 3.0]
MODULI = [8000.0, 16000.0]


def _grid(folder, axes, scenario="base.toml"):
    folder.mkdir(parents=True, exist_ok=True)
    (folder / "base.toml").write_text(BASE)
    lines = [f'scenario = "{scenario}"', "", "[axes]"] + [f'"{k}" = {json.dumps(v)}' for k, v in axes.items()]
    path = folder / "grid.toml"
    path.write_text("\n".join(lines) + "\n")
    return path


def _rows(folder):
    with open(folder / "results.csv", newline="") as f:
        return list(csv.DictReader(f))


@pytest.fixture(scope="module")
def swept(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("sweep")
    grid = _grid(tmp, {"integrator.strain": STRAINS, "particles.E": MODULI})
    res = run_sweep(load_grid(grid), tmp / "out", workers=2, progress=False)
    return grid, tmp / "out", res


@pytest.fixture(scope="module")
def scheduler():
    """A running Dask scheduler on the loopback interface, as --scheduler would name one."""
    from dask.distributed import LocalCluster

    with LocalCluster(n_workers=2, threads_per_worker=1, processes=True, host="127.0.0.1",
                      dashboard_address=None) as cluster:
        yield cluster.scheduler_address


def test_grid_runs_on_a_local_cluster_into_one_table_and_plot(swept):
    grid, out, res = swept
    assert (res.points, res.finished, res.ran, res.blew_up) == (6, 6, 6, 0)
    rows = _rows(out)
    assert len(rows) == 6
    # Product order, first axis slowest; each folder named by its index and values.
    want = [(s, e) for s in STRAINS for e in MODULI]
    assert [(float(r["integrator.strain"]), float(r["particles.E"])) for r in rows] == want
    assert rows[3]["point"] == "0003_strain=2_E=16000"
    assert all(r["status"] == "done" for r in rows)
    assert (out / "sweep.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def _angle(p, q):
    return np.degrees(np.arccos(min(1.0, abs(float(np.dot(p, q))))))


def test_each_row_follows_jeffery_and_equals_the_point_run_directly(swept, tmp_path):
    """A stiff square rod turns as Jeffery's spheroid of its free-draining aspect ratio (a rigid
    body of four-fold symmetry follows Jeffery exactly): the swept strain moves the orientation
    along the orbit, the swept modulus sets how far the bending rod strays from it (as 1 / E, a
    small elastic deformation); and the point run on its own by run_scenario gives its row."""
    grid, out, _ = swept
    rows = _rows(out)
    a_e = float(read_observables(out / "points" / rows[0]["point"] / "observables.h5")["attrs"]["orbit_aspect_ratio"][0])
    P = [np.array([float(r[f"orientation_{c}"]) for c in "xyz"]) for r in rows]
    stray = []
    for r, p in zip(rows, P):
        strain = float(r["integrator.strain"])
        assert float(r["strain"]) == pytest.approx(strain, abs=1e-9)
        jeffery = integrate_jeffery(P0, strain, SHEAR, a_e, n_out=2)[1][-1]
        stray.append(_angle(p, jeffery))
        assert stray[-1] < 0.05, r["point"]   # degrees
    # Along the orbit: successive strains a few degrees apart, 50 times the tolerance.
    assert min(_angle(p, q) for p, q in zip(P[::2], P[2::2])) > 2.5
    # E doubled (rows in pairs: E, 2E at each strain) halves the drift of the orbit constant.
    drift = np.array([float(r["orbit_constant_drift"]) for r in rows]).reshape(3, 2)
    assert np.all((drift[:, 0] / drift[:, 1] > 1.7) & (drift[:, 0] / drift[:, 1] < 2.5))
    assert np.all(np.array(stray).reshape(3, 2)[:, 0] > np.array(stray).reshape(3, 2)[:, 1])
    point = expand(load_grid(grid))[5]
    run_scenario(parse_scenario(point.text, point.source, point.base_dir), tmp_path / "direct", progress=False,
                 plots=False)
    direct = summarize(tmp_path / "direct")
    for key, value in direct.items():
        assert float(rows[5][key]) == pytest.approx(value, rel=1e-12, abs=1e-12), key


def test_an_interrupted_point_is_resumed_to_the_uninterrupted_result(swept, scheduler, tmp_path):
    """A point folder with a checkpoint and no result (a run stopped partway) is resumed, not
    restarted, and ends where the uninterrupted point of the first sweep ended."""
    grid, out, _ = swept
    point = expand(load_grid(grid))[4]
    partial = tmp_path / "points" / point.name
    run_scenario(parse_scenario(point.text, point.source, point.base_dir), partial, progress=False, plots=False,
                 max_frames=12)
    assert (partial / "checkpoint.npz").is_file() and not (partial / RESULT).exists()
    res = run_sweep(load_grid(grid), tmp_path, scheduler=scheduler, progress=False)
    assert (res.finished, res.ran) == (6, 6)
    result = json.loads((partial / RESULT).read_text())
    assert result["resumed"] is True
    first = json.loads((out / "points" / point.name / RESULT).read_text())
    assert first["resumed"] is False
    for key in ("orientation_x", "orientation_y", "orientation_z", "orbit_constant", "strain"):
        assert result["summary"][key] == pytest.approx(first["summary"][key], rel=1e-9, abs=1e-12)


def _result_files(out):
    return sorted((out / "points").glob(f"*/{RESULT}"))


def test_a_killed_sweep_reruns_without_recomputing_a_finished_point(scheduler, tmp_path):
    """Kill the whole sweep (client, scheduler and worker) once two points have finished; the
    rerun (on a running scheduler) leaves their results and runs untouched and finishes the rest."""
    grid = _grid(tmp_path, {"integrator.strain": [4.0, 5.0, 6.0], "particles.E": MODULI})
    out = tmp_path / "out"
    proc = subprocess.Popen([sys.executable, "-m", "openmm_fibre", "sweep", str(grid), "--output", str(out),
                             "--workers", "1", "--quiet"], cwd=ROOT, start_new_session=True,
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        deadline = time.monotonic() + 60
        while len(_result_files(out)) < 2 and proc.poll() is None and time.monotonic() < deadline:
            time.sleep(0.02)
    finally:
        os.killpg(proc.pid, signal.SIGKILL)   # the process group: the sweep and its Dask processes
        proc.wait()
    finished = _result_files(out)
    assert 2 <= len(finished) < 6, "the sweep was not caught partway"
    before = {p.parent.name: (p.stat().st_mtime_ns, p.read_text(),
                              (p.parent / "observables.h5").stat().st_mtime_ns) for p in finished}
    res = run_sweep(load_grid(grid), out, scheduler=scheduler, progress=False)
    assert (res.points, res.finished, res.ran) == (6, 6, 6 - len(before))
    for name, (mtime, text, h5_mtime) in before.items():
        p = out / "points" / name / RESULT
        assert (p.stat().st_mtime_ns, p.read_text(), (p.parent / "observables.h5").stat().st_mtime_ns) == \
            (mtime, text, h5_mtime)
    rows = _rows(out)
    assert len(rows) == 6 and all(r["status"] == "done" for r in rows)
    assert [float(r["strain"]) for r in rows] == pytest.approx([4.0, 4.0, 5.0, 5.0, 6.0, 6.0])


def _refused(capsys, argv):
    rc = cli.main(argv)
    err = capsys.readouterr().err
    assert rc == 2
    lines = err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("openmm-fibre: error: "), err
    return lines[0]


@pytest.mark.parametrize("axes, words", [
    ({"nosuchtable.viscosity": [1.0]}, ["nosuchtable", "no table"]),
    ({"particles.modulus": [1.0, 2.0]}, ["modulus", "unknown key"]),      # the loader's own message
    ({"integrator.strain": [1.0], "particles.E": []}, ["particles.E", "empty"]),
    ({"particles.E": [8000.0, -1.0]}, ["point 0001_E=-1", "E"]),           # a bad value: the loader's check
    ({"particles.2.E": [8000.0]}, ["particles.2.E", "1 [[particles]]"]),
])
def test_bad_grids_are_refused_in_one_line_naming_the_problem(tmp_path, capsys, axes, words):
    grid = _grid(tmp_path, axes)
    line = _refused(capsys, ["sweep", str(grid), "--output", str(tmp_path / "out")])
    for w in words:
        assert w in line
    assert not (tmp_path / "out").exists()


@pytest.mark.parametrize("address, words", [
    ("tcp://127.0.0.1:1", ["tcp://127.0.0.1:1", "cannot connect"]),
    ("tcp://127.0.0.1", ["not a scheduler address"]),
])
def test_a_bad_or_unreachable_scheduler_is_refused_in_one_line(tmp_path, capsys, address, words):
    grid = _grid(tmp_path, {"particles.E": [8000.0]})
    line = _refused(capsys, ["sweep", str(grid), "--output", str(tmp_path / "out"), "--scheduler", address,
                             "--connect-timeout", "0.5"])
    for w in words:
        assert w in line


def test_without_dask_the_sweep_says_what_to_install(tmp_path, capsys, monkeypatch):
    monkeypatch.setitem(sys.modules, "dask", None)   # import dask -> ImportError
    grid = _grid(tmp_path, {"particles.E": [8000.0]})
    line = _refused(capsys, ["sweep", str(grid), "--output", str(tmp_path / "out")])
    assert "Dask" in line and "pip install" in line


def test_the_example_grid_expands_to_points_the_loader_accepts():
    grid = load_grid(ROOT / "systems" / "sweeps" / "sweep_example.toml")
    points = expand(grid)   # each point parsed and built by the scenario loader
    assert len(points) == grid.size == 6
    assert len({p.name for p in points}) == 6
    sc = parse_scenario(points[-1].text, points[-1].source, points[-1].base_dir)
    assert sc.particles[0].n_subunits == 4 * 8 and sc.strain == 35.0
