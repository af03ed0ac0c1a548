"""Spheres (one-subunit particles): built, read from files, run from scenario files, measured.

Checked against independent results: the closed-form gap of two spheres squeezed on the
compression axis of planar extension with lubrication (tests/test_cutoff_crossing.py derives it),
the analytic angular speed of Couette flow between cylinders for a tracer sphere, and the
definitions of the orientation tensors (eq. 2.7) over the particles that have an orientation."""

import math
import warnings
from pathlib import Path

import numpy as np
import pytest

from openmm_fibre.analysis.observables import FrameObservables
from openmm_fibre.analysis.orientation import orientation_tensors
from openmm_fibre.cli import main
from openmm_fibre.errors import ParameterError
from openmm_fibre.flows.linear import SimpleShear
from openmm_fibre.io.output import read_observables
from openmm_fibre.particles import builders
from openmm_fibre.particles.layout import SubunitLayout
from openmm_fibre.particles.primitive import parse_primitive, SLOTS
from openmm_fibre.runner import run_scenario
from openmm_fibre.scenario import load_scenario, parse_scenario
from openmm_fibre.engines.simulation import FibreSimulation
from openmm_fibre.engines.stability import stable_time_step

SYSTEMS = Path(__file__).resolve().parent.parent / "systems"


def _row(sid, xyz, bonds=()):
    bonds = list(bonds) + [(0, 0, 0)] * (SLOTS - len(bonds))
    return " ".join(str(f) for f in [sid, *xyz] + [b[0] for b in bonds] + [b[1] for b in bonds] + [b[2] for b in bonds])


def test_the_sphere_builder_gives_one_subunit_without_orientation():
    s = builders.build("sphere", radius=2.5, mass=0.3)
    assert s.n_subunits == 1 and len(s.bonds) == 0 and s.radius == 2.5 and s.mass == 0.3
    assert not s.has_orientation and np.all(np.isnan(s.orientation()))
    assert math.isnan(s.effective_aspect_ratio)
    # turning a sphere changes nothing; moving it does
    assert s.oriented([0.0, 1.0, 0.0]) is s
    assert np.allclose(s.centred_at([1, 2, 3]).positions, [[1, 2, 3]])
    with pytest.raises(ParameterError, match="radius"):
        builders.sphere(radius=0.0)
    with pytest.raises(ParameterError, match="unknown argument"):
        builders.build("sphere", E=5.0)


def test_a_one_subunit_primitive_file_is_a_sphere():
    s = parse_primitive(_row(7, (1.0, 2.0, 3.0)), radius=1.5)
    assert s.n_subunits == 1 and not s.has_orientation and s.radius == 1.5
    assert np.allclose(s.positions, [[1, 2, 3]])


def test_sphere_observables_are_nan_without_a_warning_and_tensors_skip_spheres():
    """Orientation and orbit constant NaN for the sphere (no RuntimeWarning); a2 and a4 equal
    those of the rod alone (the eq. 2.7 average over the particles that have an orientation)."""
    rod = builders.square_rod(levels=3).oriented([1.0, 1.0, 0.0])
    sph = builders.sphere().centred_at([30.0, 0, 0])
    parts = [rod, sph]
    layout = SubunitLayout.from_particles(parts)
    obs = FrameObservables(parts, layout, 1.0)
    x = layout.positions
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        out = obs(x, np.zeros_like(x))
    assert np.all(np.isnan(out["orientation"][1])) and math.isnan(out["orbit_constant"][1])
    assert np.all(np.isfinite(out["orientation"][0])) and np.isfinite(out["orbit_constant"][0])
    p = out["orientation"][0]
    assert np.allclose(out["a2"], np.outer(p, p), atol=1e-12)
    assert np.allclose(out["a4"], np.einsum("i,j,k,l->ijkl", p, p, p, p), atol=1e-12)
    # spheres only: no particle has an orientation, so the tensors are undefined
    a2, a4 = orientation_tensors(np.full((2, 3), np.nan))
    assert np.all(np.isnan(a2)) and np.all(np.isnan(a4))
    # a zero vector is still an error, not a sphere
    with pytest.raises(ParameterError, match="no direction"):
        orientation_tensors([[0.0, 0.0, 0.0], [1.0, 0.0, 0.0]])


def test_a_free_sphere_is_stable_at_any_step_and_follows_the_shear():
    """No bonds, no stiffness: no stability limit; a point-drag sphere moves with the fluid,
    x(t) = x0 + y0 t e_x in simple shear (exact for both engines)."""
    s = builders.sphere().centred_at([0.0, 2.0, 0.0])
    assert stable_time_step([s], 1.0, "overdamped")[0] == np.inf
    for engine in ("reference", "openmm"):
        kw = {"platform": "Reference"} if engine == "openmm" else {}
        sim = FibreSimulation([s], SimpleShear(), 1.0, 0.05, "heun", engine=engine, **kw)
        sim.run_to(1.0)
        assert np.allclose(sim.state()[0], [[2.0, 2.0, 0.0]], atol=1e-12)


