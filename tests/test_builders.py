"""Particle builders against the thesis's designs (Joung 2003, section 5.2.1, 5.3)."""

import inspect
import math

import numpy as np
import pytest
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components
from scipy.spatial.distance import pdist

from openmm_fibre.particles.builders import (
    BUILDERS,
    big_ball,
    build,
    chain,
    plate,
    pompom,
    rectangle,
    small_ball,
    square_rod,
    torus,
    twisted_rod,
)

# Thesis Table 5.2: levels of the square-section rod and the printed aspect ratio.
TABLE_5_2 = [
    (2, 1.8), (3, 2.6), (4, 3.5), (5, 4.4), (6, 5.3), (7, 6.2), (8, 7.1), (9, 8.0), (10, 8.9),
    (12, 10.6), (14, 12.4), (16, 14.2), (18, 16.0), (20, 17.7), (25, 22.1), (30, 26.6),
    (35, 31.0), (40, 35.4), (70, 62.0), (100, 88.6), (140, 124.1), (180, 159.5),
]

# Example key -> (builder, arguments).
EXAMPLES = {
    "square_rod": ("square_rod", {}),
    "square_rod_short": ("square_rod", {"levels": 3}),
    "twisted_rod": ("twisted_rod", {}),
    "plate": ("plate", {}),
    "rectangle": ("rectangle", {}),
    "torus": ("torus", {}),
    "small_ball": ("small_ball", {}),
    "big_ball": ("big_ball", {}),
    "pompom": ("pompom", {}),
    "chain": ("chain", {}),
    "chain_sine": ("chain", {"shape": "sine", "n": 21, "bending": False}),
    "chain_arc": ("chain", {"shape": "arc", "curvature_deg": 40.0}),
}
RIGID = ["square_rod", "square_rod_short", "twisted_rod", "plate", "rectangle", "torus",
         "small_ball", "big_ball"]


def make(key, **extra):
    name, kwargs = EXAMPLES[key]
    return BUILDERS[name](**kwargs, **extra)


def rigidity_rank(sp):
    """Rank of the bond rigidity matrix: 3n - 6 for an infinitesimally rigid 3D framework."""
    x = sp.positions
    n, nb = len(x), len(sp.bonds)
    R = np.zeros((nb, 3 * n))
    for row, (i, j) in enumerate(sp.bonds):
        d = x[i] - x[j]
        R[row, 3 * i:3 * i + 3] = d
        R[row, 3 * j:3 * j + 3] = -d
    return np.linalg.matrix_rank(R)


def n_components(sp):
    n = sp.n_subunits
    b = sp.bonds
    A = coo_matrix((np.ones(len(b)), (b[:, 0], b[:, 1])), shape=(n, n))
    return connected_components(A, directed=False)[0]


# ---------------------------------------------------------------------------- registry
def test_registry_signatures_are_keyword_only_typed_and_defaulted():
    for name, fn in BUILDERS.items():
        params = inspect.signature(fn).parameters
        # A sphere has no bonds, hence no moduli.
        for key in ("mass", "radius") if name == "sphere" else ("E", "G", "mass", "radius"):
            assert key in params, (name, key)
        for p in params.values():
            assert p.kind is inspect.Parameter.KEYWORD_ONLY, (name, p.name)
            assert p.default is not inspect.Parameter.empty, (name, p.name)
            allowed = (int, float, bool, str, float | None)
            assert p.annotation in allowed, (name, p.name, p.annotation)
            if p.default is not None:
                assert isinstance(p.default, p.annotation if p.annotation is not float | None
                                  else float), (name, p.name)


@pytest.mark.parametrize("key", list(EXAMPLES))
def test_centred_metadata_and_bond_limit(key):
    sp = make(key)
    name = sp.metadata["builder"]
    assert name in BUILDERS and sp.name == name
    assert set(inspect.signature(BUILDERS[name]).parameters) == set(sp.metadata["arguments"])
    np.testing.assert_allclose(sp.centroid, 0.0, atol=1e-9)
    # Primitive-file limit: 30 bond slots per subunit (eq. 5.1).
    counts = np.bincount(sp.bonds.ravel(), minlength=sp.n_subunits)
    assert counts.max() <= 30


