"""The finite-element flow fields against closed-form flows, conservation and convergence order."""

import inspect

import numpy as np
import pytest

from openmm_fibre.flows.field import FieldError, MeshSampler
from openmm_fibre.flows.stokes import (GEOMETRIES, channel_field, couette_field, diverging_field, solve_stokes,
                                 triangle_mesh, y4_channel_field)

R_I, R_O = 1.0, 3.717


def couette_exact(points, r_inner=R_I, r_outer=R_O, omega=1.0):
    """Circular Couette flow, v_theta = omega R_i^2 (R_o^2 / r - r) / (R_o^2 - R_i^2)."""
    r = np.hypot(points[:, 0], points[:, 1])
    vt = omega * r_inner ** 2 * (r_outer ** 2 / r - r) / (r_outer ** 2 - r_inner ** 2)
    return np.stack([-vt * points[:, 1] / r, vt * points[:, 0] / r], axis=1)


@pytest.fixture(scope="module")
def couette():
    return couette_field()


@pytest.fixture(scope="module")
def diverging():
    return diverging_field()


# ----------------------------------------------------------------------------- Couette

def test_couette_default_mesh_matches_exact_solution(couette):
    """Closed-form circular Couette flow at every node, to 1e-3 of the inner wall speed."""
    exact = couette_exact(couette.points)
    err = np.linalg.norm(couette.velocity - exact, axis=1)
    speed = np.linalg.norm(exact, axis=1)
    assert err.max() / (1.0 * R_I) <= 1e-3
    assert (err / np.where(speed > 0.05, speed, np.inf)).max() <= 1e-3
    # Measured: 2.1e-7 absolute, 9e-7 relative; catch a loss of order long before the 1e-3 goal.
    assert err.max() < 1e-5
    assert couette.order == 2 and couette.reference_rate == 1.0


def test_couette_mesh_is_isoparametric_on_both_circles(couette):
    """Every node on a wall, mid-edge ones included, lies on the exact circle."""
    r = np.hypot(*couette.points.T)
    on_wall = (np.abs(r - R_I) < 1e-3) | (np.abs(r - R_O) < 1e-3)
    assert np.allclose(r[on_wall], np.where(r[on_wall] < 2, R_I, R_O), atol=1e-13, rtol=0)
    mids = np.unique(couette.cells[:, 3:])
    assert np.count_nonzero(np.abs(r[mids] - R_I) < 1e-13) == 96  # one per inner-wall edge


def test_couette_converges_at_p2_isoparametric_order():
    """Max nodal error vs h on log-polar meshes: slope >= 3 (P2, curved boundary exact to O(h^3))."""
    n = np.array([4, 8, 16])
    errors = []
    for k in n:
        f = couette_field(n_radial=int(k), n_theta=int(4 * k))
        errors.append(np.abs(f.velocity - couette_exact(f.points)).max())
    slope = np.polyfit(np.log(1.0 / n), np.log(errors), 1)[0]
    # Measured ~3.9 (nodal superconvergence of Taylor-Hood on this smooth mapped mesh).
    assert slope >= 3.0, (errors, slope)


def test_couette_navier_stokes_keeps_the_exact_velocity():
    """Couette flow solves the Navier-Stokes equations too (inertia balanced by pressure)."""
    f = couette_field(n_radial=12, n_theta=48, reynolds=10.0)
    err = np.abs(f.velocity - couette_exact(f.points)).max()
    assert err < 1e-3
    assert f.metadata["reynolds"] == 10.0


def test_couette_rejects_bad_radii():
    with pytest.raises(FieldError, match="r_outer must exceed r_inner"):
        couette_field(r_outer=0.5)
    with pytest.raises(FieldError, match="n_theta"):
        couette_field(n_theta=2)


# ----------------------------------------------------------------------------- channels

