"""Parameter sweeps: one scenario run over a grid of its keys, each point an independent Dask task.

A grid file names a base scenario and the axes to vary::

    scenario = "../quickstart.toml"     # relative to the grid file; or an inline [scenario] table
    plot = "orbit_constant"             # optional: the summary column sweep.png draws

    [axes]                              # the grid is the Cartesian product, first axis slowest
    "particles.E" = [2000.0, 8000.0, 32000.0]
    "integrator.strain" = [35.0, 70.0]

An axis is a dotted scenario key, spelled as the scenario's tables are: ``"fluid.viscosity"``,
``"flow.rate"``, ``"flow.geometry_options.n_radial"``, ``"suspension.seed"`` (seeds are an axis
like any other). A ``[[particles]]`` table is named by its number as in the loader's messages,
``"particles.2.E"``; ``"particles.E"`` is the only particle's when there is one. Each point's
scenario is the base with the axis keys replaced, checked by the normal loader before anything
runs: a key the format does not know, or a bad value, is refused with the loader's own message.

:func:`run_sweep` writes, under the output folder,

* ``points/0003_E=8000_strain=70/``: a run folder per point (as ``openmm-fibre run`` writes) and,
  once its run is over, ``result.json`` (written atomically) with the point's keys and summary;
* ``results.csv``: one row per finished point, its key values and summary observables
  (:func:`summarize`), rebuilt from the ``result.json`` files;
* ``sweep.png``: one summary column against the first axis, a line per value of the others.

A rerun skips every point with a ``result.json``, resumes every point with a checkpoint and no
result (``run_scenario(..., resume=True)``), and starts the others; a point's result is written
by the worker that ran it, so a client or worker that dies loses no finished point.

Points run on a ``dask.distributed.LocalCluster`` (one process per core, one thread each) or on
an existing scheduler (``scheduler="tcp://host:port"``). On a SLURM or PBS cluster, start one with
dask-jobqueue (not a dependency of this package) and pass its address::

    from dask_jobqueue import SLURMCluster
    cluster = SLURMCluster(cores=1, processes=1, memory="2GB", walltime="04:00:00")
    cluster.scale(jobs=32)
    print(cluster.scheduler_address)    # -> openmm-fibre sweep GRID.toml --output DIR --scheduler ...

The workers must import this same openmm-fibre (and read the base scenario's particle or field
files, and write to the output folder: a shared file system).
"""

from __future__ import annotations

import csv
import itertools
import json
import logging
import math
import os
import re
import time
import tomllib
import warnings
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from openmm_fibre.errors import InputError, SimulationBlowUp, SweepError

__all__ = ["Axis", "Grid", "Point", "SweepResult", "load_grid", "parse_grid", "expand", "run_point", "run_sweep",
           "summarize", "SUMMARY_COLUMNS", "RESULT"]

log = logging.getLogger(__name__)

RESULT = "result.json"
CONNECT_TIMEOUT = 5.0  # seconds to reach a --scheduler before giving up
_INSTALL = "python3 -m pip install 'openmm-fibre[sweep]' (dask, distributed and tomli-w)"

#: The summary observables of a point (:func:`summarize`), in the table's order; a column is written
#: only where the run has it (a finite value).
SUMMARY_COLUMNS = {
    "strain": "final strain",
    "orbit_constant": "final Jeffery orbit constant C, mean over the particles with an orientation",
    "orbit_constant_drift": "largest |C(strain) - C(0)| of any particle over the run",
    "orientation_x": "final orientation of the particle (single-particle runs)",
    "orientation_y": "final orientation of the particle (single-particle runs)",
    "orientation_z": "final orientation of the particle (single-particle runs)",
    "a2_xx": "final second-moment orientation tensor <pp>, xx", "a2_yy": "final <pp>, yy",
    "a2_zz": "final <pp>, zz", "a2_xy": "final <pp>, xy", "a2_xz": "final <pp>, xz", "a2_yz": "final <pp>, yz",
    "viscosity_tif_mean": "relative viscosity from the transversely isotropic fluid, mean over the run",
    "viscosity_particle_mean": "relative viscosity from the particle stresslets, mean over the run",
    "bond_strain_max": "largest |r - d| / d of any bond over the run",
    "reynolds_max": "largest subunit Reynolds number over the run",
    "min_gap": "smallest gap between subunits of different particles over the run",
}
_PLOT_DEFAULTS = ("viscosity_particle_mean", "orbit_constant", "a2_xx", "strain")
_GRID_KEYS = ("scenario", "axes", "plot")