@pytest.mark.parametrize("key", list(EXAMPLES))
@pytest.mark.parametrize("radius", [1.0, 2.5])
def test_no_overlap_and_radius_scaling(key, radius):
    sp = make(key, radius=radius)
    assert pdist(sp.positions).min() >= 2.0 * radius - 1e-9
    assert sp.radius == radius
    ref = make(key)
    np.testing.assert_allclose(sp.positions, radius * ref.positions, atol=1e-9)


@pytest.mark.parametrize("key", list(EXAMPLES))
def test_connected(key):
    assert n_components(make(key)) == 1


@pytest.mark.parametrize("key", RIGID)
def test_rigid_frameworks(key):
    sp = make(key)
    assert rigidity_rank(sp) == 3 * sp.n_subunits - 6


def test_pompom_arms_are_floppy_but_core_is_rigid():
    sp = pompom()
    assert rigidity_rank(sp) < 3 * sp.n_subunits - 6
    core = pompom(arm_length=1, arms=1)
    core_only = core.replace(positions=core.positions[:27], bonds=core.bonds[:-1],
                             E=core.E[:-1], G=core.G[:-1], rest_lengths=None)
    assert rigidity_rank(core_only) == 3 * 27 - 6


# ---------------------------------------------------------------------------- rods
@pytest.mark.parametrize("levels", [2, 3, 7, 40])
def test_square_rod_counts(levels):
    sp = square_rod(levels=levels)
    assert sp.n_subunits == 4 * levels
    assert len(sp.bonds) == 6 * levels + 16 * (levels - 1)
    assert len({tuple(b) for b in sp.bonds}) == len(sp.bonds)


def test_square_rod_geometry_fig_5_7():
    sp = square_rod()
    x = sp.positions
    np.testing.assert_allclose(np.sort(np.unique(np.abs(x[:, :2]).round(9))), [3.0])
    np.testing.assert_allclose(np.diff(np.unique(x[:, 2].round(9))), 6.0)
    # Corners 3*sqrt(2) from the axis (section 5.3.1).
    np.testing.assert_allclose(np.hypot(x[:, 0], x[:, 1]), 3 * math.sqrt(2))


# Two rows of Table 5.2 are truncated rather than rounded (2.6587 -> 2.6, 22.156 -> 22.1),
# while e.g. 7.0898 -> 7.1 and 1.7725 -> 1.8 are rounded: no other L or d_eq fits all 22 rows.
TRUNCATED_ROWS = {3, 25}


@pytest.mark.parametrize("levels,printed", TABLE_5_2)
def test_table_5_2_aspect_ratios(levels, printed):
    ar = square_rod(levels=levels).aspect_ratio
    assert ar == pytest.approx(levels * 6.0 / (12.0 / math.sqrt(math.pi)), rel=1e-14)
    shown = math.floor(ar * 10) / 10 if levels in TRUNCATED_ROWS else round(ar, 1)
    assert shown == pytest.approx(printed, abs=1e-9)


def test_twisted_rod_fig_6_1():
    sp = twisted_rod()
    assert sp.n_subunits == 84
    assert round(sp.aspect_ratio, 2) == 17.72  # section 6.3.1
    x = sp.positions
    # Level k is turned by 45 k degrees: even levels have corners at 45 deg, odd on the axes.
    ang = np.degrees(np.arctan2(x[:, 1], x[:, 0])).reshape(21, 4) % 90.0
    np.testing.assert_allclose(ang[0::2], 45.0, atol=1e-9)
    np.testing.assert_allclose(np.minimum(ang[1::2], 90 - ang[1::2]), 0.0, atol=1e-9)
    assert len(sp.bonds) == 6 * 21 + 16 * 20


@pytest.mark.parametrize("fn", [square_rod, twisted_rod])
def test_rod_orientation_points_plus_z_and_follows_rotation(fn):
    sp = fn()
    np.testing.assert_allclose(sp.orientation(), [0, 0, 1], atol=1e-12)
    d = np.array([np.sin(np.radians(60)), 0.0, np.cos(np.radians(60))])
    np.testing.assert_allclose(sp.oriented(d).orientation(), d, atol=1e-9)
    np.testing.assert_allclose(sp.oriented(-d).orientation(), -d, atol=1e-9)


