"""Run plots: no global matplotlib state, readable orbit-constant and orientation plots, the field's
walls around the tracer paths, and particles without an orientation left out.

Most runs here are small observables.h5 files written with h5py in the layout of
:class:`~openmm_fibre.io.output.ObservablesWriter`, whose data are closed-form Jeffery orbits
(section 2.2), so what a plot must show is known exactly. The figures that :func:`plot_run` saves
are caught at ``Figure.savefig`` and inspected.
"""

import json
import os
import subprocess
import sys
import textwrap
import warnings
from pathlib import Path

import h5py
import numpy as np
import pytest
from matplotlib.collections import LineCollection
from matplotlib.figure import Figure

from openmm_fibre.flows import stokes
from openmm_fibre.flows.fieldio import write_field
from openmm_fibre.io import plots
from openmm_fibre.io.plots import plot_run

ROOT = Path(__file__).resolve().parents[1]
SHEAR = [[0.0, 1.0, 0.0], [0.0, 0.0, 0.0], [0.0, 0.0, 0.0]]  # v_x = y


def jeffery_in_shear_plane(strain, r):
    """Closed-form Jeffery orbit (eq. 2.2) in v_x = y of an axisymmetric particle of aspect ratio r
    started along the flow: tan(phi) = -tan(r g / (r^2 + 1)) / r, phi from the x axis. (From
    d phi / d g = -(r^2 sin^2 phi + cos^2 phi) / (r^2 + 1).)"""
    u = r * np.asarray(strain) / (r**2 + 1)
    phi = np.arctan2(-np.sin(u), r * np.cos(u))
    return np.stack([np.cos(phi), np.sin(phi), np.zeros_like(phi)], axis=-1)


def orbit_constant(P, r):
    """Eq. 2.4, written out here: C = sqrt(P_x^2 / r^2 + P_y^2) / |P_z| (inf at P_z = 0)."""
    with np.errstate(divide="ignore", invalid="ignore"):
        C = np.sqrt(P[..., 0] ** 2 / r**2 + P[..., 1] ** 2) / np.abs(P[..., 2])
    return np.where(P[..., 2] == 0, np.inf, C)


def write_run(folder, strain, P, C, *, ratios, names=None, tracer=None, field=None, config="", linear=True):
    """A run folder with an observables.h5 in ObservablesWriter's layout (datasets and the
    attributes the plots read)."""
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    strain = np.asarray(strain, float)
    P = np.asarray(P, float)
    f_, n = P.shape[:2]
    tracer = np.zeros((f_, n, 3)) if tracer is None else np.asarray(tracer, float)
    with h5py.File(folder / "observables.h5", "w") as f:
        f["strain"] = strain
        f["orientation"] = P
        f["orbit_constant"] = np.asarray(C, float)
        f["tracer"] = tracer
        f["center_of_mass"] = tracer
        for name in ("reynolds_max", "bond_strain_max"):
            f[name] = np.zeros((f_, n))
        f["a2"] = np.einsum("fpi,fpj->fij", np.nan_to_num(P), np.nan_to_num(P)) / n
        f["a4"] = np.zeros((f_, 3, 3, 3, 3))
        f["contacts"] = np.zeros(f_)
        f["min_gap"] = np.full(f_, np.inf)
        f.attrs["config"] = config
        f.attrs["particle_names"] = json.dumps(names or [f"p{k}" for k in range(n)])
        f.attrs["orbit_aspect_ratio"] = np.asarray(ratios, float)
        f.attrs["flow_rate"] = 1.0
        f.attrs["flow_schedule"] = "[]"
        f.attrs["complete"] = True
        if field is None:
            f.attrs["flow_kind"] = "linear"
            if linear:
                f.attrs["flow_unit_gradient"] = np.asarray(SHEAR)
        else:
            f.attrs["flow_kind"] = "field"
            f.attrs["flow_field"] = json.dumps(field)
    (folder / "scenario.toml").write_text(config)
    return folder


