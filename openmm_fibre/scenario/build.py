"""From validated scenario data to the objects of a run.

:func:`build_scenario` takes a :class:`~openmm_fibre.scenario.models.ScenarioModel` (already
checked key by key) and makes the particles, the flow (solving or reading a finite-element
field), the periodic cell, the interactions and a suspension's placement. What can only be
checked once the objects exist (a builder's own ranges, a traceful gradient, a field file's
contents, a particle outside a field's mesh, a cell too small for the lubrication reach, a
suspension that cannot be placed) is refused here, with the same one-line
``FILE: [table] key: reason`` messages.
"""

from __future__ import annotations

import logging
import math
import tomllib
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from openmm_fibre import capabilities
from openmm_fibre.errors import CapabilityError, InputError, ScenarioError
from openmm_fibre.flows.linear import LinearFlow, PlanarExtension, SimpleShear, UniaxialExtension, flow_from_gradient
from openmm_fibre.particles.species import Species
from openmm_fibre.scenario.models import BUILDER_MODELS, ParticleTable, ScenarioModel, first_error, validate_data

__all__ = ["Scenario", "ScenarioError", "load_scenario", "parse_scenario", "build_scenario", "build_particle",
           "builder_kwargs"]

log = logging.getLogger(__name__)


@dataclass
class Scenario:
    """A validated run description (all numbers non-dimensional, time in strain)."""

    viscosity: float
    flow: LinearFlow  # or a FieldFlow (kind = "field")
    scheme: str
    dt: float
    strain: float
    interval: float
    checkpoint_interval: float
    particles: list
    schedule: list = field(default_factory=list)  # [(strain, rate)] rate changes
    engine: str = "openmm"
    platform: str = "auto"
    precision: str | None = None
    integrator: str = "auto"  # [engine] integrator: auto, compiled or custom (OpenMM engine)
    text: str = ""
    source: str = "<string>"
    interactions: object = None  # openmm_fibre.interactions.pairs.Interactions, or None
    cell: object = None  # openmm_fibre.flows.cell.PeriodicCell, or None (free space)
    formats: tuple | None = None  # [output] formats, or None: the runner's default
    method: object = None  # openmm_fibre.chain.engine.ChainMethod ([method] kind = "chain"), or None: subunits

    @property
    def steps_per_frame(self) -> int:
        return int(round(self.interval / self.dt))

    @property
    def n_frames(self) -> int:
        """Frames after the initial one."""
        return int(round(self.strain / self.interval))

    @property
    def frames_per_checkpoint(self) -> int:
        return max(1, int(round(self.checkpoint_interval / self.interval)))


def builder_kwargs(name, raw: dict, err) -> dict:
    """Validate builder keyword arguments against the builder's signature (types and names).

    Parameters
    ----------
    name : str
        A key of :data:`openmm_fibre.particles.builders.BUILDERS`.
    raw : dict
        Keyword arguments as read (TOML values).
    err : callable
        ``err(key, reason)`` -> the exception to raise for a bad key.
    """
    model = BUILDER_MODELS[name]
    own = [k for k in model.model_fields if k not in ParticleTable.model_fields]
    for key in raw:
        if key not in own:
            raise err(key, f"unknown key for species {name!r} (its keys: {', '.join(own)})")
    try:
        m = model.model_validate({"species": name, **raw})
    except Exception as e:  # a pydantic ValidationError: one line, as in the scenario
        from pydantic import ValidationError

        if not isinstance(e, ValidationError):
            raise
        where, reason = first_error(e)
        raise err(where.split()[-1], reason) from None
    return m.species_keys()


def _path(given: str, base: Path) -> Path:
    p = Path(given).expanduser()
    return p if p.is_absolute() else base / p


def build_particle(entry: ParticleTable, where: str, src: str, base: Path) -> Species:
    """One validated ``[[particles]]`` (or ``[suspension]``) table -> a placed, oriented Species."""
    from openmm_fibre.particles.builders import BUILDERS
    from openmm_fibre.particles.primitive import read_primitive

    keys = entry.species_keys()
    if entry.species == "file":
        p = _path(entry.file, base)
        if p.is_dir():
            raise ScenarioError(f"{src}: {where} file: {p} is a directory, not a particle file")
        if not p.is_file():
            raise ScenarioError(f"{src}: {where} file: no such particle file: {p}")
        try:
            sp = read_primitive(p, radius=entry.radius, mass=entry.mass)
        except (InputError, OSError, UnicodeDecodeError) as e:
            raise ScenarioError(f"{src}: {where} file: {e}") from None
        if entry.E is not None or entry.G is not None:
            sp = sp.with_moduli(E=entry.E, G=entry.G)
    else:
        try:
            sp = BUILDERS[entry.species](**keys)
        except InputError as e:  # the builder's own range checks; any other error is a bug and shows as one
            raise ScenarioError(f"{src}: {where}: {e}") from None
    if entry.orientation is not None:
        sp = sp.oriented(entry.orientation)
    if entry.position is not None:
        sp = sp.centred_at(entry.position)
    return sp