# ---------------------------------------------------------------------------- plates
def test_plate_fig_5_17():
    sp = plate()
    assert sp.n_subunits == 200
    assert sp.aspect_ratio == pytest.approx(1.0 / 9.0)
    x = sp.positions
    assert np.ptp(x[:, 0]) == pytest.approx(18.0) and np.ptp(x[:, 1]) == pytest.approx(18.0)
    assert np.ptp(x[:, 2]) == pytest.approx(2.0)
    # Cross-braced simple cubic: 6 + 12 + 8 neighbours in the bulk, bond lengths 2, 2r2, 2r3,
    # and (bracing 2) second neighbours along the rows, 4 and 2r5 across the layers.
    lengths = np.unique(sp.rest_lengths.round(9))
    np.testing.assert_allclose(lengths, [2.0, 2 * math.sqrt(2), 2 * math.sqrt(3), 4.0, 2 * math.sqrt(5)])
    np.testing.assert_allclose(np.unique(plate(bracing=1).rest_lengths.round(9)),
                               [2.0, 2 * math.sqrt(2), 2 * math.sqrt(3)])
    assert np.bincount(sp.bonds.ravel()).max() == 25
    np.testing.assert_allclose(sp.orientation(), [0, 0, 1], atol=1e-12)
    n = np.array([np.sin(np.radians(60)), 0.0, np.cos(np.radians(60))])
    np.testing.assert_allclose(sp.oriented(n).orientation(), n, atol=1e-9)


def test_rectangle_fig_5_17_right():
    sp = rectangle()
    assert sp.n_subunits == 100
    assert sp.aspect_ratio is None
    assert sp.orientation_kind == "normal"
    np.testing.assert_allclose(sp.orientation(), [0, 0, 1], atol=1e-12)


def test_plate_bond_count_matches_lattice_formula():
    nx, ny, nz = 4, 3, 2
    # Neighbour offsets (dx, dy, dz) with |d| <= sqrt(3), counted once.
    count = 0
    for dx in range(-1, 2):
        for dy in range(-1, 2):
            for dz in range(-1, 2):
                if (dx, dy, dz) > (0, 0, 0):
                    count += (nx - abs(dx)) * (ny - abs(dy)) * (nz - abs(dz))
    assert len(plate(nx=nx, ny=ny, layers=nz, bracing=1).bonds) == count
    # bracing 2: offsets (2, 0, dz) and (0, 2, dz), dz in -1, 0, 1
    rows = (nx - 2) * ny + nx * (ny - 2)
    assert len(plate(nx=nx, ny=ny, layers=nz).bonds) == count + rows * (nz + 2 * (nz - 1))


# ---------------------------------------------------------------------------- torus
def test_torus_fig_5_1():
    sp = torus()
    assert sp.n_subunits == 84
    assert len(sp.bonds) == 43 * 12
    x = sp.positions
    centres = x[0::7]
    np.testing.assert_allclose(np.hypot(centres[:, 0], centres[:, 1]), 8.0)  # R = 2 * 4
    np.testing.assert_allclose(centres[:, 2], 0.0, atol=1e-12)
    # Each section: 6 rim subunits 4 from the centre, in the plane of the radius and z.
    for s in range(12):
        sec = x[7 * s:7 * s + 7]
        np.testing.assert_allclose(np.linalg.norm(sec[1:] - sec[0], axis=1), 4.0)
        e_t = np.array([-np.sin(np.pi * s / 6), np.cos(np.pi * s / 6), 0.0])
        np.testing.assert_allclose((sec - sec[0]) @ e_t, 0.0, atol=1e-12)
    np.testing.assert_allclose(sp.orientation(), [0, 0, 1], atol=1e-12)
    assert sp.aspect_ratio is None


# ---------------------------------------------------------------------------- balls
def test_small_ball_fig_5_28():
    sp = small_ball()
    assert sp.n_subunits == 7 and len(sp.bonds) == 18
    np.testing.assert_allclose(np.unique(sp.rest_lengths.round(9)), [2.0, 2 * math.sqrt(2)])
    np.testing.assert_allclose(sp.orientation(), [0, 0, 1])
    # Isotropic: the gyration tensor is a multiple of the identity.
    S = sp.gyration_tensor
    np.testing.assert_allclose(S, S[0, 0] * np.eye(3), atol=1e-12)


