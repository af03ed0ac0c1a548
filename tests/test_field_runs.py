"""Runs in 2D finite-element fields: a subunit stays on its Couette circle (acceptance 3), bad field
files and starts outside the mesh are refused on one line with exit code 2 (acceptance 6), a run
ends cleanly when a particle leaves a channel, and a field run resumes exactly."""

import math

import meshio
import numpy as np
import pytest

from openmm_fibre.cli import main
from openmm_fibre.flows.fieldflow import FieldFlow
from openmm_fibre.flows.fieldio import write_field
from openmm_fibre.io.output import read_observables
from openmm_fibre.runner import RunError, run_scenario
from openmm_fibre.scenario import ScenarioError, parse_scenario
from openmm_fibre.engines.simulation import FibreSimulation
from openmm_fibre.particles.species import Species
from openmm_fibre.flows.stokes import channel_field, couette_field

R_I, R_O = 1.0, 3.717


@pytest.fixture(scope="module")
def couette_flow():
    return FieldFlow(couette_field(), scale=269.0)


def v_theta(r):
    """Exact Couette speed, inner wall speed 1 (FE units)."""
    return R_I**2 * (R_O**2 / r - r) / (R_O**2 - R_I**2)


@pytest.mark.parametrize("engine", ["reference", "openmm"])
def test_subunit_stays_on_its_couette_circle(couette_flow, engine):
    """Acceptance 3. Forward Euler at the thesis's step (d gamma = 2e-4) changes the radius by
    pi omega dt per revolution (its own, known error: the relative growth sqrt(1 + (omega dt)^2)
    per step), below 1e-3; the second-order Heun scheme keeps the circle to 1e-6, and its subunit
    comes back to its start angle after the exact period (the sampled speed against the exact
    Couette speed, to 1e-4)."""
    r0 = 1.368
    omega = v_theta(r0) / r0  # angular velocity, FE time units (= particle time units here)
    period = 2 * math.pi / omega
    kw = {"platform": "Reference"} if engine == "openmm" else {}
    for scheme, dt, bound in (("overdamped", 2e-4, 1e-3), ("heun", 2e-3, 1e-6)):
        one = Species("one", [[r0 * 269.0, 0.0, 0.0]], np.zeros((0, 2), int), [], [])
        sim = FibreSimulation([one], couette_flow, 1.0, dt, scheme, engine=engine, **kw)
        n = int(round(period / dt))
        sim.step(n)
        x = sim.state()[0][0]
        change = np.hypot(x[0], x[1]) / (r0 * 269.0) - 1.0
        assert abs(change) < bound, (scheme, change)
        if scheme == "overdamped":
            euler = (1 + (omega * dt) ** 2) ** (n / 2) - 1  # exact Euler growth on a circle
            assert change == pytest.approx(euler, rel=0.02)
        if scheme == "heun":
            # Euler's outward drift slows it (omega falls with r); Heun's revolution must close.
            angle = math.degrees(math.atan2(x[1], x[0]))
            assert abs(angle) < 360.0 * (abs(n * dt - period) / period + 1e-4), angle


def _write_channel(tmp_path, periodic=False):
    f = channel_field(length=4.0, n_x=8, n_y=8, periodic=periodic)
    path = tmp_path / "channel.vtu"
    write_field(f, path)
    return path


SCENARIO = """
[fluid]
viscosity = 1.0
[flow]
kind = "field"
file = "{file}"
scale = 10.0
[integrator]
kind = "overdamped"
scheme = "heun"
dt = 0.01
strain = {strain}
[output]
interval = 0.1
[[particles]]
species = "chain"
n = 3
E = 100.0
G = 0.0
orientation = [0.0, 1.0, 0.0]
field_position = [{x}, 0.2]
"""


def test_run_ends_when_a_particle_leaves_the_channel(tmp_path):
    """The channel (not periodic) ends at x = 4: a particle carried out ends the run with a
    message, the frames so far are kept, and the run cannot be resumed."""
    path = _write_channel(tmp_path)
    sc = parse_scenario(SCENARIO.format(file=path, strain=4.0, x=3.5), "s.toml", tmp_path)
    res = run_scenario(sc, tmp_path / "out", progress=False, plots=True)
    assert res.ended and "left the flow field's mesh" in res.ended
    d = read_observables(tmp_path / "out" / "observables.h5")
    assert d["attrs"]["ended"] == res.ended
    # Speed at y = 0.2 w is 0.96 (field units, rate 1/w): the front subunit (x + radius) leaves
    # after about (4 - 3.5) * 10 / 9.6 time.
    assert 0.3 < res.strain < 0.6
    assert len(d["strain"]) == res.frames
    assert (tmp_path / "out" / "tracers.png").is_file()
    with pytest.raises(RunError, match="has ended"):
        run_scenario(sc, tmp_path / "out", progress=False, resume=True)


def test_field_run_resumes_exactly(tmp_path):
    """A periodic channel run cut after 5 frames and resumed ends where an uncut run ends."""
    path = _write_channel(tmp_path, periodic=True)
    text = SCENARIO.format(file=path, strain=3.5, x=1.0)
    sc = parse_scenario(text, "s.toml", tmp_path)
    full = run_scenario(sc, tmp_path / "full", progress=False, plots=False)
    assert full.ended is None
    run_scenario(sc, tmp_path / "cut", progress=False, plots=False, max_frames=5)
    run_scenario(sc, tmp_path / "cut", progress=False, plots=False, resume=True)
    a = read_observables(tmp_path / "full" / "observables.h5")
    b = read_observables(tmp_path / "cut" / "observables.h5")
    assert np.array_equal(a["tracer"], b["tracer"])
    # Periodic: the particle went through x = 4 w (40 radii) without a jump.
    x = a["center_of_mass"][:, 0, 0]
    assert x[-1] > 40.0 and np.all(np.diff(x) > 0)


