"""The scenario format as typed data: one pydantic model per TOML table.

Pure data and validation: nothing here builds a particle, solves a field or touches a file
(that is :mod:`openmm_fibre.scenario.build`). Every model forbids unknown keys, so
:func:`scenario_schema` is an exact description of the format for editors, and
:func:`validate_data` checks a parsed TOML document against it, reporting the first problem as
one :class:`~openmm_fibre.errors.ScenarioError` line ``FILE: [table] key: reason``.

Keys of ``[[particles]]`` and ``[suspension]`` depend on ``species``: each builder of
:data:`openmm_fibre.particles.builders.BUILDERS` gets its own model, made from the builder's
keyword-only signature (types from the annotations, descriptions from the numpydoc
``Parameters`` section), and the tables are tagged unions on ``species``. ``[flow]`` and
``[integrator]`` are tagged unions on ``kind`` in the same way; the options of a shipped
geometry (``[flow.geometry_options]``) come from that geometry function's signature.

Numbers follow TOML: an integer is accepted where a real is asked for, a boolean is never a
number, and ``inf`` / ``nan`` are refused everywhere.
"""

from __future__ import annotations

import difflib
import inspect
import math
import re
from typing import Annotated, Any, ClassVar, Literal, Union

from pydantic import (BaseModel, BeforeValidator, ConfigDict, Field, PrivateAttr, Strict, ValidationError,
                      WithJsonSchema, create_model, model_validator)
from pydantic_core import PydanticCustomError

from openmm_fibre.engines.simulation import ENGINES, PLATFORMS
from openmm_fibre.errors import ScenarioError
from openmm_fibre.flows.stokes import GEOMETRIES
from openmm_fibre.interactions.pairs import FORMS, SOLVERS, WAKE_SIGNS, Interactions
from openmm_fibre.particles.builders import BUILDERS
from openmm_fibre.particles.suspension import DEFAULT_MAX_ATTEMPTS

__all__ = ["ScenarioModel", "validate_data", "scenario_schema", "param_docs", "BUILDER_MODELS",
           "GEOMETRY_MODELS", "first_error", "FLOW_KINDS", "INTEGRATOR_KINDS", "MAX_COUNT", "SCHEMA_ID"]

FLOW_KINDS = ("shear", "planar_extension", "uniaxial_extension", "gradient", "field")
INTEGRATOR_KINDS = ("inertial", "overdamped")
MAX_COUNT = 1e12  # steps per frame or frames per run: beyond this a number is surely a typo
SCHEMA_ID = "https://openmm-fibre.invalid/scenario.schema.json"  # a name, not a place: the schema ships with the CLI
_D = Interactions()  # the interaction defaults, defined once in interactions.pairs


def param_docs(fn) -> dict[str, str]:
    """Descriptions of ``fn``'s parameters, from its numpydoc ``Parameters`` section."""
    doc = inspect.getdoc(fn) or ""
    m = re.search(r"^Parameters\n-+\n(.*?)(?=\n[^\n]+\n-{3,}\n|\Z)", doc, re.S | re.M)
    out, names = {}, []
    for line in (m.group(1) if m else "").splitlines():
        if line and not line[0].isspace():
            names = [n.strip() for n in line.split(":")[0].split(",")]
            for n in names:
                out[n] = ""
        elif line.strip() and names:
            for n in names:
                out[n] = (out[n] + " " + line.strip()).strip()
    return out


# -- errors ------------------------------------------------------------------------------------
def _refuse(reason: str, key=(), where: str | None = None, unknown: bool = False) -> PydanticCustomError:
    """An error raised inside a validator: ``key`` (a name or a tuple) is relative to the model
    being validated, ``where`` (a whole ``[table] key`` text) replaces the location."""
    key = (key,) if isinstance(key, str) else tuple(key)
    return PydanticCustomError("scenario", "{reason}", {"reason": reason, "key": key, "where": where,
                                                         "unknown": unknown})


def _g(x) -> str:
    return f"{x:g}" if isinstance(x, float) else str(x)


def _strip_tag(loc: tuple) -> tuple:
    """``loc`` without the union member's tag (species or kind) that pydantic puts in the path."""
    loc = tuple(loc)
    if len(loc) >= 2 and loc[0] in ("suspension", "flow", "integrator"):
        return loc[:1] + loc[2:]
    if len(loc) >= 3 and loc[0] == "particles" and isinstance(loc[1], int):
        return loc[:2] + loc[3:]
    return loc


