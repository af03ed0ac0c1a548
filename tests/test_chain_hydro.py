"""The chain method's pair hydrodynamics (openmm_fibre.chain.hydro): thesis eqs. 3.7-3.11 and the
spec's AC6 (wake), AC7 (lubrication and contact), AC8 (tension) and the A4 spectral radii.

Each test names its independent reference: a closed form, a brute-force image sum written here
with explicit loops, the subunit method's own Oseen sum (openmm_fibre.interactions.pairs), or an
exact invariance.
"""

import numpy as np
import pytest

from openmm_fibre.chain.hydro import (Contacts, connector_tension, contact_projection, lubrication_forces,
                                      translation_projection, wake_spectral_radius, wake_velocity)
from openmm_fibre.errors import ParameterError
from openmm_fibre.flows.cell import PeriodicCell
from openmm_fibre.interactions.pairs import Interactions, oseen_velocity

L = 33.8
ZETA = 6 * np.pi


def straight(ne=16, b=2.0, centre=(0.0, 0.0, 0.0), direction=(1.0, 0.0, 0.0)):
    p = np.asarray(direction, float) / np.linalg.norm(direction)
    s = (np.arange(ne) - (ne - 1) / 2) * b
    return np.asarray(centre, float) + s[:, None] * p


def random_suspension(nf, ne, rng, b=2.0, side=L):
    com = rng.uniform(0, side, (nf, 3))
    p = rng.normal(size=(nf, 3))
    return np.stack([straight(ne, b, c, d) for c, d in zip(com, p)])


def brute_wake(x, F, eta, cell, shear, layers, half):
    """Reference: the explicit lattice sum of wake_velocity's docstring, one target at a time
    (minimum image from PeriodicCell, copies d0 + ka a + kb b + kc c, box window, own fibre
    excluded at its reference-cell separation), physical sign."""
    nf, ne, _ = x.shape
    xf, f = x.reshape(-1, 3), F.reshape(-1, 3)
    box = cell.box_vectors(shear)
    shifts = [ka * box[0] + kb * box[1] + kc * box[2] for ka in range(-layers, layers + 1)
              for kb in range(-layers, layers + 1) for kc in range(-layers, layers + 1)]
    v = np.zeros_like(xf)
    for i in range(len(xf)):
        direct = xf[i] - xf
        d0 = cell.minimum_image(direct, shear)
        own = np.arange(len(xf)) // ne == i // ne
        for s in shifts:
            d = d0 + s
            r = np.linalg.norm(d, axis=1)
            ok = np.all(np.abs(d) <= half * (1 + 1e-10), axis=1) & (r > 0)
            ok &= ~(own & np.all(np.abs(d - direct) < 1e-9, axis=1))
            for j in np.flatnonzero(ok):
                om = (np.eye(3) + np.outer(d[j], d[j]) / r[j] ** 2) / (8 * np.pi * eta * r[j])
                v[i] -= om @ f[j]
    return v.reshape(x.shape)


# ------------------------------------------------------------------------------------------
# AC6: the wake


@pytest.mark.parametrize("eta", [1.0, 1.7])
def test_point_force_velocity_along_and_across_the_line(eta):
    """Reference: the Stokeslet, u = f / (4 pi eta r) along the line of the force and
    f / (8 pi eta r) across it (eq. 3.7). A one-bead fibre whose force on the fluid is f (fluid
    force on it F = -f) at the origin, a force-free one-bead fibre at r = 4 along x."""
    x = np.array([[[0.0, 0.0, 0.0]], [[4.0, 0.0, 0.0]]])
    for f, expect in ((np.array([2.5, 0, 0]), 2.5 / (4 * np.pi * eta * 4)),
                      (np.array([0, 2.5, 0]), 2.5 / (8 * np.pi * eta * 4))):
        F = np.zeros_like(x)
        F[0, 0] = -f
        v = wake_velocity(x, F, viscosity=eta)
        assert np.allclose(v[1, 0], expect * f / np.linalg.norm(f), rtol=1e-12, atol=0)
        assert np.allclose(v[0, 0], 0.0, atol=0)       # the force-free bead sends nothing


