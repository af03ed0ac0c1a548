"""Steady 2D incompressible flow fields by the finite-element method (thesis chapters 6-7).

The thesis pre-solved its flow fields with a commercial PDE package (*Fastflo*) and imported
the nodal velocities into the particle simulation. This module does the same job in the open:
a Taylor-Hood (P2 velocity / P1 pressure) discretisation of the steady Stokes equations,

    -lap(v) + grad(p) = 0,    div(v) = 0,

optionally with the convection term ``Re (v . grad) v`` of the Navier-Stokes equations (thesis
Eq. 6.2 multiplied by Re, the pressure scaled viscously) handled by Picard (Oseen) iteration.
Forms are assembled with scikit-fem and the saddle-point system is solved with a sparse direct
solver (SciPy's SuperLU). The viscous term is written as ``grad(v) : grad(w)`` (not the
symmetric gradient), so the natural boundary condition on boundaries without a Dirichlet
condition is the "do-nothing" outlet ``dv/dn - p n = 0``, which fully developed Poiseuille flow
satisfies exactly.

:func:`solve_stokes` works on any conforming triangle mesh, structured or not, straight-sided
or with curved (isoparametric, 6-node) elements; :func:`triangle_mesh` turns FlowField-style
arrays (points, 3- or 6-node cells) into the scikit-fem mesh it takes. The shipped geometries
are plain functions returning a :class:`~openmm_fibre.flows.field.FlowField` (collected in
:data:`GEOMETRIES`; every keyword becomes a command-line option):

``couette``
    the annulus of thesis section 6.4.1 (inner cylinder rotating anticlockwise);
``channel``
    a straight Poiseuille channel, periodic in x;
``diverging``
    the chapter 7 channel: a straight inlet, walls diverging at 30 degrees to a 10:1 width
    ratio, then a straight outlet;
``y4``
    the closed-form profile ``v_x = y**4`` on the unit square (thesis Eq. 6.3, Fig. 6.10).

Why structured mapped meshes, not gmsh
--------------------------------------
The meshes of these geometries are generated here by mapping a structured grid onto the domain
(log-polar for the annulus, wall-following columns for the channels) rather than by calling an
unstructured mesher such as gmsh. The mapping places boundary nodes, and the mid-edge nodes of
the 6-node elements, exactly on the walls (on the circles of the Couette cell, which gives the
quadratic elements their full order of accuracy there), grades the elements exactly as wanted
(towards the inner cylinder; columns that widen with the channel; rows concentrated at the walls)
and needs no compiled mesher that a fresh CI machine would have to install. Nothing in the
solver depends on that structure: it accepts any triangle mesh (the tests solve on a Delaunay
triangulation of jittered points), and :func:`openmm_fibre.flows.fieldio.read_field` imports fields
solved elsewhere, on meshes from any generator.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Callable, Mapping

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla

from openmm_fibre.flows.field import FieldError, FlowField

__all__ = [
    "StokesSolution",
    "triangle_mesh",
    "solve_stokes",
    "annulus_mesh",
    "rectangle_mesh",
    "diverging_mesh",
    "couette_field",
    "channel_field",
    "diverging_field",
    "y4_channel_field",
    "GEOMETRIES",
]

# Edges of a triangle in the 6-node (VTK triangle6) order of mid-edge nodes; also scikit-fem's.
_EDGES = ((0, 1), (1, 2), (2, 0))


# ----------------------------------------------------------------------------- mesh building

def _grid_triangles(n_s: int, n_t: int, flip: np.ndarray) -> np.ndarray:
    """Corner triangles of an (n_s x n_t)-cell structured grid, node id = i * (n_t + 1) + j.

    ``flip[i, j]`` picks the diagonal of cell (i, j): False -> (i, j)-(i+1, j+1), True ->
    (i+1, j)-(i, j+1). Triangles are counter-clockwise in the (s, t) parameter plane.
    """
    i, j = np.meshgrid(np.arange(n_s), np.arange(n_t), indexing="ij")
    i, j, f = i.ravel(), j.ravel(), np.asarray(flip, bool).ravel()
    a = i * (n_t + 1) + j
    b = (i + 1) * (n_t + 1) + j
    c = b + 1
    d = a + 1
    t1 = np.where(f[:, None], np.stack([a, b, d], 1), np.stack([a, b, c], 1))
    t2 = np.where(f[:, None], np.stack([b, c, d], 1), np.stack([a, c, d], 1))
    return np.concatenate([t1, t2])


def _add_midnodes(param: np.ndarray, tri: np.ndarray):
    """6-node cells from corner triangles; mid-edge nodes at the parameter-space midpoints.

    Returns (param points (N + E, 2), cells (M, 6)), mid-edge node k of a cell on its edge
    ``_EDGES[k]``. Mapping the parameter points afterwards gives isoparametric geometry.
    """
    pairs = np.concatenate([tri[:, e] for e in _EDGES])  # (3M, 2)
    key = np.sort(pairs, axis=1)
    edges, inverse = np.unique(key, axis=0, return_inverse=True)
    mids = 0.5 * (param[edges[:, 0]] + param[edges[:, 1]])
    m = len(tri)
    mid_ids = len(param) + inverse.reshape(3, m).T
    return np.concatenate([param, mids]), np.concatenate([tri, mid_ids], axis=1)


def _merge_coincident(points: np.ndarray, cells: np.ndarray, tol: float):
    """Merge nodes closer than tol (a periodic seam), renumbering cells; drops unused nodes."""
    from scipy.spatial import cKDTree

    n = len(points)
    rep = np.arange(n)
    for a, b in sorted(cKDTree(points).query_pairs(tol)):
        ra, rb = rep[a], rep[b]
        rep[rep == max(ra, rb)] = min(ra, rb)
    used, new = np.unique(rep[cells], return_inverse=True)
    return points[used], new.reshape(cells.shape)


def annulus_mesh(r_inner: float, r_outer: float, n_radial: int, n_theta: int):
    """6-node log-polar triangle mesh of the annulus r_inner <= r <= r_outer.

    Radii are spaced geometrically, ``r_k = r_inner (r_outer / r_inner)**(k / n_radial)``, so the
    elements are smallest at the inner wall and keep one aspect ratio (radial / arc size
    ``ln(r_outer / r_inner) n_theta / (2 pi n_radial)``) everywhere. Every mid-edge node is the
    image of its edge's midpoint in (log r, theta), so the boundary ones lie on the circles.

    Returns
    -------
    points : (N, 2) float
    cells : (M, 6) int
        Triangle6 cells (corners, then mid-edge nodes of edges 0-1, 1-2, 2-0).
    """
    _check_int("n_radial", n_radial, 1)
    _check_int("n_theta", n_theta, 3)
    s = np.linspace(0.0, 1.0, n_radial + 1)
    t = np.linspace(0.0, 2 * np.pi, n_theta + 1)
    S, T = np.meshgrid(s, t, indexing="ij")
    param = np.stack([S.ravel(), T.ravel()], axis=1)
    # Alternate the diagonals so the mesh has no preferred sense of rotation.
    ii, jj = np.meshgrid(np.arange(n_radial), np.arange(n_theta), indexing="ij")
    tri = _grid_triangles(n_radial, n_theta, (ii + jj) % 2 == 1)
    param, cells = _add_midnodes(param, tri)
    r = r_inner * (r_outer / r_inner) ** param[:, 0]
    pts = np.stack([r * np.cos(param[:, 1]), r * np.sin(param[:, 1])], axis=1)
    h_min = r_inner * min(2 * np.pi / n_theta, np.log(r_outer / r_inner) / n_radial)
    return _merge_coincident(pts, cells, 1e-6 * h_min)


def rectangle_mesh(x0: float, x1: float, y0: float, y1: float, n_x: int, n_y: int):
    """Straight-sided 6-node triangle mesh of a rectangle, symmetric about its mid-height.

    Returns (points (N, 2), cells (M, 6)).
    """
    _check_int("n_x", n_x, 1)
    _check_int("n_y", n_y, 1)
    x = np.linspace(x0, x1, n_x + 1)
    y = np.linspace(y0, y1, n_y + 1)
    return _channel_grid(x, y, lambda xx, yy: yy)


def _channel_grid(x: np.ndarray, eta: np.ndarray, ymap: Callable):
    """Wall-following grid: columns at x, rows at parameter eta, y = ymap(x, eta)."""
    X, E = np.meshgrid(x, eta, indexing="ij")
    pts = np.stack([X.ravel(), ymap(X, E).ravel()], axis=1)
    # Diagonals mirrored about the middle row: the mesh (hence the field) is symmetric in y.
    mid = 0.5 * (eta[0] + eta[-1])
    row_centre = 0.5 * (eta[:-1] + eta[1:])
    flip = np.broadcast_to(row_centre > mid, (len(x) - 1, len(eta) - 1))
    tri = _grid_triangles(len(x) - 1, len(eta) - 1, flip)
    return _add_midnodes(pts, tri)  # straight-sided: mid-edge nodes on the chords


def _graded_rows(n_y: int, wall_grading: float) -> np.ndarray:
    """Row parameters eta in [-1, 1], concentrated at both walls.

    ``eta(s) = (1 - g) s + g sin(pi s / 2)``: the wall rows are (1 - g) / (1 - g + g pi / 2) times
    the centre rows.
    """
    s = np.linspace(-1.0, 1.0, n_y + 1)
    return (1 - wall_grading) * s + wall_grading * np.sin(0.5 * np.pi * s)


def _columns(x0: float, x1: float, spacing: Callable) -> np.ndarray:
    """Column positions from x0 to x1 (both included) following a target spacing h(x).

    Columns sit at equal steps of ``s(x) = integral dx / h(x)``, rounded up to a whole number of
    cells, so each column gap is close to h.
    """
    xf = np.linspace(x0, x1, 4001)
    inv = 1.0 / spacing(xf)
    s = np.concatenate([[0.0], np.cumsum(0.5 * (inv[1:] + inv[:-1]) * np.diff(xf))])
    n = max(1, math.ceil(s[-1] - 1e-9))
    cols = np.interp(np.linspace(0.0, s[-1], n + 1), s, xf)
    cols[0], cols[-1] = x0, x1
    return cols


def diverging_mesh(half_width: float, angle: float, width_ratio: float, outlet_length: float,
                   n_y: int, aspect: float, wall_grading: float):
    """Structured 6-node mesh of the diverging channel (see :func:`diverging_field`).

    Rows follow the walls (``y = eta h(x)``, ``eta`` from :func:`_graded_rows`). Columns are spaced
    ``aspect`` times the mean row spacing of the local channel width (uniform in the straight
    sections, geometric in the wedge, where the width grows linearly with x), and they close in
    on the re-entrant wall corner at the start of the divergence, where the velocity gradient is
    singular: there the column gap shrinks to the wall-row spacing, growing away from it by
    ``_CORNER_GROWTH`` per column. Both wall kinks are columns, so every wall edge is straight.

    Returns (points (N, 2), cells (M, 6), geometry dict).
    """
    geo = _diverging_geometry(half_width, angle, width_ratio, outlet_length)
    _check_int("n_y", n_y, 2)
    tan = math.tan(math.radians(angle))
    w_out = width_ratio * half_width
    eta = _graded_rows(n_y, wall_grading)
    x1, x2 = geo["x_diverge"], geo["x_diverge_end"]

    def half(x):
        return np.clip(x * tan, half_width, w_out)

    h_corner = half_width * (eta[1] - eta[0])

    def spacing(x):
        h = aspect * 2.0 * half(x) / n_y
        return np.minimum(h, h_corner + (_CORNER_GROWTH - 1.0) * np.abs(x - x1))

    parts = [_columns(0.0, x1, spacing), _columns(x1, x2, spacing)[1:]]
    if outlet_length > 0:
        parts.append(_columns(x2, geo["x_outlet"], spacing)[1:])
    x = np.concatenate(parts)

    def ymap(xx, ee):
        return ee * half(xx)

    pts, cells = _channel_grid(x, eta, ymap)
    return pts, cells, geo


# Growth of the column gap away from the re-entrant corner of the diverging channel.
_CORNER_GROWTH = 1.2


def _diverging_geometry(half_width, angle, width_ratio, outlet_length) -> dict:
    _check_positive("half_width", half_width)
    if not 0.0 < angle < 90.0:
        raise FieldError(f"angle must be in (0, 90) degrees, got {angle}")
    if not width_ratio > 1.0:
        raise FieldError(f"width_ratio must be > 1, got {width_ratio}")
    if not outlet_length >= 0.0:
        raise FieldError(f"outlet_length must be >= 0, got {outlet_length}")
    tan = math.tan(math.radians(angle))
    x1 = half_width / tan
    x2 = width_ratio * half_width / tan
    return {"half_width": float(half_width), "angle_deg": float(angle), "width_ratio": float(width_ratio),
            "x_diverge": x1, "x_diverge_end": x2, "x_outlet": x2 + float(outlet_length),
            "outlet_half_width": float(width_ratio * half_width)}


def triangle_mesh(points, cells, *, boundaries: Mapping[str, Callable] | None = None):
    """A scikit-fem mesh from FlowField-style arrays.

    Parameters
    ----------
    points : (N, 2) float
        Node coordinates.
    cells : (M, 3) or (M, 6) int
        Triangles; 6-node cells in VTK ``triangle6`` order. Where a mid-edge node is off its
        chord the mesh is isoparametric (``MeshTri2``), otherwise straight-sided (``MeshTri1``).
    boundaries : dict of name -> callable, optional
        Named boundary facets, ``f(x) -> bool`` on facet chord midpoints ``x`` (2, n_facets)
        (scikit-fem's ``Mesh.with_boundaries``).
    """
    import skfem

    p = np.asarray(points, float)
    c = np.asarray(cells, np.int64)
    if p.ndim != 2 or p.shape[1] != 2:
        raise FieldError(f"points must be (N, 2), got shape {p.shape}")
    if c.ndim != 2 or c.shape[1] not in (3, 6):
        raise FieldError(f"cells must be (M, 3) or (M, 6), got shape {c.shape}")
    curved = False
    if c.shape[1] == 6:
        chord = 0.5 * (p[c[:, [0, 1, 2]]] + p[c[:, [1, 2, 0]]])
        size = np.linalg.norm(p[c[:, 1]] - p[c[:, 0]], axis=1)[:, None]
        curved = bool(np.any(np.linalg.norm(p[c[:, 3:]] - chord, axis=2) > 1e-12 * size))
    if curved:
        mesh = skfem.MeshTri2(p.T.copy(), c.T.copy())
    else:
        corners = c[:, :3]
        used, new = np.unique(corners, return_inverse=True)
        mesh = skfem.MeshTri1(p[used].T.copy(), new.reshape(corners.shape).T.copy())
    if boundaries:
        mesh = mesh.with_boundaries(dict(boundaries))
    return mesh


# ----------------------------------------------------------------------------- solver

@dataclass(frozen=True, eq=False)
class StokesSolution:
    """A solved flow on the P2 nodes of a mesh.

    Attributes
    ----------
    points : (N, 2) float
        P2 nodes (corners first, then one node per edge, on curved edges where the mesh has them).
    cells : (M, 6) int
        Triangle6 cells (VTK order) into ``points``.
    velocity : (N, 2) float
        Velocity at every node.
    pressure : (N,) float
        Viscous-scaled pressure (P1, interpolated linearly to mid-edge nodes). Where no boundary
        is natural it is fixed to zero mean.
    iterations : int
        Picard iterations used (0 for Stokes flow).
    """

    points: np.ndarray
    cells: np.ndarray
    velocity: np.ndarray
    pressure: np.ndarray
    iterations: int

    def to_field(self, **kwargs) -> FlowField:
        """The velocity as a :class:`FlowField` (keywords: name, reference_rate, ...)."""
        return FlowField(points=self.points, cells=self.cells, velocity=self.velocity, **kwargs)


def _dirichlet_values(value, x: np.ndarray, name: str) -> np.ndarray:
    """Boundary velocity (2, n) at dof locations x (2, n) from a constant pair or a callable."""
    raw = value(x) if callable(value) else np.reshape(np.asarray(value, dtype=float), (2, 1))
    try:
        out = np.broadcast_to(np.asarray(raw, dtype=float), (2, x.shape[1]))
    except ValueError:
        raise FieldError(f"Dirichlet velocity on boundary {name!r} must be (vx, vy) or give a (2, n) "
                         f"array, got shape {np.shape(raw)}") from None
    if not np.all(np.isfinite(out)):
        raise FieldError(f"Dirichlet velocity on boundary {name!r} is not finite")
    return out


def solve_stokes(mesh, dirichlet: Mapping[str, object], *, reynolds: float = 0.0,
                 pin_pressure: bool | None = None, tol: float = 1e-10,
                 max_iterations: int = 50) -> StokesSolution:
    """Steady incompressible (Navier-)Stokes flow, Taylor-Hood P2/P1.

    Solves ``-lap(v) + Re (v . grad) v + grad(p) = 0``, ``div(v) = 0`` with the velocity given on
    the named Dirichlet boundaries and the do-nothing condition ``dv/dn - p n = 0`` on every other
    boundary facet.

    Parameters
    ----------
    mesh : skfem.MeshTri1 or skfem.MeshTri2
        Any conforming triangle mesh with named boundaries (see :func:`triangle_mesh`).
    dirichlet : dict of boundary name -> (vx, vy) or callable
        Velocity on each boundary; a callable gets node coordinates ``x`` (2, n) and returns the
        velocity (2, n). Boundaries are applied in order (a later one wins at shared corners).
    reynolds : float
        Re for unit velocity and length scales, i.e. the coefficient of the convection term
        (density / viscosity in mesh units). 0 gives Stokes flow.
    pin_pressure : bool, optional
        Fix the pressure constant (one node set to zero, then the mean removed). Default: only
        when every boundary facet carries a Dirichlet condition (the pressure is otherwise fixed
        by the do-nothing boundary).
    tol : float
        Picard iterations stop when the largest velocity change is below ``tol`` times the
        largest velocity.
    max_iterations : int
        Most Picard iterations before giving up (FieldError).
    """
    import skfem
    from skfem.helpers import dot, grad

    if not (np.isfinite(reynolds) and reynolds >= 0):
        raise FieldError(f"reynolds must be >= 0, got {reynolds}")
    bnames = set(mesh.boundaries or {})
    missing = [k for k in dirichlet if k not in bnames]
    if missing:
        raise FieldError(f"Dirichlet boundaries {missing} are not named on the mesh (it has {sorted(bnames)})")
    ub = skfem.Basis(mesh, skfem.ElementTriP2(), intorder=4)
    pb = ub.with_element(skfem.ElementTriP1())
    n, m = ub.N, pb.N

    @skfem.BilinearForm
    def laplace(u, v, w):
        return dot(grad(u), grad(v))

    @skfem.BilinearForm
    def ddx(u, q, w):
        return grad(u)[0] * q

    @skfem.BilinearForm
    def ddy(u, q, w):
        return grad(u)[1] * q

    @skfem.BilinearForm
    def convection(u, v, w):
        return (w["wx"] * grad(u)[0] + w["wy"] * grad(u)[1]) * v

    A = skfem.asm(laplace, ub)
    Bx = skfem.asm(ddx, ub, pb)
    By = skfem.asm(ddy, ub, pb)

    # Dirichlet data on the P2 nodes.
    x = np.zeros(2 * n + m)
    fixed = np.zeros(2 * n + m, dtype=bool)
    for name, value in dirichlet.items():
        dofs = ub.get_dofs(name).all()
        vals = _dirichlet_values(value, ub.doflocs[:, dofs], name)
        x[dofs], x[n + dofs] = vals[0], vals[1]
        fixed[dofs] = fixed[n + dofs] = True
    dir_facets = np.concatenate([mesh.boundaries[k] for k in dirichlet]) if dirichlet else np.zeros(0, int)
    all_dirichlet = np.all(np.isin(mesh.boundary_facets(), dir_facets))
    pin = all_dirichlet if pin_pressure is None else bool(pin_pressure)
    if pin:
        fixed[2 * n] = True  # pressure at the first corner node; the mean is removed below
    free = ~fixed

    def saddle(C):
        K = sp.bmat([[A + C, None, -Bx.T], [None, A + C, -By.T], [-Bx, -By, None]], format="csr")
        return K[free][:, free].tocsc(), (-K @ x)[free]

    K0, rhs = saddle(sp.csr_matrix((n, n)))
    lu = spla.splu(K0)  # the Stokes operator, also the preconditioner of the Oseen solves
    sol = x.copy()
    sol[free] = lu.solve(rhs)
    iterations = 0
    if reynolds > 0:
        for iterations in range(1, max_iterations + 1):
            wx = ub.interpolate(sol[:n])
            wy = ub.interpolate(sol[n:2 * n])
            K, rhs = saddle(reynolds * skfem.asm(convection, ub, wx=wx, wy=wy))
            y, info = spla.gmres(K, rhs, x0=sol[free], M=spla.LinearOperator(K.shape, lu.solve),
                                 rtol=1e-13, atol=0.0, restart=50, maxiter=20)
            if info != 0:  # convection too strong for the Stokes preconditioner: factor the Oseen system
                y = spla.spsolve(K, rhs)
            new = x.copy()
            new[free] = y
            change = np.abs(new[:2 * n] - sol[:2 * n]).max()
            sol = new
            if change <= tol * max(np.abs(sol[:2 * n]).max(), 1e-300):
                break
        else:
            raise FieldError(f"Picard iteration did not converge in {max_iterations} iterations at "
                             f"reynolds={reynolds} (last change {change:.3g}); lower reynolds or refine")
    if not np.all(np.isfinite(sol)):
        raise FieldError("the linear solve gave non-finite values (singular system: check the boundaries)")
    p_corner = sol[2 * n:]
    if pin:
        area = skfem.asm(skfem.LinearForm(lambda v, w: v), pb)
        p_corner = p_corner - area @ p_corner / area.sum()
    cells = ub.element_dofs.T.astype(np.int64)
    pressure = np.zeros(n)
    pressure[:m] = p_corner  # P1 dofs are the corner nodes, numbered first
    edge_nodes = cells[:, 3:]
    for k, (a, b) in enumerate(_EDGES):
        pressure[edge_nodes[:, k]] = 0.5 * (p_corner[cells[:, a]] + p_corner[cells[:, b]])
    velocity = np.stack([sol[:n], sol[n:2 * n]], axis=1)
    return StokesSolution(points=ub.doflocs.T.copy(), cells=cells, velocity=velocity,
                          pressure=pressure, iterations=iterations)


# ----------------------------------------------------------------------------- checks

def _check_positive(name, value):
    if not (isinstance(value, (int, float)) and math.isfinite(value) and value > 0):
        raise FieldError(f"{name} must be a positive number, got {value!r}")


def _check_int(name, value, minimum):
    if not (isinstance(value, (int, np.integer)) and not isinstance(value, bool) and value >= minimum):
        raise FieldError(f"{name} must be an integer >= {minimum}, got {value!r}")


def _poiseuille(half_width: float) -> Callable:
    def inlet(x):
        return np.stack([1.0 - (x[1] / half_width) ** 2, np.zeros_like(x[1])])
    return inlet


# ----------------------------------------------------------------------------- geometries

def couette_field(*, r_inner: float = 1.0, r_outer: float = 3.717, omega: float = 1.0,
                  n_radial: int = 24, n_theta: int = 96, reynolds: float = 0.0) -> FlowField:
    """Flow between concentric cylinders, the inner one rotating (thesis section 6.4.1).

    The annulus is meshed by :func:`annulus_mesh` (log-polar, smallest elements at the inner wall,
    mid-edge nodes on the circles); no slip on both walls. The exact solution is
    ``v_theta(r) = omega R_i**2 (R_o**2 / r - r) / (R_o**2 - R_i**2)``, at every Reynolds number.

    Parameters
    ----------
    r_inner : float
        Inner (rotating) cylinder radius R_i, the length unit of the thesis (R_i = 1).
    r_outer : float
        Outer (fixed) cylinder radius R_o; the thesis's 3.717 follows earlier works.
    omega : float
        Anticlockwise angular velocity of the inner cylinder (1 / FE time unit).
    n_radial : int
        Elements across the gap (log-spaced radii).
    n_theta : int
        Elements around the circumference.
    reynolds : float
        Re = omega R_i**2 / nu (inner-wall speed times inner radius over kinematic viscosity);
        0 solves Stokes flow.

    Returns
    -------
    FlowField
        6-node field; ``reference_rate = omega`` (strain = Omega t, so gamma = 1000 is 159.1
        revolutions as in the thesis).
    """
    _check_positive("r_inner", r_inner)
    _check_positive("omega", omega)
    if not r_outer > r_inner:
        raise FieldError(f"r_outer must exceed r_inner = {r_inner}, got {r_outer}")
    pts, cells = annulus_mesh(r_inner, r_outer, n_radial, n_theta)
    r_mid = 0.5 * (r_inner + r_outer)
    mesh = triangle_mesh(pts, cells, boundaries={
        "inner": lambda x: np.hypot(x[0], x[1]) < r_mid,
        "outer": lambda x: np.hypot(x[0], x[1]) > r_mid,
    })
    sol = solve_stokes(mesh, {"inner": lambda x: np.stack([-omega * x[1], omega * x[0]]),
                              "outer": (0.0, 0.0)},
                       reynolds=reynolds / (omega * r_inner ** 2))
    meta = {"geometry": "couette", "r_inner": float(r_inner), "r_outer": float(r_outer), "omega": float(omega),
            "n_radial": int(n_radial), "n_theta": int(n_theta), "reynolds": float(reynolds),
            "solver": "Taylor-Hood P2/P1, isoparametric log-polar mesh"}
    return sol.to_field(name="couette", reference_rate=float(omega),
                        reference="inner wall speed / inner radius (strain = Omega t)", metadata=meta)


def channel_field(*, length: float = 4.0, half_width: float = 1.0, n_x: int = 16, n_y: int = 8,
                  periodic: bool = True) -> FlowField:
    """Plane Poiseuille flow in a straight channel, solved with Stokes elements.

    Centreline on y = 0, walls at y = +-half_width (no slip), inlet at x = 0 with
    ``v_x = 1 - y**2 / w**2`` (centreline speed 1), do-nothing outlet at x = length. P2 contains
    the exact (quadratic) solution, so the field is Poiseuille to rounding.

    Parameters
    ----------
    length : float
        Channel length in x (the period when ``periodic``).
    half_width : float
        Half-width w of the channel.
    n_x : int
        Elements along the channel.
    n_y : int
        Elements across the channel.
    periodic : bool
        Mark the field periodic in x over (0, length), for particles that re-enter at the inlet.

    Returns
    -------
    FlowField
        ``reference_rate = 1 / half_width`` (centreline speed / half-width; the wall shear rate is
        twice this).
    """
    _check_positive("length", length)
    _check_positive("half_width", half_width)
    pts, cells = rectangle_mesh(0.0, length, -half_width, half_width, n_x, n_y)
    tol = 1e-9 * max(length, half_width)
    mesh = triangle_mesh(pts, cells, boundaries={
        "inlet": lambda x: x[0] < tol,
        "outlet": lambda x: x[0] > length - tol,
        "wall": lambda x: np.abs(np.abs(x[1]) - half_width) < tol,
    })
    sol = solve_stokes(mesh, {"inlet": _poiseuille(half_width), "wall": (0.0, 0.0)})
    meta = {"geometry": "channel", "length": float(length), "half_width": float(half_width),
            "n_x": int(n_x), "n_y": int(n_y), "centreline_speed": 1.0}
    return sol.to_field(name="channel", reference_rate=1.0 / half_width,
                        reference="centreline speed / half-width",
                        periodic_x=(0.0, float(length)) if periodic else None, metadata=meta)


def diverging_field(*, half_width: float = 1.0, angle: float = 30.0, width_ratio: float = 10.0,
                    outlet_length: float = 30.0, n_y: int = 32, aspect: float = 1.25,
                    wall_grading: float = 0.5, reynolds: float = 0.0) -> FlowField:
    """The diverging channel of thesis chapter 7 (section 7.3.2, Eq. 7.1).

    Origin on the centreline at the inlet. A straight inlet section of half-width w runs from
    x = 0 to x = w / tan(angle); the walls then diverge at ``angle`` from the centreline (the
    wedge's apex is the origin, so the thesis's start points (1.732 w, 0.464 w) and (1.732 w, 0)
    lie on rays at 15 and 0 degrees) until the half-width is ``width_ratio`` w, at
    x = width_ratio w / tan(angle); a straight outlet section of ``outlet_length`` follows with a
    do-nothing outlet. Inlet ``v_x = 1 - y**2 / w**2``, no slip on the walls.

    Parameters
    ----------
    half_width : float
        Inlet half-width w (the thesis's length unit, w = 1).
    angle : float
        Wall divergence angle from the centreline, degrees (thesis: 30).
    width_ratio : float
        Outlet / inlet width (thesis: 10).
    outlet_length : float
        Length of the straight outlet section; the default, 3 outlet half-widths for the default
        geometry, lets the wedge flow relax to Poiseuille before the outlet (Stokes disturbances
        decay like exp(-2.1 x / W) in a channel of half-width W).
    n_y : int
        Elements across the channel in every column (even keeps the mesh mirror-symmetric in y).
    aspect : float
        Column spacing over mean row spacing; columns widen with the channel.
    wall_grading : float
        Row concentration at the walls, g in [0, 1): rows at ``eta = (1 - g) s + g sin(pi s / 2)``
        for uniform s in [-1, 1] (the default 0.5 makes wall rows 0.39 of the centre ones).
    reynolds : float
        Re = V w / nu with the inlet centreline speed V = 1 (thesis: 0.001); 0 solves Stokes flow.

    Returns
    -------
    FlowField
        ``reference_rate = 1 / w`` (inlet centreline speed / half-width); the geometry (start and
        end of divergence, outlet) in ``metadata``.
    """
    if not 0.0 <= wall_grading < 1.0:
        raise FieldError(f"wall_grading must be in [0, 1), got {wall_grading}")
    _check_positive("aspect", aspect)
    pts, cells, geo = diverging_mesh(half_width, angle, width_ratio, outlet_length, n_y, aspect, wall_grading)
    tol = 1e-9 * geo["x_outlet"]
    mesh = triangle_mesh(pts, cells, boundaries={
        "inlet": lambda x: x[0] < tol,
        "outlet": lambda x: x[0] > geo["x_outlet"] - tol,
        "wall": lambda x: (x[0] >= tol) & (x[0] <= geo["x_outlet"] - tol),
    })
    sol = solve_stokes(mesh, {"wall": (0.0, 0.0), "inlet": _poiseuille(half_width)},
                       reynolds=reynolds / half_width)
    meta = dict(geo, geometry="diverging", outlet_length=float(outlet_length), n_y=int(n_y),
                aspect=float(aspect), wall_grading=float(wall_grading), reynolds=float(reynolds),
                centreline_speed=1.0)
    return sol.to_field(name="diverging", reference_rate=1.0 / half_width,
                        reference="inlet centreline speed / inlet half-width", metadata=meta)


def y4_channel_field(*, n_x: int = 16, n_y: int = 32) -> FlowField:
    """The closed-form non-linear shear profile ``v_x = y**4, v_y = 0`` (thesis Eq. 6.3, Fig. 6.10).

    Sampled at the nodes of a 6-node mesh of the unit square [0, 1] x [0, 1] (no solve; the
    thesis notes the profile need not be a real flow), periodic in x over (0, 1).

    Parameters
    ----------
    n_x : int
        Elements along x.
    n_y : int
        Elements along y (the quadratic interpolant of y**4 is within 24 h**3 / 72 / sqrt(3)
        ~ 6e-6 of it for the default h = 1/32).

    Returns
    -------
    FlowField
        ``reference_rate = 4`` (the wall shear rate dv_x/dy at y = 1).
    """
    pts, cells = rectangle_mesh(0.0, 1.0, 0.0, 1.0, n_x, n_y)
    vel = np.stack([pts[:, 1] ** 4, np.zeros(len(pts))], axis=1)
    return FlowField(points=pts, cells=cells, velocity=vel, name="y4", reference_rate=4.0,
                     reference="wall shear rate dv_x/dy at y = 1", periodic_x=(0.0, 1.0),
                     metadata={"geometry": "y4", "profile": "v_x = y**4", "n_x": int(n_x), "n_y": int(n_y)})


GEOMETRIES = {
    "couette": couette_field,
    "channel": channel_field,
    "diverging": diverging_field,
    "y4": y4_channel_field,
}
