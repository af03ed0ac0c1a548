"""Rheology module (analysis/rheology.py) against independent results: closed forms of TIF-PTG and
of a free-draining rigid rod, exact identities of the orientation tensors, a closed-form AR(1)
variance for the block errors, and a Folgar-Tucker Langevin integration written here for C_i."""

import itertools
import warnings

import numpy as np
import pytest

from openmm_fibre.analysis import rheology as rh
from openmm_fibre.analysis.orientation import orientation_tensors
from openmm_fibre.errors import ParameterError

AR = 16.9
ZETA = 6.0 * np.pi  # Stokes drag of a unit bead in unit viscosity
SIDE = 2.0 * AR  # thesis cell side l = 2 a a_r = 33.8 (spec section 1.3)
NF_SET = (1, 5, 16, 31, 46, 64, 90)
SHEAR = np.array([[0.0, 1.0, 0.0], [0.0, 0.0, 0.0], [0.0, 0.0, 0.0]])  # v_x = y
UNIAXIAL = np.diag([1.0, -0.5, -0.5])
PLANAR = np.diag([1.0, -1.0, 0.0])


def phi_of(nf):
    return rh.volume_fraction(nf, 16, 1.0, SIDE)


def random_unit(rng, n):
    p = rng.normal(size=(n, 3))
    return p / np.linalg.norm(p, axis=1, keepdims=True)


# ---------------------------------------------------------------------------- f, phi, Batchelor
def test_volume_fraction_reproduces_the_thesis_pairs():
    """Reference: the thesis's (NF, phi) pairs (46, 0.0798) and (90, 0.156), spec AC1 to 1e-6."""
    assert phi_of(1) == pytest.approx(0.00173564, abs=1e-8)
    assert phi_of(46) == pytest.approx(0.079839, abs=1e-6)
    assert phi_of(90) == pytest.approx(0.156207, abs=1e-6)
    with pytest.raises(ParameterError, match="side"):
        rh.volume_fraction(1, 16, 1.0, 0.0)


def test_tif_coefficient_matches_the_spec_table():
    """Reference: spec section 1.12 table (f and 2f for a_r 16.9, evaluated by the spec's own
    script), to 1e-4 relative (AC5), plus the closed-form prefactor 35.33971."""
    f_tab = (0.1237, 0.6401, 2.2616, 5.0831, 8.9140, 15.638, 33.502)
    two_f_tab = (0.2474, 1.2802, 4.5233, 10.166, 17.828, 31.276, 67.003)
    f = np.array([rh.tif_coefficient(phi_of(n), AR) for n in NF_SET])
    np.testing.assert_allclose(f, f_tab, rtol=1e-4)
    np.testing.assert_allclose(2 * f, two_f_tab, rtol=1e-4)
    assert rh.tif_G(AR) == pytest.approx(0.3103)
    phi = 0.05
    x = phi / 0.3103
    assert rh.tif_coefficient(phi, AR) == pytest.approx(35.33971 * phi * (2 - x) / (1 - x) ** 2, rel=1e-6)
    assert rh.tif_coefficient(0.0, AR) == 0.0
    np.testing.assert_allclose(rh.tif_coefficient([phi_of(1), phi_of(90)], AR), [f[0], f[-1]], rtol=1e-15)


def test_tif_coefficient_refuses_undefined_values_without_warning():
    """Reference: where eq. 2.11 is undefined (a_r <= 1, phi outside [0, G)); a_r outside the
    fit's 5 < a_r < 30 but where the formula exists is accepted silently."""
    for bad_ar in (1.0, 0.5, 2.0):
        with pytest.raises(ParameterError, match="aspect_ratio"):
            rh.tif_coefficient(0.01, bad_ar)
    for bad_phi in (-1e-3, rh.tif_G(AR), 0.5, [0.01, 0.4]):
        with pytest.raises(ParameterError, match="phi"):
            rh.tif_coefficient(bad_phi, AR)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        assert rh.tif_coefficient(0.01, 3.0) > 0
        assert rh.tif_coefficient(0.01, 35.0) > 0


