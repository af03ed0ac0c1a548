"""Scenario files: a TOML description of one run, validated before anything runs.

Every problem is reported as one :class:`ScenarioError` naming the file, the key and the reason
(the CLI prints it on one line and exits with code 2). See ``systems/`` for examples and the
README for the keys.
"""

from __future__ import annotations

import inspect
import math
import tomllib
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from openmm_fibre.errors import ScenarioError
from openmm_fibre.flows.linear import LinearFlow, PlanarExtension, SimpleShear, UniaxialExtension, flow_from_gradient
from openmm_fibre.particles.species import Species

__all__ = ["Scenario", "ScenarioError", "load_scenario", "parse_scenario", "build_particle", "builder_kwargs"]

_MISSING = object()
FLOW_KINDS = ("shear", "planar_extension", "uniaxial_extension", "gradient", "field")
INTEGRATOR_KINDS = ("inertial", "overdamped")
INERTIAL_SCHEMES = ("exponential", "trapezoidal")
OVERDAMPED_SCHEMES = ("euler", "heun")
MAX_COUNT = 1e12  # steps per frame or frames per run: beyond this a number is surely a typo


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
    text: str = ""
    source: str = "<string>"
    interactions: object = None  # openmm_fibre.interactions.pairs.Interactions, or None
    cell: object = None  # openmm_fibre.flows.cell.PeriodicCell, or None (free space)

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


class _Table:
    """A TOML table whose keys are taken one by one, so leftovers can be reported as unknown."""

    def __init__(self, data, where, src):
        if not isinstance(data, dict):
            raise ScenarioError(f"{src}: {where} must be a table")
        self.data, self.where, self.src, self.used = data, where, src, set()

    def err(self, key, msg):
        return ScenarioError(f"{self.src}: {self.where} {key}: {msg}")

    def take(self, key, kind, default=_MISSING, *, lo=None, hi=None, lo_open=False, choices=None):
        self.used.add(key)
        if key not in self.data:
            if default is _MISSING:
                raise self.err(key, "is required")
            return default
        v = self.data[key]
        v = _coerce(v, kind, lambda m: self.err(key, m))
        if choices is not None and v not in choices:
            raise self.err(key, f"must be one of {', '.join(map(repr, choices))}, got {v!r}")
        if lo is not None and (v < lo or (lo_open and v == lo)):
            raise self.err(key, f"must be {'>' if lo_open else '>='} {lo}, got {v!r}")
        if hi is not None and v > hi:
            raise self.err(key, f"must be <= {hi}, got {v!r}")
        return v

    def finish(self):
        extra = sorted(set(self.data) - self.used)
        if extra:
            known = ", ".join(sorted(self.used))
            raise self.err(extra[0], f"unknown key (known keys here: {known})")


def _coerce(v, kind, err):
    if kind is float:
        if isinstance(v, bool) or not isinstance(v, (int, float)):
            raise err(f"must be a number, got {v!r}")
        try:
            fv = float(v)
        except OverflowError:
            raise err(f"is too large, got {v!r}") from None
        if not math.isfinite(fv):
            raise err(f"must be finite, got {v!r}")
        return fv
    if kind is int:
        if isinstance(v, bool) or not isinstance(v, int):
            raise err(f"must be an integer, got {v!r}")
        return v
    if kind is bool:
        if not isinstance(v, bool):
            raise err(f"must be true or false, got {v!r}")
        return v
    if kind is str:
        if not isinstance(v, str):
            raise err(f"must be a string, got {v!r}")
        return v
    if kind is dict:
        if not isinstance(v, dict):
            raise err(f"must be a table, got {v!r}")
        return v
    if kind == "vec3":
        if not isinstance(v, list) or len(v) != 3:
            raise err(f"must be a list of 3 numbers, got {v!r}")
        return [_coerce(c, float, err) for c in v]
    if kind == "mat3":
        if not isinstance(v, list) or len(v) != 3:
            raise err("must be a 3x3 list of lists")
        return [_coerce(row, "vec3", err) for row in v]
    if kind == "list":
        if not isinstance(v, list):
            raise err(f"must be a list, got {v!r}")
        return v
    raise TypeError(kind)


