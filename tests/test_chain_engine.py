"""The chain-of-spheres method's fibre-level step (thesis Part II; PART2_SPEC AC1, AC2, AC3, AC4,
AC10): a lone rigid fibre against an independent integration of Jeffery's equation (2.2), orbit
averages against the closed-form orbit parametrisation, extension against the exact aligned
limit, and the bookkeeping of eq. 3.3 and the cell."""

import numpy as np
import pytest

from openmm_fibre.analysis.orientation import orbit_constant, orbit_period
from openmm_fibre.analysis.theory import integrate_jeffery
from openmm_fibre.chain.engine import ChainEngine, ChainMethod
from openmm_fibre.chain.geometry import ChainFibre, connectivity, straight_offsets
from openmm_fibre.errors import ParameterError
from openmm_fibre.flows.cell import PeriodicCell
from openmm_fibre.flows.linear import SimpleShear, UniaxialExtension

AR = 16.9
PERIOD = 2 * np.pi * (AR + 1 / AR)     # eq. 2.3: 106.558
P45 = np.array([0.0, np.sin(np.pi / 4), np.cos(np.pi / 4)])


def _run(P0, strain, dt, fibre=None, **method):
    P0 = np.atleast_2d(P0)
    e = ChainEngine(fibre or ChainFibre(), np.zeros((len(P0), 3)), P0, SimpleShear(), 1.0, dt, ChainMethod(**method))
    n = int(round(strain / dt))
    out = np.empty((n, len(P0), 3))
    for k in range(n):
        e.step()
        out[k] = e.orientations
    return e, np.arange(1, n + 1) * dt, out


def orbit_average_px2py2(C, aspect_ratio=AR, n=200_001):
    """<P_x^2 P_y^2> over one Jeffery orbit of constant C, from the closed-form parametrisation
    (PART2_SPEC 1.1): phase u uniform in time, tan(phi) = a_r tan(u), tan(theta) =
    C a_r / sqrt(a_r^2 cos^2 phi + sin^2 phi); C = inf is the shear-plane orbit."""
    u = (np.arange(n) + 0.5) * np.pi / n
    phi = np.arctan2(aspect_ratio * np.sin(u), np.cos(u))
    if np.isinf(C):
        theta = np.full_like(phi, np.pi / 2)
    else:
        theta = np.arctan2(C * aspect_ratio, np.sqrt(aspect_ratio**2 * np.cos(phi) ** 2 + np.sin(phi) ** 2))
    px, py = np.sin(theta) * np.sin(phi), np.sin(theta) * np.cos(phi)
    return float(np.mean(px**2 * py**2))


# -- AC1: geometry and bookkeeping ---------------------------------------------------------------
def test_connectivity_matrices_reproduce_offsets_from_connectors():
    """Eq. 3.3: Q = B r and R = B_tilde Q, against positions of a random chain (exact algebra)."""
    rng = np.random.default_rng(3)
    r = rng.normal(size=(16, 3))
    B, Bt = connectivity(16)
    Q = B @ r
    assert np.allclose(Q, np.diff(r, axis=0), atol=1e-12)
    assert np.allclose(Bt @ Q, r - r.mean(axis=0), atol=1e-12)


def test_straight_chain_second_moment_is_1360():
    """sum |R|^2 = 2 (1^2 + 3^2 + ... + 15^2) = 1360 for 16 touching beads (spec 1.3); 1517.3 at
    the errata's spacing l / NE = 2.1125."""
    assert np.sum(straight_offsets(16, 2.0) ** 2) == pytest.approx(1360.0, abs=1e-12)
    assert np.sum(straight_offsets(16, 33.8 / 16) ** 2) == pytest.approx(1360.0 * (33.8 / 32) ** 2, rel=1e-12)
    assert np.sum(straight_offsets(16, 33.8 / 16) ** 2) == pytest.approx(1517.3, abs=0.05)


def test_connectors_keep_their_length_and_the_centre_stays_affine():
    """Inextensible connectors (to 1e-10) and a centre of mass moving with the flow (free space,
    no interactions: exactly affine)."""
    e = ChainEngine(ChainFibre(), [[1.0, 2.0, -0.5]], [[0.3, 0.8, 0.5]], SimpleShear(), 1.0, 0.01)
    e.step(3000)
    x = e.state()[0]
    assert np.abs(np.linalg.norm(np.diff(x, axis=0), axis=1) - 2.0).max() < 1e-10
    assert np.allclose(x.mean(axis=0), [1.0 + 2.0 * 30.0, 2.0, -0.5], atol=1e-9)


