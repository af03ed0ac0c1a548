"""Field files: exact round trips through VTU, files from elsewhere, and one clear error per bad file."""

import re
import warnings

import meshio
import numpy as np
import pytest

from openmm_fibre.flows.field import FieldError, FlowField, MeshSampler
from openmm_fibre.flows.fieldio import METADATA_KEY, read_field, write_field
from openmm_fibre.flows.stokes import couette_field, y4_channel_field


@pytest.fixture(scope="module")
def couette():
    return couette_field(n_radial=6, n_theta=24)


def _p1_field():
    pts = np.array([[0.0, 0.0], [1.0, 0.0], [1.0, 1.0], [0.0, 1.0]])
    cells = np.array([[0, 1, 2], [0, 2, 3]])
    vel = np.stack([pts[:, 1], np.zeros(4)], axis=1)
    return FlowField(pts, cells, vel, name="shear", reference_rate=1.0, reference="dv_x/dy",
                     metadata={"nested": {"a": [1, 2.5, "x"]}, "note": "µ-unit ✓"})


def _same(a: FlowField, b: FlowField):
    assert np.array_equal(a.points, b.points)
    assert np.array_equal(a.cells, b.cells)
    assert np.array_equal(a.velocity, b.velocity)
    assert (a.name, a.reference_rate, a.reference, a.periodic_x) == (b.name, b.reference_rate, b.reference,
                                                                     b.periodic_x)
    assert a.metadata == b.metadata


@pytest.mark.parametrize("make", [lambda: couette_field(n_radial=6, n_theta=24), y4_channel_field, _p1_field],
                         ids=["couette-curved-p2", "y4-periodic-p2", "p1-unicode-metadata"])
def test_vtu_round_trip_is_exact(tmp_path, make):
    field = make()
    path = write_field(field, tmp_path / "f.vtu")
    _same(field, read_field(path))


def test_vtu_opens_with_plain_meshio(tmp_path, couette):
    """What ParaView sees: triangle6 cells, a 3-vector velocity with v_z = 0, planar points."""
    path = write_field(couette, tmp_path / "c.vtu")
    m = meshio.read(path)
    assert [c.type for c in m.cells] == ["triangle6"]
    assert np.array_equal(m.cells[0].data, couette.cells)
    v = m.point_data["velocity"]
    assert v.shape == (len(couette.points), 3) and np.all(v[:, 2] == 0)
    assert np.array_equal(v[:, :2], couette.velocity) and np.all(m.points[:, 2] == 0)
    assert METADATA_KEY in m.field_data
    p1 = write_field(_p1_field(), tmp_path / "p1.vtu")
    assert [c.type for c in meshio.read(p1).cells] == ["triangle"]


def test_file_from_elsewhere_reads_with_defaults(tmp_path):
    """No metadata: unit reference rate, said so; the velocity may be 2-component and renamed."""
    pts = np.array([[0.0, 0.0, 0.0], [2.0, 0.0, 0.0], [0.0, 2.0, 0.0], [2.0, 2.0, 0.0]])
    path = tmp_path / "other_solver.vtu"
    meshio.write(path, meshio.Mesh(pts, [("triangle", np.array([[0, 1, 2], [1, 3, 2]])), ("line", np.array([[0, 1]]))],
                                   point_data={"U": pts[:, :2] * [0.0, 1.0], "p": np.zeros(4)}))
    f = read_field(path, velocity="U")
    assert f.reference_rate == 1.0 and f.reference == "unit strain rate (file gave none)"
    assert f.name == "other_solver" and f.periodic_x is None and f.metadata == {}
    assert MeshSampler(f).velocity([[0.5, 0.5]])[0] == pytest.approx([0.0, 0.5])


def test_other_formats_keep_the_velocity(tmp_path, couette):
    with pytest.warns(UserWarning, match="only .vtu keeps"):
        path = write_field(couette, tmp_path / "c.xdmf")
    f = read_field(path)
    assert np.array_equal(f.velocity, couette.velocity) and np.array_equal(f.cells, couette.cells)
    assert f.reference_rate == 1.0


