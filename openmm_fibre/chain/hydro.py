"""Hydrodynamic pair physics of the chain-of-spheres fibres (thesis Part II, eqs. 3.7-3.11).

Pure NumPy functions of bead positions ``x`` and velocities ``v`` of shape (NF, NE, 3) (fibre n,
bead nu) and of bead forces ``F`` of the same shape. Lengths are in bead radii a, viscosity in
solvent viscosities eta_s, time in strain units. Every force here is the force OF THE FLUID ON a
bead, the thesis's F of eq. 3.4, F = -zeta (V - V_inf), zeta = 6 pi eta a.

* :func:`wake_velocity`, the Oseen wake V' (eqs. 3.7-3.8) from the beads of other fibres and from
  every periodic image (spec A4, single reflection: the caller passes the forces; the sum is
  linear in them), with the physical Stokeslet sign by default (A3) and a cubic window of
  influence (A20).
* :func:`lubrication_forces`, the squeeze-film force of eq. 3.10 between beads of different
  fibres and across periodic images (A19), with Lees-Edwards image velocities, and the contact
  record (gaps below eps_gap).
* :func:`contact_projection` and :func:`translation_projection`, the contact rule after eq. 3.10
  (spec 1.5, A18).
* :func:`connector_tension`, eq. 3.11, halved by default (A13).
* :func:`wake_spectral_radius`, the A4 stability diagnostic: the spectral radius of zeta Omega.

**Periodic cell.** A :class:`openmm_fibre.flows.cell.PeriodicCell` with signed shear
displacement ``shear`` (Lees-Edwards: the image layer one cell up in y is displaced by
``cell.tilt(shear)`` along x and, for velocities, moves at +rate L_y along x relative to the
original). ``cell=None`` is free space. Fibres are whole (unwrapped), so the separation of two
beads of one fibre in the reference cell is x_i - x_j itself, even where it exceeds half the cell.

**Cost.** The wake is O((NF NE)^2): with the default window l every pair has 8 counted copies, and
one call takes about 0.03 s at NF = 16, 0.15 s at NF = 46 and 0.45 s at NF = 90 (NE = 16, one
core of the development machine). Lubrication uses the cell's k-d tree pair search and is cheap.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from openmm_fibre.errors import ParameterError
from openmm_fibre.flows.cell import PeriodicCell
from openmm_fibre.interactions.pairs import lubrication_pairs

__all__ = ["WAKE_SIGNS", "Contacts", "wake_velocity", "lubrication_forces", "contact_projection",
           "translation_projection", "connector_tension", "wake_spectral_radius"]

WAKE_SIGNS = ("physical", "thesis")

# Relative slack on the window's faces, so that copies exactly on them (a bead's own images at
# +-l with the default window l) count whatever the round-off.
_WINDOW_SLACK = 1e-10
# Target rows per block of the pair arrays: about 2^17 pair entries per array keeps a pass in cache.
_BLOCK_ENTRIES = 1 << 15


# --------------------------------------------------------------------------------------------
# validation helpers


def _positive(name, value):
    try:
        value = float(value)
    except (TypeError, ValueError):
        raise ParameterError(f"{name} must be a positive number, got {value!r}") from None
    if not (np.isfinite(value) and value > 0):
        raise ParameterError(f"{name} must be a positive number, got {value!r}")
    return value


def _beads(x, name="x"):
    x = np.asarray(x, float)
    if x.ndim != 3 or x.shape[2] != 3 or x.shape[0] < 1 or x.shape[1] < 1:
        raise ParameterError(f"{name} must have shape (NF, NE, 3), got {x.shape}")
    if not np.all(np.isfinite(x)):
        raise ParameterError(f"{name} has non-finite entries")
    return x


def _like(a, x, name):
    a = np.asarray(a, float)
    if a.shape != x.shape:
        raise ParameterError(f"{name} must have the shape of x {x.shape}, got {a.shape}")
    if not np.all(np.isfinite(a)):
        raise ParameterError(f"{name} has non-finite entries")
    return a


def _cell(cell):
    if cell is not None and not isinstance(cell, PeriodicCell):
        raise ParameterError(f"cell must be a PeriodicCell or None (free space), got {type(cell).__name__}")
    return cell


def _window(window, cell):
    """Half-widths (3,) of the cubic (box) window; default the cell edges, or inf in free space."""
    if window is None:
        return np.array(cell.size) if cell is not None else np.full(3, np.inf)
    w = np.asarray(window, float)
    if w.ndim == 0:
        w = np.full(3, float(w))
    if w.shape != (3,) or np.any(np.isnan(w)) or np.any(w <= 0):
        raise ParameterError(f"window must be a half-width > 0 (a number, three numbers, or inf), got {window!r}")
    return w


def _finite(name, value):
    try:
        value = float(value)
    except (TypeError, ValueError):
        raise ParameterError(f"{name} must be a finite number, got {value!r}") from None
    if not np.isfinite(value):
        raise ParameterError(f"{name} must be a finite number, got {value!r}")
    return value


def _layers(layers):
    if isinstance(layers, bool) or int(layers) != layers or not 0 <= layers <= 10:
        raise ParameterError(f"layers must be an integer in 0..10, got {layers!r}")
    return int(layers)


# --------------------------------------------------------------------------------------------
# the wake


def _rank_offsets(count):
    """Lattice offsets in order of distance from the nearest copy: 0, -1, +1, -2, +2, ... (times
    the sign of the nearest copy's coordinate)."""
    return [0] + [s * k for k in range(1, count // 2 + 1) for s in (-1, 1)][: count - 1]


def _classify(ok):
    """("all" | "none" | "mask" | "sparse", payload) for a validity mask: passes where few copies
    count are summed over their flat indices instead of the whole block."""
    count = np.count_nonzero(ok)
    if count == ok.size:
        return "all", None
    if count == 0:
        return "none", None
    if count < 0.25 * ok.size:
        return "sparse", np.flatnonzero(ok)
    return "mask", ok


class _Buffers:
    """Work arrays of one block shape, reused from block to block: NumPy's temporaries of a few
    hundred kB would otherwise be mapped afresh (page faults) at every operation."""

    def __init__(self, step, n):
        self.step, self.n, self.store = step, n, {}

    def __call__(self, name, rows):
        buf = self.store.get(name)
        if buf is None:
            buf = self.store[name] = np.empty(self.step * self.n)
        return buf[: rows * self.n].reshape(rows, self.n)


class _Block:
    """The separations of a block of target beads (rows) from every source bead, reduced to the
    nearest image, and the sums of the copies' Oseen terms (delta / r + d d / r^3) . f.

    Each dense pass holds, for every pair of the block, the copy of given distance ranks along
    y, x and z (nearest, next, ...: rank offsets m = 0, -1, +1, ... times the sign of the nearest
    copy's coordinate); passes where few copies count (copies exactly on the window's faces) are
    summed sparsely over their flat indices."""

    def __init__(self, xf, cols, ne, f, rows, cell, shear, layers, half, same_fibre, buffers):
        self.rows, self.f, self.n = rows, f, len(xf)
        self.layers, self.same_fibre = layers, same_fibre
        self.half = half * (1 + _WINDOW_SLACK)
        self.buf = lambda name: buffers(name, rows.stop - rows.start)     # noqa: E731
        fibre = np.arange(self.n) // ne
        # the columns of the block's own fibres, a narrow band around the diagonal
        self.band = band = slice(fibre[rows.start] * ne, (fibre[rows.stop - 1] + 1) * ne)
        self.own = fibre[rows, None] == fibre[None, band]
        self.diag = np.arange(rows.start, rows.stop)[:, None] == np.arange(self.n)[None, band]
        self.fibre_rows, self.fibre = fibre[rows], fibre
        self.sum = np.zeros((rows.stop - rows.start, 3))
        d = []
        for k in range(3):
            out = self.buf("d%d" % k)
            np.subtract(xf[rows, k, None], cols[k][None, :], out=out)
            d.append(out)
        dx, dy, dz = d
        self.base = (dx, dy, dz)
        if cell is None:
            self.lengths, self.delta = None, 0.0
            return
        lx, ly, lz = self.lengths = cell.size
        self.delta = delta = cell.tilt(shear)
        # minimum image in place, as PeriodicCell.minimum_image (y, then x, then z); the
        # reference-cell separation is d0 + nx a + ny b + nz c (kept on the band)
        t, t2 = self.buf("t"), self.buf("t2")
        index = []
        for u, length, shift in ((dy, ly, delta), (dx, lx, 0.0), (dz, lz, 0.0)):
            np.divide(u, length, out=t)
            np.rint(t, out=t)
            index.append(t[:, band].copy())
            if shift:
                np.multiply(t, shift, out=t2)
                np.subtract(dx, t2, out=dx)
            np.multiply(t, length, out=t)
            np.subtract(u, t, out=u)
        ny, nx, nz = index
        self.index = (nx, ny, nz)

    def _excluded(self, r2, k, where=None):
        """Set r2 = inf on the excluded copies: the target's own fibre at its reference-cell
        separation (or only the bead itself with ``same_fibre``). k = (ka, kb, kc): the copies'
        lattice indices on the band (dense) or at the flat indices ``where`` (sparse)."""
        if where is None:
            own = self.diag if self.same_fibre else self.own
            b = self.band
            if self.lengths is None:
                r2[:, b][own] = np.inf
                return
            direct = own & (k[0] == self.index[0]) & (k[1] == self.index[1]) & (k[2] == self.index[2])
            r2[:, b][direct] = np.inf
            return
        i, j = np.divmod(where, self.n)
        if self.same_fibre:
            own = i + self.rows.start == j
        else:
            own = self.fibre_rows[i] == self.fibre[j]
        if self.lengths is not None and own.any():
            sel = np.flatnonzero(own)
            ii, jj = i[sel], j[sel] - self.band.start
            direct = np.ones(len(sel), bool)
            for a in range(3):
                direct &= k[a][sel] == self.index[a][ii, jj]
            own[sel] = direct
        r2[own] = np.inf

    def dense(self, X, Y, Z, k, mask, yz):
        """Add the copies X, Y, Z (rows, N) where ``mask`` (None: all); ``yz``: the pass's cached
        (Y^2 + Z^2, Y f_y + Z f_z); k: the lattice indices on the band."""
        f = self.f
        r2, w, g = self.buf("r2"), self.buf("w"), self.buf("g")
        np.multiply(X, X, out=r2)
        r2 += yz[0]
        if mask is not None:
            r2[~mask] = np.inf
        self._excluded(r2, k)
        np.divide(1.0, r2, out=r2)                              # 1/r^2, 0 where excluded
        np.sqrt(r2, out=w)                                      # 1/r
        np.multiply(X, f[:, 0], out=g)
        g += yz[1]
        g *= r2
        g *= w                                                  # (d . f) / r^3
        s = w @ f
        s[:, 0] += np.einsum("ij,ij->i", g, X)
        s[:, 1] += np.einsum("ij,ij->i", g, Y)
        s[:, 2] += np.einsum("ij,ij->i", g, Z)
        self.sum += s

    def _axis(self, u0, m, length):
        k = m * np.copysign(1.0, u0)
        return k, u0 + k * length

    def sparse(self, requests):
        """Add the copies of rank offsets (my, mx, mz) at the flat indices ``where`` for every
        request (where, my, mx, mz), in one vectorised pass."""
        if not requests:
            return
        where = np.concatenate([r[0] for r in requests])
        my, mx, mz = (np.concatenate([np.full(len(r[0]), float(r[k])) for r in requests]) for k in (1, 2, 3))
        x0, y0, z0 = (a.ravel()[where] for a in self.base)
        if self.lengths is None:
            X, Y, Z = x0, y0, z0
            ka = kb = kc = np.zeros(len(where))
        else:
            lx, ly, lz = self.lengths
            kb, Y = self._axis(y0, my, ly)
            kc, Z = self._axis(z0, mz, lz)
            xb = x0 + kb * self.delta
            kn = -np.rint(xb / lx)
            ka, X = self._axis(xb + kn * lx, mx, lx)
            ka += kn
        hx, hy, hz = self.half
        ok = (np.abs(X) <= hx) & (np.abs(Y) <= hy) & (np.abs(Z) <= hz) & (np.abs(ka) <= self.layers)
        if not ok.any():
            return
        where, X, Y, Z, ka, kb, kc = (a[ok] for a in (where, X, Y, Z, ka, kb, kc))
        r2 = X * X + Y * Y + Z * Z
        self._excluded(r2, (ka, kb, kc), where)
        w = 1.0 / np.sqrt(r2)
        fj = self.f[where % self.n]
        g = (X * fj[:, 0] + Y * fj[:, 1] + Z * fj[:, 2]) * w ** 3
        c = w[:, None] * fj + g[:, None] * np.column_stack([X, Y, Z])
        i = where // self.n
        for k in range(3):
            self.sum[:, k] += np.bincount(i, c[:, k], minlength=len(self.sum))

    @staticmethod
    def _rank(absu, m, length, h):
        """_classify of the copies of rank offset m along one axis: |u| = |m| L - |u0| towards
        the nearest copy's side (m < 0), |m| L + |u0| away from it (m > 0), |u0| <= L/2."""
        if m == 0:
            lo, hi = 0.0, h
        elif m < 0:
            lo, hi = -m * length - h, np.inf
        else:
            lo, hi = 0.0, h - m * length
        if hi < 0 or lo > 0.5 * length * (1 + 1e-12):
            return "none", None
        if lo <= 0 and hi >= 0.5 * length * (1 + 1e-12):
            return "all", None
        return _classify((absu >= lo) & (absu <= hi))

    def run(self):
        hx, hy, hz = self.half
        buf, band = self.buf, self.band
        if self.lengths is None:
            X, Y, Z = self.base
            kind, mask = _classify((np.abs(X) <= hx) & (np.abs(Y) <= hy) & (np.abs(Z) <= hz))
            if kind == "sparse":
                self.sparse([(mask, 0, 0, 0)])
            elif kind != "none":
                self.dense(X, Y, Z, None, mask, (Y * Y + Z * Z, Y * self.f[:, 1] + Z * self.f[:, 2]))
            return self.sum
        lx, ly, lz = self.lengths
        x0, y0, z0 = self.base
        layers = self.layers
        ranks = _rank_offsets(2 * layers + 1)
        # under Lees-Edwards the x lattice index of the nearest copy in a layer kb != 0 is +-1
        xranks = _rank_offsets(2 * layers + 3) if self.delta != 0 else ranks
        ys, zs = [], []
        for name, out, u0, h, length in (("y", ys, y0, hy, ly), ("z", zs, z0, hz, lz)):
            sign, absu = buf("s" + name), buf("a" + name)
            np.copysign(1.0, u0, out=sign)
            np.abs(u0, out=absu)
            for m in ranks:
                kind, payload = self._rank(absu, m, length, h)
                if kind == "none":
                    continue
                if m and kind != "sparse":
                    u = buf("%s%d" % (name, m))
                    np.multiply(sign, m * length, out=u)
                    u += u0
                else:
                    u = u0
                out.append((m, sign, u, kind, payload))
        requests, yz = [], {}
        xb, kn, r, sx, ar, X = (buf(s) for s in ("xb", "kn", "r", "sx", "ar", "X"))
        for my, sy, Y, ykind, ypay in ys:
            if ykind == "sparse":
                requests += [(ypay, my, mx, mz) for mx in xranks for mz, *_ in zs]
                continue
            kb = my * sy[:, band]
            shifted = bool(my and self.delta)
            if shifted:
                np.multiply(sy, my * self.delta, out=xb)
                xb += x0
                np.divide(xb, lx, out=kn)
                np.rint(kn, out=kn)
                np.negative(kn, out=kn)
                np.multiply(kn, lx, out=r)
                r += xb
                rx = r
            else:
                rx = x0
            np.copysign(1.0, rx, out=sx)
            np.abs(rx, out=ar)
            for mx in xranks:
                kind, xpay = self._rank(ar, mx, lx, hx)
                if kind == "none":
                    continue
                if kind != "sparse" and abs(mx) + shifted > layers:
                    ka = buf("ka")
                    np.multiply(sx, mx, out=ka)
                    if shifted:
                        ka += kn
                    ok = np.abs(ka) <= layers
                    kind, xpay = _classify(ok if xpay is None else ok & xpay)
                if kind == "none":
                    continue
                if kind == "sparse":
                    requests += [(xpay, my, mx, mz) for mz, *_ in zs]
                    continue
                ka = mx * sx[:, band] + (kn[:, band] if shifted else 0.0)
                if mx:
                    np.multiply(sx, mx * lx, out=X)
                    X += rx
                    Xm = X
                else:
                    Xm = rx
                for mz, sz, Z, zkind, zpay in zs:
                    if zkind == "sparse":
                        requests.append((zpay, my, mx, mz))
                        continue
                    masks = [p for p in (ypay, xpay, zpay) if p is not None]
                    mask = None if not masks else np.logical_and.reduce(masks) if len(masks) > 1 else masks[0]
                    if (my, mz) not in yz:
                        a, b = buf("yy%d_%d" % (my, mz)), buf("yf%d_%d" % (my, mz))
                        np.multiply(Y, Y, out=a)
                        np.multiply(Z, Z, out=b)
                        a += b
                        np.multiply(Y, self.f[:, 1], out=b)
                        b += Z * self.f[:, 2]
                        yz[my, mz] = (a, b)
                    self.dense(Xm, Y, Z, (ka, kb, mz * sz[:, band]), mask, yz[my, mz])
        self.sparse(requests)
        return self.sum


def _oseen_sum(xf, ne, f, cell, shear, layers, half, same_fibre):
    """S_i = sum over the counted copies j' of (delta / r + d d / r^3) . f_j, d = r_i - r_j'
    (see :func:`wake_velocity`; 8 pi eta Omega . f = S)."""
    n = len(xf)
    out = np.empty((n, 3))
    step = max(1, min(n, _BLOCK_ENTRIES // n))
    buffers = _Buffers(step, n)
    cols = [np.ascontiguousarray(xf[:, k]) for k in range(3)]
    f = np.ascontiguousarray(f, float)
    for r0 in range(0, n, step):
        rows = slice(r0, min(n, r0 + step))
        out[rows] = _Block(xf, cols, ne, f, rows, cell, shear, layers, half, same_fibre, buffers).run()
    if not np.all(np.isfinite(out)):
        raise ParameterError("coincident beads: the Oseen tensor is singular at zero separation")
    return out


def wake_velocity(x, forces, radius=1.0, viscosity=1.0, *, cell=None, shear=0.0, layers=1, window=None,
                  sign="physical"):
    """The Oseen wake velocity V' at every bead (eqs. 3.7-3.8), shape (NF, NE, 3).

    V'_n,nu = -sum Omega(r_n,nu - r_m,mu') . F_m,mu over the source copies mu' below, with
    Omega(r) = (delta + r r / r^2) / (8 pi eta |r|) (eq. 3.7). The Stokeslet strength is the force
    a bead exerts on the fluid, -F (spec A3), hence the minus sign; ``sign="thesis"`` gives
    +sum, as eq. 3.8 is printed. The sum is linear in ``forces``: the single reflection of
    spec A4 is the caller's choice of forces (the previous iteration's bare forces, drag plus
    lubrication, without the wake).

    Sources: every bead of every other fibre and every periodic image of every fibre, the
    target's own fibre included; not the target's own fibre in the reference cell (its beads at
    their separation x_i - x_j, the bead itself included), which Jeffery's term already
    represents (A4). Images: a source's copies d0 + ka a + kb b + kc c around its copy d0 nearest
    to the target (the minimum image in the Lees-Edwards lattice a, b, c of
    ``cell.box_vectors(shear)``), |ka|, |kb|, |kc| <= ``layers``, of which only those inside the
    window count (A20).

    Parameters
    ----------
    x : (NF, NE, 3) array
        Bead centres, fibres whole (unwrapped), in bead radii.
    forces : (NF, NE, 3) array
        F, the force of the fluid on each bead (eq. 3.4), in eta_s a^2 gammadot. Images carry
        their original's force.
    radius : float
        Bead radius a (the wake of eq. 3.8 does not depend on it; validated for symmetry with
        the other functions).
    viscosity : float
        Solvent viscosity eta_s.
    cell : PeriodicCell or None
        The periodic (Lees-Edwards) cell; None for free space.
    shear : float
        Signed shear displacement gamma of the cell (the upper layer's x offset is
        ``cell.tilt(shear)``).
    layers : int
        N_L, image layers counted in each direction (0..10; the thesis: 1, a 3 x 3 x 3 lattice).
    window : float, (3,) floats or None
        Half-width of the cubic window of influence centred on the target bead (box half-widths
        per axis if three numbers). Default: the cell edges (w_win = l), or infinite in free
        space; l/2 is the minimum-image case. Copies on the faces count (a bead's 26 own images
        at the default window and one layer).
    sign : {"physical", "thesis"}
        Stokeslet sign (A3).

    Returns
    -------
    (NF, NE, 3) array
        V', in a gammadot.

    Notes
    -----
    Cost: O(N^2) with N = NF NE, in blocks of target rows; the default window l needs 8 dense
    passes over the pairs (the two nearest copies along each axis) plus sparse ones for copies
    exactly on the window's faces.
    """
    x = _beads(x)
    forces = _like(forces, x, "forces")
    _positive("radius", radius)
    eta = _positive("viscosity", viscosity)
    cell = _cell(cell)
    layers = _layers(layers)
    half = _window(window, cell)
    if sign not in WAKE_SIGNS:
        raise ParameterError(f"wake sign must be one of {WAKE_SIGNS}, got {sign!r}")
    nf, ne, _ = x.shape
    s = _oseen_sum(x.reshape(-1, 3), ne, forces.reshape(-1, 3), cell, _finite("shear", shear), layers, half, False)
    scale = (1.0 if sign == "thesis" else -1.0) / (8 * np.pi * eta)
    return (scale * s).reshape(nf, ne, 3)


def wake_spectral_radius(x_fibres, radius=1.0, *, same_fibre=True, cell=None, shear=0.0, layers=1,
                         window=None):
    """The spectral radius of zeta Omega over all the beads given (the A4 stability diagnostic).

    zeta Omega(r) = (3 a / 4) (delta / r + r r / r^3), the same for any viscosity. The literal
    lagged wake iteration F_k = b + A F_(k-1) (eq. 3.9 with F on both sides) has A = zeta Omega
    summed over the sources, and diverges where its spectral radius exceeds 1 (spec A4: 3.65 for a
    straight touching 16-bead chain).

    Parameters
    ----------
    x_fibres : (NE, 3) or (NF, NE, 3) array
        Bead centres (one fibre, or several).
    radius : float
        Bead radius a.
    same_fibre : bool
        Count the pairs within one fibre in the reference cell (default: the literal thesis sum
        over all other spheres, L696). False counts only what :func:`wake_velocity` sums (other
        fibres and images): for two fibres in free space, the largest singular value of their
        inter-fibre block.
    cell, shear, layers, window
        As for :func:`wake_velocity` (default free space, every pair).

    Returns
    -------
    float
    """
    a = _positive("radius", radius)
    x = np.asarray(x_fibres, float)
    x = _beads(x[None] if x.ndim == 2 else x, "x_fibres")
    cell = _cell(cell)
    layers = _layers(layers)
    half = _window(window, cell)
    shear = _finite("shear", shear)
    nf, ne, _ = x.shape
    xf = x.reshape(-1, 3)
    n3 = 3 * len(xf)

    def apply(f):
        return 0.75 * a * _oseen_sum(xf, ne, np.reshape(f, (-1, 3)), cell, shear, layers, half,
                                     bool(same_fibre)).ravel()

    if n3 <= 480:
        m = np.column_stack([apply(e) for e in np.eye(n3)])
        return float(np.max(np.abs(np.linalg.eigvalsh(0.5 * (m + m.T)))))
    from scipy.sparse.linalg import LinearOperator, eigsh

    op = LinearOperator((n3, n3), matvec=apply, dtype=float)
    value = eigsh(op, k=1, which="LM", tol=1e-10, return_eigenvectors=False)
    return float(np.abs(value).max())


# --------------------------------------------------------------------------------------------
# lubrication and contact


@dataclass(frozen=True)
class Contacts:
    """Bead pairs of different fibres (or of a fibre and its own image) closer than eps_gap.

    Attributes
    ----------
    fibre, bead : (k,) int arrays
        Fibre n and bead nu (0-based) of the first bead of each pair.
    partner_fibre, partner_bead : (k,) int arrays
        Fibre m and bead mu of the partner (its nearest image in a periodic cell).
    normal : (k, 3) array
        Unit normal (r_nu - r_mu') / h, from the partner towards bead nu.
    gap : (k,) array
        h - 2a (negative for an overlap), in bead radii.
    min_gap : float
        The smallest gap of any pair of different fibres within the lubrication cutoff (contacts
        included), +inf if there is none.
    """

    fibre: np.ndarray
    bead: np.ndarray
    partner_fibre: np.ndarray
    partner_bead: np.ndarray
    normal: np.ndarray
    gap: np.ndarray
    min_gap: float = np.inf

    def __len__(self):
        return len(self.gap)

    @classmethod
    def empty(cls):
        z = np.zeros(0, int)
        return cls(z, z, z, z, np.zeros((0, 3)), np.zeros(0), np.inf)


def image_velocity(xf, i, j, d, rate, gradient=None):
    """(P, 3) velocity of the image j' = j + s relative to j, s = (x_i - x_j) - d: K s in a cell
    deforming with the flow (``gradient`` K), else the Lees-Edwards rate s_y along x."""
    s = (xf[i] - xf[j]) - d
    if gradient is not None:
        return s @ np.asarray(gradient, float).T
    out = np.zeros_like(s)
    out[:, 0] = rate * s[:, 1]
    return out


def bead_pairs(xf, ne, a, cutoff, cell, shear, self_images=True):
    """(i, j, d, gap) for bead pairs with gap <= cutoff: d = r_i - r_j', j' the nearest image of
    j; pairs of one fibre only where j' is an image (``self_images``)."""
    fibre = np.arange(len(xf)) // ne
    if cell is None:
        return lubrication_pairs(xf, fibre, np.full(len(xf), a), cutoff)
    reach = 2 * a + cutoff
    cell.check_reach(reach, "chain lubrication")
    i, j, d = cell.pairs_within(xf, reach, shear)
    image = np.any(np.abs(d - (xf[i] - xf[j])) > 1e-9 * min(cell.size), axis=1)
    keep = (fibre[i] != fibre[j]) | (bool(self_images) & image)
    i, j, d = i[keep], j[keep], d[keep]
    gap = np.linalg.norm(d, axis=1) - 2 * a
    keep = gap <= cutoff
    return i[keep], j[keep], d[keep], gap[keep]


def lubrication_forces(x, v, radius=1.0, viscosity=1.0, *, cutoff=0.2, eps_gap=1e-3, coefficient=3 * np.pi,
                       cell=None, shear=0.0, rate=0.0, self_images=True, gradient=None):
    """Squeeze-film lubrication between beads of different fibres (eq. 3.10) and the contacts.

    For beads nu (fibre n) and mu (fibre m != n, or the partner's periodic image) at centre
    distance h, rhat = (r_nu - r_mu') / h, the force of the fluid on nu is

        F_nu = -c eta a^2 / (h - 2a) rhat (rhat . (v_nu - v_mu')),    c = ``coefficient``

    and -F_nu on mu, for eps_gap <= h - 2a <= cutoff (L722-732); zero otherwise and between beads
    of one fibre in the reference cell (A19). It repels approaching beads and holds separating
    ones. In a Lees-Edwards cell the image mu' displaced by k layers along y moves at
    v_mu + k rate L_y e_x; in a cell deforming with the flow (``gradient``) the image displaced by
    s moves at v_mu + K s. Pairs with h - 2a < eps_gap are returned as :class:`Contacts`.

    Parameters
    ----------
    x, v : (NF, NE, 3) arrays
        Bead centres (fibres whole) and velocities (absolute, in a gammadot).
    radius : float
        Bead radius a.
    viscosity : float
        eta_s.
    cutoff : float
        Largest gap h - 2a at which the force acts (thesis 0.2 a), in bead radii.
    eps_gap : float
        Contact gap eps_GAP (not given by the thesis; 1e-3 a), 0 < eps_gap < cutoff.
    coefficient : float
        c: 3 pi (thesis), 1.5 pi the exact leading-order equal-sphere value (A17).
    cell : PeriodicCell or None
        Periodic cell; None for free space.
    shear : float
        Signed shear displacement of the cell.
    rate : float
        Shear rate gammadot of the Lees-Edwards images' velocity jump.
    self_images : bool
        Also pair a fibre with its own periodic images (default True: a copy of the fibre is
        another body; this matters only for fibres spanning nearly a cell, e.g. b = l/NE
        aligned with an axis, where the end beads sit 2.11 a from the image's first bead).
    gradient : (3, 3) array, optional
        The velocity gradient K (absolute) of a cell that deforms with the flow (extension,
        A21); its images' velocity jump is K s. None: the Lees-Edwards jump of ``rate``.

    Returns
    -------
    forces : (NF, NE, 3) array
        Lubrication force of the fluid on each bead.
    contacts : Contacts
        Pairs closer than eps_gap, and the smallest gap.
    """
    x = _beads(x)
    v = _like(v, x, "v")
    a = _positive("radius", radius)
    eta = _positive("viscosity", viscosity)
    cutoff = _positive("cutoff", cutoff)
    eps_gap = _positive("eps_gap", eps_gap)
    if eps_gap >= cutoff:
        raise ParameterError(f"eps_gap ({eps_gap}) must be smaller than the lubrication cutoff ({cutoff})")
    coefficient = _positive("coefficient", coefficient)
    cell = _cell(cell)
    rate = _finite("rate", rate)
    nf, ne, _ = x.shape
    xf, vf = x.reshape(-1, 3), v.reshape(-1, 3)
    i, j, d, gap = bead_pairs(xf, ne, a, cutoff, cell, _finite("shear", shear), self_images)
    forces = np.zeros_like(xf)
    if not len(i):
        return forces.reshape(x.shape), Contacts.empty()
    h = np.linalg.norm(d, axis=1)
    rhat = d / h[:, None]
    rel = vf[i] - vf[j]
    if cell is not None:
        rel -= image_velocity(xf, i, j, d, rate, gradient)
    active = (gap >= eps_gap) & (gap <= cutoff)
    c = np.where(active, coefficient * eta * a * a / np.where(active, gap, 1.0), 0.0)
    f = -(c * np.einsum("pk,pk->p", rhat, rel))[:, None] * rhat
    np.add.at(forces, i, f)
    np.add.at(forces, j, -f)
    # The contacts in ascending (i, j) order (the k-d tree's order is not fixed): the contact rule
    # sweeps them in it, as the compiled step does.
    touch = np.flatnonzero(gap < eps_gap)
    touch = touch[np.lexsort((j[touch], i[touch]))]
    contacts = Contacts(i[touch] // ne, i[touch] % ne, j[touch] // ne, j[touch] % ne, rhat[touch], gap[touch],
                        float(gap.min()))
    return forces.reshape(x.shape), contacts


def _contacts(contacts, nf):
    if not isinstance(contacts, Contacts):
        raise ParameterError(f"contacts must be a Contacts record, got {type(contacts).__name__}")
    for name in ("fibre", "partner_fibre"):
        idx = getattr(contacts, name)
        if len(idx) and (idx.min() < 0 or idx.max() >= nf):
            raise ParameterError(f"contacts {name} out of range 0..{nf - 1}")


def contact_projection(omega, com, x, contacts):
    """The contact rule on the fibres' angular velocities (after eq. 3.10; spec 1.5, A18).

    For each contact, fibre n at bead nu with the normal nhat pointing away from its partner, and
    the partner fibre m at bead mu with -nhat: with the lever arm R = r_nu - r_c and the axis
    e = (R x nhat) / |R x nhat|, the rotation moves the bead along the normal at
    (w x R) . nhat = w . (R x nhat) = |R x nhat| (w . e), so w . e < 0 drives the bead towards the
    partner; that component is removed, w <- w - (w . e) e. One sweep over the contacts in their
    order (each sees the previous removals). A normal along R (no lever arm) is skipped.

    Parameters
    ----------
    omega : (NF, 3) array
        Fibre angular velocities (Jeffery plus deviational).
    com : (NF, 3) array
        Fibre centres of mass r_c (eq. 3.2), consistent with ``x`` (same unwrapped frame).
    x : (NF, NE, 3) array
        Bead centres.
    contacts : Contacts
        From :func:`lubrication_forces`.

    Returns
    -------
    omega : (NF, 3) array
        The projected angular velocities (a copy).
    removed : int
        How many components were removed.
    """
    x = _beads(x)
    nf = x.shape[0]
    omega = np.array(omega, float)
    com = np.asarray(com, float)
    if omega.shape != (nf, 3) or com.shape != (nf, 3):
        raise ParameterError(f"omega and com must have shape ({nf}, 3), got {omega.shape} and {com.shape}")
    _contacts(contacts, nf)
    removed = 0
    for n, nu, m, mu, nhat in zip(contacts.fibre, contacts.bead, contacts.partner_fibre, contacts.partner_bead,
                                  contacts.normal):
        for fib, bead, normal in ((n, nu, nhat), (m, mu, -nhat)):
            R = x[fib, bead] - com[fib]
            axis = np.cross(R, normal)
            size = np.linalg.norm(axis)
            if size <= 1e-12 * (np.linalg.norm(R) + 1.0):
                continue
            e = axis / size
            we = omega[fib] @ e
            if we < 0:
                omega[fib] -= we * e
                removed += 1
    return omega, removed


def translation_projection(u, contacts):
    """Remove the approaching normal component of each contacting fibre's deviational translation
    (spec A18): fibre n at a contact with normal nhat (away from the partner) keeps u_n unless
    u_n . nhat < 0, when u_n <- u_n - (u_n . nhat) nhat; the partner likewise with -nhat. One sweep.

    Parameters
    ----------
    u : (NF, 3) array
        Deviational (non-affine) COM velocities.
    contacts : Contacts

    Returns
    -------
    u : (NF, 3) array
        A projected copy.
    removed : int
        How many components were removed.
    """
    u = np.array(u, float)
    if u.ndim != 2 or u.shape[1] != 3:
        raise ParameterError(f"u must have shape (NF, 3), got {u.shape}")
    _contacts(contacts, len(u))
    removed = 0
    for n, m, nhat in zip(contacts.fibre, contacts.partner_fibre, contacts.normal):
        for fib, normal in ((n, nhat), (m, -nhat)):
            un = u[fib] @ normal
            if un < 0:
                u[fib] -= un * normal
                removed += 1
    return u, removed


# --------------------------------------------------------------------------------------------
# connector tension


def connector_tension(x, F, literal=False, *, vector=False):
    """The connector tensions of eq. 3.11, a diagnostic.

    Connector k joins beads k and k+1 (0-based, k = 0..NE-2), Qhat_k = Q_k / |Q_k|. By default
    (spec A13) the tension is

        T_k = (1/2) [ sum_(mu > k) Qhat_k . F_mu - sum_(mu <= k) Qhat_k . F_mu ]

    which is the exact tension of a force-free chain (sum F = 0): the pull of the beads beyond
    the connector, T_k = sum_(mu > k) Qhat_k . F_mu. ``literal=True`` gives eq. 3.11 as printed,
    (Q_k / |Q_k|^2) [ ... ] without the 1/2: twice the tension for a force-free chain.

    Parameters
    ----------
    x : (NE, 3) or (NF, NE, 3) array
        Bead centres.
    F : array of the shape of x
        Bead forces (of the fluid on the beads).
    literal : bool
        Eq. 3.11 as printed (twice the tension).
    vector : bool
        Return the vectors X_k = T_k Qhat_k instead of the signed scalars.

    Returns
    -------
    (..., NE - 1) array, or (..., NE - 1, 3) with ``vector``
        Positive T is tension (the chain is pulled apart), negative compression.
    """
    x = np.asarray(x, float)
    F = np.asarray(F, float)
    if x.ndim not in (2, 3) or x.shape[-1] != 3 or x.shape[-2] < 2:
        raise ParameterError(f"x must have shape (NE, 3) or (NF, NE, 3) with NE >= 2, got {x.shape}")
    if F.shape != x.shape:
        raise ParameterError(f"F must have the shape of x {x.shape}, got {F.shape}")
    Q = np.diff(x, axis=-2)
    b = np.linalg.norm(Q, axis=-1, keepdims=True)
    if np.any(b == 0):
        raise ParameterError("x has coincident neighbouring beads (a zero connector)")
    qhat = Q / b
    ne = x.shape[-2]
    # projections of every bead force on every connector: p[..., k, mu] = Qhat_k . F_mu
    p = np.einsum("...kc,...mc->...km", qhat, F)
    beyond = np.arange(ne)[None, :] > np.arange(ne - 1)[:, None]
    t = np.sum(np.where(beyond, p, -p), axis=-1)
    t = t if literal else 0.5 * t
    return t[..., None] * qhat if vector else t
