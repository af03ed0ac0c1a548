"""Particles in tabulated 2D fields: the spline both engines share, exact limits, engine and platform
agreement, and the domain rules (start outside, leaving, periodic re-entry)."""

import numpy as np
import openmm as mm
import pytest
import skfem

from openmm_fibre.particles.builders import BUILDERS
from openmm_fibre.flows.field import FlowField, MeshSampler
from openmm_fibre.flows.fieldflow import FieldDomainError, FieldFlow, GridSpline
from openmm_fibre.flows.linear import LinearFlow, SimpleShear
from openmm_fibre.engines.simulation import FibreSimulation
from openmm_fibre.particles.species import Species


def square_field(fn, lo=(-1.0, -1.0), hi=(1.0, 1.0), n=21, periodic_x=None, order=2, name="square"):
    """A field given by ``fn(x, y) -> (vx, vy)`` sampled at the nodes of a structured mesh."""
    m = skfem.MeshTri.init_tensor(np.linspace(lo[0], hi[0], n), np.linspace(lo[1], hi[1], n))
    if order == 2:
        pts = m.p.T
        e = m.facets.T
        mid = 0.5 * (pts[e[:, 0]] + pts[e[:, 1]])
        allp = np.vstack([pts, mid])
        t2f = m.t2f.T  # facets of each triangle
        # VTK order: edges (0,1), (1,2), (2,0); skfem's t2f lists facets (0,1), (1,2), (0,2).
        cells = np.column_stack([m.t.T, len(pts) + t2f[:, 0], len(pts) + t2f[:, 1], len(pts) + t2f[:, 2]])
    else:
        allp, cells = m.p.T, m.t.T
    vx, vy = fn(allp[:, 0], allp[:, 1])
    return FlowField(allp, cells, np.column_stack([vx, vy]), name=name, periodic_x=periodic_x)


def test_grid_spline_is_openmms_continuous2d_function():
    """The NumPy spline (reference engine) and OpenMM's Continuous2DFunction are the same function."""
    x = np.linspace(-1, 2, 17)
    y = np.linspace(0, 5, 23)
    X, Y = np.meshgrid(x, y, indexing="ij")
    F = np.sin(2 * X) * np.cos(Y) + X * Y**2
    g = GridSpline(x, y, F)
    rng = np.random.default_rng(3)
    p = np.column_stack([rng.uniform(-1, 2, 200), rng.uniform(0, 5, 200), np.zeros(200)])
    system = mm.System()
    for _ in p:
        system.addParticle(1.0)
    integ = mm.CustomIntegrator(0.1)
    integ.addTabulatedFunction("f", g.openmm_function())
    integ.addPerDofVariable("u", 0)
    integ.addComputePerDof("u", "f(_x(x), _y(x))")
    ctx = mm.Context(system, integ, mm.Platform.getPlatformByName("Reference"))
    ctx.setPositions(p)
    integ.step(1)
    omm = np.array(integ.getPerDofVariableByName("u"))[:, 0]
    assert np.allclose(g(p[:, 0], p[:, 1]), omm, rtol=0, atol=1e-12)
    # Exact limits: node values are reproduced, and a linear function everywhere.
    assert np.allclose(g(X.ravel(), Y.ravel()), F.ravel(), atol=1e-12)
    lin = GridSpline(x, y, 2 * X - 3 * Y + 1)
    assert np.allclose(lin(p[:, 0], p[:, 1]), 2 * p[:, 0] - 3 * p[:, 1] + 1, atol=1e-12)


def test_mesh_sampler_reproduces_quadratics_on_p2():
    """6-node elements hold quadratic fields exactly (value and gradient); outside is NaN, not 0."""
    f = square_field(lambda x, y: (y**2 - x * y, 2 * x**2), order=2)
    s = MeshSampler(f)
    rng = np.random.default_rng(0)
    q = rng.uniform(-0.99, 0.99, (500, 2))
    v, g = s.evaluate(q)
    assert np.allclose(v[:, 0], q[:, 1] ** 2 - q[:, 0] * q[:, 1], atol=1e-12)
    assert np.allclose(v[:, 1], 2 * q[:, 0] ** 2, atol=1e-12)
    assert np.allclose(g[:, 0, 0], -q[:, 1], atol=1e-10) and np.allclose(g[:, 0, 1], 2 * q[:, 1] - q[:, 0], atol=1e-10)
    assert np.allclose(g[:, 1, 0], 4 * q[:, 0], atol=1e-10) and np.allclose(g[:, 1, 1], 0, atol=1e-10)
    out = s.velocity([[1.5, 0.0], [0.0, -1.2]])
    assert np.all(np.isnan(out))