def test_big_ball_fig_5_29():
    sp = big_ball()
    assert abs(sp.n_subunits - 514) <= 0.02 * 514
    assert sp.n_subunits == 517  # as stated in the docstring
    np.testing.assert_allclose(sp.orientation(), [0, 0, 1], atol=1e-12)
    # Cubic symmetry: isotropic gyration tensor; rounded: fewer points than its bounding cube.
    S = sp.gyration_tensor
    np.testing.assert_allclose(S, S[0, 0] * np.eye(3), atol=1e-9)
    side = round(np.ptp(sp.positions[:, 0]) / 2) + 1
    assert sp.n_subunits < side**3


@pytest.mark.parametrize("target", [8, 27, 100, 1000])
def test_big_ball_hits_other_targets(target):
    assert abs(big_ball(target=target).n_subunits - target) <= max(0.15 * target, 7)


# ---------------------------------------------------------------------------- pom-pom
def test_pompom_fig_5_30():
    sp = pompom()
    assert sp.n_subunits == 27 + 8 * 8
    arm_bonds = sp.bonds[-64:]
    assert np.all(sp.rest_lengths[-64:] == pytest.approx(2.0))
    assert np.all(arm_bonds.max(axis=1) >= 27)
    # Each arm is straight, outwards along its corner's body diagonal.
    for a in range(8):
        arm = sp.positions[27 + 8 * a:27 + 8 * a + 8]
        d = np.diff(arm, axis=0)
        np.testing.assert_allclose(np.abs(d), 2 / math.sqrt(3), atol=1e-12)
        assert np.all(np.sign(arm[0]) == np.sign(d[0]))
    sp2 = pompom(arm_E=10.0, arms=3)
    assert sp2.n_subunits == 27 + 24
    np.testing.assert_allclose(np.sort(np.unique(sp2.E)), [10.0, 2000.0])
    assert len(sp.angles) == 0
    np.testing.assert_allclose(sp.orientation(), [0, 0, 1], atol=1e-12)


# ---------------------------------------------------------------------------- chains
def test_straight_chain():
    sp = chain()
    assert sp.n_subunits == 16 and len(sp.bonds) == 15
    assert sp.aspect_ratio == 16
    np.testing.assert_allclose(sp.orientation(), [0, 0, 1])
    assert len(sp.angles) == 14
    np.testing.assert_allclose(sp.rest_angles, np.pi)
    np.testing.assert_allclose(sp.bending_E, 5000.0)
    assert len(chain(bending=False).angles) == 0
    np.testing.assert_allclose(chain(bending_E=7.0).bending_E, 7.0)


