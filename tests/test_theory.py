"""Theory module against independent results: series, closed-form limits and exact rigid-body orbits."""

import numpy as np
import pytest
from scipy.integrate import simpson

from openmm_fibre.analysis import theory
from openmm_fibre.analysis.orientation import orbit_constant, orbit_period

SHEAR = np.array([[0.0, 1.0, 0.0], [0.0, 0.0, 0.0], [0.0, 0.0, 0.0]])  # v = (y, 0, 0)


def square_rod(levels, half_side=3.0, spacing=6.0):
    """Thesis Fig. 5.7 rod: corners (+-3, +-3) on levels 6 apart, centred, axis along z."""
    z = spacing * (np.arange(levels) - 0.5 * (levels - 1))
    corners = [(half_side, half_side), (-half_side, half_side), (-half_side, -half_side), (half_side, -half_side)]
    return np.array([(x, y, zz) for zz in z for (x, y) in corners])


def square_plate(n=10, layers=2, spacing=2.0):
    """An n x n x layers grid of subunits, normal along z."""
    g = spacing * (np.arange(n) - 0.5 * (n - 1))
    h = spacing * (np.arange(layers) - 0.5 * (layers - 1))
    return np.array([(x, y, z) for z in h for y in g for x in g])


def tilt(theta_deg):
    """Rotation about y (by default) taking z towards x by theta."""
    t = np.radians(theta_deg)
    c, s = np.cos(t), np.sin(t)
    return np.array([[c, 0, s], [0, 1, 0], [-s, 0, c]])


def elliptic_k_series(k, tol=1e-18, max_terms=200000):
    """Eq. 5.21: K(k) = pi/2 (1 + (1/2)^2 k^2 + (1.3 / 2.4)^2 k^4 + ...), summed to convergence."""
    total, coeff, k2n, n = 1.0, 1.0, 1.0, 0
    while n < max_terms:
        n += 1
        coeff *= (2 * n - 1) / (2 * n)
        k2n *= k * k
        term = coeff * coeff * k2n
        total += term
        if term < tol * total:
            break
    return 0.5 * np.pi * total


@pytest.mark.parametrize("r", [1.5, 3.0, 10.0, 35.4 * 0.7124])
@pytest.mark.parametrize("C", [0.0, 0.08, 0.3, 1.0, 4.0])
def test_spins_per_orbit_matches_series_5_21(r, C):
    """Independent result: the series of eq. 5.21 for K of *modulus* k (catches ellipk(k) vs ellipk(k^2))."""
    g = (r * r + 1) / (np.pi * r * np.sqrt(C * C * r * r + 1))
    k = np.sqrt(C * C * (r * r - 1) / (C * C * r * r + 1))
    assert theory.spins_per_orbit(r, C) == pytest.approx(g * elliptic_k_series(k), rel=1e-10)


def test_spins_per_orbit_log_rolling_limit_and_vectorised():
    """Closed form at C = 0, K(0) = pi/2: n = (r^2 + 1) / (2 r), the fluid's rotation rate 1/2
    over one period 2 pi (r + 1/r); and n -> 0 for tumbling in the shear plane (C -> inf)."""
    r = np.array([1.2, 2.0, 7.0, 50.0])
    np.testing.assert_allclose(theory.spins_per_orbit(r, 0.0), (r * r + 1) / (2 * r), rtol=1e-14)
    np.testing.assert_allclose(theory.spins_per_orbit(r, 1e-7), (r * r + 1) / (2 * r), rtol=1e-10)
    assert theory.spins_per_orbit(5.0, np.inf) == 0.0
    assert theory.spins_per_orbit(5.0, 1e8) < 1e-6
    with pytest.raises(ValueError, match="aspect_ratio > 1"):
        theory.spins_per_orbit(0.5, 0.1)


