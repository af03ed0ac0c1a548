"""trajectory.dcd: subunit positions, one frame per trigger, with the Lees-Edwards box in periodic runs.

Lengths are OpenMM's nm with one subunit radius = 1 nm (10 Angstrom in the file). The header's
time step is the strain between written frames, in OpenMM's picoseconds, so readers that use it
(MDAnalysis: ``u.trajectory.time``) report strain. Periodic runs carry a unit cell in every frame:
the cell's edges and the tilt of b by the shear offset in reduced form
(:meth:`openmm_fibre.flows.cell.PeriodicCell.box_vectors`), which mdtraj returns as
``unitcell_vectors``.
"""

from __future__ import annotations

import os
import struct
from pathlib import Path

import numpy as np
import openmm as mm
import openmm.app as app
import openmm.unit as unit

from openmm_fibre.errors import RunError
from openmm_fibre.io.writers import FileWriter, Periodic

__all__ = ["DCDWriter", "truncate_dcd", "dcd_layout"]

_HEADER_FIXED = 104   # bytes before the title block's length word (the 84-byte block + its title length)
_CELL_BYTES = 56      # one unit-cell record: 4 + 6 doubles + 4


def dcd_layout(path):
    """(header bytes, bytes per frame, frame count in the header) of a DCD file, with or
    without unit-cell records."""
    with open(path, "rb") as f:
        head = f.read(100)
        if len(head) < 100 or head[4:8] != b"CORD":
            raise RunError(f"{path}: not a DCD trajectory (bad header)")
        nset = struct.unpack("<i", head[8:12])[0]
        box = struct.unpack("<i", head[48:52])[0]
        f.seek(92)
        comments = struct.unpack("<i", f.read(4))[0]
        f.seek(_HEADER_FIXED + comments)
        natoms = struct.unpack("<i", f.read(4))[0]
    header = _HEADER_FIXED + comments + 8
    frame = 3 * (8 + 4 * natoms) + (_CELL_BYTES if box else 0)
    return header, frame, nset


def truncate_dcd(path, n_frames):
    """Cut a DCD file back to its first ``n_frames`` frames and fix the frame count and last
    step in the header (frames with unit-cell records included)."""
    header, frame, _ = dcd_layout(path)
    have = (Path(path).stat().st_size - header) // frame
    if have < n_frames:
        raise RunError(f"{path}: holds {have} frames, fewer than the {n_frames} its checkpoint expects")
    with open(path, "r+b") as f:
        f.seek(12)
        first, interval = struct.unpack("<ii", f.read(8))
        f.truncate(header + n_frames * frame)
        f.seek(8)
        f.write(struct.pack("<i", n_frames))
        f.seek(20)
        f.write(struct.pack("<i", first + max(n_frames - 1, 0) * interval))


class DCDWriter(FileWriter):
    """Subunit positions into ``trajectory.dcd`` (OpenMM's :class:`openmm.app.DCDFile`).

    Parameters
    ----------
    trigger : Periodic, optional
        Which frames to write (default every frame).
    name : str
        File name inside the run folder.
    """

    def __init__(self, trigger=None, name="trajectory.dcd"):
        self.trigger = trigger or Periodic()
        self.name = name

    def start(self, run, resume_frame):
        self.path = Path(run.folder) / self.name
        self.topology = run.topology
        if run.cell is not None and self.topology.getPeriodicBoxVectors() is None:
            # A periodic Topology makes DCDFile write a unit cell with every frame.
            self.topology.setPeriodicBoxVectors([mm.Vec3(*v) for v in run.cell.box_vectors(0.0)] * unit.nanometer)
        # Strain per written frame, as OpenMM's time unit: readers' time axis is then the strain.
        dt = self.trigger.period * run.frame_interval * unit.picosecond
        if resume_frame is None:
            self.file = open(self.path, "w+b")   # readable too: a deleted file is read back from it
            self.dcd = app.DCDFile(self.file, self.topology, dt)
        else:
            if not self.path.is_file():
                raise RunError(f"{self.path}: missing; the run cannot be resumed without its trajectory")
            truncate_dcd(self.path, self.trigger.count(resume_frame))
            self.file = open(self.path, "r+b")
            self.dcd = app.DCDFile(self.file, self.topology, dt, append=True)
        self.raw = self.file
        self._remember()

    def write(self, frame):
        if self.file is None:
            return
        box = None if frame.box is None else [mm.Vec3(*v) for v in frame.box] * unit.nanometer
        self.dcd.writeModel(np.asarray(frame.positions, dtype=float), periodicBoxVectors=box)

    def flush(self):
        if self.file is None:
            return
        self.file.flush()
        os.fsync(self.file.fileno())
        self.check_file()

    def close(self):
        if self.file is not None:
            self.file.close()
        self.file = self.raw = None
