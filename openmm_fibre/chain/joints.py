"""Joint moments, stiffness and bending of a chain of spheres (thesis eqs. 3.12-3.22 and 4.2; spec
1.7, 1.8 and section 6, item 2).

Conventions are those of :mod:`openmm_fibre.chain.shape`: beads ``x`` of shape ``(NE, 3)``,
forces on the beads ``F`` of the same shape, joint ``j`` at bead ``j+1`` linking connectors ``j``
and ``j+1``, joint rotations ``rho`` of shape ``(NE-2, 3)`` taking connector ``j``'s direction to
connector ``j+1``'s.

Sign of the deflection
----------------------
``M_R(j)``, the moment about joint ``j`` of the loads on the far side, is the moment that turns the
far part of the chain relative to the base part, so the far part turns about ``M_R_flex`` by
``|M_R_flex| / k`` (spec 1.8) and ``rho = rho_eq + M_R_flex / k = rho_eq - Y / k`` with
``Y = M_L_flex = -M_R_flex``. Checked from first principles in the tests: a straight chain along
+x with the self-equilibrated three-point load of AC9 (+F/2 y on the end beads, -F/2 y on the two
middle beads) has ``M_L = -(F b / 2)(nu - 1) z`` at the 1-based joint nu <= 8, hence ``rho``
along +z: every connector turns counter-clockwise from the one before, so the chain bends into a
U whose ends move towards +y relative to its middle, along the applied end loads, and the loads
do positive work on the deflection.

Batches
-------
:func:`torque_free_loads_batch`, :func:`quasi_static_rotations_batch` and
:func:`implicit_joint_step_batch` take NF chains at once: a leading fibre axis on ``x``, ``F``,
``rho`` and ``rho_eq`` (``(NF, NE, 3)``, ``(NF, NE-2, 3)``) and a number or an ``(NF,)`` array for
``k_b``, ``k_t`` and ``drag``. Row ``n`` of the result is the single-fibre function of row ``n``: the
single-fibre functions are the batch of one.
"""

from __future__ import annotations

import math
from numbers import Integral, Real

import numpy as np

from openmm_fibre.chain.shape import _array, _chain, _chain_from_rotations, _per_fibre, _positive, \
    _rebuild_jacobian, middle_connector
from openmm_fibre.errors import ParameterError

__all__ = ["FLEXURE_RULES", "joint_diameter", "joint_stiffness", "joint_moments", "flexure_moments",
           "torque_free_loads", "torque_free_loads_batch", "joint_axes", "quasi_static_rotations",
           "quasi_static_rotations_batch", "implicit_joint_step", "implicit_joint_step_batch"]

#: The flexure rules of :func:`flexure_moments`.
FLEXURE_RULES = ("thesis", "torque_free")


def _modulus(name, value):
    if isinstance(value, bool) or not isinstance(value, Real) or not math.isfinite(value) or value < 0:
        raise ParameterError(f"{name}={value!r} is invalid; {name} must be a finite number >= 0")
    return float(value)


def _loads(x, F):
    x = _chain("x", x)
    F = _array("F", F, x.shape)
    return x, F


def _batch_loads(x, F):
    """(NF, NE, 3) beads and forces, checked."""
    x = _array("x", x, (None, None, 3))
    if x.shape[1] < 2:
        raise ParameterError(f"x has {x.shape[1]} beads; a chain needs at least 2")
    F = _array("F", F, x.shape)
    return x, F


def _rule(rule):
    if rule not in FLEXURE_RULES:
        raise ParameterError(f"rule={rule!r} is invalid; rule must be one of {FLEXURE_RULES}")
    return rule


# ---------------------------------------------------------------------------- stiffness
def joint_diameter(n_beads, radius=1.0, length=None):
    """Diameter of the joints' equivalent rod (thesis L618, spec 1.7 and A10).

    The rod has the chain's volume ``NE (4/3) pi a^3`` over ``length``:
    ``d_j^2 = (4/pi) NE (4/3) pi a^3 / length``. With the default length ``2 a NE`` (the chain's
    extent, A10) ``d_j = sqrt(8/3) a = 1.632993 a`` for every NE; with the cell side
    ``l = 33.8`` at NE = 16 it is 1.58892 a.

    Parameters
    ----------
    n_beads : int
        NE, beads per fibre (>= 1).
    radius : float, optional
        Bead radius a (> 0); 1 in the package's units.
    length : float, optional
        Length of the equivalent rod (> 0); default ``2 a NE``.

    Returns
    -------
    float
    """
    if isinstance(n_beads, bool) or not isinstance(n_beads, Integral) or n_beads < 1:
        raise ParameterError(f"n_beads={n_beads!r} is invalid; n_beads must be an integer >= 1")
    a = _positive("radius", radius)
    length = 2.0 * a * n_beads if length is None else _positive("length", length)
    return math.sqrt(16.0 * int(n_beads) * a ** 3 / (3.0 * length))


