"""Implicit lubrication and the hard core for the chain method's whole-fibre motion.

The thesis lags lubrication (eq. 3.10) by one iteration: the force comes from the previous
step's bead velocities (3.32). For a fibre of NE beads the lag feeds a pair's resistance
c = 3 pi eta a^2 / gap back with a gain of about c / (NE zeta) per step, above 1 for gaps below
~0.03 a at NE = 16, so near-contacts oscillate and fibres interpenetrate (measured: overlaps of
0.87 a within 10 strain at NF = 20). :func:`implicit_deviation` instead solves the deviational
rigid-body motion of every fibre together with the lubrication it meets in the same step:

    (Z + sum_pairs c g g^T) q = -sum_pairs c s0 g + J^T (zeta V')

with q = (U_n, W_n) the deviational translation and rotation of every fibre, Z the fibres'
bead drag (NE zeta for translation, zeta I_g for rotation, eq. 3.31's tensor, floored along a
straight fibre's axis), g a pair's row of relative normal velocity (s = g.q + s0) and s0 that of
the undisturbed motion (affine translation plus Jeffery rotation). For a straight fibre and
forces at bead centres this is eq. 3.31 exactly (the moment is perpendicular to P), with the
lubrication taken at the end of the step's velocities instead of the start. Below eps_gap the
resistance is held at its eps_gap value (the thesis has none there and only the contact rule).

:func:`hard_core` separates beads of different fibres that still overlap after a step by moving
the fibres whole (A18's safety net), and counts the overlaps: by default every contact at once,
translations and rotations together (the displacements of least drag that leave no pair
overlapping, a contact problem solved by an active set), or the earlier push of each fibre along
its deepest overlap.
"""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla
from scipy.optimize import nnls

from openmm_fibre.chain.hydro import bead_pairs, image_velocity
from openmm_fibre.chain.kinematics import GYRATION_FLOOR, cross, gyration_tensors, rotation_matrices

__all__ = ["implicit_deviation", "hard_core", "contact_displacements"]


def implicit_deviation(x, com, v0, wake_force, drag, *, radius, viscosity, cutoff, eps_gap, coefficient,
                       cell=None, shear=0.0, rate=0.0, translate=True, form="thesis", gradient=None):
    """Deviational velocities (U (NF, 3), W (NF, 3)) and the lubrication force on each bead
    (NF, NE, 3) at bead velocities v0 + U + W x R, solved together (module docstring).

    Parameters
    ----------
    x : (NF, NE, 3) bead positions (fibres whole); com : (NF, 3) their centres
    v0 : (NF, NE, 3) bead velocities of the undisturbed motion
    wake_force : (NF, NE, 3) zeta V', the wake's force on each bead (zero without the wake)
    drag : float, zeta = 6 pi eta a
    translate : bool
        Solve the deviational translation too (A16); False holds it at zero.
    form : {"thesis", "shifted"}
        c / gap up to the cutoff and 0 beyond (eq. 3.10: a jump at the cutoff, which makes every
        step across it first order), or c (1 / gap - 1 / cutoff), continuous there.
    gradient : (3, 3) array, optional
        K of a cell deforming with the flow (its images move at K s); None: Lees-Edwards.
    """
    nf, ne, _ = x.shape
    xf = x.reshape(-1, 3)
    R = x - com[:, None, :]
    Rf = R.reshape(-1, 3)
    fibre = np.arange(nf * ne) // ne
    n = 6 * nf
    b = np.zeros(n)
    # Drag of the deviational motion (block diagonal), and the wake's force and moment on each fibre.
    Ig = gyration_tensors(R)
    floor = GYRATION_FLOOR * np.einsum("fni,fni->f", R, R)
    ev, vec = np.linalg.eigh(Ig)
    Ig = np.einsum("fij,fj,fkj->fik", vec, np.maximum(ev, floor[:, None]), vec)
    blocks = np.zeros((nf, 6, 6))
    blocks[:, :3, :3] = np.eye(3) * (ne * drag if translate else 1e30)
    blocks[:, 3:, 3:] = drag * Ig
    if translate:
        b[np.arange(nf)[:, None] * 6 + np.arange(3)] = wake_force.sum(axis=1)
    b[np.arange(nf)[:, None] * 6 + 3 + np.arange(3)] = cross(R, wake_force).sum(axis=1)
    base = np.arange(nf)[:, None, None] * 6
    rows = [np.broadcast_to(base + np.arange(6)[None, :, None], (nf, 6, 6)).ravel()]
    cols_ = [np.broadcast_to(base + np.arange(6)[None, None, :], (nf, 6, 6)).ravel()]
    data = [blocks.ravel()]
    i, j, d, gap = bead_pairs(xf, ne, radius, cutoff, cell, shear)
    f_lub = np.zeros_like(xf)
    if len(i):
        h = np.linalg.norm(d, axis=1)
        nh = d / h[:, None]
        c = coefficient * viscosity * radius ** 2 * (1.0 / np.maximum(gap, eps_gap)
                                                     - (1.0 / cutoff if form == "shifted" else 0.0))
        vf = v0.reshape(-1, 3)
        rel0 = vf[i] - vf[j]
        if cell is not None:
            rel0 -= image_velocity(xf, i, j, d, rate, gradient)
        s0 = np.einsum("pk,pk->p", nh, rel0)
        # g: s = s0 + g.q over the two fibres' deviational velocities.
        fi, fj = fibre[i], fibre[j]
        cols = np.concatenate([6 * fi[:, None] + np.arange(6), 6 * fj[:, None] + np.arange(6)], axis=1)
        vals = np.concatenate([nh, cross(Rf[i], nh), -nh, -cross(Rf[j], nh)], axis=1)
        rows.append(np.broadcast_to(cols[:, :, None], cols.shape + (12,)).ravel())
        cols_.append(np.broadcast_to(cols[:, None, :], cols.shape + (12,)).ravel())
        data.append((c[:, None, None] * vals[:, :, None] * vals[:, None, :]).ravel())
        np.add.at(b, cols, -(c * s0)[:, None] * vals)
    A = sp.csc_matrix((np.concatenate(data), (np.concatenate(rows), np.concatenate(cols_))), shape=(n, n))
    q = spla.spsolve(A, b)
    if len(i):
        s = s0 + np.einsum("pk,pk->p", vals, q[cols])
        f = -(c * s)[:, None] * nh
        np.add.at(f_lub, i, f)
        np.add.at(f_lub, j, -f)
    q = q.reshape(nf, 2, 3)
    U = q[:, 0] if translate else np.zeros((nf, 3))
    return U, q[:, 1], f_lub.reshape(x.shape)


