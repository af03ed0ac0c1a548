"""Chain shapes from joint rotations and back: the rebuild after bending (thesis L763, L947,
L1223; spec 1.8 and A15) and the curved rigid fibre of chapter 4 (L1249; spec 1.15 and A31).

A fibre is a chain of NE beads (thesis Table 3.1). Its shape is stored as bead positions
``x`` of shape ``(NE, 3)``, bead 1 of the thesis (the "base", L639) at index 0. Connector ``k``
(``k = 0 .. NE-2``) joins beads ``k`` and ``k+1``: ``Q_k = x[k+1] - x[k]`` (eq. 3.3), of length
``b`` (in bead radii; ``2a`` for touching beads, ``l/NE = 2.1125`` is the other reading, spec
A11 errata, so ``b`` is always an argument). The interior beads ``1 .. NE-2`` carry the joints
(L618, L1249); joint ``j`` (bead ``j+1``) links connectors ``j`` and ``j+1``.

Joint rotations
---------------
``rho`` has shape ``(NE-2, 3)``: ``rho[j]`` is the rotation vector (axis times angle, in
radians, in the frame of ``x``) that takes the direction of connector ``j`` to that of connector
``j+1``, applied with Rodrigues' formula. Its magnitude is the joint's bend plus twist angle
(theta^b, phi^t of eq. 3.13). The chain of bead centres carries no twist: a rotation about the
connectors themselves moves no bead, so :func:`joint_rotations` can only return the minimal
(twist-free) rotation, and any twist lives in the ``rho`` bookkeeping alone.

Batches
-------
:func:`chain_from_rotations_batch` and :func:`rebuild_jacobian_batch` do the same for NF chains at
once, with a leading fibre axis on every array (``x`` of shape ``(NF, NE, 3)``, ``rho`` of shape
``(NF, NE-2, 3)``) and a connector length per fibre; the single-fibre functions are the batch of one.

The middle connector
--------------------
The rebuild keeps one connector's direction fixed (spec A15: it is symmetric and does not depend
on which end is the base). It is ``middle_connector(NE) = (NE - 2) // 2``: connector 8 of the
thesis (index 7) for NE = 16, the one whose two beads straddle the centre for every even NE. For
an odd NE it is the connector ending at the middle bead. Joints ``j < middle`` lie on the base
side and are built outwards from it, joints ``j >= middle`` on the far side.
"""

from __future__ import annotations

import math
from numbers import Integral, Real

import numpy as np

from openmm_fibre.errors import ParameterError

__all__ = ["middle_connector", "rotation_matrices", "chain_from_rotations", "chain_from_rotations_batch",
           "joint_rotations", "rebuild_jacobian", "rebuild_jacobian_batch", "curved_offsets"]


# ---------------------------------------------------------------------------- validation
def _positive(name, value):
    if isinstance(value, bool) or not isinstance(value, Real) or not math.isfinite(value) or value <= 0:
        raise ParameterError(f"{name}={value!r} is invalid; {name} must be a finite number > 0")
    return float(value)


def _n_beads(name, value):
    if isinstance(value, bool) or not isinstance(value, Integral) or value < 2:
        raise ParameterError(f"{name}={value!r} is invalid; {name} must be an integer >= 2")
    return int(value)


def _array(name, value, shape):
    """``value`` as a finite float array of ``shape`` (``None`` entries match any length)."""
    try:
        arr = np.asarray(value, dtype=float)
    except (TypeError, ValueError):
        raise ParameterError(f"{name} is invalid; it must be a numeric array of shape {shape}") from None
    ok = arr.ndim == len(shape) and all(s is None or s == n for s, n in zip(shape, arr.shape))
    if not ok:
        raise ParameterError(f"{name} has shape {arr.shape}; it must have shape {shape}")
    if not np.all(np.isfinite(arr)):
        raise ParameterError(f"{name} contains non-finite values")
    return arr