def test_batchelor_matches_the_spec_table():
    """Reference: spec section 1.14 (eq. 3.33 evaluated for a_r 16.9), to 1e-3: the table's 3
    decimals are rounded from 4 (its 5.237 is 5.23648 -> 5.2365 -> 5.237). phi -> 0 gives the
    Newtonian Trouton ratio 3."""
    tab = (3.088, 3.561, 5.237, 8.038, 11.279, 15.657, 22.820)
    got = [rh.batchelor_extensional_viscosity(phi_of(n), AR) for n in NF_SET]
    np.testing.assert_allclose(got, tab, atol=1e-3)
    assert rh.batchelor_extensional_viscosity(0.0, AR) == 3.0
    with pytest.raises(ParameterError, match="phi"):
        rh.batchelor_extensional_viscosity(1.0, AR)


# ---------------------------------------------------------------------------- TIF stress
def test_orientation_tensor_invariants():
    """Reference: exact identities of moment tensors of unit vectors (spec AC5): tr a2 = 1, a2 and
    a4 fully symmetric, a4_ijkk = a2_ij, to 1e-12; also with a frame axis."""
    rng = np.random.default_rng(5)
    P = random_unit(rng, 37) * rng.uniform(0.5, 2.0, size=(37, 1))  # lengths must not matter
    a2, a4 = orientation_tensors(P)
    assert np.trace(a2) == pytest.approx(1.0, abs=1e-12)
    np.testing.assert_allclose(a2, a2.T, atol=1e-12)
    for perm in itertools.permutations(range(4)):
        np.testing.assert_allclose(np.transpose(a4, perm), a4, atol=1e-12)
    np.testing.assert_allclose(np.einsum("ijkk->ij", a4), a2, atol=1e-12)
    np.testing.assert_allclose(np.einsum("ikjk->ij", a4), a2, atol=1e-12)
    a2t, a4t = orientation_tensors(np.stack([P, -P[::-1]]))
    np.testing.assert_allclose(np.trace(a2t, axis1=1, axis2=2), 1.0, atol=1e-12)
    np.testing.assert_allclose(a4t[1], a4, atol=1e-12)  # headless and order-free


def test_aligned_fibres_in_extension_give_3_plus_2f():
    """Reference: closed form (spec 1.12, AC4): every fibre along x, uniaxial extension,
    eta_E = 3 + 2f exactly; planar gives 4 + 2f. Table values 3.2474 ... 70.003 from the spec."""
    tab = (3.2474, 4.2802, 7.5233, 13.166, 20.828, 34.276, 70.003)
    P = np.array([[1.0, 0, 0], [-1.0, 0, 0]] * 3)  # headless: the sign of P is irrelevant
    for nf, ref in zip(NF_SET, tab):
        phi = phi_of(nf)
        f = rh.tif_coefficient(phi, AR)
        for rate in (1.0, 0.37):
            tau = rh.tif_stress(P, rate * UNIAXIAL, phi, AR)
            assert rh.extensional_viscosity(tau, rate) == pytest.approx(3 + 2 * f, rel=1e-14)
            tau = rh.tif_stress(P, rate * PLANAR, phi, AR)
            assert rh.extensional_viscosity(tau, rate, kind="planar") == pytest.approx(4 + 2 * f, rel=1e-14)
        assert 3 + 2 * f == pytest.approx(ref, abs=5e-4)


def test_solvent_is_counted_once():
    """Reference: Newtonian limit phi = 0 (spec A22): tau = 2 eta_s D, so eta_r = 1, Psi = 0 and the
    Trouton ratio is 3; with eta_s = 2.5 everything scales by 2.5."""
    P = random_unit(np.random.default_rng(1), 20)
    for eta in (1.0, 2.5):
        tau = rh.tif_stress(P, SHEAR, 0.0, AR, viscosity=eta)
        np.testing.assert_allclose(tau, eta * (SHEAR + SHEAR.T), atol=1e-15)
        sf = rh.shear_functions(tau, 1.0)
        assert (sf.viscosity, sf.psi1, sf.psi2) == pytest.approx((eta, 0.0, 0.0), abs=1e-15)
        assert rh.extensional_viscosity(rh.tif_stress(P, UNIAXIAL, 0.0, AR, eta), 1.0) == pytest.approx(3 * eta)