def _locate(loc: tuple, extra=()) -> str:
    """``[table] key`` text for a pydantic location (tag already stripped) and a key path below it."""
    parts = list(loc) + list(extra)
    if len(parts) <= 1:
        return " ".join(["top level", *map(str, parts)])
    head = parts.pop(0)
    if head == "particles" and isinstance(parts[0], int):
        where = f"[[particles]] #{parts.pop(0) + 1}"
    elif head in ("fluid", "output", "engine", "cell", "interactions", "suspension", "flow", "integrator", "method"):
        where = f"[{head}]"
    else:
        return f"top level {head}." + ".".join(map(str, parts))
    if head == "flow" and parts[:1] == ["geometry_options"] and len(parts) > 1:
        where = "[flow.geometry_options]"
        parts.pop(0)
    return f"{where} {'.'.join(map(str, parts))}" if parts else where


def _reason(e: dict) -> str:
    t, ctx, v = e["type"], e.get("ctx") or {}, e.get("input")
    if t == "scenario":
        return ctx["reason"]
    if t == "missing":
        return "is required"
    if t == "float_type":
        return f"must be a number, got {v!r}"
    if t in ("int_type", "int_from_float"):
        return f"must be an integer, got {v!r}"
    if t == "bool_type":
        return f"must be true or false, got {v!r}"
    if t == "string_type":
        return f"must be a string, got {v!r}"
    if t == "finite_number":
        return f"must be finite, got {v!r}"
    if t in ("greater_than", "greater_than_equal", "less_than", "less_than_equal"):
        op, bound = {"greater_than": (">", "gt"), "greater_than_equal": (">=", "ge"), "less_than": ("<", "lt"),
                     "less_than_equal": ("<=", "le")}[t]
        return f"must be {op} {_g(ctx[bound])}, got {v!r}"
    if t == "literal_error":
        return f"must be one of {ctx['expected'].replace(' or ', ', ')}, got {v!r}"
    if t == "union_tag_invalid":
        if ctx["discriminator"] == "'species'":
            return f"unknown species {ctx['tag']!r} (builders: {', '.join(sorted(BUILDERS))}, or 'file')"
        return f"must be one of {ctx['expected_tags']}, got {ctx['tag']!r}"
    if t == "union_tag_not_found":
        return "is required"
    if t in ("model_type", "model_attributes_type", "dict_type"):
        return f"must be a table, got {v!r}"
    if t == "list_type":
        return f"must be a list, got {v!r}"
    msg = e["msg"]
    return msg[:1].lower() + msg[1:]


def first_error(exc: ValidationError) -> tuple[str, str]:
    """The one problem to report from a pydantic ``ValidationError``: (``[table] key``, reason).

    An unknown key is reported before anything else, since a misspelt key usually also makes a
    required one look missing (``viscosty`` leaves ``viscosity`` unset): naming the misspelling
    is the useful message.
    """
    errors = exc.errors()
    errors.sort(key=lambda e: 0 if (e.get("ctx") or {}).get("unknown") else 1)
    e = errors[0]
    ctx = e.get("ctx") or {}
    if e["type"] == "scenario" and ctx.get("where"):
        return ctx["where"], ctx["reason"]
    if e["type"] in ("union_tag_invalid", "union_tag_not_found"):
        return _locate(e["loc"], (ctx["discriminator"].strip("'"),)), _reason(e)
    return _locate(_strip_tag(e["loc"]), ctx.get("key", ()) if e["type"] == "scenario" else ()), _reason(e)


# -- value types -------------------------------------------------------------------------------
def _number(v):
    if isinstance(v, bool) or not isinstance(v, (int, float)):
        raise _refuse(f"must be a number, got {v!r}")
    try:
        f = float(v)
    except OverflowError:
        raise _refuse(f"is too large, got {v!r}") from None
    if not math.isfinite(f):
        raise _refuse(f"must be finite, got {v!r}")
    return f


def _vec3(v):
    if not isinstance(v, list) or len(v) != 3:
        raise _refuse(f"must be a list of 3 numbers, got {v!r}")
    return [_number(c) for c in v]


def _mat3(v):
    if not isinstance(v, list) or len(v) != 3:
        raise _refuse("must be a 3x3 list of lists")
    return [_vec3(row) for row in v]


def _field_position(v):
    if not isinstance(v, list) or len(v) not in (2, 3):
        raise _refuse(f"must be [x, y] (or [x, y, z]) in field units, got {v!r}")
    return [_number(c) for c in v]


def _schedule(v):
    if not isinstance(v, list):
        raise _refuse(f"must be a list, got {v!r}")
    for k, item in enumerate(v):
        if (not isinstance(item, list) or len(item) != 2
                or any(isinstance(c, bool) or not isinstance(c, (int, float)) for c in item)):
            raise _refuse(f"entry {k} must be [strain, rate], got {item!r}")
    return [(float(s), float(r)) for s, r in v]