def _flow(model: ScenarioModel, src: str, base: Path):
    ft = model.flow
    if ft.kind == "field":
        return _field_flow(ft, src, base)
    if ft.kind == "gradient":
        try:
            return flow_from_gradient(np.array(ft.tensor), ft.rate)
        except InputError as e:
            raise ScenarioError(f"{src}: [flow] tensor: {e}") from None
    return {"shear": SimpleShear, "planar_extension": PlanarExtension, "uniaxial_extension": UniaxialExtension}[
        ft.kind](ft.rate)


def _field_flow(ft, src: str, base: Path):
    """[flow] kind = "field": a field file or a shipped geometry solved now, scaled into particle units."""
    from openmm_fibre.flows.fieldflow import FieldFlow
    from openmm_fibre.flows.fieldio import read_field

    if ft.file is not None:
        p = _path(ft.file, base)
        if p.is_dir():
            raise ScenarioError(f"{src}: [flow] file: {p} is a directory, not a field file")
        if not p.is_file():
            raise ScenarioError(f"{src}: [flow] file: no such field file: {p}")
        try:
            fld = read_field(p)
        except (InputError, OSError) as e:
            raise ScenarioError(f"{src}: [flow] file: {e}") from None
    else:
        from openmm_fibre.flows.stokes import GEOMETRIES

        log.info("solving the %s geometry with options %s", ft.geometry, ft.geometry_options or "(defaults)")
        try:
            fld = GEOMETRIES[ft.geometry](**(ft.geometry_options or {}))
        except InputError as e:
            raise ScenarioError(f"{src}: [flow.geometry_options]: {e}") from None
    try:
        return FieldFlow(fld, ft.scale, ft.velocity_scale, grid_spacing=ft.grid_spacing, margin=ft.margin)
    except InputError as e:
        raise ScenarioError(f"{src}: [flow]: {e}") from None


def _interactions(t):
    from openmm_fibre.interactions.pairs import Interactions

    if t is None:
        return None
    d = Interactions()
    return Interactions(lubrication=t.lubrication, cutoff=t.lubrication_cutoff, contact_gap=t.contact_gap,
                        contact_floor=min(d.contact_floor, t.contact_gap) if t.contact_floor is None else t.contact_floor,
                        overlap_tolerance=t.overlap_tolerance, form=t.lubrication_form, wake=t.wake,
                        wake_sign=t.wake_sign, wake_layers=t.wake_layers, wake_same_particle=t.wake_same_particle,
                        wake_window=math.inf if t.wake_window is None else t.wake_window,
                        tolerance=t.solver_tolerance, max_iterations=t.solver_max_iterations,
                        solver=t.solver_method, resolve_cutoff=t.resolve_cutoff)