# ----------------------------------------------------------------------------- bad files

def _write(path, points, cells, **point_data):
    meshio.write(path, meshio.Mesh(points, cells, point_data=point_data))
    return path


SQUARE = np.array([[0.0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0]])
TRIS = [("triangle", np.array([[0, 1, 2], [0, 2, 3]]))]
GOOD_V = np.zeros((4, 3))


def _raises(path, pattern, **kw):
    with pytest.raises(FieldError, match="^" + re.escape(str(path)) + ": .*" + pattern):
        read_field(path, **kw)


def test_missing_file(tmp_path):
    _raises(tmp_path / "nothing.vtu", "no such file")


def test_not_a_mesh(tmp_path):
    bad = tmp_path / "junk.vtu"
    bad.write_text("this is not XML")
    _raises(bad, "not a mesh file meshio can read")
    other = tmp_path / "notes.txt"
    other.write_text("hello")
    _raises(other, "not a mesh file meshio can read")


def test_quad_mesh(tmp_path):
    p = _write(tmp_path / "q.vtu", SQUARE, [("quad", np.array([[0, 1, 2, 3]]))], velocity=GOOD_V)
    _raises(p, r"element type\(s\) quad are not triangles \(found: quad; accepted: triangle, triangle6")


def test_tetra_mesh(tmp_path):
    pts = np.array([[0.0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1]])
    p = _write(tmp_path / "t.vtu", pts, [("tetra", np.array([[0, 1, 2, 3]]))], velocity=GOOD_V)
    _raises(p, r"tetra are not triangles")


def test_triangles_mixed_with_quads(tmp_path):
    pts = np.vstack([SQUARE, [[2.0, 0, 0], [2, 1, 0]]])
    p = _write(tmp_path / "m.vtu", pts, TRIS + [("quad", np.array([[1, 4, 5, 2]]))], velocity=np.zeros((6, 3)))
    _raises(p, r"quad are not triangles \(found: quad, triangle")


def test_missing_velocity(tmp_path):
    p = _write(tmp_path / "nv.vtu", SQUARE, TRIS, speed=np.zeros(4), U=GOOD_V)
    _raises(p, r"no point-data array 'velocity' \(point data present: 'speed', 'U'\)")


def test_nan_velocity(tmp_path):
    v = GOOD_V.copy()
    v[1, 0] = np.nan
    v[3, 1] = np.inf
    p = _write(tmp_path / "nan.vtu", SQUARE, TRIS, velocity=v)
    _raises(p, r"not finite at 2 of 4 node")


def test_wrong_velocity_shape(tmp_path):
    p = _write(tmp_path / "s.vtu", SQUARE, TRIS, velocity=np.zeros(4))
    _raises(p, r"velocity array 'velocity' has shape \(4,\); expected \(4, 2\) or \(4, 3\)")


def test_non_planar_points(tmp_path):
    pts = SQUARE.copy()
    pts[2, 2] = 0.5
    p = _write(tmp_path / "z.vtu", pts, TRIS, velocity=GOOD_V)
    _raises(p, r"points are not planar \(z from 0 to 0.5\)")


def test_out_of_plane_velocity(tmp_path):
    v = GOOD_V.copy()
    v[0, 2] = 1.0
    p = _write(tmp_path / "vz.vtu", SQUARE, TRIS, velocity=v)
    _raises(p, "non-zero z component")


def test_corrupt_metadata(tmp_path, couette):
    path = write_field(couette, tmp_path / "c.vtu")
    text = path.read_text()
    start = text.index('format="ascii">') + len('format="ascii">')
    path.write_text(text[:start] + "1 2 3" + text[text.index("</DataArray>", start):])
    _raises(path, "not valid metadata JSON")


def test_unserialisable_metadata_fails_before_writing(tmp_path):
    f = _p1_field().with_velocity(_p1_field().velocity, metadata={"bad": object()})
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        with pytest.raises(FieldError, match="cannot be stored as JSON"):
            write_field(f, tmp_path / "x.vtu")
    assert not (tmp_path / "x.vtu").exists()
