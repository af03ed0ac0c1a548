"""Lubrication between particles and Lees-Edwards cells, checked against independent results:
the two-body equation of motion solved by scipy, the squeeze-force formula written out in NumPy,
explicit periodic images in free space, and time reversal of Stokes flow."""

import copy

import numpy as np
import openmm as mm
import pytest
from scipy.integrate import solve_ivp

from openmm_fibre.particles import builders
from openmm_fibre.particles.layout import SubunitLayout
from openmm_fibre.flows.cell import PeriodicCell
from openmm_fibre.flows.linear import PlanarExtension, SimpleShear
from openmm_fibre.interactions.pairs import Interactions, contact_statistics, lubrication_force, lubrication_matrix
from openmm_fibre.runner import run_scenario
from openmm_fibre.scenario import ScenarioError, parse_scenario
from openmm_fibre.engines.simulation import FibreSimulation
from openmm_fibre.particles.species import Species, combine
from openmm_fibre.engines.stability import TimeStepError, max_stiffness_eigenvalue, stable_time_step
from openmm_fibre.particles.suspension import random_suspension

PLATFORMS = [mm.Platform.getPlatform(i).getName() for i in range(mm.Platform.getNumPlatforms())]
needs_opencl = pytest.mark.skipif("OpenCL" not in PLATFORMS, reason="no OpenCL platform (install PoCL)")

ETA, L_LUB, EPS = 2.0, 0.5, 1e-3
H0, STRAIN = 2.6, 0.6


def sphere(mass=0.01):
    return Species("sphere", np.zeros((1, 3)), np.zeros((0, 2), int), np.zeros(0), np.zeros(0), mass=mass)


def squeeze(h):
    gap = h - 2.0
    return 3 * np.pi * ETA / max(gap, EPS) if gap <= L_LUB else 0.0


def exact_gap(scheme, mass):
    """Centre distance h(strain) of two spheres on the compression axis of planar extension,
    solved here from the two-body equations: overdamped  dh/dt = -h zeta / (zeta + 2 c(h));
    inertial  dh/dt = w,  m dw/dt = -zeta (w + h) - 2 c(h) w,  w(0) = -h(0)."""
    zeta = 6 * np.pi * ETA
    if scheme in ("overdamped", "heun"):
        sol = solve_ivp(lambda t, y: [-y[0] * zeta / (zeta + 2 * squeeze(y[0]))], (0, STRAIN), [H0],
                        rtol=1e-11, atol=1e-13, dense_output=True, max_step=1e-3)
    else:
        sol = solve_ivp(lambda t, y: [y[1], (-zeta * (y[1] + y[0]) - 2 * squeeze(y[0]) * y[1]) / mass],
                        (0, STRAIN), [H0, -H0], rtol=1e-11, atol=1e-13, dense_output=True, max_step=1e-4,
                        method="Radau")
    return lambda s: sol.sol(s)[0]


TWO_BODY = [("reference", None, "overdamped"), ("reference", None, "heun"), ("reference", None, "exponential"),
            ("openmm", "Reference", "overdamped"), ("openmm", "Reference", "heun"),
            ("openmm", "Reference", "exponential"), ("openmm", "CPU", "overdamped"),
            pytest.param("openmm", "OpenCL", "heun", marks=needs_opencl),
            pytest.param("openmm", "OpenCL", "exponential", marks=needs_opencl)]


@pytest.mark.parametrize("engine,platform,scheme", TWO_BODY)
def test_two_spheres_squeezed_on_the_compression_axis_follow_the_two_body_equation(engine, platform, scheme):
    mass = 0.01
    exact = exact_gap(scheme, mass)
    parts = [sphere(mass).centred_at([0, H0 / 2, 0]), sphere(mass).centred_at([0, -H0 / 2, 0])]
    kw = {"engine": engine, "interactions": Interactions(lubrication=True, cutoff=L_LUB, contact_gap=EPS)}
    if platform:
        kw.update(platform=platform, precision="double" if platform == "OpenCL" else None)
    dt = 2e-4 if scheme == "heun" else 1e-4
    sim = FibreSimulation(parts, PlanarExtension(), ETA, dt, scheme, **kw)
    worst = 0.0
    for k in range(6):
        sim.run_to(STRAIN * (k + 1) / 6)
        x = sim.state()[0]
        h, he = x[0, 1] - x[1, 1], exact(sim.strain)
        worst = max(worst, abs(h - he) / (he - 2.0))
    assert 0.1 < he - 2.0 < 0.2    # the gap closed from 0.6 to 0.19 under lubrication (no contact)
    assert worst < 1e-3            # relative to the gap


def _plugin_context(x, v, bodies, platform, precision=None, cell=None, shear=0.0, gradient=None, form="thesis"):
    n = len(x)
    layout = SubunitLayout.free_spheres(bodies)
    inter = Interactions(lubrication=True, cutoff=L_LUB, contact_gap=0.01, contact_floor=0.01, form=form)
    flow = None
    if gradient is not None:
        flow = SimpleShear()
    system = mm.System()
    for _ in range(n):
        system.addParticle(1.0)
    if cell is not None:
        a, b, c = cell.box_vectors(shear)
        system.setDefaultPeriodicBoxVectors(*(mm.Vec3(*r) for r in (a, b, c)))
    system.addForce(lubrication_force(layout, inter, ETA, flow=flow, periodic=cell is not None))
    system = mm.XmlSerializer.deserialize(mm.XmlSerializer.serialize(copy.deepcopy(system)))
    props = {"Precision": precision} if precision else {}
    ctx = mm.Context(system, mm.VerletIntegrator(1e-3), mm.Platform.getPlatformByName(platform), props)
    ctx.setPositions(x)
    ctx.setVelocities(v)
    if gradient is not None:
        ctx.setParameter("lubrication_flow_rate", gradient)
    return ctx, inter