@pytest.mark.parametrize("planar", [True, False])
def test_shear_functions_match_the_closed_forms(planar):
    """Reference: the closed forms of spec 1.12, written out from the P components:
    eta_r = 1 + 2f<Px^2 Py^2>, Psi_1 = 2f<Px Py (Px^2 - Py^2)>/rate,
    Psi_2 = 2f<Px Py (Py^2 - Pz^2)>/rate, to 1e-12; synthetic P = (cos t, sin t, 0) (AC5) and
    general 3D P."""
    rng = np.random.default_rng(7)
    if planar:
        t = rng.uniform(0, 2 * np.pi, 50)
        P = np.column_stack([np.cos(t), np.sin(t), np.zeros_like(t)])
    else:
        P = random_unit(rng, 50)
    px, py, pz = P.T
    phi = phi_of(46)
    f = rh.tif_coefficient(phi, AR)
    for rate in (1.0, 2.5):
        sf = rh.shear_functions(rh.tif_stress(P, rate * SHEAR, phi, AR), rate)
        assert sf.viscosity == pytest.approx(1 + 2 * f * np.mean(px**2 * py**2), abs=1e-12)
        assert sf.psi1 == pytest.approx(2 * f * np.mean(px * py * (px**2 - py**2)) / rate, abs=1e-12)
        assert sf.psi2 == pytest.approx(2 * f * np.mean(px * py * (py**2 - pz**2)) / rate, abs=1e-12)
    # a4 given directly and a frame axis give the same
    _, a4 = orientation_tensors(P)
    np.testing.assert_allclose(rh.tif_stress(None, SHEAR, phi, AR, a4=a4), rh.tif_stress(P, SHEAR, phi, AR),
                               atol=1e-13)
    frames = rh.tif_stress(np.stack([P, P[::2].repeat(2, axis=0)]), SHEAR, phi, AR)
    assert frames.shape == (2, 3, 3)
    np.testing.assert_allclose(frames[1], rh.tif_stress(P[::2], SHEAR, phi, AR), atol=1e-13)
    with pytest.raises(ParameterError, match="exactly one"):
        rh.tif_stress(P, SHEAR, phi, AR, a4=a4)


# ---------------------------------------------------------------------------- particle stress
def rigid_chain_in_flow(P, centre, K, n_beads=16, b=2.0, rotate=True):
    """Free-draining rigid straight chain moving force- and torque-free in the flow K: translation
    = flow at the centroid, rotation from zero torque (solved here by least squares on
    zeta I_g w = zeta sum R x K.R; the spin along P is irrelevant). Returns positions, the fluid's
    force on each bead F = -zeta (V - K.r), and the offsets s_nu."""
    s = (np.arange(n_beads) - 0.5 * (n_beads - 1)) * b
    R = s[:, None] * P
    x = centre + R
    if rotate:
        Ig = np.sum(s**2) * (np.eye(3) - np.outer(P, P))
        w = np.linalg.lstsq(Ig, np.cross(R, R @ K.T).sum(axis=0), rcond=None)[0]
    else:
        w = np.zeros(3)
    V = K @ centre + np.cross(w, R)
    return x, -ZETA * (V - x @ K.T), s


