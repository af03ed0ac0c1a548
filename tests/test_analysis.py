"""Analysis functions against independent results: Jeffery theory, exact kinematics, closed forms."""

import numpy as np
import pytest

from openmm_fibre.analysis import orientation as analysis, theory

SHEAR = np.array([[0.0, 1.0, 0.0], [0.0, 0.0, 0.0], [0.0, 0.0, 0.0]])  # v = (y, 0, 0)


def rot(axis, angle):
    """Right-handed rotation matrix about a unit axis (Rodrigues)."""
    a = np.asarray(axis, float) / np.linalg.norm(axis)
    K = np.array([[0, -a[2], a[1]], [a[2], 0, -a[0]], [-a[1], a[0], 0]])
    return np.eye(3) + np.sin(angle) * K + (1 - np.cos(angle)) * K @ K


def square_rod(levels):
    """Thesis Fig. 5.7 rod: corners (+-3, +-3) on levels 6 apart, centred, axis along z."""
    z = 6.0 * (np.arange(levels) - 0.5 * (levels - 1))
    return np.array([(x, y, zz) for zz in z for (x, y) in [(3, 3), (-3, 3), (-3, -3), (3, -3)]], float)


# ---------------------------------------------------------------------------- orbit constant
@pytest.mark.parametrize("r", [0.1, 0.5, 2.0, 5.0, 20.0])
def test_orbit_constant_is_conserved_by_jeffery(r):
    """Conservation law: eq. 2.4's C is a constant of Jeffery's eq. 2.2 in shear (r < 1 too),
    while the transposed form P_x^2 + P_y^2 / r^2 is not."""
    P0 = np.array([np.sin(np.radians(60)), 0.0, np.cos(np.radians(60))])
    T = theory.jeffery_period(r)
    _, P = theory.integrate_jeffery(P0, 2 * T, SHEAR, r, n_out=2001)
    C = analysis.orbit_constant(P, r)
    np.testing.assert_allclose(C, np.sqrt(3) / r, rtol=1e-8)
    swapped = np.sqrt(P[:, 0] ** 2 + P[:, 1] ** 2 / r**2) / np.abs(P[:, 2])
    assert np.ptp(swapped) > 1e-2 * swapped.mean()


def test_orbit_constant_limits():
    """Closed forms: C = 0 along the vorticity axis, inf in the shear plane; the thesis's plate
    start (60 deg from z in xz) gives sqrt(3)/r, i.e. its quoted 0.1732 with r = 10."""
    assert analysis.orbit_constant([0, 0, 1], 5.0) == 0.0
    assert analysis.orbit_constant([1, 1, 0], 5.0) == np.inf
    start = [np.sin(np.radians(60)), 0, np.cos(np.radians(60))]
    assert analysis.orbit_constant(start, 10.0) == pytest.approx(0.17320508, rel=1e-7)


# ---------------------------------------------------------------------------- crossings and period
def test_crossing_times_of_a_sine_are_exact():
    """Closed form: sin t crosses zero at k pi. With samples symmetric about each zero (odd
    symmetry) linear interpolation is exact; with arbitrary sampling the error is O(dt^3)."""
    dt = np.pi / 20
    t = (np.arange(200) + 0.5) * dt
    s = np.sin(t)
    tc = analysis.crossing_times(t, s)
    k = np.arange(1, len(tc) + 1)
    np.testing.assert_allclose(tc, k * np.pi, atol=1e-12)
    np.testing.assert_allclose(analysis.crossing_times(t, s, direction=-1), k[::2] * np.pi, atol=1e-12)
    np.testing.assert_allclose(analysis.crossing_times(t, s, direction=+1), k[1::2] * np.pi, atol=1e-12)
    t2 = np.sort(np.random.default_rng(0).uniform(0, 30, 3000))
    np.testing.assert_allclose(analysis.crossing_times(t2, np.sin(t2)), np.arange(1, 10) * np.pi,
                               atol=np.max(np.diff(t2)) ** 3)


def test_crossing_times_handles_exact_zero_samples():
    """A sample exactly at zero is one crossing, a touch without sign change is none."""
    t = np.arange(7.0)
    assert analysis.crossing_times(t, [-1, 0, 1, 2, 0, 3, 4]).tolist() == [1.0]
    assert analysis.crossing_times(t, [-1, 0, 0, 1, 2, 3, 4]).tolist() == [1.5]