def joint_stiffness(E, G, radius=1.0, joint_diameter=None):
    """Bending and torsional joint stiffness, eq. 4.2 (spec 1.7, A9).

    ``k_b = E I / (2a)`` and ``k_t = G J / (2a)`` with ``I = pi d^4 / 64`` and the polar
    ``J = 2 I`` (eq. 3.13 writes J in both; 4.2's I for bending is the reading, A9). With the
    default ``d = sqrt(8/3) a``: ``k_b = (pi/18) E a^3 = 0.1745329 E a^3`` and
    ``k_t = (pi/9) G a^3 = 0.3490659 G a^3``.

    Parameters
    ----------
    E, G : float
        Non-dimensional Young's and shear moduli E_sim, G_sim (>= 0; 0 is the limp thread).
    radius : float, optional
        Bead radius a (> 0).
    joint_diameter : float, optional
        Joint diameter d (> 0); default ``sqrt(8/3) a`` (:func:`joint_diameter`).

    Returns
    -------
    (float, float)
        ``(k_b, k_t)``, moment per radian.
    """
    E = _modulus("E", E)
    G = _modulus("G", G)
    a = _positive("radius", radius)
    d = math.sqrt(8.0 / 3.0) * a if joint_diameter is None else _positive("joint_diameter", joint_diameter)
    inertia = math.pi * d ** 4 / 64.0
    return E * inertia / (2.0 * a), G * 2.0 * inertia / (2.0 * a)


# ---------------------------------------------------------------------------- moments
def joint_moments(x, F):
    """Left and right moments about every interior joint, eq. 3.12 split as in spec A6.

    ``M_L(j) = sum_{mu < j+1} (x_mu - x_{j+1}) x F_mu`` over the beads on the base side and
    ``M_R(j) = sum_{mu > j+1} (x_mu - x_{j+1}) x F_mu`` over the far side; the lever arms are
    measured from the joint bead, which contributes nothing.

    Parameters
    ----------
    x : array_like, shape (NE, 3)
        Bead positions.
    F : array_like, shape (NE, 3)
        Forces on the beads.

    Returns
    -------
    (numpy.ndarray, numpy.ndarray)
        ``(M_L, M_R)``, each of shape (NE-2, 3).
    """
    return _joint_moments(*_loads(x, F))


def _joint_moments(x, F):
    """:func:`joint_moments` of checked arrays, over any leading axes of ``x`` and ``F``."""
    ne = x.shape[-2]
    joint = np.arange(1, ne - 1)
    arm = x[..., None, :, :] - x[..., joint, None, :]        # (..., joint, bead, 3), arms measured at the joint
    moment = np.cross(arm, F[..., None, :, :])
    bead = np.arange(ne)[None, :, None]
    left = np.where(bead < joint[:, None, None], moment, 0.0).sum(axis=-2)
    right = np.where(bead > joint[:, None, None], moment, 0.0).sum(axis=-2)
    return left, right


def flexure_moments(M_L, M_R, rule="thesis"):
    """The flexure moment ``Y`` (= M_L_flex = -M_R_flex) at every joint, eq. 3.21.

    ``rule="thesis"`` is the lesser-opposing rule of spec A7: when ``M_L . M_R < 0`` the lesser
    of the two is the flexure moment (``Y = M_L`` if ``|M_L| <= |M_R|``, else ``Y = -M_R``);
    aligned moments cause no flexure (``Y = 0``, L843). ``rule="torque_free"`` is for loads from
    which the rigid-body part has been removed (:func:`torque_free_loads`): then
    ``M_L = -M_R`` exactly (rules 1 and 3 of L809-813 hold without a decision) and ``Y = M_L``.

    Parameters
    ----------
    M_L, M_R : array_like, shape (NE-2, 3)
        From :func:`joint_moments`.
    rule : {"thesis", "torque_free"}

    Returns
    -------
    numpy.ndarray, shape (NE-2, 3)
    """
    M_L = _array("M_L", M_L, (None, 3))
    M_R = _array("M_R", M_R, M_L.shape)
    return _flexure_moments(M_L, M_R, _rule(rule))