def _unit(name, value):
    v = _array(name, value, (3,))
    n = np.linalg.norm(v)
    if n == 0.0:
        raise ParameterError(f"{name}={v.tolist()!r} is invalid; {name} must be a non-zero vector")
    return v / n


def _chain(name, x):
    x = _array(name, x, (None, 3))
    if x.shape[0] < 2:
        raise ParameterError(f"{name} has {x.shape[0]} beads; a chain needs at least 2")
    return x


def _per_fibre(name, value, nf, *, positive=True):
    """A number or an (NF,) array, as an (NF,) float array, every entry finite and > 0 (``positive``)
    or >= 0."""
    try:
        arr = np.asarray(value, dtype=float)
    except (TypeError, ValueError):
        raise ParameterError(f"{name} is invalid; it must be a number or an array of shape ({nf},)") from None
    if isinstance(value, bool) or arr.ndim > 1 or (arr.ndim == 1 and arr.shape[0] != nf):
        raise ParameterError(f"{name} has shape {arr.shape}; it must be a number or have shape ({nf},)")
    bad = ~np.isfinite(arr) | ((arr <= 0) if positive else (arr < 0))
    if np.any(bad):
        rule = "> 0" if positive else ">= 0"
        raise ParameterError(f"{name}={np.asarray(value).tolist()!r} is invalid; {name} must be finite numbers {rule}")
    return np.broadcast_to(arr, (nf,)).copy()


def _units(name, value, nf):
    """(NF, 3) array of non-zero vectors, normalised."""
    v = _array(name, value, (nf, 3))
    n = np.linalg.norm(v, axis=-1, keepdims=True)
    if np.any(n == 0.0):
        raise ParameterError(f"{name} is invalid for fibres {np.flatnonzero(n[:, 0] == 0).tolist()}; "
                             f"{name} must be non-zero vectors")
    return v / n


# ---------------------------------------------------------------------------- rotations
def _skew(v):
    """Cross-product matrices ``[v]_x`` of vectors ``v`` of shape ``(..., 3)``."""
    k = np.zeros(v.shape[:-1] + (3, 3))
    k[..., 0, 1], k[..., 0, 2] = -v[..., 2], v[..., 1]
    k[..., 1, 0], k[..., 1, 2] = v[..., 2], -v[..., 0]
    k[..., 2, 0], k[..., 2, 1] = -v[..., 1], v[..., 0]
    return k


def rotation_matrices(rho):
    """Rotation matrices of rotation vectors, by Rodrigues' formula.

    ``R = I + (sin t / t) [rho]_x + ((1 - cos t) / t^2) [rho]_x^2`` with ``t = |rho|``; both
    coefficients are evaluated through ``sinc`` so that they stay exact as ``t -> 0``
    (``R(0) = I`` exactly).

    Parameters
    ----------
    rho : array_like, shape (..., 3)
        Rotation vectors (axis times angle, radians).

    Returns
    -------
    numpy.ndarray, shape (..., 3, 3)
    """
    rho = np.asarray(rho, dtype=float)
    t = np.linalg.norm(rho, axis=-1)
    s = np.sinc(t / np.pi)
    c = 0.5 * np.sinc(t / (2.0 * np.pi)) ** 2
    k = _skew(rho)
    return np.eye(3) + s[..., None, None] * k + c[..., None, None] * (k @ k)


def _left_jacobians(rho):
    """Left Jacobians of SO(3): ``exp(rho + e) = exp(J_l(rho) e) exp(rho)`` to first order in e.

    ``J_l = I + ((1 - cos t)/t^2) [rho]_x + ((t - sin t)/t^3) [rho]_x^2``, with a series for the
    last coefficient at small ``t`` (its closed form loses all digits there).
    """
    t = np.linalg.norm(rho, axis=-1)
    a = 0.5 * np.sinc(t / (2.0 * np.pi)) ** 2
    small = t < 1e-3
    ts = np.where(small, 1.0, t)
    c = np.where(small, 1.0 / 6.0 - t ** 2 / 120.0 + t ** 4 / 5040.0, (ts - np.sin(ts)) / ts ** 3)
    k = _skew(rho)
    return np.eye(3) + a[..., None, None] * k + c[..., None, None] * (k @ k)


