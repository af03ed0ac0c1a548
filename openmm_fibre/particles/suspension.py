"""Suspensions: many copies of one particle species, placed at random in a periodic cell.

Volume fraction
---------------
The thesis counts the subunit spheres (section 3.3.5, Figs. 3.13 and 3.18-3.22): the volume of a
particle is

    V_p = sum_i 4/3 pi a_i^3      (over its subunits i, radius a_i),

and the volume fraction of a cell of edges (L_x, L_y, L_z) holding particles p is

    phi = sum_p V_p / (L_x L_y L_z).

Sixteen unit spheres in a cube of side 33.8 give phi = 0.001736 per fibre, so NF = 46 fibres
make phi = 0.0798 and NF = 90 make 0.156, the pairs the thesis quotes (section 3.5.2). Subunits
that overlap inside one particle (spacing below 2a) are still counted whole, as there.

Placement
---------
:func:`random_suspension` uses sequential random insertion: each trial copy gets a uniformly
random rotation (Haar measure on SO(3), from a uniformly random unit quaternion) about its
centroid and a uniformly random centroid in [0, L)^3, and is kept when every one of its
subunits is at least a_i + a_j + margin (centre to centre; 2a + margin, as a Species has one
radius) from every subunit of the particles already placed, measured with the minimum-image
convention. The returned particles are whole (unwrapped): a particle's centroid lies in the
box, its subunits may stick out of it. Trial orientations are uniform; the accepted ones are
too, up to the excluded-volume correlations that appear as the packing approaches its jamming
limit.

Limits
------
* phi <= :data:`MAX_VOLUME_FRACTION` = 0.64, the random close packing of spheres.
* A particle must not reach its own periodic image in any orientation: its extent, the largest
  subunit-centre distance + 2a + margin, must not exceed the smallest box edge. (A particle
  longer than half the box is allowed: the thesis's cell edge is one fibre length, section
  3.3.5, and the minimum-image overlap test between different particles stays exact.)
* Sequential insertion jams well below 0.64. For the thesis's fibres (16-subunit chains,
  spacing 2, in a cube of side 33.8, margin 0.1) it places NF = 46 (phi 0.0798) in a few
  tens of trials per fibre, but stalls near phi 0.10-0.11 with 10^4 trials per fibre and 0.125
  with 10^5: the NF = 90 (phi 0.156) suspension cannot be made this way. Single spheres stall
  near 0.29 with margin 0.1 (0.34 counted with the margin, towards the 0.38 jamming limit of
  random sequential adsorption of spheres).
* ``placement = "relaxation"`` goes further: insertion in an enlarged, dilute cell, then
  compression to the cell asked for with hard-particle Monte Carlo removing the overlaps
  (:func:`_relax`). It places the thesis's NF = 90 in about half a minute, isotropic (the
  hard-rod ensemble is isotropic below phi ~ 0.21 for these fibres).

All lengths are non-dimensional, in subunit radii (thesis section 5.2.2).
"""

from __future__ import annotations

import math
from numbers import Integral, Real

import numpy as np
from scipy.spatial import cKDTree

from openmm_fibre.errors import SuspensionError
from openmm_fibre.particles.species import Species

__all__ = [
    "SuspensionError",
    "MAX_VOLUME_FRACTION",
    "particle_volume",
    "volume_fraction",
    "random_suspension",
    "random_rotations",
]

#: Hard limit on a requested volume fraction: the random close packing of equal spheres. No
#: random insertion reaches it (sequential insertion of spheres jams near 0.38, of slender
#: fibres far lower), so anything above is refused before any trial is made.
MAX_VOLUME_FRACTION = 0.64

#: Default number of random trials for one particle before the packing is declared impossible.
DEFAULT_MAX_ATTEMPTS = 10_000
#: How :func:`random_suspension` places particles.
PLACEMENTS = ("insertion", "relaxation")
# Relaxation's Monte Carlo steps: translations of this rms size (radii) per component, rotations
# of this rms angle (radians), about the particle's centroid.
_RELAX_STEP = 0.5
_RELAX_TURN = 0.05
# Sweeps of every copy after the overlaps are gone, before the next compression step.
_SETTLE_SWEEPS = 2