@pytest.mark.parametrize("n,deg,facing", [(16, 4.0, 1), (16, 40.0, -1), (5, 90.0, 1), (3, 10.0, 1)])
def test_arc_chain_spacing_and_turning_angle(n, deg, facing):
    sp = chain(n=n, shape="arc", curvature_deg=deg, facing=facing)
    d = np.diff(sp.positions, axis=0)
    np.testing.assert_allclose(np.linalg.norm(d, axis=1), 2.0, atol=1e-9)
    turn = np.degrees(np.arccos(np.clip(d[0] @ d[-1] / 4.0, -1, 1)))
    assert turn == pytest.approx(deg, abs=1e-9)
    # Equal joint angles on a circle, and the rest angles carry the curvature.
    np.testing.assert_allclose(sp.rest_angles, np.pi - np.radians(deg) / (n - 2), atol=1e-12)
    assert np.all(np.abs(sp.positions[:, 2]) < 1e-12)
    mid = sp.positions[n // 2, 0] - 0.5 * (sp.positions[0, 0] + sp.positions[-1, 0])
    assert np.sign(mid) == facing
    np.testing.assert_allclose(sp.orientation(), [0, 1, 0], atol=1e-12)
    assert sp.aspect_ratio is None


def test_arc_with_zero_curvature_is_straight():
    sp = chain(shape="arc", curvature_deg=0.0)
    assert sp.aspect_ratio == 16
    np.testing.assert_allclose(sp.rest_angles, np.pi)


@pytest.mark.parametrize("facing", [1, -1])
@pytest.mark.parametrize("n,amplitude", [(21, 0.0), (16, 3.0), (40, 12.0)])
def test_sine_chain_hinch_thread(n, amplitude, facing):
    sp = chain(n=n, shape="sine", amplitude=amplitude, facing=facing, bending=False)
    x = sp.positions
    np.testing.assert_allclose(np.linalg.norm(np.diff(x, axis=0), axis=1), 2.0, atol=1e-9)
    A = amplitude or (n - 1) * 2.0 / 8.0
    # One full period of x = facing A sin(2 pi s / L_y): both ends on the y axis, y increasing,
    # every centre on the curve.
    Ly = x[-1, 1] - x[0, 1]
    s = x[:, 1] - x[0, 1]
    np.testing.assert_allclose(x[:, 0], facing * A * np.sin(2 * np.pi * s / Ly), atol=1e-9)
    assert np.all(np.diff(x[:, 1]) > 0)
    np.testing.assert_allclose(x[:, 2], 0.0, atol=1e-12)
    # "S" for facing +1: the lower (y < 0) half bulges to +x, the upper to -x.
    assert np.sign(x[x[:, 1] < -0.25 * Ly, 0].mean()) == facing
    assert len(sp.angles) == 0
    np.testing.assert_allclose(sp.orientation(), [0, 1, 0], atol=1e-9)


# ---------------------------------------------------------------------------- bad input
BAD = [
    (square_rod, {"levels": 1}, "levels"),
    (square_rod, {"levels": 2.5}, "levels"),
    (square_rod, {"levels": True}, "levels"),
    (square_rod, {"side": -1.0}, "side"),
    (square_rod, {"side": 1.0}, "side"),  # overlapping corners
    (square_rod, {"level_height": 0.0}, "level_height"),
    (square_rod, {"E": -1.0}, "E"),
    (square_rod, {"G": float("nan")}, "G"),
    (square_rod, {"mass": 0.0}, "mass"),
    (square_rod, {"radius": -2.0}, "radius"),
    (twisted_rod, {"twist_deg": float("inf")}, "twist_deg"),
    (twisted_rod, {"level_height": 1.0}, "level_height"),
    (plate, {"nx": 1}, "nx"),
    (plate, {"ny": 0}, "ny"),
    (plate, {"layers": 1}, "layers"),
    (plate, {"spacing": 1.5}, "spacing"),
    (rectangle, {"nx": "10"}, "nx"),
    (torus, {"sections": 2}, "sections"),
    (torus, {"revolution_ratio": 1.0}, "revolution_ratio"),
    (torus, {"section_radius": 3.0}, "section_radius"),  # inner ring overlaps
    (small_ball, {"spacing": 0.0}, "spacing"),
    (big_ball, {"target": 3}, "target"),
    (big_ball, {"exponent": 0.5}, "exponent"),
    (pompom, {"arms": 9}, "arms"),
    (pompom, {"arms": 0}, "arms"),
    (pompom, {"core": 1}, "core"),
    (pompom, {"arm_length": 0}, "arm_length"),
    (pompom, {"arm_E": -5.0}, "arm_E"),
    (chain, {"n": 1}, "n"),
    (chain, {"shape": "zigzag"}, "shape"),
    (chain, {"facing": 0}, "facing"),
    (chain, {"facing": 2}, "facing"),
    (chain, {"spacing": 1.0}, "spacing"),
    (chain, {"amplitude": -1.0, "shape": "sine"}, "amplitude"),
    (chain, {"amplitude": 100.0, "shape": "sine"}, "amplitude"),
    (chain, {"amplitude": 2.0}, "amplitude"),  # only for a sine
    (chain, {"curvature_deg": 10.0}, "curvature_deg"),  # only for an arc
    (chain, {"curvature_deg": 400.0, "shape": "arc"}, "curvature_deg"),
    (chain, {"curvature_deg": 10.0, "shape": "arc", "n": 2}, "n"),
    (chain, {"bending": False, "bending_E": 3.0}, "bending_E"),
    (chain, {"n": 3, "shape": "sine"}, "n"),
]


@pytest.mark.parametrize("fn,kwargs,arg", BAD, ids=[f"{f.__name__}-{a}-{i}" for i, (f, k, a) in enumerate(BAD)])
def test_bad_arguments_name_the_argument(fn, kwargs, arg):
    with pytest.raises(ValueError) as exc:
        fn(**kwargs)
    msg = str(exc.value)
    assert fn.__name__ in msg
    assert f"{arg}=" in msg
    assert repr(kwargs[arg]) in msg


def test_build_checks_names_and_keys():
    assert build("torus").n_subunits == 84
    with pytest.raises(ValueError, match="unknown builder 'cube'"):
        build("cube")
    with pytest.raises(ValueError, match="unknown argument.*lvls"):
        build("square_rod", lvls=3)