_NUM = {"type": "number"}
Real = Annotated[float, Strict(), Field(allow_inf_nan=False)]
Positive = Annotated[float, Strict(), Field(gt=0, allow_inf_nan=False)]
NonNegative = Annotated[float, Strict(), Field(ge=0, allow_inf_nan=False)]
Integer = Annotated[int, Strict()]
Boolean = Annotated[bool, Strict()]
Text = Annotated[str, Strict()]
Vec3 = Annotated[list[float], BeforeValidator(_vec3),
                 WithJsonSchema({"type": "array", "items": _NUM, "minItems": 3, "maxItems": 3})]
Mat3 = Annotated[list[list[float]], BeforeValidator(_mat3),
                 WithJsonSchema({"type": "array", "minItems": 3, "maxItems": 3,
                                 "items": {"type": "array", "items": _NUM, "minItems": 3, "maxItems": 3}})]
FieldPosition = Annotated[list[float], BeforeValidator(_field_position),
                          WithJsonSchema({"type": "array", "items": _NUM, "minItems": 2, "maxItems": 3})]
Schedule = Annotated[list[tuple[float, float]], BeforeValidator(_schedule),
                     WithJsonSchema({"type": "array", "items": {"type": "array", "items": _NUM,
                                                                "minItems": 2, "maxItems": 2}})]


# -- tables ------------------------------------------------------------------------------------
def _did_you_mean(key: str, known) -> str:
    """"did you mean 'x'? " for the valid key closest to a misspelt one, or ""."""
    close = difflib.get_close_matches(key, list(known), n=1, cutoff=0.6)
    return f"did you mean {close[0]!r}? " if close else ""


class Table(BaseModel):
    """A TOML table: unknown keys are refused by name, with the closest valid key suggested.

    ``refused`` maps keys that are real elsewhere but wrong here to the reason (a clearer line
    than "unknown key").
    """

    model_config = ConfigDict(extra="forbid")
    refused: ClassVar[dict[str, str]] = {}

    @classmethod
    def known_keys(cls) -> list[str]:
        return list(cls.model_fields)

    @classmethod
    def unknown_key(cls, key: str) -> str:
        known = cls.known_keys()
        return f"unknown key ({_did_you_mean(key, known)}known keys here: {', '.join(sorted(known))})"

    @model_validator(mode="before")
    @classmethod
    def _check_keys(cls, data: Any) -> Any:
        if isinstance(data, dict):
            for key in data:
                if key in cls.refused:
                    raise _refuse(cls.refused[key], key)
                if key not in cls.model_fields:
                    raise _refuse(cls.unknown_key(key), key, unknown=True)
        return data


class FluidTable(Table):
    """``[fluid]``."""

    viscosity: Positive = Field(description="Fluid viscosity eta (> 0); moduli are read as E / (rate * eta).")


def _nonzero_rate(rate, key="rate"):
    if rate == 0:
        raise _refuse("must be non-zero", key)


class LinearFlowTable(Table):
    """``[flow]`` of a homogeneous linear flow of a named kind."""

    kind: Literal["shear", "planar_extension", "uniaxial_extension"] = Field(
        description="Flow type: simple shear v = (rate y, 0, 0), planar or uniaxial extension.")
    rate: Real = Field(1.0, description="Strain rate (non-zero); time is counted in strain.")
    schedule: Schedule = Field([], description="Rate changes [[strain, rate], ...] in increasing strain.")

    @model_validator(mode="after")
    def _rate(self):
        _nonzero_rate(self.rate)
        return self


class GradientFlowTable(LinearFlowTable):
    """``[flow]`` kind = "gradient": any traceless velocity gradient tensor."""

    kind: Literal["gradient"] = Field(description="A linear flow v = rate * tensor . x.")
    tensor: Mat3 = Field(description="Velocity gradient L[i][j] = d v_i / d x_j (3x3, traceless).")


def keyword_parameters(fn):
    """[(name, type, default)] of ``fn``'s keyword-only parameters: the annotated scalar type
    (int, float, bool or str; the first member of a union such as ``float | None``), None where
    the annotation is none of these; default None where there is none."""
    names = {"int": int, "float": float, "bool": bool, "str": str}
    out = []
    for key, p in inspect.signature(fn).parameters.items():
        if p.kind is not p.KEYWORD_ONLY:
            continue
        ann = p.annotation
        if isinstance(ann, str):
            ann = names.get(ann.split("|")[0].strip())
        out.append((key, ann if ann in (int, float, bool, str) else None,
                    None if p.default is inspect.Parameter.empty else p.default))
    return out