def _cli(capsys, tmp_path, text):
    p = tmp_path / "s.toml"
    p.write_text(text)
    code = main(["run", str(p), "--output", str(tmp_path / "out"), "--quiet"])
    return code, capsys.readouterr().err.strip().splitlines()


def _bad_file(tmp_path, kind):
    p = tmp_path / f"{kind}.vtu"
    pts = np.array([[0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0]], float)
    if kind == "quads":
        meshio.write(p, meshio.Mesh(pts, [("quad", np.array([[0, 1, 2, 3]]))], point_data={"velocity": np.ones((4, 3))}))
    elif kind == "no_velocity":
        meshio.write(p, meshio.Mesh(pts, [("triangle", np.array([[0, 1, 2], [0, 2, 3]]))], point_data={"speed": np.ones(4)}))
    elif kind == "nan_velocity":
        v = np.ones((4, 3))
        v[2, 0] = np.nan
        meshio.write(p, meshio.Mesh(pts, [("triangle", np.array([[0, 1, 2], [0, 2, 3]]))], point_data={"velocity": v}))
    elif kind == "garbage":
        p.write_text("this is not a mesh\n")
    return p


@pytest.mark.parametrize("kind, message", [
    ("quads", "quad"),
    ("no_velocity", "velocity"),
    ("nan_velocity", "not finite"),
    ("garbage", "not a mesh file"),
])
def test_bad_field_files_give_one_line_and_exit_2(tmp_path, capsys, kind, message):
    """Acceptance 6: wrong elements, missing or non-finite velocity, not a mesh at all."""
    p = _bad_file(tmp_path, kind)
    code, err = _cli(capsys, tmp_path, SCENARIO.format(file=p, strain=0.2, x=1.0))
    assert code == 2
    assert len(err) == 1 and err[0].startswith("openmm-fibre: error:") and message in err[0], err
    code = main(["flow", "check", str(p)])
    assert code == 2
    assert message in capsys.readouterr().err


def test_start_outside_the_mesh_is_refused(tmp_path, capsys):
    path = _write_channel(tmp_path)
    code, err = _cli(capsys, tmp_path, SCENARIO.format(file=path, strain=0.2, x=4.5))
    assert code == 2 and len(err) == 1
    assert "starts outside the flow field's mesh" in err[0] and "4.5" in err[0], err
    shear = SCENARIO.format(file=path, strain=0.2, x=1.0).replace(
        f'kind = "field"\nfile = "{path}"\nscale = 10.0', 'kind = "shear"')
    with pytest.raises(ScenarioError, match="field_position: is only used"):
        parse_scenario(shear)
    with pytest.raises(ScenarioError, match="rate: is not used"):
        parse_scenario(SCENARIO.format(file=path, strain=0.2, x=1.0).replace("scale = 10.0", "scale = 10.0\nrate = 2.0"))
    with pytest.raises(ScenarioError, match="no such field file"):
        parse_scenario(SCENARIO.format(file=tmp_path / "nope.vtu", strain=0.2, x=1.0))


def test_flow_solve_cli_writes_a_field_that_opens_in_meshio(tmp_path, capsys):
    out = tmp_path / "c.vtu"
    assert main(["flow", "solve", "couette", "--n-radial", "6", "--n-theta", "24", "--output", str(out)]) == 0
    m = meshio.read(out)
    assert "triangle6" in m.cells_dict and m.point_data["velocity"].shape[1] == 3
    assert main(["flow", "solve", "couette", "--n-radial", "six", "--output", str(out)]) == 2
    assert "--n-radial must be int" in capsys.readouterr().err
    assert main(["flow", "solve", "pipe", "--output", str(out)]) == 2
    assert "unknown geometry" in capsys.readouterr().err


def test_scenario_can_solve_a_shipped_geometry(tmp_path):
    """[flow] geometry = "channel" solves the field at start-up; its options are checked."""
    text = SCENARIO.format(file="unused", strain=0.2, x=1.0).replace(
        'file = "unused"', 'geometry = "channel"\ngeometry_options = { length = 4.0, n_x = 8, n_y = 8, periodic = false }')
    sc = parse_scenario(text, "s.toml", tmp_path)
    assert sc.flow.field.name == "channel" and sc.flow.field.periodic_x is None
    u = sc.flow.velocity([[20.0, 0.0, 0.0]])[0]
    assert u[0] == pytest.approx(sc.flow.velocity_scale * 1.0, rel=1e-6)  # centreline speed 1, scaled
    with pytest.raises(ScenarioError, match="bogus: unknown key .*n_x"):
        parse_scenario(text.replace("n_x = 8", "bogus = 8"), "s.toml", tmp_path)
    with pytest.raises(ScenarioError, match="either file"):
        parse_scenario(text.replace('geometry = "channel"', 'geometry = "channel"\nfile = "a.vtu"'), "s.toml", tmp_path)