def test_physical_and_thesis_signs_for_a_moving_bead():
    """Reference: a bead moving at +U through fluid at rest feels F = -zeta U (eq. 3.4); with the
    physical Stokeslet sign it drags a neighbour on its line of motion along +x at
    (3a / (2r)) U and one beside it at (3a / (4r)) U (spec 1.4); the thesis sign gives minus that."""
    U, r = 0.8, 4.0
    x = np.array([[[0.0, 0.0, 0.0]], [[r, 0.0, 0.0]], [[0.0, r, 0.0]]])
    F = np.zeros_like(x)
    F[0, 0] = -ZETA * np.array([U, 0, 0])
    phys = wake_velocity(x, F)
    thesis = wake_velocity(x, F, sign="thesis")
    assert np.allclose(phys[1, 0], [1.5 * U / r, 0, 0], rtol=1e-12, atol=1e-15)
    assert np.allclose(phys[2, 0], [0.75 * U / r, 0, 0], rtol=1e-12, atol=1e-15)
    assert phys[1, 0, 0] > 0 and thesis[1, 0, 0] < 0
    assert np.allclose(thesis, -phys, rtol=0, atol=1e-15)


def test_own_fibre_is_excluded_in_free_space():
    """Reference: spec A4. A lone fibre in free space has no wake, whatever its forces; a second
    fibre's wake is additive."""
    rng = np.random.default_rng(3)
    one = straight(16)[None]
    assert np.all(wake_velocity(one, rng.normal(size=one.shape)) == 0)
    x = np.stack([straight(5), straight(5, centre=(0, 6, 0))])
    F = rng.normal(size=x.shape)
    only0, only1 = F.copy(), F.copy()
    only0[1] = 0
    only1[0] = 0
    v = wake_velocity(x, F)
    assert np.allclose(v[0], wake_velocity(x, only1)[0], rtol=1e-13, atol=0)
    assert np.allclose(v[1], wake_velocity(x, only0)[1], rtol=1e-13, atol=0)


@pytest.mark.parametrize("shear, layers, window", [(0.0, 1, None), (0.37, 1, None), (0.37, 1, L / 2),
                                                     (-0.2, 2, 1.5 * L), (0.1, 1, (20.0, 30.0, 12.0))])
def test_periodic_wake_matches_explicit_lattice_sum(shear, layers, window):
    """Reference: brute_wake, the image sum written out with PeriodicCell.minimum_image and
    explicit loops (own images included, own reference-cell beads excluded). Random 5-bead fibres
    of spacing 2.1125, one at the x of another (copies exactly on the window's faces), and beads
    at integer-ish coordinates; Lees-Edwards shears, two layers, the minimum-image window l/2, a
    window beyond the lattice and a box window."""
    rng = np.random.default_rng(7)
    cell = PeriodicCell((L, L, L))
    x = random_suspension(4, 5, rng, b=2.1125)
    x[3] = straight(5, 2.1125, centre=x[2].mean(0) + [0, 0, 3.0], direction=(0, 1, 0))   # equal x, y rows
    x = np.concatenate([x, straight(16, 2.1125, centre=(5, 6, 7))[None, :5]])              # exact ties
    F = rng.normal(size=x.shape)
    half = np.array(cell.size) if window is None else np.broadcast_to(np.asarray(window, float), (3,))
    v = wake_velocity(x, F, cell=cell, shear=shear, layers=layers, window=window)
    ref = brute_wake(x, F, 1.0, cell, shear, layers, half)
    assert np.allclose(v, ref, rtol=0, atol=1e-12 * np.abs(ref).max())


def test_long_fibre_own_images_against_lattice_sum():
    """Reference: brute_wake for 16-bead fibres longer than half the cell (b = 2 and l/NE), where
    the nearest image of a bead of the same fibre is an image, not the bead itself."""
    rng = np.random.default_rng(11)
    cell = PeriodicCell((L, L, L))
    for b in (2.0, L / 16):
        x = random_suspension(2, 16, rng, b=b)
        F = rng.normal(size=x.shape)
        ref = brute_wake(x, F, 1.0, cell, 0.23, 1, np.array(cell.size))
        v = wake_velocity(x, F, cell=cell, shear=0.23)
        assert np.allclose(v, ref, rtol=0, atol=1e-12 * np.abs(ref).max())