def test_particle_stress_of_a_free_draining_rod_in_shear():
    """Reference: closed form for a force- and torque-free free-draining rod (derived in
    particle_stress's docstring): tau^p = (zeta sum s^2 / V)(P.D.P) P P, antisymmetric part 0; its
    xy part, zeta sum s^2 P_x^2 P_y^2 / V, is a positive shear viscosity. Two rods off the origin
    check the per-particle centroids and offsets."""
    rng = np.random.default_rng(3)
    K = 1.3 * SHEAR
    D = 0.5 * (K + K.T)
    Ps = random_unit(rng, 2)
    Ps[1] = [np.cos(0.4), np.sin(0.4), 0.0]  # in the extensional quadrant: P_x P_y > 0
    parts = [rigid_chain_in_flow(P, c, K, n) for P, c, n in zip(Ps, ([5.0, -3.0, 2.0], [-7.0, 11.0, 1.0]), (16, 9))]
    x = np.concatenate([p[0] for p in parts])
    F = np.concatenate([p[1] for p in parts])
    offsets = np.array([0, 16, 25])
    V = SIDE**3
    ps = rh.particle_stress(x, F, offsets, V)
    ref = sum(ZETA * np.sum(s**2) * (P @ D @ P) * np.outer(P, P) for P, (_, _, s) in zip(Ps, parts)) / V
    scale = np.abs(ref).max()
    np.testing.assert_allclose(ps.tensor, ref, atol=1e-12 * scale)
    np.testing.assert_allclose(ps.stresslet, ref, atol=1e-12 * scale)
    np.testing.assert_allclose(ps.antisymmetric, 0.0, atol=1e-12 * scale)
    np.testing.assert_allclose(ps.torque, 0.0, atol=1e-12 * scale)
    # positive viscosity: each rod adds zeta sum s^2 P_x^2 P_y^2 / V >= 0 to eta
    eta_p = rh.shear_functions(ps.stresslet, 1.3).viscosity
    assert eta_p == pytest.approx(sum(ZETA * np.sum(s**2) * P[0] ** 2 * P[1] ** 2
                                      for P, (_, _, s) in zip(Ps, parts)) / V, rel=1e-12)
    assert eta_p > 0
    # a frame axis gives the same per frame
    framed = rh.particle_stress(np.stack([x, x + 1.0]), np.stack([F, F]), offsets, V)
    np.testing.assert_allclose(framed.tensor[1], ps.tensor, atol=1e-12 * scale)


def test_particle_stress_of_an_aligned_rod_in_extension():
    """Reference: exact limit of spec section 1.12: 16 touching beads along x in uniaxial
    extension, zeta = 6 pi, give zeta sum R^2 = 6 pi * 1360 = 25635 per fibre in V tau^p_xx
    (and in the extensional viscosity times V); TIF at NF = 1 gives 2 f V = 9554, a factor 2.7
    (A34)."""
    x, F, s = rigid_chain_in_flow(np.array([1.0, 0, 0]), np.array([3.0, 4.0, -2.0]), UNIAXIAL)
    assert np.sum(s**2) == 1360.0
    ps = rh.particle_stress(x, F, [0, 16], 1.0)
    assert ps.tensor[0, 0] == pytest.approx(ZETA * 1360, rel=1e-13)
    assert ps.tensor[0, 0] == pytest.approx(25635, abs=0.5)
    np.testing.assert_allclose(ps.tensor[1:, :], 0.0, atol=1e-9)
    assert rh.extensional_viscosity(ps.stresslet, 1.0) == pytest.approx(25635, abs=0.5)
    tif = 2 * rh.tif_coefficient(phi_of(1), AR) * SIDE**3
    assert tif == pytest.approx(9554, abs=1)
    assert ps.tensor[0, 0] / tif == pytest.approx(2.7, abs=0.05)