def _options_model(name, fn, base, **more):
    """A model of ``fn``'s keyword-only parameters (each optional: absent keeps fn's default),
    plus the fields ``more``. Annotations give the types (a union such as ``float | None``, or
    none at all, reads as a real number)."""
    types = {int: Integer, float: Real, bool: Boolean, str: Text}
    docs = param_docs(fn)
    fields = dict(more)
    for key, ann, default in keyword_parameters(fn):
        extra = None if default is None else {"default": default}
        fields[key] = (types.get(ann, Real), Field(None, description=docs.get(key) or None, json_schema_extra=extra))
    return create_model(name, __base__=base, __doc__=(inspect.getdoc(fn) or "").split("\n")[0], **fields)


class GeometryOptions(Table):
    """Options of one shipped geometry: the keyword arguments of its function."""

    geometry: ClassVar[str] = ""


GEOMETRY_MODELS: dict[str, type[GeometryOptions]] = {}
for _name, _fn in GEOMETRIES.items():
    GEOMETRY_MODELS[_name] = _options_model(f"{_name}_options", _fn, GeometryOptions)
    GEOMETRY_MODELS[_name].geometry = _name

_GEOMETRY_OPTIONS_SCHEMA = {
    "type": "object", "description": "Keyword arguments of the geometry's solver (see `openmm-fibre flow --help`).",
    "anyOf": [{k: v for k, v in m.model_json_schema().items() if k != "title"} for m in GEOMETRY_MODELS.values()]}


class FieldFlowTable(Table):
    """``[flow]`` kind = "field": a 2D finite-element field, read from a file or solved now."""

    refused: ClassVar[dict[str, str]] = {
        "rate": 'is not used with kind = "field": the strain rate follows from the field and velocity_scale '
                "(see the field's reference rate)",
        "schedule": 'is not offered with kind = "field"',
    }
    kind: Literal["field"] = Field(description="A 2D flow field, extruded along z.")
    file: Text = Field(None, description="Field file (.vtu, from `openmm-fibre flow solve`), relative to the scenario.")
    geometry: Literal[tuple(sorted(GEOMETRIES))] = Field(None, description="A shipped geometry, solved at start-up.")
    geometry_options: Annotated[dict[str, Any], WithJsonSchema(_GEOMETRY_OPTIONS_SCHEMA)] = Field(
        None, description="Options of the geometry.")
    scale: Positive = Field(description="The field's length unit in subunit radii.")
    velocity_scale: Positive = Field(None, description="Velocity multiplier (default: scale, keeping strain rates).")
    grid_spacing: Positive = Field(None, description="Spline grid spacing in field units (default from the mesh).")
    margin: NonNegative = Field(None, description="Grid margin around the mesh in field units (default 10%).")

    @model_validator(mode="after")
    def _source(self):
        if (self.file is None) == (self.geometry is None):
            raise _refuse('give either file = "FIELD.vtu" or geometry = "couette" | "channel" | "diverging" | "y4"',
                          "file")
        if self.geometry is None:
            if self.geometry_options is not None:
                raise _refuse("is only used with geometry = ...", "geometry_options")
            return self
        try:
            opts = GEOMETRY_MODELS[self.geometry].model_validate(self.geometry_options or {})
        except ValidationError as e:
            where, reason = first_error(e)
            key = where.removeprefix("top level").strip()
            raise _refuse(reason, ("geometry_options", *([key] if key else [])),
                          unknown=any((x.get("ctx") or {}).get("unknown") for x in e.errors())) from None
        self.geometry_options = opts.model_dump(exclude_unset=True)
        return self


class InertialTable(Table):
    """``[integrator]`` kind = "inertial": subunits with mass."""

    kind: Literal["inertial"] = Field(description="Newtonian subunits with mass (thesis eq. 2.12).")
    scheme: Literal["exponential", "trapezoidal"] = Field("exponential", description="Time-stepping scheme.")
    subunit_mass: Positive = Field(None, description="Mass of every subunit (default: the species' own).")
    dt: Positive = Field(description="Time step, in strain.")
    strain: Positive = Field(description="Total strain to run.")


class OverdampedTable(Table):
    """``[integrator]`` kind = "overdamped": massless subunits, velocity = flow + force / drag."""

    refused: ClassVar[dict[str, str]] = {"subunit_mass": 'is only used by kind = "inertial"'}
    kind: Literal["overdamped"] = Field(description="Massless subunits (the zero-Reynolds-number limit).")
    scheme: Literal["euler", "heun"] = Field("euler", description="Time-stepping scheme.")
    dt: Positive = Field(description="Time step, in strain.")
    strain: Positive = Field(description="Total strain to run.")


