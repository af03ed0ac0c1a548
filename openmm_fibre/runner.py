"""Running a scenario into an output folder: a short driver over writers on strain triggers.

:func:`run_scenario` prepares the folder, builds the :class:`FibreSimulation`, steps it one
output frame at a time (flow-rate schedule, field-domain checks, blow-up checks) and hands each
:class:`~openmm_fibre.io.writers.Frame` to the writers (:mod:`openmm_fibre.io.writers`): the
observables, the trajectory formats asked for, the progress line, the checkpoint, and the plots
at the end.
"""

from __future__ import annotations

import dataclasses
import json
import logging
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from openmm_fibre.errors import RunError, SimulationBlowUp
from openmm_fibre import __version__
from openmm_fibre.analysis.observables import FrameObservables
from openmm_fibre.io.checkpoint import CheckpointWriter
from openmm_fibre.io.output import load_checkpoint, write_topology
from openmm_fibre.io.progress import ProgressWriter
from openmm_fibre.io.writers import DEFAULT_FORMATS, Frame, Periodic, PlotsWriter, RunFiles, writer_class
from openmm_fibre.scenario import Scenario
from openmm_fibre.engines.openmm.integrators import SCHEME_VARIABLE, SCHEMES
from openmm_fibre.engines.simulation import FibreSimulation
from openmm_fibre.engines.stability import blow_up_hint
from openmm_fibre.particles.suspension import volume_fraction

__all__ = ["run_scenario", "RunResult", "SimulationBlowUp", "RunError"]

log = logging.getLogger(__name__)

FILES = ("topology.pdb", "trajectory.dcd", "observables.h5", "checkpoint.npz", "scenario.toml", "trajectory.gsd",
         "system.xml", "integrator.xml")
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
    integrator: str | None = None  # OpenMM engine: "compiled" or "custom"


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


def _prepare_folder(out, scenario, resume, overwrite):
    """Refuse a folder that cannot take this run, on one line naming it; create it."""
    if out.exists() and not out.is_dir():
        raise RunError(f"{out}: exists and is not a folder; --output needs a folder (new or holding a run)")
    if resume:
        if not (out / "checkpoint.npz").is_file():
            raise RunError(f"{out}: no checkpoint to resume from")
        saved = out / "scenario.toml"
        if not saved.is_file():
            raise RunError(f"{saved}: missing; resume compares the scenario with the copy the run started with, "
                           "so it cannot continue without it")
        if saved.read_text() != scenario.text:
            raise RunError(f"{out}: the scenario differs from the one this run started with; resume needs the same file")
        return
    existing = [n for n in FILES if (out / n).exists()]
    if existing and not overwrite:
        raise RunError(f"{out}: already holds a run ({', '.join(existing)}); use --resume to continue it "
                       "or --overwrite to replace it")
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as e:
        raise RunError(f"{out}: cannot create the output folder ({e.strerror or e})") from None


def _attrs(scenario, sim, formats):
    """The run attributes written into observables.h5 when the run starts."""
    attrs = {
        "config": scenario.text, "version": __version__, "engine": sim.engine_name, "platform": sim.platform,
        "integrator": sim.integrator_kind or "none",
        "scheme": scenario.scheme, "dt": scenario.dt, "viscosity": scenario.viscosity,
        "particle_names": json.dumps([p.name for p in scenario.particles]),
        "orbit_aspect_ratio": [p.effective_aspect_ratio for p in scenario.particles],
        "aspect_ratio": [np.nan if p.aspect_ratio is None else p.aspect_ratio for p in scenario.particles],
        "subunit_mass": [p.mass for p in scenario.particles],
        "flow_rate": scenario.flow.rate,
        "flow_schedule": json.dumps(scenario.schedule),
        "output_formats": json.dumps(list(formats)),
        "complete": False,
    }
    if getattr(scenario.flow, "kind", "linear") == "field":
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
    return attrs


