"""Random suspensions and orientation tensors against closed forms and brute-force checks.

Thesis (Joung 2003) section 3.3.5: the reference cell is a cube of one fibre length, 33.8 for
the 16-bead fibres of section 3.5.2, whose suspensions NF = 46 and NF = 90 are quoted as
phi = 0.0798 and phi = 0.156.
"""

import math
import re

import numpy as np
import pytest

from openmm_fibre.analysis.orientation import orientation_tensors
from openmm_fibre.particles.builders import chain
from openmm_fibre.particles.suspension import (
    MAX_VOLUME_FRACTION,
    SuspensionError,
    particle_volume,
    random_rotations,
    random_suspension,
    volume_fraction,
)

CELL = 33.8
FIBRE = chain(n=16)
SPHERE = 4.0 / 3.0 * math.pi


def min_image_gaps(particles, L):
    """Smallest centre distance between subunits of different particles, by brute force."""
    x = np.concatenate([p.positions for p in particles])
    owner = np.repeat(np.arange(len(particles)), [p.n_subunits for p in particles])
    d = x[:, None, :] - x[None, :, :]
    d -= L * np.round(d / L)
    r = np.sqrt(np.sum(d * d, axis=-1))
    return r[owner[:, None] != owner[None, :]].min()


# ---------------------------------------------------------------------------- volumes
def test_volume_fraction_matches_the_thesis_pairs():
    """Closed form V_p = 16 * 4/3 pi; one fibre is phi = 0.001736 of the 33.8 cube, and NF 46,
    90 give the thesis's phi = 0.0798, 0.156 (0.1562 in section 4.3)."""
    assert particle_volume(FIBRE) == pytest.approx(16 * SPHERE, rel=1e-14)
    assert particle_volume(chain(n=16, radius=2.0)) == pytest.approx(8 * 16 * SPHERE, rel=1e-14)
    assert volume_fraction(FIBRE, CELL) == pytest.approx(0.001736, abs=5e-7)
    assert volume_fraction([FIBRE] * 46, CELL) == pytest.approx(0.0798, abs=5e-5)
    assert volume_fraction([FIBRE] * 90, [CELL] * 3) == pytest.approx(0.1562, abs=5e-5)
    mixed = [FIBRE, chain(n=4)]
    assert volume_fraction(mixed, [10.0, 20.0, 5.0]) == pytest.approx(20 * SPHERE / 1000.0)
    with pytest.raises(SuspensionError, match="cell_size"):
        volume_fraction([FIBRE], [10.0, -1.0, 10.0])


# ---------------------------------------------------------------------------- placement
def test_thesis_suspension_places_whole_particles_without_overlap():
    """phi 0.08 of 16-bead fibres in the 33.8 cube: 46 fibres (phi 0.0798); every copy a rigid
    motion of the fibre with its centroid in the box; no two subunits of different fibres closer
    than 2a + margin under the minimum image (brute force), and the bound is active."""
    ps = random_suspension(FIBRE, CELL, volume_fraction=0.08, seed=4)
    assert len(ps) == 46 == round(0.08 * CELL**3 / particle_volume(FIBRE))
    assert volume_fraction(ps, CELL) == pytest.approx(0.0798, abs=5e-5)
    ref = np.linalg.norm(FIBRE.positions[:, None] - FIBRE.positions[None], axis=-1)
    for p in ps:
        np.testing.assert_allclose(np.linalg.norm(p.positions[:, None] - p.positions[None], axis=-1),
                                   ref, atol=1e-11)
        assert np.all((p.centroid >= 0) & (p.centroid < CELL))
        assert np.array_equal(p.bonds, FIBRE.bonds) and p.metadata == FIBRE.metadata
    gap = min_image_gaps(ps, np.full(3, CELL))
    assert 2.1 - 1e-12 <= gap < 3.0
    # Whole particles stick out of the box, so the wrap matters for the check above.
    x = np.concatenate([p.positions for p in ps])
    assert x.min() < 0 and x.max() > CELL


def test_rectangular_box_and_margin_are_respected():
    """A non-cubic box (edges 40, 34, 36) and margin 0.5: brute-force minimum-image gaps >= 2.5."""
    L = np.array([40.0, 34.0, 36.0])
    ps = random_suspension(chain(n=8), L, count=120, margin=0.5, seed=2)
    assert len(ps) == 120
    assert 2.5 - 1e-12 <= min_image_gaps(ps, L) < 3.5
    assert all(np.all((p.centroid >= 0) & (p.centroid < L)) for p in ps)


def test_placement_is_deterministic_per_seed():
    def xyz(seed):
        return np.array([p.positions for p in random_suspension(FIBRE, CELL, count=20, seed=seed)])

    np.testing.assert_array_equal(xyz(7), xyz(7))
    assert not np.allclose(xyz(7), xyz(8))