# -- the grid ----------------------------------------------------------------------------------
@dataclass(frozen=True)
class Axis:
    """One swept key: ``key`` as the grid spells it, ``path`` into the scenario's TOML data
    (table names and 0-based array indices), and its values."""

    key: str
    path: tuple
    values: tuple

    @property
    def name(self) -> str:
        """The short name used in point folder names (the key's last word)."""
        return self.path[-1] if isinstance(self.path[-1], str) else self.key.replace(".", "-")


@dataclass(frozen=True)
class Grid:
    """A parsed grid file: the base scenario's data, the folder its relative file names are read
    from, the axes (first axis slowest) and the summary column to plot (None: the first present of
    viscosity, orbit constant, a2_xx, strain)."""

    source: str
    base: dict
    base_dir: Path
    axes: tuple
    plot: str | None = None

    @property
    def size(self) -> int:
        return math.prod(len(a.values) for a in self.axes)


@dataclass(frozen=True)
class Point:
    """One grid point: its index in the product, the axis values, its folder name and the
    scenario text it runs (the base with the keys replaced)."""

    index: int
    values: tuple  # ((key, value), ...) in axis order
    name: str
    text: str
    source: str
    base_dir: Path


def _refuse(source, msg):
    return SweepError(f"{source}: {msg}")


def _flatten(table, prefix=()):
    """[axes] as ((dotted key, value), ...): an unquoted dotted key parses as nested tables."""
    for k, v in table.items():
        if isinstance(v, dict):
            yield from _flatten(v, prefix + (k,))
        else:
            yield ".".join(prefix + (k,)), v


def _resolve(data: dict, key: str, where: str) -> tuple:
    """The path of a dotted key into scenario data; every table on the way must exist (the last
    word may be a key the base leaves at its default: the loader checks it)."""
    parts = key.split(".")
    if not all(parts):
        raise SweepError(f"{where}: {key!r} is not a dotted scenario key (e.g. \"fluid.viscosity\")")
    node, path = data, []
    for i, part in enumerate(parts):
        here = ".".join(parts[:i]) or "the scenario"
        if isinstance(node, list):
            if part.isdigit():
                k = int(part)
                if not 1 <= k <= len(node):
                    raise SweepError(f"{where}: {key!r}: the scenario has {len(node)} [[{parts[i - 1]}]] table(s); "
                                     f"number them 1 to {len(node)}")
                path.append(k - 1)
                node = node[k - 1]
                continue
            if len(node) != 1:
                raise SweepError(f"{where}: {key!r}: the scenario has {len(node)} [[{parts[i - 1]}]] tables; name one "
                                 f"by its number, e.g. \"{'.'.join(parts[:i] + ['1'] + parts[i:])}\"")
            path.append(0)
            node = node[0]
        if not isinstance(node, dict):
            raise SweepError(f"{where}: {key!r}: {here} is a value, not a table")
        if i == len(parts) - 1:
            path.append(part)
            break
        if part not in node:
            tables = [k for k, v in node.items() if isinstance(v, (dict, list))]
            raise SweepError(f"{where}: {key!r}: the scenario has no table {part!r} in {here} "
                             f"(its tables: {', '.join(tables) or 'none'})")
        path.append(part)
        node = node[part]
    return tuple(path)


