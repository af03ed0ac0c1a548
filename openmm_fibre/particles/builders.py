"""Particle builders: pure functions that return a :class:`~openmm_fibre.particles.species.Species`.

Each builder makes one of the particle designs of the thesis (Joung 2003, sections 5.2.1 and
5.3): the square-section rod of the Jeffery-orbit study (Fig. 5.7, Table 5.2), the twisted rod
(Figs. 5.15, 6.1), the square and rectangular plates (Fig. 5.17), the torus (Fig. 5.1), the small
and big balls (Figs. 5.28, 5.29), the limp pom-pom (Fig. 5.30) and the chain of spheres of Part II
(sections 3-4, 5.3.2).

Conventions
-----------
* All lengths are non-dimensional, in subunit radii (thesis section 5.2.2): the geometry is laid
  out for radius 1 and the positions are then multiplied by ``radius``.
* Every argument is keyword-only, annotated (int, float, bool or str) and has a default, so that
  scenario files and the command line can check user keys against ``inspect.signature``.
* ``E`` and ``G`` are the non-dimensional bond moduli E_sim, G_sim of eq. 5.1; the bond
  stiffness is k_e = (pi a / 2) E (eq. 5.9a). ``mass`` is the subunit mass m.
* The returned particle has its centroid at the origin, its orientation vector along the
  documented direction, and ``metadata = {"builder": name, "arguments": {...}}``.
* Bad arguments raise ``ValueError`` naming the builder, the argument, its value and the valid
  range. Geometries that would put two subunits of the same particle closer than one diameter
  are rejected the same way (the drag and lubrication models assume non-overlapping spheres).
"""

import inspect
import itertools
import math
from numbers import Integral, Real

import numpy as np
from scipy.optimize import brentq
from scipy.spatial import cKDTree

from openmm_fibre.errors import ParameterError
from openmm_fibre.particles.species import Species

__all__ = [
    "BUILDERS",
    "build",
    "square_rod",
    "twisted_rod",
    "plate",
    "rectangle",
    "torus",
    "small_ball",
    "big_ball",
    "pompom",
    "chain",
    "sphere",
    "equal_area_aspect_ratio",
]

#: Largest number of bonds one subunit may have (thesis section 5.2.1, eq. 5.1).
MAX_BONDS = 30

# Neighbours of the simple-cubic spaceframe: nearest, face- and body-diagonal. The slack keeps
# body diagonals computed in floating point inside the cutoff.
_LATTICE_CUTOFF = math.sqrt(3.0) * (1.0 + 1e-9)


# ---------------------------------------------------------------------------- validation
def _fail(builder, name, value, valid):
    raise ParameterError(f"{builder}: {name}={value!r} is invalid; {name} must be {valid}")


# A bound on any count argument, so a typo cannot ask for billions of subunits.
MAX_COUNT = 100_000


def _int(builder, name, value, lo, hi=None):
    hi = MAX_COUNT if hi is None else hi
    ok = isinstance(value, Integral) and not isinstance(value, bool)
    if not ok and isinstance(value, Real) and not isinstance(value, bool):
        ok = math.isfinite(value) and float(value).is_integer()
    if not ok or value < lo or (hi is not None and value > hi):
        valid = f"an integer in {lo}..{hi}"
        _fail(builder, name, value, valid)
    return int(value)


def _real(builder, name, value, lo=None, lo_open=True, hi=None, hi_open=True):
    ok = isinstance(value, Real) and not isinstance(value, bool) and math.isfinite(value)
    if ok and lo is not None:
        ok = value > lo if lo_open else value >= lo
    if ok and hi is not None:
        ok = value < hi if hi_open else value <= hi
    if not ok:
        parts = []
        if lo is not None:
            parts.append(f"{'>' if lo_open else '>='} {lo:g}")
        if hi is not None:
            parts.append(f"{'<' if hi_open else '<='} {hi:g}")
        _fail(builder, name, value, "a finite number" + (" " + " and ".join(parts) if parts else ""))
    return float(value)


def _common(builder, E, G, mass, radius):
    return (
        # E = 0 would be a bond that holds nothing (Species refuses it): > 0.
        _real(builder, "E", E, 0.0),
        _real(builder, "G", G, 0.0, lo_open=False),
        _real(builder, "mass", mass, 0.0),
        _real(builder, "radius", radius, 0.0),
    )


def _check_no_overlap(builder, pos, geometry_args):
    """Reject layouts (in radius-1 units) with two centres closer than one diameter."""
    tree = cKDTree(pos)
    pairs = tree.query_pairs(2.0 * (1.0 - 1e-9), output_type="ndarray")
    if len(pairs):
        d = np.linalg.norm(pos[pairs[:, 0]] - pos[pairs[:, 1]], axis=1)
        k = int(np.argmin(d))
        i, j = pairs[k]
        args = ", ".join(f"{k_}={v!r}" for k_, v in geometry_args.items())
        raise ParameterError(
            f"{builder}: {args} puts subunits {i} and {j} {d[k]:.6g} radii apart, less than one "
            f"diameter (2): the subunits would overlap; enlarge the spacing"
        )


# ---------------------------------------------------------------------------- assembly
def _lattice_bonds(pos, spacing):
    """Every pair within spacing*sqrt(3): a fully cross-braced simple-cubic spaceframe."""
    pairs = cKDTree(pos).query_pairs(spacing * _LATTICE_CUTOFF, output_type="ndarray")
    pairs = np.sort(pairs, axis=1)
    return pairs[np.lexsort((pairs[:, 1], pairs[:, 0]))]


