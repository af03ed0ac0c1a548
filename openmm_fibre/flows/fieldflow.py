"""A 2D finite-element flow field as the imposed flow of a simulation (thesis section 6.3.2).

Every subunit samples the fluid velocity at its own position every step, so the flow may vary
non-linearly across a particle. The field is extruded along z (v_z = 0, no z dependence).

Units. A field lives in its own (FE) units; ``scale`` is the FE length unit in subunit radii
(the thesis uses 269 for its Couette cell, 150 for the y^4 channel, 375 for the diverging
channel), so a particle at FE point X sits at ``scale * X``. Velocities are multiplied by
``velocity_scale`` (default ``scale``: FE velocity gradients, and so strain rates, are unchanged
and the FE time unit is the simulation's). Strain is counted at the field's reference rate
(for Couette the inner wall speed over the inner radius, strain = Omega t), which in particle
units is ``rate = velocity_scale / scale * field.reference_rate``. As for linear flows, the
velocity is ``rate * u_hat(r)``, a step covers ``dt`` strain, and reversing ``rate`` reverses
the flow.

Sampling. Both engines evaluate the same tabulation of the field: a uniform grid over the mesh
(plus a margin) holding the FE solution at its nodes, interpolated by the bicubic spline that
OpenMM's ``Continuous2DFunction`` uses (natural cubic splines for the node derivatives). In the
OpenMM engine the spline is a tabulated function inside the CustomIntegrator, so it runs on
every platform; the reference engine evaluates the same spline in NumPy. Grid nodes outside the
mesh are filled, within a band of a few cells, by the first-order Taylor extension of the field
from the nearest boundary node (so the spline's gradient stays continuous across walls), and
beyond it by a discrete harmonic (Laplace) extension. :meth:`FieldFlow.tabulation_error` measures the spline against the FE
solution itself (:class:`~openmm_fibre.flows.field.MeshSampler`).

Domain. The mesh is the domain. Fields with ``periodic_x`` repeat along x (a channel whose
outlet re-enters at its inlet). Otherwise a subunit outside the mesh is never given a
made-up flow silently: the runner checks the domain often enough that no subunit can pass the
tabulated margin between checks, and ends the run (naming particle, strain and position) once
a particle leaves the mesh; the reference engine refuses to step a subunit outside the grid.
"""

from __future__ import annotations

import logging

import numpy as np
import openmm as mm
import scipy.sparse as sp
import scipy.sparse.linalg as spla
from scipy.interpolate import CubicSpline

from openmm_fibre.errors import FieldDomainError, ParameterError
from openmm_fibre.flows.field import FieldError, FlowField, MeshSampler

log = logging.getLogger(__name__)

__all__ = ["FieldFlow", "FieldDomainError", "GridSpline", "MAX_GRID_NODES"]

MAX_GRID_NODES = 400_000  # per component; OpenMM keeps 16 coefficients per cell
DEFAULT_MARGIN = 0.1  # grid margin around the mesh, as a fraction of its larger extent
BAND_CELLS = 3.0  # grid cells outside the mesh filled by Taylor extension (then harmonic fill)


def _natural_derivative(coords, values, axis):
    """d values / d coords at the knots of the natural cubic spline along ``axis``."""
    return CubicSpline(coords, values, axis=axis, bc_type="natural")(coords, 1)


# Corner (a, b) in the order 00, 10, 01, 11; data f, hx fx, hy fy, hx hy fxy. Their bicubic
# Hermite weight is hs[S] * ht[T] with hs = (h00, h01, h10, h11)(s) (value at 0, 1; slope at 0, 1).
_S_INDEX = np.array([[a, 2 + a, a, 2 + a] for a, b in ((0, 0), (1, 0), (0, 1), (1, 1))]).ravel()
_T_INDEX = np.array([[b, b, 2 + b, 2 + b] for a, b in ((0, 0), (1, 0), (0, 1), (1, 1))]).ravel()


def _hermite(s):
    s2, s3 = s * s, s * s * s
    return (2 * s3 - 3 * s2 + 1, -2 * s3 + 3 * s2, s3 - 2 * s2 + s, s3 - s2)


