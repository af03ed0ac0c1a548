"""Species data: copies, orientation, the free-draining aspect ratio, global arrays."""

import numpy as np
import pytest

from openmm_fibre.particles.builders import BUILDERS
from openmm_fibre.particles.species import Species, combine, rotation_between


@pytest.mark.parametrize("levels", [3, 8, 40])
def test_free_draining_aspect_ratio_of_square_rod(levels):
    """Closed form: levels at z = 6k give S_par = 3 (n^2 - 1), corners at (+-3, +-3) give
    S_perp = 9, so a_e = sqrt((n^2 - 1) / 3)."""
    rod = BUILDERS["square_rod"](levels=levels)
    assert rod.effective_aspect_ratio == pytest.approx(np.sqrt((levels**2 - 1) / 3), rel=1e-12)


def test_oriented_turns_the_orientation_vector_and_keeps_shape():
    rod = BUILDERS["square_rod"](levels=6)
    target = np.array([1.0, 2.0, -0.5]) / np.linalg.norm([1.0, 2.0, -0.5])
    turned = rod.oriented(target).centred_at([1, 2, 3])
    np.testing.assert_allclose(turned.orientation(), target, atol=1e-12)
    np.testing.assert_allclose(turned.centroid, [1, 2, 3], atol=1e-12)
    d = np.linalg.norm(turned.positions[turned.bonds[:, 1]] - turned.positions[turned.bonds[:, 0]], axis=1)
    np.testing.assert_allclose(d, rod.rest_lengths, rtol=1e-12)
    # the original is untouched (immutable data, copies on change)
    np.testing.assert_allclose(rod.orientation(), [0, 0, 1], atol=1e-12)
    with pytest.raises(ValueError):
        rod.positions[0, 0] = 5.0


@pytest.mark.parametrize("a,b", [([1, 0, 0], [0, 1, 0]), ([0, 0, 1], [0, 0, -1]), ([1, 1, 1], [1, 1, 1])])
def test_rotation_between(a, b):
    R = rotation_between(a, b)
    np.testing.assert_allclose(R @ R.T, np.eye(3), atol=1e-12)
    assert np.linalg.det(R) == pytest.approx(1.0)
    np.testing.assert_allclose(R @ (np.array(a) / np.linalg.norm(a)), np.array(b) / np.linalg.norm(b), atol=1e-12)


def test_straight_joints_follow_lattice_lines():
    """A straight chain of n beads has n - 2 straight joints; the 10x10x2 plate has one per
    interior point of each lattice line (x rows, y rows, in-plane diagonals)."""
    chain = BUILDERS["chain"](n=7, bending=False)
    assert len(chain.with_straight_joints().angles) == 5
    plate = BUILDERS["plate"](bracing=1).with_straight_joints()
    # per layer: x and y rows 2 * 10 * 8, the two diagonal directions 2 * 8 * 8; two layers
    assert len(plate.angles) == 2 * (2 * 10 * 8 + 2 * 8 * 8)
    np.testing.assert_allclose(plate.rest_angles, np.pi)


def test_invalid_species_rejected():
    with pytest.raises(ValueError, match="itself"):
        Species("x", [[0, 0, 0], [2, 0, 0]], [[1, 1]], 1.0, 1.0)
    with pytest.raises(ValueError, match=">= 0"):
        Species("x", [[0, 0, 0], [2, 0, 0]], [[0, 1]], -1.0, 1.0)
    with pytest.raises(ValueError, match="outside"):
        Species("x", [[0, 0, 0], [2, 0, 0]], [[0, 2]], 1.0, 1.0)


def test_combine_global_arrays():
    a, b = BUILDERS["square_rod"](levels=3), BUILDERS["chain"](n=4, E=100.0)
    g = combine([a, b])
    assert list(g.offsets) == [0, 12, 16]
    assert g.bonds.max() == 15 and len(g.bonds) == len(a.bonds) + len(b.bonds)
    np.testing.assert_allclose(g.k_bond[-1], np.pi / 2 * 100.0)
    np.testing.assert_allclose(g.k_angle, np.pi / 8 * 100.0)
    assert g.angles.min() >= 12