def builder_kwargs(name, raw: dict, err) -> dict:
    """Validate builder keyword arguments against the builder's signature (types and names)."""
    from openmm_fibre.particles.builders import BUILDERS

    fn = BUILDERS[name]
    params = {k: p for k, p in inspect.signature(fn).parameters.items() if p.kind is p.KEYWORD_ONLY}
    out = {}
    for key, value in raw.items():
        if key not in params:
            raise err(key, f"unknown key for species {name!r} (its keys: {', '.join(params)})")
        ann = params[key].annotation
        ann = ann if not isinstance(ann, str) else {"int": int, "float": float, "bool": bool, "str": str}.get(
            ann.split("|")[0].strip(), float)
        if ann not in (int, float, bool, str):
            ann = float
        out[key] = _coerce(value, ann, lambda m, key=key: err(key, m))
    return out


def build_particle(entry: dict, where: str, src: str, base: Path) -> Species:
    """One [[particles]] table -> a placed, oriented Species."""
    from openmm_fibre.particles.builders import BUILDERS
    from openmm_fibre.particles.primitive import read_primitive

    t = _Table(dict(entry), where, src)
    species = t.take("species", str)
    orientation = t.take("orientation", "vec3", None)
    position = t.take("position", "vec3", None)
    if orientation is not None and np.linalg.norm(orientation) == 0:
        raise t.err("orientation", "must be a non-zero vector")
    if species == "file":
        path = t.take("file", str)
        radius = t.take("radius", float, 1.0, lo=0, lo_open=True)
        mass = t.take("mass", float, 1.0, lo=0, lo_open=True)
        E = t.take("E", float, None, lo=0)
        G = t.take("G", float, None, lo=0)
        t.finish()
        p = Path(path) if Path(path).is_absolute() else base / path
        if not p.is_file():
            raise t.err("file", f"no such particle file: {p}")
        try:
            sp = read_primitive(p, radius=radius, mass=mass)
        except ValueError as e:
            raise ScenarioError(f"{src}: {where} file: {e}") from None
        if E is not None or G is not None:
            sp = sp.with_moduli(E=E, G=G)
    else:
        if species not in BUILDERS:
            raise t.err("species", f"unknown species {species!r} (builders: {', '.join(sorted(BUILDERS))}, or 'file')")
        raw = {k: v for k, v in entry.items() if k not in t.used}
        kwargs = builder_kwargs(species, raw, t.err)
        t.used.update(raw)
        try:
            sp = BUILDERS[species](**kwargs)
        except ValueError as e:
            raise ScenarioError(f"{src}: {where}: {e}") from None
    if orientation is not None:
        sp = sp.oriented(orientation)
    if position is not None:
        sp = sp.centred_at(position)
    return sp