def _flexure_moments(M_L, M_R, rule):
    """:func:`flexure_moments` of checked arrays, over any leading axes."""
    if rule == "torque_free":
        return M_L.copy()
    opposing = np.einsum("...i,...i->...", M_L, M_R) < 0
    left_lesser = np.linalg.norm(M_L, axis=-1) <= np.linalg.norm(M_R, axis=-1)
    y = np.where(left_lesser[..., None], M_L, -M_R)
    return np.where(opposing[..., None], y, 0.0)


def torque_free_loads(x, F, drag=1.0):
    """Bead loads less their rigid-body drag distribution (spec 1.8, "Consistent alternative").

    ``F'_mu = F_mu - (1/NE) sum F - drag (Omega x R_mu)`` with ``Omega = (drag I_g)^+ T``,
    ``T = sum R x F`` and ``I_g = sum (|R|^2 delta - R R)``, R from the centroid (eq. 3.2): the
    loads that a rigid chain with bead drag ``drag`` would translate and rotate away are removed,
    leaving a self-equilibrated set (``sum F' = 0``, ``sum R x F' = 0``). The pseudo-inverse drops
    eigenvalues of ``I_g`` below 1e-12 of its largest: the spin of a straight chain about its axis,
    about which bead-centre loads have no moment. The eigenvalues come from the singular values of
    R, which keep the small ones' relative accuracy. For a uniform drag the result does not depend on
    ``drag``, which cancels.

    Parameters
    ----------
    x : array_like, shape (NE, 3)
        Bead positions.
    F : array_like, shape (NE, 3)
        Forces on the beads.
    drag : float, optional
        Stokes drag coefficient of one bead, ``6 pi eta_s a`` in the thesis (> 0).

    Returns
    -------
    numpy.ndarray, shape (NE, 3)
    """
    x, F = _loads(x, F)
    return _torque_free_loads(x[None], F[None], np.array([_positive("drag", drag)]))[0]


def torque_free_loads_batch(x, F, drag=1.0):
    """:func:`torque_free_loads` of NF chains: ``x``, ``F`` of shape (NF, NE, 3), ``drag`` a number or
    (NF,); returns (NF, NE, 3)."""
    x, F = _batch_loads(x, F)
    return _torque_free_loads(x, F, _per_fibre("drag", drag, len(x)))


def _torque_free_loads(x, F, drag):
    """:func:`torque_free_loads` of checked (NF, NE, 3) arrays and (NF,) drag."""
    R = x - x.mean(axis=1, keepdims=True)
    torque = np.cross(R, F).sum(axis=1)
    # I_g = V diag(lam) V^T with R = U diag(s) V^T and lam_k the sum of the other two s_i^2. Built
    # from the singular values, the spin eigenvalue of a nearly straight chain (the two small s_i^2)
    # keeps its relative accuracy; I_g's own eigendecomposition loses it to the cancellation in
    # |R|^2 - R R (measured: 1e-4 relative at a bend of 5e-5 a, where lam_min / lam_max ~ 1e-12 sits
    # on the cut-off and the two engines then differed by 1e-6 in the joint angles).
    _, s, vt = np.linalg.svd(R, full_matrices=False)
    s2 = s * s
    lam = drag[:, None] * np.stack([s2[:, 1] + s2[:, 2], s2[:, 0] + s2[:, 2], s2[:, 0] + s2[:, 1]], axis=1)
    keep = lam > 1e-12 * lam.max(axis=1, keepdims=True)
    along = np.einsum("fki,fi->fk", vt, torque) / np.where(keep, lam, 1.0)
    omega = np.einsum("fk,fki->fi", np.where(keep, along, 0.0), vt)
    return F - F.mean(axis=1, keepdims=True) - drag[:, None, None] * np.cross(omega[:, None, :], R)


def joint_axes(x):
    """Local axis of every joint: the unit bisector of its two connectors (spec 1.8).

    Raises
    ------
    ParameterError
        For a joint folded back on itself (no bisector).
    """
    return _joint_axes(_chain("x", x))