def _forces(ctx):
    return ctx.getState(getForces=True).getForces(asNumpy=True).value_in_unit(mm.unit.kilojoule_per_mole / mm.unit.nanometer)


@pytest.mark.parametrize("platform", ["Reference", "CPU", pytest.param("OpenCL", marks=needs_opencl)])
def test_squeeze_force_acts_within_the_cutoff_only_and_never_inside_a_particle(platform):
    # Pairs along x with gaps just inside and just outside L_lub, one pair of a single particle at
    # a small gap, and one pair below the floor gap 0.01 (resistance held at its value there).
    gaps = [L_LUB * (1 - 1e-6), L_LUB * (1 + 1e-6), 0.05, 0.001]
    bodies = [0, 1, 2, 3, 4, 4, 5, 6]
    x = np.array([[0, 10 * k, 0] for k in range(4) for _ in range(2)], float)
    for k, g in enumerate(gaps):
        x[2 * k + 1, 0] = 2.0 + g
    v = np.zeros_like(x)
    v[1::2, 0] = -0.7                      # every second sphere approaches its partner
    ctx, _ = _plugin_context(x, v, bodies, platform, "double" if platform == "OpenCL" else None)
    F = _forces(ctx)
    expected = np.zeros_like(x)
    for k, (g, same) in enumerate(zip(gaps, [False, False, True, False])):
        if g <= L_LUB and not same:
            c = 3 * np.pi * ETA / max(g, 0.01)
            expected[2 * k + 1, 0] = -c * (-0.7)      # resists the approach
            expected[2 * k, 0] = c * (-0.7)
    assert np.allclose(F, expected, rtol=1e-10, atol=1e-12)
    assert F[2, 0] == 0 and F[4, 0] == 0 and F[5, 0] == 0


def _random_dense(n=90, seed=4):
    rng = np.random.default_rng(seed)
    cell = PeriodicCell((8.0, 9.0, 8.5))
    x = rng.uniform(0, 1, (n, 3)) * cell.edges
    v = rng.normal(size=(n, 3))
    return cell, x, v, np.arange(n) // 3


@pytest.mark.parametrize("form", ["thesis", "shifted"])
def test_plugin_force_equals_the_numpy_formula_on_every_platform_in_a_sheared_cell(form):
    """Lees-Edwards images (tilted box), velocities relative to shear: plugin forces on Reference,
    CPU and OpenCL against lubrication_matrix's F = -L v + g, written independently in NumPy."""
    cell, x, w, bodies = _random_dense()
    shear, rate = 0.37, -0.8
    inter = Interactions(lubrication=True, cutoff=L_LUB, contact_gap=0.01, contact_floor=0.01, form=form)
    G = rate * SimpleShear().unit_gradient
    # The plugin reads w as velocities relative to the flow; in NumPy's terms v = w + G x.
    v = w + x @ G.T
    L, g = lubrication_matrix(x, bodies, np.ones(len(x)), ETA, inter, cell, shear, G)
    expected = (-(L @ v.ravel()) + g).reshape(-1, 3)
    assert np.count_nonzero(np.abs(expected).sum(axis=1)) > 30
    scale = np.abs(expected).max()
    runs = [("Reference", None, 1e-10), ("CPU", None, 1e-10)]
    if "OpenCL" in PLATFORMS:
        runs += [("OpenCL", "double", 1e-10), ("OpenCL", "single", 1e-5)]
    for platform, precision, tol in runs:
        ctx, _ = _plugin_context(x, w, bodies, platform, precision, cell, shear, gradient=rate, form=form)
        err = np.abs(_forces(ctx) - expected).max() / scale
        assert err < tol, (platform, precision, err)


def _run_pair(parts, cell, engine, platform, inter, frames=10, scheme="overdamped"):
    kw = {"engine": engine, "interactions": inter, "cell": cell}
    if platform:
        kw.update(platform=platform, precision="double" if platform == "OpenCL" else None)
    sim = FibreSimulation(parts, SimpleShear(), 1.0, 2e-3, scheme, **kw)
    out = []
    for k in range(frames):
        sim.run_to(0.2 * (k + 1))
        x, v = sim.state()
        out.append((x, v, sim.engine.shear))
    return out


LE_RUNS = [("reference", None), ("openmm", "Reference"), ("openmm", "CPU"),
           pytest.param("openmm", "OpenCL", marks=needs_opencl)]


SCHEMES_ACROSS = [("overdamped", False), ("heun", False), ("heun", True)]