def parse_grid(data: dict, source: str = "<grid>", base_dir: Path | None = None) -> Grid:
    """Check grid data (a parsed grid TOML document) and read its base scenario.

    Parameters
    ----------
    data : dict
        ``scenario`` (a file name relative to ``base_dir``, or an inline table), ``[axes]`` and
        optionally ``plot``.
    source : str
        The grid's name in messages.
    base_dir : Path, optional
        The grid file's folder (default the current one).

    Raises
    ------
    SweepError
        The first problem, as one line naming the grid and the key.
    """
    base_dir = Path(".") if base_dir is None else Path(base_dir)
    unknown = [k for k in data if k not in _GRID_KEYS]
    if unknown:
        raise _refuse(source, f"unknown key {unknown[0]!r} (a grid has: {', '.join(_GRID_KEYS)})")
    sc = data.get("scenario")
    if isinstance(sc, str):
        from openmm_fibre.scenario import read_scenario_text

        path = base_dir / sc
        try:
            text = read_scenario_text(path)
        except InputError as e:
            raise _refuse(source, f"scenario: {e}") from None
        try:
            base = tomllib.loads(text)
        except tomllib.TOMLDecodeError as e:
            raise _refuse(source, f"scenario: {path}: not valid TOML: {e}") from None
        scenario_dir = path.parent
    elif isinstance(sc, dict):
        base, scenario_dir = sc, base_dir
    else:
        raise _refuse(source, "scenario: give the base scenario's file (scenario = \"run.toml\", relative to the "
                              "grid) or an inline [scenario] table")
    axes_table = data.get("axes")
    if not isinstance(axes_table, dict) or not axes_table:
        raise _refuse(source, "[axes]: give at least one axis, e.g. \"particles.E\" = [2000.0, 8000.0]")
    axes, seen = [], {}
    for key, values in _flatten(axes_table):
        where = f"{source}: [axes]"
        if not isinstance(values, list):
            raise SweepError(f"{where} {key!r}: must be a list of values, got {values!r}")
        if not values:
            raise SweepError(f"{where} {key!r}: is empty; an axis needs at least one value")
        path = _resolve(base, key, where)
        if path in seen:
            raise SweepError(f"{where} {key!r}: the same scenario key as {seen[path]!r}")
        seen[path] = key
        if len({json.dumps(v, sort_keys=True) for v in values}) != len(values):
            raise SweepError(f"{where} {key!r}: repeats a value ({values!r})")
        axes.append(Axis(key, path, tuple(values)))
    plot = data.get("plot")
    if plot is not None and plot not in SUMMARY_COLUMNS:
        raise _refuse(source, f"plot: {plot!r} is not a summary column (columns: {', '.join(SUMMARY_COLUMNS)})")
    return Grid(source, base, scenario_dir, tuple(axes), plot)


def load_grid(path) -> Grid:
    """Read and check a grid file (its base scenario's path is relative to the grid's folder)."""
    p = Path(path)
    if p.is_dir():
        raise SweepError(f"{p}: is a directory, not a grid file (give the .toml file)")
    try:
        data = tomllib.loads(p.read_text())
    except FileNotFoundError:
        raise SweepError(f"{p}: no such grid file") from None
    except (OSError, UnicodeDecodeError) as e:
        raise SweepError(f"{p}: cannot read: {e}") from None
    except tomllib.TOMLDecodeError as e:
        raise SweepError(f"{p}: not valid TOML: {e}") from None
    return parse_grid(data, str(p), p.parent)


def _label(v) -> str:
    """A value as it appears in a folder name: short, and only characters safe in any file system."""
    if isinstance(v, bool):
        s = "true" if v else "false"
    elif isinstance(v, float):
        s = f"{v:.6g}"
    elif isinstance(v, list):
        s = ",".join(_label(x) for x in v)
    else:
        s = str(v)
    return re.sub(r"[^A-Za-z0-9.,+-]+", "-", s)[:40]


def _toml_text(data: dict) -> str:
    try:
        import tomli_w
    except ImportError:
        raise SweepError(f"sweeps need the tomli-w package: {_INSTALL}") from None
    return tomli_w.dumps(data)


def _replaced(base: dict, path: tuple, value) -> dict:
    """A copy of ``base`` with the key at ``path`` set (tables copied along the path only)."""
    top = dict(base)
    node = top
    for step in path[:-1]:
        child = node[step]
        child = list(child) if isinstance(child, list) else dict(child)
        node[step] = child
        node = child
    node[path[-1]] = value
    return top


def expand(grid: Grid, *, check: bool = True) -> list[Point]:
    """The grid's points in product order (first axis slowest), each scenario checked by the loader.

    Raises
    ------
    ScenarioError
        A point's scenario refused by the loader, its message naming the point (``GRID point
        0003_E=8000: [[particles]] #1 E: ...``).
    """
    from openmm_fibre.scenario import parse_scenario

    combos = list(itertools.product(*(a.values for a in grid.axes)))
    width = max(4, len(str(len(combos) - 1)))
    grid_name = Path(grid.source).name
    points = []
    for index, combo in enumerate(combos):
        data = grid.base
        for axis, value in zip(grid.axes, combo):
            data = _replaced(data, axis.path, value)
        name = f"{index:0{width}d}_" + "_".join(f"{a.name}={_label(v)}" for a, v in zip(grid.axes, combo))
        keys = ", ".join(f"{a.key} = {json.dumps(v)}" for a, v in zip(grid.axes, combo))
        # The header names no folder: the text must not change with the path the grid was given by
        # (a resumed point compares it with the copy its run started with).
        text = f"# Point {name} of the sweep {grid_name}: {keys}\n\n" + _toml_text(data)
        source = f"{grid.source} point {name}"
        if check:
            parse_scenario(text, source, grid.base_dir)
        points.append(Point(index, tuple((a.key, v) for a, v in zip(grid.axes, combo)), name, text, source,
                            grid.base_dir))
    return points