def _joint_axes(x):
    """:func:`joint_axes` of a checked ``x``, (NE, 3) or (NF, NE, 3)."""
    q = np.diff(x, axis=-2)
    d = q / np.linalg.norm(q, axis=-1, keepdims=True)
    t = d[..., :-1, :] + d[..., 1:, :]
    norm = np.linalg.norm(t, axis=-1, keepdims=True)
    folded = norm[..., 0] < 1e-12
    if np.any(folded):
        where = np.flatnonzero(folded).tolist() if x.ndim == 2 else \
            [f"fibre {f} joint {j}" for f, j in np.argwhere(folded).tolist()]
        raise ParameterError(f"x folds back on itself at joints {where}")
    return t / norm


def _joint_stiffness_blocks(axes, k_b, k_t):
    """Per-joint 3x3 stiffness ``k_b (I - t t) + k_t t t`` (bending and torsion about the axis t), for
    axes (NF, NE-2, 3) and (NF,) stiffnesses."""
    tt = axes[..., :, None] * axes[..., None, :]
    return k_b[:, None, None, None] * (np.eye(3) - tt) + k_t[:, None, None, None] * tt


def quasi_static_rotations(x, F, k_b, k_t, rule="thesis", rho_eq=None):
    """Joint rotations set to the static response to the loads (thesis L763, eqs. 3.12, 3.21, 3.13).

    ``rho = rho_eq - Y_b / k_b - Y_t / k_t`` with ``Y`` from :func:`flexure_moments`,
    ``Y_t = (Y . t) t`` its part about the joint axis ``t`` (:func:`joint_axes`) and
    ``Y_b = Y - Y_t``. The angle is absolute, not an increment. The far part of the chain turns
    about ``M_R_flex = -Y`` (module docstring, "Sign of the deflection"). With ``rule="torque_free"``
    the loads first go through :func:`torque_free_loads`; for a self-equilibrated load the two
    rules agree.

    Parameters
    ----------
    x : array_like, shape (NE, 3)
        Current bead positions (lever arms and joint axes).
    F : array_like, shape (NE, 3)
        Forces on the beads.
    k_b, k_t : float
        Bending and torsional stiffness (> 0), :func:`joint_stiffness`.
    rule : {"thesis", "torque_free"}
    rho_eq : array_like, shape (NE-2, 3), optional
        Equilibrium rotations (0 for a straight fibre; ``joint_rotations(curved_offsets(...))``
        in the fibre's frame for a curved one).

    Returns
    -------
    numpy.ndarray, shape (NE-2, 3)
    """
    x, F = _loads(x, F)
    k_b = _positive("k_b", k_b)
    k_t = _positive("k_t", k_t)
    rule = _rule(rule)
    rho_eq = np.zeros((x.shape[0] - 2, 3)) if rho_eq is None else _array("rho_eq", rho_eq, (x.shape[0] - 2, 3))
    return _quasi_static_rotations(x[None], F[None], np.array([k_b]), np.array([k_t]), rule, rho_eq[None])[0]


def quasi_static_rotations_batch(x, F, k_b, k_t, rule="thesis", rho_eq=None):
    """:func:`quasi_static_rotations` of NF chains at once.

    Parameters
    ----------
    x, F : array_like, shape (NF, NE, 3)
    k_b, k_t : float or array_like, shape (NF,)
        Stiffness of every fibre, or one for all (> 0).
    rule : {"thesis", "torque_free"}
    rho_eq : array_like, shape (NF, NE-2, 3), optional

    Returns
    -------
    numpy.ndarray, shape (NF, NE-2, 3)
    """
    x, F = _batch_loads(x, F)
    nf, ne = x.shape[:2]
    k_b = _per_fibre("k_b", k_b, nf)
    k_t = _per_fibre("k_t", k_t, nf)
    rule = _rule(rule)
    rho_eq = np.zeros((nf, ne - 2, 3)) if rho_eq is None else _array("rho_eq", rho_eq, (nf, ne - 2, 3))
    return _quasi_static_rotations(x, F, k_b, k_t, rule, rho_eq)


def _quasi_static_rotations(x, F, k_b, k_t, rule, rho_eq):
    """:func:`quasi_static_rotations` of checked (NF, ...) arrays and (NF,) stiffnesses."""
    if rule == "torque_free":
        F = _torque_free_loads(x, F, np.ones(len(x)))
    y = _flexure_moments(*_joint_moments(x, F), rule)
    t = _joint_axes(x)
    y_t = np.einsum("...i,...i->...", y, t)[..., None] * t
    return rho_eq - (y - y_t) / k_b[:, None, None] - y_t / k_t[:, None, None]


