"""An OpenMM reporter writing this package's observables file, for users of ``openmm.app.Simulation``.

With the System of :func:`openmm_fibre.engines.openmm.system.build_system` and a Stokes
integrator (:mod:`openmm_fibre.engines.openmm.integrators`), ``openmm.app.Simulation`` drives the
run and :class:`ObservablesReporter` writes the same ``observables.h5`` root datasets a
scenario run writes (``strain``, ``orientation``, ``orbit_constant``, ``a2``, ``a4``, ...), read
back by :func:`openmm_fibre.io.output.read_observables`. The strain is the integrator's
``strain`` global, so flow reversals and rate changes are reported as the run's own axis.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import openmm.unit as unit

from openmm_fibre import __version__
from openmm_fibre.analysis.observables import FrameObservables
from openmm_fibre.io.h5md import ObservablesWriter

__all__ = ["ObservablesReporter"]


class ObservablesReporter:
    """Per-frame observables of every particle into an HDF5 file (OpenMM's reporter protocol).

    Parameters
    ----------
    file : path-like
        The HDF5 file to create (replaced if it exists).
    reportInterval : int
        Steps between reports (a step covers the integrator's ``strain_step`` of strain).
    psys : ParticleSystem
        What :func:`~openmm_fibre.engines.openmm.system.build_system` returned for this System.
    viscosity : float
        Solvent viscosity eta (for the subunit Reynolds numbers).
    flush_every : int
        Reports kept in memory before they are appended to the file; :meth:`close` writes the rest.

    Notes
    -----
    Positions must be the particles' whole, unwrapped positions: the reporter asks OpenMM not to
    wrap them into a periodic box. Contacts and gaps between particles (``contacts``,
    ``min_gap``) are written as 0 and inf: they need the run's interaction settings.
    """

    def __init__(self, file, reportInterval, psys, viscosity, flush_every=100):
        if int(reportInterval) != reportInterval or reportInterval < 1:
            raise ValueError(f"reportInterval must be a whole number of steps >= 1, got {reportInterval}")
        self.path = Path(file)
        self.interval = int(reportInterval)
        self.flush_every = int(flush_every)
        particles = list(psys.particles)
        self.observe = FrameObservables(particles, psys.layout, viscosity)
        self.writer = ObservablesWriter(self.path)
        self.writer.create(len(particles), {
            "version": __version__, "viscosity": float(viscosity), "engine": "openmm.app.Simulation",
            "particle_names": json.dumps([p.name for p in particles]),
            "orbit_aspect_ratio": [p.effective_aspect_ratio for p in particles],
            "aspect_ratio": [np.nan if p.aspect_ratio is None else p.aspect_ratio for p in particles],
            "subunit_mass": [p.mass for p in particles], "complete": False})

    def describeNextReport(self, simulation):
        """Steps to the next report and what it needs (positions and velocities, unwrapped)."""
        steps = self.interval - simulation.currentStep % self.interval
        return {"steps": steps, "periodic": False, "include": ["positions", "velocities"]}

    def report(self, simulation, state):
        """Compute and keep the observables of this state; append them every ``flush_every``."""
        x = state.getPositions(asNumpy=True).value_in_unit(unit.nanometer)
        v = state.getVelocities(asNumpy=True).value_in_unit(unit.nanometer / unit.picosecond)
        strain = simulation.integrator.getGlobalVariableByName("strain")
        self.writer.add(strain, self.observe(np.asarray(x), np.asarray(v)))
        if len(self.writer.pending) >= self.flush_every:
            self.writer.flush()

    def close(self):
        """Write what is kept and mark the file complete."""
        self.writer.flush()
        self.writer.set_attr("complete", True)

    def __del__(self):
        try:
            self.writer.flush()
        except Exception:
            pass