def _finish(name, args, pos, bonds, E, G, *, radius, mass, kind, ref, aspect_ratio,
            bond_E=None, angles=None, bending_E=None, extra=None):
    pos = np.asarray(pos, float)
    pos = (pos - pos.mean(axis=0)) * radius
    bonds = np.asarray(bonds, np.int64).reshape(-1, 2)
    # Every design here stays within the primitive-file limit (eq. 5.1); keep it that way.
    most = np.bincount(bonds.ravel(), minlength=len(pos)).max() if len(bonds) else 0
    if most > MAX_BONDS:
        raise ParameterError(f"{name}: a subunit has {most} bonds, more than {MAX_BONDS}")
    metadata = {"builder": name, "arguments": dict(args)}
    if extra:
        metadata.update(extra)
    return Species(
        name=name,
        positions=pos,
        bonds=bonds,
        E=np.full(len(bonds), E) if bond_E is None else bond_E,
        G=np.full(len(bonds), G),
        angles=angles,
        bending_E=bending_E,
        radius=radius,
        mass=mass,
        orientation_kind=kind,
        orientation_ref=tuple(int(i) for i in ref),
        aspect_ratio=aspect_ratio,
        metadata=metadata,
    )


def _z_pair(pos, candidates=None):
    """Two subunits on one line parallel to z, at the bottom and the top of the body.

    Used as the body-fixed reference of near-isotropic particles, whose gyration tensor has no
    distinct principal axis; the subunit nearest the z axis is taken so the pair is central.
    """
    idx = np.arange(len(pos)) if candidates is None else np.asarray(candidates)
    p = pos[idx]
    bottom = idx[np.isclose(p[:, 2], p[:, 2].min())]
    top = {tuple(np.round(pos[i, :2], 9)): i for i in idx[np.isclose(p[:, 2], p[:, 2].max())]}
    bottom = sorted(bottom, key=lambda i: (np.hypot(*pos[i, :2]), pos[i, 0], pos[i, 1]))
    for b in bottom:
        t = top.get(tuple(np.round(pos[b, :2], 9)))
        if t is not None:
            return int(b), int(t)
    raise ParameterError("no subunit pair along z")  # unreachable for the symmetric bodies here


def equal_area_aspect_ratio(length, side):
    """Aspect ratio L / d_eq of a square-section rod, with d_eq the diameter of the circle of
    equal area, d_eq = 2 side / sqrt(pi) (thesis section 5.3.1)."""
    return float(length) / (2.0 * float(side) / math.sqrt(math.pi))


# ---------------------------------------------------------------------------- rods
def _stacked_squares(levels, side, level_height, twist):
    """Level k: a square of side ``side`` at z = k*level_height, turned by k*twist (radians)."""
    r = side / math.sqrt(2.0)
    pos, bonds = [], []
    for k in range(levels):
        for c in range(4):
            phi = math.pi / 4 + c * math.pi / 2 + k * twist
            pos.append((r * math.cos(phi), r * math.sin(phi), k * level_height))
    for k in range(levels):
        lvl = range(4 * k, 4 * k + 4)
        bonds += list(itertools.combinations(lvl, 2))  # 4 sides + 2 diagonals
        if k + 1 < levels:
            bonds += [(i, j) for i in lvl for j in range(4 * k + 4, 4 * k + 8)]
    return np.array(pos), np.array(bonds)


def square_rod(*, levels: int = 40, side: float = 6.0, level_height: float = 6.0,
               E: float = 8000.0, G: float = 8000.0, mass: float = 1.0,
               radius: float = 1.0) -> Species:
    """The square-section rod of the Jeffery-orbit study (thesis Fig. 5.7, Table 5.2).

    Level k = 0..levels-1 lies at z = k*level_height with a subunit at each corner
    (+-side/2, +-side/2). Each subunit is bonded to the other three of its level (4 sides and
    2 diagonals) and to all four subunits of each neighbouring level, so a rod has
    4*levels subunits and 6*levels + 16*(levels - 1) bonds; the frame is rigid.

    Parameters
    ----------
    levels : int
        Number of square levels (>= 2). Table 5.2 uses 2..180.
    side : float
        Side of the square between subunit centres, in radii (thesis: 6).
    level_height : float
        Distance between levels, in radii (thesis: 6).
    E, G : float
        Bond moduli E_sim, G_sim (thesis: 8000, "rigid").
    mass, radius : float
        Subunit mass m and radius a; positions are scaled by ``radius``.

    Returns
    -------
    Species
        Long axis along +z (orientation "axis", from level 0 towards the last level).
        ``aspect_ratio`` = L / d_eq with L = levels*level_height and the equal-area diameter
        d_eq = 2 side / sqrt(pi), which reproduces Table 5.2 (40 levels: 35.4). With 2 levels
        and side = level_height the body is a cube, whose gyration tensor is isotropic, so the
        "axis" orientation is not fixed by the geometry.
    """
    args = dict(locals())
    b = "square_rod"
    levels = _int(b, "levels", levels, 2)
    side = _real(b, "side", side, 0.0)
    level_height = _real(b, "level_height", level_height, 0.0)
    E, G, mass, radius = _common(b, E, G, mass, radius)
    pos, bonds = _stacked_squares(levels, side, level_height, 0.0)
    _check_no_overlap(b, pos, {"side": side, "level_height": level_height})
    return _finish(b, args, pos, bonds, E, G, radius=radius, mass=mass, kind="axis",
                   ref=(0, len(pos) - 1),
                   aspect_ratio=equal_area_aspect_ratio(levels * level_height, side))


