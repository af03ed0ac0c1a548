"""What a run writes: topology.pdb, trajectory.dcd, observables.h5 and a checkpoint.

Lengths are written in OpenMM's units with one subunit radius = 1 nm, i.e. 10 Angstrom in PDB
and DCD files; mdtraj and MDAnalysis then report the non-dimensional lengths (mdtraj in nm,
MDAnalysis in Angstrom = 10 x).

The observables file is appended at each checkpoint (and at the end), so a killed run loses
only the frames since the last checkpoint, which a resumed run writes again; the trajectory is
cut back to the checkpoint's frame count on resume, so frames are never duplicated or missing.
"""

from __future__ import annotations

import io
import json
import os
import struct
from pathlib import Path

import h5py
import numpy as np
import openmm.app as app
import openmm.unit as unit

from openmm_fibre.errors import ParameterError
from openmm_fibre.analysis.observables import OBSERVABLE_SHAPES, SUSPENSION_SHAPES

__all__ = ["write_topology", "TrajectoryWriter", "ObservablesWriter", "save_checkpoint", "load_checkpoint",
           "read_observables"]


def write_topology(path, topology, positions):
    """A PDB file of the initial configuration with every bond as CONECT records (one residue per
    particle, one chain). OpenMM's own footer drops every fourth partner of an atom with more
    than four bonds, so the CONECT records are written here."""
    atoms = list(topology.atoms())
    if len(atoms) > 99999:
        raise ParameterError(f"a PDB file holds at most 99999 atoms; this system has {len(atoms)}")
    with open(path, "w") as f:
        app.PDBFile.writeHeader(topology, f)
        # Raw numbers would be read as Angstrom: state the unit (one subunit radius = 1 nm).
        app.PDBFile.writeModel(topology, np.asarray(positions, float) * unit.nanometer, f, keepIds=False)
        partners = [[] for _ in atoms]
        for a, b in topology.bonds():
            partners[a.index].append(b.index)
            partners[b.index].append(a.index)
        for i, js in enumerate(partners):
            for k in range(0, len(js), 4):
                f.write("CONECT%5d" % (i + 1) + "".join("%5d" % (j + 1) for j in js[k:k + 4]) + "\n")
        f.write("END\n")


def _dcd_layout(path):
    """(header bytes, frame bytes, frames in header) of a DCD file written without a unit cell."""
    with open(path, "rb") as f:
        head = f.read(100)
        nset = struct.unpack("<i", head[8:12])[0]
        box = struct.unpack("<i", head[48:52])[0]
        f.seek(92)
        comments = struct.unpack("<i", f.read(4))[0]
        f.seek(104 + comments)
        natoms = struct.unpack("<i", f.read(4))[0]
    header = 104 + comments + 8
    frame = 3 * (8 + 4 * natoms) + (56 if box else 0)
    return header, frame, nset


def truncate_dcd(path, n_frames):
    """Cut a DCD file back to its first ``n_frames`` frames (and fix the frame count)."""
    header, frame, _ = _dcd_layout(path)
    have = (Path(path).stat().st_size - header) // frame
    if have < n_frames:
        raise ParameterError(f"{path}: holds {have} frames, fewer than the {n_frames} its checkpoint expects")
    with open(path, "r+b") as f:
        f.truncate(header + n_frames * frame)
        f.seek(8)
        f.write(struct.pack("<i", n_frames))


class TrajectoryWriter:
    """DCD trajectory, one frame per output interval."""

    def __init__(self, path, topology, dt_frame, append_after=None):
        self.path = Path(path)
        if append_after is not None:
            truncate_dcd(self.path, append_after)
            self.file = open(self.path, "r+b")
            self.dcd = app.DCDFile(self.file, topology, dt_frame, append=True)
        else:
            self.file = open(self.path, "wb")
            self.dcd = app.DCDFile(self.file, topology, dt_frame)

    def write(self, positions):
        self.dcd.writeModel(np.asarray(positions, dtype=float))

    def flush(self):
        self.file.flush()
        os.fsync(self.file.fileno())

    def close(self):
        self.file.close()


class ObservablesWriter:
    """observables.h5: datasets ``strain`` [frames] and per-particle ``center_of_mass``,
    ``orientation`` [frames, particles, 3], ``orbit_constant``, ``reynolds_max``,
    ``bond_strain_max`` [frames, particles], ``tracer`` [frames, particles, 3]; of the whole
    suspension ``a2`` [frames, 3, 3], ``a4`` [frames, 3, 3, 3, 3], ``contacts``, ``min_gap``
    [frames]; attributes with the configuration, package version, engine, platform and scheme."""

    def __init__(self, path, n_particles, attrs=None, keep_frames=None):
        self.path = Path(path)
        self.n = n_particles
        self.pending = []
        if keep_frames is None:
            with h5py.File(self.path, "w") as f:
                f.create_dataset("strain", shape=(0,), maxshape=(None,), dtype="f8", chunks=(1024,))
                for name, tail in OBSERVABLE_SHAPES.items():
                    shape = (0, n_particles) + tail
                    f.create_dataset(name, shape=shape, maxshape=(None,) + shape[1:], dtype="f8",
                                     chunks=(64,) + shape[1:])
                for name, tail in SUSPENSION_SHAPES.items():
                    f.create_dataset(name, shape=(0,) + tail, maxshape=(None,) + tail, dtype="f8",
                                     chunks=(64,) + tail)
                for k, v in (attrs or {}).items():
                    f.attrs[k] = v
        else:
            with h5py.File(self.path, "a") as f:
                for name in ("strain",) + tuple(OBSERVABLE_SHAPES) + tuple(SUSPENSION_SHAPES):
                    if name not in f or f[name].shape[0] < keep_frames:
                        raise ParameterError(f"{self.path}: dataset {name!r} is missing or shorter than the "
                                         f"{keep_frames} frames its checkpoint expects")
                    f[name].resize(keep_frames, axis=0)

    def add(self, strain, obs):
        self.pending.append((strain, obs))

    def flush(self):
        if not self.pending:
            return
        with h5py.File(self.path, "a") as f:
            n0 = f["strain"].shape[0]
            n1 = n0 + len(self.pending)
            f["strain"].resize(n1, axis=0)
            f["strain"][n0:n1] = [s for s, _ in self.pending]
            for name in tuple(OBSERVABLE_SHAPES) + tuple(SUSPENSION_SHAPES):
                f[name].resize(n1, axis=0)
                f[name][n0:n1] = np.stack([o[name] for _, o in self.pending])
        self.pending = []

    def set_attr(self, key, value):
        with h5py.File(self.path, "a") as f:
            f.attrs[key] = value


def read_observables(path) -> dict:
    """All datasets and attributes of an observables.h5 file as numpy arrays / values."""
    with h5py.File(path, "r") as f:
        out = {k: f[k][()] for k in f.keys()}
        out["attrs"] = dict(f.attrs)
    return out


def save_checkpoint(path, engine_bytes: bytes, meta: dict):
    """Atomic write (temporary file + rename): a kill never leaves half a checkpoint."""
    buf = io.BytesIO()
    np.savez(buf, engine=np.frombuffer(engine_bytes, dtype=np.uint8), meta=json.dumps(meta))
    tmp = Path(str(path) + ".tmp")
    with open(tmp, "wb") as f:
        f.write(buf.getvalue())
        f.flush()
        os.fsync(f.fileno())
    os.replace(tmp, path)


def load_checkpoint(path):
    z = np.load(path)
    return z["engine"].tobytes(), json.loads(str(z["meta"]))