def test_particle_stress_antisymmetric_part_is_the_torque():
    """Reference: identity of eq. 2.12-2.13, (R_i F_j - R_j F_i)/2 = eps_ijk T_k / 2, with the torque
    summed independently here; a rod held without rotating in shear carries a torque, and its
    stress does not change when the rod is moved (centroid-referenced R)."""
    P = np.array([np.cos(0.3), np.sin(0.3), 0.0])
    x, F, s = rigid_chain_in_flow(P, np.zeros(3), SHEAR, rotate=False)
    T = np.cross(x - x.mean(axis=0), F).sum(axis=0)
    assert abs(T[2]) > 1.0  # held still, the shear drags it round
    ps = rh.particle_stress(x, F, [0, 16], 2.0)
    np.testing.assert_allclose(ps.torque, T / 2.0, rtol=1e-12)
    eps = np.zeros((3, 3, 3))
    for i, j, k in itertools.permutations(range(3)):
        eps[i, j, k] = np.linalg.det(np.eye(3)[[i, j, k]])  # Levi-Civita symbol
    np.testing.assert_allclose(ps.antisymmetric, 0.5 * np.einsum("ijk,k->ij", eps, T / 2.0), atol=1e-12)
    np.testing.assert_allclose(ps.stresslet + ps.antisymmetric, ps.tensor, atol=1e-12)
    moved = rh.particle_stress(x + [10.0, -4.0, 7.0], F, [0, 16], 2.0)
    np.testing.assert_allclose(moved.tensor, ps.tensor, atol=1e-10)
    with pytest.raises(ParameterError, match="offsets"):
        rh.particle_stress(x, F, [0, 10], 2.0)
    with pytest.raises(ParameterError, match="offsets"):
        rh.particle_stress(x, F, [0, 8, 8, 16], 2.0)


# ---------------------------------------------------------------------------- steady window
def test_steady_mean_blocks_by_hand():
    """Reference: block means computed by hand: 23 samples in the window, 5 blocks of 4, the first
    3 samples dropped; trailing dimensions are averaged element by element."""
    strain = np.arange(40.0)
    values = strain**2
    res = rh.steady_mean(strain, values, window=(10, 32), n_blocks=5)
    used = np.arange(13.0, 33.0) ** 2
    blocks = used.reshape(5, 4).mean(axis=1)
    assert res.mean == pytest.approx(used.mean())
    assert res.stderr == pytest.approx(np.std(blocks, ddof=1) / np.sqrt(5))
    assert res.window == (13.0, 32.0) and res.n_blocks == 5
    tensor = np.stack([values, -values, 2 * values], axis=1)[:, :, None] * np.ones((1, 1, 3))
    rt = rh.steady_mean(strain, tensor, window=(10, 32), n_blocks=5)
    assert rt.mean.shape == (3, 3)
    np.testing.assert_allclose(rt.mean[:, 1], [res.mean, -res.mean, 2 * res.mean])
    np.testing.assert_allclose(rt.stderr[:, 2], [res.stderr, res.stderr, 2 * res.stderr])
    with pytest.raises(ParameterError, match="fewer than n_blocks"):
        rh.steady_mean(strain, values, window=(35, 37), n_blocks=10)


def test_steady_mean_error_of_a_correlated_series():
    """Reference: closed-form variance of the mean of an AR(1) series x_t = rho x_(t-1) + e_t,
    sigma_mean^2 = (1/(1 - rho^2)) (1 + rho)/(1 - rho) / N for long series; the block error must
    find it (mean of stderr^2 over 200 independent series, within 10 %), where the naive iid error
    is 3x too small."""
    rng = np.random.default_rng(2)
    rho, n, reps = 0.8, 4000, 200
    e = rng.normal(size=(n, reps))
    x = np.empty_like(e)
    x[0] = e[0] / np.sqrt(1 - rho**2)  # start in the stationary distribution
    for t in range(1, n):
        x[t] = rho * x[t - 1] + e[t]
    strain = np.arange(n) * 0.1
    res = rh.steady_mean(strain, x, window=(0, strain[-1]), n_blocks=10)
    true_var = (1 / (1 - rho**2)) * (1 + rho) / (1 - rho) / n
    assert np.mean(res.stderr**2) == pytest.approx(true_var, rel=0.10)
    assert np.var(res.mean) == pytest.approx(true_var, rel=0.25)
    naive = np.std(x, axis=0) / np.sqrt(n)
    assert np.mean(res.stderr / naive) == pytest.approx(3.0, rel=0.1)