# -- one point ---------------------------------------------------------------------------------
def summarize(folder) -> dict:
    """A run folder's summary observables (:data:`SUMMARY_COLUMNS`), read from its observables.h5;
    only the finite ones."""
    from openmm_fibre.io.output import read_observables

    obs = read_observables(Path(folder) / "observables.h5")
    out = {"strain": float(obs["strain"][-1])}
    with warnings.catch_warnings():   # all-NaN slices (spheres have no orientation) are data, not a fault
        warnings.simplefilter("ignore", RuntimeWarning)
        C = obs.get("orbit_constant")
        if C is not None and np.isfinite(C).any():
            out["orbit_constant"] = float(np.nanmean(C[-1]))
            out["orbit_constant_drift"] = float(np.nanmax(np.abs(C - C[0])))
        P = obs.get("orientation")
        if P is not None and P.shape[1] == 1:
            out.update(zip(("orientation_x", "orientation_y", "orientation_z"), map(float, P[-1, 0])))
        a2 = obs.get("a2")
        if a2 is not None:
            for (i, j) in ((0, 0), (1, 1), (2, 2), (0, 1), (0, 2), (1, 2)):
                out[f"a2_{'xyz'[i]}{'xyz'[j]}"] = float(a2[-1, i, j])
        visc = obs.get("viscosity")
        if visc is not None and len(visc) > 1:
            for k, which in enumerate(("tif", "particle")):
                out[f"viscosity_{which}_mean"] = float(np.nanmean(visc[1:, k]))
        for key, reduce in (("bond_strain_max", np.nanmax), ("reynolds_max", np.nanmax), ("min_gap", np.nanmin)):
            if key in obs and obs[key].size:
                out[key] = float(reduce(obs[key]))
    return {k: v for k, v in out.items() if math.isfinite(v)}


def _complete(folder: Path) -> bool:
    """Whether the folder's run finished (observables.h5 marked complete): killed after its run
    but before its result, a point needs only its result written."""
    import h5py

    try:
        with h5py.File(folder / "observables.h5", "r") as f:
            return bool(f.attrs.get("complete", False))
    except (OSError, KeyError):
        return False


def _write_atomic(path: Path, text: str):
    """Temporary file, fsync, rename: a kill leaves the old file or the new one, never half of one."""
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    with open(tmp, "w") as f:
        f.write(text)
        f.flush()
        os.fsync(f.fileno())
    os.replace(tmp, path)


def run_point(spec: dict) -> dict:
    """Run one point into its folder and write its ``result.json``; the Dask task of a sweep.

    ``spec`` holds plain data (it travels to the worker): ``folder``, ``text``, ``source``,
    ``base_dir``, ``index``, ``name``, ``values`` ([[key, value], ...]), ``engine``, ``platform``.
    A folder with a checkpoint and no result is resumed; one whose run finished gets its result
    only; a run that blows up is a finished point with status ``"blew up"`` (rerunning it would
    blow up again). Returns the result written.
    """
    from openmm_fibre.runner import run_scenario
    from openmm_fibre.scenario import parse_scenario

    folder = Path(spec["folder"])
    done = folder / RESULT
    if done.is_file():   # a second copy of the task (a worker lost after the first had finished)
        return json.loads(done.read_text())
    scenario = parse_scenario(spec["text"], spec["source"], Path(spec["base_dir"]))
    result = {"index": spec["index"], "point": spec["name"], "values": dict(spec["values"]), "status": "done",
              "resumed": False}
    t0 = time.perf_counter()
    try:
        if not _complete(folder):
            resume = (folder / "checkpoint.npz").is_file()
            # No checkpoint: a start killed before its first one; nothing in the folder to keep.
            res = run_scenario(scenario, folder, engine=spec["engine"], platform=spec["platform"], resume=resume,
                               overwrite=not resume, progress=False, plots=False)
            result.update(resumed=resume, engine=res.engine, platform=res.platform)
            if res.ended:
                result["ended"] = res.ended
    except SimulationBlowUp as e:
        result.update(status="blew up", message=str(e))
    result["wall_seconds"] = time.perf_counter() - t0
    result["summary"] = summarize(folder) if (folder / "observables.h5").is_file() else {}
    _write_atomic(done, json.dumps(result, indent=1) + "\n")
    return result