# The formats of openmm_fibre.io.writers.FORMATS a scenario may ask for (observables.h5 is always written).
TRAJECTORY_FORMATS = ("dcd", "h5md", "gsd")


class OutputTable(Table):
    """``[output]``."""

    interval: Positive = Field(None, description="Strain between frames (default: min(strain, 0.1)).")
    checkpoint_interval: Positive = Field(None, description="Strain between checkpoints (default: about strain/20).")
    formats: list[Literal[TRAJECTORY_FORMATS]] = Field(
        None, description="Trajectory files besides observables.h5 (always written): dcd (trajectory.dcd), "
                          "h5md (positions in observables.h5), gsd (trajectory.gsd; needs the gsd package). "
                          "Default: dcd and h5md.")


class EngineTable(Table):
    """``[engine]``."""

    name: Literal[ENGINES] = Field("openmm", description="openmm (the plugin) or reference (NumPy).")
    platform: Literal[PLATFORMS] = Field("auto", description="OpenMM platform; auto picks the fastest for the forces.")
    precision: Literal["single", "mixed", "double"] = Field(None, description="Platform precision.")
    integrator: Literal["auto", "compiled", "custom"] = Field(
        "auto", description="OpenMM engine: compiled (the plugin's FibreStokesIntegrator, every platform), custom "
                            "(CustomIntegrators), or auto: compiled wherever it runs the combination.")


class CellTable(Table):
    """``[cell]``: a periodic cell with Lees-Edwards boundaries (shear only)."""

    size: Vec3 = Field(description="Cell edges [Lx, Ly, Lz] in radii.")

    @model_validator(mode="after")
    def _positive(self):
        if any(v <= 0 for v in self.size):
            raise _refuse(f"must be three positive edges [Lx, Ly, Lz], got {self.size}", "size")
        return self


class InteractionsTable(Table):
    """``[interactions]``: lubrication between subunits of different particles, and the Oseen wake."""

    lubrication: Boolean = Field(True, description="Lubrication squeeze force between near subunits.")
    lubrication_cutoff: Positive = Field(_D.cutoff, description="Gap below which lubrication acts, in radii.")
    contact_gap: Positive = Field(_D.contact_gap, description="Gap counted as a contact.")
    contact_floor: Positive = Field(None, description="Smallest gap used in the force law "
                                    f"(default min({_D.contact_floor:g}, contact_gap)).")
    overlap_tolerance: Positive = Field(_D.overlap_tolerance, description="Overlap allowed before a run stops.")
    lubrication_form: Literal[FORMS] = Field(_D.form, description="Force law.")
    solver_tolerance: Annotated[float, Strict(), Field(gt=0, le=1e-3, allow_inf_nan=False)] = Field(
        _D.tolerance, description="Relative tolerance of the implicit lubrication solve.")
    solver_max_iterations: Annotated[int, Strict(), Field(ge=1)] = Field(_D.max_iterations)
    solver_method: Literal[SOLVERS] = Field(_D.solver)
    resolve_cutoff: Boolean = Field(_D.resolve_cutoff, description="Split steps at lubrication-cutoff crossings.")
    wake: Boolean = Field(False, description="Oseen wake of the other subunits' forces (overdamped only).")
    wake_sign: Literal[WAKE_SIGNS] = Field(_D.wake_sign)
    wake_layers: Annotated[int, Strict(), Field(ge=0, le=10)] = Field(_D.wake_layers,
                                                                     description="Periodic image layers.")
    wake_same_particle: Boolean = Field(_D.wake_same_particle)
    wake_window: Positive = Field(None, description="Window of influence in radii (default: unbounded).")

    @model_validator(mode="after")
    def _consistent(self):
        if self.contact_gap >= self.lubrication_cutoff:
            raise _refuse(f"must be smaller than lubrication_cutoff ({self.lubrication_cutoff}), "
                          f"got {self.contact_gap}", "contact_gap")
        if self.contact_floor is not None and self.contact_floor > self.contact_gap:
            raise _refuse(f"must not exceed contact_gap ({self.contact_gap}), got {self.contact_floor}",
                          "contact_floor")
        if self.resolve_cutoff and not self.lubrication:
            raise _refuse("needs lubrication = true", "resolve_cutoff")
        return self