def implicit_joint_step(x, rho, F, k_b, k_t, drag, dt, rho_eq=None):
    """One implicit-Euler step of the joint rotations with the beads' drag (spec section 6, item 2).

    Co-rotational elasticity: the bead positions are ``x(rho)`` of :func:`chain_from_rotations`
    at the current middle-connector direction and centroid, so the rigid-body modes are removed
    by construction. With ``J = dx/drho`` (:func:`rebuild_jacobian`), ``K_s`` block-diagonal with
    ``k_b (I - t t) + k_t t t`` per joint and the torque-free loads ``F'`` (:func:`torque_free_loads`),

        (J^T drag J / dt + K_s) drho = J^T F' - K_s (rho - rho_eq)

    and the result is ``rho + drho``. For a straight chain ``J^T F'`` is exactly the moment ``M_R``
    of ``F'`` about each joint, so when every relaxation time (``~ drag b^2 / k_b`` for one joint)
    is far below ``dt`` one step lands on :func:`quasi_static_rotations` with the torque-free rule.
    For a bent chain the two agree only to first order in the bend: ``rho`` are frame vectors, so
    changing ``rho_j`` with the outer ``rho_k`` held does not turn the outer part rigidly (its
    joints keep their frame axes). For a random torque-free load, ``J^T F'`` differs from ``M_R``
    by up to 0.4 % on the 4-degree arc of :func:`~openmm_fibre.chain.shape.curved_offsets` and
    18 % on the 40-degree arc, and the converged deflection of this step from
    ``quasi_static_rotations``' by 0.5 % and 6 % (measured). The step is unconditionally stable
    and stays defined at ``k_b = k_t = 0`` (pure drag-following deformation, the thread of
    spec A28): the matrix is solved by least squares, and directions with neither drag nor
    stiffness (the twist of a straight chain about its own axis when ``k_t = 0``) do not move.

    Parameters
    ----------
    x : array_like, shape (NE, 3)
        Bead positions; must be the chain that ``rho`` describes (``chain_from_rotations`` of
        its own middle connector, mean connector length and centroid, to 1e-8 of its size).
    rho : array_like, shape (NE-2, 3)
        Current joint rotations (with any twist), in the frame of ``x``.
    F : array_like, shape (NE, 3)
        Forces on the beads.
    k_b, k_t : float
        Bending and torsional joint stiffness (>= 0).
    drag : float
        Stokes drag coefficient of one bead (> 0), ``6 pi`` in the package's units.
    dt : float
        Time step (> 0), in strain units.
    rho_eq : array_like, shape (NE-2, 3), optional
        Equilibrium rotations; default 0.

    Returns
    -------
    numpy.ndarray, shape (NE-2, 3)
        The rotations after the step; rebuild the beads with :func:`chain_from_rotations`.
    """
    x, F = _loads(x, F)
    ne = x.shape[0]
    if ne < 3:
        raise ParameterError(f"x has {ne} beads; a chain with joints needs at least 3")
    rho = _array("rho", rho, (ne - 2, 3))
    rho_eq = np.zeros_like(rho) if rho_eq is None else _array("rho_eq", rho_eq, (ne - 2, 3))
    k_b = _modulus("k_b", k_b)
    k_t = _modulus("k_t", k_t)
    drag = _positive("drag", drag)
    dt = _positive("dt", dt)
    return _implicit_joint_step(x[None], rho[None], F[None], np.array([k_b]), np.array([k_t]), np.array([drag]),
                                np.array([dt]), rho_eq[None])[0]


def implicit_joint_step_batch(x, rho, F, k_b, k_t, drag, dt, rho_eq=None):
    """:func:`implicit_joint_step` of NF chains at once: one (3 (NE-2))^2 system per fibre.

    Parameters
    ----------
    x, F : array_like, shape (NF, NE, 3)
    rho : array_like, shape (NF, NE-2, 3)
    k_b, k_t : float or array_like, shape (NF,)
        Joint stiffness of every fibre, or one for all (>= 0).
    drag, dt : float or array_like, shape (NF,)
        (> 0).
    rho_eq : array_like, shape (NF, NE-2, 3), optional

    Returns
    -------
    numpy.ndarray, shape (NF, NE-2, 3)
        Row ``n`` is ``implicit_joint_step(x[n], rho[n], F[n], k_b[n], k_t[n], drag[n], dt[n], rho_eq[n])``.
    """
    x, F = _batch_loads(x, F)
    nf, ne = x.shape[:2]
    if ne < 3:
        raise ParameterError(f"x has {ne} beads; a chain with joints needs at least 3")
    rho = _array("rho", rho, (nf, ne - 2, 3))
    rho_eq = np.zeros_like(rho) if rho_eq is None else _array("rho_eq", rho_eq, (nf, ne - 2, 3))
    return _implicit_joint_step(x, rho, F, _per_fibre("k_b", k_b, nf, positive=False),
                                _per_fibre("k_t", k_t, nf, positive=False), _per_fibre("drag", drag, nf),
                                _per_fibre("dt", dt, nf), rho_eq)