# Subunits placed since the bulk KD-tree was built live in a small tree of their own; the bulk
# tree is rebuilt once this many have gathered.
_PENDING_LIMIT = 1024


# ---------------------------------------------------------------------------- volumes
def _radii(species: Species) -> np.ndarray:
    """Radius of every subunit (a Species has one radius; broadcast keeps per-subunit radii)."""
    return np.broadcast_to(np.asarray(species.radius, float), (species.n_subunits,))


def particle_volume(species: Species) -> float:
    """Volume V_p = sum_i 4/3 pi a_i^3 of a particle's subunit spheres (in radii cubed).

    Overlaps between subunits of the same particle are not subtracted (the thesis's count).
    """
    if not isinstance(species, Species):
        raise SuspensionError(f"expected a Species, got {type(species).__name__}")
    return float(np.sum(4.0 / 3.0 * np.pi * _radii(species) ** 3))


def _cell(cell_size) -> np.ndarray:
    try:
        L = np.broadcast_to(np.asarray(cell_size, float), (3,)).copy()
    except (TypeError, ValueError):
        raise SuspensionError(f"cell_size must be 3 box edges (or one for a cube), got {cell_size!r}") from None
    if not np.all(np.isfinite(L)) or np.any(L <= 0):
        raise SuspensionError(f"cell_size edges must be finite and > 0, got {L.tolist()}")
    return L


def volume_fraction(particles, cell_size) -> float:
    """Volume fraction phi = sum_p V_p / (L_x L_y L_z) of particles in a cell.

    Parameters
    ----------
    particles : Species or iterable of Species
        The particles in the cell (their positions are not used).
    cell_size : float or array_like, shape (3,)
        Box edges L_x, L_y, L_z in radii (one number: a cube).

    Returns
    -------
    float
        phi >= 0. On the result of :func:`random_suspension` this is the realised fraction.
    """
    L = _cell(cell_size)
    parts = [particles] if isinstance(particles, Species) else list(particles)
    return float(sum(particle_volume(p) for p in parts) / np.prod(L))


# ---------------------------------------------------------------------------- rotations
def random_rotations(rng: np.random.Generator, n: int) -> np.ndarray:
    """n rotation matrices, uniform on SO(3), from uniformly random unit quaternions.

    A normalised 4-vector of independent normal deviates is uniform on the unit 3-sphere, and
    the quaternion map takes that measure to the Haar measure on rotations.
    """
    q = rng.standard_normal((n, 4))
    q /= np.linalg.norm(q, axis=1, keepdims=True)
    w, x, y, z = q.T
    R = np.empty((n, 3, 3))
    R[:, 0, 0] = 1 - 2 * (y * y + z * z)
    R[:, 0, 1] = 2 * (x * y - w * z)
    R[:, 0, 2] = 2 * (x * z + w * y)
    R[:, 1, 0] = 2 * (x * y + w * z)
    R[:, 1, 1] = 1 - 2 * (x * x + z * z)
    R[:, 1, 2] = 2 * (y * z - w * x)
    R[:, 2, 0] = 2 * (x * z - w * y)
    R[:, 2, 1] = 2 * (y * z + w * x)
    R[:, 2, 2] = 1 - 2 * (x * x + y * y)
    return R


# ---------------------------------------------------------------------------- placement
def _max_pair_distance(r: np.ndarray) -> float:
    """Largest centre-to-centre distance inside one particle, in row blocks to bound memory."""
    best = 0.0
    for s in range(0, len(r), 512):
        d2 = np.sum((r[s:s + 512, None, :] - r[None, :, :]) ** 2, axis=-1)
        best = max(best, float(d2.max()))
    return math.sqrt(best)


def _wrap(x, L):
    w = np.mod(x, L)
    # mod of a tiny negative number can round to L itself, which cKDTree's boxsize refuses.
    return np.where(w >= L, 0.0, w)