@pytest.mark.parametrize("scheme,resolve", SCHEMES_ACROSS)
@pytest.mark.parametrize("engine,platform", LE_RUNS)
def test_pair_forces_across_the_sheared_boundary_equal_those_with_the_explicit_image(engine, platform, scheme, resolve):
    """Euler, Heun (whose predictor sees the images the flow has moved on within the step) and
    Heun with steps split at the cutoff: the pair across the sheared boundary moves as the pair
    with the explicit image in free space."""
    if resolve and platform == "OpenCL":
        pytest.skip("split steps run on Reference, CPU and the NumPy engine")
    side = 14.0
    cell = PeriodicCell((side, side, side))
    rod = builders.chain(n=3, E=500, bending_E=500)
    a = rod.oriented([1, 0, 0]).centred_at([4.0, side - 1.1, 7.0])
    b = rod.oriented([0, 0, 1]).centred_at([7.0, 0.8, 7.2])        # its image b + (0, L, 0) lies just above a
    inter = Interactions(lubrication=True, cutoff=1.0, resolve_cutoff=resolve)
    in_cell = _run_pair([a, b], cell, engine, platform, inter, scheme=scheme)
    explicit = _run_pair([a, b.translated([0, side, 0])], None, "reference", None, inter, scheme=scheme)
    alone = _run_pair([a, b.translated([0, side, 0])], None, "reference", None, None, scheme=scheme)
    moved = max(np.abs(e[0] - f[0]).max() for e, f in zip(explicit, alone))
    assert moved > 0.3                               # lubrication changed the motion substantially
    for (x, v, shear), (xe, ve, _) in zip(in_cell, explicit):
        assert np.abs(cell.minimum_image(x - xe, shear)).max() < 1e-8
        # velocities relative to the local flow agree (continuous across the boundary)
        assert np.abs((v - x @ SimpleShear().unit_gradient.T) - (ve - xe @ SimpleShear().unit_gradient.T)).max() < 1e-7


@pytest.mark.parametrize("engine,platform", LE_RUNS)
def test_a_lone_particle_straddling_the_sheared_boundary_moves_as_in_free_space(engine, platform):
    cell = PeriodicCell((12.0, 12.0, 12.0))
    rod = builders.chain(n=3, E=500, bending_E=500).oriented([1, 1, 0]).centred_at([3.0, 11.5, 6.0])
    in_cell = _run_pair([rod], cell, engine, platform, None, frames=15)
    free = _run_pair([rod], None, "reference", None, None, frames=15)
    for (x, v, _), (xf, vf, _) in zip(in_cell, free):
        assert np.abs(x - xf).max() < 1e-8 and np.abs(v - vf).max() < 1e-7


SUSPENSION = """
[fluid]
viscosity = 1.0
[flow]
kind = "shear"
[integrator]
kind = "overdamped"
dt = 0.001
strain = {strain}
[output]
interval = 0.05
checkpoint_interval = 0.05
[cell]
size = [33.8, 33.8, 33.8]
[interactions]
lubrication = true
lubrication_cutoff = 0.2
contact_gap = 0.001
[suspension]
species = "chain"
n = 16
E = 5000.0
volume_fraction = 0.08
seed = 1
[engine]
platform = "CPU"
"""


def test_a_random_suspension_at_phi_008_runs_and_writes_orientation_tensors(tmp_path):
    import h5py

    sc = parse_scenario(SUSPENSION.format(strain=0.1))
    assert len(sc.particles) == 46
    run_scenario(sc, tmp_path, progress=False, plots=True)
    with h5py.File(tmp_path / "observables.h5") as f:
        a2, a4, P = f["a2"][()], f["a4"][()], f["orientation"][()]
        assert a2.shape == (3, 3, 3) and a4.shape == (3, 3, 3, 3, 3)
        assert np.allclose(np.trace(a2, axis1=1, axis2=2), 1.0)
        p = P[-1] / np.linalg.norm(P[-1], axis=1)[:, None]
        assert np.allclose(a2[-1], p.T @ p / len(p))
        assert np.allclose(np.einsum("fijkk->fij", a4), a2)
        assert f["contacts"].shape == (3,) and np.all(f["min_gap"][()] > -0.05)
        assert abs(f.attrs["volume_fraction"] - 0.08) < 0.002
    assert (tmp_path / "suspension.png").is_file()


def test_a_suspension_run_resumes_to_the_same_state(tmp_path):
    sc = parse_scenario(SUSPENSION.format(strain=0.15).replace('platform = "CPU"', 'platform = "Reference"'))
    run_scenario(sc, tmp_path / "whole", progress=False, plots=False)
    run_scenario(sc, tmp_path / "cut", progress=False, plots=False, max_frames=1)
    run_scenario(sc, tmp_path / "cut", resume=True, progress=False, plots=False)
    import h5py

    with h5py.File(tmp_path / "whole" / "observables.h5") as a, h5py.File(tmp_path / "cut" / "observables.h5") as b:
        assert np.array_equal(a["center_of_mass"][()], b["center_of_mass"][()])


BASE = """
[fluid]
viscosity = 1.0
[flow]
kind = "{kind}"
[integrator]
kind = "overdamped"
dt = 0.001
strain = 0.01
"""


