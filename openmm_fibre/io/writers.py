"""What a run writes, as small writer objects on strain triggers, and the registry of formats.

A run produces one :class:`Frame` per ``[output] interval`` of strain (frame 0 is the initial
configuration). Each writer has a :class:`Periodic` trigger counted in frames, in the manner of
OpenMM's reporters (``describeNextReport`` / ``report``) and HOOMD's ``trigger.Periodic``; the
runner (:func:`openmm_fibre.runner.run_scenario`) hands every frame to the writers whose trigger
fires, flushes them all before each checkpoint, and calls :meth:`Writer.finish` at the end.

Adding an output format takes a module with a :class:`Writer` subclass and one line in
:data:`FORMATS` (``"gsd": "openmm_fibre.io.gsd:GSDWriter"``); the module is imported only when
a run asks for that format, so optional packages stay optional.

Resume: a writer told to continue after checkpoint frame ``k`` keeps exactly the frames its
trigger fired for in ``0..k`` (:meth:`Periodic.count`) and drops any written after the
checkpoint, so a resumed run has no missing or duplicated frames.
"""

from __future__ import annotations

import importlib
import os
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from openmm_fibre.errors import ParameterError, RunError

__all__ = ["Frame", "Periodic", "RunFiles", "Writer", "FileWriter", "PlotsWriter", "FORMATS", "DEFAULT_FORMATS", "writer_class"]

# name -> "module:Class"; the order is the order writers start, write and flush in (the
# observables writer creates observables.h5 before "h5md" adds its groups to it).
FORMATS = {
    "observables": "openmm_fibre.io.h5md:ObservablesWriter",
    "dcd": "openmm_fibre.io.dcd:DCDWriter",
    "h5md": "openmm_fibre.io.h5md:H5MDWriter",
    "gsd": "openmm_fibre.io.gsd:GSDWriter",
}
# What a run writes unless told otherwise (observables.h5 is always written: resume reads it).
DEFAULT_FORMATS = ("dcd", "h5md")


def writer_class(name):
    """The writer class registered as ``name`` in :data:`FORMATS` (imported now)."""
    if name not in FORMATS:
        raise ParameterError(f"unknown output format {name!r}; valid formats: {', '.join(sorted(FORMATS))}")
    module, cls = FORMATS[name].split(":")
    return getattr(importlib.import_module(module), cls)


@dataclass(frozen=True)
class Periodic:
    """Fires at frames ``phase, phase + period, ...`` (HOOMD's ``trigger.Periodic``, in frames).

    Parameters
    ----------
    period : int
        Frames between firings (>= 1); a strain interval is ``period * [output] interval``.
    phase : int
        First frame it fires at.
    final : bool
        Also fire at the run's last frame (checkpoints: the end is always saved).
    """

    period: int = 1
    phase: int = 0
    final: bool = False

    def __post_init__(self):
        if int(self.period) != self.period or self.period < 1:
            raise ParameterError(f"a trigger period must be a whole number of frames >= 1, got {self.period}")

    @classmethod
    def every_strain(cls, interval, frame_interval, **kw):
        """A trigger every ``interval`` strain, a whole number of frames of ``frame_interval`` strain."""
        k = interval / frame_interval
        if abs(k - round(k)) > 1e-9 * max(k, 1) or round(k) < 1:
            raise ParameterError(f"a writer's strain interval {interval:g} must be a whole number (>= 1) of output "
                                 f"intervals {frame_interval:g}")
        return cls(int(round(k)), **kw)

    def __call__(self, frame: "Frame") -> bool:
        i = frame.index - self.phase
        return (i >= 0 and i % self.period == 0) or (self.final and frame.last)

    def next_after(self, index: int) -> int:
        """The first frame after ``index`` it fires at (OpenMM's describeNextReport, in frames)."""
        if index < self.phase:
            return self.phase
        return index + self.period - (index - self.phase) % self.period

    def count(self, index: int) -> int:
        """How many frames in ``0..index`` it fired at (the frames a file keeps on resume)."""
        return 0 if index < self.phase else (index - self.phase) // self.period + 1