def test_orientations_are_isotropic():
    """2000 dumbbells in a dilute box: a2 -> I/3 (within 0.05), a4_xxxx -> 1/5, <p> -> 0."""
    ps = random_suspension(chain(n=2), 60.0, count=2000, seed=1)
    p = np.array([s.orientation() for s in ps])
    a2, a4 = orientation_tensors(p[None])
    np.testing.assert_allclose(a2[0], np.eye(3) / 3, atol=0.05)
    assert a4[0, 0, 0, 0, 0] == pytest.approx(0.2, abs=0.03)
    np.testing.assert_allclose(p.mean(axis=0), 0.0, atol=0.05)


def test_random_rotations_are_haar_distributed():
    """Proper rotations whose trace moments match the Haar measure on SO(3): the character
    chi = tr R of the 3-d irreducible representation has <chi> = 0 and <chi^2> = 1."""
    R = random_rotations(np.random.default_rng(0), 20000)
    np.testing.assert_allclose(R @ np.swapaxes(R, 1, 2), np.broadcast_to(np.eye(3), R.shape), atol=1e-12)
    np.testing.assert_allclose(np.linalg.det(R), 1.0, atol=1e-12)
    chi = np.trace(R, axis1=1, axis2=2)
    assert chi.mean() == pytest.approx(0.0, abs=0.04)
    assert (chi**2).mean() == pytest.approx(1.0, abs=0.05)


def test_relaxation_packs_beyond_insertion_whole_and_without_overlap():
    """NF 64 (phi 0.111, where insertion stalls): placement "relaxation"
    gives rigid copies, centroids in the box, brute-force minimum-image gaps >= 2a + margin with
    the bound active, orientations not aligned (a2's largest eigenvalue well below 1); the same
    suspension for the same seed."""
    with pytest.raises(SuspensionError, match="could not place"):
        random_suspension(FIBRE, CELL, count=64, seed=1, max_attempts=2000)
    ps = random_suspension(FIBRE, CELL, count=64, seed=1, placement="relaxation")
    ref = np.linalg.norm(FIBRE.positions[:, None] - FIBRE.positions[None], axis=-1)
    for p in ps:
        np.testing.assert_allclose(np.linalg.norm(p.positions[:, None] - p.positions[None], axis=-1),
                                   ref, atol=1e-10)
        assert np.all((p.centroid >= 0) & (p.centroid < CELL))
    assert 2.1 - 1e-12 <= min_image_gaps(ps, np.full(3, CELL)) < 2.5
    P = np.array([s.orientation() for s in ps])
    a2 = np.einsum("ni,nj->ij", P, P) / len(P)
    assert np.linalg.eigvalsh(a2).max() < 0.5

    def xyz(seed):
        return np.array([p.positions for p in random_suspension(FIBRE, CELL, count=40, seed=seed,
                                                                placement="relaxation")])

    np.testing.assert_array_equal(xyz(3), xyz(3))


@pytest.mark.slow
def test_relaxation_places_the_thesis_nf90_isotropic():
    """The thesis's NF 90 (phi 0.156) in the 33.8 cube: no overlap, and orientations isotropic
    over 3 seeds (270 fibres: a2 within 0.06 of I/3, 2 standard errors)."""
    P = []
    for seed in (1, 2, 3):
        ps = random_suspension(FIBRE, CELL, count=90, seed=seed, placement="relaxation")
        assert min_image_gaps(ps, np.full(3, CELL)) >= 2.1 - 1e-12
        P += [s.orientation() for s in ps]
    P = np.array(P)
    np.testing.assert_allclose(np.einsum("ni,nj->ij", P, P) / len(P), np.eye(3) / 3, atol=0.06)


def test_relaxation_refuses_what_it_cannot_pack():
    with pytest.raises(SuspensionError, match="could not pack 150 particles at volume fraction 0.2603 in 3 Monte Carlo sweeps"):
        random_suspension(FIBRE, CELL, count=150, seed=1, placement="relaxation", max_attempts=3)
    with pytest.raises(SuspensionError, match="placement must be one of"):
        random_suspension(FIBRE, CELL, count=2, placement="random")


# ---------------------------------------------------------------------------- refusals
@pytest.mark.parametrize("kwargs, message", [
    ({}, "exactly one of count and volume_fraction, got neither"),
    ({"count": 3, "volume_fraction": 0.01}, "exactly one of count and volume_fraction, got both"),
    ({"volume_fraction": 0.0}, "volume_fraction must be a number > 0"),
    ({"volume_fraction": -0.1}, "volume_fraction must be a number > 0"),
    ({"count": 0}, "count must be an integer >= 1"),
    ({"count": 2.5}, "count must be an integer >= 1"),
    ({"volume_fraction": MAX_VOLUME_FRACTION + 0.01}, "above 0.64, the random close packing"),
    ({"count": 400}, "count=400 gives volume_fraction 0.694"),
    ({"count": 3, "margin": -1.0}, "margin must be"),
    ({"count": 3, "max_attempts": 0}, "max_attempts must be"),
])
def test_bad_requests_are_refused(kwargs, message):
    with pytest.raises(SuspensionError, match=re.escape(message)):
        random_suspension(FIBRE, CELL, **kwargs)


