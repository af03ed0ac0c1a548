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
    explicit loops (own images included, own reference-cell beads excluded). Fibres of 5 beads
    of spacing 2.1125, some longer than half... and aligned copies to put copies on the window's
    faces (ties)."""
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