@dataclass(frozen=True)
class Frame:
    """One output frame: what every writer may need.

    Attributes
    ----------
    index : int
        Frame number, 0 for the initial configuration.
    strain : float
        Accumulated strain (non-dimensional time for unit rate).
    positions, velocities : (N, 3) arrays
        Subunit positions (nm = subunit radii; particles whole) and velocities.
    observables : dict
        :class:`openmm_fibre.analysis.observables.FrameObservables` of this frame.
    box : (3, 3) array or None
        Lattice vectors a, b, c (rows) of a periodic cell, b tilted by the Lees-Edwards offset in
        reduced form (:meth:`PeriodicCell.box_vectors`); None in free space.
    last : bool
        The run's last frame (its strain reached, or it ended early).
    ended : str or None
        Why the run ended before its strain (a particle left a field's mesh).
    """

    index: int
    strain: float
    positions: np.ndarray
    velocities: np.ndarray
    observables: dict
    box: np.ndarray | None = None
    last: bool = False
    ended: str | None = None


@dataclass
class RunFiles:
    """What writers know about the run: folder, topology, particles, cell and attributes.

    Attributes
    ----------
    folder : Path
    topology : openmm.app.Topology
    layout : SubunitLayout
        Global subunit arrays (radii, bonds, particle of each subunit).
    particles : list of Species
    frame_interval : float
        Strain between output frames.
    cell : PeriodicCell or None
    attrs : dict
        Run attributes written into observables.h5 at the start.
    final_attrs : dict
        Attributes set at the end (wall time, solver statistics, ``complete``); filled by the runner.
    """

    folder: Path
    topology: object
    layout: object
    particles: list
    frame_interval: float
    cell: object = None
    attrs: dict = field(default_factory=dict)
    final_attrs: dict = field(default_factory=dict)


class Writer:
    """One output on a trigger. Subclasses set :attr:`trigger` and override the hooks they need.

    The runner calls, in order: :meth:`start` (new file, or cut back for a resume after
    checkpoint frame ``resume_frame``), :meth:`write` for every frame the trigger fires at,
    :meth:`flush` before each checkpoint (the data must then be on disk), :meth:`finish` when the
    run has reached its end (not on a failure), and :meth:`close` always.
    """

    trigger = Periodic()

    def start(self, run: RunFiles, resume_frame: int | None):
        pass

    def write(self, frame: Frame):
        pass

    def flush(self):
        pass

    def finish(self, run: RunFiles):
        pass

    def close(self):
        pass


class FileWriter(Writer):
    """A writer holding one file open for the whole run (a DCD or GSD file).

    :meth:`check_file` notices that the file was deleted or replaced under the run (the open
    descriptor then writes into a file nobody can read). A deleted file whose descriptor the
    writer holds (``raw``, a Python file object) is written back from it before the run stops,
    so no frame is lost.
    """

    path: Path
    file = None
    raw = None

    def _remember(self):
        self._inode = os.fstat(self.raw.fileno()).st_ino if self.raw is not None else os.stat(self.path).st_ino

    def check_file(self):
        try:
            same = os.stat(self.path).st_ino == self._inode
        except FileNotFoundError:
            same = None
        if same:
            return
        try:
            if same is None and self.raw is not None:
                # Deleted: the data is still reachable through the open descriptor; put it back.
                self.raw.flush()
                with open(self.raw.fileno(), "rb", closefd=False) as src, open(self.path, "xb") as out:
                    src.seek(0)
                    while chunk := src.read(1 << 20):
                        out.write(chunk)
                why = "deleted during the run; its frames were written back and the run stopped (continue it with --resume)"
            else:
                what = "deleted" if same is None else "replaced by another file"
                why = (f"{what} during the run; the frames written to it are lost and the run stopped "
                       "(start it again with --overwrite)")
        finally:
            self.close()   # nothing more goes into a file nobody can read
        raise RunError(f"{self.path}: {why}")


class PlotsWriter(Writer):
    """The run's plots (:func:`openmm_fibre.io.plots.plot_run`), drawn once at the end from the files."""

    trigger = Periodic(period=1, phase=1 << 62)   # never per frame

    def __init__(self, field=None):
        # The flow field of a field run (its walls are drawn on the tracer paths), or None.
        self.field = field

    def finish(self, run):
        from openmm_fibre.io.plots import plot_run

        plot_run(run.folder, field=self.field)