class GridSpline:
    """Bicubic spline of values on a uniform grid, as OpenMM's Continuous2DFunction defines it.

    Node derivatives d/dx, d/dy come from natural cubic splines along each grid line, and the
    cross derivative from natural splines along x of d/dy; each cell is then the bicubic
    Hermite patch through those 16 numbers. Outside the grid the value is 0 (as in OpenMM).

    Parameters
    ----------
    x, y : 1D arrays
        Uniformly spaced grid coordinates (at least 4 each).
    values : (nx, ny) or (nx, ny, k) array
        Node values, ``values[i, j]`` at ``(x[i], y[j])``; a trailing axis holds k components
        splined independently (evaluated together).
    """

    def __init__(self, x, y, values):
        self.x = np.asarray(x, float)
        self.y = np.asarray(y, float)
        f = np.asarray(values, float)
        if f.shape[:2] != (len(self.x), len(self.y)) or f.ndim not in (2, 3) or len(self.x) < 4 or len(self.y) < 4:
            raise ParameterError("values must be (len(x), len(y)[, k]) with at least 4 nodes per axis")
        self.scalar = f.ndim == 2
        f = f[..., None] if self.scalar else f
        self.f = f
        self.hx = (self.x[-1] - self.x[0]) / (len(self.x) - 1)
        self.hy = (self.y[-1] - self.y[0]) / (len(self.y) - 1)
        fx = _natural_derivative(self.x, f, 0)
        fy = _natural_derivative(self.y, f, 1)
        fxy = _natural_derivative(self.x, fy, 0)
        # Node data (f, hx fx, hy fy, hx hy fxy) side by side: one gather per cell corner.
        node = np.stack([f, self.hx * fx, self.hy * fy, self.hx * self.hy * fxy], axis=2)
        self._flat = np.ascontiguousarray(node.reshape(len(self.x) * len(self.y), 4, f.shape[2]))

    def inside(self, px, py):
        return (px >= self.x[0]) & (px <= self.x[-1]) & (py >= self.y[0]) & (py <= self.y[-1])

    def __call__(self, px, py):
        px = np.asarray(px, float)
        py = np.asarray(py, float)
        shape = np.broadcast(px, py).shape
        px, py = np.broadcast_to(px, shape).ravel(), np.broadcast_to(py, shape).ravel()
        ok = self.inside(px, py)
        i = np.clip(np.floor((px - self.x[0]) / self.hx).astype(np.int64), 0, len(self.x) - 2)
        j = np.clip(np.floor((py - self.y[0]) / self.hy).astype(np.int64), 0, len(self.y) - 2)
        hs = np.stack(_hermite((px - self.x[i]) / self.hx), axis=1)  # (m, 4): value a=0,1; slope a=0,1
        ht = np.stack(_hermite((py - self.y[j]) / self.hy), axis=1)
        ny = len(self.y)
        base = i * ny + j
        corners = np.stack([base, base + ny, base + 1, base + ny + 1], axis=1)  # (a, b) = 00, 10, 01, 11
        n = self._flat[corners].reshape(len(px), 16, -1)  # (m, 4 corners x 4 data, k)
        w = hs[:, _S_INDEX] * ht[:, _T_INDEX]  # (m, 16) Hermite weights of those data
        out = np.matmul(w[:, None, :], n)[:, 0, :]
        out[~ok] = 0.0
        out = out.reshape(shape + (self.f.shape[2],))
        return out[..., 0] if self.scalar else out

    def openmm_function(self, component: int = 0) -> mm.Continuous2DFunction:
        return mm.Continuous2DFunction(len(self.x), len(self.y), self.f[:, :, component].ravel(order="F").tolist(),
                                       float(self.x[0]), float(self.x[-1]), float(self.y[0]), float(self.y[-1]))


def _harmonic_fill(values, known):
    """Fill unknown grid nodes with the discrete harmonic extension of the known ones (Neumann at
    the grid's edges)."""
    nx, ny = known.shape
    unknown = ~known
    if not unknown.any():
        return values
    if not known.any():
        raise FieldError("no grid node lies inside the mesh: the grid is too coarse")
    idx = -np.ones(known.shape, dtype=np.int64)
    idx[unknown] = np.arange(int(unknown.sum()))
    rows, cols, diag = [], [], np.zeros(int(unknown.sum()))
    rhs = np.zeros((int(unknown.sum()), values.shape[-1]))
    for di, dj in ((1, 0), (-1, 0), (0, 1), (0, -1)):
        src = np.zeros(known.shape, dtype=bool)
        # nodes whose neighbour (i+di, j+dj) exists
        sl_src = (slice(max(0, -di), nx - max(0, di)), slice(max(0, -dj), ny - max(0, dj)))
        sl_nb = (slice(max(0, di), nx - max(0, -di)), slice(max(0, dj), ny - max(0, -dj)))
        src[sl_src] = True
        u_src = unknown & src
        nb_idx = np.full(known.shape, -1, dtype=np.int64)
        nb_idx[sl_src] = idx[sl_nb]
        nb_known = np.zeros(known.shape, dtype=bool)
        nb_known[sl_src] = known[sl_nb]
        nb_val = np.zeros(values.shape)
        nb_val[sl_src] = values[sl_nb]
        me = idx[u_src]
        diag[me] += 1.0
        to_unknown = u_src & ~nb_known
        rows.append(idx[to_unknown])
        cols.append(nb_idx[to_unknown])
        kn = u_src & nb_known
        np.add.at(rhs, idx[kn], nb_val[kn])
    n = len(diag)
    A = sp.csr_matrix((np.r_[diag, -np.ones(sum(len(r) for r in rows))],
                       (np.r_[np.arange(n), np.concatenate(rows)], np.r_[np.arange(n), np.concatenate(cols)])),
                      shape=(n, n))
    sol = spla.spsolve(A.tocsc(), rhs)
    out = values.copy()
    out[unknown] = sol.reshape(n, -1)
    return out