def test_agrees_with_subunit_methods_oseen_sum_without_window():
    """Reference: openmm_fibre.interactions.pairs.oseen_velocity (the subunit method's
    independent image sum, Lees-Edwards, same-particle pairs excluded at their nearest image)
    for short fibres, where the nearest image of a same-fibre bead is the bead itself."""
    rng = np.random.default_rng(5)
    cell = PeriodicCell((L, L, L))
    x = random_suspension(6, 3, rng)
    F = rng.normal(size=x.shape)
    for shear, layers in ((0.0, 1), (0.41, 1), (1.3, 2)):
        v = wake_velocity(x, F, cell=cell, shear=shear, layers=layers, window=np.inf)
        inter = Interactions(wake=True, wake_layers=layers, wake_same_particle=False)
        bodies = np.repeat(np.arange(6), 3)
        ref = oseen_velocity(x.reshape(-1, 3), -F.reshape(-1, 3), 1.0, bodies, inter, cell, shear)
        assert np.allclose(v.reshape(-1, 3), ref, rtol=0, atol=1e-12 * np.abs(ref).max())


def test_wake_invariances_of_a_periodic_cell():
    """Reference: exact symmetries. Relabelling the fibres, a common translation and moving one
    fibre whole by a lattice vector (re-entry, Lees-Edwards b included) leave the wake unchanged
    to 1e-10."""
    rng = np.random.default_rng(2)
    cell = PeriodicCell((L, L, L))
    shear = 0.29
    x = random_suspension(8, 16, rng)
    F = rng.normal(size=x.shape)
    v = wake_velocity(x, F, cell=cell, shear=shear)
    scale = np.abs(v).max()
    perm = rng.permutation(8)
    assert np.allclose(wake_velocity(x[perm], F[perm], cell=cell, shear=shear), v[perm], rtol=0, atol=1e-10 * scale)
    moved = wake_velocity(x + [3.3, -7.1, 12.9], F, cell=cell, shear=shear)
    assert np.allclose(moved, v, rtol=0, atol=1e-10 * scale)
    box = cell.box_vectors(shear)
    y = x.copy()
    y[3] += box[1] - box[0]
    y[5] -= box[2]
    assert np.allclose(wake_velocity(y, F, cell=cell, shear=shear), v, rtol=0, atol=1e-10 * scale)


def test_free_space_and_periodic():
    """Reference: a compact cluster (span < 8) in a cell whose window (10) reaches no image gives
    the free-space wake exactly; with the default window l the difference is the images'
    contribution, which the explicit sum brute_wake reproduces."""
    rng = np.random.default_rng(4)
    x = np.stack([straight(3, centre=c, direction=d) for c, d in
                  zip(rng.uniform(0, 3, (4, 3)), rng.normal(size=(4, 3)))])
    F = rng.normal(size=x.shape)
    cell = PeriodicCell((L, L, L))
    free = wake_velocity(x, F)
    assert np.allclose(wake_velocity(x, F, cell=cell, window=10.0), free, rtol=1e-13, atol=0)
    periodic = wake_velocity(x, F, cell=cell)
    assert np.abs(periodic - free).max() > 1e-3 * np.abs(free).max()
    assert np.allclose(periodic, brute_wake(x, F, 1.0, cell, 0.0, 1, np.array(cell.size)), rtol=1e-12, atol=1e-14)


def test_wake_rejects_bad_values():
    x = straight(3)[None]
    with pytest.raises(ParameterError):
        wake_velocity(x, np.zeros((1, 2, 3)))
    with pytest.raises(ParameterError):
        wake_velocity(x, np.zeros_like(x), viscosity=0)
    with pytest.raises(ParameterError):
        wake_velocity(x, np.zeros_like(x), sign="up")
    with pytest.raises(ParameterError):
        wake_velocity(x, np.zeros_like(x), cell=PeriodicCell((L, L, L)), layers=-1)
    with pytest.raises(ParameterError):
        wake_velocity(x, np.zeros_like(x), window=-1.0)
    with pytest.raises(ParameterError):
        wake_velocity(x, np.zeros_like(x), cell=PeriodicCell((L, L, L)), shear=np.nan)


# ------------------------------------------------------------------------------------------
# AC7: lubrication and contact


def two_beads(gap, closing=1.0, a=1.0):
    """Two one-bead fibres on the x axis at gap h - 2a = gap; fibre 1 (at +x) approaches fibre 0
    at ``closing``."""
    x = np.array([[[0.0, 0.0, 0.0]], [[2 * a + gap, 0.0, 0.0]]])
    v = np.zeros_like(x)
    v[1, 0, 0] = -closing
    return x, v


