"""Read and write flow-field files (meshio), so fields can be solved, inspected and exchanged.

A :class:`~openmm_fibre.flows.field.FlowField` is written as an unstructured-grid file through meshio,
VTK XML (``.vtu``) first: it opens in ParaView, which shows the velocity as a vector field.

* Points are written with z = 0 and the velocity as the point-data array ``velocity`` of shape
  (N, 3) with v_z = 0.
* 6-node triangles are VTK ``triangle6`` cells (three corners, then the mid-edge nodes of edges
  0-1, 1-2, 2-0: the FlowField order), 3-node ones ``triangle``.
* The field's name, reference_rate, reference, periodic_x and metadata are one JSON document,
  stored in a VTU ``<FieldData>`` block as the UInt8 array ``openmm_fibre`` (its UTF-8 bytes,
  ASCII-encoded). meshio reads that block back as ``field_data`` but does not write one, so
  :func:`write_field` adds it to meshio's file. Other formats (any extension meshio knows) get
  points, cells and velocity only, with a warning that the metadata is not kept.

:func:`read_field` accepts any file meshio reads, from this package or from elsewhere (another
solver's output). It checks everything and raises one :class:`~openmm_fibre.flows.field.FieldError`
whose message starts with the file path. A file without the metadata block reads with
``reference_rate = 1`` and says so in ``reference``.
"""

from __future__ import annotations

import contextlib
import io
import json
import warnings
import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np

from openmm_fibre.errors import ParameterError
from openmm_fibre.flows.field import FieldError, FlowField

__all__ = ["write_field", "read_field", "METADATA_KEY"]

#: Name of the VTU field-data array that holds the JSON metadata.
METADATA_KEY = "openmm_fibre"
#: Cell types that make a field, by nodes per triangle.
_TRIANGLES = {"triangle": 3, "triangle6": 6}
#: Lower-dimensional cells (boundary markers, e.g. gmsh physical lines) that a reader skips.
_IGNORED = ("vertex", "line", "line3")
_NO_METADATA = "unit strain rate (file gave none)"


def _json_default(obj):
    if isinstance(obj, np.generic):
        return obj.item()
    if isinstance(obj, np.ndarray):
        return obj.tolist()
    if isinstance(obj, tuple):
        return list(obj)
    raise TypeError(f"{type(obj).__name__} is not JSON-serialisable")


def _metadata_json(field: FlowField) -> str:
    doc = {"format": "openmm_fibre.flowfield", "version": 1, "name": field.name,
           "reference_rate": field.reference_rate, "reference": field.reference,
           "periodic_x": list(field.periodic_x) if field.periodic_x is not None else None,
           "metadata": field.metadata}
    try:
        return json.dumps(doc, default=_json_default, ensure_ascii=False)
    except (TypeError, ValueError) as exc:
        raise FieldError(f"field metadata cannot be stored as JSON: {exc}") from None


def _add_vtu_field_data(path: Path, name: str, text: str) -> None:
    """Insert ``<FieldData>`` with a UInt8 array holding ``text`` into a meshio VTU file."""
    parser = ET.XMLParser(target=ET.TreeBuilder(insert_comments=True))
    tree = ET.parse(path, parser=parser)
    grid = tree.getroot().find("UnstructuredGrid")
    data = np.frombuffer(text.encode("utf-8"), dtype=np.uint8)
    fd = ET.Element("FieldData")
    arr = ET.SubElement(fd, "DataArray", type="UInt8", Name=name, NumberOfTuples=str(len(data)),
                        format="ascii")
    arr.text = " ".join(map(str, data.tolist()))
    grid.insert(0, fd)
    tree.write(path, xml_declaration=True, encoding="utf-8")


def write_field(field: FlowField, path) -> Path:
    """Write a flow field to a mesh file; the format follows the extension (``.vtu`` preferred).

    Parameters
    ----------
    field : FlowField
        The field (finite-element units).
    path : str or Path
        Output file. ``.vtu`` keeps everything; other meshio formats keep points, cells and
        velocity only (a warning says so).

    Returns
    -------
    Path
        The file written.
    """
    import meshio

    path = Path(path)
    text = _metadata_json(field)  # fail before writing anything
    n = len(field.points)
    points = np.column_stack([field.points, np.zeros(n)])
    velocity = np.column_stack([field.velocity, np.zeros(n)])
    cell_type = "triangle" if field.order == 1 else "triangle6"
    mesh = meshio.Mesh(points, [(cell_type, np.asarray(field.cells))], point_data={"velocity": velocity})
    try:
        meshio.write(path, mesh)
    except Exception as exc:  # meshio raises assorted types for unknown/unsupported formats
        raise FieldError(f"{path}: meshio cannot write this format ({type(exc).__name__}: {exc})") from None
    if path.suffix.lower() == ".vtu":
        _add_vtu_field_data(path, METADATA_KEY, text)
    else:
        warnings.warn(f"{path}: only .vtu keeps the field's name, reference rate, periodicity and "
                      "metadata; this file has points, cells and velocity only", stacklevel=2)
    return path