def _boundary_nodes(field):
    """Nodes on the mesh boundary (on edges used by one triangle only)."""
    c = field.cells[:, :3]
    e = np.sort(np.concatenate([c[:, [0, 1]], c[:, [1, 2]], c[:, [2, 0]]]), axis=1)
    uniq, count = np.unique(e, axis=0, return_counts=True)
    nodes = np.unique(uniq[count == 1])
    # An element touching each boundary node, to step just inside the mesh from it.
    owner = np.full(len(field.points), -1, dtype=np.int64)
    owner[c.ravel()] = np.repeat(np.arange(len(c)), 3)
    return nodes, owner[nodes]


def _taylor_band(sampler, nodes, known, width):
    """Values at grid nodes outside the mesh but within ``width`` of it: the first-order Taylor
    extension v(b) + grad v(b) . (x - b) from the nearest boundary node b, so the tabulated
    field keeps a continuous gradient across walls (the spline's error there stays small)."""
    from scipy.spatial import cKDTree

    field = sampler.field
    bnodes, owner = _boundary_nodes(field)
    if len(bnodes) == 0 or known.all():
        return {}
    b = field.points[bnodes]
    centroid = field.points[field.cells[owner, :3]].mean(axis=1)
    probe = b + 1e-7 * (centroid - b)
    v_b, g_b = sampler.evaluate(probe)
    good = np.all(np.isfinite(v_b), axis=1) & np.all(np.isfinite(g_b), axis=(1, 2))
    b, v_b, g_b = b[good], v_b[good], g_b[good]
    if len(b) == 0:
        return {}
    out_idx = np.flatnonzero(~known)
    d, j = cKDTree(b).query(nodes[out_idx])
    near = d <= width
    out = {}
    sel, jj = out_idx[near], j[near]
    dx = nodes[sel] - b[jj]
    vals = v_b[jj] + np.einsum("mij,mj->mi", g_b[jj], dx)
    for i, v in zip(sel, vals):
        out[int(i)] = v
    return out


