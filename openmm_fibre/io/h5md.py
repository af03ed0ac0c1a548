"""observables.h5: the per-frame observables, and subunit positions by the H5MD conventions.

The file is one HDF5 file with two parts:

* the observables at the root, one dataset each, frames first: ``strain`` [frames];
  ``center_of_mass``, ``orientation``, ``tracer`` [frames, particles, 3]; ``orbit_constant``,
  ``reynolds_max``, ``bond_strain_max`` [frames, particles]; ``a2`` [frames, 3, 3], ``a4``
  [frames, 3, 3, 3, 3], ``contacts``, ``min_gap`` [frames]; run attributes on the root
  (:func:`openmm_fibre.io.output.read_observables` returns them as one flat dict);
* an H5MD 1.1 layout (``h5md`` group with version, author, creator; ``particles/all`` with
  ``position`` and ``velocity`` as step / time / value, unit ``nm`` and ``nm ps-1``, time = strain
  in OpenMM's ps, and ``box``: free space, or in periodic runs the triclinic edges of every frame,
  rows a, b, c), which MDAnalysis's H5MD reader opens beside ``topology.pdb``.

Both are appended at each flush (every checkpoint); a killed run loses only the frames since its
last checkpoint, and a resume cuts every dataset back to the checkpoint's frames.
"""

from __future__ import annotations

from pathlib import Path

import h5py
import numpy as np

from openmm_fibre import __version__
from openmm_fibre.analysis.observables import OBSERVABLE_SHAPES, SUSPENSION_SHAPES
from openmm_fibre.errors import RunError
from openmm_fibre.io.writers import Periodic, Writer

__all__ = ["ObservablesWriter", "H5MDWriter", "open_h5"]

OBSERVABLES = ("strain",) + tuple(OBSERVABLE_SHAPES) + tuple(SUSPENSION_SHAPES)


def open_h5(path, mode="a"):
    """h5py.File(path, mode), with a damaged or missing file reported on one line naming it."""
    if mode != "w" and not Path(path).is_file():
        raise RunError(f"{path}: missing (deleted?); the observables cannot be read or written")
    try:
        return h5py.File(path, mode)
    except OSError as e:
        reason = str(e).split("(", 1)[-1].rstrip(")") if "(" in str(e) else str(e)
        raise RunError(f"{path}: not a readable HDF5 file ({reason.strip()}); the file is damaged or truncated") from None


def _extendable(group, name, tail, dtype="f8", chunk=64):
    return group.create_dataset(name, shape=(0,) + tuple(tail), maxshape=(None,) + tuple(tail), dtype=dtype,
                                chunks=(chunk,) + tuple(tail))


def _cut(f, names, n, path):
    for name in names:
        if name not in f or f[name].shape[0] < n:
            raise RunError(f"{path}: dataset {name!r} is missing or shorter than the {n} frames its checkpoint expects")
        f[name].resize(n, axis=0)