def _field_flow(ft: "_Table", base: Path):
    """[flow] kind = "field": a field file (``file``) or a shipped geometry solved now
    (``geometry`` with its options in ``[flow.geometry_options]``), scaled into particle units."""
    import inspect

    from openmm_fibre.flows.field import FieldError
    from openmm_fibre.flows.fieldflow import FieldFlow
    from openmm_fibre.flows.fieldio import read_field

    if ("file" in ft.data) == ("geometry" in ft.data):
        raise ft.err("file", 'give either file = "FIELD.vtu" or geometry = "couette" | "channel" | "diverging" | "y4"')
    scale = ft.take("scale", float, lo=0, lo_open=True)
    velocity_scale = ft.take("velocity_scale", float, None, lo=0, lo_open=True)
    grid_spacing = ft.take("grid_spacing", float, None, lo=0, lo_open=True)
    margin = ft.take("margin", float, None, lo=0)
    if "file" in ft.data:
        path = ft.take("file", str)
        p = Path(path) if Path(path).is_absolute() else base / path
        if not p.is_file():
            raise ft.err("file", f"no such field file: {p}")
        try:
            field = read_field(p)
        except FieldError as e:
            raise ScenarioError(f"{ft.src}: [flow] file: {e}") from None
    else:
        from openmm_fibre.flows.stokes import GEOMETRIES

        name = ft.take("geometry", str, choices=tuple(sorted(GEOMETRIES)))
        fn = GEOMETRIES[name]
        ot = _Table(ft.take("geometry_options", dict, {}), "[flow.geometry_options]", ft.src)
        kwargs = {}
        for key, par in inspect.signature(fn).parameters.items():
            if par.kind is par.KEYWORD_ONLY and key in ot.data:
                kind = type(par.default) if isinstance(par.default, (bool, int, float)) else float
                v = ot.take(key, kind)
                kwargs[key] = float(v) if kind is float else v
        ot.used.update(k for k, par in inspect.signature(fn).parameters.items() if par.kind is par.KEYWORD_ONLY)
        ot.finish()
        try:
            field = fn(**kwargs)
        except ValueError as e:
            raise ScenarioError(f"{ft.src}: [flow.geometry_options]: {e}") from None
    try:
        return FieldFlow(field, scale, velocity_scale, grid_spacing=grid_spacing, margin=margin)
    except (FieldError, ValueError) as e:
        raise ScenarioError(f"{ft.src}: [flow]: {e}") from None