def twisted_rod(*, levels: int = 21, side: float = 3.0, level_height: float = 3.0,
                twist_deg: float = 45.0, E: float = 8000.0, G: float = 8000.0,
                mass: float = 1.0, radius: float = 1.0) -> Species:
    """The rod whose square levels are turned about its axis (thesis Figs. 5.15 and 6.1).

    As :func:`square_rod`, but level k is turned by k*twist_deg about z. For a square a 45
    degree turn per level is the same as turning every second level by 45 degrees (Fig. 5.15):
    the packing is denser and the diagonal bracing bends more like a cylinder than a cuboid.
    The defaults are the 84-subunit rod of Fig. 6.1 (side 3, level height 3).

    Parameters
    ----------
    levels : int
        Number of square levels (>= 2); 21 gives the 84 subunits of Fig. 6.1.
    side : float
        Side of each square between subunit centres, in radii.
    level_height : float
        Distance between levels, in radii.
    twist_deg : float
        Turn of each level relative to the one below, in degrees.
    E, G : float
        Bond moduli E_sim, G_sim (chapter 6: 8000 rigid, 400 flexible).
    mass, radius : float
        Subunit mass m and radius a; positions are scaled by ``radius``.

    Returns
    -------
    Species
        Long axis along +z (orientation "axis"). ``aspect_ratio`` is the equal-area value
        L / d_eq, d_eq = 2 side / sqrt(pi), with L = (levels - 1)*level_height, the length
        between the end levels. Section 6.3.1 counts the 20 gaps of the 84-subunit rod as its
        "20 levels" and quotes a_r = 17.72, which this reproduces; note that Table 5.2 (and
        :func:`square_rod`) counts L = levels*level_height instead.
    """
    args = dict(locals())
    b = "twisted_rod"
    levels = _int(b, "levels", levels, 2)
    side = _real(b, "side", side, 0.0)
    level_height = _real(b, "level_height", level_height, 0.0)
    twist_deg = _real(b, "twist_deg", twist_deg)
    E, G, mass, radius = _common(b, E, G, mass, radius)
    pos, bonds = _stacked_squares(levels, side, level_height, math.radians(twist_deg))
    _check_no_overlap(b, pos, {"side": side, "level_height": level_height, "twist_deg": twist_deg})
    return _finish(b, args, pos, bonds, E, G, radius=radius, mass=mass, kind="axis",
                   ref=(0, len(pos) - 1),
                   aspect_ratio=equal_area_aspect_ratio((levels - 1) * level_height, side))


# ---------------------------------------------------------------------------- plates
def _second_row_bonds(ijk):
    """Pairs two pitches apart along a lattice row (x or y), in one layer or adjacent layers."""
    index = {tuple(v): n for n, v in enumerate(ijk)}
    pairs = []
    for n, (i, j, k) in enumerate(ijk):
        for di, dj in ((2, 0), (0, 2)):
            for dk in (-1, 0, 1):
                m = index.get((i + di, j + dj, k + dk))
                if m is not None:
                    pairs.append((min(n, m), max(n, m)))
    return np.array(pairs, dtype=np.int64).reshape(-1, 2)


def _plate(b, args, nx, ny, layers, spacing, E, G, mass, radius, aspect, bracing):
    if bracing not in (1, 2):
        raise ParameterError(f"{b}: bracing={bracing!r} is invalid; bracing must be 1 or 2")
    nx = _int(b, "nx", nx, 2)
    ny = _int(b, "ny", ny, 2)
    # One layer is flat, hence floppy out of plane with extension-only bonds.
    layers = _int(b, "layers", layers, 2)
    if bracing == 2 and layers > 2:
        raise ParameterError(f"{b}: bracing=2 with layers={layers} would give a subunit 38 bonds, more than the "
                         "30 of the primitive format; use bracing = 1 for plates of more than two layers")
    spacing = _real(b, "spacing", spacing, 0.0)
    E, G, mass, radius = _common(b, E, G, mass, radius)
    k, j, i = np.meshgrid(np.arange(layers), np.arange(ny), np.arange(nx), indexing="ij")
    pos = spacing * np.stack([i, j, k], axis=-1).reshape(-1, 3).astype(float)
    _check_no_overlap(b, pos, {"spacing": spacing})
    bonds = _lattice_bonds(pos, spacing)
    if bracing == 2:
        ijk = np.stack([i, j, k], axis=-1).reshape(-1, 3)
        bonds = np.concatenate([bonds, _second_row_bonds(ijk)])
    # Corners (0,0), (nx-1,0), (0,ny-1) of the bottom layer: (b - a) x (c - a) is +z.
    ref = (0, nx - 1, (ny - 1) * nx)
    ar = (layers - 1) / (max(nx, ny) - 1) if aspect else None
    return _finish(b, args, pos, bonds, E, G, radius=radius, mass=mass, kind="normal", ref=ref,
                   aspect_ratio=ar)