@pytest.mark.parametrize("coefficient, expect", [(3 * np.pi, 94.24777960769379), (1.5 * np.pi, 47.12388980384690)])
def test_squeeze_force_closed_form(coefficient, expect):
    """Reference: eq. 3.10, |F| = c eta a^2 / (h - 2a) |V_sqz| = 3 pi / 0.1 = 94.248 (thesis c)
    and 47.124 (exact 1.5 pi, A17) at gap 0.1 closing at unit speed; repulsive, equal and
    opposite; c eta a^2 / gap with a = 2, eta = 3."""
    x, v = two_beads(0.1)
    F, contacts = lubrication_forces(x, v, coefficient=coefficient)
    assert np.allclose(F[1, 0], [expect, 0, 0], rtol=1e-12, atol=0)     # pushed away (+x)
    assert np.allclose(F[0, 0], -F[1, 0], rtol=0, atol=0)
    assert len(contacts) == 0 and contacts.min_gap == pytest.approx(0.1, rel=1e-12)
    x, v = two_beads(0.1, a=2.0)
    F, _ = lubrication_forces(x, v, radius=2.0, viscosity=3.0, coefficient=coefficient)
    assert F[1, 0, 0] == pytest.approx(coefficient * 3.0 * 4.0 / 0.1, rel=1e-12)
    # separating beads are held together (attraction), the tangential motion feels nothing
    x, v = two_beads(0.1, closing=-1.0)
    assert lubrication_forces(x, v)[0][1, 0, 0] == pytest.approx(-94.24777960769379, rel=1e-12)
    v = np.zeros_like(x)
    v[1, 0] = [0.0, 1.0, -2.0]
    assert np.all(lubrication_forces(x, v)[0] == 0)


def test_range_contacts_and_same_fibre():
    """Reference: the active range eps_gap <= h - 2a <= 0.2a (L722-732): zero above the cutoff and
    below eps_gap (a contact), and between beads of one fibre (A19)."""
    for gap, active in ((0.2001, False), (0.1999, True), (0.05, True), (1.001e-3, True), (0.999e-3, False), (5e-4, False), (-0.01, False)):
        x, v = two_beads(gap)
        F, contacts = lubrication_forces(x, v)
        assert (np.abs(F).max() > 0) == active, gap
        assert len(contacts) == (gap < 1e-3), gap
    x, v = two_beads(5e-4)
    _, contacts = lubrication_forces(x, v)
    assert (contacts.fibre[0], contacts.bead[0], contacts.partner_fibre[0], contacts.partner_bead[0]) in \
        ((1, 0, 0, 0), (0, 0, 1, 0))
    n = contacts.normal[0] * (1 if contacts.fibre[0] == 1 else -1)
    assert np.allclose(n, [1, 0, 0]) and contacts.gap[0] == pytest.approx(5e-4, rel=1e-9)
    assert contacts.min_gap == pytest.approx(5e-4, rel=1e-9)
    # one fibre of beads at gap 0.1, closing: no force, no contact
    x = np.array([[[0.0, 0, 0], [2.1, 0, 0], [4.0005, 0, 0]]])
    v = np.zeros_like(x)
    v[0, 1, 0] = -1.0
    F, contacts = lubrication_forces(x, v)
    assert np.all(F == 0) and len(contacts) == 0 and contacts.min_gap == np.inf


def test_lees_edwards_image_velocity():
    """Reference: under Lees-Edwards the image one cell up in y moves at +rate L_y along x. Two
    beads across the y boundary, the partner's image 2.1 along x of the bead: both moving with
    the local flow rate y e_x gives zero force (without the shift the relative velocity would be
    rate L_y); adding a unit closing speed gives the free-space 94.248."""
    cell = PeriodicCell((L, L, L))
    shear, rate = 0.3, 1.0
    b = cell.box_vectors(shear)[1]
    a_pos = np.array([5.0, L - 0.5, 7.0])
    b_pos = a_pos + [2.1, 0, 0] - b                     # its image b + (delta, L, 0) sits at a + 2.1 x
    x = np.array([[a_pos], [b_pos]])
    v = np.zeros_like(x)
    v[:, 0, 0] = rate * x[:, 0, 1]
    F, contacts = lubrication_forces(x, v, cell=cell, shear=shear, rate=rate)
    assert np.abs(F).max() < 1e-9 and contacts.min_gap == pytest.approx(0.1, rel=1e-9)
    v[1, 0, 0] -= 1.0                                     # the image closes on a at unit speed
    F, _ = lubrication_forces(x, v, cell=cell, shear=shear, rate=rate)
    assert np.allclose(F[0, 0], [-94.24777960769379, 0, 0], rtol=1e-9)
    assert np.allclose(F[1, 0], -F[0, 0], rtol=0, atol=0)
    # with rate = 0 the images are fixed copies (the thesis's) and the flow's jump is felt
    F, _ = lubrication_forces(x, v, cell=cell, shear=shear, rate=0.0)
    assert F[0, 0, 0] == pytest.approx(-3 * np.pi / 0.1 * (1 + rate * L), rel=1e-9)