# -- the sweep ---------------------------------------------------------------------------------
@dataclass
class SweepResult:
    output: Path
    points: int       # in the grid
    finished: int     # with a result (this call's and earlier ones)
    ran: int          # run (or resumed) by this call
    blew_up: int
    table: Path
    plot: Path | None


def _check_scheduler(address: str) -> str:
    m = re.fullmatch(r"(?:(tcp|tls)://)?(\[[0-9A-Fa-f:]+\]|[A-Za-z0-9.-]+):(\d+)", address)
    if not m or not 0 < int(m.group(3)) < 65536:
        raise SweepError(f"--scheduler {address!r}: not a scheduler address (tcp://HOST:PORT, e.g. "
                         "tcp://127.0.0.1:8786)")
    return address if m.group(1) else f"tcp://{address}"


def _dask():
    try:
        from dask import distributed
    except ImportError:
        raise SweepError(f"sweeps run on Dask, which is not installed: {_INSTALL}") from None
    return distributed


class _Cluster:
    """A Dask client on the given scheduler, or on a LocalCluster it starts (and closes)."""

    def __init__(self, scheduler=None, workers=None, timeout=CONNECT_TIMEOUT):
        self.scheduler, self.workers, self.timeout = scheduler, workers, timeout
        self.cluster = self.client = None

    def __enter__(self):
        distributed = _dask()
        if self.scheduler is not None:
            try:
                self.client = distributed.Client(self.scheduler, timeout=self.timeout)
            except (OSError, TimeoutError) as e:
                raise SweepError(f"--scheduler {self.scheduler}: cannot connect ({e})") from None
            log.info("sweep: on the scheduler at %s", self.scheduler)
            return self.client
        n = self.workers or os.cpu_count() or 1
        # One OpenMM thread per worker: the cores are shared out between the workers' processes.
        env = {"OPENMM_CPU_THREADS": os.environ.get("OPENMM_CPU_THREADS", "1")}
        self.cluster = distributed.LocalCluster(n_workers=n, threads_per_worker=1, processes=True, host="127.0.0.1",
                                                dashboard_address=None, env=env)
        self.client = distributed.Client(self.cluster)
        log.info("sweep: a local Dask cluster of %d worker processes", n)
        return self.client

    def __exit__(self, *exc):
        if self.client is not None:
            self.client.close()
        if self.cluster is not None:
            self.cluster.close()


def _check_folders(points, root: Path):
    """Refuse point folders that hold another scenario's run (a changed base or grid)."""
    for p in points:
        saved = root / p.name / "scenario.toml"
        if saved.is_file() and saved.read_text() != p.text:
            raise SweepError(f"{saved.parent}: holds a run of another scenario (the grid or its base scenario "
                             "changed); use a new --output or remove that folder")


def run_sweep(grid: Grid, output, *, scheduler=None, workers=None, engine=None, platform=None, progress=True,
              timeout=CONNECT_TIMEOUT) -> SweepResult:
    """Run every point of a grid not yet finished in ``output``, then write the table and plot.

    Parameters
    ----------
    grid : Grid
        From :func:`load_grid`.
    output : path
        The sweep's folder (points/, results.csv, sweep.png).
    scheduler : str, optional
        A Dask scheduler's address (``tcp://host:port``); default a LocalCluster started here.
    workers : int, optional
        The LocalCluster's worker processes (default one per core).
    engine, platform : str, optional
        Override every point's [engine] table.
    timeout : float
        Seconds to reach ``scheduler``.
    """
    if scheduler is not None:
        scheduler = _check_scheduler(scheduler)
        if workers is not None:
            raise SweepError("--workers sizes the local cluster; with --scheduler the cluster's own workers run")
    if not timeout > 0:
        raise SweepError(f"--connect-timeout must be positive, got {timeout}")
    if workers is not None and workers < 1:
        raise SweepError(f"--workers must be at least 1, got {workers}")
    points = expand(grid)
    root = Path(output) / "points"
    _check_folders(points, root)
    todo = [p for p in points if not (root / p.name / RESULT).is_file()]
    if todo:
        _dask()   # before making folders: a missing Dask is one line, not an empty sweep folder
        try:
            root.mkdir(parents=True, exist_ok=True)
        except OSError as e:
            raise SweepError(f"--output {output}: cannot create the sweep folder ({e.strerror or e})") from None
        _run_points(todo, root, len(points), scheduler, workers, engine, platform, progress, timeout)
    else:
        log.info("sweep: all %d points already finished in %s", len(points), output)
    results = [json.loads((root / p.name / RESULT).read_text()) for p in points
               if (root / p.name / RESULT).is_file()]
    table = Path(output) / "results.csv"
    _write_table(table, grid, results)
    plot = _plot(Path(output) / "sweep.png", grid, results)
    return SweepResult(Path(output), len(points), len(results), len(todo),
                       sum(r["status"] != "done" for r in results), table, plot)