class FieldFlow:
    """A 2D FE velocity field, scaled into particle units, as the imposed flow v_inf(r).

    Parameters
    ----------
    field : FlowField
        The field in FE units.
    scale : float
        FE length unit in subunit radii (thesis: 269 Couette, 150 y^4 channel, 375 diverging).
    velocity_scale : float, optional
        Factor on FE velocities (default ``scale``, which keeps strain rates as in the FE units).
    grid_spacing : float, optional
        Tabulation grid spacing in FE units (default: half the 10th percentile of the mesh's
        corner-to-corner edge lengths, so the finest parts of the mesh are resolved; coarsened
        if needed to stay within :data:`MAX_GRID_NODES`).
    margin : float, optional
        Grid margin around the mesh in FE units (default 10% of the mesh's larger extent).
    rate : float, optional
        Overrides the strain rate (default ``velocity_scale / scale * field.reference_rate``);
        its sign reverses the flow.
    """

    kind = "field"

    def __init__(self, field: FlowField, scale: float, velocity_scale: float | None = None, *,
                 grid_spacing: float | None = None, margin: float | None = None, rate: float | None = None,
                 _tables=None):
        if not (np.isfinite(scale) and scale > 0):
            raise ParameterError(f"field scale must be > 0, got {scale}")
        velocity_scale = float(scale if velocity_scale is None else velocity_scale)
        if not (np.isfinite(velocity_scale) and velocity_scale > 0):
            raise ParameterError(f"velocity_scale must be > 0, got {velocity_scale}")
        self.field = field
        self.scale = float(scale)
        self.velocity_scale = velocity_scale
        natural = velocity_scale / self.scale * field.reference_rate
        self.rate = float(natural if rate is None else rate)
        if not np.isfinite(self.rate) or self.rate == 0:
            raise ParameterError(f"flow rate must be finite and non-zero, got {self.rate}")
        self.name = field.name
        self.sampler = MeshSampler(field)
        (lo, hi) = np.array(field.bounds)
        extent = float(np.max(hi - lo))
        self.margin = DEFAULT_MARGIN * extent if margin is None else float(margin)
        if self.margin < 0:
            raise ParameterError(f"margin must be >= 0, got {margin}")
        if _tables is None:
            _tables = self._tabulate(grid_spacing)
        self.grid_spacing, self.gx, self.gy, self.spline = _tables
        self._unit_max_speed = float(np.sqrt((self.spline.f**2).sum(axis=2)).max())
        self.max_speed = abs(self.rate) * self._unit_max_speed

    # -- tabulation ----------------------------------------------------------------------------
    def _tabulate(self, spacing):
        f = self.field
        (x0, y0), (x1, y1) = f.bounds
        asked = None if spacing is None else float(spacing)
        if spacing is None:
            c = f.cells[:, :3]
            edges = np.linalg.norm(f.points[c] - f.points[np.roll(c, 1, axis=1)], axis=2)
            spacing = 0.5 * float(np.percentile(edges, 10))
        spacing = float(spacing)
        if not (np.isfinite(spacing) and spacing > 0):
            raise ParameterError(f"grid_spacing must be > 0, got {spacing}")
        first = spacing
        if f.periodic_x is not None:
            # Cover one period plus a few cells each side; x is wrapped into the period.
            px0, px1 = f.periodic_x
            xa, xb = px0 - 3 * spacing, px1 + 3 * spacing
        else:
            xa, xb = x0 - self.margin, x1 + self.margin
        ya, yb = y0 - self.margin, y1 + self.margin
        while True:
            nx = int(np.ceil((xb - xa) / spacing)) + 1
            ny = int(np.ceil((yb - ya) / spacing)) + 1
            if nx * ny <= MAX_GRID_NODES:
                break
            spacing *= 1.25
        log.info("field %s: spline grid %d x %d, spacing %.4g FE units (%s%s)", f.name, nx, ny, spacing,
                 "as given" if asked is not None else "default: half the 10th-percentile mesh edge",
                 "" if spacing == first else f", widened from {first:.4g} to stay under {MAX_GRID_NODES} nodes")
        gx = np.linspace(xa, xa + (nx - 1) * spacing, nx)
        gy = np.linspace(ya, ya + (ny - 1) * spacing, ny)
        X, Y = np.meshgrid(gx, gy, indexing="ij")
        nodes = np.column_stack([X.ravel(), Y.ravel()])
        vel = self.sampler.velocity(nodes)
        known = np.all(np.isfinite(vel), axis=1)
        band = _taylor_band(self.sampler, nodes, known, BAND_CELLS * spacing)
        for i, value in band.items():
            vel[i] = value
        known = np.all(np.isfinite(vel), axis=1).reshape(nx, ny)
        vel = vel.reshape(nx, ny, 2)
        vel = _harmonic_fill(np.where(known[..., None], vel, 0.0), known)
        # Unit-rate velocity in particle units: u_hat = velocity_scale v / rate = scale v / reference_rate.
        k = self.scale / self.field.reference_rate
        gxp, gyp = gx * self.scale, gy * self.scale
        return spacing, gxp, gyp, GridSpline(gxp, gyp, k * vel)

    def with_rate(self, rate) -> "FieldFlow":
        return FieldFlow(self.field, self.scale, self.velocity_scale, margin=self.margin, rate=rate,
                         _tables=(self.grid_spacing, self.gx, self.gy, self.spline))

    # -- evaluation ----------------------------------------------------------------------------
    def _wrap_x(self, px):
        if self.field.periodic_x is None:
            return px
        x0, x1 = (self.scale * v for v in self.field.periodic_x)
        return x0 + np.mod(px - x0, x1 - x0)

    def unit_velocity(self, x) -> np.ndarray:
        """u_hat at positions x (..., 3) in particle units (the velocity at unit rate)."""
        x = np.asarray(x, float)
        px, py = self._wrap_x(x[..., 0]), x[..., 1]
        out = np.zeros(x.shape)
        out[..., :2] = self.spline(px, py)
        return out

    def velocity(self, x) -> np.ndarray:
        """Fluid velocity at positions x (..., 3), as both engines sample it."""
        return self.rate * self.unit_velocity(x)

    def exact_velocity(self, x) -> np.ndarray:
        """The FE solution itself at x (..., 3), scaled (NaN outside the mesh)."""
        x = np.asarray(x, float)
        v = self.sampler.velocity(x.reshape(-1, 3)[:, :2] / self.scale).reshape(x.shape[:-1] + (2,))
        out = np.zeros(x.shape)
        out[..., :2] = v * (self.rate * self.scale / self.field.reference_rate)
        return out

    def exact_gradient(self, x) -> np.ndarray:
        """Velocity gradient (..., 3, 3), [i, j] = dv_i/dx_j, from the FE solution (NaN outside)."""
        x = np.asarray(x, float)
        _, g = self.sampler.evaluate(x.reshape(-1, 3)[:, :2] / self.scale)
        k = self.rate / self.field.reference_rate
        out = np.zeros((len(g), 3, 3))
        out[:, :2, :2] = g * k
        return out.reshape(x.shape[:-1] + (3, 3))

    # -- OpenMM ------------------------------------------------------------------------------
    def velocity_expression(self) -> str:
        """Per-DOF expression of u_hat (the integrator multiplies it by the global ``rate``)."""
        if self.field.periodic_x is None:
            px = "_x(x)"
        else:
            x0, x1 = (self.scale * v for v in self.field.periodic_x)
            L = x1 - x0
            px = f"({x0!r} + (_x(x) - {x0!r}) - {L!r}*floor((_x(x) - {x0!r})/{L!r}))"
        return f"vector(field_ux({px}, _y(x)), field_uy({px}, _y(x)), 0)"

    def tabulated_functions(self) -> dict:
        return {"field_ux": self.spline.openmm_function(0), "field_uy": self.spline.openmm_function(1)}

    # -- domain ------------------------------------------------------------------------------
    def outside_mesh(self, x) -> np.ndarray:
        """True for positions (N, 3) outside the FE mesh (after the x wrap of periodic fields)."""
        x = np.asarray(x, float).reshape(-1, 3)
        return ~self.sampler.contains(x[:, :2] / self.scale)

    def outside_grid(self, x) -> np.ndarray:
        x = np.asarray(x, float).reshape(-1, 3)
        return ~self.spline.inside(self._wrap_x(x[:, 0]), x[:, 1])

    def safe_steps(self, dt_time: float, speed_factor: float = 2.0) -> int:
        """Steps after which a subunit that started inside the mesh can have crossed at most
        half the grid margin (subunit speeds taken as ``speed_factor`` times the field's)."""
        if self.field.periodic_x is not None and self.margin == 0:
            return 1
        room = 0.5 * self.margin * self.scale
        if self.max_speed == 0:
            return 10**9
        return max(1, int(room / (speed_factor * self.max_speed * dt_time)))

    def tabulation_error(self, n: int = 20000, seed: int = 0) -> dict:
        """Spline against the FE solution at ``n`` random points inside the mesh.

        Returns max and rms of |u_spline - u_FE| relative to the FE field's largest nodal speed, the
        max over points more than two grid cells from any wall (walls and re-entrant corners
        are where the spline meets the extension outside the mesh), and the points' count."""
        rng = np.random.default_rng(seed)
        (x0, y0), (x1, y1) = self.field.bounds
        pts = np.column_stack([rng.uniform(x0, x1, 4 * n), rng.uniform(y0, y1, 4 * n)])
        pts = pts[self.sampler.contains(pts)][:n]
        X = np.column_stack([pts * self.scale, np.zeros(len(pts))])
        spline = self.velocity(X)[:, :2]
        exact = self.exact_velocity(X)[:, :2]
        # Relative to the largest speed of the FE solution itself (the grid's extension outside
        # the mesh may be faster).
        vmax = abs(self.rate) * self.scale / self.field.reference_rate * float(np.sqrt((self.field.velocity**2).sum(axis=1)).max())
        err = np.linalg.norm(spline - exact, axis=1) / vmax
        from scipy.spatial import cKDTree

        bnodes, _ = _boundary_nodes(self.field)
        wall = cKDTree(self.field.points[bnodes]).query(pts)[0]
        inner = wall > 2 * self.grid_spacing
        return {"max": float(err.max()), "rms": float(np.sqrt(np.mean(err**2))),
                "max_away_from_walls": float(err[inner].max()) if inner.any() else float("nan"),
                "points": int(len(pts)), "grid_spacing": self.grid_spacing, "grid": [len(self.gx), len(self.gy)]}

    def describe(self) -> dict:
        return {"field": self.field.name, "scale": self.scale, "velocity_scale": self.velocity_scale,
                "rate": self.rate, "reference": self.field.reference, "grid_spacing_fe": self.grid_spacing,
                "grid": [len(self.gx), len(self.gy)], "periodic_x": self.field.periodic_x}