def test_fibre_and_its_own_image():
    """Reference: a fibre of spacing l/NE along x meets its own image end to end at gap
    l/NE - 2 = 0.1125 (spec errata, A11). Counted by default (the image is another body),
    not with self_images=False."""
    cell = PeriodicCell((L, L, L))
    x = straight(16, L / 16, centre=(10, 10, 10))[None]
    v = np.zeros_like(x)
    v[0, 0, 0] = 1.0                                      # bead 0 moves towards the last bead's image
    F, contacts = lubrication_forces(x, v, cell=cell)
    force = 3 * np.pi / (L / 16 - 2)
    assert np.allclose(F[0, 0], [-force, 0, 0], rtol=1e-9) and np.allclose(F[0, -1], [force, 0, 0], rtol=1e-9)
    assert contacts.min_gap == pytest.approx(L / 16 - 2, rel=1e-9)
    F, contacts = lubrication_forces(x, v, cell=cell, self_images=False)
    assert np.all(F == 0) and contacts.min_gap == np.inf


def test_contact_projection_sign_from_first_principles():
    """Reference: the bead velocity of a rotation, w x R, along the normal nhat (away from the
    partner) is (w x R) . nhat = w . (R x nhat); the rule removes w along e = R x nhat / |R x nhat|
    exactly when that is negative (approaching). Fibre 0 along x about the origin touches fibre 1
    (along x, centred at (30, -2.0005, 0)) at its last bead from above."""
    x = np.stack([straight(16), straight(16, centre=(30.0, -2.0005, 0.0))])
    com = x.mean(axis=1)
    _, contacts = lubrication_forces(x, np.zeros_like(x))
    assert len(contacts) == 1
    n, nu, m, mu = contacts.fibre[0], contacts.bead[0], contacts.partner_fibre[0], contacts.partner_bead[0]
    nhat = contacts.normal[0]
    for w0, w1, approaching in (((0, 0, -1.0), (0, 0, 0.0), (True, False)),   # fibre 0's tip swings down
                                ((0, 0, 1.0), (0, 0, -1.0), (False, True)),   # fibre 1's end swings up
                                ((0.7, 0, 0), (-0.3, 0, 0), (False, False))):  # spin about the axis
        omega = np.array([w0, w1], float)
        # first principles: normal speed of each contact bead, positive = moving away
        away_n = np.cross(omega[n], x[n, nu] - com[n]) @ nhat
        away_m = np.cross(omega[m], x[m, mu] - com[m]) @ -nhat
        got, removed = contact_projection(omega, com, x, contacts)
        expect = dict(zip((n, m), (away_n < 0, away_m < 0)))
        assert (expect[0], expect[1]) == approaching
        assert removed == sum(approaching)
        for fib, bead, normal in ((n, nu, nhat), (m, mu, -nhat)):
            speed = np.cross(got[fib], x[fib, bead] - com[fib]) @ normal
            assert speed >= -1e-12                          # nothing drives a bead into its partner
            if not expect[fib]:
                assert np.array_equal(got[fib], omega[fib])
    # the approaching part is removed, the rest kept: w = (0.2, 0.5, -1) on fibre 0
    omega = np.array([[0.2, 0.5, -1.0], [0.0, 0.0, 0.0]])
    got, removed = contact_projection(omega, com, x, contacts)
    assert removed == 1 and np.allclose(got[0], [0.2, 0.5, 0.0], rtol=0, atol=1e-15)


def test_translation_projection():
    """Reference: spec A18, the approaching normal component of a fibre's translation removed."""
    x = np.stack([straight(16), straight(16, centre=(30.0, -2.0005, 0.0))])
    _, contacts = lubrication_forces(x, np.zeros_like(x))
    n = contacts.fibre[0]
    nhat = contacts.normal[0]
    u = np.zeros((2, 3))
    u[n] = -0.4 * nhat + [0, 0, 0.3]                     # fibre n moves onto its partner
    u[1 - n] = 0.2 * nhat                                 # the partner too
    got, removed = translation_projection(u, contacts)
    assert removed == 2 and np.allclose(got[n], [0, 0, 0.3], atol=1e-15) and np.allclose(got[1 - n], 0, atol=1e-15)
    got, removed = translation_projection(-u, contacts)
    assert removed == 0 and np.array_equal(got, -u)