def _check_request(count, phi, margin, max_attempts, seed):
    if (count is None) == (phi is None):
        raise SuspensionError("give exactly one of count and volume_fraction, got "
                              + ("both" if count is not None else "neither"))
    if count is not None:
        if not isinstance(count, Integral) or isinstance(count, bool) or count < 1:
            raise SuspensionError(f"count must be an integer >= 1, got {count!r}")
    else:
        if not isinstance(phi, Real) or isinstance(phi, bool) or not math.isfinite(phi) or phi <= 0:
            raise SuspensionError(f"volume_fraction must be a number > 0, got {phi!r}")
        if phi > MAX_VOLUME_FRACTION:
            raise SuspensionError(f"volume_fraction={phi!r} is above {MAX_VOLUME_FRACTION}, the random "
                                  "close packing of spheres, which no random insertion can reach")
    if not isinstance(margin, Real) or isinstance(margin, bool) or not math.isfinite(margin) or margin < 0:
        raise SuspensionError(f"margin must be a finite number >= 0, got {margin!r}")
    if not isinstance(max_attempts, Integral) or isinstance(max_attempts, bool) or max_attempts < 1:
        raise SuspensionError(f"max_attempts must be an integer >= 1, got {max_attempts!r}")
    if not isinstance(seed, Integral) or isinstance(seed, bool) or seed < 0:
        raise SuspensionError(f"seed must be an integer >= 0, got {seed!r}")


def random_suspension(species: Species, cell_size, *, count: int | None = None,
                      volume_fraction: float | None = None, seed: int = 0, margin: float = 0.1,
                      max_attempts: int = DEFAULT_MAX_ATTEMPTS, placement: str = "insertion") -> list[Species]:
    """Copies of ``species`` at random positions and orientations in a periodic cell.

    ``placement = "insertion"`` (default): sequential random insertion (see the module
    docstring): each particle is tried at a uniformly random rotation and centroid in [0, L)^3
    until no subunit of it lies closer than 2a + ``margin`` (centre to centre, minimum image) to
    a subunit of a particle already placed. ``"relaxation"``: every particle placed at once at a
    uniformly random rotation and centroid, overlaps allowed, then hard-particle Monte Carlo
    (:func:`_relax`) moves overlapping particles until none overlaps; it reaches packings that
    insertion cannot (the thesis's NF 90, phi 0.156).

    Parameters
    ----------
    species : Species
        The particle to copy (its bonds, moduli and metadata are kept).
    cell_size : float or array_like, shape (3,)
        Periodic box edges L_x, L_y, L_z in radii (one number: a cube).
    count : int, optional
        Number of particles (>= 1).
    volume_fraction : float, optional
        Wanted phi, 0 < phi <= :data:`MAX_VOLUME_FRACTION`; the count is then
        round(phi V_cell / V_p), at least 1. Give exactly one of ``count`` and
        ``volume_fraction``. The realised fraction, ``volume_fraction(result, cell_size)``,
        differs from the request by at most half a particle's volume over the cell's.
    seed : int
        Seed of ``numpy.random.default_rng``: the same seed gives the same suspension.
    margin : float
        Extra gap (>= 0, in radii) required between subunits of different particles, on top of
        touching (2a), so that contact forces start small.
    max_attempts : int
        Insertion: random trials allowed for any one particle before the packing is declared
        impossible. Relaxation: Monte Carlo sweeps allowed before it is.
    placement : {"insertion", "relaxation"}
        How the particles are placed (above).

    Returns
    -------
    list of Species
        ``count`` particles, each whole (unwrapped) with its centroid in [0, L)^3.

    Raises
    ------
    SuspensionError
        For a bad request (both or neither of count and volume_fraction, phi <= 0 or above
        :data:`MAX_VOLUME_FRACTION`, count < 1), a particle that would touch its own periodic
        image (largest subunit-centre distance + 2a + margin above the smallest box edge),
        or when ``max_attempts`` trials for one particle all overlap (the message gives the
        particle, how many were placed, and the phi reached and asked for).
    """
    if not isinstance(species, Species):
        raise SuspensionError(f"species must be a Species, got {type(species).__name__}")
    if placement not in PLACEMENTS:
        raise SuspensionError(f"placement must be one of {PLACEMENTS}, got {placement!r}")
    _check_request(count, volume_fraction, margin, max_attempts, seed)
    L = _cell(cell_size)
    V_cell = float(np.prod(L))
    V_p = particle_volume(species)
    if count is None:
        count = max(1, int(round(volume_fraction * V_cell / V_p)))
        phi_asked = float(volume_fraction)
    else:
        count = int(count)
        phi_asked = count * V_p / V_cell
        if phi_asked > MAX_VOLUME_FRACTION:
            raise SuspensionError(f"count={count} gives volume_fraction {phi_asked:.4g}, above "
                                  f"{MAX_VOLUME_FRACTION}, the random close packing of spheres")

    a = _radii(species)
    a_max = float(a.max())
    body = species.positions - species.centroid
    # With extent + 2a + margin <= L_min no subunit can come within reach of any image of its
    # own particle, whatever the orientation (so orientations need not be screened, which
    # would bias them).
    extent = _max_pair_distance(body) + 2.0 * a_max + margin
    if extent > L.min():
        raise SuspensionError(
            f"the {species.name!r} particle spans {extent:.4g} radii (largest subunit-centre distance "
            f"+ 2a + margin), more than the smallest box edge {L.min():.4g}: it would touch its own "
            "periodic image; enlarge the cell")

    rng = np.random.default_rng(seed)
    # Every subunit of a Species has the one radius a, so the test is d >= 2a + margin for
    # every pair (2 a_max + margin would stay safe, if conservative, for unequal radii).
    gap = 2.0 * a_max + margin
    if placement == "relaxation":
        x = _relax(body, count, L, gap, rng, max_attempts, phi_asked, V_p / V_cell)
    else:
        x = _insertion(body, count, L, gap, rng, max_attempts, phi_asked, V_p / V_cell)
    return [species.replace(positions=xk) for xk in x]