# -- particles ---------------------------------------------------------------------------------
class ParticleTable(Table):
    """One ``[[particles]]`` table: a species, placed and oriented."""

    builder: ClassVar[str] = ""
    species: str
    orientation: Vec3 = Field(None, description="Direction of the particle's long axis.")
    position: Vec3 = Field(None, description="Centroid position in radii.")
    field_position: FieldPosition = Field(None, description='Centroid in field units (kind = "field" only).')

    @classmethod
    def known_keys(cls) -> list[str]:
        placing = [k for k in ParticleTable.model_fields if k != "species"]
        return [k for k in cls.model_fields if k not in ParticleTable.model_fields] + placing

    @classmethod
    def unknown_key(cls, key: str) -> str:
        known = cls.known_keys()
        return f"unknown key for species {cls.builder!r} ({_did_you_mean(key, known)}its keys: {', '.join(known)})"

    @model_validator(mode="after")
    def _orientation(self):
        if self.orientation is not None and not any(self.orientation):
            raise _refuse("must be a non-zero vector", "orientation")
        return self

    def species_keys(self) -> dict:
        """The species' own keys given in the table (builder arguments, or file and moduli)."""
        own = set(type(self).model_fields) - set(ParticleTable.model_fields) - set(SuspensionTable.model_fields)
        return {k: getattr(self, k) for k in self.model_fields_set if k in own}


class SuspensionTable(ParticleTable):
    """``[suspension]``: copies of one species at random positions and orientations in the cell."""

    refused: ClassVar[dict[str, str]] = {k: "is random in a suspension (set seed)"
                                         for k in ("orientation", "position", "field_position")}
    count: Annotated[int, Strict(), Field(ge=1)] = Field(None, description="Number of particles.")
    volume_fraction: Positive = Field(None, description="Wanted volume fraction (instead of count).")
    seed: Annotated[int, Strict(), Field(ge=0)] = Field(0, description="Random seed: same seed, same suspension.")
    margin: NonNegative = Field(0.1, description="Extra gap between particles' subunits at placement, in radii.")
    placement: Literal["insertion", "relaxation"] = Field("insertion", description=(
        "Sequential random insertion, or insertion in a dilute cell compressed with hard-particle Monte Carlo "
        "(reaches the thesis's NF 90, phi 0.156, that insertion cannot)."))
    max_attempts: Annotated[int, Strict(), Field(ge=1)] = Field(
        DEFAULT_MAX_ATTEMPTS, description=("Insertion: random trials allowed for any one particle; relaxation: "
                                           "Monte Carlo sweeps, before placement fails."))

    @classmethod
    def known_keys(cls) -> list[str]:
        return [k for k in super().known_keys() if k not in cls.refused]

    @model_validator(mode="after")
    def _one_size(self):
        if (self.count is None) == (self.volume_fraction is None):
            raise _refuse("give either count or volume_fraction", "count")
        return self


_FILE_FIELDS = {
    "file": (Text, Field(description="Primitive-matrix file, relative to the scenario.")),
    "radius": (Positive, Field(1.0, description="Subunit radius.")),
    "mass": (Positive, Field(1.0, description="Subunit mass.")),
    "E": (NonNegative, Field(None, description="Replace every bond's Young's modulus.")),
    "G": (NonNegative, Field(None, description="Replace every bond's shear modulus.")),
}


def _species_models(base, suffix):
    models = {}
    file_model = create_model(f"file{suffix}", __base__=base, __doc__="A particle read from a primitive-matrix file.",
                              species=(Literal["file"], Field(description="Particle species.")), **_FILE_FIELDS)
    file_model.builder = "file"
    for name, fn in BUILDERS.items():
        models[name] = _options_model(f"{name}{suffix}", fn, base,
                                      species=(Literal[name], Field(description="Particle species.")))
        models[name].builder = name
    models["file"] = file_model
    return models


BUILDER_MODELS: dict[str, type[ParticleTable]] = _species_models(ParticleTable, "")
SUSPENSION_MODELS: dict[str, type[SuspensionTable]] = _species_models(SuspensionTable, "_suspension")
Particle = Annotated[Union[tuple(BUILDER_MODELS.values())], Field(discriminator="species")]
Suspension = Annotated[Union[tuple(SUSPENSION_MODELS.values())], Field(discriminator="species")]
Flow = Annotated[Union[LinearFlowTable, GradientFlowTable, FieldFlowTable], Field(discriminator="kind")]
Integrator = Annotated[Union[InertialTable, OverdampedTable], Field(discriminator="kind")]