def test_particle_reaching_its_own_image_is_refused():
    """A 20-bead chain spans 38 + 2.1 > 33.8; the 16-bead one (32.1, over half the box) fits."""
    with pytest.raises(SuspensionError, match=r"spans 40\.1 radii .* smallest box edge 33\.8: "
                                              r"it would touch its own periodic image"):
        random_suspension(chain(n=20), CELL, count=1)
    with pytest.raises(SuspensionError, match="smallest box edge 20"):
        random_suspension(FIBRE, [40.0, 20.0, 40.0], count=1)
    assert len(random_suspension(FIBRE, CELL, count=1)) == 1


def test_impossible_packing_names_particle_count_and_fractions():
    """phi 0.5 of fibres jams near 0.1: the message gives the failing particle, the number
    placed and the phi reached (consistent with one another) and the phi asked for."""
    with pytest.raises(SuspensionError) as err:
        random_suspension(FIBRE, CELL, volume_fraction=0.5, max_attempts=500)
    m = re.fullmatch(r"could not place particle (\d+) of 288: 500 random trials all overlapped; "
                     r"(\d+) placed, volume fraction reached ([0-9.]+) of 0.5 asked for \(.*\)",
                     str(err.value))
    assert m, str(err.value)
    k, placed, reached = int(m[1]), int(m[2]), float(m[3])
    assert k == placed + 1 and 20 < placed < 100
    assert reached == pytest.approx(placed * 16 * SPHERE / CELL**3, rel=1e-3)


# ---------------------------------------------------------------------------- tensors
def test_orientation_tensors_of_exact_samples():
    """Aligned along x: a2 = diag(1, 0, 0), a4 = e_x^4. Half along x, half along y:
    a2 = diag(1/2, 1/2, 0), a4_xxxx = 1/2, a4_xxyy = 0. Frames are averaged separately, and
    vector lengths do not count."""
    ex, ey = np.eye(3)[0], np.eye(3)[1]
    p = np.array([[2.5 * ex, ex, 0.1 * ex, 7 * ex], [ex, -3 * ey, ex, ey]])
    a2, a4 = orientation_tensors(p)
    assert a2.shape == (2, 3, 3) and a4.shape == (2, 3, 3, 3, 3)
    np.testing.assert_allclose(a2[0], np.diag([1.0, 0.0, 0.0]), atol=1e-15)
    e4 = np.zeros((3, 3, 3, 3))
    e4[0, 0, 0, 0] = 1.0
    np.testing.assert_allclose(a4[0], e4, atol=1e-15)
    np.testing.assert_allclose(a2[1], np.diag([0.5, 0.5, 0.0]), atol=1e-15)
    assert a4[1, 0, 0, 0, 0] == pytest.approx(0.5) and a4[1, 1, 1, 1, 1] == pytest.approx(0.5)
    assert a4[1, 0, 0, 1, 1] == 0.0


def test_orientation_tensor_identities_for_random_input():
    """trace a2 = 1 and a_ijkk = a_ij = a_kkij (eq. 2.7 for unit p), full symmetry, to 1e-12."""
    p = np.random.default_rng(5).normal(size=(6, 11, 3)) * 3.0
    a2, a4 = orientation_tensors(p)
    np.testing.assert_allclose(np.trace(a2, axis1=1, axis2=2), 1.0, atol=1e-12)
    np.testing.assert_allclose(np.einsum("fijkk->fij", a4), a2, atol=1e-12)
    np.testing.assert_allclose(np.einsum("fkkij->fij", a4), a2, atol=1e-12)
    np.testing.assert_allclose(a2, np.swapaxes(a2, 1, 2), atol=1e-15)
    for perm in [(0, 2, 1, 3, 4), (0, 3, 2, 1, 4), (0, 4, 2, 3, 1)]:
        np.testing.assert_allclose(a4, np.transpose(a4, perm), atol=1e-15)
    u = p[2] / np.linalg.norm(p[2], axis=1, keepdims=True)
    np.testing.assert_allclose(a2[2], u.T @ u / 11, atol=1e-15)


def test_orientation_tensors_refuse_zero_vectors_and_bad_shapes():
    p = np.ones((2, 3, 3))
    p[1, 2] = 0.0
    with pytest.raises(ValueError, match=r"index \(1, 2\) .* no direction"):
        orientation_tensors(p)
    with pytest.raises(ValueError, match="shape"):
        orientation_tensors(np.ones((2, 3, 2)))
    with pytest.raises(ValueError, match="at least one particle"):
        orientation_tensors(np.ones((2, 0, 3)))