def build_scenario(model: ScenarioModel, text: str = "", source: str = "<string>",
                   base: Path | None = None) -> Scenario:
    """Turn validated scenario data into a runnable :class:`Scenario`.

    Parameters
    ----------
    model : ScenarioModel
        The validated tables (:func:`openmm_fibre.scenario.models.validate_data`).
    text : str
        The scenario's TOML text, kept with the run.
    source : str
        The file name used in messages.
    base : Path, optional
        Folder that relative file names (particle files, field files) are read from.
    """
    src = source
    base = Path(base) if base is not None else Path(".")
    for key, value in model.defaults.items():
        log.info("%s: %s = %r (default)", src, key, value)
    it = model.integrator
    scheme = {"euler": "overdamped", "heun": "heun"}.get(it.scheme, it.scheme)
    subunit_mass = getattr(it, "subunit_mass", None)
    flow = _flow(model, src, base)
    cell = None
    if model.cell is not None:
        from openmm_fibre.flows.cell import PeriodicCell

        cell = PeriodicCell(tuple(model.cell.size))
    interactions = _interactions(model.interactions)
    field_flow = model.flow.kind == "field"

    particles = []
    for k, entry in enumerate(model.particles):
        where = f"[[particles]] #{k + 1}"
        sp = build_particle(entry, where, src, base)
        if entry.field_position is not None:
            fp = entry.field_position
            sp = sp.centred_at([fp[0] * flow.scale, fp[1] * flow.scale, fp[2] * flow.scale if len(fp) == 3 else 0.0])
        if subunit_mass is not None and "mass" not in entry.model_fields_set:
            sp = sp.with_mass(subunit_mass)
        if field_flow:
            out = flow.outside_mesh(sp.positions)
            if np.any(out):
                i = int(np.flatnonzero(out)[0])
                xy = sp.positions[i, :2] / flow.scale
                raise ScenarioError(f"{src}: {where}: starts outside the flow field's mesh ({int(out.sum())} subunit(s); "
                                    f"subunit {i} at field coordinates ({xy[0]:.6g}, {xy[1]:.6g}))")
        particles.append(sp)
    if model.suspension is not None:
        particles += _suspension(model.suspension, src, base, cell, subunit_mass)

    method = _method(model.method, particles, src)
    # What may run with what: the one capability table (the run checks again with the engine and
    # platform the command line chooses).
    try:
        capabilities.check_openmm_choice(
            capabilities.combination_of(engine=model.engine.name, scheme=scheme, flow=flow, interactions=interactions,
                                        cell=cell, platform=model.engine.platform, method=model.method.kind),
            model.engine.integrator)
    except CapabilityError as e:
        raise ScenarioError(f"{src}: {e}") from None
    if interactions is not None and cell is not None:
        from openmm_fibre.flows.cell import CellError

        try:
            cell.check_reach(2 * max(p.radius for p in particles) + interactions.cutoff, "[interactions] lubrication")
        except CellError as e:
            raise ScenarioError(f"{src}: {e}") from None
    if model.method.kind == "chain" and cell is not None and capabilities.flow_kind(flow) == "linear":
        # the cell deforms with the extension (A21): a diagonal gradient, wide enough for the whole run
        from openmm_fibre.chain.engine import ChainLattice

        try:
            lattice = ChainLattice(cell, flow, interactions, max(p.radius for p in particles))
        except InputError as e:
            raise ScenarioError(f"{src}: [flow] {e}") from None
        limit = lattice.limit(getattr(flow, "rate", 1.0) or 1.0)
        if it.strain > limit:
            raise ScenarioError(f"{src}: [integrator] strain = {it.strain:g}: the cell deforming with the extension "
                                f"becomes too thin for the lubrication reach {lattice.reach:.4g} at strain {limit:.4g} "
                                "(A21); ask for less strain or a larger cell")

    ft = model.flow
    return Scenario(viscosity=model.fluid.viscosity, flow=flow, scheme=scheme, dt=it.dt, strain=it.strain,
                    interval=model.output.interval, checkpoint_interval=model.output.checkpoint_interval,
                    particles=particles, schedule=list(getattr(ft, "schedule", [])), engine=model.engine.name,
                    platform=model.engine.platform, precision=model.engine.precision,
                    integrator=model.engine.integrator, text=text, source=src,
                    interactions=interactions, cell=cell,
                    formats=None if model.output.formats is None else tuple(model.output.formats), method=method)


def _method(t, particles, src: str):
    """[method]: None for the subunit method, else the chain method's settings (the fibres are
    laid on the particles' bead chains when the run starts; a chain they cannot be laid on is
    refused here)."""
    if t.kind == "subunit":
        return None
    from openmm_fibre.chain.engine import ChainMethod
    from openmm_fibre.chain.geometry import fibres_from_species
    from openmm_fibre.errors import ParameterError

    keys = {k: getattr(t, k) for k in type(t).model_fields if k != "kind"}
    try:
        method = ChainMethod(**keys)
        fibres_from_species(particles, method.aspect_ratio, method.E, method.G)
    except ParameterError as e:
        raise ScenarioError(f"{src}: [method]: {e}") from None
    return method


def _suspension(t, src: str, base: Path, cell, subunit_mass):
    """[suspension]: copies of one species at random positions and orientations in the cell."""
    from openmm_fibre.particles.suspension import SuspensionError, random_suspension

    sp = build_particle(t, "[suspension]", src, base)
    if subunit_mass is not None and "mass" not in t.model_fields_set:
        sp = sp.with_mass(subunit_mass)
    try:
        ps = random_suspension(sp, cell.size, count=t.count, volume_fraction=t.volume_fraction, seed=t.seed,
                               margin=t.margin, max_attempts=t.max_attempts, placement=t.placement)
    except SuspensionError as e:
        raise ScenarioError(f"{src}: [suspension]: {e}") from None
    log.info("%s: [suspension] placed %d copies of %s (seed %d)", src, len(ps), sp.name, t.seed)
    return ps


def parse_scenario(text: str, source: str = "<string>", base: Path | None = None) -> Scenario:
    """Parse, validate and build scenario TOML text.

    Raises
    ------
    ScenarioError
        The first problem found, as one line ``SOURCE: [table] key: reason``.
    """
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as e:
        raise ScenarioError(f"{source}: not valid TOML: {e}") from None
    return build_scenario(validate_data(data, source), text, source, base)


def read_scenario_text(path) -> str:
    """The text of a scenario file; a missing file, a folder or an unreadable file is one ScenarioError."""
    p = Path(path)
    if p.is_dir():
        raise ScenarioError(f"{p}: is a directory, not a scenario file (give the .toml file)")
    if not p.is_file():
        raise ScenarioError(f"{p}: no such scenario file")
    try:
        return p.read_text()
    except (OSError, UnicodeDecodeError) as e:
        raise ScenarioError(f"{p}: cannot read: {e}") from None


def load_scenario(path) -> Scenario:
    """Read, validate and build a scenario file (relative file names are read beside it)."""
    p = Path(path)
    return parse_scenario(read_scenario_text(p), str(p), p.parent)
