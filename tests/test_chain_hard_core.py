"""The chain method's hard core (openmm_fibre.chain.resistance.hard_core): the contact solve that
moves overlapping fibres apart, whole, translated and turned, and the earlier push.

Independent references: a closed form (two parallel fibres share the overlap equally, without
turning), a general-purpose constrained minimiser (scipy's SLSQP) for the least-drag property,
the exact invariant that no pair is left overlapping, and the compiled step written separately
in C++ (tests/test_chain_compiled.py's reading: the two engines agree to round-off)."""

import numpy as np
import pytest
from scipy.optimize import minimize

from openmm_fibre.chain.engine import ChainEngine, ChainMethod
from openmm_fibre.chain.geometry import fibres_from_species
from openmm_fibre.chain.hydro import bead_pairs
from openmm_fibre.chain.kinematics import GYRATION_FLOOR, cross, gyration_tensors
from openmm_fibre.chain.resistance import HARD_CORE_MARGIN, contact_displacements, hard_core
from openmm_fibre.errors import ParameterError
from openmm_fibre.flows.cell import PeriodicCell
from openmm_fibre.flows.linear import SimpleShear
from openmm_fibre.interactions.pairs import Interactions
from openmm_fibre.particles.builders import BUILDERS
from openmm_fibre.particles.suspension import random_suspension

SIDE = 33.8
CELL = PeriodicCell((SIDE,) * 3)


def straight(centre, direction, ne=16):
    p = np.asarray(direction, float) / np.linalg.norm(direction)
    return np.asarray(centre, float) + ((np.arange(ne) - (ne - 1) / 2) * 2.0)[:, None] * p


def _deepest(x, ne, cell=None, shear=0.0):
    gap = bead_pairs(x.reshape(-1, 3), ne, 1.0, 0.0, cell, shear)[3]
    return float(-gap.min()) if len(gap) and gap.min() < 0 else 0.0


def test_two_parallel_fibres_share_the_overlap_and_do_not_turn():
    """Closed form: side by side at centre distance 2 - delta, each fibre moves delta / 2 (plus half
    the margin) apart along the normal, and neither turns (the pairs' moments cancel)."""
    delta = 0.3
    x = np.stack([straight((0, 0, 0), (1, 0, 0)), straight((0, 2 - delta, 0), (1, 0, 0))])
    com = x.mean(axis=1)
    x_new, com_new, moves, turn = hard_core(x, com, 1.0)
    assert moves == 16
    shift = 0.5 * (delta + HARD_CORE_MARGIN)
    assert com_new - com == pytest.approx(np.array([[0, -shift, 0], [0, shift, 0]]), abs=1e-9)
    assert np.abs(turn - np.eye(3)).max() < 1e-9
    assert _deepest(x_new, 16) == 0.0


def _from_end(start, direction, ne=16):
    p = np.asarray(direction, float) / np.linalg.norm(direction)
    return np.asarray(start, float) + np.arange(ne)[:, None] * 2.0 * p


def test_a_crossing_contact_is_resolved_with_the_least_drag_a_general_minimiser_finds():
    """Three fibres touching end to end at angles (so that turning is cheaper than translating):
    the solve's (t, theta) against SLSQP's minimum of sum NE |t|^2 + theta.I_g.theta under the same
    linearised constraints, and the constraints met."""
    a = straight((0, 0, 0), (1, 0, 0))
    x = np.stack([a, _from_end(a[-1] + np.array([0.3, 1.8, 0.2]), (0.2, 1, 0.5)),
                  _from_end(a[0] + np.array([-0.2, -1.75, 0.3]), (-0.3, -1, 0.4))])
    com = x.mean(axis=1)
    i, j, d, gap = bead_pairs(x.reshape(-1, 3), 16, 1.0, 0.2, None, 0.0)
    assert np.sum(gap < 0) >= 2
    t, theta = contact_displacements(x, com, i, j, d, gap, 1.0)
    assert np.abs(theta).max() > 1e-3   # it turns them

    R = x - com[:, None, :]
    Ig = gyration_tensors(R)
    # floored along each fibre's axis as the solve does (a straight fibre's spin moves no bead)
    Ig = Ig + GYRATION_FLOOR * np.einsum("fni,fni->f", R, R)[:, None, None] * np.eye(3)
    nh = d / np.linalg.norm(d, axis=1)[:, None]

    def constraints(q):
        q = q.reshape(3, 6)
        u = (q[:, :3][:, None, :] + cross(q[:, 3:][:, None, :], R)).reshape(-1, 3)
        return gap + np.einsum("ck,ck->c", nh, u[i] - u[j]) - HARD_CORE_MARGIN

    # both linear / quadratic in q: their matrices column by column
    C = np.stack([constraints(e) - constraints(np.zeros(18)) for e in np.eye(18)], axis=1)
    H = np.zeros((18, 18))
    for f in range(3):
        H[6 * f:6 * f + 3, 6 * f:6 * f + 3] = 16 * np.eye(3)
        H[6 * f + 3:6 * f + 6, 6 * f + 3:6 * f + 6] = Ig[f]

    best = minimize(lambda q: (q @ H @ q, 2 * H @ q), np.zeros(18), jac=True, method="SLSQP",
                    constraints=[{"type": "ineq", "fun": constraints, "jac": lambda q: C}],
                    options={"ftol": 1e-15, "maxiter": 1000})
    ours = np.concatenate([t, theta], axis=1).ravel()
    assert best.success
    assert constraints(ours).min() > -1e-9
    assert ours @ H @ ours == pytest.approx(best.fun, rel=1e-7)
    assert np.abs(ours - best.x).max() < 1e-5 * np.abs(ours).max()


