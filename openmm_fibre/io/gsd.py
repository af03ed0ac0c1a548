"""trajectory.gsd: HOOMD's GSD format (package ``gsd``, optional: ``formats = ["gsd"]``).

One GSD frame per output frame: ``particles.position`` and ``velocity`` (float32, nm = subunit
radii, particles whole: never wrapped into the box), ``configuration.step`` = the frame index and
``configuration.box``. Frame 0 also holds what does not change (GSD readers take it from frame 0
when a later frame leaves it out): ``particles.diameter`` = 2a, ``particles.body`` = the index of
the particle a subunit belongs to, ``particles.types`` / ``typeid`` = the particles' names,
``bonds.group`` with one bond type.

The box follows HOOMD's convention [Lx, Ly, Lz, xy, xz, yz] with lattice vectors a1 = (Lx, 0, 0),
a2 = (xy Ly, Ly, 0), a3 = (xz Lz, yz Lz, Lz): in a periodic cell xy = delta / Ly, delta the
Lees-Edwards offset in reduced form (:meth:`openmm_fibre.flows.cell.PeriodicCell.box_vectors`).
In free space there is no box: a cube around the origin just holding every subunit is written,
so that viewers show the particles.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from openmm_fibre.errors import RunError
from openmm_fibre.io.writers import FileWriter, Periodic

__all__ = ["GSDWriter", "hoomd_box"]


def _gsd():
    try:
        import gsd.hoomd
    except ImportError:
        raise RunError("output format 'gsd' needs the package gsd (pip install gsd); it is not installed") from None
    return gsd.hoomd


def hoomd_box(box, positions=None):
    """HOOMD's [Lx, Ly, Lz, xy, xz, yz] of lattice rows a, b, c (a along x, b in the xy plane);
    with ``box`` None the smallest cube about the origin holding ``positions`` (plus one radius)."""
    if box is None:
        side = 2.0 * (np.abs(positions).max() + 1.0) if len(positions) else 2.0
        return [side, side, side, 0.0, 0.0, 0.0]
    a, b, c = np.asarray(box, float)
    return [a[0], b[1], c[2], b[0] / b[1], c[0] / c[2], c[1] / c[2]]


class GSDWriter(FileWriter):
    """Frames into ``trajectory.gsd`` (appended on resume).

    Parameters
    ----------
    trigger : Periodic, optional
        Which frames (default every frame).
    name : str
        File name inside the run folder.
    """

    def __init__(self, trigger=None, name="trajectory.gsd"):
        self.trigger = trigger or Periodic()
        self.name = name
        self.hoomd = _gsd()
        self.file = None

    def start(self, run, resume_frame):
        self.path = Path(run.folder) / self.name
        layout = run.layout
        names = [p.name for p in run.particles]
        self.types = list(dict.fromkeys(names))
        self.typeid = np.array([self.types.index(names[k]) for k in layout.particle_of], np.uint32)
        self.body = np.asarray(layout.particle_of, np.int32)
        self.diameter = 2.0 * np.asarray(layout.radius, np.float32)
        self.bonds = np.unique(np.sort(np.asarray(layout.bonds).reshape(-1, 2), axis=1), axis=0).astype(np.uint32)
        if resume_frame is None:
            self.file = self.hoomd.open(self.path, "w")
        else:
            self._cut(self.trigger.count(resume_frame))
            self.file = self.hoomd.open(self.path, "r+")
        self.static_done = resume_frame is not None and self.trigger.count(resume_frame) > 0
        self._remember()

    def _cut(self, n):
        """Keep the first n frames (GSD cannot truncate: the file is rewritten when longer)."""
        if not self.path.is_file():
            raise RunError(f"{self.path}: missing; the run cannot be resumed without it")
        with self.hoomd.open(self.path, "r") as f:
            have = len(f)
            if have < n:
                raise RunError(f"{self.path}: holds {have} frames, fewer than the {n} its checkpoint expects")
            if have == n:
                return
            frames = [f[i] for i in range(n)]
        tmp = self.path.with_suffix(".gsd.tmp")
        with self.hoomd.open(tmp, "w") as out:
            for fr in frames:
                out.append(fr)
        tmp.replace(self.path)

    def write(self, frame):
        if self.file is None:
            return
        g = self.hoomd.Frame()
        g.configuration.step = int(frame.index)
        g.configuration.box = hoomd_box(frame.box, frame.positions)
        n = len(frame.positions)
        g.particles.N = n
        g.particles.position = np.asarray(frame.positions, np.float32)
        g.particles.velocity = np.asarray(frame.velocities, np.float32)
        if not self.static_done:
            self.static_done = True
            g.particles.types = self.types
            g.particles.typeid = self.typeid
            g.particles.diameter = self.diameter
            g.particles.body = self.body
            g.bonds.N = len(self.bonds)
            g.bonds.types = ["bond"]
            g.bonds.typeid = np.zeros(len(self.bonds), np.uint32)
            g.bonds.group = self.bonds
        self.file.append(g)

    def flush(self):
        if self.file is None:
            return
        self.file.flush()
        self.check_file()

    def close(self):
        if self.file is not None:
            self.file.close()
            self.file = None