def plate(*, nx: int = 10, ny: int = 10, layers: int = 2, spacing: float = 2.0,
          E: float = 5000.0, G: float = 5000.0, mass: float = 1.0,
          radius: float = 1.0, bracing: int = 2) -> Species:
    """The square plate of thesis Fig. 5.17 (left): a cross-braced simple-cubic slab.

    nx*ny*layers subunits on a simple-cubic lattice of pitch ``spacing`` (2: touching), edges
    along x and y, normal along z. ``bracing = 1``: every pair within spacing*sqrt(3) is bonded
    (nearest, face-diagonal and body-diagonal neighbours), a cross-braced, rigid spaceframe.
    ``bracing = 2`` (default) adds the pairs two pitches apart along the x and y rows, in the
    same layer and across adjacent layers: 25 bonds per interior subunit of a two-layer plate,
    within the thesis's 30 (eq. 5.1). The thesis does not give its plate's bond pattern; with
    ``bracing = 1`` the elastic 10 x 10 x 2 plate at E = 5000, eta = 10 is soft enough in bending
    that its orbit constant drifts about 8 % in two orbits, with ``bracing = 2`` under 5 %
    (``docs/validation/plate.md``). Plates of more than two layers need ``bracing = 1`` to stay
    within 30 bonds.

    Parameters
    ----------
    nx, ny : int
        Subunits along x and y (>= 2). Thesis: 10 x 10.
    layers : int
        Subunits through the thickness (>= 2; one layer would be flat and floppy). Thesis: 2.
    spacing : float
        Lattice pitch between centres, in radii (>= 2).
    E, G : float
        Bond moduli E_sim, G_sim (thesis: 5000).
    mass, radius : float
        Subunit mass m and radius a; positions are scaled by ``radius``.
    bracing : int
        1 (nearest shells) or 2 (also second neighbours along the rows), see above.

    Returns
    -------
    Species
        Orientation "normal" pointing to +z (the plate's axis of revolution n, Fig. 5.18).
        ``aspect_ratio`` = (layers - 1)/(max(nx, ny) - 1), thickness over width between
        centres: 1/9 for the 200-subunit 10 x 10 x 2 plate.
    """
    args = dict(locals())
    return _plate("plate", args, nx, ny, layers, spacing, E, G, mass, radius, aspect=True, bracing=bracing)


def rectangle(*, nx: int = 10, ny: int = 5, layers: int = 2, spacing: float = 2.0,
              E: float = 5000.0, G: float = 5000.0, mass: float = 1.0,
              radius: float = 1.0, bracing: int = 2) -> Species:
    """The rectangular plate of thesis Fig. 5.17 (right): :func:`plate` with 10 x 5 x 2.

    Parameters are those of :func:`plate`. The particle is not axisymmetric, so
    ``aspect_ratio`` is None; the orientation is the plate normal (+z).
    """
    args = dict(locals())
    return _plate("rectangle", args, nx, ny, layers, spacing, E, G, mass, radius, aspect=False,
                  bracing=bracing)


