"""The typed scenario models, their JSON schema and the one-line messages drawn from them.

Independent references: the JSON schema is checked by a separate validator (``jsonschema``, not
pydantic) against every shipped scenario; the builder and geometry models against the functions'
own signatures (``inspect``); the defaults the schema advertises against the code's defaults, by
building a scenario that spells every default out and one that leaves them all out.
"""

import inspect
import json
import logging
import tomllib
from pathlib import Path

import jsonschema
import numpy as np
import pytest

from openmm_fibre.cli import main
from openmm_fibre.flows.stokes import GEOMETRIES
from openmm_fibre.particles.builders import BUILDERS
from openmm_fibre.scenario import ScenarioError, parse_scenario
from openmm_fibre.scenario.models import BUILDER_MODELS, GEOMETRY_MODELS, SUSPENSION_MODELS, validate_data

ROOT = Path(__file__).resolve().parents[1]
SYSTEMS = sorted((ROOT / "systems").glob("*.toml"))

BASE = """
[fluid]
viscosity = 1.0
[flow]
kind = "shear"
[integrator]
kind = "overdamped"
dt = 0.001
strain = 0.01
"""


@pytest.fixture(scope="module")
def schema(tmp_path_factory):
    out = tmp_path_factory.mktemp("schema") / "scenario.schema.json"
    assert main(["schema", "--output", str(out)]) == 0
    schema = json.loads(out.read_text())
    jsonschema.Draft7Validator.check_schema(schema)
    return schema


@pytest.mark.parametrize("path", SYSTEMS, ids=[p.stem for p in SYSTEMS])
def test_every_shipped_scenario_validates_against_the_written_schema(schema, path):
    data = tomllib.loads(path.read_text())
    errors = [e.message for e in jsonschema.Draft7Validator(schema).iter_errors(data)]
    assert errors == []


@pytest.mark.parametrize("change", [
    lambda d: d["fluid"].update(viscosty=1.0),  # misspelt key
    lambda d: d.update(wake={"on": True}),  # unknown table
    lambda d: d["integrator"].update(dt="small"),  # wrong type
    lambda d: d["integrator"].update(kind="stochastic"),  # unknown kind
    lambda d: d["particles"][0].update(levls=3),  # a key of no builder
    lambda d: d["particles"][0].update(n=3),  # chain's key, not square_rod's
    lambda d: d["particles"][0].update(levels=2.5),  # integer key given a real
])
def test_a_wrong_scenario_fails_the_schema_and_the_models(schema, change):
    data = tomllib.loads((ROOT / "systems" / "rod_orbit.toml").read_text())
    assert data["particles"][0]["species"] == "square_rod"
    jsonschema.Draft7Validator(schema).validate(data)
    change(data)
    assert not jsonschema.Draft7Validator(schema).is_valid(data)
    with pytest.raises(ScenarioError):
        validate_data(data, "x.toml")


def test_builder_and_geometry_models_follow_the_signatures():
    """The per-species and per-geometry keys are exactly the functions' keyword-only
    parameters, with their types (int stays int, bool stays bool)."""
    placing = {"species", "orientation", "position", "field_position"}
    for name, fn in BUILDERS.items():
        params = inspect.signature(fn).parameters
        assert set(BUILDER_MODELS[name].model_fields) - placing == set(params), name
        props = BUILDER_MODELS[name].model_json_schema()["properties"]
        for key, p in params.items():
            want = {int: "integer", float: "number", bool: "boolean", str: "string"}.get(p.annotation, "number")
            assert props[key]["type"] == want, (name, key)
            if p.default is not None:
                assert props[key]["default"] == p.default, (name, key)
        assert {"count", "volume_fraction", "seed", "margin", "max_attempts"} <= set(SUSPENSION_MODELS[name].model_fields)
    for name, fn in GEOMETRIES.items():
        assert set(GEOMETRY_MODELS[name].model_fields) == set(inspect.signature(fn).parameters), name


def test_written_out_defaults_build_the_same_scenario(schema):
    """Spelling out every default the schema advertises (interactions, a chain's builder keys,
    the suspension's placement keys) changes nothing: the schema documents the code's defaults."""
    defs = schema["$defs"]

    def explicit(table):
        lines = []
        for key, prop in defs[table]["properties"].items():
            if "default" in prop:
                lines.append(f"{key} = {json.dumps(prop['default'])}")
        return "\n".join(lines)

    bare = BASE + '[cell]\nsize = [40, 40, 40]\n[interactions]\n[suspension]\nspecies = "chain"\ncount = 3\n'
    full = (BASE + "[cell]\nsize = [40, 40, 40]\n[interactions]\n" + explicit("InteractionsTable")
            + '\n[suspension]\nspecies = "chain"\ncount = 3\n' + explicit("chain_suspension"))
    assert "max_attempts = 10000" in full and "lubrication_cutoff = 0.2" in full and "n = 16" in full
    a, b = parse_scenario(bare), parse_scenario(full)
    assert repr(a.interactions) == repr(b.interactions)
    assert len(a.particles) == len(b.particles) == 3
    for p, q in zip(a.particles, b.particles):
        assert np.array_equal(p.positions, q.positions) and np.array_equal(p.E, q.E)