def test_a_jammed_bundle_is_separated_where_the_push_leaves_it_overlapped():
    """A 5 x 5 bundle of nearly parallel fibres 1.9 a apart, each tilted and slid at random (overlaps
    to 0.66 a): the contact solve leaves no pair overlapping (an exact invariant), the push leaves
    tenths of a radius; the moves are rigid (shapes kept, rotations orthonormal)."""
    rng = np.random.default_rng(0)
    x = np.stack([straight((rng.normal(scale=0.3), 1.9 * p, 1.9 * q), np.array([1.0, 0, 0]) + rng.normal(scale=0.01, size=3))
                  for p in range(5) for q in range(5)])
    com = x.mean(axis=1)
    assert _deepest(x, 16) > 0.5
    xs, cs, moves, turn = hard_core(x, com, 1.0)
    xp, _, _, _ = hard_core(x, com, 1.0, solve="push")
    assert moves > 100
    assert _deepest(xs, 16) == 0.0
    assert _deepest(xp, 16) > 0.1
    assert np.abs(np.einsum("fij,fkj->fik", turn, turn) - np.eye(3)).max() < 1e-12
    # rigid moves: every fibre's beads about the new centre are the old ones turned by its rotation
    assert np.abs(xs - cs[:, None, :] - np.einsum("fij,fnj->fni", turn, x - com[:, None, :])).max() < 1e-9


def test_the_engine_keeps_frames_with_the_turned_beads_and_refuses_an_unknown_solve():
    """Sheared at NF 46, the engine's frames map each fibre's body offsets onto its beads after the
    hard core turned them (to round-off), and hard_core_solve must be "contacts" or "push"."""
    ps = random_suspension(BUILDERS["chain"](n=16), CELL.size, count=46, seed=2, margin=0.1)
    fibres, com, frames = fibres_from_species(ps, 16.9, None, None)
    e = ChainEngine(fibres, com, frames, SimpleShear(1.0), 1.0, 0.01, ChainMethod(), Interactions(lubrication=True),
                    CELL)
    e.step(80)
    assert e.hard_core_moves > 0
    assert np.abs(e._overlay() - e.x).max() < 1e-8
    assert _deepest(e.x, 16, *e.lattice()) < 1e-6
    with pytest.raises(ParameterError, match="hard_core_solve"):
        ChainMethod(hard_core_solve="nearest")


def test_fibres_crossed_through_each_other_fall_back_to_the_push():
    """One fibre threaded between two beads of another (overlaps of 1 a with opposed normals): no
    rigid move meets both to first order, so the solve returns None and the pass pushes; the hard
    core still runs its passes (and the push's first pass is what it did)."""
    a = straight((0, 0, 0), (1, 0, 0))
    b = straight((0, 0, 0), (0, 1, 0))   # beads at y = +-1, +-3, ...: a's middle passes between two
    x = np.stack([a, b])
    com = x.mean(axis=1)
    i, j, d, gap = bead_pairs(x.reshape(-1, 3), 16, 1.0, 0.2, None, 0.0)
    assert contact_displacements(x, com, i, j, d, gap, 1.0) is None
    once = hard_core(x, com, 1.0, sweeps=1)
    pushed = hard_core(x, com, 1.0, sweeps=1, solve="push")
    assert np.array_equal(once[0], pushed[0]) and once[2] == pushed[2] > 0
    hard_core(x, com, 1.0)