def test_reentry_keeps_every_fibre_in_the_cell_and_velocities_continuous():
    """COM re-entry (L955) keeps NF fibres in the cell; under Lees-Edwards a fibre's velocity
    relative to the local flow is continuous across y (AC1)."""
    cell = PeriodicCell((33.8, 33.8, 33.8))
    rng = np.random.default_rng(0)
    com = rng.uniform(0, 33.8, size=(6, 3))
    P = rng.normal(size=(6, 3))
    e = ChainEngine(ChainFibre(), com, P, SimpleShear(), 1.0, 0.01, cell=cell)
    rel = []
    for _ in range(800):
        e.step()
        x, v = e.state()
        rel.append((v - x @ e._gradient().T).reshape(6, 16, 3).mean(axis=1))
        assert np.all((e.com[:, 1] >= 0) & (e.com[:, 1] < 33.8))
    assert e.com.shape == (6, 3)
    jumps = np.abs(np.diff(np.array(rel), axis=0)).max()
    assert jumps < 1e-9        # rigid fibres without interactions move with the flow at their centre


# -- AC2: a lone rigid fibre follows Jeffery -------------------------------------------------------
def _max_error(dt, strain, rotation="midpoint"):
    _, t, P = _run(P45, strain, dt, rotation=rotation)
    _, ref = integrate_jeffery(P45, t[-1], SimpleShear().unit_gradient, AR, t_eval=t)
    return np.abs(P[:, 0] - ref).max(), P


def test_lone_rigid_fibre_follows_jeffery_to_second_order():
    """Against an independent high-accuracy integration of eq. 2.2 (lambda = 0.993022): the
    midpoint rotation is second order (error ratio 4 when dt halves) and keeps the orbit
    constant; one orbit at dt 0.04 and 0.02 (the thesis's dt 0.01 over 10 orbits is the slow
    test below)."""
    e1, P1 = _max_error(0.04, PERIOD)
    e2, P2 = _max_error(0.02, PERIOD)
    assert 3.5 < e1 / e2 < 4.5
    assert abs(orbit_constant(P2[-1, 0], AR) - 1.0) < 1e-5


def test_euler_rotation_drifts_towards_tumbling_at_first_order():
    """The thesis's explicit Euler rotation (A29) changes C at first order: the drift over one
    orbit halves when dt halves and is positive (towards the shear plane)."""
    d = []
    for dt in (0.04, 0.02):
        _, P = _max_error(dt, PERIOD, rotation="euler")
        d.append(orbit_constant(P[-1, 0], AR) - 1.0)
    assert d[0] > 0 and d[1] > 0
    assert 1.8 < d[0] / d[1] < 2.2


@pytest.mark.slow
def test_lone_rigid_fibre_thesis_step_ten_orbits():
    """AC2 at the thesis's step: max |P - P_ref| over 10 orbits 8.7e-4 at dt 0.01 and 2.2e-4 at
    0.005 (ratio 4 +- 0.5), C conserved to 1e-6, the full-revolution period 106.558 +- 0.01;
    Euler: C after 10 orbits 1.0187 +- 0.001."""
    e1, P1 = _max_error(0.01, 10 * PERIOD)
    e2, _ = _max_error(0.005, 10 * PERIOD)
    assert e1 < 2e-3 and 3.5 < e1 / e2 < 4.5
    assert abs(orbit_constant(P1[-1, 0], AR) - 1.0) < 1e-6
    t = np.arange(1, len(P1) + 1) * 0.01
    assert orbit_period(t, P1[:, 0], component=1).period == pytest.approx(PERIOD, abs=0.01)
    _, Pe = _max_error(0.01, 10 * PERIOD, rotation="euler")
    assert orbit_constant(Pe[-1, 0], AR) == pytest.approx(1.0187, abs=1e-3)