def exact_gap(t, h0=2.6, cutoff=0.5):
    """Closed form of tests/test_cutoff_crossing.py (rate 1, thesis law): h = H0 e^-t beyond the
    cutoff, 1 + sqrt(1 + K e^(-2 (t - t*))) within it, K = (2 + L) L, t* = ln(H0 / (2 + L))."""
    t_star = math.log(h0 / (2 + cutoff))
    if t <= t_star:
        return h0 * math.exp(-t)
    return 1 + math.sqrt(1 + (2 + cutoff) * cutoff * math.exp(-2 * (t - t_star)))


def test_two_spheres_squeeze_scenario_follows_the_closed_form_gap(tmp_path):
    """Acceptance: systems/two_spheres_squeeze.toml through the CLI; the centre distance of every
    frame against the closed form (Heun with split steps: within 1e-5 a)."""
    out = tmp_path / "run"
    assert main(["run", str(SYSTEMS / "two_spheres_squeeze.toml"), "--output", str(out), "--quiet"]) == 0
    d = read_observables(out / "observables.h5")
    com = d["center_of_mass"]
    h = np.linalg.norm(com[:, 0] - com[:, 1], axis=1)
    exact = np.array([exact_gap(t) for t in d["strain"]])
    assert d["strain"][-1] == pytest.approx(0.6)
    assert exact[-1] - 2 < 0.2 and np.any(exact > 2.5)          # it crossed the cutoff and closed in
    assert np.abs(h - exact).max() < 1e-5, np.abs(h - exact).max()
    assert np.all(np.isnan(d["orientation"])) and np.all(np.isnan(d["orbit_constant"]))


R_I, R_O = 1.0, 3.717


def couette_angular_speed(r):
    """omega = A + B / r^2 of Couette flow, inner cylinder R_i at Omega = 1, outer R_o at rest."""
    A = -R_I**2 / (R_O**2 - R_I**2)
    B = R_I**2 * R_O**2 / (R_O**2 - R_I**2)
    return A + B / r**2


def test_couette_tracer_sphere_circles_at_the_analytic_angular_speed(tmp_path):
    """Acceptance: systems/couette_tracer_sphere.toml through run_scenario; the sphere keeps its
    radius and turns at omega(r) t, within the field's recorded tabulation error (relative to the
    wall speed Omega R_i: an angle error of at most err v_max t / r, a radius error err v_max t)."""
    sc = load_scenario(SYSTEMS / "couette_tracer_sphere.toml")
    res = run_scenario(sc, tmp_path / "run", progress=False, plots=False)
    d = read_observables(res.output / "observables.h5")
    import json

    err = json.loads(d["attrs"]["field_tabulation_error"])["max"]
    t = d["strain"]
    xy = d["tracer"][:, 0, :2] / 269.0
    r = np.hypot(xy[:, 0], xy[:, 1])
    theta = np.unwrap(np.arctan2(xy[:, 1], xy[:, 0]))
    omega = couette_angular_speed(2.0)
    assert t[-1] == pytest.approx(10.0) and theta[-1] > 1.5              # it went a good way round
    assert np.abs(r - 2.0).max() <= err * t[-1] + 1e-9
    assert np.all(np.abs(theta - omega * t) <= err * t / 2.0 + 1e-9), np.abs(theta - omega * t).max()


def test_a_sphere_with_a_rod_runs_from_a_scenario(tmp_path):
    """A sphere beside a rod: both run, the rod's orbit constant is finite, the sphere's NaN."""
    text = """
[fluid]
viscosity = 1.0
[flow]
kind = "shear"
[integrator]
kind = "overdamped"
dt = 1e-4
strain = 0.01
[output]
interval = 0.005
[[particles]]
species = "square_rod"
levels = 3
E = 100.0
G = 100.0
orientation = [1.0, 1.0, 1.0]
[[particles]]
species = "sphere"
position = [40.0, 0.0, 0.0]
"""
    sc = parse_scenario(text)
    with warnings.catch_warnings():
        warnings.simplefilter("error", RuntimeWarning)
        res = run_scenario(sc, tmp_path / "run", progress=False, plots=True)
    d = read_observables(res.output / "observables.h5")
    assert np.all(np.isfinite(d["orbit_constant"][:, 0])) and np.all(np.isnan(d["orbit_constant"][:, 1]))
    assert np.all(np.isfinite(d["a2"]))