def parse_scenario(text: str, source: str = "<string>", base: Path | None = None) -> Scenario:
    """Parse and validate scenario TOML text."""
    src = source
    base = Path(base) if base is not None else Path(".")
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as e:
        raise ScenarioError(f"{src}: not valid TOML: {e}") from None
    top = _Table(data, "top level", src)

    fluid = _Table(top.take("fluid", dict), "[fluid]", src)
    viscosity = fluid.take("viscosity", float, lo=0, lo_open=True)
    fluid.finish()

    ft = _Table(top.take("flow", dict), "[flow]", src)
    kind = ft.take("kind", str, choices=FLOW_KINDS)
    if kind == "field":
        if "rate" in ft.data:
            raise ft.err("rate", 'is not used with kind = "field": the strain rate follows from the field and '
                         "velocity_scale (see the field's reference rate)")
        rate = None
    else:
        rate = ft.take("rate", float, 1.0)
        if rate == 0:
            raise ft.err("rate", "must be non-zero")
    if kind == "field":
        flow = _field_flow(ft, base)
    elif kind == "gradient":
        tensor = np.array(ft.take("tensor", "mat3"))
        try:
            flow = flow_from_gradient(tensor, rate)
        except ValueError as e:
            raise ft.err("tensor", str(e)) from None
    else:
        flow = {"shear": SimpleShear, "planar_extension": PlanarExtension,
                "uniaxial_extension": UniaxialExtension}[kind](rate)
    schedule_raw = ft.take("schedule", "list", [])
    if kind == "field" and schedule_raw:
        raise ft.err("schedule", 'is not offered with kind = "field"')
    ft.finish()

    it = _Table(top.take("integrator", dict), "[integrator]", src)
    ikind = it.take("kind", str, choices=INTEGRATOR_KINDS)
    if ikind == "inertial":
        scheme = it.take("scheme", str, "exponential", choices=INERTIAL_SCHEMES)
        subunit_mass = it.take("subunit_mass", float, None, lo=0, lo_open=True)
    else:
        scheme = {"euler": "overdamped", "heun": "heun"}[it.take("scheme", str, "euler", choices=OVERDAMPED_SCHEMES)]
        if "subunit_mass" in it.data:
            raise it.err("subunit_mass", "is only used by kind = \"inertial\"")
        subunit_mass = None
    dt = it.take("dt", float, lo=0, lo_open=True)
    strain = it.take("strain", float, lo=0, lo_open=True)
    it.finish()

    ot = _Table(top.take("output", dict, {}), "[output]", src)
    interval = ot.take("interval", float, min(strain, 0.1), lo=0, lo_open=True)
    default_ck = max(1, round(strain / 20 / interval)) * interval if interval > 0 else interval
    checkpoint_interval = ot.take("checkpoint_interval", float, default_ck, lo=0, lo_open=True)
    ot.finish()
    if dt > interval:
        raise ScenarioError(f"{src}: [integrator] dt: must not exceed [output] interval ({interval}), got {dt}")
    if interval > strain:
        raise ScenarioError(f"{src}: [output] interval: must not exceed [integrator] strain ({strain})")
    for name, a, b, what in (("[output] interval", interval, dt, "time steps (dt)"),
                             ("[integrator] strain", strain, interval, "output intervals")):
        ratio = a / b
        if not math.isfinite(ratio) or ratio > MAX_COUNT:
            raise ScenarioError(f"{src}: {name}: {a} / {b} = {ratio:.3g} {what}, more than the {MAX_COUNT:.0e} allowed")
        n = round(ratio)
        if abs(n * b - a) > 1e-9 * a:
            raise ScenarioError(f"{src}: {name}: {a} must be a whole number of {what} ({b})")
    ratio = checkpoint_interval / interval
    if abs(round(ratio) - ratio) > 1e-9 * ratio or round(ratio) < 1:
        raise ScenarioError(f"{src}: [output] checkpoint_interval: {checkpoint_interval} must be a whole number "
                            f"(>= 1) of output intervals ({interval})")

    et = _Table(top.take("engine", dict, {}), "[engine]", src)
    from openmm_fibre.engines.simulation import ENGINES, PLATFORMS

    engine = et.take("name", str, "openmm", choices=ENGINES)
    platform = et.take("platform", str, "auto", choices=PLATFORMS)
    precision = et.take("precision", str, None, choices=("single", "mixed", "double"))
    et.finish()

    schedule = []
    for k, item in enumerate(schedule_raw):
        if (not isinstance(item, list) or len(item) != 2
                or any(isinstance(v, bool) or not isinstance(v, (int, float)) for v in item)):
            raise ft.err("schedule", f"entry {k} must be [strain, rate], got {item!r}")
        s, r = float(item[0]), float(item[1])
        if not (0 < s < strain) or r == 0 or not math.isfinite(r):
            raise ft.err("schedule", f"entry {k}: strain must lie in (0, {strain}) and rate be non-zero, got {item!r}")
        if abs(round(s / dt) * dt - s) > 1e-9 * s:
            raise ft.err("schedule", f"entry {k}: strain {s} must be a whole number of time steps ({dt})")
        schedule.append((s, r))
    if any(b[0] <= a[0] for a, b in zip(schedule, schedule[1:])):
        raise ft.err("schedule", "entries must be in strictly increasing strain")

    cell = _cell(top, src, kind)
    interactions = _interactions(top, src)
    suspension = top.take("suspension", dict, None)
    plist = top.take("particles", "list", [])
    top.finish()
    if not plist and suspension is None:
        raise ScenarioError(f"{src}: [[particles]]: at least one particle (or a [suspension]) is required")
    particles = []
    for k, entry in enumerate(plist):
        where = f"[[particles]] #{k + 1}"
        if not isinstance(entry, dict):
            raise ScenarioError(f"{src}: {where}: must be a table")
        field_position = None
        if "field_position" in entry:
            entry = dict(entry)
            if kind != "field":
                raise ScenarioError(f'{src}: {where} field_position: is only used with [flow] kind = "field"')
            if "position" in entry:
                raise ScenarioError(f"{src}: {where} field_position: give either position or field_position, not both")
            fp = entry.pop("field_position")
            if not isinstance(fp, list) or len(fp) not in (2, 3):
                raise ScenarioError(f"{src}: {where} field_position: must be [x, y] (or [x, y, z]) in field units, got {fp!r}")
            fp = [_coerce(c, float, lambda m: ScenarioError(f"{src}: {where} field_position: {m}")) for c in fp]
            field_position = [fp[0] * flow.scale, fp[1] * flow.scale, fp[2] * flow.scale if len(fp) == 3 else 0.0]
        sp = build_particle(entry, where, src, base)
        if field_position is not None:
            sp = sp.centred_at(field_position)
        if subunit_mass is not None and "mass" not in entry:
            sp = sp.with_mass(subunit_mass)
        if kind == "field":
            out = flow.outside_mesh(sp.positions)
            if np.any(out):
                i = int(np.flatnonzero(out)[0])
                xy = sp.positions[i, :2] / flow.scale
                raise ScenarioError(f"{src}: {where}: starts outside the flow field's mesh ({int(out.sum())} subunit(s); "
                                    f"subunit {i} at field coordinates ({xy[0]:.6g}, {xy[1]:.6g}))")
        particles.append(sp)
    if suspension is not None:
        particles += _suspension(suspension, src, base, cell, subunit_mass)
    if interactions is not None and interactions.wake and scheme in ("exponential", "trapezoidal"):
        raise ScenarioError(f'{src}: [interactions] wake: the Oseen wake needs [integrator] kind = "overdamped" '
                            "(with inertia its lagged iteration diverges)")
    if interactions is not None and interactions.lubrication and scheme == "trapezoidal":
        raise ScenarioError(f'{src}: [integrator] scheme: lubrication needs scheme "exponential" (inertial) or '
                            '"euler"/"heun" (overdamped); the explicit trapezoidal scheme is unstable near contact')
    if interactions is not None and cell is not None:
        from openmm_fibre.flows.cell import CellError

        try:
            cell.check_reach(2 * max(p.radius for p in particles) + interactions.cutoff, "[interactions] lubrication")
        except CellError as e:
            raise ScenarioError(f"{src}: {e}") from None

    return Scenario(viscosity=viscosity, flow=flow, scheme=scheme, dt=dt, strain=strain, interval=interval,
                    checkpoint_interval=checkpoint_interval, particles=particles, schedule=schedule,
                    engine=engine, platform=platform, precision=precision, text=text, source=src,
                    interactions=interactions, cell=cell)