@pytest.mark.parametrize("extra,message", [
    ('[cell]\nsize = [20, 20, 20]\n[interactions]\nwake = true\nwake_layers = 11\n[[particles]]\nspecies = "chain"\nn = 2',
     "wake_layers"),
    ('[interactions]\nwake = true\nwake_sign = "backwards"\n[[particles]]\nspecies = "chain"\nn = 2', "wake_sign"),
    ('[interactions]\nlubrication_cutoff = 0.2\ncontact_gap = 0.3\n[[particles]]\nspecies = "chain"\nn = 2',
     "contact_gap"),
    ('[suspension]\nspecies = "chain"\nn = 4\ncount = 3', "needs a periodic [cell]"),
    ('[cell]\nsize = [10, 10, 10]\n[suspension]\nspecies = "chain"\nn = 16\nvolume_fraction = 0.3', "[suspension]"),
    ('[cell]\nsize = [10, 10, 10]\n[suspension]\nspecies = "chain"\nn = 4\ncount = 2\nvolume_fraction = 0.1',
     "either count or volume_fraction"),
    ('[cell]\nsize = [6, 6, 6]\n[interactions]\nlubrication_cutoff = 2.0\n[[particles]]\nspecies = "chain"\nn = 2',
     "cell edge"),
    ('[interactions]\nsolver_method = "direct"\n[[particles]]\nspecies = "chain"\nn = 2', "solver_method"),
    ('[interactions]\nwake = true\nwake_window = 0\n[[particles]]\nspecies = "chain"\nn = 2', "wake_window"),
    ('[interactions]\nlubrication = false\nresolve_cutoff = true\n[[particles]]\nspecies = "chain"\nn = 2',
     "resolve_cutoff"),
])
def test_bad_interaction_and_suspension_keys_are_refused_with_one_message(extra, message):
    with pytest.raises(ScenarioError, match=message.replace("[", r"\[").replace("]", r"\]")):
        parse_scenario(BASE.format(kind="shear") + extra)


def test_the_wake_with_inertia_is_refused():
    text = BASE.format(kind="shear").replace('kind = "overdamped"', 'kind = "inertial"')
    with pytest.raises(ScenarioError, match="wake"):
        parse_scenario(text + '[interactions]\nlubrication = false\nwake = true\n[[particles]]\nspecies = "chain"\nn = 2')


def test_a_periodic_cell_needs_shear():
    with pytest.raises(ScenarioError, match=r"\[cell\]: a periodic cell needs simple shear .*capability 'cell-needs-shear'"):
        parse_scenario(BASE.format(kind="planar_extension") + '[cell]\nsize = [20, 20, 20]\n[[particles]]\n'
                       'species = "chain"\nn = 2')


def test_contact_statistics_counts_pairs_below_the_contact_gap():
    parts = [sphere().centred_at([0, 0, 0]), sphere().centred_at([2.0005, 0, 0]), sphere().centred_at([0, 2.1, 0])]
    lay = combine(parts)
    inter = Interactions(lubrication=True, cutoff=0.2, contact_gap=1e-3)
    n, gap = contact_statistics(lay.positions, lay.particle_of, lay.radius, inter)
    assert n == 1 and abs(gap - 0.0005) < 1e-12


def test_the_plugin_kernels_loaded_for_every_platform_present():
    import openmm_fibre_plugin as plugin

    assert "libFibrePluginReference.so" in plugin.LOADED
    if "OpenCL" in PLATFORMS:
        # CI installs PoCL and the OpenCL headers: the GPU kernel code must be built and loaded.
        assert "libFibrePluginOpenCL.so" in plugin.LOADED, plugin.FAILED


# --- The Oseen wake -------------------------------------------------------------------------------

def _wake_context(x, q, bodies, platform, precision, inter, cell=None, shear=0.0):
    from openmm_fibre.interactions.pairs import wake_force

    layout = SubunitLayout.free_spheres(bodies)
    system = mm.System()
    for _ in range(len(x)):
        system.addParticle(1.0)
    if cell is not None:
        system.setDefaultPeriodicBoxVectors(*(mm.Vec3(*r) for r in cell.box_vectors(shear)))
    system.addForce(wake_force(layout, inter, ETA, periodic=cell is not None))
    system = mm.XmlSerializer.deserialize(mm.XmlSerializer.serialize(system))
    props = {"Precision": precision} if precision else {}
    ctx = mm.Context(system, mm.VerletIntegrator(1e-3), mm.Platform.getPlatformByName(platform), props)
    ctx.setPositions(x)
    ctx.setVelocities(q)
    return ctx


@pytest.mark.parametrize("periodic,layers,same,window", [(False, 0, True, np.inf), (False, 0, False, np.inf),
                                                         (True, 1, True, np.inf), (True, 2, False, np.inf),
                                                         (False, 0, True, 4.0), (True, 1, True, 7.5)])
def test_wake_force_equals_the_oseen_sum_written_in_numpy(periodic, layers, same, window):
    """Every platform against the NumPy sum, with image layers and a window of influence (the
    System goes through XML first, so the window's serialisation is checked too)."""
    from openmm_fibre.interactions.pairs import oseen_velocity

    rng = np.random.default_rng(5)
    cell = PeriodicCell((9.0, 10.0, 9.5)) if periodic else None
    x = rng.uniform(0, 9, (36, 3))
    q = rng.normal(size=(36, 3))
    bodies = np.arange(36) // 4
    inter = Interactions(wake=True, wake_layers=layers, wake_same_particle=same, wake_window=window)
    expected = 6 * np.pi * ETA * oseen_velocity(x, q, ETA, bodies, inter, cell, 0.31)
    if np.isfinite(window):
        # the window drops copies: the sum differs from the full lattice's
        full = 6 * np.pi * ETA * oseen_velocity(x, q, ETA, bodies, Interactions(wake=True, wake_layers=layers,
                                                                                 wake_same_particle=same), cell, 0.31)
        assert np.abs(full - expected).max() > 0.05 * np.abs(full).max()
    runs = [("Reference", None, 1e-12), ("CPU", None, 1e-12)]
    if "OpenCL" in PLATFORMS:
        runs += [("OpenCL", "double", 1e-10), ("OpenCL", "single", 1e-5)]
    for platform, precision, tol in runs:
        F = _forces(_wake_context(x, q, bodies, platform, precision, inter, cell, 0.31))
        assert np.abs(F - expected).max() / np.abs(expected).max() < tol, (platform, precision)