def test_channel_is_exact_poiseuille():
    """P2 contains the exact (quadratic) Poiseuille profile."""
    f = channel_field()
    x, y = f.points.T
    assert np.abs(f.velocity[:, 0] - (1 - y ** 2)).max() < 1e-8
    assert np.abs(f.velocity[:, 1]).max() < 1e-8
    assert f.periodic_x == (0.0, 4.0) and f.reference_rate == 1.0
    assert channel_field(periodic=False).periodic_x is None


def _jittered_delaunay(length, half_width, n_x, n_y, seed=1):
    from scipy.spatial import Delaunay

    rng = np.random.default_rng(seed)
    X, Y = np.meshgrid(np.linspace(0, length, n_x + 1), np.linspace(-half_width, half_width, n_y + 1),
                       indexing="ij")
    X, Y = X.copy(), Y.copy()
    hx, hy = length / n_x, 2 * half_width / n_y
    inside_x = (X > 0) & (X < length)
    inside_y = np.abs(Y) < half_width
    X[inside_x] += rng.uniform(-0.3, 0.3, inside_x.sum()) * hx  # boundary nodes slide along it
    Y[inside_y] += rng.uniform(-0.3, 0.3, inside_y.sum()) * hy
    pts = np.stack([X.ravel(), Y.ravel()], axis=1)
    return pts, Delaunay(pts).simplices


def test_solver_on_an_unstructured_mesh_gives_poiseuille():
    """Any conforming mesh works: a Delaunay triangulation of jittered points, velocity and pressure."""
    length, w = 4.0, 1.0
    pts, tri = _jittered_delaunay(length, w, 24, 8)
    tol = 1e-9
    mesh = triangle_mesh(pts, tri, boundaries={
        "inlet": lambda x: x[0] < tol,
        "outlet": lambda x: x[0] > length - tol,
        "wall": lambda x: np.abs(np.abs(x[1]) - w) < tol,
    })
    sol = solve_stokes(mesh, {"inlet": lambda x: np.stack([1 - x[1] ** 2, 0 * x[1]]), "wall": (0.0, 0.0)})
    x, y = sol.points.T
    assert len(sol.points) > len(pts)  # P2 nodes added on the edges
    assert np.abs(sol.velocity[:, 0] - (1 - y ** 2)).max() < 1e-8
    assert np.abs(sol.velocity[:, 1]).max() < 1e-8
    # -lap v + grad p = 0 with p = 0 at the do-nothing outlet: p = 2 (L - x) / w^2.
    assert np.abs(sol.pressure - 2 * (length - x)).max() < 1e-8


def test_diverging_inlet_is_poiseuille(diverging):
    x, y = diverging.points.T
    inlet = x == 0.0
    assert inlet.sum() == 2 * 32 + 1
    assert np.abs(diverging.velocity[inlet, 0] - (1 - y[inlet] ** 2)).max() < 1e-14
    assert np.abs(diverging.velocity[inlet, 1]).max() < 1e-14


def _flux(sampler, x, half):
    g, wg = np.polynomial.legendre.leggauss(6)
    edges = np.linspace(-half, half, 401)
    a, b = edges[:-1, None], edges[1:, None]
    y = (0.5 * (a + b) + 0.5 * (b - a) * g).ravel()
    w = (0.5 * (b - a) * wg).ravel()
    v = sampler.velocity(np.stack([np.full_like(y, x), y], axis=1))
    assert not np.isnan(v).any()
    return w @ v[:, 0]


def test_diverging_conserves_the_flux(diverging):
    """Mass conservation: the flux across every cross-section is the inlet's 4/3 w."""
    m = diverging.metadata
    s = MeshSampler(diverging)
    tan = np.tan(np.radians(m["angle_deg"]))
    for x in [0.5, 1.0, 1.6, 3.0, 8.0, 15.0, 20.0, 30.0, m["x_outlet"] - 1e-9]:
        half = np.clip(x * tan, m["half_width"], m["outlet_half_width"])
        q = _flux(s, x, half)
        assert abs(q / (4.0 / 3.0) - 1) < 1e-3, (x, q)