# ---------------------------------------------------------------------------- torus
def torus(*, sections: int = 12, section_radius: float = 4.0, revolution_ratio: float = 2.0,
          E: float = 2000.0, G: float = 2000.0, mass: float = 1.0,
          radius: float = 1.0) -> Species:
    """The torus of thesis Fig. 5.1 (84 subunits with the defaults).

    A hexagonal cross-section of 7 subunits (a centre and 6 on a hexagon of circumradius
    ``section_radius``, in the plane of the radial direction and z, one vertex pointing
    outwards) is swept around the z axis at 360/sections degree steps, at the revolution radius
    R = revolution_ratio*section_radius. Bonds: in each section the 6 spokes and the 6 rim
    edges; between consecutive sections (cyclic) each subunit to its counterpart and to the
    counterpart's neighbours in its section (cross bracing): a rim subunit to the two rim
    neighbours and the centre of its counterpart, the centre to all 6 rim subunits of the
    neighbouring sections. That is 43*sections bonds (at most 20 per subunit) and an
    infinitesimally rigid frame. Bracing only the rims is not enough: the spokes all lie in
    their section's plane, so the ring of centres could turn about z against the rims with no
    first-order change of any bond length (a zero-stiffness mode).

    Parameters
    ----------
    sections : int
        Number of cross-sections (>= 3; thesis 12, at 30 degrees).
    section_radius : float
        Circumradius of the hexagon, in radii. With 4 and the defaults, subunits of the inner
        ring are 2.07 apart from their neighbours in the next section, so none overlap.
    revolution_ratio : float
        R / section_radius (> 1; thesis 2).
    E, G : float
        Bond moduli E_sim, G_sim (thesis: 2000).
    mass, radius : float
        Subunit mass m and radius a; positions are scaled by ``radius``.

    Returns
    -------
    Species
        Orientation "normal": the axis of revolution, +z. ``aspect_ratio`` None.
    """
    args = dict(locals())
    b = "torus"
    sections = _int(b, "sections", sections, 3)
    a = _real(b, "section_radius", section_radius, 0.0)
    ratio = _real(b, "revolution_ratio", revolution_ratio, 1.0)
    E, G, mass, radius = _common(b, E, G, mass, radius)
    R = ratio * a
    theta = np.radians(60.0 * np.arange(6))
    pos = []
    for s in range(sections):
        psi = 2.0 * math.pi * s / sections
        e_r = np.array([math.cos(psi), math.sin(psi), 0.0])
        c = R * e_r
        pos.append(c)
        pos += [c + a * (math.cos(t) * e_r + math.sin(t) * np.array([0.0, 0.0, 1.0])) for t in theta]
    pos = np.array(pos)
    _check_no_overlap(b, pos, {"sections": sections, "section_radius": a,
                               "revolution_ratio": ratio})
    node = lambda s, j: 7 * (s % sections) + j  # noqa: E731 (j = 0 centre, 1..6 rim)
    rim = lambda s, j: node(s, 1 + j % 6)  # noqa: E731
    bonds = []
    for s in range(sections):
        bonds += [(node(s, 0), rim(s, j)) for j in range(6)]
        bonds += [(rim(s, j), rim(s, j + 1)) for j in range(6)]
        bonds.append((node(s, 0), node(s + 1, 0)))
        for j in range(6):
            bonds += [(rim(s, j), rim(s + 1, j)), (rim(s, j), rim(s + 1, j - 1)),
                      (rim(s, j), rim(s + 1, j + 1))]
            # Without these the spokes, all in their section's plane, leave the ring of
            # centres free to first order to turn about z against the rims.
            bonds += [(node(s, 0), rim(s + 1, j)), (rim(s, j), node(s + 1, 0))]
    # Centres a third of a turn apart, counter-clockwise seen from +z: the normal is +z.
    ref = (node(0, 0), node(sections // 3, 0), node(2 * sections // 3, 0))
    return _finish(b, args, pos, bonds, E, G, radius=radius, mass=mass, kind="normal", ref=ref,
                   aspect_ratio=None)


# ---------------------------------------------------------------------------- balls
def small_ball(*, spacing: float = 2.0, E: float = 5000.0, G: float = 5000.0,
               mass: float = 1.0, radius: float = 1.0) -> Species:
    """The small ball of thesis Fig. 5.28: a 7-subunit body-centred diamond.

    A centre subunit and 6 at +-spacing on the x, y and z axes; bonds from the centre to all
    6 and the 12 edges of the octahedron (18 bonds, rigid).

    Parameters
    ----------
    spacing : float
        Centre-to-vertex distance, in radii (>= 2).
    E, G : float
        Bond moduli E_sim, G_sim.
    mass, radius : float
        Subunit mass m and radius a; positions are scaled by ``radius``.

    Returns
    -------
    Species
        The gyration tensor is isotropic, so the orientation is the body-fixed "end_to_end"
        vector from the -z vertex (subunit 5) to the +z vertex (subunit 6), along +z; it is
        for bookkeeping (spin tracking). ``aspect_ratio`` 1.
    """
    args = dict(locals())
    b = "small_ball"
    spacing = _real(b, "spacing", spacing, 0.0)
    E, G, mass, radius = _common(b, E, G, mass, radius)
    axes = np.eye(3)
    pos = np.vstack([np.zeros(3)] + [sgn * spacing * axes[k] for k in range(3) for sgn in (-1, 1)])
    _check_no_overlap(b, pos, {"spacing": spacing})
    bonds = [(0, i) for i in range(1, 7)]
    # Octahedron edges: every pair of vertices that are not opposite.
    bonds += [(i, j) for i, j in itertools.combinations(range(1, 7), 2) if (i - 1) // 2 != (j - 1) // 2]
    return _finish(b, args, pos, bonds, E, G, radius=radius, mass=mass, kind="end_to_end",
                   ref=(5, 6), aspect_ratio=1.0)


def _superball_lattice(target, spacing, p):
    """Simple-cubic points inside |x|^p + |y|^p + |z|^p <= R^p with the count nearest target.

    Both cubic-symmetric lattices are tried, one with a point at the centre and one shifted by
    half a pitch; R takes each distinct value of the points' p-norm. Ties go to the centred one.
    """
    m = int(math.ceil((6.0 * target) ** (1.0 / 3.0) / 2.0)) + 2  # box holds even an octahedron
    best = None
    for offset in (0.0, 0.5):
        i = np.arange(-m, m + 1) + offset
        g = spacing * np.stack(np.meshgrid(i, i, i, indexing="ij"), axis=-1).reshape(-1, 3)
        rho = np.sum(np.abs(g / spacing) ** p, axis=1) ** (1.0 / p)
        order = np.argsort(rho, kind="stable")
        rs = rho[order]
        # A shell must end where the p-norm jumps, and lie inside the box (no truncation).
        ends = np.nonzero(np.diff(rs) > 1e-9)[0] + 1
        ends = ends[rs[ends - 1] < m]
        k = ends[np.argmin(np.abs(ends - target))]
        R = 0.5 * (rs[k - 1] + rs[k]) * spacing
        cand = (abs(int(k) - target), offset, g[np.sort(order[:k])], R)
        if best is None or cand[0] < best[0]:
            best = cand
    return best[1], best[2], best[3]


def big_ball(*, target: int = 514, spacing: float = 2.0, exponent: float = 4.0,
             E: float = 5000.0, G: float = 5000.0, mass: float = 1.0,
             radius: float = 1.0) -> Species:
    """The big ball of thesis Fig. 5.29: a "rounded cube" of about 514 subunits.

    The simple-cubic lattice points (pitch ``spacing``) inside the superellipsoid
    |x|^p + |y|^p + |z|^p <= R^p, p = ``exponent``; R and the lattice (a point at the centre,
    or shifted by half a pitch) are chosen to make the count as close as possible to
    ``target``. With the defaults this gives 517 subunits (centred lattice, R = 8.57), 0.6 %
    above the thesis's 514, which the cubic symmetry of the lattice cannot hit exactly. Bonds
    as for :func:`plate`: every pair within spacing*sqrt(3) (cross-braced, rigid).

    Parameters
    ----------
    target : int
        Wanted number of subunits (>= 7).
    spacing : float
        Lattice pitch, in radii (>= 2).
    exponent : float
        Superellipsoid exponent p (>= 1): 2 a sphere, large values a cube.
    E, G : float
        Bond moduli E_sim, G_sim.
    mass, radius : float
        Subunit mass m and radius a; positions are scaled by ``radius``.

    Returns
    -------
    Species
        Cubic symmetry makes the gyration tensor isotropic, so the orientation is the
        body-fixed "end_to_end" vector between a bottom and a top subunit on one line parallel
        to z (pointing +z), for bookkeeping. ``aspect_ratio`` 1. ``metadata`` also records the
        chosen ``R`` and lattice ``offset`` (in pitches).
    """
    args = dict(locals())
    b = "big_ball"
    target = _int(b, "target", target, 7)
    spacing = _real(b, "spacing", spacing, 0.0)
    p = _real(b, "exponent", exponent, 1.0, lo_open=False)
    E, G, mass, radius = _common(b, E, G, mass, radius)
    offset, pos, R = _superball_lattice(target, spacing, p)
    _check_no_overlap(b, pos, {"spacing": spacing})
    bonds = _lattice_bonds(pos, spacing)
    return _finish(b, args, pos, bonds, E, G, radius=radius, mass=mass, kind="end_to_end",
                   ref=_z_pair(pos), aspect_ratio=1.0,
                   extra={"R": float(R * radius), "offset": offset})


def pompom(*, core: int = 3, arms: int = 8, arm_length: int = 8, spacing: float = 2.0,
           E: float = 2000.0, G: float = 2000.0, arm_E: float = 2000.0, mass: float = 1.0,
           radius: float = 1.0) -> Species:
    """The limp pom-pom of thesis Fig. 5.30: a rigid cubic core with limp chains at its corners.

    A core x core x core simple-cubic lattice (pitch ``spacing``, cross-braced as the
    :func:`plate`, moduli E and G) with a chain of ``arm_length`` subunits leaving each of the
    first ``arms`` core corners outwards along the body diagonal. A chain is bonded only along
    its length (modulus arm_E, shear modulus G) and has no bending terms, so the arms are
    nearly inextensible but free to bend, like the Hinch thread (section 5.3.5): the particle
    as a whole is deliberately not rigid.

    Parameters
    ----------
    core : int
        Core lattice points per edge (>= 2).
    arms : int
        Number of arms, 1..8; corners are taken in the order of
        ``itertools.product((-1, 1), repeat=3)`` applied to (x, y, z).
    arm_length : int
        Subunits per arm (>= 1).
    spacing : float
        Core pitch and arm bond length, in radii (>= 2).
    E, G : float
        Core bond moduli E_sim, G_sim (thesis: 2000).
    arm_E : float
        Extensional modulus of the arm bonds.
    mass, radius : float
        Subunit mass m and radius a; positions are scaled by ``radius``.

    Returns
    -------
    Species
        Subunits 0..core^3-1 are the core, then the arms in order, each from the corner
        outwards. The orientation is the body-fixed "end_to_end" vector between a bottom and a
        top core subunit on one line parallel to z (+z): the arms move, the core does not.
        ``aspect_ratio`` None.
    """
    args = dict(locals())
    b = "pompom"
    core = _int(b, "core", core, 2)
    arms = _int(b, "arms", arms, 1, 8)
    arm_length = _int(b, "arm_length", arm_length, 1)
    spacing = _real(b, "spacing", spacing, 0.0)
    E, G, mass, radius = _common(b, E, G, mass, radius)
    arm_E = _real(b, "arm_E", arm_E, 0.0)
    i = (np.arange(core) - (core - 1) / 2.0) * spacing
    pos_core = np.stack(np.meshgrid(i, i, i, indexing="ij"), axis=-1).reshape(-1, 3)
    bonds = [tuple(p) for p in _lattice_bonds(pos_core, spacing)]
    bond_E = [E] * len(bonds)
    pos = list(pos_core)
    half = (core - 1) / 2.0 * spacing
    for signs in list(itertools.product((-1.0, 1.0), repeat=3))[:arms]:
        corner = half * np.array(signs)
        prev = int(np.argmin(np.linalg.norm(pos_core - corner, axis=1)))
        step = spacing * np.array(signs) / math.sqrt(3.0)
        for k in range(1, arm_length + 1):
            pos.append(corner + k * step)
            bonds.append((prev, len(pos) - 1))
            bond_E.append(arm_E)
            prev = len(pos) - 1
    pos = np.array(pos)
    _check_no_overlap(b, pos, {"core": core, "spacing": spacing})
    return _finish(b, args, pos, bonds, E, G, radius=radius, mass=mass, kind="end_to_end",
                   ref=_z_pair(pos, np.arange(core**3)), aspect_ratio=None,
                   bond_E=np.array(bond_E))


# ---------------------------------------------------------------------------- chains
def _sine_chain(n, spacing, amplitude, facing):
    """n centres on x = facing*A*sin(2 pi y / L_y), one full period, consecutive chords = spacing.

    The period L_y is found so that n - 1 equal chords, stepped from y = 0, end exactly at
    y = L_y (both ends on the x = 0 axis).
    """
    A = facing * amplitude

    def walk(Ly):
        k = 2.0 * math.pi / Ly
        ys = [0.0]
        for _ in range(n - 1):
            y0 = ys[-1]
            x0 = A * math.sin(k * y0)
            dist = lambda y: math.hypot(y - y0, A * math.sin(k * y) - x0) - spacing  # noqa: E731
            # The chord from y0 reaches `spacing` no later than y0 + spacing; take the first
            # crossing so the chain follows the curve instead of jumping along it.
            grid = np.linspace(y0, y0 + spacing, 65)
            vals = np.hypot(grid - y0, A * np.sin(k * grid) - x0) - spacing
            j = int(np.argmax(vals[1:] >= 0.0))
            ys.append(brentq(dist, grid[j], grid[j + 1], xtol=1e-15, rtol=4 * np.finfo(float).eps)
                      if vals[j + 1] > 0.0 else grid[j + 1])
        return np.array(ys)

    L = (n - 1) * spacing
    g = lambda Ly: walk(Ly)[-1] - Ly  # noqa: E731 (< 0 for the straight span, > 0 when squeezed)
    hi = L
    lo = L
    for _ in range(60):
        lo *= 0.8
        if g(lo) > 0.0:
            break
    else:
        return None
    Ly = brentq(g, lo, hi, xtol=1e-14, rtol=4 * np.finfo(float).eps)
    ys = walk(Ly)
    xs = A * np.sin(2.0 * math.pi * ys / Ly)
    return np.column_stack([xs, ys, np.zeros(n)])


def _arc_chain(n, spacing, curvature, facing):
    """n centres on a circular arc in the xy plane, chord along y, bowing towards facing*x.

    Every joint turns by curvature/(n - 2), so the first and last bonds differ by
    ``curvature`` (radians): the thesis's theta_fibre = sum of the joint angles (section 4.3.3).
    """
    if n < 3:
        return np.column_stack([np.zeros(n), spacing * np.arange(n), np.zeros(n)])
    phi = curvature / (n - 2)
    beta = (np.arange(n - 1) - (n - 2) / 2.0) * phi
    # Bonds lean towards +facing*x first and turn back: the middle bulges to +facing*x.
    steps = spacing * np.column_stack([-facing * np.sin(beta), np.cos(beta), np.zeros(n - 1)])
    return np.vstack([np.zeros(3), np.cumsum(steps, axis=0)])


def chain(*, n: int = 16, spacing: float = 2.0, shape: str = "straight", amplitude: float = 0.0,
          curvature_deg: float = 0.0, facing: int = 1, bending: bool = True,
          E: float = 5000.0, G: float = 0.0, bending_E: float | None = None,
          mass: float = 1.0, radius: float = 1.0) -> Species:
    """A chain of spheres: the fibre of Part II (chapters 3-4) and the Hinch thread (5.3.2).

    Consecutive subunits are bonded (modulus E). With ``bending`` every interior subunit i
    carries a bending triplet (i-1, i, i+1) of modulus ``bending_E`` (eq. 5.9b, 5.11) whose rest
    angle is the built geometry's, so curved chains keep their curvature.

    Shapes
    ------
    "straight"
        Along +z.
    "sine"
        The S-shaped thread of Hinch's scenario (Figs. 3.17, 5.14), lying across the shear
        gradient along y in the xy plane: x = facing*amplitude*sin(2 pi s / L_y), s = 0..L_y
        from the first subunit, over one full period. Consecutive centres are exactly
        ``spacing`` apart (equal chords along the curve; L_y is solved for), so the bonds start
        at rest length ``spacing`` and both ends lie on the y axis. facing = +1 draws an "S"
        (the upper half bulges to -x, against the flow there: the thesis's "right facing"),
        -1 a reversed S ("left facing"). ``amplitude`` 0 means the default (n - 1)*spacing/8,
        an eighth of the contour length, a clearly visible S.
    "arc"
        A circular arc in the xy plane, chord along y, bowing towards +x for facing = +1 and
        -x for -1. Every joint turns by the same angle, the first and last bonds differing by
        ``curvature_deg`` (the thesis's end-to-end curvature theta_fibre, section 4.3.3);
        0 is straight (along y).

    Parameters
    ----------
    n : int
        Number of subunits (>= 2; >= 4 for "sine", >= 3 for a curved "arc").
    spacing : float
        Distance between consecutive centres, in radii (>= 2; 2 is touching).
    shape : {"straight", "sine", "arc"}
        See above.
    amplitude : float
        Sine amplitude in radii (>= 0, only for "sine"; 0 picks the default).
    curvature_deg : float
        Total turning angle of the arc in degrees, 0 <= angle < 360 (only for "arc").
    facing : int
        +1 or -1, the side the sine or arc bulges to (see above).
    bending : bool
        Add bending triplets (False: a limp thread, as Hinch's).
    E, G : float
        Bond moduli E_sim, G_sim.
    bending_E : float or None
        Bending modulus E_b of the triplets; None means E. Only with ``bending``.
    mass, radius : float
        Subunit mass m and radius a; positions are scaled by ``radius``.

    Returns
    -------
    Species
        Orientation "end_to_end" from subunit 0 to subunit n-1 (+z when straight, +y for
        "sine" and "arc"). ``aspect_ratio`` = n (length 2na over diameter 2a) when the chain is
        straight, else None.
    """
    args = dict(locals())
    b = "chain"
    shapes = ("straight", "sine", "arc")
    if shape not in shapes:
        _fail(b, "shape", shape, f"one of {shapes}")
    n = _int(b, "n", n, {"straight": 2, "sine": 4, "arc": 2}[shape])
    spacing = _real(b, "spacing", spacing, 0.0)
    amplitude = _real(b, "amplitude", amplitude, 0.0, lo_open=False)
    curvature_deg = _real(b, "curvature_deg", curvature_deg, 0.0, lo_open=False, hi=360.0)
    if isinstance(facing, bool) or facing not in (1, -1):
        _fail(b, "facing", facing, "+1 or -1")
    facing = int(facing)
    if not isinstance(bending, (bool, np.bool_)):
        _fail(b, "bending", bending, "True or False")
    E, G, mass, radius = _common(b, E, G, mass, radius)
    if bending_E is not None:
        if not bending:
            _fail(b, "bending_E", bending_E, "None when bending is False")
        bending_E = _real(b, "bending_E", bending_E, 0.0, lo_open=False)
    if amplitude and shape != "sine":
        _fail(b, "amplitude", amplitude, f"0 for shape={shape!r} (it only shapes a 'sine')")
    if curvature_deg and shape != "arc":
        _fail(b, "curvature_deg", curvature_deg, f"0 for shape={shape!r} (it only bends an 'arc')")
    if shape == "arc" and curvature_deg and n < 3:
        _fail(b, "n", n, ">= 3 for a curved arc (two subunits have no joint to bend)")

    extra = None
    straight = shape == "straight" or (shape == "arc" and curvature_deg == 0.0)
    if shape == "straight":
        pos = np.column_stack([np.zeros(n), np.zeros(n), spacing * np.arange(n)])
    elif shape == "arc":
        pos = _arc_chain(n, spacing, math.radians(curvature_deg), facing)
    else:
        amp = amplitude or (n - 1) * spacing / 8.0
        # One period spans at least 4 amplitudes of x travel, which the contour must cover.
        if 4.0 * amp >= (n - 1) * spacing:
            _fail(b, "amplitude", amplitude, f"< (n - 1)*spacing/4 = {(n - 1) * spacing / 4:g}")
        pos = _sine_chain(n, spacing, amp, facing)
        if pos is None:
            _fail(b, "amplitude", amplitude, "small enough for one period to fit the chain")
        extra = {"amplitude_used": amp * radius}
    _check_no_overlap(b, pos, {"n": n, "spacing": spacing, "shape": shape,
                               "amplitude": amplitude, "curvature_deg": curvature_deg})
    bonds = np.column_stack([np.arange(n - 1), np.arange(1, n)])
    angles = bE = None
    if bending and n >= 3:
        angles = np.column_stack([np.arange(n - 2), np.arange(1, n - 1), np.arange(2, n)])
        bE = np.full(n - 2, E if bending_E is None else bending_E)
    return _finish(b, args, pos, bonds, E, G, radius=radius, mass=mass, kind="end_to_end",
                   ref=(0, n - 1), aspect_ratio=float(n) if straight else None,
                   angles=angles, bending_E=bE, extra=extra)


# ---------------------------------------------------------------------------- spheres
def sphere(*, mass: float = 1.0, radius: float = 1.0) -> Species:
    """A single sphere: a particle of one subunit, centred at the origin.

    A rigid sphere in Stokes flow translates with the local fluid velocity and spins with its
    vorticity (Jeffery's equation with aspect ratio 1): with the subunit's point drag it is a
    tracer of the flow, and with lubrication it squeezes against its neighbours (thesis 5.2.3,
    eq. 5.5). It has no bonds and no orientation (``orientation_kind`` "none": its orientation
    and orbit constant are reported as NaN).

    Parameters
    ----------
    mass : float
        Subunit mass m (> 0; the inertial schemes only).
    radius : float
        Sphere radius a (> 0), in the unit of length (1: the subunit radius).

    Returns
    -------
    Species
        One subunit at the origin, ``aspect_ratio`` 1.
    """
    args = dict(locals())
    b = "sphere"
    mass = _real(b, "mass", mass, 0.0)
    radius = _real(b, "radius", radius, 0.0)
    return _finish(b, args, np.zeros((1, 3)), np.zeros((0, 2), np.int64), 1.0, 0.0, radius=radius, mass=mass,
                   kind="none", ref=(), aspect_ratio=1.0)


# ---------------------------------------------------------------------------- registry
#: Builder name -> function, for scenario files and the command line.
BUILDERS = {
    "square_rod": square_rod,
    "twisted_rod": twisted_rod,
    "plate": plate,
    "rectangle": rectangle,
    "torus": torus,
    "small_ball": small_ball,
    "big_ball": big_ball,
    "pompom": pompom,
    "chain": chain,
    "sphere": sphere,
}


def build(name: str, **arguments) -> Species:
    """Build the species ``name`` of :data:`BUILDERS` with keyword ``arguments``.

    Unknown names or argument keys raise ``ValueError`` listing the valid ones.
    """
    if name not in BUILDERS:
        raise ParameterError(f"unknown builder {name!r}; known builders: {', '.join(BUILDERS)}")
    fn = BUILDERS[name]
    known = inspect.signature(fn).parameters
    unknown = sorted(set(arguments) - set(known))
    if unknown:
        raise ParameterError(f"{name}: unknown argument(s) {', '.join(unknown)}; "
                         f"valid: {', '.join(known)}")
    return fn(**arguments)