class MethodTable(Table):
    """``[method]``: which simulation method (thesis Part III subunits, or Part II chains)."""

    kind: Literal["subunit", "chain"] = Field("subunit", description=(
        "subunit: bonded spaceframes (Part III); chain: chain-of-spheres fibres moved as whole bodies "
        "(Part II), laid on the chains of species \"chain\""))
    mode: Literal["consistent", "thesis"] = Field("consistent", description=(
        "Elastic joints: thesis (quasi-static lesser-moment rule, chord carried forward) or consistent."))
    rotation: Literal["midpoint", "euler"] = Field("midpoint", description="Rotation scheme (euler: the thesis's).")
    deviation: Literal["interaction", "total"] = Field("interaction", description=(
        "Forces behind the deviational rotation (A5)."))
    deviation_solve: Literal["scalar", "tensor"] = Field("scalar", description="Eq. 3.31's closed form or the full solve.")
    translate_deviation: Boolean = Field(True, description="Add the interaction forces' drift to the affine translation.")
    lubrication_coefficient: Positive = Field(3 * math.pi, description="c of eq. 3.10 (thesis 3 pi; exact 1.5 pi).")
    contact_rule: Boolean = Field(True, description="Remove rotation towards a touching fibre (section 3.3.2; lagged).")
    lubrication_solve: Literal["implicit", "lagged"] = Field("implicit", description=(
        "Lubrication solved with the step's deviational motion, or lagged a step (the thesis)."))
    hard_core: Boolean = Field(True, description="Move overlapping fibres apart after each step (counted).")
    hard_core_solve: Literal["contacts", "push"] = Field("contacts", description=(
        "contacts: every overlap at once, fibres translated and turned; push: each fibre along its deepest overlap "
        "(holds fibres apart up to phi ~ 0.08 only)."))
    wake_sources: Literal["drag", "drag+lubrication"] = Field("drag", description=(
        "The wake's Stokeslets: the drag of the undisturbed motion, or drag plus lubrication (spec A4 as written, "
        "unstable where fibres touch)."))
    aspect_ratio: Annotated[float, Strict(), Field(gt=1, allow_inf_nan=False)] = Field(
        16.9, description="a_r of Jeffery's equation and TIF-PTG (> 1; thesis 16.9).")
    E: NonNegative = Field(None, description="Joint Young's modulus E_sim (absent: rigid fibres; 0: the Hinch thread).")
    G: NonNegative = Field(None, description="Joint shear modulus (default E / 2.7, Poisson ratio 0.35).")

    @model_validator(mode="after")
    def _chain_keys(self):
        if self.kind == "subunit":
            for key in self.model_fields_set - {"kind"}:
                raise _refuse('is a key of the chain method: set [method] kind = "chain"', key)
        if self.G is not None and self.E is None:
            raise _refuse("needs E (G alone leaves the joints' bending stiffness undefined)", "G")
        return self