def test_the_window_of_influence_keeps_exactly_the_copies_within_it():
    """Closed form: two subunits at distance 3 in free space see each other's Stokeslet only if the
    window reaches 3; a window beyond every distance is the full sum."""
    from openmm_fibre.interactions.pairs import oseen_velocity

    x = np.array([[0.0, 0, 0], [3.0, 0, 0]])
    q = np.array([[0.0, 1.0, 0], [1.0, 0, 0]])
    bodies = [0, 1]
    near = oseen_velocity(x, q, ETA, bodies, Interactions(wake=True, wake_window=3.01))
    far = oseen_velocity(x, q, ETA, bodies, Interactions(wake=True, wake_window=2.99))
    w = 1 / (8 * np.pi * ETA * 3.0)
    assert np.allclose(near, [[2 * w, 0, 0], [0, w, 0]], rtol=1e-14) and not far.any()
    for platform in ("Reference", "CPU"):
        for window, expected in ((3.01, near), (2.99, far)):
            F = _forces(_wake_context(x, q, bodies, platform, None, Interactions(wake=True, wake_window=window)))
            assert np.allclose(F, 6 * np.pi * ETA * expected, rtol=1e-12, atol=1e-15)


def test_a_window_narrower_than_the_subunit_spacing_lifts_the_wake_step_limit():
    """The lagged wake's stable step (stability.wake_factor) couples only subunits within the
    window: below the 4-level rod's smallest spacing there is no coupling and the free-draining
    limit returns (1.0); a window beyond the rod is the full value."""
    from openmm_fibre.engines.stability import wake_factor

    rod = builders.square_rod(levels=4, E=8000, G=8000)
    full = wake_factor(rod, "physical", "overdamped")
    assert 0.6 < full < 0.8
    assert wake_factor(rod, "physical", "overdamped", 5.9) == 1.0
    assert wake_factor(rod, "physical", "overdamped", 1e3) == pytest.approx(full, rel=1e-12)
    assert full < wake_factor(rod, "physical", "overdamped", 6.5) <= 1.0


def _relaxing_dumbbell(sign, engine, platform, dt=1e-4, strain=0.4):
    # Two subunits on the vorticity axis (no flow there), bond stretched from 4 to 5: the gap
    # relaxes, faster or slower as the wake of the other subunit helps or hinders.
    E = 20.0
    db = Species("dumbbell", np.array([[0, 0, -2.5], [0, 0, 2.5]]), np.array([[0, 1]]), np.array([E]),
                 np.zeros(1), rest_lengths=np.array([4.0]))
    inter = Interactions(wake=True, wake_sign=sign) if sign else None
    kw = {"engine": engine, "interactions": inter}
    if platform:
        kw.update(platform=platform, precision="double" if platform == "OpenCL" else None)
    sim = FibreSimulation([db], SimpleShear(), ETA, dt, "overdamped", **kw)
    out = []
    for k in range(4):
        sim.run_to(strain * (k + 1) / 4)
        x = sim.state()[0]
        out.append((sim.strain, x[1, 2] - x[0, 2]))
    return out, np.pi * E / 2


@pytest.mark.parametrize("sign", [None, "physical", "thesis"])
@pytest.mark.parametrize("engine,platform", [("reference", None), ("openmm", "Reference"),
                                             pytest.param("openmm", "OpenCL", marks=needs_opencl)])
def test_a_stretched_dumbbell_relaxes_at_the_rate_the_oseen_tensor_gives(sign, engine, platform):
    """dr/dt = -2 k (r - r0) (1/zeta - s / (4 pi eta r)) along the line of centres (the Oseen
    tensor's longitudinal part is 2 / (8 pi eta r)); s = +1 physical, -1 thesis sign, 0 free."""
    out, k = _relaxing_dumbbell(sign, engine, platform)
    s = {None: 0.0, "physical": 1.0, "thesis": -1.0}[sign]
    zeta = 6 * np.pi * ETA
    sol = solve_ivp(lambda t, r: -2 * k * (r - 4.0) * (1 / zeta - s / (4 * np.pi * ETA * r)), (0, 0.4), [5.0],
                    rtol=1e-11, atol=1e-13, dense_output=True)
    for strain, r in out:
        exact = sol.sol(strain)[0]
        assert abs(r - exact) / (exact - 4.0) < 2e-3, (strain, r, exact)
    assert out[-1][1] - 4.0 < 0.7           # relaxed well below the initial stretch of 1


def test_oseen_coupling_range_of_two_subunits_is_the_closed_form():
    """Two subunits at distance r: zeta Omega has eigenvalues +-1.5 a / r along the line of centres
    and +-0.75 a / r across it (Omega = (I + n n) / (8 pi eta r), zeta = 6 pi eta a)."""
    from openmm_fibre.engines.stability import oseen_coupling_range, wake_factor

    db = Species("pair", np.array([[0, 0, 0], [5.0, 0, 0]]), np.array([[0, 1]]), np.array([10.0]), np.zeros(1))
    lo, hi = oseen_coupling_range(db)
    assert abs(lo + 0.3) < 1e-12 and abs(hi - 0.3) < 1e-12
    # A stiff dumbbell at r = 5a has one stiff mode, the stretch, with g = -1.5 a / r = -0.3: Euler
    # with the lagged wake is stable for k dt / zeta_rel < 2 / (1 + 0.3), the Jury bound, exactly.
    stiff = builders.chain(n=2, spacing=5.0, E=5000.0)
    assert abs(wake_factor(stiff, "physical") - 1 / 1.3) < 1e-5 and wake_factor(stiff, "thesis") == 0.5
    assert wake_factor(stiff, "physical", "heun") == 1.0