@pytest.mark.parametrize("r", [0.2, 3.0, 10.0])
def test_orbit_period_matches_jeffery_period(r):
    """Independent result: eq. 2.3/5.17 for the period of a synthetic Jeffery orbit (eq. 2.2)."""
    T = theory.jeffery_period(r)
    P0 = [np.sin(np.radians(60)), 0.0, np.cos(np.radians(60))]
    t, P = theory.integrate_jeffery(P0, 3.3 * T, SHEAR, r, t_eval=np.arange(0, 3.3 * T, 0.01))
    res = analysis.orbit_period(t, P)
    assert res.period == pytest.approx(T, rel=1e-4)
    np.testing.assert_allclose(res.periods, T, rtol=1e-4)
    assert len(res.crossings) >= 6


def test_orbit_period_needs_a_whole_orbit():
    t, P = theory.integrate_jeffery([1, 0.1, 0.5], 5.0, SHEAR, 10.0)
    with pytest.raises(ValueError, match="strain of 5"):
        analysis.orbit_period(t, P)


# ---------------------------------------------------------------------------- spin
@pytest.mark.parametrize("axis", [[1, 0, 0], [0.3, -0.5, 0.8], [0, 0, 1]])
def test_spin_of_body_rotating_about_its_own_axis(axis):
    """Exact kinematics: a body turning about its fixed axis P at rate w has spin angle w t
    (both Euler's psi, when defined, and the accumulated axial rotation)."""
    P = np.asarray(axis, float) / np.linalg.norm(axis)
    w = 0.37
    t = np.linspace(0, 60, 3001)
    tracer0 = np.cross(P, [0.2, 1.0, 0.4]) + 3.0 * P  # off-axis, with an along-axis part
    tracer = np.array([rot(P, w * ti) @ tracer0 for ti in t])
    Ps = np.broadcast_to(P, tracer.shape)
    ax = analysis.axial_spin_angle(Ps, tracer)
    np.testing.assert_allclose(ax, w * t, atol=1e-10)
    psi = analysis.spin_angle(Ps, tracer)
    if abs(P[2]) < 1:
        np.testing.assert_allclose(psi - psi[0], w * t, atol=1e-10)
    else:
        assert np.all(np.isnan(psi))  # degenerate: P along z


def test_euler_and_axial_spin_differ_for_precession():
    """Exact kinematics: a body rotating rigidly about z at rate w, its axis tilted by theta from
    z, has axial rotation w cos(theta) t, while Euler's psi stays constant (psi' = 0, phi' = w).
    The frame-by-frame axial angle converges to it at second order in the frame spacing."""
    theta, w = np.radians(35), -0.5
    P0 = np.array([np.sin(theta), 0, np.cos(theta)])
    tracer0 = np.cross(P0, [0, 1.0, 0])
    errors = []
    for frames in (2001, 4001):
        t = np.linspace(0, 40, frames)
        Rs = np.array([rot([0, 0, 1], w * ti) for ti in t])
        P, tracer = Rs @ P0, Rs @ tracer0
        exact = w * np.cos(theta) * t
        errors.append(np.max(np.abs(analysis.axial_spin_angle(P, tracer) - exact)))
        psi = analysis.spin_angle(P, tracer)
        np.testing.assert_allclose(psi, psi[0], atol=1e-12)
    assert errors[1] < 1e-6 * abs(exact[-1])
    assert np.log2(errors[0] / errors[1]) == pytest.approx(2.0, abs=0.05)


@pytest.mark.parametrize("levels, theta_deg", [(8, 60.0), (8, 10.0), (20, 80.0)])
def test_spins_per_orbit_of_rigid_rod_matches_anczurowski_mason(levels, theta_deg):
    """Independent result: eqs. 5.18-5.20 (theory.spins_per_orbit) for the exact free-draining
    orbit of a rigid square rod (theory.integrate_rigid_free_draining), r = sqrt(S_par/S_perp)."""
    rod = square_rod(levels)
    r = theory.free_draining_aspect_ratio(rod)
    Q = rot([0, 1, 0], np.radians(theta_deg))
    P0 = Q @ [0, 0, 1.0]
    C = analysis.orbit_constant(P0, r)
    T = theory.jeffery_period(r)
    t_eval = np.arange(0, 2.6 * T, 0.02)
    t, R = theory.integrate_rigid_free_draining(rod @ Q.T, SHEAR, t_eval[-1], t_eval=t_eval)
    P = R @ P0
    tracer = R @ (Q @ rod[0])
    n = analysis.spins_per_orbit(t, P, tracer)
    assert n == pytest.approx(theory.spins_per_orbit(r, C), rel=1e-5)
    # Euler's psi counts one turn less per orbit as C -> 0 (geometric phase of the frame).
    n_euler = analysis.spins_per_orbit(t, P, tracer, angle="euler")
    assert abs(n_euler - n) > 0.05