def _insertion(body, count, L, gap, rng, max_attempts, phi_asked, phi_each) -> np.ndarray:
    """(count, n, 3) whole copies of ``body`` by sequential random insertion (module docstring);
    ``phi_each``, one copy's volume over the cell's, for the message of a failure."""
    n = len(body)
    placed = np.empty((count * n, 3))             # wrapped positions of accepted subunits
    bulk = recent = None                          # KD-trees of placed[:n_bulk], placed[n_bulk:n_placed]
    n_bulk = n_placed = 0
    out = np.empty((count, n, 3))
    for k in range(count):
        tries, batch = 0, 4
        while True:
            # Trials are drawn and tested in batches that double while they keep failing; the
            # first clear trial of a batch is taken, so the result is still a function of seed.
            b = min(batch, max_attempts - tries)
            R = random_rotations(rng, b)
            x = np.einsum("bij,nj->bni", R, body) + (rng.random((b, 3)) * L)[:, None, :]
            tries += b
            clear = _clear_trials(_wrap(x, L).reshape(-1, 3), n, gap, bulk, recent)
            if clear.any():
                break
            if tries >= max_attempts:
                raise SuspensionError(
                    f"could not place particle {k + 1} of {count}: {max_attempts} random trials "
                    f"all overlapped; {k} placed, volume fraction reached {k * phi_each:.4g} of "
                    f"{phi_asked:.4g} asked for (lower it, enlarge the cell, raise max_attempts or use "
                    "placement = \"relaxation\")")
            batch = min(2 * batch, 256)
        x = x[int(np.argmax(clear))]
        placed[n_placed:n_placed + n] = _wrap(x, L)
        n_placed += n
        out[k] = x
        if k + 1 < count:
            # Recent additions go in a small tree rebuilt every time; they join the bulk tree
            # in blocks, so rebuilding stays O(N log N) in all.
            if n_placed - n_bulk >= _PENDING_LIMIT:
                bulk, n_bulk = cKDTree(placed[:n_placed], boxsize=L), n_placed
                recent = None
            else:
                recent = cKDTree(placed[n_bulk:n_placed], boxsize=L)
    return out