# (scheme, range of the factor, bond strain the run just above the limit must exceed in 4000 steps:
# Euler overflows; Heun's amplification just above its limit is only slightly above 1)
@pytest.mark.parametrize("scheme,expected,runaway", [("overdamped", (0.6, 0.8), 1.0), ("heun", (1.0, 1.0), 0.1)])
def test_the_exact_lagged_wake_limit_is_where_simulations_start_to_diverge(scheme, expected, runaway):
    """stability.exact_wake_factor (linear analysis of the two-step recursion) against the NumPy
    engine run just below and just above it: a 4-level square rod in shear with its own wake.
    Euler loses about 30 % of its free-draining step to the wake; Heun (wake frozen over the
    step) keeps all of it."""
    from openmm_fibre.engines.stability import exact_wake_factor

    rod = builders.square_rod(levels=4, E=8000.0, G=8000.0).oriented([np.sin(np.pi / 3), 0, np.cos(np.pi / 3)])
    f = exact_wake_factor(rod, "physical", scheme)
    assert expected[0] <= f <= expected[1]
    free = 2 * 6 * np.pi * 5.0 / max_stiffness_eigenvalue(rod)
    b = rod.bonds
    rest = np.linalg.norm(rod.positions[b[:, 0]] - rod.positions[b[:, 1]], axis=1)
    strains = {}
    for margin in (0.97, 1.03):
        sim = FibreSimulation([rod], SimpleShear(), 5.0, margin * f * free, scheme, engine="reference",
                              interactions=Interactions(wake=True), check_stability=False)
        with np.errstate(all="ignore"):                   # the unstable run overflows
            sim.step(4000)
        x = sim.state()[0]
        strains[margin] = np.abs(np.linalg.norm(x[b[:, 0]] - x[b[:, 1]], axis=1) / rest - 1).max()
    assert strains[0.97] < 0.01                          # stays on its elastic shape
    assert not np.isfinite(strains[1.03]) or strains[1.03] > runaway     # runs away


def test_a_wake_on_touching_subunits_is_refused_as_unstable_at_any_step():
    chain = builders.chain(n=16, E=5000.0)               # spacing 2a: zeta Omega has eigenvalues below -1
    with pytest.raises(TimeStepError, match="unstable at any time step"):
        FibreSimulation([chain], SimpleShear(), 1.0, 1e-5, "overdamped", interactions=Interactions(wake=True))
    FibreSimulation([builders.chain(n=16, spacing=3.0, E=5000.0)], SimpleShear(), 1.0, 1e-5, "overdamped",
                    interactions=Interactions(wake=True))


@pytest.mark.parametrize("sign", ["physical", "thesis"])
def test_a_stiff_rod_with_the_lagged_wake_orbits_with_the_exact_rigid_bead_model_period(sign):
    """The Jeffery period of a 4-level square rod with its own wake (dynamic, lagged a step)
    against the rigid Kirkwood-Riseman bead model solved exactly (theory.oseen_rigid_aspect_ratio)."""
    from openmm_fibre.analysis.orientation import orbit_period, orientation_vector
    from openmm_fibre.analysis.theory import jeffery_period, oseen_rigid_aspect_ratio
    from openmm_fibre.engines.stability import wake_factor

    rod = builders.square_rod(levels=4, E=8000.0, G=8000.0).oriented([np.sin(np.pi / 3), 0, np.cos(np.pi / 3)])
    exact = jeffery_period(oseen_rigid_aspect_ratio(rod.positions, wake_sign=sign))
    free = jeffery_period(oseen_rigid_aspect_ratio(rod.positions, wake_sign=None))
    dt = 0.9 * stable_time_step([rod], 5.0, "overdamped", 1.0)[0] * wake_factor(rod, sign)
    sim = FibreSimulation([rod], SimpleShear(), 5.0, dt, "overdamped", interactions=Interactions(wake=True, wake_sign=sign),
                          platform="Reference")
    S, P = [], []
    while sim.strain < 1.6 * exact:
        S.append(sim.strain)
        P.append(orientation_vector(sim.state()[0], rod.orientation_kind, rod.orientation_ref))
        sim.run_to(sim.strain + 0.05)
    T = orbit_period(np.array(S), np.array(P)).period
    assert abs(exact / free - 1) > 0.019                 # the wake changes the period by 2-3 %
    assert abs(T - exact) / exact < 2e-3