@pytest.fixture
def saved(monkeypatch):
    """Figures that plot_run saves, by file name (whatever way the module draws them). Only the
    names in ``saved.render`` (all when it is None) are rendered and written: drawing is what
    warns, and the rest would only cost time."""

    class Saved(dict):
        render = None

    out = Saved()
    original = Figure.savefig

    def record(self, fname, *args, **kwargs):
        name = Path(fname).name
        out[name] = self
        if out.render is None or name in out.render:
            return original(self, fname, *args, **kwargs)
        Path(fname).touch()

    monkeypatch.setattr(Figure, "savefig", record)
    return out


def plot_strict(folder, saved=None, *render):
    """plot_run with every warning an error, rendering only the files named in ``render``."""
    if saved is not None:
        saved.render = set(render)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        return plot_run(folder)


def data_lines(ax, frames):
    """Lines with one point per frame that are not flat (the data, not a reference)."""
    return [ln for ln in ax.get_lines() if len(ln.get_ydata()) == frames]


def flat_lines(ax, frames):
    """Horizontal reference lines: constant y, and not a data line (one point per frame)."""
    out = []
    for ln in ax.get_lines():
        y = np.asarray(ln.get_ydata(), float)
        if len(y) >= 2 and len(y) != frames and np.all(np.isfinite(y)) and np.ptp(y) == 0:
            out.append(float(y[0]))
    return out


def legend_texts(fig):
    legends = list(fig.legends) + [ax.get_legend() for ax in fig.axes if ax.get_legend() is not None]
    return [t.get_text() for lg in legends for t in lg.get_texts()]


# ----------------------------------------------------------------------------- 1. global state

def test_importing_and_plotting_leave_the_backend_and_pyplot_alone(tmp_path):
    """A notebook's backend (here svg) and its pyplot figures survive importing the module and
    plotting; without pyplot imported, plotting does not import it (a fresh interpreter, so this
    session's own matplotlib state plays no part)."""
    s = np.linspace(0.0, 5.0, 11)
    # No Jeffery curve (no gradient recorded): this test is about state, and scipy costs time.
    write_run(tmp_path / "run", s, jeffery_in_shear_plane(s, 4.0)[:, None], np.full((11, 1), np.inf), ratios=[4.0],
              linear=False)
    script = textwrap.dedent(f"""
        import sys
        import matplotlib
        from openmm_fibre.io.plots import plot_run
        assert matplotlib.rcParams["backend"] == "svg", matplotlib.rcParams["backend"]
        plot_run({str(tmp_path / "run")!r})
        assert "matplotlib.pyplot" not in sys.modules, "plotting imported pyplot"
        assert matplotlib.rcParams["backend"] == "svg", matplotlib.rcParams["backend"]
        import matplotlib.pyplot as plt
        mine = plt.figure()
        plot_run({str(tmp_path / "run")!r})
        assert matplotlib.get_backend() == "svg", matplotlib.get_backend()
        assert plt.get_fignums() == [mine.number], plt.get_fignums()
        print("ok")
    """)
    env = dict(os.environ, MPLBACKEND="svg", PYTHONPATH=str(ROOT))
    r = subprocess.run([sys.executable, "-c", script], env=env, capture_output=True, text=True, timeout=120)
    assert r.returncode == 0 and "ok" in r.stdout, r.stderr[-2000:]


# ----------------------------------------------------------------------------- 2. orbit constant