def _min_norm_solve(lhs, rhs, safe):
    """``lstsq(lhs[n], rhs[n], rcond=1e-12)`` for every n: the minimum-norm least-squares solution that
    drops singular values below 1e-12 of the largest. Where ``safe[n]`` guarantees that none is that
    small (a positive definite matrix, well conditioned), that is the unique solution, solved for
    all such n at once by LU; the rest go through lstsq one by one. A lone system (the
    single-fibre functions) always goes through lstsq, so the two routes agree to rounding (the
    condition number times machine epsilon) and a lone fibre's step is what it always was."""
    out = np.empty_like(rhs)
    if len(lhs) > 1 and np.any(safe):
        out[safe] = np.linalg.solve(lhs[safe], rhs[safe][..., None])[..., 0]
    for n in np.flatnonzero(~safe) if len(lhs) > 1 else range(len(lhs)):
        out[n] = np.linalg.lstsq(lhs[n], rhs[n], rcond=1e-12)[0]
    return out


def _implicit_joint_step(x, rho, F, k_b, k_t, drag, dt, rho_eq):
    """:func:`implicit_joint_step` of checked (NF, ...) arrays and (NF,) parameters."""
    nf, ne = x.shape[:2]
    nj = ne - 2
    m = middle_connector(ne)
    b = np.linalg.norm(np.diff(x, axis=1), axis=-1).mean(axis=-1)
    d_mid = x[:, m + 1] - x[:, m]
    length = np.linalg.norm(d_mid, axis=-1, keepdims=True)
    if np.any(length == 0.0):
        raise ParameterError("x has coincident middle beads; its middle connector has no direction")
    d_mid = d_mid / length
    rebuilt = _chain_from_rotations(d_mid, rho, b, x.mean(axis=1))
    size = np.maximum(b * (ne - 1), 1.0)
    gap = np.abs(rebuilt - x).max(axis=(1, 2))
    if np.any(gap > 1e-8 * size):
        f = int(np.argmax(gap / (1e-8 * size)))
        where = f" (fibre {f})" if nf > 1 else ""
        raise ParameterError("rho does not describe x: chain_from_rotations(x's middle connector, rho, b, "
                             f"x's centroid) differs from x by {gap[f]:.3g}{where}")
    jac = _rebuild_jacobian(d_mid, rho, b)                             # (NF, 3 NE, 3 NJ)
    blocks = _joint_stiffness_blocks(_joint_axes(x), k_b, k_t)           # (NF, NJ, 3, 3)
    jac_t = jac.swapaxes(1, 2)
    load = (jac_t @ _torque_free_loads(x, F, drag).reshape(nf, 3 * ne, 1))[..., 0]
    drag_matrix = (drag / dt)[:, None, None] * (jac_t @ jac)
    lhs = drag_matrix.reshape(nf, nj, 3, nj, 3).copy()
    joint = np.arange(nj)
    lhs[:, joint, :, joint, :] += blocks.swapaxes(0, 1)                  # the block-diagonal K_s
    lhs = lhs.reshape(nf, 3 * nj, 3 * nj)
    rhs = load - np.einsum("fjab,fjb->fja", blocks, rho - rho_eq).reshape(nf, 3 * nj)
    # lambda_min >= min(k_b, k_t) (drag J^T J is semi-definite) and lambda_max <= max(k_b, k_t) +
    # (drag/dt) |J|_F^2: below a condition number of 1e3 lstsq's 1e-12 cut-off has nothing to drop and
    # LU and lstsq agree to ~1e-13 (E >= 1e5 at NE = 16, dt = 0.01); softer fibres take lstsq.
    bound = np.maximum(k_b, k_t) + (drag / dt) * np.einsum("fij,fij->f", jac, jac)
    safe = 1e3 * np.minimum(k_b, k_t) > bound
    step = _min_norm_solve(lhs, rhs, safe)
    return rho + step.reshape(rho.shape)