def _cell(top: "_Table", src: str, flow_kind: str):
    """[cell] size = [Lx, Ly, Lz]: a periodic cell, sheared by Lees-Edwards boundaries."""
    raw = top.take("cell", dict, None)
    if raw is None:
        return None
    from openmm_fibre.flows.cell import PeriodicCell

    t = _Table(raw, "[cell]", src)
    size = t.take("size", "vec3")
    t.finish()
    if any(v <= 0 for v in size):
        raise t.err("size", f"must be three positive edges [Lx, Ly, Lz], got {size}")
    if flow_kind != "shear":
        raise t.err("size", f'a periodic cell needs [flow] kind = "shear" (Lees-Edwards boundaries); kind = '
                    f'"{flow_kind}" in a periodic cell is not supported')
    return PeriodicCell(tuple(size))


def _interactions(top: "_Table", src: str):
    """[interactions]: lubrication and Oseen wake settings."""
    raw = top.take("interactions", dict, None)
    if raw is None:
        return None
    from openmm_fibre.interactions.pairs import Interactions

    t = _Table(raw, "[interactions]", src)
    defaults = Interactions()
    lubrication = t.take("lubrication", bool, True)
    cutoff = t.take("lubrication_cutoff", float, defaults.cutoff, lo=0, lo_open=True)
    contact_gap = t.take("contact_gap", float, defaults.contact_gap, lo=0, lo_open=True)
    floor = t.take("contact_floor", float, min(defaults.contact_floor, contact_gap), lo=0, lo_open=True)
    overlap = t.take("overlap_tolerance", float, defaults.overlap_tolerance, lo=0, lo_open=True)
    from openmm_fibre.interactions.pairs import FORMS

    form = t.take("lubrication_form", str, defaults.form, choices=FORMS)
    tolerance = t.take("solver_tolerance", float, defaults.tolerance, lo=0, lo_open=True, hi=1e-3)
    max_iterations = t.take("solver_max_iterations", int, defaults.max_iterations, lo=1)
    from openmm_fibre.interactions.pairs import SOLVERS, WAKE_SIGNS

    solver = t.take("solver_method", str, defaults.solver, choices=SOLVERS)
    resolve = t.take("resolve_cutoff", bool, defaults.resolve_cutoff)

    wake = t.take("wake", bool, False)
    wake_sign = t.take("wake_sign", str, defaults.wake_sign, choices=WAKE_SIGNS)
    wake_layers = t.take("wake_layers", int, defaults.wake_layers, lo=0, hi=10)
    wake_same = t.take("wake_same_particle", bool, defaults.wake_same_particle)
    wake_window = t.take("wake_window", float, defaults.wake_window, lo=0, lo_open=True)
    t.finish()
    if contact_gap >= cutoff:
        raise t.err("contact_gap", f"must be smaller than lubrication_cutoff ({cutoff}), got {contact_gap}")
    if floor > contact_gap:
        raise t.err("contact_floor", f"must not exceed contact_gap ({contact_gap}), got {floor}")
    if resolve and not lubrication:
        raise t.err("resolve_cutoff", "needs lubrication = true")
    return Interactions(lubrication=lubrication, cutoff=cutoff, contact_gap=contact_gap, contact_floor=floor,
                        overlap_tolerance=overlap,
                        form=form, wake=wake, wake_sign=wake_sign, wake_layers=wake_layers,
                        wake_same_particle=wake_same, wake_window=wake_window, tolerance=tolerance, max_iterations=max_iterations,
                        solver=solver, resolve_cutoff=resolve)