def test_orbit_constant_of_zero_and_inf_plots_without_warnings(tmp_path, saved):
    """A rod along the vorticity axis keeps C = 0 and one in the shear plane C = inf (eq. 2.4):
    both are drawn on linear axes at their exact places on the bounded C / (1 + C) axis (0 and 1),
    with their initial values as references, and nothing warns."""
    s = np.linspace(0.0, 8.0, 41)
    P = np.stack([np.tile([0.0, 0.0, 1.0], (41, 1)), jeffery_in_shear_plane(s, 5.0)], axis=1)
    C = orbit_constant(P, 5.0)
    assert np.all(C[:, 0] == 0) and np.all(np.isinf(C[:, 1]))
    plot_strict(write_run(tmp_path, s, P, C, ratios=[5.0, 5.0]), saved, "orbit_constant.png")
    fig = saved["orbit_constant.png"]
    assert all(ax.get_yscale() == "linear" for ax in fig.axes)
    top = fig.axes[0]
    drawn = [np.asarray(ln.get_ydata(), float) for ln in data_lines(top, 41)]
    assert len(drawn) == 2
    np.testing.assert_array_equal(drawn[0], 0.0)
    np.testing.assert_array_equal(drawn[1], 1.0)
    assert {0.0, 1.0} <= set(flat_lines(top, 41))
    lo, hi = top.get_ylim()
    assert lo < 0.0 and hi > 1.0  # both ends in view, not on the frame


def test_orbit_constant_variation_is_visible_beside_its_initial_value(tmp_path, saved):
    """A 4 % oscillation of C (a Jeffery orbit whose P_z is modulated by hand) is drawn on a
    linear axis that it fills (not a log axis over several decades), beside a flat reference line
    at its initial value, and nothing warns."""
    s = np.linspace(0.0, 10.0, 201)
    r = 4.0
    # C(g) = C0 (1 + 0.04 sin g), P built so that eq. 2.4 gives exactly that C.
    C_true = 1.5 * (1 + 0.04 * np.sin(s))
    xy = jeffery_in_shear_plane(s, r)[:, :2]
    num = np.sqrt(xy[:, 0] ** 2 / r**2 + xy[:, 1] ** 2)
    P = np.column_stack([xy, num / C_true])
    P /= np.linalg.norm(P, axis=1, keepdims=True)
    np.testing.assert_allclose(orbit_constant(P, r), C_true, rtol=1e-12)
    plot_strict(write_run(tmp_path, s, P[:, None], C_true[:, None], ratios=[r]), saved, "orbit_constant.png")
    fig = saved["orbit_constant.png"]
    assert all(ax.get_yscale() == "linear" for ax in fig.axes)
    shown = False
    for ax in fig.axes:
        lo, hi = ax.get_ylim()
        for ln in data_lines(ax, len(s)):
            y = np.asarray(ln.get_ydata(), float)
            # The variation fills at least half the axis height (readable, not a flat line), and
            # a reference line marks the initial value.
            if np.ptp(y) > 0.5 * (hi - lo) and any(abs(ref - y[0]) <= 1e-12 * max(1, abs(y[0]))
                                                   for ref in flat_lines(ax, len(s))):
                shown = True
    assert shown, "no axis shows the orbit constant's variation"


# ----------------------------------------------------------------------------- 3. Jeffery on top

def test_jeffery_orbit_is_dashed_on_top_of_the_data_with_a_legend(tmp_path, saved):
    """The theory in orientation.png is Jeffery's closed-form orbit (checked against the formula
    here, to 1e-6), dashed, above every data line, and a legend names it and the particles."""
    s = np.linspace(0.0, 12.0, 121)
    r = 6.0
    exact = jeffery_in_shear_plane(s, r)
    # The 'data' lag the theory a little, so the two are different lines.
    data = jeffery_in_shear_plane(0.97 * s, r)
    P = np.stack([data, data], axis=1)
    run = write_run(tmp_path, s, P, orbit_constant(P, r), ratios=[r, r], names=["rod", "twin"])
    plot_strict(run, saved, "orientation.png")
    fig = saved["orientation.png"]
    axes = [ax for ax in fig.axes if ax.get_lines()]
    assert len(axes) == 3
    for c, ax in enumerate(axes):
        lines = ax.get_lines()
        theory = [ln for ln in lines if ln.get_linestyle() == "--"]
        dots = [ln for ln in lines if ln.get_linestyle() == ":"]
        assert len(theory) == 2 and not dots, [ln.get_linestyle() for ln in lines]
        for ln in theory:
            np.testing.assert_allclose(ln.get_ydata(), exact[:, c], atol=1e-6)
        data_z = [ln.get_zorder() for ln in lines if ln not in theory and len(ln.get_ydata()) == len(s)]
        assert len(data_z) == 2 and min(ln.get_zorder() for ln in theory) > max(data_z)
    texts = legend_texts(fig)
    assert any("Jeffery" in t for t in texts), texts
    assert any("rod" in t for t in texts) and any("twin" in t for t in texts), texts