# ---------------------------------------------------------------------------- C_i
def lhs_338(C, a2, a4):
    """Left side of eq. 3.38, written out here independently of the module."""
    return C @ a2 + a2 @ C - 2 * np.einsum("kl,klij->ij", C, a4) - (2 / 3) * C + (2 / 3) * a2 * np.trace(C)


def folgar_tucker_steady_tensors(n_fibres, cis, strain_burn, strain_end, seed, dt=0.01, every=10):
    """Independent Folgar-Tucker Langevin integration (eq. 2.5) in simple shear: Stratonovich Heun
    with the same noise in both stages, noise (delta - PP).dW with <dW dW> = 2 C_i dt delta,
    renormalised after each stage. One population of ``n_fibres`` per entry of ``cis``; a2 and a4
    averaged over strain_burn < strain <= strain_end, every ``every`` steps."""
    rng = np.random.default_rng(seed)
    ell = SHEAR - (SHEAR + SHEAR.T) / (AR**2 + 1)
    cis = np.asarray(cis, float)
    P = rng.normal(size=(len(cis), n_fibres, 3))
    P /= np.linalg.norm(P, axis=-1, keepdims=True)
    amp = np.sqrt(2 * cis * dt)[:, None, None]

    def increment(P, dW):
        lP = P @ ell.T
        return (lP - np.sum(P * lP, -1, keepdims=True) * P) * dt + dW - np.sum(P * dW, -1, keepdims=True) * P

    s2 = np.zeros((len(cis), 9))
    s4 = np.zeros((len(cis), 9, 9))
    count = 0
    burn = int(round(strain_burn / dt))
    for i in range(1, int(round(strain_end / dt)) + 1):
        dW = amp * rng.standard_normal(P.shape)
        k1 = increment(P, dW)
        Q = P + k1
        Q /= np.linalg.norm(Q, axis=-1, keepdims=True)
        P = P + 0.5 * (k1 + increment(Q, dW))
        P /= np.linalg.norm(P, axis=-1, keepdims=True)
        if i > burn and i % every == 0:
            pp = (P[..., :, None] * P[..., None, :]).reshape(len(cis), n_fibres, 9)
            s2 += pp.sum(axis=1)
            s4 += np.swapaxes(pp, 1, 2) @ pp
            count += n_fibres
    return (s2 / count).reshape(-1, 3, 3), (s4 / count).reshape(-1, 3, 3, 3, 3)


def check_tensor_solution(res, a2, a4):
    """Rank 5, the null vector in the kernel with a non-zero trace, the min-norm C orthogonal to it:
    so tr(C)/3 can be moved anywhere, here onto the isotropic C_i, without changing the residual."""
    assert res.rank == 5
    assert np.linalg.norm(lhs_338(res.null_vector, a2, a4)) < 1e-12
    assert np.linalg.norm(res.null_vector) == pytest.approx(1.0)
    assert np.trace(res.null_vector) > 1e-3
    assert abs(np.sum(res.null_vector * res.tensor)) < 1e-12
    shift = 3 * (res.ci - res.thesis_ci) / np.trace(res.null_vector)
    moved = res.tensor + shift * res.null_vector
    assert np.trace(moved) / 3 == pytest.approx(res.ci)
    np.testing.assert_allclose(lhs_338(moved, a2, a4), lhs_338(res.tensor, a2, a4), atol=1e-12)


