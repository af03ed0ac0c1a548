"""Chain shapes, joint moments and quasi-static bending of the chain-of-spheres fibre (thesis Part II;
spec sections 1.7, 1.8, 1.15, section 6 item 2, AC9, AC10).

Each test names its independent reference: a closed form, an exact limit or a first-principles
statement (the work of a load on its own deflection, symmetry).
"""

import math

import numpy as np
import pytest

from openmm_fibre.chain.joints import (flexure_moments, implicit_joint_step, joint_axes, joint_diameter,
                                       joint_moments, joint_stiffness, quasi_static_rotations,
                                       torque_free_loads)
from openmm_fibre.chain.shape import (chain_from_rotations, curved_offsets, joint_rotations, middle_connector,
                                      rebuild_jacobian, rotation_matrices)
from openmm_fibre.errors import ParameterError

NE = 16
ZETA = 6.0 * math.pi
E_VINYLON, G_VINYLON = 5.2e9, 1.9e9          # thesis L1019


def straight(ne=NE, b=2.0):
    """Straight chain along +x about the origin: offsets (k - (NE-1)/2) b (eq. 3.3)."""
    x = np.zeros((ne, 3))
    x[:, 0] = (np.arange(ne) - (ne - 1) / 2) * b
    return x


def three_point_load(force=1e3, ne=NE):
    """AC9: -F/2 y on beads 8 and 9, +F/2 y on beads 1 and 16 (1-based): self-equilibrated."""
    F = np.zeros((ne, 3))
    F[[0, ne - 1], 1] = force / 2
    F[[ne // 2 - 1, ne // 2], 1] = -force / 2
    return F


def random_unit(rng, n):
    v = rng.normal(size=(n, 3))
    return v / np.linalg.norm(v, axis=1, keepdims=True)


# ---------------------------------------------------------------------------- stiffness (spec 1.7)
def test_joint_diameter_and_stiffness_closed_forms():
    """Closed forms of spec 1.7/AC1: d_j = sqrt(8/3) a, k_b = (pi/18) E a^3, k_t = (pi/9) G a^3."""
    assert joint_diameter(16) == pytest.approx(1.632993, abs=1e-6)
    assert joint_diameter(7, radius=1.0) == pytest.approx(math.sqrt(8 / 3), rel=1e-14)   # independent of NE
    assert joint_diameter(16, 1.0, length=33.8) == pytest.approx(1.58892, abs=1e-5)    # A10's alternative
    k_b, k_t = joint_stiffness(1.0, 1.0)
    assert k_b == pytest.approx(0.1745329, abs=1e-7) and k_b == pytest.approx(math.pi / 18, rel=1e-14)
    assert k_t == pytest.approx(0.3490659, abs=1e-7) and k_t == pytest.approx(math.pi / 9, rel=1e-14)
    # E I/(2a) with I = pi d^4/64 for a given diameter and radius 2: k_b scales as d^4 / a.
    k_b2, k_t2 = joint_stiffness(3.0, 5.0, radius=2.0, joint_diameter=1.5)
    assert k_b2 == pytest.approx(3.0 * math.pi * 1.5 ** 4 / 64 / 4.0, rel=1e-14)
    assert k_t2 == pytest.approx(5.0 * math.pi * 1.5 ** 4 / 32 / 4.0, rel=1e-14)
    assert joint_stiffness(E_VINYLON, G_VINYLON)[0] == pytest.approx(9.08e8, rel=1e-3)   # spec 1.7 magnitude


# ---------------------------------------------------------------------------- rebuild (spec 1.8, A15)
def test_rebuild_keeps_lengths_com_and_middle_connector():
    """Exact construction (spec 1.8): connector lengths b, centroid com, middle connector along direction_mid."""
    rng = np.random.default_rng(3)
    rho = 0.4 * rng.normal(size=(NE - 2, 3))
    d_mid = np.array([0.3, -1.0, 2.0])
    com = np.array([100.0, -50.0, 7.0])
    for b in (2.0, 2.1125):                       # touching beads and the errata's l/NE
        x = chain_from_rotations(d_mid, rho, b, com)
        np.testing.assert_allclose(np.linalg.norm(np.diff(x, axis=0), axis=1), b, rtol=1e-13)
        np.testing.assert_allclose(x.mean(axis=0), com, atol=1e-12)
        m = middle_connector(NE)
        assert m == 7
        np.testing.assert_allclose((x[m + 1] - x[m]) / b, d_mid / np.linalg.norm(d_mid), atol=1e-14)
        # Each joint's rotation takes connector j to connector j+1 (the definition of rho).
        q = np.diff(x, axis=0)
        np.testing.assert_allclose(np.einsum("jab,jb->ja", rotation_matrices(rho), q[:-1]), q[1:], atol=1e-12)


def test_joint_rotations_inverts_the_rebuild_and_twist_is_invisible():
    """Exact inverse: a chain of random connectors is rebuilt from its own minimal rotations (1e-12);
    a twisted set of rotations gives beads that the minimal set reproduces (bead centres carry no twist)."""
    rng = np.random.default_rng(5)
    d = random_unit(rng, NE - 1) + np.array([2.0, 0.0, 0.0])           # no folded joints
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    x = np.vstack([np.zeros(3), np.cumsum(2.0 * d, axis=0)]) + 3.0
    m = middle_connector(NE)
    rho = joint_rotations(x)
    np.testing.assert_allclose(np.einsum("ij,ij->i", rho, d[:-1]), 0.0, atol=1e-14)   # minimal: no axial part
    np.testing.assert_allclose(chain_from_rotations(d[m], rho, 2.0, x.mean(axis=0)), x, atol=1e-12)
    # Add twist about connector j+1 after the minimal rotation: same beads, different rho.
    twisted = np.array([[0.0, 0.0, 0.0]] * (NE - 2))
    for j in range(NE - 2):
        r = rotation_matrices(0.3 * d[j + 1]) @ rotation_matrices(rho[j])
        angle = math.acos(np.clip((np.trace(r) - 1) / 2, -1, 1))
        axis = np.array([r[2, 1] - r[1, 2], r[0, 2] - r[2, 0], r[1, 0] - r[0, 1]]) / (2 * math.sin(angle))
        twisted[j] = angle * axis
    assert np.abs(twisted - rho).max() > 0.1
    np.testing.assert_allclose(chain_from_rotations(d[m], twisted, 2.0, x.mean(axis=0)), x, atol=1e-12)
    np.testing.assert_allclose(joint_rotations(chain_from_rotations(d[m], twisted, 2.0, np.zeros(3))), rho,
                               atol=1e-12)
    assert np.all(joint_rotations(straight()) == 0.0)                   # straight chain: exactly zero


def test_base_anchored_rebuild_is_the_same_recursion_and_turns_the_chord_by_half_the_bend():
    """A15: building from the base with the middle build's own first connector gives the same chain
    (1e-12); for a uniform bend alpha at every joint the base-anchored chord turns by exactly
    (NE-2) alpha / 2 (the chord is parallel to the arc's middle tangent, by symmetry)."""
    rng = np.random.default_rng(7)
    rho = 0.2 * rng.normal(size=(NE - 2, 3))
    x = chain_from_rotations([0.0, 1.0, 0.0], rho, 2.0, np.zeros(3))
    xb = chain_from_rotations(x[1] - x[0], rho, 2.0, np.zeros(3), base_anchored=True)
    np.testing.assert_allclose(xb, x, atol=1e-12)
    alpha = math.radians(1.0)
    uniform = np.tile([0.0, 0.0, alpha], (NE - 2, 1))
    xb = chain_from_rotations([1.0, 0.0, 0.0], uniform, 2.0, np.zeros(3), base_anchored=True)
    chord = xb[-1] - xb[0]
    assert math.atan2(chord[1], chord[0]) == pytest.approx((NE - 2) * alpha / 2, rel=1e-12)
    xm = chain_from_rotations([1.0, 0.0, 0.0], uniform, 2.0, np.zeros(3))
    chord = xm[-1] - xm[0]
    assert abs(chord[1]) < 1e-13 * abs(chord[0])                       # middle anchor: P unchanged


def test_rebuild_jacobian_matches_central_differences():
    """The analytic Jacobian of the rebuild against central finite differences (error O(h^2))."""
    rng = np.random.default_rng(11)
    rho = 0.3 * rng.normal(size=(NE - 2, 3))
    rho[2] = 1e-9                                   # a nearly straight joint (series branch)
    d_mid = rng.normal(size=3)
    jac = rebuild_jacobian(d_mid, rho, 2.1125)
    h = 1e-5
    num = np.empty_like(jac)
    for c in range(jac.shape[1]):
        e = np.zeros(rho.size)
        e[c] = h
        e = e.reshape(rho.shape)
        num[:, c] = (chain_from_rotations(d_mid, rho + e, 2.1125, np.zeros(3))
                     - chain_from_rotations(d_mid, rho - e, 2.1125, np.zeros(3))).ravel() / (2 * h)
    np.testing.assert_allclose(jac, num, atol=1e-8 * np.abs(jac).max())
    # The rigid-body modes are removed: no column moves the centroid or the middle connector.
    m = middle_connector(NE)
    j3 = jac.reshape(NE, 3, -1)
    np.testing.assert_allclose(j3.mean(axis=0), 0.0, atol=1e-12)
    np.testing.assert_allclose(j3[m + 1] - j3[m], 0.0, atol=1e-12)


def test_body_frame_rotations_with_normal():
    """With `normal`, rho is read in the frame (direction_mid, normal_perp, cross): the curved fibre
    placed that way equals its body-frame offsets turned by that frame (exact rotation, 1e-12)."""
    offsets = curved_offsets(NE, 2.0, 40.0)
    rho_body = joint_rotations(offsets)
    d = np.array([1.0, 2.0, -0.5])
    d /= np.linalg.norm(d)
    n = np.array([0.0, 0.0, 1.0])
    e2 = n - (n @ d) * d
    e2 /= np.linalg.norm(e2)
    frame = np.column_stack([d, e2, np.cross(d, e2)])
    com = np.array([1.0, 2.0, 3.0])
    x = chain_from_rotations(d, rho_body, 2.0, com, normal=n)
    np.testing.assert_allclose(x, com + offsets @ frame.T, atol=1e-12)


# ---------------------------------------------------------------------------- curved fibre (AC10)
@pytest.mark.parametrize("theta, chord, offset, com_offset", [
    (2.0, 29.99826, 0.1396, 0.0873), (4.0, 29.99304, 0.2792, 0.1745), (10.0, 29.95650, 0.6976, 0.4360),
    (20.0, 29.82623, 1.3922, 0.8696), (40.0, 29.30853, 2.7603, 1.7213)])
def test_curved_fibre_geometry(theta, chord, offset, com_offset):
    """Spec 1.15 table / AC10 (closed form chord b sin(15 alpha/2)/sin(alpha/2)); first-to-last
    connector angle = theta_fibre (1e-12); the body frame: chord along +x, plane x-y, centroid 0."""
    x = curved_offsets(NE, 2.0, theta)
    c = x[-1] - x[0]
    alpha = math.radians(theta) / (NE - 2)
    assert np.linalg.norm(c) == pytest.approx(2 * math.sin(15 * alpha / 2) / math.sin(alpha / 2), rel=1e-13)
    assert np.linalg.norm(c) == pytest.approx(chord, abs=1e-5)
    assert abs(c[1]) < 1e-13 and abs(c[2]) < 1e-13 and c[0] > 0
    np.testing.assert_allclose(x.mean(axis=0), 0.0, atol=1e-13)
    assert np.all(x[:, 2] == 0.0)
    rel = x - x[0]
    assert np.abs(rel[:, 1]).max() == pytest.approx(offset, abs=1e-4)       # offsets from the chord (along x)
    assert abs(x[0, 1]) == pytest.approx(com_offset, abs=1e-4)
    q = np.diff(x, axis=0)
    first, last = q[0], q[-1]
    angle = math.atan2(np.linalg.norm(np.cross(first, last)), first @ last)
    assert angle == pytest.approx(math.radians(theta), rel=1e-12)
    np.testing.assert_allclose(joint_rotations(x), np.tile([0.0, 0.0, alpha], (NE - 2, 1)), atol=1e-14)
    np.testing.assert_allclose(np.linalg.norm(q, axis=1), 2.0, rtol=1e-13)


def test_curved_fibre_reduces_to_straight():
    """AC10 limits: theta_fibre = 0 is the straight chain (1e-12, here exact); 1e-6 deg moves beads by
    O(1e-7) a (the arc's sagitta, linear in theta); also for b = l/NE and an odd NE."""
    for ne, b in ((NE, 2.0), (NE, 2.1125), (15, 2.0)):
        np.testing.assert_allclose(curved_offsets(ne, b, 0.0), straight(ne, b), atol=1e-12)
    dev = np.abs(curved_offsets(NE, 2.0, 1e-6) - straight()).max()
    assert 1e-8 < dev < 1e-6
    x15 = curved_offsets(15, 2.0, 10.0)            # odd NE: the chord is still along +x
    assert abs((x15[-1] - x15[0])[1]) < 1e-13


# ---------------------------------------------------------------------------- moments (3.12, A6, A7)
def test_joint_moments_are_lever_arms_from_the_joint():
    """Eq. 3.12 split (A6) against an explicit double loop; the joint bead contributes nothing; for any
    load, M_L + M_R equals the total moment about the joint bead (exact identity)."""
    rng = np.random.default_rng(13)
    x = rng.normal(size=(NE, 3)) * 3
    F = rng.normal(size=(NE, 3))
    M_L, M_R = joint_moments(x, F)
    for j in range(NE - 2):
        p = j + 1
        left = sum(np.cross(x[mu] - x[p], F[mu]) for mu in range(p))
        right = sum(np.cross(x[mu] - x[p], F[mu]) for mu in range(p + 1, NE))
        np.testing.assert_allclose(M_L[j], left, atol=1e-12)
        np.testing.assert_allclose(M_R[j], right, atol=1e-12)
    F2 = F.copy()
    F2[5] += [1e3, -2e3, 4e3]                        # load the joint bead 5 (joint index 4)
    M_L2, M_R2 = joint_moments(x, F2)
    np.testing.assert_allclose(M_L2[4], M_L[4], atol=1e-12)
    np.testing.assert_allclose(M_R2[4], M_R[4], atol=1e-12)


def test_thesis_rule_is_the_lesser_opposing_moment():
    """A7 in 1D cases worked by hand: opposing -> the lesser one (Y = M_L or -M_R), aligned -> 0."""
    z = np.array([0.0, 0.0, 1.0])
    M_L = np.array([-2 * z, -5 * z, 3 * z, 1e-300 * z])
    M_R = np.array([4 * z, 3 * z, 1 * z, 0 * z])
    Y = flexure_moments(M_L, M_R, "thesis")
    np.testing.assert_array_equal(Y, [-2 * z, -3 * z, 0 * z, 0 * z])
    np.testing.assert_array_equal(flexure_moments(M_L, M_R, "torque_free"), M_L)


def test_rotation_type_load_gives_no_flexure():
    """A7 (analytic): a load c s y (the drag of a rigid rotation) gives aligned M_L, M_R at every joint,
    so no flexure under the thesis rule; the torque-free projection removes it entirely."""
    x = straight()
    s = x[:, 0]
    F = np.zeros((NE, 3))
    F[:, 1] = 7.0 * s
    M_L, M_R = joint_moments(x, F)
    assert np.all(np.einsum("ij,ij->i", M_L, M_R) > 0)
    assert np.all(flexure_moments(M_L, M_R, "thesis") == 0.0)
    np.testing.assert_allclose(torque_free_loads(x, F, ZETA), 0.0, atol=1e-12 * 7 * 15)
    k_b, k_t = joint_stiffness(E_VINYLON, G_VINYLON)
    # zero to the round-off of the loads' moments (1e-11 of |F| L) over the stiffness
    for rule in ("thesis", "torque_free"):
        np.testing.assert_allclose(quasi_static_rotations(x, F, k_b, k_t, rule), 0.0,
                                   atol=1e-11 * 7 * 15 * 30 / min(k_b, k_t))


def test_torque_free_loads_are_self_equilibrated():
    """Spec 1.8: sum F' = 0 and sum R x F' = 0 (so M_L = -M_R at every joint), for a bent chain and for
    a straight one (pseudo-inverse along P); the drag coefficient cancels; a self-equilibrated load
    is unchanged."""
    rng = np.random.default_rng(17)
    for x in (chain_from_rotations([1.0, 1.0, 0.0], 0.2 * rng.normal(size=(NE - 2, 3)), 2.0, [5.0, 0, 0]),
              straight() + 10.0):
        F = rng.normal(size=(NE, 3)) * 100
        Fp = torque_free_loads(x, F, ZETA)
        R = x - x.mean(axis=0)
        np.testing.assert_allclose(Fp.sum(axis=0), 0.0, atol=1e-10)
        np.testing.assert_allclose(np.cross(R, Fp).sum(axis=0), 0.0, atol=1e-9)
        M_L, M_R = joint_moments(x, Fp)
        np.testing.assert_allclose(M_L, -M_R, atol=1e-9)
        np.testing.assert_allclose(torque_free_loads(x, F, 1.0), Fp, atol=1e-10)
        again = torque_free_loads(x, Fp, ZETA)
        np.testing.assert_allclose(again, Fp, atol=1e-10)


# ---------------------------------------------------------------------------- quasi-static bending (AC9)
@pytest.mark.parametrize("rule", ["thesis", "torque_free"])
def test_three_point_bending_closed_form_and_direction(rule):
    """AC9 closed form: theta_nu = F b (nu-1)/(2 k_b) for nu = 2..8 and F b (16-nu)/(2 k_b) for
    nu = 9..15 (F (nu-1)/k_b at b = 2), theta_8 = 7.713e-6 at E = 5.2e9, bending about z, no torsion;
    both rules agree. Sign from first principles: the end beads, pushed along +y, move towards +y
    relative to the middle beads, and the load does positive work on its own deflection."""
    k_b, k_t = joint_stiffness(E_VINYLON, G_VINYLON)
    force = 1e3
    for b in (2.0, 2.1125):
        x = straight(b=b)
        F = three_point_load(force)
        rho = quasi_static_rotations(x, F, k_b, k_t, rule)
        nu = np.arange(2, NE)                                           # 1-based joints
        expected = np.where(nu <= 8, nu - 1, 16 - nu) * force * b / (2 * k_b)
        np.testing.assert_allclose(rho[:, 2], expected, rtol=1e-12)
        assert np.all(rho[:, :2] == 0.0)
        if b == 2.0:
            assert rho[6, 2] == pytest.approx(7.713e-6, abs=5e-10)     # theta_8 of AC9
        bent = chain_from_rotations([1.0, 0.0, 0.0], rho, b, np.zeros(3))
        np.testing.assert_allclose(bent.mean(axis=0), 0.0, atol=1e-12)
        np.testing.assert_allclose(np.linalg.norm(np.diff(bent, axis=0), axis=1), b, rtol=1e-13)
        rise = bent[[0, -1], 1] - bent[[7, 8], 1].mean()
        assert np.all(rise > 0)                                         # ends towards +y, along their load
        assert np.sum(F * (bent - x)) > 0                               # positive work of the load


def test_symmetric_and_antisymmetric_loads_and_the_chord():
    """AC9: a symmetric load leaves the chord direction unchanged (by symmetry, exactly zero here), an
    antisymmetric self-equilibrated (S-type) load rotates it at first order in F; the rebuilt chord
    equals an independent planar evaluation from the same joint angles (1e-12)."""
    k_b, k_t = joint_stiffness(0.525e9, 1.944e8)                          # the "imaginary" fibre
    x = straight()
    m = middle_connector(NE)

    def planar_chord(theta):
        phi = np.zeros(NE - 1)                                          # connector angles, middle at 0
        for j in range(m, NE - 2):
            phi[j + 1] = phi[j] + theta[j]
        for j in range(m - 1, -1, -1):
            phi[j] = phi[j + 1] - theta[j]
        return 2.0 * np.array([np.cos(phi).sum(), np.sin(phi).sum(), 0.0]), phi

    def chord_angle(F):
        rho = quasi_static_rotations(x, F, k_b, k_t, "torque_free")
        bent = chain_from_rotations([1.0, 0.0, 0.0], rho, 2.0, np.zeros(3))
        chord = bent[-1] - bent[0]
        ref, phi = planar_chord(rho[:, 2])
        np.testing.assert_allclose(chord, ref, atol=1e-12 * 30)
        return math.atan2(chord[1], chord[0]), phi.mean()

    sym, _ = chord_angle(three_point_load(1e4))
    assert abs(sym) < 1e-16
    s_load = np.zeros((NE, 3))                                          # s = +-15: -+1, s = +-5: +-3
    s_load[[0, 15], 1] = [-1.0, 1.0]
    s_load[[5, 10], 1] = [3.0, -3.0]
    assert abs((x[:, 0] * s_load[:, 1]).sum()) == 0.0                   # torque-free: sum s f = 0
    a1, lin1 = chord_angle(1e4 * s_load)
    a2, lin2 = chord_angle(1e3 * s_load)
    assert abs(a1) > 1e-6
    assert a1 / a2 == pytest.approx(10.0, rel=1e-5)                     # first order in F
    assert a1 == pytest.approx(lin1, rel=1e-5)                          # small-angle chord: mean connector angle


def test_torsion_and_bending_split_about_the_joint_axis():
    """Spec 1.8 split: on a bent chain an out-of-plane load has a moment part along the joint axis t;
    (rho - rho_eq) . t = -(Y . t)/k_t and its perpendicular part is -Y_b/k_b; k_t = k_b reduces to
    the isotropic -Y/k_b (exact limit)."""
    offsets = curved_offsets(NE, 2.0, 40.0)
    rho_eq = joint_rotations(offsets)
    F = np.zeros((NE, 3))
    F[[0, 15], 2] = 1.0
    F[[7, 8], 2] = -1.0
    t = joint_axes(offsets)
    Y = flexure_moments(*joint_moments(offsets, torque_free_loads(offsets, F)), "torque_free")
    assert np.abs(np.einsum("ij,ij->i", Y, t)).max() > 1e-2             # a genuine torsional part
    dr = quasi_static_rotations(offsets, F, 10.0, 4.0, "torque_free", rho_eq) - rho_eq
    yt = np.einsum("ij,ij->i", Y, t)
    np.testing.assert_allclose(np.einsum("ij,ij->i", dr, t), -yt / 4.0, atol=1e-13)
    np.testing.assert_allclose(dr - np.einsum("ij,ij->i", dr, t)[:, None] * t,
                               -(Y - yt[:, None] * t) / 10.0, atol=1e-13)
    iso = quasi_static_rotations(offsets, F, 10.0, 10.0, "torque_free", rho_eq)
    np.testing.assert_allclose(iso, rho_eq - Y / 10.0, atol=1e-14)


# ---------------------------------------------------------------------------- implicit joint step (spec 6.2)
def test_implicit_step_reaches_the_quasi_static_answer_when_stiff():
    """Exact limit dt >> drag b^2/k_b: one step from the straight chain lands on quasi_static_rotations
    (torque-free rule); the relative gap is O(relaxation time / dt), so it falls tenfold per tenfold k_b."""
    x = straight()
    F = three_point_load(1e3)
    gaps = []
    for k_b in (1e12, 1e13, 1e14):
        qs = quasi_static_rotations(x, F, k_b, 2 * k_b, "torque_free")
        step = implicit_joint_step(x, np.zeros((NE - 2, 3)), F, k_b, 2 * k_b, ZETA, 0.01)
        gaps.append(np.abs(step - qs).max() / np.abs(qs).max())
    assert gaps[0] < 2e-6
    assert gaps[0] / gaps[1] == pytest.approx(10.0, rel=1e-3)
    assert gaps[1] / gaps[2] == pytest.approx(10.0, rel=1e-2)


def test_implicit_step_one_joint_closed_form_factor():
    """NE = 3 (one joint, middle connector 0): turning connector 1 at fixed centroid moves the beads by
    (-u/3, -u/3, 2u/3), an effective drag (2/3) zeta b^2, so an unloaded bend relaxes by exactly the
    implicit-Euler factor 1/(1 + 3 k_b dt/(2 zeta b^2)) per step; k = 0 leaves it unchanged."""
    b, dt, theta = 2.0, 0.01, 0.05
    rho = np.array([[0.0, 0.0, theta]])
    for k in (0.0, 1.0, 1e2, 1e4, 1e8):
        x = chain_from_rotations([1.0, 0.0, 0.0], rho, b, np.zeros(3))
        new = implicit_joint_step(x, rho, np.zeros((3, 3)), k, k, ZETA, dt)
        assert new[0, 2] == pytest.approx(theta / (1 + 1.5 * k * dt / (ZETA * b * b)), rel=1e-12)
        np.testing.assert_allclose(new[0, :2], 0.0, atol=1e-15)


def test_implicit_step_is_stable_for_any_stiffness():
    """Unconditional stability (implicit Euler on a gradient flow): from a bent, twisted chain with no
    load the elastic energy never grows, for k from 0 to 1e11 at dt = 0.01; k = 0 does not move."""
    rng = np.random.default_rng(19)
    rho0 = 0.1 * rng.normal(size=(NE - 2, 3))
    d_mid = np.array([0.0, 1.0, 0.0])
    for k in (0.0, 1.0, 1e3, 1e6, 1e9, 1e11):
        rho = rho0.copy()
        x = chain_from_rotations(d_mid, rho, 2.0, np.zeros(3))
        energy = []
        for _ in range(15):
            t = joint_axes(x)
            rt = np.einsum("ij,ij->i", rho, t)
            energy.append(0.5 * k * ((rho ** 2).sum() - (rt ** 2).sum()) + 0.5 * (2 * k) * (rt ** 2).sum())
            rho = implicit_joint_step(x, rho, np.zeros((NE, 3)), k, 2 * k, ZETA, 0.01)
            x = chain_from_rotations(d_mid, rho, 2.0, np.zeros(3))
        assert np.all(np.isfinite(rho))
        if k == 0.0:
            np.testing.assert_array_equal(rho, rho0)
        else:
            assert np.all(np.diff(energy) <= 1e-12 * energy[0])
            assert np.abs(rho).max() <= np.abs(rho0).max() * (1 + 1e-12)


def test_implicit_relaxation_of_a_bent_chain():
    """Unloaded relaxation towards rho_eq. (a) Small bend: each generalised eigenmode of (K_s, drag J^T J)
    decays by exactly 1/(1 + dt lambda) per step (the implicit-Euler factor), monotonically.
    (b) Large bend: a straight chain with the 40 deg arc as rho_eq relaxes onto curved_offsets (1e-10)."""
    from scipy.linalg import eigh
    k, dt = 1e5, 0.01
    x = straight()
    jac = rebuild_jacobian([1.0, 0.0, 0.0], np.zeros((NE - 2, 3)), 2.0)
    # Straight chain: bending about y and z only (twist has no drag); take the z-bending block.
    cols = np.arange(2, 3 * (NE - 2), 3)
    C = ZETA * jac[:, cols].T @ jac[:, cols]
    lam, vec = eigh(k * np.eye(NE - 2), C)
    mode = vec[:, 0] * 1e-9                                             # slowest mode, tiny (linear)
    rho = np.zeros((NE - 2, 3))
    rho[:, 2] = mode
    amp = [1.0]
    for _ in range(5):
        xb = chain_from_rotations([1.0, 0.0, 0.0], rho, 2.0, np.zeros(3))
        rho = implicit_joint_step(xb, rho, np.zeros((NE, 3)), k, 2 * k, ZETA, dt)
        amp.append(rho[:, 2] @ C @ mode / (mode @ C @ mode))
        np.testing.assert_allclose(rho[:, 2], amp[-1] * mode, atol=1e-9 * np.abs(mode).max())
    factor = 1 / (1 + dt * lam[0])
    np.testing.assert_allclose(np.array(amp[1:]) / np.array(amp[:-1]), factor, rtol=1e-6)
    assert 0 < factor < 1
    # (b) nonlinear: from straight onto the 40-degree arc.
    offsets = curved_offsets(NE, 2.0, 40.0)
    rho_eq = joint_rotations(offsets)
    rho = np.zeros((NE - 2, 3))
    dist = []
    for _ in range(8):
        xb = chain_from_rotations([1.0, 0.0, 0.0], rho, 2.0, np.zeros(3))
        dist.append(np.abs(rho - rho_eq).max())
        rho = implicit_joint_step(xb, rho, np.zeros((NE, 3)), 1e9, 1e9, ZETA, dt, rho_eq)
    assert np.all(np.diff(dist) < 0)
    np.testing.assert_allclose(chain_from_rotations([1.0, 0.0, 0.0], rho, 2.0, np.zeros(3)), offsets, atol=1e-10)


# ---------------------------------------------------------------------------- bad input
def test_bad_values_raise_parameter_error():
    x = straight()
    F = np.zeros((NE, 3))
    rho = np.zeros((NE - 2, 3))
    bad = [
        lambda: chain_from_rotations([0, 0, 0], rho, 2.0, np.zeros(3)),
        lambda: chain_from_rotations([1, 0, 0], rho, -2.0, np.zeros(3)),
        lambda: chain_from_rotations([1, 0, 0], rho, 2.0, np.zeros(2)),
        lambda: chain_from_rotations([1, 0, 0], rho, 2.0, np.zeros(3), normal=[2, 0, 0]),
        lambda: chain_from_rotations([1, 0, 0], rho * np.nan, 2.0, np.zeros(3)),
        lambda: joint_rotations(np.array([[0, 0, 0], [1, 0, 0], [0, 0, 0]], float)),
        lambda: curved_offsets(16, 2.0, -1.0),
        lambda: curved_offsets(2, 2.0, 5.0),
        lambda: curved_offsets(1, 2.0, 0.0),
        lambda: joint_stiffness(-1.0, 1.0),
        lambda: joint_stiffness(1.0, 1.0, radius=0.0),
        lambda: joint_diameter(0),
        lambda: joint_moments(x, F[:-1]),
        lambda: flexure_moments(rho, rho, "lesser"),
        lambda: quasi_static_rotations(x, F, 0.0, 1.0),
        lambda: quasi_static_rotations(x, F, 1.0, 1.0, "torque-free"),
        lambda: torque_free_loads(x, F, 0.0),
        lambda: implicit_joint_step(x, rho, F, 1.0, 1.0, ZETA, 0.0),
        lambda: implicit_joint_step(x, rho + 0.1, F, 1.0, 1.0, ZETA, 0.01),      # rho does not describe x
    ]
    for call in bad:
        with pytest.raises(ParameterError):
            call()


# ---------------------------------------------------------------------------- batches over fibres
def test_batched_functions_are_the_single_fibre_functions_row_by_row():
    """Every *_batch function against its single-fibre function, fibre by fibre, on 6 random bent chains
    with per-fibre spacings and stiffnesses (zero, torsion-free and stiff joints among them); k = 0
    and G = 0 need the minimum-norm solve, the stiff ones take the batched LU: 1e-12 either way."""
    from openmm_fibre.chain.joints import (implicit_joint_step_batch, quasi_static_rotations_batch,
                                           torque_free_loads_batch)
    from openmm_fibre.chain.shape import chain_from_rotations_batch, rebuild_jacobian_batch

    rng = np.random.default_rng(23)
    nf = 6
    rho = 0.1 * rng.normal(size=(nf, NE - 2, 3))
    d_mid, com, normal = rng.normal(size=(nf, 3)), rng.normal(size=(nf, 3)), rng.normal(size=(nf, 3))
    b = np.array([2.0, 2.1125, 2.0, 2.5, 2.0, 3.0])
    k_b = np.array([0.0, 1e5, 1.7e8, 10.0, 1e3, 1e9])
    k_t = np.array([0.0, 0.0, 1.3e8, 20.0, 1e3, 3.7e8])
    x = chain_from_rotations_batch(d_mid, rho, b, com)
    F = 1e3 * rng.normal(size=(nf, NE, 3))
    got = {"chain": x, "body": chain_from_rotations_batch(d_mid, rho, b, com, normal),
           "base": chain_from_rotations_batch(d_mid, rho, b, com, base_anchored=True),
           "jac": rebuild_jacobian_batch(d_mid, rho, b), "tfl": torque_free_loads_batch(x, F, 3.0),
           "qs": quasi_static_rotations_batch(x, F, k_b + 1.0, k_t + 2.0),
           "qs_tf": quasi_static_rotations_batch(x, F, k_b + 1.0, k_t + 2.0, "torque_free", 0.5 * rho),
           "step": implicit_joint_step_batch(x, rho, F, k_b, k_t, ZETA, 0.01),
           "step_eq": implicit_joint_step_batch(x, rho, F, k_b, k_t, ZETA, 0.01, 0.5 * rho)}
    for n in range(nf):
        want = {"chain": chain_from_rotations(d_mid[n], rho[n], b[n], com[n]),
                "body": chain_from_rotations(d_mid[n], rho[n], b[n], com[n], normal[n]),
                "base": chain_from_rotations(d_mid[n], rho[n], b[n], com[n], base_anchored=True),
                "jac": rebuild_jacobian(d_mid[n], rho[n], b[n]), "tfl": torque_free_loads(x[n], F[n], 3.0),
                "qs": quasi_static_rotations(x[n], F[n], k_b[n] + 1.0, k_t[n] + 2.0),
                "qs_tf": quasi_static_rotations(x[n], F[n], k_b[n] + 1.0, k_t[n] + 2.0, "torque_free", 0.5 * rho[n]),
                "step": implicit_joint_step(x[n], rho[n], F[n], k_b[n], k_t[n], ZETA, 0.01),
                "step_eq": implicit_joint_step(x[n], rho[n], F[n], k_b[n], k_t[n], ZETA, 0.01, 0.5 * rho[n])}
        for key, value in want.items():
            scale = np.abs(value - rho[n]).max() if key.startswith("step") else np.abs(value).max()
            assert np.abs(got[key][n] - value).max() <= 1e-12 * scale, (n, key)
    # A scalar stiffness is every fibre's; a batch of one is the single-fibre function exactly.
    np.testing.assert_array_equal(implicit_joint_step_batch(x, rho, F, 1e9, 3.7e8, ZETA, 0.01),
                                  implicit_joint_step_batch(x, rho, F, [1e9] * nf, [3.7e8] * nf, ZETA, [0.01] * nf))
    np.testing.assert_array_equal(implicit_joint_step_batch(x[:1], rho[:1], F[:1], 1.0, 2.0, ZETA, 0.01)[0],
                                  implicit_joint_step(x[0], rho[0], F[0], 1.0, 2.0, ZETA, 0.01))


def test_batched_functions_refuse_bad_values():
    from openmm_fibre.chain.joints import implicit_joint_step_batch, quasi_static_rotations_batch
    from openmm_fibre.chain.shape import chain_from_rotations_batch, rebuild_jacobian_batch

    x = np.stack([straight(), straight()])
    rho = np.zeros((2, NE - 2, 3))
    F = np.zeros((2, NE, 3))
    d = np.array([[1.0, 0, 0], [1.0, 0, 0]])
    bad = [
        lambda: chain_from_rotations_batch([[1, 0, 0], [0, 0, 0]], rho, 2.0, np.zeros((2, 3))),
        lambda: chain_from_rotations_batch(d, rho, [2.0, -2.0], np.zeros((2, 3))),
        lambda: chain_from_rotations_batch(d, rho, [2.0, 2.0, 2.0], np.zeros((2, 3))),
        lambda: chain_from_rotations_batch(d, rho, 2.0, np.zeros((3, 3))),
        lambda: chain_from_rotations_batch(d, rho, 2.0, np.zeros((2, 3)), normal=d),
        lambda: rebuild_jacobian_batch(d, rho[0], 2.0),
        lambda: quasi_static_rotations_batch(x, F, [1.0, 0.0], 1.0),
        lambda: quasi_static_rotations_batch(x, F[:1], 1.0, 1.0),
        lambda: implicit_joint_step_batch(x, rho, F, [1.0, -1.0], 1.0, ZETA, 0.01),
        lambda: implicit_joint_step_batch(x, rho, F, 1.0, 1.0, ZETA, 0.0),
        lambda: implicit_joint_step_batch(x, rho + 0.1, F, 1.0, 1.0, ZETA, 0.01),
    ]
    for call in bad:
        with pytest.raises(ParameterError):
            call()