# ----------------------------------------------------------------------------- 4. field walls

def field_run(tmp_path, config, info, tracer):
    s = np.linspace(0.0, 1.0, len(tracer))
    P = np.tile([1.0, 0.0, 0.0], tracer.shape[:2] + (1,))
    return write_run(tmp_path / "run", s, P, np.full(tracer.shape[:2], np.inf), ratios=[3.0] * tracer.shape[1],
                     tracer=tracer, field=info, config=config, linear=False)


def wall_segments(fig):
    ax = fig.axes[0]
    cols = [c for c in ax.collections if isinstance(c, LineCollection)]
    return [np.asarray(p, float) for c in cols for p in c.get_segments()], cols


CHANNEL = """
[flow]
kind = "field"
geometry = "channel"
scale = {scale}
[flow.geometry_options]
length = 4.0
half_width = 1.5
n_x = 6
n_y = 3
"""


def test_channel_walls_are_drawn_around_the_tracers_in_subunit_radii(tmp_path, saved):
    """A run in the shipped periodic channel (geometry = "channel", walls at y = +-1.5, period
    0..4 in FE units, scale 10): tracers.png draws the walls at y = +-15 a from x = 0 to 40 a,
    the periodic ends apart from them, and the tracers in the same units (a), without warnings."""
    scale = 10.0
    t = np.linspace(0.0, 1.0, 21)
    tracer = np.zeros((21, 1, 3))
    tracer[:, 0, 0] = scale * (0.5 + 5.0 * t)  # crosses the period once
    tracer[:, 0, 1] = scale * 0.3
    info = {"field": "channel", "scale": scale, "periodic_x": [0.0, 4.0], "reference": "centreline speed / half-width"}
    plot_strict(field_run(tmp_path, CHANNEL.format(scale=scale), info, tracer), saved, "tracers.png")
    segs, cols = wall_segments(saved["tracers.png"])
    assert len(cols) == 2, "walls and periodic ends"
    pts = np.concatenate(segs)
    walls = [p for p in segs if np.ptp(p[:, 1]) == 0]
    ends = [p for p in segs if np.ptp(p[:, 0]) == 0]
    assert len(walls) + len(ends) == len(segs)
    np.testing.assert_allclose(sorted({float(p[0, 1]) for p in walls}), [-15.0, 15.0], atol=1e-9)
    np.testing.assert_allclose(sorted({float(p[0, 0]) for p in ends}), [0.0, 40.0], atol=1e-9)
    np.testing.assert_allclose([pts[:, 0].min(), pts[:, 0].max()], [0.0, 40.0], atol=1e-9)
    # Each wall covers the whole length.
    for y in (-15.0, 15.0):
        on = [p for p in walls if abs(p[0, 1] - y) < 1e-9]
        assert sum(np.ptp(p[:, 0]) for p in on) == pytest.approx(40.0)
    path = [ln for ln in saved["tracers.png"].axes[0].get_lines() if len(ln.get_xdata()) > 2][0]
    x, y = np.asarray(path.get_xdata(), float), np.asarray(path.get_ydata(), float)
    assert np.nanmin(x) >= 0.0 and np.nanmax(x) <= 40.0 and np.all(np.isnan(y) | np.isclose(y, 3.0))