def test_orbit_average_of_px2py2_matches_the_closed_form_orbit():
    """<P_x^2 P_y^2> over whole orbits equals the closed-form orbit average (0.017726 at C = 1,
    0.026372 in the shear plane; PART2_SPEC AC2)."""
    assert orbit_average_px2py2(1.0) == pytest.approx(0.017726, abs=1e-6)
    assert orbit_average_px2py2(np.inf) == pytest.approx(0.026372, abs=1e-6)
    dt = 0.02
    _, t, P = _run(np.array([P45, [1.0, 0.0, 0.0]]), PERIOD, dt)
    # Average over exactly one period (trapezoid on the periodic samples).
    m = np.mean(P[..., 0] ** 2 * P[..., 1] ** 2, axis=0)
    assert m[0] == pytest.approx(0.017726, abs=2e-5)
    assert m[1] == pytest.approx(0.026372, abs=2e-5)


def test_total_forces_option_breaks_jeffery():
    """A5: with every bead force behind the deviational rotation, a lone fibre's own drag turns
    it: the lagged deviational rate oscillates with period 2 steps about halfway between Jeffery
    and affine rotation, lambda_eff = (1 + lambda) / 2, T ~ 150.6 instead of 106.6."""
    _, t, P = _run(np.array([[1.0, 0.0, 0.0]]), 330.0, 0.05, deviation="total")
    T = orbit_period(t, P[:, 0], component=1).period
    assert T == pytest.approx(150.6, rel=0.03)


# -- AC3: a non-interacting suspension -------------------------------------------------------------
def test_non_interacting_suspension_tracks_per_fibre_jeffery():
    """Every fibre of a seeded isotropic suspension, without interactions, follows its own
    independent Jeffery integration (to the step's second-order error)."""
    rng = np.random.default_rng(16)
    P0 = rng.normal(size=(16, 3))
    P0 /= np.linalg.norm(P0, axis=1, keepdims=True)
    dt = 0.01
    _, t, P = _run(P0, 20.0, dt)
    for k in range(16):
        _, ref = integrate_jeffery(P0[k], 20.0, SimpleShear().unit_gradient, AR, t_eval=t)
        assert np.abs(P[:, k] - ref).max() < 1e-4


# -- AC4: extension ---------------------------------------------------------------------------------
def test_rigid_fibres_align_in_uniaxial_extension():
    """Uniaxial extension eps = 1 (K = diag(1, -1/2, -1/2)): by strain 20 every |P_x| > 1 - 1e-6
    (misalignment decays as exp(-1.5 lambda eps t))."""
    rng = np.random.default_rng(5)
    P0 = rng.normal(size=(20, 3))
    e = ChainEngine(ChainFibre(), np.zeros((20, 3)), P0, UniaxialExtension(), 1.0, 0.02)
    e.step(1000)
    assert np.all(np.abs(e.orientations[:, 0]) > 1 - 1e-6)


# -- AC10: curved fibres ------------------------------------------------------------------------------
def test_zero_curvature_is_the_straight_fibre_bitwise():
    """theta_fibre = 0 gives the straight chain's beads and trajectory exactly (AC10)."""
    a = ChainEngine(ChainFibre(), [[0, 0, 0]], [P45], SimpleShear(), 1.0, 0.02)
    b = ChainEngine(ChainFibre(curvature=0.0), [[0, 0, 0]], [P45], SimpleShear(), 1.0, 0.02)
    a.step(200)
    b.step(200)
    assert np.array_equal(a.state()[0], b.state()[0])


def test_curved_rigid_fibre_chord_follows_jeffery_and_its_plane_corotates():
    """A curved rigid fibre alone (40 degrees): its chord follows eq. 2.2 as a straight fibre's
    does (w_J acts on the chord, no spin: A31), and the beads stay the rigid arc."""
    f = ChainFibre(curvature=40.0)
    e = ChainEngine(f, [[0, 0, 0]], [P45], SimpleShear(), 1.0, 0.02)
    body = f.body_offsets()
    n = int(round(PERIOD / 0.02))
    P = np.empty((n, 3))
    for k in range(n):
        e.step()
        P[k] = e.orientations[0]
    t = np.arange(1, n + 1) * 0.02
    _, ref = integrate_jeffery(P45, t[-1], SimpleShear().unit_gradient, AR, t_eval=t)
    assert np.abs(P - ref).max() < 2e-3
    x = e.state()[0]
    # Rigid: the pairwise distances of the beads are those of the body-fixed arc.
    d = np.linalg.norm(x[:, None] - x[None], axis=-1)
    d0 = np.linalg.norm(body[:, None] - body[None], axis=-1)
    assert np.abs(d - d0).max() < 1e-9