# ---------------------------------------------------------------------------- rebuild
def middle_connector(ne):
    """Index of the connector the rebuild keeps fixed, ``(NE - 2) // 2`` (7 for NE = 16).

    For even NE its beads straddle the chain's centre (connector NE/2 of the thesis, spec 1.8);
    for odd NE it is the connector that ends at the middle bead.
    """
    ne = _n_beads("ne", ne)
    return (ne - 2) // 2


def _directions(d_mid, rho, anchor, rot=None):
    """Unit connector directions ``(NF, NE-1, 3)`` from the anchored connector's directions
    ``d_mid`` ``(NF, 3)`` and the joints ``rho`` ``(NF, NE-2, 3)`` (``rot``: their matrices)."""
    nf, n_conn = rho.shape[0], rho.shape[1] + 1
    rot = rotation_matrices(rho) if rot is None else rot
    d = np.empty((nf, n_conn, 3))
    d[:, anchor] = d_mid
    for k in range(anchor, n_conn - 1):           # far side: d_{k+1} = Rot(rho_k) d_k
        d[:, k + 1] = (rot[:, k] @ d[:, k, :, None])[..., 0]
    for k in range(anchor - 1, -1, -1):            # base side: d_k = Rot(-rho_k) d_{k+1}
        d[:, k] = (rot[:, k].swapaxes(-1, -2) @ d[:, k + 1, :, None])[..., 0]
    # Renormalise: the products of rotations drift from unit length by a few ulp per joint.
    return d / np.linalg.norm(d, axis=-1, keepdims=True)


def _frame(d_mid, normal):
    """Body frames ``(NF, 3, 3)`` (columns e1, e2, e3) with e1 along ``d_mid`` ``(NF, 3)`` (unit)
    and e2 along ``normal``'s ``(NF, 3)`` part perpendicular to it."""
    n = normal - np.einsum("fi,fi->f", normal, d_mid)[:, None] * d_mid
    norm = np.linalg.norm(n, axis=-1)
    bad = norm <= 1e-12 * np.maximum(1.0, np.linalg.norm(normal, axis=-1))
    if np.any(bad):
        f = int(np.flatnonzero(bad)[0])
        where = f" (fibre {f})" if len(d_mid) > 1 else ""
        raise ParameterError(f"normal={normal[f].tolist()!r} is invalid; it must not be parallel "
                             f"to direction_mid={d_mid[f].tolist()!r}{where}")
    e2 = n / norm[:, None]
    return np.stack([d_mid, e2, np.cross(d_mid, e2)], axis=-1)


def _chain_from_rotations(d_mid, rho, b, com, normal=None, base_anchored=False):
    """The rebuild of NF chains, arguments checked: unit ``d_mid`` (NF, 3), ``rho`` (NF, NE-2, 3),
    ``b`` (NF,), ``com`` (NF, 3), ``normal`` (NF, 3) or None."""
    nf, ne = rho.shape[0], rho.shape[1] + 2
    if normal is not None:
        rho = rho @ _frame(d_mid, normal).swapaxes(-1, -2)     # body components -> frame of com
    anchor = 0 if base_anchored else middle_connector(ne)
    d = _directions(d_mid, rho, anchor)
    y = np.zeros((nf, ne, 3))
    y[:, 1:] = np.cumsum(b[:, None, None] * d, axis=1)
    return y - y.mean(axis=1, keepdims=True) + com[:, None, :]