def _write_openmm_xml(out, sim):
    """system.xml and integrator.xml of an OpenMM-engine run (the integrator restorable as its
    class by :func:`openmm_fibre.engines.openmm.integrators.restore_integrator`)."""
    import openmm as mm

    engine = sim.engine
    for name, obj in (("system.xml", engine.context.getSystem()), ("integrator.xml", engine.integrator)):
        try:
            text = mm.XmlSerializer.serialize(obj)
        except Exception as e:  # a force without a serialization proxy: the run needs no XML
            log.warning("%s not written: OpenMM cannot serialize it (%s)", name, e)
            continue
        (out / name).write_text(text)


class _Stepper:
    """Steps the simulation one output frame at a time: rate changes of the schedule at their
    step, and for field flows a domain check often enough that no subunit crosses the grid
    margin unseen (``FieldFlow.safe_steps``); a particle leaving the mesh ends the run."""

    def __init__(self, scenario, sim):
        self.scenario, self.sim = scenario, sim
        self.spf = scenario.steps_per_frame
        self.changes = [(int(round(s / scenario.dt)), r) for s, r in scenario.schedule]
        self.field = getattr(scenario.flow, "kind", "linear") == "field"
        self.check_every = scenario.flow.safe_steps(scenario.dt / abs(scenario.flow.rate)) if self.field else None
        self.steps = 0
        self.t0 = time.perf_counter()
        # The likely cause named when a run blows up (the wake's coupling when the wake is on).
        self.hint = blow_up_hint(scenario.particles, sim.interactions)

    def speed(self):
        el = time.perf_counter() - self.t0
        return self.steps / el if el > 0 else None

    def frame(self, index):
        """Advance from frame ``index - 1`` to ``index``: (x, v, ended) with ``ended`` the reason
        a field run stopped early, or None."""
        sim = self.sim
        s0, s1 = (index - 1) * self.spf, index * self.spf
        cur = s0
        for at, rate in self.changes:
            if s0 <= at < s1:
                self._step(at - cur)
                cur = at
                sim.set_rate(rate)
        ended, state = self._advance(s1 - cur)
        if state is None:   # field runs have just read (and checked) the state
            state = sim.state()
            _check_finite(state[0], sim.layout.offsets, sim.strain, self.scenario.particles, self.hint)
        return state[0], state[1], ended

    def _step(self, n):
        self.sim.step(n)
        self.steps += n

    def _advance(self, n):
        if self.check_every is None:
            self._step(n)
            return None, None
        sim, flow, offsets = self.sim, self.scenario.flow, self.sim.layout.offsets
        done, state = 0, None
        while done < n:
            k = min(self.check_every, n - done)
            self._step(k)
            done += k
            state = sim.state()
            _check_finite(state[0], offsets, sim.strain, self.scenario.particles, self.hint)
            out_mask = flow.outside_mesh(state[0])
            if np.any(out_mask):
                i = int(np.flatnonzero(out_mask)[0])
                kp = int(np.searchsorted(offsets, i, side="right") - 1)
                xy = state[0][i, :2] / flow.scale
                return (f"particle {kp} ({self.scenario.particles[kp].name}) left the flow field's mesh at strain "
                        f"{sim.strain:.6g} (subunit {i} at field coordinates ({xy[0]:.6g}, {xy[1]:.6g}))"), state
        return None, state


def _lubrication_attrs(sim):
    """The velocity solve's diagnostics (CG: the most iterations one solve took, and how many
    solves stopped at the iteration limit instead of the tolerance) and, with split steps, the
    sub-steps since the run began (one a step where no pair crossed the cutoff)."""
    stats = sim.engine.lubrication_statistics()
    if stats is None:
        return {}
    out = {"lubrication_solver": stats["solver"]}
    for key, attr in (("iterations_max", "lubrication_cg_iterations_max"),
                      ("unconverged", "lubrication_cg_unconverged"),
                      ("iterations_mean", "lubrication_cg_iterations_mean"),
                      ("substeps", "lubrication_substeps")):
        if key in stats:
            out[attr] = stats[key]
    return out