def test_couette_walls_from_a_field_file_are_the_two_circles(tmp_path, saved):
    """A run whose field is a file (absolute path): the drawn boundary, through the 6-node
    mesh's mid-edge nodes, lies on the circles r = R_i scale and R_o scale (the cylinders of
    the Couette cell), all the way round both."""
    field = stokes.couette_field(n_radial=2, n_theta=12)
    path = write_field(field, tmp_path / "couette.vtu")
    scale = 20.0
    config = f'[flow]\nkind = "field"\nfile = "{path}"\nscale = {scale}\n'
    tracer = np.zeros((5, 1, 3))
    angle = np.linspace(0.0, 1.0, 5)
    tracer[:, 0, :2] = 2.0 * scale * np.column_stack([np.cos(angle), np.sin(angle)])
    info = {"field": "couette", "scale": scale, "periodic_x": None, "reference": "inner wall speed"}
    plot_strict(field_run(tmp_path, config, info, tracer), saved, "tracers.png")
    segs, _ = wall_segments(saved["tracers.png"])
    assert all(len(p) == 3 for p in segs)  # corner, mid-edge node, corner
    r = np.hypot(*np.concatenate(segs).T)
    inner, outer = np.isclose(r, 1.0 * scale, rtol=1e-9), np.isclose(r, 3.717 * scale, rtol=1e-9)
    assert np.all(inner | outer)
    for ring in (inner, outer):
        ang = np.sort(np.arctan2(*np.concatenate(segs)[ring][:, ::-1].T))
        assert np.max(np.diff(np.concatenate([ang, [ang[0] + 2 * np.pi]]))) < 2 * np.pi / 12 + 1e-9


def test_an_unresolvable_field_file_is_said_and_the_tracers_still_drawn(tmp_path, saved):
    """A relative [flow] file that is neither beside the run nor in the working directory: no
    boundary, the title says so, the tracer paths are drawn, and nothing warns or raises."""
    config = '[flow]\nkind = "field"\nfile = "fields/elsewhere.vtu"\nscale = 5.0\n'
    tracer = np.zeros((4, 1, 3))
    tracer[:, 0, 0] = np.arange(4.0)
    info = {"field": "elsewhere", "scale": 5.0, "periodic_x": None, "reference": "unit"}
    plot_strict(field_run(tmp_path, config, info, tracer), saved, "tracers.png")
    fig = saved["tracers.png"]
    segs, cols = wall_segments(fig)
    assert not cols
    assert "boundary not drawn" in fig.axes[0].get_title() and "elsewhere.vtu" in fig.axes[0].get_title()
    assert any(len(ln.get_xdata()) == 4 for ln in fig.axes[0].get_lines())


def test_a_field_file_of_another_run_is_not_drawn(tmp_path, saved):
    """A field file found by a relative path (beside the run) but smaller than where the
    tracers start is not this run's field: its boundary is not drawn."""
    small = stokes.channel_field(length=1.0, half_width=0.5, n_x=2, n_y=2)
    run = tmp_path / "run"
    run.mkdir()
    write_field(small, run / "channel.vtu")
    config = '[flow]\nkind = "field"\nfile = "channel.vtu"\nscale = 10.0\n'
    tracer = np.zeros((3, 1, 3))
    tracer[:, 0, :2] = [25.0, 0.0]  # x = 2.5 field units, beyond the small channel (non-periodic)
    small_info = {"field": "channel", "scale": 10.0, "periodic_x": None, "reference": "unit"}
    plot_strict(field_run(tmp_path, config, small_info, tracer), saved, "tracers.png")
    segs, cols = wall_segments(saved["tracers.png"])
    assert not cols and "boundary not drawn" in saved["tracers.png"].axes[0].get_title()


@pytest.mark.parametrize("name, options", [
    ("couette", {"r_outer": 2.5, "n_radial": 2, "n_theta": 12}),
    ("channel", {"length": 3.0, "n_x": 4, "n_y": 2}),
    ("diverging", {"n_y": 4, "outlet_length": 2.0, "angle": 40.0}),
    ("y4", {"n_x": 3, "n_y": 3}),
])
def test_rebuilt_geometry_boundary_is_the_solved_fields(name, options):
    """For [flow] geometry the plot rebuilds the mesh without solving: its boundary is the
    boundary of the field that flows.stokes solves for the same options (so the two cannot drift
    apart unseen)."""
    solved = stokes.GEOMETRIES[name](**options)
    rebuilt = plots._mesh_of_geometry(name, options)

    def key(points, cells):
        lines = plots._boundary_polylines(points, cells)
        return sorted(tuple(np.round(np.sort(ln, axis=0).ravel(), 9)) for ln in lines)

    assert key(*rebuilt) == key(solved.points, solved.cells)


