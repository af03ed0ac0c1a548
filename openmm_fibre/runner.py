"""Running a scenario into an output folder: frames, observables, checkpoints, resume, plots."""

from __future__ import annotations

import dataclasses
import json
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from openmm_fibre.errors import RunError, SimulationBlowUp
from openmm_fibre import __version__
from openmm_fibre.analysis.observables import FrameObservables
from openmm_fibre.io.output import (ObservablesWriter, TrajectoryWriter, load_checkpoint, save_checkpoint, write_topology)
from openmm_fibre.io.progress import Progress
from openmm_fibre.scenario import Scenario
from openmm_fibre.engines.simulation import FibreSimulation
from openmm_fibre.engines.stability import blow_up_hint
from openmm_fibre.particles.suspension import volume_fraction

__all__ = ["run_scenario", "RunResult", "SimulationBlowUp", "RunError"]

FILES = ("topology.pdb", "trajectory.dcd", "observables.h5", "checkpoint.npz", "scenario.toml")
BOND_STRAIN_LIMIT = 1.0  # |r - d| / d beyond which a bond has been "stretched past sense"
ESCAPE_FACTOR = 20.0  # a subunit this many particle sizes from its centre has escaped


@dataclass
class RunResult:
    output: Path
    frames: int
    strain: float
    wall_seconds: float
    steps_per_second: float
    engine: str
    platform: str
    ended: str | None = None  # why a field run stopped before its strain (a particle left the mesh)


def _check_finite(x, offsets, strain, particles, hint="time step too large?"):
    bad = ~np.all(np.isfinite(x), axis=1)
    if bad.any():
        k = int(np.searchsorted(offsets, np.flatnonzero(bad)[0], side="right") - 1)
        raise SimulationBlowUp(f"run blew up at strain {strain:.6g}: particle {k} ({particles[k].name}) "
                               f"has non-finite positions ({hint})")


def _check_frame(obs, x, offsets, sizes, strain, particles, hint="time step too large, or bonds too soft?"):
    bs = obs["bond_strain_max"]
    if np.any(bs > BOND_STRAIN_LIMIT):
        k = int(np.argmax(bs))
        raise SimulationBlowUp(f"run blew up at strain {strain:.6g}: particle {k} ({particles[k].name}) has a bond "
                               f"stretched by {100 * bs[k]:.0f}% of its rest length ({hint})")
    for k, (a, b) in enumerate(zip(offsets[:-1], offsets[1:])):
        far = np.linalg.norm(x[a:b] - obs["center_of_mass"][k], axis=1).max()
        if far > ESCAPE_FACTOR * sizes[k]:
            raise SimulationBlowUp(f"run blew up at strain {strain:.6g}: a subunit of particle {k} ({particles[k].name}) "
                                   f"escaped to {far:.3g} from its centre (particle size {sizes[k]:.3g})")


def _check_overlap(obs, sim):
    """Stop when subunits of different particles overlap by more than the stated tolerance."""
    inter = sim.interactions
    if inter is not None and obs["min_gap"] < -inter.overlap_tolerance:
        raise SimulationBlowUp(f"run stopped at strain {sim.strain:.6g}: subunits of two particles overlap by "
                               f"{-float(obs['min_gap']):.3g} (more than overlap_tolerance {inter.overlap_tolerance:g}); "
                               "use a smaller dt or a larger contact_gap")