def test_lubrication_rejects_bad_values():
    x, v = two_beads(0.1)
    for kw in ({"cutoff": 0}, {"eps_gap": 0.3}, {"coefficient": -1}, {"radius": np.nan}, {"cell": "cube"}):
        with pytest.raises(ParameterError):
            lubrication_forces(x, v, **kw)
    with pytest.raises(ParameterError):
        contact_projection(np.zeros((3, 3)), np.zeros((2, 3)), x, Contacts.empty())


# ------------------------------------------------------------------------------------------
# AC8: connector tension


@pytest.mark.parametrize("b, middle", [(2.0, 1206.3715789784806), (L / 16, 1274.2)])
def test_tension_of_a_rigid_fibre_in_uniaxial_extension(b, middle):
    """Reference: AC8 closed form. A rigid straight fibre along x in uniaxial extension
    K = diag(1, -1/2, -1/2), at rest at its centre and aligned (no rotation), wake off: the fluid
    forces are F_mu = -zeta (0 - K . R_mu) = zeta K . R_mu (eq. 3.4), and the tension of
    connector k is zeta sum_(mu beyond k) s_mu: 64 zeta = 1206.37 in the middle for b = 2
    (1274.2 for b = l/NE); the literal eq. 3.11 gives twice that."""
    K = np.diag([1.0, -0.5, -0.5])
    x = straight(16, b, centre=(0.0, 0.0, 0.0))
    F = ZETA * x @ K.T
    s = x[:, 0]
    expect = np.array([ZETA * s[k + 1:].sum() for k in range(15)])
    t = connector_tension(x, F)
    assert np.allclose(t, expect, rtol=1e-12, atol=1e-9)
    assert t[7] == pytest.approx(middle, rel=1e-9 if b == 2.0 else 1e-4)
    assert np.allclose(connector_tension(x, F, literal=True), 2 * expect, rtol=1e-12, atol=1e-9)
    X = connector_tension(x, F, vector=True)
    assert np.allclose(X, expect[:, None] * [1, 0, 0], rtol=1e-12, atol=1e-9)
    # many fibres at once, turned and moved: the same tensions
    rot = np.array([[0.0, -1, 0], [1, 0, 0], [0, 0, 1]])
    many = np.stack([x, x @ rot.T + [5, 6, 7]])
    assert np.allclose(connector_tension(many, np.stack([F, F @ rot.T])), [expect, expect], rtol=1e-12, atol=1e-9)


# ------------------------------------------------------------------------------------------
# A4: the wake's spectral radius


def test_spectral_radii_of_spec_a4():
    """Reference: the spec's A4 numbers (computed independently from zeta Omega): 3.65 for a
    straight touching 16-bead chain; the inter-fibre block of two parallel chains 3.14, 2.59 and
    1.97 at centre separations 2.001, 3.0, 5.0 (2.83 at 2.5, errata)."""
    chain = straight(16)
    assert wake_spectral_radius(chain) == pytest.approx(3.65, abs=0.005)
    for sep, expect in ((2.001, 3.14), (2.5, 2.83), (3.0, 2.59), (5.0, 1.97)):
        two = np.stack([chain, chain + [0, sep, 0]])
        assert wake_spectral_radius(two, same_fibre=False) == pytest.approx(expect, abs=0.005)
    # the operator is that of wake_velocity: V' = -(1/zeta) M F, checked on a 2-fibre cell
    cell = PeriodicCell((L, L, L))
    x = np.stack([straight(3), straight(3, centre=(4, 5, 6), direction=(0, 1, 1))])
    rng = np.random.default_rng(9)
    radius = wake_spectral_radius(x, same_fibre=False, cell=cell, shear=0.2)
    probe = rng.normal(size=x.shape)
    for _ in range(200):                                  # power iteration on -zeta V'
        probe = -ZETA * wake_velocity(x, probe, cell=cell, shear=0.2)
        probe /= np.linalg.norm(probe)
    value = np.linalg.norm(-ZETA * wake_velocity(x, probe, cell=cell, shear=0.2))
    assert value == pytest.approx(radius, rel=1e-6)