def test_diverging_geometry_and_symmetry(diverging):
    """Wedge apex at the origin; thesis start points inside; the field is mirror-symmetric in y."""
    m = diverging.metadata
    assert m["x_diverge"] == pytest.approx(np.sqrt(3.0))
    assert m["x_diverge_end"] == pytest.approx(10 * np.sqrt(3.0))
    assert m["x_outlet"] == pytest.approx(10 * np.sqrt(3.0) + 30.0)
    (x0, y0), (x1, y1) = diverging.bounds
    assert (x0, y1, y0) == pytest.approx((0.0, 10.0, -10.0))
    s = MeshSampler(diverging)
    start = np.array([[1.732, 0.464], [1.732, 0.0]])
    assert np.degrees(np.arctan2(start[0, 1], start[0, 0])) == pytest.approx(15.0, abs=0.01)
    assert s.contains(start).all()
    rng = np.random.default_rng(3)
    x = rng.uniform(0, m["x_outlet"], 2000)
    y = rng.uniform(-0.99, 0.99, 2000) * np.clip(x * np.tan(np.radians(30)), 1, 10)
    v = s.velocity(np.stack([x, y], 1))
    vm = s.velocity(np.stack([x, -y], 1))
    assert np.abs(v[:, 0] - vm[:, 0]).max() < 1e-10 and np.abs(v[:, 1] + vm[:, 1]).max() < 1e-10
    # Fluid slows as the channel widens: Poiseuille again at the outlet, with the same flux 4/3
    # over ten times the width, so a centreline speed of 1/10.
    c = s.velocity([[m["x_outlet"] - 1, 0.0]])[0, 0]
    assert c == pytest.approx(0.1, rel=1e-4)


@pytest.mark.slow
def test_diverging_default_mesh_error_by_refinement(diverging):
    """Default mesh against a twice-finer one: < 3e-4 of the inlet speed away from the wall corner."""
    fine = MeshSampler(diverging_field(n_y=64))
    s = MeshSampler(diverging)
    X, F = np.meshgrid(np.linspace(0, 47.3, 1200), np.linspace(-0.99, 0.99, 201), indexing="ij")
    P = np.stack([X.ravel(), (F * np.clip(X * np.tan(np.radians(30)), 1, 10)).ravel()], 1)
    far = np.hypot(P[:, 0] - np.sqrt(3), np.abs(P[:, 1]) - 1) > 0.2
    d = np.linalg.norm(s.velocity(P[far]) - fine.velocity(P[far]), axis=1)
    assert np.nanmax(d) < 3e-4


# ----------------------------------------------------------------------------- y^4 and the API

def test_y4_field_interpolates_the_profile():
    f = y4_channel_field()
    assert np.array_equal(f.velocity[:, 0], f.points[:, 1] ** 4)
    assert f.periodic_x == (0.0, 1.0) and f.reference_rate == 4.0
    P = np.random.default_rng(0).random((5000, 2))
    v = MeshSampler(f).velocity(P)
    # Quadratic interpolation error bound 24 h^3 / (72 sqrt 3) with h = 1/32.
    assert np.abs(v[:, 0] - P[:, 1] ** 4).max() < 24 / 32 ** 3 / (72 * np.sqrt(3)) * 1.01
    assert np.all(v[:, 1] == 0)


@pytest.mark.parametrize("name", sorted(GEOMETRIES))
def test_geometry_keywords_are_cli_ready(name):
    """Every argument keyword-only with a float/int/bool default, and documented."""
    fn = GEOMETRIES[name]
    doc = inspect.getdoc(fn)
    for p in inspect.signature(fn).parameters.values():
        assert p.kind is p.KEYWORD_ONLY and p.default is not p.empty, p
        assert type(p.default) in (float, int, bool), p
        assert f"\n{p.name} : {type(p.default).__name__}\n" in doc, p.name