def _restore(out, sim, formats):
    """Restore the engine from the folder's checkpoint: (its frame, the run's formats)."""
    data, meta = load_checkpoint(out / "checkpoint.npz")
    if meta.get("ended"):
        raise RunError(f"{out}: the run has ended ({meta['ended']}); nothing to resume")
    if meta["engine"] != sim.engine_name or meta["platform"] != sim.platform:
        raise RunError(f"{out}: the run was started on {meta['engine']}/{meta['platform']}; "
                       f"resume it on the same engine and platform, not {sim.engine_name}/{sim.platform}")
    kind = sim.integrator_kind
    if kind is not None and meta.get("integrator", "custom") != kind:
        raise RunError(f"{out}: the run was started with the {meta.get('integrator', 'custom')} integrator; resume it "
                       f"with the same ([engine] integrator), not {kind}")
    started = tuple(meta.get("formats", ("dcd",)))   # checkpoints before the registry wrote DCD only
    if formats is not None and tuple(formats) != started:
        raise RunError(f"{out}: the run was started with formats {list(started)}; resume it with the same, "
                       f"not {list(formats)}")
    try:
        sim.restore(data)
    except Exception as e:  # OpenMM refuses a checkpoint of another integrator: one line, not a traceback
        raise RunError(f"{out / 'checkpoint.npz'}: written by an integrator with other variables ({e}); it cannot be "
                       "resumed by this integrator: resume with the version and [engine] integrator that started it, "
                       "or start again with --overwrite") from None
    integrator = getattr(sim.engine, "integrator", None)
    if integrator is not None and sim.integrator_kind == "custom":
        # A checkpoint of an integrator with other variables loads without complaint but
        # misplaces them: the scheme global read back must be the one this integrator set.
        want = SCHEMES.index(integrator.scheme) + 1
        if integrator.getGlobalVariableByName(SCHEME_VARIABLE) != want:
            raise RunError(f"{out / 'checkpoint.npz'}: written by an integrator with other variables (an older "
                           "openmm-fibre?); it cannot be resumed by this version: resume with the version that "
                           "started it, or start again with --overwrite")
    return meta["frame"], started


def _writers(scenario, sim, formats, stepper, progress, plots):
    """The run's writers in the order they write (observables first: the H5MD writer adds to
    its file; the checkpoint after every output it flushes; the plots last), and the checkpoint."""
    writers = [writer_class("observables")()] + [writer_class(name)() for name in formats]
    writers.append(ProgressWriter(scenario.strain, start=sim.strain, enabled=progress, speed=stepper.speed))

    def flush_outputs():
        for w in writers:
            w.flush()

    checkpoint = CheckpointWriter(sim, flush_outputs, Periodic(scenario.frames_per_checkpoint),
                                  meta={"formats": list(formats)})
    writers.append(checkpoint)
    if plots:
        writers.append(PlotsWriter(getattr(scenario.flow, "field", None)))
    return writers, checkpoint