def chain_from_rotations(direction_mid, rho, b, com, normal=None, *, base_anchored=False):
    """Bead positions of the chain that the joint rotations ``rho`` describe (spec 1.8, "Rebuild").

    Going out from the anchored connector, the connector directions follow
    ``d_{k+1} = Rot(rho_k) d_k`` towards the far end and ``d_k = Rot(-rho_k) d_{k+1}`` towards the
    base (thesis L763: "the adjacent connectors are then rotated to these calculated angles").
    The beads are the cumulative sums of ``b d`` (eq. 3.3, ``Q = b d``), shifted so that their
    mean, the centre of mass of eq. 3.2, is ``com``. Every connector has length ``b`` to rounding,
    so the chain is inextensible by construction.

    Parameters
    ----------
    direction_mid : array_like, shape (3,)
        Direction of the anchored connector (normalised here): the middle connector
        :func:`middle_connector`, or connector 0 when ``base_anchored``.
    rho : array_like, shape (NE-2, 3)
        Joint rotation vectors (radians), in the frame of ``com`` unless ``normal`` is given.
    b : float
        Connector length, in bead radii (> 0).
    com : array_like, shape (3,)
        Centre of mass (bead centroid) of the result.
    normal : array_like, shape (3,), optional
        When given, ``rho`` holds body-frame components in the frame e1 = ``direction_mid``,
        e2 = the part of ``normal`` perpendicular to e1, e3 = e1 x e2 (so :func:`curved_offsets`'
        rotations, whose chord is along x and whose curvature lies in x-y, can be placed at any
        orientation). When ``None``, ``rho`` is in the frame of ``com``.
    base_anchored : bool, optional
        Build from connector 0 (the base) forwards instead of from the middle outwards (spec A15,
        option). The centroid is still put at ``com``; a rebuild that keeps bead 0 in place is this
        result translated by the caller.

    Returns
    -------
    numpy.ndarray, shape (NE, 3)

    Raises
    ------
    ParameterError
        For a zero ``direction_mid``, a ``normal`` parallel to it, ``b <= 0`` or arrays of the wrong
        shape or with non-finite entries.
    """
    d_mid = _unit("direction_mid", direction_mid)
    rho = _array("rho", rho, (None, 3))
    b = _positive("b", b)
    com = _array("com", com, (3,))
    normal = None if normal is None else _array("normal", normal, (3,))[None]
    return _chain_from_rotations(d_mid[None], rho[None], np.array([b]), com[None], normal, base_anchored)[0]


def chain_from_rotations_batch(direction_mid, rho, b, com, normal=None, *, base_anchored=False):
    """:func:`chain_from_rotations` of NF chains at once (a leading fibre axis on every array).

    Parameters
    ----------
    direction_mid : array_like, shape (NF, 3)
    rho : array_like, shape (NF, NE-2, 3)
    b : float or array_like, shape (NF,)
        Connector length of every fibre, or one for all (> 0).
    com : array_like, shape (NF, 3)
    normal : array_like, shape (NF, 3), optional
    base_anchored : bool, optional

    Returns
    -------
    numpy.ndarray, shape (NF, NE, 3)
        Row ``n`` is ``chain_from_rotations(direction_mid[n], rho[n], b[n], com[n], normal[n])``.
    """
    rho = _array("rho", rho, (None, None, 3))
    nf = rho.shape[0]
    d_mid = _units("direction_mid", direction_mid, nf)
    b = _per_fibre("b", b, nf)
    com = _array("com", com, (nf, 3))
    normal = None if normal is None else _array("normal", normal, (nf, 3))
    return _chain_from_rotations(d_mid, rho, b, com, normal, base_anchored)