# Overlaps shallower than this (in bead radii) are round-off: a pair moved apart leaves gap 0 to
# within it, and counting it again would make the count (and the next sweep) a coin toss.
HARD_CORE_TOLERANCE = 1e-10
# The contact solve leaves its constraints at this gap (in bead radii), not at 0: what its
# linearisation leaves (second order in the turns) then falls either side of a gap well clear of
# HARD_CORE_TOLERANCE, and whether a pass is needed again is not decided by round-off.
HARD_CORE_MARGIN = 1e-6
# A contact solve that leaves a linearised constraint short by more than this (in bead radii) had
# none to find (the compiled step's ridge turns an impossible problem into a short one), and the
# pass pushes instead.
HARD_CORE_INFEASIBLE = 0.5 * HARD_CORE_MARGIN
HARD_CORE_SOLVES = ("contacts", "push")


def hard_core(x, com, radius, cell=None, shear=0.0, sweeps=3, solve="contacts", reach=0.2):
    """Separate beads of different fibres that overlap after a step (gap < 0, beyond
    HARD_CORE_TOLERANCE a), moving the fibres whole, over up to ``sweeps`` passes.

    solve = "contacts": every contact at once, translations and rotations together
    (:func:`contact_displacements`), the rigid-body moves of least drag that leave no gap of the
    pass's pairs negative to first order; its constraints are the pairs with gap <= ``reach`` (the
    lubrication cutoff, so that a fibre pushed off one neighbour is not pushed into another within
    the pass, and the deforming cell's strain limit holds for it too). "push": each fibre translated by half its deepest
    overlap along that pair's normal (the earlier rule; it does not separate packings above
    phi ~ 0.1, docs/validation/chain_hard_core.md).

    Returns (x, com, moves, turn): the positions and centres after the passes, the overlapping
    pairs met (summed over passes) and each fibre's rotation about its centre (NF, 3, 3), for the
    caller's frames and joint rotations."""
    if solve not in HARD_CORE_SOLVES:
        raise ValueError(f"hard-core solve must be one of {HARD_CORE_SOLVES}, got {solve!r}")
    nf, ne, _ = x.shape
    x, com = x.copy(), com.copy()
    turn = np.broadcast_to(np.eye(3), (nf, 3, 3)).copy()
    moves = 0
    reach = reach if solve == "contacts" else 0.0
    for _ in range(sweeps):
        xf = x.reshape(-1, 3)
        i, j, d, gap = bead_pairs(xf, ne, radius, reach, cell, shear)
        over = gap < -HARD_CORE_TOLERANCE * radius
        if not np.any(over):
            break
        moves += int(np.count_nonzero(over))
        solved = None if solve == "push" else contact_displacements(x, com, i, j, d, gap, radius)
        if solved is None:   # the push, asked for or where the linearised contacts cannot all be met
            x, com = _push(x, com, i[over], j[over], d[over], gap[over])
            continue
        t, theta = solved
        q = rotation_matrices(theta)
        com = com + t
        x = com[:, None, :] + np.einsum("fij,fnj->fni", q, x - (com - t)[:, None, :])
        turn = q @ turn
    return x, com, moves, turn