@pytest.mark.parametrize("platform", ["Reference", pytest.param("OpenCL", marks=needs_opencl)])
def test_engines_agree_with_wake_and_lubrication_in_a_sheared_cell(platform):
    """The NumPy engine's wake and lubrication (written independently) against OpenMM's, two rods
    in a Lees-Edwards cell with one image layer."""
    cell = PeriodicCell((16.0, 16.0, 16.0))
    rod = builders.chain(n=3, E=500, bending_E=500)
    parts = [rod.oriented([1, 0, 0]).centred_at([4.0, 14.9, 8.0]), rod.oriented([0, 0, 1]).centred_at([6.0, 0.9, 8.2])]
    inter = Interactions(lubrication=True, cutoff=1.0, wake=True, wake_layers=1)
    runs = []
    for engine in ("reference", "openmm"):
        kw = {"platform": platform, "precision": "double" if platform == "OpenCL" else None} if engine == "openmm" else {}
        sim = FibreSimulation(parts, SimpleShear(), 1.0, 2e-3, "heun", engine=engine, interactions=inter, cell=cell, **kw)
        sim.run_to(1.0)
        runs.append(sim.state()[0])
    alone = FibreSimulation(parts, SimpleShear(), 1.0, 2e-3, "heun", engine="reference", cell=cell)
    alone.run_to(1.0)
    assert np.abs(runs[0] - alone.state()[0]).max() > 0.05          # the interactions did something
    assert np.abs(runs[0] - runs[1]).max() < 1e-8


# -- the force's own velocity solve (Reference and CPU) --------------------------------------
def _solve_context(x, b, bodies, platform, cell=None, shear=0.0, rate=None, alpha=1.0, max_iterations=1000):
    n = len(x)
    layout = SubunitLayout.free_spheres(bodies)
    # A tight tolerance: the solution's error is about the residual's times the condition number
    # (~1e4 with resistances held at gaps of 1e-4).
    inter = Interactions(lubrication=True, cutoff=L_LUB, contact_gap=0.01, contact_floor=1e-4, tolerance=1e-12,
                         max_iterations=max_iterations)
    system = mm.System()
    for _ in range(n):
        system.addParticle(1.0)
    if cell is not None:
        system.setDefaultPeriodicBoxVectors(*(mm.Vec3(*r) for r in cell.box_vectors(shear)))
    system.addForce(lubrication_force(layout, inter, ETA, flow=SimpleShear() if rate is not None else None,
                                      periodic=cell is not None, solve=True))
    system = mm.XmlSerializer.deserialize(mm.XmlSerializer.serialize(system))
    ctx = mm.Context(system, mm.VerletIntegrator(1e-3), mm.Platform.getPlatformByName(platform))
    ctx.setPositions(x)
    ctx.setVelocities(b)
    ctx.setParameter("lubrication_weight", alpha)
    if rate is not None:
        ctx.setParameter("lubrication_flow_rate", rate)
    return ctx, inter


@pytest.mark.parametrize("platform", ["Reference", "CPU"])
@pytest.mark.parametrize("periodic,alpha", [(True, 1.0), (True, 0.3), (False, 1.0)])
def test_the_force_solve_returns_the_lubrication_force_of_the_direct_solution(platform, periodic, alpha):
    """Solve mode against scipy's sparse direct solve of (D + L) w = D b + g (D = zeta / alpha),
    assembled independently by lubrication_matrix: the force must be D (w - b)."""
    from scipy.sparse import diags
    from scipy.sparse.linalg import spsolve

    cell, x, b, bodies = _random_dense()
    shear, rate = (0.37, -0.8) if periodic else (0.0, None)
    if not periodic:
        cell = None
    ctx, inter = _solve_context(x, b, bodies, platform, cell, shear, rate, alpha)
    G = None if rate is None else rate * SimpleShear().unit_gradient
    L, g = lubrication_matrix(x, bodies, np.ones(len(x)), ETA, inter, cell, shear, G)
    assert L.nnz > 100
    if G is not None:   # lubrication_matrix is F = -L v + g in absolute velocities v = w + G x
        g = g - L @ (x @ G.T).ravel()
    D = 6 * np.pi * ETA / alpha
    w = spsolve((diags(np.full(3 * len(x), D)) + L).tocsc(), D * b.ravel() + g).reshape(-1, 3)
    expected = D * (w - b)
    F = _forces(ctx)
    assert np.abs(F - expected).max() < 1e-7 * np.abs(expected).max()
    system = ctx.getSystem()
    force = next(system.getForce(k) for k in range(system.getNumForces()))
    from openmm_fibre.interactions.pairs import plugin

    force = plugin().FibreLubricationForce.cast(force)
    assert force.getSolve() and force.getSolverTolerance() == 1e-12       # survived the XML round trip
    assert force.getSolverStatistic(ctx, 0) == 1 and force.getSolverStatistic(ctx, 3) == 0
    assert force.getSolverStatistic(ctx, 4) < 1e-12


@pytest.mark.parametrize("edges", [(5.2, 5.2, 5.2), (5.2, 6.0, 9.5), (7.6, 5.1, 5.3)])
def test_the_pair_search_finds_every_pair_in_boxes_of_one_and_two_cells(edges):
    """The kernel's own cell list (one or two cells along a box vector, a tilted box) against the
    NumPy pair search: the product-mode force equals lubrication_matrix's everywhere."""
    rng = np.random.default_rng(11)
    cell = PeriodicCell(edges)
    n = 60
    x = rng.uniform(0, 1, (n, 3)) * cell.edges
    w = rng.normal(size=(n, 3))
    bodies = np.arange(n) // 2
    inter = Interactions(lubrication=True, cutoff=L_LUB, contact_gap=0.01, contact_floor=0.01)
    for shear in (0.0, 0.45):
        L, g = lubrication_matrix(x, bodies, np.ones(n), ETA, inter, cell, shear, 0.0 * SimpleShear().unit_gradient)
        expected = -(L @ w.ravel()).reshape(-1, 3)
        assert L.nnz > 20
        ctx, _ = _plugin_context(x, w, bodies, "Reference", None, cell, shear)
        assert np.abs(_forces(ctx) - expected).max() < 1e-10 * np.abs(expected).max()