def joint_rotations(x):
    """Minimal joint rotation vectors of a chain: the inverse of :func:`chain_from_rotations`.

    ``rho_j = (d_j x d_{j+1}) / |d_j x d_{j+1}| * angle(d_j, d_{j+1})``, the rotation about the
    normal of the two connectors that takes connector ``j`` to ``j+1``; it has no component along
    the joint's axis. Bead centres carry no twist (module docstring), so for a chain built with
    twisted rotations this returns the twist-free rotations that give the same beads.

    Parameters
    ----------
    x : array_like, shape (NE, 3)
        Bead positions.

    Returns
    -------
    numpy.ndarray, shape (NE-2, 3)

    Raises
    ------
    ParameterError
        For coincident neighbouring beads or a joint folded back on itself (angle pi, whose axis
        is undefined).
    """
    x = _chain("x", x)
    q = np.diff(x, axis=0)
    length = np.linalg.norm(q, axis=1)
    if np.any(length == 0.0):
        raise ParameterError(f"x has coincident neighbouring beads (connectors {np.flatnonzero(length == 0).tolist()})")
    d = q / length[:, None]
    c = np.cross(d[:-1], d[1:])
    s = np.linalg.norm(c, axis=1)
    cos = np.einsum("ij,ij->i", d[:-1], d[1:])
    angle = np.arctan2(s, cos)
    folded = (s <= 1e-12) & (cos < 0)
    if np.any(folded):
        raise ParameterError(f"x folds back on itself at joints {np.flatnonzero(folded).tolist()} (angle pi)")
    # angle / sin(angle) -> 1 as the joint straightens.
    scale = np.where(s > 0, angle / np.where(s > 0, s, 1.0), 1.0)
    return c * scale[:, None]


def rebuild_jacobian(direction_mid, rho, b):
    """Jacobian of the middle-anchored rebuild with respect to the joint rotations.

    ``J[3 mu + i, 3 j + k] = d x_{mu,i} / d rho_{j,k}`` for :func:`chain_from_rotations` at fixed
    middle connector direction and fixed centroid (spec section 6, item 2: the rigid-body modes
    are removed by construction). Exact (analytic): with the left Jacobian J_l of SO(3), a change
    ``delta`` of a far-side ``rho_j`` turns connector ``j+1`` by ``J_l(rho_j) delta`` and the
    connectors beyond follow through their own rotations; on the base side ``d_j = Rot(-rho_j)
    d_{j+1}`` turns by ``-J_l(-rho_j) delta``. The centroid shift is then subtracted.

    Parameters
    ----------
    direction_mid : array_like, shape (3,)
        Direction of the middle connector.
    rho : array_like, shape (NE-2, 3)
        Joint rotation vectors, in the frame of the result.
    b : float
        Connector length (> 0).

    Returns
    -------
    numpy.ndarray, shape (3 NE, 3 (NE-2))
    """
    d_mid = _unit("direction_mid", direction_mid)
    rho = _array("rho", rho, (None, 3))
    b = _positive("b", b)
    return _rebuild_jacobian(d_mid[None], rho[None], np.array([b]))[0]


def rebuild_jacobian_batch(direction_mid, rho, b):
    """:func:`rebuild_jacobian` of NF chains at once.

    Parameters
    ----------
    direction_mid : array_like, shape (NF, 3)
    rho : array_like, shape (NF, NE-2, 3)
    b : float or array_like, shape (NF,)

    Returns
    -------
    numpy.ndarray, shape (NF, 3 NE, 3 (NE-2))
    """
    rho = _array("rho", rho, (None, None, 3))
    nf = rho.shape[0]
    return _rebuild_jacobian(_units("direction_mid", direction_mid, nf), rho, _per_fibre("b", b, nf))