@pytest.mark.parametrize("r, C", [(3.0, 0.2), (10.0, 0.05), (6.0, 2.0)])
def test_spins_per_orbit_is_axial_rotation_along_jeffery_orbit(r, C):
    """Independent result: along Jeffery's orbit (eq. 2.2) a spheroid spins about its axis at the
    fluid's rate, Omega.P = -P_z / 2, so n = (1/2pi) * integral over one period of P_z / 2 dt."""
    T = theory.jeffery_period(r)
    # Start on the orbit of constant C in the yz plane: P_y = C P_z (eq. 2.4 with P_x = 0).
    P0 = np.array([0.0, C, 1.0])
    t, P = theory.integrate_jeffery(P0, T, SHEAR, r, n_out=20001)
    n = simpson(0.5 * P[:, 2], x=t) / (2 * np.pi)
    assert n == pytest.approx(theory.spins_per_orbit(r, C), rel=1e-8)


def test_bretherton_lambda_and_period_closed_forms():
    """Closed forms of eq. 2.2's lambda and eq. 2.3/5.17: sphere lambda = 0, T = 4 pi; r -> 1/r flips lambda."""
    assert theory.bretherton_lambda(1.0) == 0.0
    assert theory.bretherton_lambda(np.inf) == 1.0
    assert theory.bretherton_lambda(0.2) == pytest.approx(-theory.bretherton_lambda(5.0))
    assert theory.jeffery_period(1.0) == pytest.approx(4 * np.pi)
    assert theory.jeffery_period(5.0, rate=2.0) == pytest.approx(np.pi * 5.2)
    assert theory.jeffery_period(10.0, correction=theory.LAMBDA_JOUNG) == pytest.approx(
        2 * np.pi * (7.124 + 1 / 7.124))
    assert theory.jeffery_period(0.1) == pytest.approx(theory.jeffery_period(10.0))
    with pytest.raises(ValueError):
        theory.jeffery_period(-1.0)


def test_jeffery_rhs_preserves_length_and_matches_rigid_rotation_for_sphere():
    """Conservation: P.dP/dt = 0 for unit P; for a sphere (lambda = 0) dP/dt = omega_f x P."""
    rng = np.random.default_rng(1)
    K = rng.normal(size=(3, 3))
    K -= np.trace(K) / 3 * np.eye(3)
    P = rng.normal(size=(50, 3))
    P /= np.linalg.norm(P, axis=1, keepdims=True)
    np.testing.assert_allclose(np.sum(P * theory.jeffery_rhs(P, K, 4.0), axis=1), 0, atol=1e-13)
    np.testing.assert_allclose(theory.jeffery_rhs(P, K, 1.0),
                               np.cross(theory.fluid_angular_velocity(K), P), atol=1e-13)


def test_fluid_rotation_of_shear_is_minus_half_about_z():
    """For v = (rate y, 0, 0), curl v = (0, 0, -rate): the fluid turns clockwise about z."""
    np.testing.assert_allclose(theory.fluid_angular_velocity(3.0 * SHEAR), [0, 0, -1.5])


def test_symmetric_cluster_rotates_with_the_fluid():
    """Exact rigid-body limit: a cluster with isotropic second moment (cube corners) feels no
    torque from the rate of strain, so Omega = (curl v) / 2 in any linear flow (-rate/2 z for shear)."""
    cube = np.array([(x, y, z) for x in (-1, 1) for y in (-1, 1) for z in (-1, 1)], float) + 5.0
    np.testing.assert_allclose(theory.rigid_free_draining_rotation(cube, 2.0 * SHEAR), [0, 0, -1.0], atol=1e-14)
    rng = np.random.default_rng(2)
    K = rng.normal(size=(3, 3))
    np.testing.assert_allclose(theory.rigid_free_draining_rotation(cube, K),
                               theory.fluid_angular_velocity(K), atol=1e-13)