# -- bad input --------------------------------------------------------------------------------------
@pytest.mark.parametrize("kw, word", [({"n_beads": 1}, "n_beads"), ({"curvature": -2.0}, "curvature"),
                                      ({"aspect_ratio": 0.9}, "aspect_ratio"), ({"spacing": 1.5}, "spacing"),
                                      ({"E": -1.0}, "E"), ({"G": 1e9}, "G")])
def test_bad_fibre_parameters_are_refused_by_name(kw, word):
    with pytest.raises(ParameterError, match=word):
        ChainFibre(**kw)


def test_bad_method_keys_are_refused_by_name():
    with pytest.raises(ParameterError, match="rotation"):
        ChainMethod(rotation="rk4")
    with pytest.raises(ParameterError, match="mode"):
        ChainMethod(mode="fast")


# -- the batched elastic step --------------------------------------------------------------------
class _PerFibreEngine(ChainEngine):
    """The elastic step as it was written before the batch: one fibre at a time through the
    single-fibre joint and rebuild functions (the reference for the batched _deform)."""

    def _deform(self, x_old, x_new, turn, K, dt):
        from openmm_fibre.chain.engine import _rotation_between
        from openmm_fibre.chain.joints import implicit_joint_step, quasi_static_rotations
        from openmm_fibre.chain.shape import chain_from_rotations, middle_connector

        m = middle_connector(self.n_beads)
        out = x_new.copy()
        for n, elastic in enumerate(self.elastic):
            if not elastic:
                continue
            k_b, k_t = self.stiffness[n]
            b = self.fibres[n].spacing
            if self.method.mode == "thesis":
                rho = quasi_static_rotations(x_new[n], self.f_total[n], k_b, k_t, rule="thesis")
                out[n] = chain_from_rotations(x_new[n, m + 1] - x_new[n, m], rho, b, self.com[n])
                chord = out[n, -1] - out[n, 0]
                chord /= np.linalg.norm(chord)
                self.frame[n] = _rotation_between(self.frame[n, :, 0], chord) @ self.frame[n]
                self.rho[n] = rho
                continue
            rho = self.rho[n] @ turn[n].T
            d_mid = turn[n] @ (x_old[n, m + 1] - x_old[n, m])
            pre = chain_from_rotations(d_mid, rho, b, self.com[n])
            loads = -self.drag * ((pre - x_old[n]) / dt - 0.5 * (x_old[n] + pre) @ K.T) + self.f_int[n]
            rho = implicit_joint_step(pre, rho, loads, k_b, k_t, self.drag, dt)
            out[n] = chain_from_rotations(d_mid, rho, b, self.com[n])
            self.rho[n] = rho
        return out


def _suspension(mode, species, interactions=True):
    """A random suspension of 8 fibres in a periodic cell, the elastic ones started bent, and the
    same with the per-fibre loop. "uniform": E = 1e9, G = 3.7e8 for all; "mixed": per-fibre moduli
    from the limp thread (E = G = 0, consistent mode only) to 1e9, a torsion-free joint (G = 0,
    consistent mode only), spacings 2 and 2.1125, and one rigid fibre among them."""
    from openmm_fibre.chain.shape import chain_from_rotations
    from openmm_fibre.interactions.pairs import Interactions

    rng = np.random.default_rng(11)
    nf = 8
    if species == "uniform":
        fibres = [ChainFibre(E=1e9, G=3.7e8)] * nf
    else:
        consistent = mode == "consistent"
        moduli = [(1e3, 370.0), (1e5, 3.7e4), (1e9, 3.7e8), (30.0, 11.0), (1e7, 0.0 if consistent else 3.7e6),
                  (1e4, 1e4), None, (0.0, 0.0) if consistent else (2e3, 7e2)]
        fibres = [ChainFibre() if mg is None else ChainFibre(E=mg[0], G=mg[1], spacing=2.0 + 0.1125 * (k % 2))
                  for k, mg in enumerate(moduli)]
    cell = PeriodicCell((40.0, 40.0, 40.0))
    inter = Interactions(lubrication=True, cutoff=2.0, wake=True, wake_layers=1, wake_same_particle=False) \
        if interactions else None
    args = (fibres, rng.uniform(0, 40.0, size=(nf, 3)), rng.normal(size=(nf, 3)), SimpleShear(), 1.0, 0.02,
            ChainMethod(mode=mode))
    start = ChainEngine(*args).x                       # rest shapes
    for n, f in enumerate(fibres):
        if not f.rigid:
            start[n] = chain_from_rotations(start[n, 8] - start[n, 7], 0.05 * rng.normal(size=(14, 3)), f.spacing,
                                            start[n].mean(axis=0))
    return (ChainEngine(*args, interactions=inter, cell=cell, positions=start),
            _PerFibreEngine(*args, interactions=inter, cell=cell, positions=start))