def test_shear_field_reproduces_linear_flow():
    """Exact limit: a field that *is* simple shear moves a rod as LinearFlow shear does (the spline
    holds a linear field exactly, up to rounding), on both engines."""
    field = square_field(lambda x, y: (y, 0 * y), order=1)
    rod = BUILDERS["square_rod"](levels=4, E=2000.0, G=2000.0).oriented([1, 1, 0.3]).centred_at([0, 0, 0])
    flow = FieldFlow(field, scale=40.0)  # domain +-40 subunit radii; the rod is ~18 long
    assert flow.rate == pytest.approx(1.0)
    ref = FibreSimulation([rod], SimpleShear(1.0), 5.0, 1e-3, "overdamped", engine="reference")
    ref.step(300)
    for engine, platform in (("reference", None), ("openmm", "Reference")):
        kw = {"platform": platform} if platform else {}
        sim = FibreSimulation([rod], flow, 5.0, 1e-3, "overdamped", engine=engine, **kw)
        sim.step(300)
        assert np.allclose(sim.state()[0], ref.state()[0], rtol=0, atol=1e-9), engine


def _couette_like_field():
    """A smooth swirling quadratic field on a square (exactly representable on 6-node elements)."""
    return square_field(lambda x, y: (-y * (1.5 - 0.3 * x), x * (1.2 + 0.2 * y)), n=17, order=2, name="swirl")


@pytest.mark.parametrize("scheme", ["overdamped", "exponential"])
def test_engines_and_platforms_agree_in_a_field(scheme):
    """The NumPy engine and OpenMM (Reference, CPU, OpenCL) integrate the same tabulated field."""
    flow = FieldFlow(_couette_like_field(), scale=100.0)
    rod = BUILDERS["square_rod"](levels=5, E=3000.0, G=3000.0).oriented([1, 0.4, 0.2]).centred_at([30.0, 10.0, 0.0])
    rod = rod.with_mass(0.05)
    n = 200
    ref = FibreSimulation([rod], flow, 2.0, 5e-4, scheme, engine="reference")
    ref.step(n)
    x_ref = ref.state()[0]
    names = [mm.Platform.getPlatform(i).getName() for i in range(mm.Platform.getNumPlatforms())]
    for platform, tol in (("Reference", 1e-10), ("CPU", 1e-10), ("OpenCL", 1e-6)):
        if platform not in names:
            continue
        sim = FibreSimulation([rod], flow, 2.0, 5e-4, scheme, engine="openmm", platform=platform)
        sim.step(n)
        moved = np.abs(x_ref - rod.positions).max()
        assert moved > 1.0
        assert np.abs(sim.state()[0] - x_ref).max() <= tol * np.abs(x_ref).max(), platform


def test_reference_engine_refuses_to_leave_the_grid():
    flow = FieldFlow(square_field(lambda x, y: (1.0 + 0 * x, 0 * y), order=1), scale=10.0, margin=0.1)
    one = Species("one", [[9.0, 0.0, 0.0]], np.zeros((0, 2), int), [], [])
    sim = FibreSimulation([one], flow, 1.0, 1e-2, "overdamped", engine="reference")
    with pytest.raises(FieldDomainError, match="outside the tabulated flow field"):
        sim.step(1000)