def run_scenario(scenario: Scenario, output, *, engine=None, platform=None, resume=False, overwrite=False,
                 progress=True, plots=True, max_frames=None, formats=None, integrator=None) -> RunResult:
    """Run a scenario, writing its files into ``output``.

    Parameters
    ----------
    engine, platform, integrator : str, optional
        Override the scenario's [engine] table (integrator: auto, compiled or custom; on resume,
        auto continues with the integrator the run started with).
    resume : bool
        Continue from the folder's last checkpoint; the scenario text and engine must match.
    overwrite : bool
        Replace a finished or partial run already in the folder.
    max_frames : int, optional
        Stop (as if killed, after a checkpoint-free stretch) once this many new frames are
        written; for tests of resume.
    formats : sequence of str, optional
        Trajectory formats of :data:`openmm_fibre.io.writers.FORMATS` besides observables.h5
        (always written); default the scenario's ``[output] formats``, else
        :data:`~openmm_fibre.io.writers.DEFAULT_FORMATS` (DCD and H5MD positions); on resume the
        formats the run started with.
    """
    out = Path(output)
    if formats is None:
        formats = getattr(scenario, "formats", None)   # [output] formats
    engine = engine or scenario.engine
    platform = platform or scenario.platform
    _prepare_folder(out, scenario, resume, overwrite)
    integrator = integrator or scenario.integrator
    if resume and integrator == "auto" and (out / "checkpoint.npz").exists():
        # the run goes on with the integrator it started with (each writes its own checkpoints);
        # checkpoints from before the compiled integrator are the CustomIntegrator's
        integrator = load_checkpoint(out / "checkpoint.npz")[1].get("integrator", "custom")
    sim = FibreSimulation(scenario.particles, scenario.flow, scenario.viscosity, scenario.dt, scenario.scheme,
                          engine=engine, platform=platform, precision=scenario.precision,
                          rates=[r for _, r in scenario.schedule], interactions=scenario.interactions,
                          cell=scenario.cell, method=scenario.method, integrator=integrator)
    resume_frame = None
    if resume:
        resume_frame, formats = _restore(out, sim, formats)
    else:
        formats = tuple(DEFAULT_FORMATS if formats is None else formats)
        for name in formats:
            writer_class(name)   # an unknown or uninstalled format fails before any file is touched
        if overwrite:
            # A stale checkpoint beside a new scenario.toml must never be resumed.
            for name in FILES:
                if (out / name).exists():
                    (out / name).unlink()

    run = RunFiles(out, sim.topology, sim.layout, scenario.particles, scenario.interval, scenario.cell,
                   attrs=_attrs(scenario, sim, formats))
    stepper = _Stepper(scenario, sim)
    writers, checkpoint = _writers(scenario, sim, formats, stepper, progress, plots)

    def emit(frame):
        for w in writers:
            if w.trigger(frame):
                w.write(frame)

    particles, offsets = scenario.particles, sim.layout.offsets
    sizes = np.array([max(2.0 * p.radius, np.ptp(p.positions, axis=0).max()) for p in particles])
    observe = FrameObservables(particles, sim.layout, scenario.viscosity, flow=scenario.flow, cell=scenario.cell,
                               aspect_ratio=None if scenario.method is None else scenario.method.aspect_ratio)
    box = sim.box_vectors
    frame = resume_frame or 0
    ended = None
    try:
        if resume:
            for w in writers:
                w.start(run, resume_frame)
        else:
            x, v = sim.state()
            write_topology(out / "topology.pdb", sim.topology, x)
            (out / "scenario.toml").write_text(scenario.text)
            if sim.engine_name == "openmm":
                _write_openmm_xml(out, sim)
            for w in writers:
                w.start(run, None)
            emit(Frame(0, sim.strain, x, v, observe(x, v, sim.contacts(x), sim.fluid_forces()), box(),
                       last=scenario.n_frames == 0))
        stepper.t0 = time.perf_counter()   # the cost of stepping, not of setting up files
        written = 0
        while frame < scenario.n_frames:
            if max_frames is not None and written >= max_frames:
                return RunResult(out, frame + 1, sim.strain, time.perf_counter() - stepper.t0, 0.0,
                                 sim.engine_name, sim.platform, integrator=sim.integrator_kind)
            x, v, ended = stepper.frame(frame + 1)
            frame += 1
            written += 1
            obs = observe(x, v, sim.contacts(x), sim.fluid_forces())
            if not ended:
                _check_frame(obs, x, offsets, sizes, sim.strain, particles, stepper.hint)
                _check_overlap(obs, sim)
            emit(Frame(frame, sim.strain, x, v, obs, box(), last=bool(ended) or frame == scenario.n_frames,
                       ended=ended))
            if ended:
                break
    except BaseException:
        # Keep every frame written before the failure, in every file alike (a file lost under
        # the run has already said so: the failure that stops the run is reported, not that).
        for w in writers:
            if w is checkpoint:
                continue
            try:
                w.flush()
            except RunError:
                pass
        raise
    finally:
        for w in writers:
            w.close()
    wall = time.perf_counter() - stepper.t0
    speed = stepper.steps / wall if wall > 0 else 0.0
    # This invocation's own cost (a resumed run: the part run now).
    run.final_attrs.update(_lubrication_attrs(sim), wall_seconds=wall, steps_per_second=speed, complete=True)
    if ended:
        run.final_attrs["ended"] = ended
    for w in writers:
        w.finish(run)
    return RunResult(out, frame + 1, sim.strain, wall, speed, sim.engine_name, sim.platform, ended,
                     integrator=sim.integrator_kind)