def _suspension(raw, src: str, base: Path, cell, subunit_mass):
    """[suspension]: copies of one species at random positions and orientations in the cell."""
    from openmm_fibre.particles.suspension import SuspensionError, random_suspension

    if cell is None:
        raise ScenarioError(f"{src}: [suspension]: needs a periodic [cell] (size = [Lx, Ly, Lz])")
    t = _Table(raw, "[suspension]", src)
    count = t.take("count", int, None, lo=1)
    phi = t.take("volume_fraction", float, None, lo=0, lo_open=True)
    seed = t.take("seed", int, 0, lo=0)
    margin = t.take("margin", float, 0.1, lo=0)
    if (count is None) == (phi is None):
        raise t.err("count", "give either count or volume_fraction")
    for key in ("orientation", "position", "field_position"):
        if key in t.data:
            raise t.err(key, "is random in a suspension (set seed)")
    entry = {k: v for k, v in raw.items() if k not in t.used}
    if "species" not in entry:
        raise t.err("species", "is required")
    sp = build_particle(entry, "[suspension]", src, base)
    if subunit_mass is not None and "mass" not in entry:
        sp = sp.with_mass(subunit_mass)
    try:
        return random_suspension(sp, cell.size, count=count, volume_fraction=phi, seed=seed, margin=margin)
    except SuspensionError as e:
        raise ScenarioError(f"{src}: [suspension]: {e}") from None


def load_scenario(path) -> Scenario:
    """Read and validate a scenario file."""
    p = Path(path)
    if not p.is_file():
        raise ScenarioError(f"{p}: no such scenario file")
    try:
        text = p.read_text()
    except (OSError, UnicodeDecodeError) as e:
        raise ScenarioError(f"{p}: cannot read: {e}") from None
    return parse_scenario(text, str(p), p.parent)