def _push(x, com, i, j, d, gap):
    """One pass of the push rule: the deepest overlap of each fibre sets its translation."""
    nf, ne, _ = x.shape
    fi, fj = i // ne, j // ne
    nh = d / np.linalg.norm(d, axis=1)[:, None]
    shift = np.zeros((nf, 3))
    push = -0.5 * gap[:, None] * nh
    for a_, b_, p in zip(fi, fj, push):
        if np.dot(p, p) > np.dot(shift[a_], shift[a_]):
            shift[a_] = p
        if a_ != b_ and np.dot(p, p) > np.dot(shift[b_], shift[b_]):
            shift[b_] = -p
    return x + shift[:, None, :], com + shift


def contact_displacements(x, com, i, j, d, gap, radius):
    """Rigid-body displacements (t (NF, 3), theta (NF, 3)) that separate overlapping fibres.

    The constraints are the pairs (i, j) within reach on fibres with an overlap:
    gap_c + n_c . (dr_i - dr_j) >= margin (HARD_CORE_MARGIN a), with dr = t + theta x R the bead's
    displacement to first order and n_c = d_c / |d_c|, i.e. J q >= b = margin - gap over the
    displacements q = (t, theta) of the fibres they touch. Among those meeting them, the one of
    least q.M.q, M = diag(NE, I_g) per fibre (the drag of moving a fibre so over a step, zeta
    cancelling; I_g floored along a straight fibre's axis as in eq. 3.31). That q is unique
    however redundant the constraints (many bead pairs between two fibres, more than their twelve
    degrees of freedom), though its contact forces are not. Here it is found exactly as a
    least-distance problem, u = M^1/2 q, solved through non-negative least squares (Lawson and
    Hanson, ch. 23; scipy's nnls); the compiled step reaches the same q by their active set on
    the contact forces. The caller applies the rotations exactly and passes again for what the
    linearisation leaves. None where the constraints cannot all be met to first order (fibres
    crossed through each other)."""
    nf, ne, _ = x.shape
    fibre_i, fibre_j = i // ne, j // ne
    over = gap < -HARD_CORE_TOLERANCE * radius
    moving = np.zeros(nf, bool)
    moving[fibre_i[over]] = True
    moving[fibre_j[over]] = True
    keep = moving[fibre_i] | moving[fibre_j]
    i, j, d, gap, fibre_i, fibre_j = i[keep], j[keep], d[keep], gap[keep], fibre_i[keep], fibre_j[keep]
    # the fibres the constraints touch, numbered 0..n-1
    involved = np.unique(np.concatenate([fibre_i, fibre_j]))
    slot = np.full(nf, -1)
    slot[involved] = np.arange(len(involved))
    n, m = len(involved), len(i)
    R = x[involved] - com[involved][:, None, :]
    Rf = (x - com[:, None, :]).reshape(-1, 3)
    nh = d / np.linalg.norm(d, axis=1)[:, None]
    J = np.zeros((m, n, 6))
    rows = np.arange(m)
    np.add.at(J, (rows, slot[fibre_i]), np.concatenate([nh, cross(Rf[i], nh)], axis=1))
    np.add.at(J, (rows, slot[fibre_j]), -np.concatenate([nh, cross(Rf[j], nh)], axis=1))
    ev, vec = np.linalg.eigh(gyration_tensors(R))
    floor = GYRATION_FLOOR * np.einsum("fni,fni->f", R, R)
    # M^-1/2 per fibre, so that G = J M^-1/2 and q = M^-1/2 u
    half = np.zeros((n, 6, 6))
    half[:, :3, :3] = np.eye(3) / np.sqrt(ne)
    half[:, 3:, 3:] = np.einsum("fij,fj,fkj->fik", vec, 1.0 / np.sqrt(np.maximum(ev, floor[:, None])), vec)
    G = np.einsum("cfk,fkl->cfl", J, half).reshape(m, 6 * n)
    b = HARD_CORE_MARGIN * radius - gap
    # least |u| with G u >= b: y >= 0 least |E y - e|, E = [G^T; b^T], e = (0, .., 0, 1); then
    # r = E y - e and u = -r[:-1] / r[-1] (Lawson and Hanson's LDP)
    E = np.vstack([G.T, b[None, :]])
    e = np.zeros(6 * n + 1)
    e[-1] = 1.0
    y = nnls(E, e, maxiter=50 * m + 100)[0]
    r = E @ y - e
    u = (-r[:-1] / r[-1]) if r[-1] < -1e-12 else np.zeros(6 * n)
    # Fibres crossed through each other (a start that overlaps, a step far too long) give pairs
    # with opposed normals that no rigid move meets to first order: None, and the caller pushes.
    if np.max(b - G @ u) > HARD_CORE_INFEASIBLE * radius:
        return None
    out = np.zeros((nf, 6))
    out[involved] = np.einsum("fkl,fl->fk", half, u.reshape(n, 6))
    return out[:, :3], out[:, 3:]