def _decode_metadata(path, field_data) -> dict | None:
    if METADATA_KEY not in field_data:
        return None
    raw = np.asarray(field_data[METADATA_KEY]).ravel()
    try:
        doc = json.loads(bytes(raw.astype(np.uint8)).decode("utf-8"))
        if not isinstance(doc, dict):
            raise ParameterError("not a JSON object")
    except (ValueError, UnicodeDecodeError) as exc:
        raise FieldError(f"{path}: field data {METADATA_KEY!r} is not valid metadata JSON ({exc})") from None
    return doc


def _triangles(path, mesh) -> np.ndarray:
    """The one triangle type's cells, concatenated over blocks; FieldError otherwise."""
    found = [c.type for c in mesh.cells]
    kinds = sorted({t for t in found if t not in _IGNORED})
    accepted = ", ".join(_TRIANGLES)
    others = [t for t in kinds if t not in _TRIANGLES]
    if others or not kinds:
        what = (f"element type(s) {', '.join(others)} are not triangles" if others
                else "no triangle cells")
        raise FieldError(f"{path}: {what} (found: {', '.join(sorted(set(found))) or 'no cells'}; "
                         f"accepted: {accepted}; {', '.join(_IGNORED)} cells are ignored)")
    if len(kinds) > 1:
        raise FieldError(f"{path}: mixes {' and '.join(kinds)} cells; a field has one triangle type")
    return np.concatenate([np.asarray(c.data) for c in mesh.cells if c.type == kinds[0]])


def _meshio_read(path: Path):
    """meshio.read, with its failures (which print, and may call sys.exit) as one FieldError."""
    import meshio

    chatter = io.StringIO()
    try:
        with contextlib.redirect_stdout(chatter), contextlib.redirect_stderr(chatter):
            return meshio.read(path)
    except (Exception, SystemExit) as exc:  # ReadError, KeyError, XML errors, ... or sys.exit(1)
        lines = [ln.strip() for ln in (chatter.getvalue() + "\n" + str(exc)).splitlines()
                 if ln.strip() and not ln.strip().isdigit()]
        reason = lines[0] if lines else type(exc).__name__
        raise FieldError(f"{path}: not a mesh file meshio can read ({reason})") from None


def read_field(path, velocity: str = "velocity") -> FlowField:
    """Read a flow field from any mesh file meshio reads.

    Parameters
    ----------
    path : str or Path
        The file (``.vtu`` from :func:`write_field`, or another solver's output).
    velocity : str
        Name of the point-data array that holds the velocity, shape (N, 2) or (N, 3) with
        v_z = 0.

    Returns
    -------
    FlowField
        With the name, reference rate, reference, periodicity and metadata stored in the file;
        a file without them gets the file name as name, ``reference_rate = 1`` and
        ``reference = "unit strain rate (file gave none)"``.

    Raises
    ------
    FieldError
        One message, starting with the path: missing or unreadable file, no triangles or other
        element types, no (or a misshapen, or a non-finite) velocity array, points off a plane
        z = const, or an invalid mesh.
    """
    path = Path(path)
    if not path.is_file():
        raise FieldError(f"{path}: no such file")
    mesh = _meshio_read(path)
    cells = _triangles(path, mesh)
    points = np.asarray(mesh.points, dtype=float)
    if points.ndim != 2 or points.shape[1] not in (2, 3):
        raise FieldError(f"{path}: points have shape {points.shape}, expected (N, 2) or (N, 3)")
    if points.shape[1] == 3:
        z = points[:, 2]
        if np.ptp(z) > 1e-12 * max(1.0, np.abs(points[:, :2]).max()):
            raise FieldError(f"{path}: points are not planar (z from {z.min():.6g} to {z.max():.6g}); "
                             "a field must lie in a plane z = const")
        points = points[:, :2]
    if velocity not in mesh.point_data:
        have = ", ".join(repr(k) for k in mesh.point_data) or "none"
        raise FieldError(f"{path}: no point-data array {velocity!r} (point data present: {have})")
    vel = np.asarray(mesh.point_data[velocity], dtype=float)
    if vel.ndim != 2 or vel.shape[0] != len(points) or vel.shape[1] not in (2, 3):
        raise FieldError(f"{path}: velocity array {velocity!r} has shape {vel.shape}; expected "
                         f"({len(points)}, 2) or ({len(points)}, 3), one vector per point")
    bad = ~np.all(np.isfinite(vel), axis=1)
    if np.any(bad):
        raise FieldError(f"{path}: velocity array {velocity!r} is not finite at {int(bad.sum())} of "
                         f"{len(points)} node(s)")
    doc = _decode_metadata(path, mesh.field_data)
    kw = {"name": path.stem, "reference_rate": 1.0, "reference": _NO_METADATA}
    if doc is not None:
        kw.update(name=doc.get("name", path.stem), reference_rate=doc.get("reference_rate", 1.0),
                  reference=doc.get("reference", _NO_METADATA), metadata=doc.get("metadata") or {})
        if doc.get("periodic_x") is not None:
            kw["periodic_x"] = tuple(doc["periodic_x"])
    try:
        return FlowField(points=points, cells=cells, velocity=vel, **kw)
    except (FieldError, TypeError, ValueError) as exc:
        raise FieldError(f"{path}: {exc}") from None