def _dense_rods(scheme, solver, engine="openmm", platform="Reference", masses=None, max_iterations=1000, **kw):
    rod = builders.chain(n=4, E=2000, bending_E=2000)
    cell = PeriodicCell((13.0, 13.0, 13.0))
    parts = random_suspension(rod, cell.size, count=20, seed=3, margin=0.05)
    if masses is not None:
        parts = [p.with_mass(m) for p, m in zip(parts, masses)]
    elif scheme == "exponential":
        parts = [p.with_mass(0.05) for p in parts]
    inter = Interactions(lubrication=True, cutoff=2.0, solver=solver, max_iterations=max_iterations)
    if engine == "openmm":
        kw["platform"] = platform
    sim = FibreSimulation(parts, SimpleShear(), 1.0, 1e-3, scheme, engine=engine, interactions=inter, cell=cell, **kw)
    return sim


@pytest.mark.parametrize("scheme", ["overdamped", "heun", "exponential"])
def test_the_force_and_integrator_solvers_and_the_numpy_engine_give_the_same_dynamics(scheme):
    """20 four-subunit rods packed with L_lub = 2a (every rod in lubrication range of others): the
    force's solve, the integrator's CG and the NumPy engine's direct solve step alike."""
    runs = {}
    for key, engine, platform, solver in [("force", "openmm", "Reference", "force"),
                                          ("force_cpu", "openmm", "CPU", "force"),
                                          ("integrator", "openmm", "Reference", "integrator"),
                                          ("numpy", "reference", None, "auto")]:
        sim = _dense_rods(scheme, solver, engine, platform)
        x0 = sim.state()[0]
        sim.step(40)
        runs[key] = sim.state()[0]
        if key == "force":
            stats = sim.engine.lubrication_statistics()
            assert stats["solver"] == "force" and stats["unconverged"] == 0
            assert stats["solves"] == 40 * (2 if scheme == "heun" else 1)      # one per velocity evaluation
            assert stats["iterations_max"] > 3                  # the pairs really coupled the velocities
    assert np.abs(runs["numpy"] - x0).max() > 1e-3
    for key in ("force", "force_cpu", "integrator"):
        assert np.abs(runs[key] - runs["numpy"]).max() < 1e-9, key


def test_the_force_solver_reports_solves_stopped_at_the_iteration_limit():
    sim = _dense_rods("overdamped", "force", max_iterations=1)
    sim.step(3)
    stats = sim.engine.lubrication_statistics()
    assert stats["unconverged"] == 3 and stats["iterations_max"] == 1 and stats["residual_max"] > 1e-6


def test_the_force_solver_is_refused_where_it_cannot_run():
    with pytest.raises(ValueError, match="relaxation time"):
        _dense_rods("exponential", "force", masses=[0.05] * 19 + [0.1])
    assert _dense_rods("exponential", "auto", masses=[0.05] * 19 + [0.1]).engine.lubrication_statistics()["solver"] == "integrator"
    assert _dense_rods("overdamped", "auto").engine.lubrication_statistics()["solver"] == "force"
    if "OpenCL" in PLATFORMS:
        with pytest.raises(ValueError, match="solver 'force' .* runs on the Reference and CPU platforms only"):
            _dense_rods("overdamped", "force", platform="OpenCL")
    with pytest.raises(ValueError, match="solver"):
        Interactions(lubrication=True, solver="magic")


def test_the_window_of_influence_and_split_steps_are_scenario_keys():
    text = BASE.format(kind="shear") + '[interactions]\nwake = true\nwake_window = 12.5\n[[particles]]\nspecies = "chain"\nn = 2'
    assert parse_scenario(text).interactions.wake_window == 12.5
    assert parse_scenario(text.replace("wake_window = 12.5\n", "")).interactions.wake_window == np.inf
    split = text.replace("wake = true\nwake_window = 12.5", "lubrication = true\nresolve_cutoff = {}")
    assert parse_scenario(split.format("true")).interactions.resolve_cutoff is True
    assert parse_scenario(split.format("false")).interactions.resolve_cutoff is False
    with pytest.raises(ScenarioError, match="resolve_cutoff"):
        parse_scenario(split.format("3"))
    with pytest.raises(ValueError, match="wake_window"):
        Interactions(wake=True, wake_window=-1.0)


@needs_opencl
def test_a_strain_step_beyond_the_moving_image_margin_is_refused_on_opencl():
    cell = PeriodicCell((14.0, 14.0, 14.0))
    parts = [sphere().centred_at([3.0, 3.0, 3.0]), sphere().centred_at([9.0, 9.0, 9.0])]
    inter = Interactions(lubrication=True, cutoff=0.5)
    with pytest.raises(ValueError, match="strain step of at most"):
        FibreSimulation(parts, SimpleShear(), 1.0, 0.06, "overdamped", interactions=inter, cell=cell, platform="OpenCL",
                        precision="double")
    FibreSimulation(parts, SimpleShear(), 1.0, 0.04, "overdamped", interactions=inter, cell=cell, platform="OpenCL",
                    precision="double").step(2)