def run_scenario(scenario: Scenario, output, *, engine=None, platform=None, resume=False, overwrite=False,
                 progress=True, plots=True, max_frames=None) -> RunResult:
    """Run a scenario, writing its files into ``output``.

    Parameters
    ----------
    engine, platform : str, optional
        Override the scenario's [engine] table.
    resume : bool
        Continue from the folder's last checkpoint; the scenario text and engine must match.
    overwrite : bool
        Replace a finished or partial run already in the folder.
    max_frames : int, optional
        Stop (as if killed, after a checkpoint-free stretch) once this many new frames are
        written; for tests of resume.
    """
    out = Path(output)
    engine = engine or scenario.engine
    platform = platform or scenario.platform
    paths = {name: out / name for name in FILES}
    if resume:
        if not paths["checkpoint.npz"].is_file():
            raise RunError(f"{out}: no checkpoint to resume from")
        saved = paths["scenario.toml"].read_text() if paths["scenario.toml"].is_file() else None
        if saved != scenario.text:
            raise RunError(f"{out}: the scenario differs from the one this run started with; resume needs the same file")
    else:
        existing = [n for n in FILES if paths[n].exists()]
        if existing and not overwrite:
            raise RunError(f"{out}: already holds a run ({', '.join(existing)}); use --resume to continue it "
                           "or --overwrite to replace it")
        out.mkdir(parents=True, exist_ok=True)

    sim = FibreSimulation(scenario.particles, scenario.flow, scenario.viscosity, scenario.dt, scenario.scheme,
                          engine=engine, platform=platform, precision=scenario.precision,
                          rates=[r for _, r in scenario.schedule], interactions=scenario.interactions,
                          cell=scenario.cell)
    if overwrite and not resume:
        # A stale checkpoint beside a new scenario.toml must never be resumed.
        for name in FILES:
            if paths[name].exists():
                paths[name].unlink()
    layout = sim.layout
    offsets = layout.offsets
    hint = blow_up_hint(scenario.particles, sim.interactions)
    sizes = np.array([max(2.0 * p.radius, np.ptp(p.positions, axis=0).max()) for p in scenario.particles])
    observe = FrameObservables(scenario.particles, layout, scenario.viscosity)
    spf = scenario.steps_per_frame
    change_steps = [(int(round(s / scenario.dt)), r) for s, r in scenario.schedule]
    attrs = {
        "config": scenario.text, "version": __version__, "engine": sim.engine_name, "platform": sim.platform,
        "scheme": scenario.scheme, "dt": scenario.dt, "viscosity": scenario.viscosity,
        "particle_names": json.dumps([p.name for p in scenario.particles]),
        "orbit_aspect_ratio": [p.effective_aspect_ratio for p in scenario.particles],
        "aspect_ratio": [np.nan if p.aspect_ratio is None else p.aspect_ratio for p in scenario.particles],
        "subunit_mass": [p.mass for p in scenario.particles],
        "flow_rate": scenario.flow.rate,
        "flow_schedule": json.dumps(scenario.schedule),
        "complete": False,
    }
    field = getattr(scenario.flow, "kind", "linear") == "field"
    if field:
        attrs["flow_kind"] = "field"
        attrs["flow_field"] = json.dumps(scenario.flow.describe())
        attrs["field_tabulation_error"] = json.dumps(scenario.flow.tabulation_error(n=5000))
    else:
        attrs["flow_kind"] = "linear"
        attrs["flow_unit_gradient"] = scenario.flow.unit_gradient
    if sim.interactions is not None:
        # Standard JSON: no window of influence (inf) is written as null.
        settings = {k: (None if isinstance(v, float) and not np.isfinite(v) else v)
                    for k, v in dataclasses.asdict(sim.interactions).items()}
        attrs["interactions"] = json.dumps(settings, allow_nan=False)
    if scenario.cell is not None:
        attrs["cell_size"] = list(scenario.cell.size)
        attrs["volume_fraction"] = volume_fraction(scenario.particles, scenario.cell.size)

    if resume:
        try:
            data, meta = load_checkpoint(paths["checkpoint.npz"])
        except Exception as e:  # a damaged file: say so on one line
            raise RunError(f"{paths['checkpoint.npz']}: cannot read the checkpoint ({e})") from None
        if meta.get("ended"):
            raise RunError(f"{out}: the run has ended ({meta['ended']}); nothing to resume")
        if meta["engine"] != sim.engine_name or meta["platform"] != sim.platform:
            raise RunError(f"{out}: the run was started on {meta['engine']}/{meta['platform']}; "
                           f"resume it on the same engine and platform, not {sim.engine_name}/{sim.platform}")
        sim.restore(data)
        frame = meta["frame"]
        traj = TrajectoryWriter(paths["trajectory.dcd"], sim.topology, scenario.interval, append_after=frame + 1)
        obsw = ObservablesWriter(paths["observables.h5"], len(scenario.particles), keep_frames=frame + 1)
    else:
        x, v = sim.state()
        write_topology(paths["topology.pdb"], sim.topology, x)
        paths["scenario.toml"].write_text(scenario.text)
        traj = TrajectoryWriter(paths["trajectory.dcd"], sim.topology, scenario.interval)
        obsw = ObservablesWriter(paths["observables.h5"], len(scenario.particles), attrs)
        obs0 = observe(x, v, sim.contacts(x))
        traj.write(x)
        obsw.add(sim.strain, obs0)
        frame = 0

    def checkpoint(ended=None):
        obsw.flush()
        traj.flush()
        meta = {"frame": frame, "engine": sim.engine_name, "platform": sim.platform}
        if ended:
            meta["ended"] = ended
        save_checkpoint(paths["checkpoint.npz"], sim.checkpoint(), meta)

    # Field flows: check the domain often enough that no subunit can cross the grid margin
    # unseen (FieldFlow.safe_steps); a particle leaving the mesh ends the run.
    check_every = scenario.flow.safe_steps(scenario.dt / abs(scenario.flow.rate)) if field else None

    def advance(n):
        """Step n times; for field flows in chunks with a domain check after each. Returns the
        reason the run ended early (or None) and the last state read, (x, v) or None."""
        nonlocal steps_run
        if check_every is None:
            sim.step(n)
            steps_run += n
            return None, None
        done, state = 0, None
        while done < n:
            k = min(check_every, n - done)
            sim.step(k)
            steps_run += k
            done += k
            state = sim.state()
            _check_finite(state[0], offsets, sim.strain, scenario.particles, hint)
            out_mask = scenario.flow.outside_mesh(state[0])
            if np.any(out_mask):
                i = int(np.flatnonzero(out_mask)[0])
                kp = int(np.searchsorted(offsets, i, side="right") - 1)
                xy = state[0][i, :2] / scenario.flow.scale
                return (f"particle {kp} ({scenario.particles[kp].name}) left the flow field's mesh at strain "
                        f"{sim.strain:.6g} (subunit {i} at field coordinates ({xy[0]:.6g}, {xy[1]:.6g}))"), state
        return None, state

    if not resume:
        checkpoint()

    bar = Progress(scenario.strain, start=sim.strain, enabled=progress)
    t0 = time.perf_counter()
    steps_run = 0
    written = 0
    ended = None
    try:
        while frame < scenario.n_frames:
            if max_frames is not None and written >= max_frames:
                return RunResult(out, frame + 1, sim.strain, time.perf_counter() - t0, 0.0, sim.engine_name, sim.platform)
            s0, s1 = frame * spf, (frame + 1) * spf
            cur = s0
            for at, rate in change_steps:
                if s0 <= at < s1:
                    sim.step(at - cur)
                    steps_run += at - cur
                    cur = at
                    sim.set_rate(rate)
            ended, state = advance(s1 - cur)
            frame += 1
            written += 1
            if state is None:  # field runs have just read (and checked) the state
                state = sim.state()
                _check_finite(state[0], offsets, sim.strain, scenario.particles, hint)
            x, v = state
            obs = observe(x, v, sim.contacts(x))
            if not ended:
                _check_frame(obs, x, offsets, sizes, sim.strain, scenario.particles, hint)
                _check_overlap(obs, sim)
            traj.write(x)
            obsw.add(sim.strain, obs)
            if ended:
                obsw.set_attr("ended", ended)
                checkpoint(ended)
                break
            if frame % scenario.frames_per_checkpoint == 0 or frame == scenario.n_frames:
                checkpoint()
            el = time.perf_counter() - t0
            bar.update(sim.strain, steps_run / el if el > 0 else None)
    except BaseException:
        # Keep every frame written before the failure, in both files alike.
        obsw.flush()
        traj.flush()
        raise
    finally:
        bar.close()
        traj.close()
    wall = time.perf_counter() - t0
    stats = sim.engine.lubrication_statistics()
    if stats is not None:
        # The velocity solve's diagnostics (CG: the most iterations one solve took, and how many
        # solves stopped at the iteration limit instead of the tolerance) and, with split steps,
        # the sub-steps since the run began (one a step where no pair crossed the cutoff).
        obsw.set_attr("lubrication_solver", stats["solver"])
        for key, attr in (("iterations_max", "lubrication_cg_iterations_max"),
                          ("unconverged", "lubrication_cg_unconverged"),
                          ("iterations_mean", "lubrication_cg_iterations_mean"),
                          ("substeps", "lubrication_substeps")):
            if key in stats:
                obsw.set_attr(attr, stats[key])
    # This invocation's own cost (a resumed run: the part run now).
    obsw.set_attr("wall_seconds", wall)
    obsw.set_attr("steps_per_second", steps_run / wall if wall > 0 else 0.0)
    obsw.set_attr("complete", True)
    if plots:
        from openmm_fibre.io.plots import plot_run

        plot_run(out)
    return RunResult(out, frame + 1, sim.strain, wall, steps_run / wall if wall > 0 else 0.0, sim.engine_name,
                     sim.platform, ended)