# ----------------------------------------------------------------------------- 5. no orientation

def test_particles_without_an_orientation_are_left_out_and_said(tmp_path, saved):
    """A rod and a one-subunit sphere (NaN orientation and orbit constant): the sphere is not
    drawn in any orientation plot, the titles say one particle was left out, nothing warns."""
    s = np.linspace(0.0, 6.0, 31)
    r = 5.0
    rod = jeffery_in_shear_plane(s, r)
    rod[:, 2] = 0.3
    rod /= np.linalg.norm(rod, axis=1, keepdims=True)
    P = np.stack([rod, np.full_like(rod, np.nan)], axis=1)
    C = np.column_stack([orbit_constant(rod, r), np.full(31, np.nan)])
    plot_strict(write_run(tmp_path, s, P, C, ratios=[r, np.nan], names=["rod", "sphere"]))
    for name in ("orientation.png", "orbit.png", "orbit_constant.png"):
        fig = saved[name]
        for ax in fig.axes:
            for ln in ax.get_lines():
                y = np.asarray(ln.get_ydata(), float)
                assert np.any(np.isfinite(y)), f"{name}: an all-NaN line is drawn"
        titles = " ".join(ax.get_title() for ax in fig.axes)
        assert "1 without an orientation left out" in titles, (name, titles)
        assert not any("sphere" in t for t in legend_texts(fig)), name
        assert any("rod" in t for t in legend_texts(fig)), name


def test_a_run_with_no_orientation_at_all_says_so(tmp_path, saved):
    """Only one-subunit spheres: every orientation plot is written, empty, saying that no
    particle has an orientation, and nothing warns."""
    s = np.linspace(0.0, 2.0, 11)
    P = np.full((11, 2, 3), np.nan)
    paths = plot_strict(write_run(tmp_path, s, P, np.full((11, 2), np.nan), ratios=[np.nan, np.nan],
                                  names=["ball", "ball"]))
    assert {p.name for p in paths} >= {"orientation.png", "orbit.png", "orbit_constant.png"}
    for name in ("orientation.png", "orbit.png", "orbit_constant.png"):
        fig = saved[name]
        said = [ax.get_title() for ax in fig.axes] + [t.get_text() for ax in fig.axes for t in ax.texts]
        assert any("no particle has an orientation" in t for t in said), (name, said)


# ----------------------------------------------------------------------------- a real run

def test_a_real_rod_along_the_vorticity_axis_plots_cleanly(tmp_path, saved):
    """End to end: a rigid rod started along the vorticity axis in simple shear (a fixed point
    of Jeffery's equation, C = 0 to rounding) is simulated and plotted with warnings as errors;
    its orbit constant sits at 0 on the bounded axis and orientation.png draws Jeffery on top."""
    from openmm_fibre.runner import run_scenario
    from openmm_fibre.scenario import parse_scenario

    text = textwrap.dedent("""
        [fluid]
        viscosity = 5.0
        [flow]
        kind = "shear"
        [integrator]
        kind = "overdamped"
        dt = 1e-3
        strain = 0.5
        [output]
        interval = 0.1
        [engine]
        name = "reference"
        [[particles]]
        species = "square_rod"
        levels = 6
        orientation = [0.0, 0.0, 1.0]
    """)
    run_scenario(parse_scenario(text, base=tmp_path), tmp_path / "run", plots=False, progress=False)
    paths = plot_strict(tmp_path / "run")
    assert all(p.is_file() and p.stat().st_size > 0 for p in paths)
    top = saved["orbit_constant.png"].axes[0]
    (line,) = data_lines(top, 6)
    assert np.max(np.abs(line.get_ydata())) < 1e-9
    assert any("Jeffery" in t for t in legend_texts(saved["orientation.png"]))