def test_collinear_cluster_spins_with_the_fluid_about_its_line():
    """Singular J (a line of subunits): Jeffery with lambda = 1 for the line (eq. 2.2), and the
    undetermined spin about the line set to the fluid's."""
    d = np.array([1.0, 2.0, 2.0]) / 3.0
    line = np.outer(np.arange(7) - 3.0, d) * 2.0
    Om = theory.rigid_free_draining_rotation(line, SHEAR)
    wf = theory.fluid_angular_velocity(SHEAR)
    assert np.dot(Om, d) == pytest.approx(np.dot(wf, d), abs=1e-14)
    np.testing.assert_allclose(np.cross(Om, d), theory.jeffery_rhs(d, SHEAR, np.inf), atol=1e-14)
    assert theory.free_draining_aspect_ratio(line) == np.inf


@pytest.mark.parametrize("levels", [4, 10])
def test_rigid_square_rod_follows_jeffery(levels):
    """Exact rigid-body limit: the free-draining square rod (Fig. 5.7 geometry) has a transversely
    isotropic gyration tensor, so its axis obeys Jeffery's eq. 2.2 with r = sqrt(S_par/S_perp);
    checked against integrate_jeffery at many times and against the period of eq. 2.3."""
    rod = square_rod(levels)
    r = theory.free_draining_aspect_ratio(rod)
    assert r == pytest.approx(np.sqrt(36 * (levels**2 - 1) / 12 / 9))
    Q = tilt(60.0)  # 60 degrees from z towards x, in the xz plane (thesis start)
    T = theory.jeffery_period(r)
    t_eval = np.linspace(0, 2.2 * T, 4001)
    t, R = theory.integrate_rigid_free_draining(rod @ Q.T, SHEAR, 2.2 * T, t_eval=t_eval)
    P_body = R @ (Q @ [0, 0, 1.0])
    _, P_jeff = theory.integrate_jeffery(Q @ [0, 0, 1.0], 2.2 * T, SHEAR, r, t_eval=t_eval)
    np.testing.assert_allclose(P_body, P_jeff, atol=1e-6)
    np.testing.assert_allclose(np.einsum("fij,fkj->fik", R, R), np.broadcast_to(np.eye(3), R.shape), atol=1e-12)
    assert orbit_period(t, P_body).period == pytest.approx(T, rel=1e-5)


def test_rigid_square_plate_follows_oblate_jeffery():
    """Exact rigid-body limit for r < 1: the normal of a free-draining 10 x 10 x 2 plate obeys
    eq. 2.2 with r = sqrt(S_par/S_perp) < 1, conserving eq. 2.4's C with that r."""
    plate = square_plate()
    r = theory.free_draining_aspect_ratio(plate, axis_kind="normal")
    assert r < 1
    Q = tilt(60.0)
    n0 = Q @ [0, 0, 1.0]
    T = theory.jeffery_period(r)
    t_eval = np.linspace(0, 1.5 * T, 3001)
    t, R = theory.integrate_rigid_free_draining(plate @ Q.T, SHEAR, 1.5 * T, t_eval=t_eval)
    n_body = R @ n0
    _, n_jeff = theory.integrate_jeffery(n0, 1.5 * T, SHEAR, r, t_eval=t_eval)
    np.testing.assert_allclose(n_body, n_jeff, atol=1e-6)
    C = orbit_constant(n_body, r)
    np.testing.assert_allclose(C, np.sqrt(3) / r, rtol=1e-7)
    assert orbit_period(t, n_body).period == pytest.approx(T, rel=1e-5)


def test_bad_inputs_fail_early():
    with pytest.raises(ValueError, match="gradient"):
        theory.jeffery_rhs([1, 0, 0], np.eye(2), 2.0)
    with pytest.raises(ValueError, match="P0"):
        theory.integrate_jeffery([0, 0, 0], 1.0, SHEAR, 2.0)
    with pytest.raises(ValueError, match="axis_kind"):
        theory.free_draining_aspect_ratio(square_rod(3), axis_kind="long")