def _run_points(todo, root, total, scheduler, workers, engine, platform, progress, timeout):
    from openmm_fibre.io.progress import Progress

    specs = [{"folder": str((root / p.name).resolve()), "text": p.text, "source": p.source,
              "base_dir": str(p.base_dir.resolve()), "index": p.index, "name": p.name,
              "values": [list(kv) for kv in p.values], "engine": engine, "platform": platform} for p in todo]
    bar = Progress(total, start=total - len(todo), enabled=progress, label="points")
    done = total - len(todo)
    with _Cluster(scheduler, workers, timeout) as client:
        distributed = _dask()
        futures = [client.submit(run_point, s, pure=False) for s in specs]
        try:
            for fut in distributed.as_completed(futures):
                result = fut.result()   # a point's error (refused engine/platform, a bug) stops the sweep
                done += 1
                bar.update(done, force=True)
                if result["status"] != "done":
                    log.warning("sweep: point %s %s", result["point"], result.get("message", result["status"]))
        finally:
            client.cancel(futures)
            bar.close()


# -- the table and the plot --------------------------------------------------------------------
def _cell(v):
    return json.dumps(v) if isinstance(v, (list, dict, bool)) else v


def _write_table(path: Path, grid: Grid, results):
    keys = [a.key for a in grid.axes]
    present = {k for r in results for k in r["summary"]}
    columns = [c for c in SUMMARY_COLUMNS if c in present]
    rows = sorted(results, key=lambda r: r["index"])
    with open(path, "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["index", "point", *keys, "status", *columns])
        for r in rows:
            w.writerow([r["index"], r["point"], *(_cell(r["values"][k]) for k in keys), r["status"],
                        *(repr(r["summary"][c]) if c in r["summary"] else "" for c in columns)])


def _plot(path: Path, grid: Grid, results):
    """sweep.png: the plot column against the first axis, one line per combination of the others;
    None (and no file) when no point has the column."""
    column = grid.plot or next((c for c in _PLOT_DEFAULTS if any(c in r["summary"] for r in results)), None)
    if column is None or not any(column in r["summary"] for r in results):
        if results:
            log.warning("sweep: no point has %s; sweep.png not written", column or "a summary to plot")
        return None
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    first, rest = grid.axes[0], grid.axes[1:]
    numeric = all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in first.values)
    xpos = {json.dumps(v): (v if numeric else k) for k, v in enumerate(first.values)}
    fig = Figure(figsize=(6.4, 4.4))
    FigureCanvasAgg(fig)
    ax = fig.add_subplot()
    for combo in itertools.product(*(a.values for a in rest)):
        pts = sorted((xpos[json.dumps(r["values"][first.key])], r["summary"][column]) for r in results
                     if column in r["summary"] and all(r["values"][a.key] == v for a, v in zip(rest, combo)))
        if not pts:
            continue
        # Axes of one value are the same on every line: named in the title instead.
        label = ", ".join(f"{a.key} = {_label(v)}" for a, v in zip(rest, combo) if len(a.values) > 1) or None
        ax.plot(*zip(*pts), "o-", label=label)
    if not numeric:
        ax.set_xticks(range(len(first.values)), [_label(v) for v in first.values])
    ax.set_xlabel(first.key)
    ax.set_ylabel(column)
    fixed = ", ".join(f"{a.key} = {_label(a.values[0])}" for a in rest if len(a.values) == 1)
    ax.set_title(Path(grid.source).name + (f" ({fixed})" if fixed else ""), fontsize=9)
    if any(len(a.values) > 1 for a in rest):
        ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    return path