CHAIN = '[[particles]]\nspecies = "chain"\n'
ONE_LINE = [
    (BASE.replace('"shear"', '"swirl"') + CHAIN,
     "[flow] kind: must be one of 'shear', 'planar_extension', 'uniaxial_extension', 'gradient', 'field', got 'swirl'"),
    (BASE + CHAIN + '[[particles]]\nspecies = "banana"', "[[particles]] #2 species: unknown species 'banana'"),
    (BASE + CHAIN + "[[particles]]\nn = 2", "[[particles]] #2 species: is required"),
    (BASE + CHAIN + 'n = "two"', "[[particles]] #1 n: must be an integer, got 'two'"),
    (BASE + CHAIN + "bending = 1", "[[particles]] #1 bending: must be true or false, got 1"),
    (BASE + CHAIN + "E = inf", "[[particles]] #1 E: must be finite, got inf"),
    (BASE + CHAIN + "orientation = [0, 0, 0]", "[[particles]] #1 orientation: must be a non-zero vector"),
    (BASE + "[cell]\nsize = [30, 30, 30]\n[suspension]\ncount = 2", "[suspension] species: is required"),
    (BASE + '[cell]\nsize = [30, 30, 30]\n[suspension]\nspecies = "chain"\ncount = 2\nposition = [0, 0, 0]',
     "[suspension] position: is random in a suspension"),
    (BASE + "[interactions]\nsolver_tolerance = 0.1\n" + CHAIN,
     "[interactions] solver_tolerance: must be <= 0.001, got 0.1"),
    (BASE + '[engine]\nplatform = "GPU"\n' + CHAIN, "[engine] platform: must be one of 'auto', "),
    (BASE.replace('"overdamped"', '"inertial"\nscheme = "heun"') + CHAIN,
     "[integrator] scheme: must be one of 'exponential', 'trapezoidal', got 'heun'"),
    (BASE.replace("[fluid]\nviscosity = 1.0\n", "") + CHAIN, "top level fluid: is required"),
    ("fluid = 3\n" + BASE.replace("[fluid]\nviscosity = 1.0\n", "") + CHAIN, "top level fluid: must be a table, got 3"),
]


@pytest.mark.parametrize("text,message", ONE_LINE, ids=[m[1][:40] for m in ONE_LINE])
def test_pydantic_errors_become_one_line_naming_table_and_key(text, message):
    with pytest.raises(ScenarioError) as e:
        parse_scenario(text, "s.toml")
    msg = str(e.value)
    assert "\n" not in msg and msg.startswith("s.toml: " + message), msg
    assert "Input should" not in msg and "validation error" not in msg and "pydantic" not in msg


def test_geometry_options_are_checked_against_the_geometry():
    field = BASE.replace('kind = "shear"', 'kind = "field"\ngeometry = "y4"\nscale = 10.0\n'
                                           'geometry_options = {{ {opts} }}')
    with pytest.raises(ScenarioError, match=r"\[flow.geometry_options\] n_theta: unknown key .*known keys here: n_x, n_y"):
        parse_scenario(field.format(opts="n_theta = 4") + '[[particles]]\nspecies = "chain"')
    with pytest.raises(ScenarioError, match=r"\[flow.geometry_options\] n_x: must be an integer, got 4.5"):
        parse_scenario(field.format(opts="n_x = 4.5") + '[[particles]]\nspecies = "chain"')


def test_the_field_grid_spacing_and_the_defaults_are_logged(caplog):
    """The automatic choices are logged at INFO: the defaults the scenario took and the field's
    spline grid spacing (with the reason it was chosen)."""
    text = BASE.replace('kind = "shear"', 'kind = "field"\ngeometry = "y4"\nscale = 10.0\n'
                                          "geometry_options = { n_x = 4, n_y = 4 }")
    text += '[[particles]]\nspecies = "chain"\nn = 2\nfield_position = [0.5, 0.5]\n'
    with caplog.at_level(logging.INFO, logger="openmm_fibre"):
        parse_scenario(text, "s.toml")
    messages = [r.getMessage() for r in caplog.records]
    assert any("spline grid" in m and "default: half the 10th-percentile mesh edge" in m for m in messages), messages
    assert any("s.toml: [output] interval = 0.01 (default)" in m for m in messages), messages
    assert not any("[flow] rate" in m for m in messages)  # a field flow has no rate key to default