def _assert_same_state(batched, looped, step):
    for key in ("x", "rho", "frame", "f_total", "f_int"):
        a, b = getattr(batched, key), getattr(looped, key)
        assert np.abs(a - b).max() <= 1e-12 * np.abs(b).max(), (step, key, np.abs(a - b).max() / np.abs(b).max())


@pytest.mark.parametrize("mode", ["consistent", "thesis"])
@pytest.mark.parametrize("species", ["uniform", "mixed"])
def test_batched_elastic_step_equals_the_per_fibre_loop(mode, species):
    """The batched joint step of ChainEngine (one call for every elastic fibre) against the per-fibre
    loop through the single-fibre functions, on a random 8-fibre suspension with lubrication and the
    wake (:func:`_suspension`): from the same state, every step gives the same beads, joint rotations,
    frames and forces to 1e-12 (relative to each quantity's largest entry), along 6 steps. The loop is
    re-synchronised before each step: with interactions the method itself amplifies a rounding
    difference ~50-fold per step (measured with the loop alone, from starts 1e-15 apart)."""
    batched, looped = _suspension(mode, species)
    assert batched.interactions is not None and batched.elastic.count(True) >= 7
    for step in range(6):
        looped.restore(batched.checkpoint())
        looped._contacts = batched._contacts
        batched.step()
        looped.step()
        _assert_same_state(batched, looped, step)
    assert np.abs(looped.f_int).max() > 0
    assert np.abs(looped.rho).max() > 1e-6              # the fibres do bend


@pytest.mark.parametrize("mode", ["consistent", "thesis"])
def test_batched_elastic_steps_follow_the_per_fibre_loop_without_interactions(mode):
    """Without interactions the fibres' steps do not amplify rounding: the batched engine and the
    per-fibre loop run apart from the same start for 10 steps and still agree to 1e-12 (mixed moduli,
    bent fibres that keep bending)."""
    batched, looped = _suspension(mode, "mixed", interactions=False)
    for step in range(10):
        batched.step()
        looped.step()
        _assert_same_state(batched, looped, step)
    assert np.abs(looped.rho).max() > 1e-3


@pytest.mark.parametrize("n_beads, aspect_ratio", [(5, 4.0), (30, 40.0)])
def test_any_chain_and_aspect_ratio_follows_jeffery_to_second_order(n_beads, aspect_ratio):
    """Acceptance 2 beyond the thesis's fibre: NE = 5 with a_r = 4, NE = 30 with a_r = 40, over
    strain 40 from a tilted start, against eq. 2.2 with lambda = (a_r^2 - 1)/(a_r^2 + 1)."""
    f = ChainFibre(n_beads=n_beads, aspect_ratio=aspect_ratio)
    P0 = np.array([0.2, 0.6, 0.775])
    P0 /= np.linalg.norm(P0)
    errs = []
    for dt in (0.04, 0.02):
        _, t, P = _run(P0, 40.0, dt, fibre=f)
        _, ref = integrate_jeffery(P0, t[-1], SimpleShear().unit_gradient, aspect_ratio, t_eval=t)
        errs.append(np.abs(P[:, 0] - ref).max())
    assert errs[1] < 1e-3
    assert 3.5 < errs[0] / errs[1] < 4.5