def _rebuild_jacobian(d_mid, rho, b):
    """The Jacobians of NF rebuilds, arguments checked (unit ``d_mid`` (NF, 3), ``b`` (NF,)).

    ``dd[:, k, j] = d(d_k)/d(rho_j)``: on the far side (``j >= m``) connector ``j+1`` turns by
    ``-[d_{j+1}]_x J_l(rho_j)`` and every later connector ``k`` carries the turn of connector
    ``k-1`` through ``Rot(rho_{k-1})``; on the base side connector ``j`` turns by
    ``[d_j]_x J_l(-rho_j)`` and every earlier connector ``k`` carries ``Rot(rho_k)^T`` of that of
    ``k+1``. The loops run over connectors, each joint and fibre at once."""
    nf, n_joint = rho.shape[:2]
    ne = n_joint + 2
    m = middle_connector(ne)
    rot = rotation_matrices(rho)
    d = _directions(d_mid, rho, m, rot)
    jl = _left_jacobians(rho)
    jl_neg = _left_jacobians(-rho)
    dd = np.zeros((nf, ne - 1, n_joint, 3, 3))
    for k in range(m + 1, ne - 1):                    # far side: joints m .. k-1 move connector k
        dd[:, k, m:k - 1] = rot[:, k - 1, None] @ dd[:, k - 1, m:k - 1]
        dd[:, k, k - 1] = -_skew(d[:, k]) @ jl[:, k - 1]
    for k in range(m - 1, -1, -1):                    # base side: joints k .. m-1 move connector k
        dd[:, k, k + 1:m] = rot[:, k, None].swapaxes(-1, -2) @ dd[:, k + 1, k + 1:m]
        dd[:, k, k] = _skew(d[:, k]) @ jl_neg[:, k]
    dy = np.zeros((nf, ne, n_joint, 3, 3))
    dy[:, 1:] = np.cumsum(b[:, None, None, None, None] * dd, axis=1)
    dy -= dy.mean(axis=1, keepdims=True)
    return dy.transpose(0, 1, 3, 2, 4).reshape(nf, 3 * ne, 3 * n_joint)


# ---------------------------------------------------------------------------- curved fibre
def curved_offsets(ne, b, theta_fibre_deg):
    """Body-frame bead offsets of the curved rigid fibre of chapter 4 (section 4.3.3, L1249).

    Every interior joint bends by the same ``alpha = theta_fibre / (NE - 2)`` (thesis:
    ``theta_fibre = sum over joints 2..NE-1 of theta_joint``), all in one plane and with no
    torsion (spec A31). ``theta_fibre`` is then exactly the angle between the first and the last
    connector. The arc is built from the middle connector (:func:`chain_from_rotations`) with
    ``rho_j = alpha z``, then turned about z so that the chord (first bead to last) lies along +x;
    the curvature lies in the x-y plane with its centre on the +y side (the middle beads sit
    below the chord, at -y), and the centroid is at the origin. The centre-to-centre chord is
    ``b sin((NE-1) alpha/2) / sin(alpha/2)`` (spec 1.15). ``theta_fibre = 0`` gives exactly the
    straight chain, offsets ``(k - (NE-1)/2) b`` along x (eq. 3.3).

    Parameters
    ----------
    ne : int
        Number of beads (>= 2; >= 3 when ``theta_fibre_deg != 0``, which needs a joint).
    b : float
        Connector length (> 0), in bead radii.
    theta_fibre_deg : float
        Total bend, first to last connector, in degrees: 0 <= theta_fibre_deg <= 180 (the thesis
        uses 2-40, L1249, L1306).

    Returns
    -------
    numpy.ndarray, shape (NE, 3)
        Offsets from the centroid; the equilibrium joint rotations are
        ``joint_rotations(offsets)`` (all ``(0, 0, alpha)``).
    """
    ne = _n_beads("ne", ne)
    b = _positive("b", b)
    if (isinstance(theta_fibre_deg, bool) or not isinstance(theta_fibre_deg, Real)
            or not math.isfinite(theta_fibre_deg) or not 0.0 <= theta_fibre_deg <= 180.0):
        raise ParameterError(f"theta_fibre_deg={theta_fibre_deg!r} is invalid; it must be in [0, 180] degrees")
    if ne == 2 and theta_fibre_deg != 0:
        raise ParameterError(f"theta_fibre_deg={theta_fibre_deg!r} needs a joint; ne=2 has none")
    alpha = math.radians(theta_fibre_deg) / (ne - 2) if ne > 2 else 0.0
    rho = np.zeros((ne - 2, 3))
    rho[:, 2] = alpha
    x = chain_from_rotations([1.0, 0.0, 0.0], rho, b, np.zeros(3))
    chord = x[-1] - x[0]
    phi = math.atan2(chord[1], chord[0])
    if phi != 0.0:                       # zero for even NE (the middle connector is parallel to the chord)
        c, s = math.cos(phi), math.sin(phi)
        x = x @ np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
    return x