def _relax(body, count, L, gap, rng, max_sweeps, phi_asked, phi_each) -> np.ndarray:
    """(count, n, 3) whole copies of ``body`` with no two subunits of different copies closer
    than ``gap`` (minimum image), centroids in [0, L)^3.

    Random sequential insertion in a cell enlarged until it is easy (phi 0.04), then
    compression back to L in steps of 1 % in length: the centroids are scaled with the cell (the
    orientations kept), and sweeps of hard-particle Monte Carlo over the overlapping copies remove
    the overlaps each step made. A move, a random translation and a small random rotation about
    the centroid, is kept when it does not deepen the copy's overlaps (the sum of gap - d over its
    subunit pairs closer than gap); the position tree is rebuilt after each kept move, so each test
    is exact. The proposals are symmetric and the test is on overlaps alone, so once no copy
    overlaps the orientations are those of the hard-particle ensemble: isotropic below the
    isotropic-nematic transition (phi ~ 3.3 D / L for rods; 0.21 for the thesis's fibres)."""
    from openmm_fibre.chain.shape import rotation_matrices

    n = len(body)
    owner = np.repeat(np.arange(count), n)
    reach = gap * (1 - 1e-12)
    # the start: insertion where it is easy (the count's phi brought to 0.04 or less)
    size = L * max(1.0, (phi_asked / 0.04) ** (1 / 3))
    sweeps = 0
    dilute = float(np.prod(L / size))
    x = _insertion(body, count, size, gap, rng, DEFAULT_MAX_ATTEMPTS, phi_asked * dilute, phi_each * dilute)
    step = np.array([_RELAX_STEP, _RELAX_TURN])
    while True:
        t = cKDTree(_wrap(x.reshape(-1, 3), size), boxsize=size)
        settle = _SETTLE_SWEEPS
        while True:
            pairs = t.query_pairs(reach, output_type="ndarray")
            if len(pairs):
                pairs = pairs[owner[pairs[:, 0]] != owner[pairs[:, 1]]]
            if not len(pairs):
                if settle == 0:
                    break
                settle -= 1
            if sweeps >= max_sweeps:
                raise SuspensionError(f"could not pack {count} particles at volume fraction {phi_asked:.4g} in "
                                      f"{max_sweeps} Monte Carlo sweeps (lower it, enlarge the cell or raise "
                                      "max_attempts)")
            sweeps += 1
            kept = 0
            # every copy moves, so that the ones around an overlap make room
            for k in rng.permutation(count):
                now = _depth(t, owner, k, x[k], size, gap, reach)
                c = x[k].mean(axis=0)
                turn = rotation_matrices(rng.normal(scale=step[1], size=3))
                trial = (x[k] - c) @ turn.T + c + rng.normal(scale=step[0], size=3)
                if _depth(t, owner, k, trial, size, gap, reach) <= now:
                    x[k] = trial - np.floor(trial.mean(axis=0) / size) * size   # centroid back in the box
                    t = cKDTree(_wrap(x.reshape(-1, 3), size), boxsize=size)
                    kept += 1
            # moves sized for about a third kept (symmetric proposals whatever their size)
            step *= 1.1 if kept > 0.4 * count else 0.9 if kept < 0.25 * count else 1.0
            step = np.minimum(step, [_RELAX_STEP, _RELAX_TURN])
        if np.all(size == L):
            return x
        new = np.maximum(L, size * 0.99)
        c = x.mean(axis=1)
        x += (c * (new / size - 1))[:, None, :]
        size = new


def _depth(t, owner, k, xk, size, gap, reach) -> float:
    """Sum of gap - d over the pairs of copy k's subunits (at xk) with other copies' within gap."""
    d, i = t.query(_wrap(xk, size), k=13, distance_upper_bound=reach)
    hit = np.isfinite(d)
    hit[hit] &= owner[i[hit]] != k
    return float(np.sum(gap - d[hit]))


def _clear_trials(xw, n, gap, *trees) -> np.ndarray:
    """Which trials (n consecutive subunits each, wrapped into the box) keep every subunit at
    least ``gap`` from its nearest placed subunit (periodic KD-trees: minimum image)."""
    ok = np.ones(len(xw), bool)
    for tree in trees:
        if tree is not None:
            d, _ = tree.query(xw, k=1, distance_upper_bound=gap)
            ok &= d >= gap
    return ok.reshape(-1, n).all(axis=1)