def test_interaction_coefficient_on_synthetic_folgar_tucker():
    """Reference: an independent Folgar-Tucker Langevin integration (eq. 2.5, Heun, dt 0.01,
    a_r 16.9), whose steady state is Advani-Tucker's (2.8) with the C_i put in (AC11).

    Smaller than the spec's 1e4 fibres x strain 250 (averaged over 100-250) to stay under ~6 s:
    500 fibres per C_i, averaged over strain 30-80 (the a2 transient from an isotropic start has
    decayed by strain 30: longer burn-ins changed the estimate by less than its noise). Over 5
    seeds the estimate scattered by 1.8 % (C_i 0.01) and 2.4 % (0.003) about the true value, so
    the tolerances are 8 % and 10 % (about 4 sigma) instead of the spec's 3 %; the full size is
    test_interaction_coefficient_full_size (slow)."""
    a2, a4 = folgar_tucker_steady_tensors(500, [0.01, 0.003], 30.0, 80.0, seed=2026)
    res = [rh.interaction_coefficient(a2[k], a4[k], SHEAR, AR) for k in range(2)]
    assert res[0].ci == pytest.approx(0.01, rel=0.08)
    assert res[1].ci == pytest.approx(0.003, rel=0.10)
    assert res[1].ci / res[0].ci == pytest.approx(0.3, rel=0.12)  # scales with the C_i put in
    assert res[0].rate == 1.0
    for r, A2, A4 in zip(res, a2, a4):
        check_tensor_solution(r, A2, A4)
        assert r.isotropic_residual < 0.2  # the flow term is mostly the isotropic-diffusion shape


@pytest.mark.slow
def test_interaction_coefficient_full_size():
    """Reference: as the fast test, at the spec's size (AC11): 1e4 fibres per C_i, strain 250,
    averaged over 100-250; the isotropic estimate within 3 % (spec reference run 0.009977), and
    C_i = 0.003 within 3 % too."""
    a2, a4 = folgar_tucker_steady_tensors(10_000, [0.01, 0.003], 100.0, 250.0, seed=11)
    res = [rh.interaction_coefficient(a2[k], a4[k], SHEAR, AR) for k in range(2)]
    print("C_i estimates", res[0].ci, res[1].ci, "thesis-style tr/3", res[0].thesis_ci, res[1].thesis_ci,
          "<Px^2 Py^2>", a4[0][0, 0, 1, 1])
    assert res[0].ci == pytest.approx(0.01, rel=0.03)
    assert res[1].ci == pytest.approx(0.003, rel=0.03)
    assert a4[0][0, 0, 1, 1] == pytest.approx(0.0440, abs=0.002)  # spec section 3.3
    for r, A2, A4 in zip(res, a2, a4):
        check_tensor_solution(r, A2, A4)


def test_interaction_coefficient_exact_limits():
    """Reference: exact limits. Fibres all along x in uniaxial extension are a steady state with no
    diffusion: the flow term vanishes, so C_i = 0 exactly. The generalised rate sqrt(2 D:D) is 1 in
    shear, sqrt(3) in uniaxial and 2 in planar extension. An isotropic a2 cannot fix C_i."""
    a2, a4 = orientation_tensors(np.array([[1.0, 0, 0], [-1.0, 0, 0]]))
    res = rh.interaction_coefficient(a2, a4, UNIAXIAL, AR)
    assert res.ci == pytest.approx(0.0, abs=1e-15)
    assert res.rate == pytest.approx(np.sqrt(3))
    assert rh.generalised_rate(SHEAR) == 1.0
    assert rh.generalised_rate(PLANAR) == pytest.approx(2.0)
    a2, a4 = orientation_tensors(random_unit(np.random.default_rng(0), 10))
    with pytest.raises(ParameterError, match="isotropic"):
        rh.interaction_coefficient(np.eye(3) / 3, a4, SHEAR, AR)
    with pytest.raises(ParameterError, match="no deformation"):
        rh.interaction_coefficient(a2, a4, SHEAR - SHEAR.T, AR)


def test_thesis_viscosity_fit_reproduces_the_spec_table():
    """Eqs. 4.12-4.13 evaluated independently in PART2_SPEC section 1.17 (theta in degrees)."""
    from openmm_fibre.analysis.rheology import thesis_viscosity_fit

    phi = lambda nf: 0.00173564 * nf  # noqa: E731
    for nf, theta, value in ((16, 0, 1.198), (46, 0, 1.657), (90, 0, 3.471), (90, 4, 7.467), (46, 10, 2.784),
                             (5, 40, 1.077)):
        assert thesis_viscosity_fit(phi(nf), theta) == pytest.approx(value, abs=1.5e-3)