class ObservablesWriter(Writer):
    """The observables of every frame, and the run's attributes, into ``observables.h5``.

    Parameters
    ----------
    path : path-like, optional
        The file; default ``observables.h5`` in the run folder.
    trigger : Periodic, optional
        Which frames (default every frame).
    """

    def __init__(self, path=None, trigger=None):
        self.path = None if path is None else Path(path)
        self.trigger = trigger or Periodic()
        self.pending = []

    def start(self, run, resume_frame):
        if self.path is None:
            self.path = Path(run.folder) / "observables.h5"
        self.create(len(run.particles), run.attrs) if resume_frame is None else self.cut(self.trigger.count(resume_frame))

    def create(self, n_particles, attrs):
        with open_h5(self.path, "w") as f:
            _extendable(f, "strain", (), chunk=1024)
            for name, tail in OBSERVABLE_SHAPES.items():
                _extendable(f, name, (n_particles,) + tail)
            for name, tail in SUSPENSION_SHAPES.items():
                _extendable(f, name, tail)
            h5md = f.create_group("h5md")
            h5md.attrs["version"] = np.array([1, 1])
            h5md.create_group("author").attrs["name"] = "openmm-fibre user"
            creator = h5md.create_group("creator")
            creator.attrs["name"] = "openmm-fibre"
            creator.attrs["version"] = __version__
            for k, v in (attrs or {}).items():
                f.attrs[k] = v

    def cut(self, n):
        with open_h5(self.path) as f:
            _cut(f, OBSERVABLES, n, self.path)

    def write(self, frame):
        self.add(frame.strain, frame.observables)

    def add(self, strain, obs):
        self.pending.append((strain, obs))

    def flush(self):
        if not self.pending:
            return
        with open_h5(self.path) as f:
            n0 = f["strain"].shape[0]
            n1 = n0 + len(self.pending)
            f["strain"].resize(n1, axis=0)
            f["strain"][n0:n1] = [s for s, _ in self.pending]
            for name in OBSERVABLES[1:]:
                f[name].resize(n1, axis=0)
                f[name][n0:n1] = np.stack([o[name] for _, o in self.pending])
        self.pending = []

    def set_attr(self, key, value):
        with open_h5(self.path) as f:
            f.attrs[key] = value

    def finish(self, run):
        with open_h5(self.path) as f:
            for k, v in run.final_attrs.items():
                f.attrs[k] = v


class H5MDWriter(Writer):
    """Subunit positions and velocities into ``observables.h5`` by H5MD (``particles/all``).

    Positions and velocities are stored in single precision, as the DCD file does (readers
    compare them to float32 anyway); the box edges in double.
    """

    def __init__(self, trigger=None, name="observables.h5", group="all"):
        self.trigger = trigger or Periodic()
        self.name, self.group = name, group
        self.pending = []

    def _datasets(self):
        names = []
        for q in ("position", "velocity"):
            names += [f"particles/{self.group}/{q}/{k}" for k in ("step", "time", "value")]
        if self.periodic:
            names += [f"particles/{self.group}/box/edges/{k}" for k in ("step", "time", "value")]
        return names

    def start(self, run, resume_frame):
        self.path = Path(run.folder) / self.name
        self.periodic = run.cell is not None
        n = len(run.layout.positions)
        with open_h5(self.path) as f:
            if resume_frame is not None:
                _cut(f, self._datasets(), self.trigger.count(resume_frame), self.path)
                return
            g = f.require_group("particles").create_group(self.group)
            box = g.create_group("box")
            box.attrs["dimension"] = 3
            box.attrs["boundary"] = np.array([b"periodic" if self.periodic else b"none"] * 3)
            for q, unit in (("position", "nm"), ("velocity", "nm ps-1")):
                e = g.create_group(q)
                _extendable(e, "step", (), dtype="i8", chunk=1024)
                _extendable(e, "time", (), chunk=1024).attrs["unit"] = "ps"
                _extendable(e, "value", (n, 3), dtype="f4", chunk=16).attrs["unit"] = unit
            if self.periodic:
                e = box.create_group("edges")
                _extendable(e, "step", (), dtype="i8", chunk=1024)
                _extendable(e, "time", (), chunk=1024).attrs["unit"] = "ps"
                _extendable(e, "value", (3, 3), chunk=1024).attrs["unit"] = "nm"

    def write(self, frame):
        self.pending.append((frame.index, frame.strain, np.asarray(frame.positions, np.float32),
                             np.asarray(frame.velocities, np.float32), frame.box))

    def flush(self):
        if not self.pending:
            return
        steps = np.array([p[0] for p in self.pending])
        times = np.array([p[1] for p in self.pending])
        with open_h5(self.path) as f:
            g = f[f"particles/{self.group}"]
            columns = [("position", 2), ("velocity", 3)] + ([("box/edges", 4)] if self.periodic else [])
            for q, k in columns:
                e = g[q]
                n0 = e["value"].shape[0]
                n1 = n0 + len(self.pending)
                for name, data in (("step", steps), ("time", times), ("value", np.stack([p[k] for p in self.pending]))):
                    e[name].resize(n1, axis=0)
                    e[name][n0:n1] = data
        self.pending = []