# ---------------------------------------------------------------------------- Reynolds
def test_subunit_reynolds_closed_form_and_thesis_table():
    """Closed form Re = rho V a / eta, rho = m / (4/3 pi a^3); Table 5.2's 40-level rod
    (m = 0.1, eta = 5, V = 120) is 0.573 here and 0.1910 in the thesis (factor 1/3), while the
    chapter 6 channel example (V = 19.44, m = eta = 1) gives its 4.641 directly."""
    assert analysis.subunit_reynolds(2.0, 0.5, 2.0, 3.0) == pytest.approx(
        0.5 / (4 / 3 * np.pi * 8) * 2.0 * 2.0 / 3.0)
    re = analysis.subunit_reynolds(120.0, 0.1, 1.0, 5.0)
    assert re == pytest.approx(0.5729578, rel=1e-6)
    assert re * analysis.THESIS_REYNOLDS_FACTOR == pytest.approx(0.1910, abs=5e-5)
    assert analysis.subunit_reynolds(19.44, 1.0, 1.0, 1.0) == pytest.approx(4.641, abs=5e-4)


def test_reynolds_max_picks_each_particles_fastest_subunit():
    """Closed form: per-particle maximum of 3 m |v| / (4 pi a^2 eta) over subunits (and frames)."""
    v = np.array([[1, 0, 0], [0, 3, 4], [0, 0, 2], [6, 8, 0], [0, 0, 0.5]], float)
    owner = np.array([0, 0, 1, 1, 2])
    mass = np.array([1.0, 1.0, 10.0, 1.0, 1.0])
    out = analysis.reynolds_max(v, owner, 4, mass, 1.0, 2.0)
    f = 3 / (4 * np.pi * 2.0)
    np.testing.assert_allclose(out[:3], [5 * f, 20 * f, 0.5 * f])
    assert np.isnan(out[3])
    frames = np.stack([v, 2 * v])
    np.testing.assert_allclose(analysis.reynolds_max(frames, owner, 3, mass, 1.0, 2.0), 2 * out[:3])
    with pytest.raises(ValueError, match="particle_of"):
        analysis.reynolds_max(v, owner, 2, mass, 1.0, 2.0)


# ---------------------------------------------------------------------------- tensors
def test_orientation_tensors_of_isotropic_and_aligned_samples():
    """Closed forms (eq. 2.7): trace a2 = 1, symmetric, a4 contracts to a2; isotropic a2 = I/3,
    a4_xxxx = 1/5, a4_xxyy = 1/15; a perfectly aligned sample has a2 = PP."""
    rng = np.random.default_rng(3)
    P = rng.normal(size=(200000, 3))
    P /= np.linalg.norm(P, axis=1, keepdims=True)
    a2, a4 = analysis.orientation_tensors(P)
    assert np.trace(a2) == pytest.approx(1.0)
    np.testing.assert_allclose(a2, a2.T)
    np.testing.assert_allclose(np.einsum("ijkk->ij", a4), a2, atol=1e-12)
    np.testing.assert_allclose(a4, np.transpose(a4, (1, 0, 3, 2)), atol=1e-15)
    np.testing.assert_allclose(a2, np.eye(3) / 3, atol=5e-3)
    assert a4[0, 0, 0, 0] == pytest.approx(0.2, abs=5e-3)
    assert a4[0, 0, 1, 1] == pytest.approx(1 / 15, abs=3e-3)
    d = np.array([0.6, 0.0, 0.8])
    a2, _ = analysis.orientation_tensors(np.tile(d, (5, 1)))
    np.testing.assert_allclose(a2, np.outer(d, d))


def test_principal_frame_of_square_rod():
    """Closed form: the rod's gyration eigenvalues are 9, 9 (corners) and 36 (L^2 - 1)/12 along z."""
    w, V = analysis.principal_frame(square_rod(5) + 7.0)
    np.testing.assert_allclose(w, [9, 9, 36 * 24 / 12])
    assert abs(V[2, 2]) == pytest.approx(1.0)
    assert analysis.orientation_vector(square_rod(5), "axis", ref=(0, -1)) == pytest.approx([0, 0, 1])