class ScenarioModel(Table):
    """A whole scenario file: the tables, checked one by one and then against each other.

    After validation ``output.interval`` and ``output.checkpoint_interval`` hold the values in
    force (defaults filled in); :attr:`defaults` names the keys that took a default.
    """

    fluid: FluidTable
    flow: Flow
    integrator: Integrator
    output: OutputTable = Field(default_factory=OutputTable)
    engine: EngineTable = Field(default_factory=EngineTable)
    cell: CellTable = None
    interactions: InteractionsTable = None
    method: MethodTable = Field(default_factory=MethodTable)
    suspension: Suspension = None
    particles: list[Particle] = Field([], description="Single particles, one table each.")
    _defaults: dict = PrivateAttr(default_factory=dict)

    @property
    def defaults(self) -> dict:
        """``{"[table] key": value}`` for the keys that took a default the scenario did not give."""
        return self._defaults

    @model_validator(mode="after")
    def _together(self):
        it, out, flow = self.integrator, self.output, self.flow
        chosen = {}
        if "scheme" not in it.model_fields_set:
            chosen["[integrator] scheme"] = it.scheme
        if flow.kind != "field" and "rate" not in flow.model_fields_set:
            chosen["[flow] rate"] = flow.rate
        if out.interval is None:
            out.interval = min(it.strain, 0.1)
            chosen["[output] interval"] = out.interval
        if out.checkpoint_interval is None:
            out.checkpoint_interval = max(1, round(it.strain / 20 / out.interval)) * out.interval
            chosen["[output] checkpoint_interval"] = out.checkpoint_interval
        for key in ("name", "platform"):
            if key not in self.engine.model_fields_set:
                chosen[f"[engine] {key}"] = getattr(self.engine, key)
        self._defaults = chosen
        dt, strain, interval = it.dt, it.strain, out.interval
        if dt > interval:
            raise _refuse(f"must not exceed [output] interval ({interval}), got {dt}", where="[integrator] dt")
        if interval > strain:
            raise _refuse(f"must not exceed [integrator] strain ({strain})", where="[output] interval")
        for name, a, b, what in (("[output] interval", interval, dt, "time steps (dt)"),
                                 ("[integrator] strain", strain, interval, "output intervals")):
            ratio = a / b
            if not math.isfinite(ratio) or ratio > MAX_COUNT:
                raise _refuse(f"{a} / {b} = {ratio:.3g} {what}, more than the {MAX_COUNT:.0e} allowed", where=name)
            if abs(round(ratio) * b - a) > 1e-9 * a:
                raise _refuse(f"{a} must be a whole number of {what} ({b})", where=name)
        ratio = out.checkpoint_interval / interval
        if abs(round(ratio) - ratio) > 1e-9 * ratio or round(ratio) < 1:
            raise _refuse(f"{out.checkpoint_interval} must be a whole number (>= 1) of output intervals ({interval})",
                          where="[output] checkpoint_interval")
        schedule = getattr(flow, "schedule", [])
        for k, (s, r) in enumerate(schedule):
            if not (0 < s < strain) or r == 0 or not math.isfinite(r):
                raise _refuse(f"entry {k}: strain must lie in (0, {strain}) and rate be non-zero, got {[s, r]!r}",
                              where="[flow] schedule")
            if abs(round(s / dt) * dt - s) > 1e-9 * s:
                raise _refuse(f"entry {k}: strain {s} must be a whole number of time steps ({dt})",
                              where="[flow] schedule")
        if any(b[0] <= a[0] for a, b in zip(schedule, schedule[1:])):
            raise _refuse("entries must be in strictly increasing strain", where="[flow] schedule")
        if not self.particles and self.suspension is None:
            raise _refuse("at least one particle (or a [suspension]) is required", where="[[particles]]")
        for k, p in enumerate(self.particles):
            if p.field_position is None:
                continue
            where = f"[[particles]] #{k + 1} field_position"
            if flow.kind != "field":
                raise _refuse('is only used with [flow] kind = "field"', where=where)
            if p.position is not None:
                raise _refuse("give either position or field_position, not both", where=where)
        if self.method.kind == "chain":
            tables = ([("[suspension]", self.suspension)] if self.suspension is not None else []) + \
                [(f"[[particles]] #{k + 1}", p) for k, p in enumerate(self.particles)]
            for where, t in tables:
                if t.species != "chain":
                    raise _refuse(f'the chain method lays fibres on species "chain", not {t.species!r}',
                                  where=f"{where} species")
                shape = getattr(t, "shape", None) or "straight"
                if shape not in ("straight", "arc") and self.method.E is None:
                    raise _refuse(f'rigid chain-method fibres take shape "straight" or "arc" (a curved fibre of ch. 4), '
                                  f'not {shape!r}; elastic ones ([method] E) may start in any shape',
                                  where=f"{where} shape")
            if self.integrator.kind != "overdamped":
                raise _refuse('the chain method is inertialess: use kind = "overdamped"', where="[integrator] kind")
        if self.suspension is not None and self.cell is None:
            raise _refuse("needs a periodic [cell] (size = [Lx, Ly, Lz])", where="[suspension]")
        return self


def validate_data(data: dict, source: str = "<string>") -> ScenarioModel:
    """Check a parsed TOML document against the scenario format.

    Raises
    ------
    ScenarioError
        The first problem, as one line ``SOURCE: [table] key: reason``.
    """
    try:
        return ScenarioModel.model_validate(data)
    except ValidationError as e:
        where, reason = first_error(e)
        raise ScenarioError(f"{source}: {where}: {reason}") from None


def scenario_schema() -> dict:
    """The JSON schema (draft 7) of the scenario format, for editors and validators."""
    schema = ScenarioModel.model_json_schema()
    # Draft 7: the newest draft taplo's validator reads; pydantic's output ($defs, const, oneOf) is valid in it.
    schema = {"$schema": "http://json-schema.org/draft-07/schema#", "$id": SCHEMA_ID,
              "title": "openmm-fibre scenario", **{k: v for k, v in schema.items() if k != "title"}}
    def tidy(node):
        # An absent key keeps the code's default; a JSON null would only mislead an editor (TOML has none).
        if isinstance(node, dict):
            if node.get("default", 0) is None:
                del node["default"]
            for v in node.values():
                tidy(v)
        elif isinstance(node, list):
            for v in node:
                tidy(v)

    tidy(schema)
    schema["description"] = ("A run of openmm-fibre (particles of spherical subunits in viscous flow): "
                             "see the README and systems/ for examples.")
    return schema