def test_periodic_field_wraps_x():
    """A field periodic in x gives the same velocity one period downstream, on both engines, and the
    trajectory stays unwrapped (continuous)."""
    field = square_field(lambda x, y: (y**4, 0 * y), lo=(0.0, 0.0), hi=(1.0, 1.0), n=21, periodic_x=(0.0, 1.0))
    flow = FieldFlow(field, scale=50.0)
    x = np.array([[10.0, 30.0, 0.0], [60.0, 30.0, 0.0], [110.0, 30.0, 0.0]])
    u = flow.velocity(x)
    assert np.allclose(u[0], u[1]) and np.allclose(u[0], u[2])
    assert flow.velocity(x)[0, 0] == pytest.approx(flow.velocity_scale * 0.6**4, rel=2e-4)
    one = Species("one", [[45.0, 30.0, 0.0]], np.zeros((0, 2), int), [], [])
    for engine in ("reference", "openmm"):
        sim = FibreSimulation([one], flow, 1.0, 1e-2, "overdamped", engine=engine,
                              **({"platform": "Reference"} if engine == "openmm" else {}))
        t_step = 1e-2 / abs(flow.rate)
        n = int(round(30.0 / (flow.velocity_scale * 0.6**4) / t_step))
        sim.step(n)
        xe = sim.state()[0][0]
        assert xe[0] > 50.0  # crossed the period boundary without a jump back
        assert xe[0] == pytest.approx(45.0 + n * t_step * flow.velocity_scale * 0.6**4, rel=1e-3)


@pytest.mark.parametrize("engine", ["reference", "openmm"])
def test_heun_is_second_order_on_a_circle(engine):
    """Overdamped schemes on a rigid rotation v = (-y, x): Euler's radius grows by (dt^2/2) per
    step (first order per revolution, as the exact amplification sqrt(1 + dt^2) says); Heun's
    error per revolution falls as dt^3 (its amplification is sqrt(1 + dt^4/4))."""
    K = np.array([[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 0.0]])
    one = Species("one", [[10.0, 0.0, 0.0]], np.zeros((0, 2), int), [], [])
    kw = {"platform": "Reference"} if engine == "openmm" else {}
    for scheme, exact in (("overdamped", lambda dt: (1 + dt * dt) ** 0.5), ("heun", lambda dt: (1 + dt**4 / 4) ** 0.5)):
        for dt in (2 * np.pi / 200, 2 * np.pi / 400):
            sim = FibreSimulation([one], LinearFlow(K), 1.0, dt, scheme, engine=engine, **kw)
            sim.step(int(round(2 * np.pi / dt)))
            r = np.linalg.norm(sim.state()[0][0, :2]) / 10.0
            assert r == pytest.approx(exact(dt) ** round(2 * np.pi / dt), rel=1e-12), (scheme, dt)


def test_director_model_follows_jeffery_in_a_linear_field():
    """Exact limit: in a field that is simple shear, the director model is Jeffery's orbit (the
    independent closed-form integration in theory.integrate_jeffery), and its centre moves along
    the streamline at the local speed."""
    from openmm_fibre.analysis.director import director_path
    from openmm_fibre.analysis.theory import integrate_jeffery

    field = square_field(lambda x, y: (y, 0 * y), lo=(-2.0, -2.0), hi=(2.0, 2.0), n=9, order=2)
    flow = FieldFlow(field, scale=100.0)
    p0 = np.array([0.3, 0.8, 0.5])
    d = director_path(flow, [-150.0, 30.0, 0.0], p0, 8.0, 5.0, n_out=41)
    assert d["ended"] is None
    _, P = integrate_jeffery(p0, 8.0, [[0, 1, 0], [0, 0, 0], [0, 0, 0]], 5.0, t_eval=d["strain"])
    assert np.abs(d["orientation"] - P).max() < 1e-7
    assert np.allclose(d["position"][:, 0], -150.0 + 30.0 * d["strain"], atol=1e-6)
    assert np.allclose(d["position"][:, 1], 30.0, atol=1e-9)
    # Carried out of the mesh (x = 200 is reached at strain 350/30): it says so and stops.
    d = director_path(flow, [150.0, 30.0, 0.0], p0, 8.0, 5.0, n_out=41)
    assert d["ended"] and "left the mesh" in d["ended"]
    assert d["position"][-1, 0] <= 200.0
