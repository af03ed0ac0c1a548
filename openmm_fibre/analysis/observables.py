"""Per-frame observables of every particle: centre of mass, orientation, orbit constant, Reynolds
number, tracer position and the largest bond strain (for blow-up detection)."""

from __future__ import annotations

import numpy as np

from openmm_fibre.analysis.orientation import orbit_constant, orientation_tensors, orientation_vector, subunit_reynolds

__all__ = ["FrameObservables", "OBSERVABLE_SHAPES", "SUSPENSION_SHAPES"]

# name -> per-frame shape suffix after (particles,)
OBSERVABLE_SHAPES = {
    "center_of_mass": (3,),
    "orientation": (3,),
    "orbit_constant": (),
    "reynolds_max": (),
    "tracer": (3,),
    "bond_strain_max": (),
}

# name -> per-frame shape of quantities of the whole suspension (not per particle): orientation
# tensors a2, a4 over all particles (eq. 2.7), contact events (pairs of different particles with a
# gap below the contact gap) and the smallest gap between different particles (inf if none is
# within the lubrication cutoff, or without interactions).
SUSPENSION_SHAPES = {
    "a2": (3, 3),
    "a4": (3, 3, 3, 3),
    "contacts": (),
    "min_gap": (),
}


class FrameObservables:
    """Computes the observables of one frame from positions and velocities.

    The orbit constant (eq. 2.4) uses each particle's free-draining effective aspect ratio
    (:attr:`Species.effective_aspect_ratio`), the ratio at which a rigid copy follows Jeffery's
    equation exactly. The tracer is each particle's subunit 0 (the thesis's subunit "#1").
    A sphere (one subunit) has no orientation: its orientation and orbit constant are NaN, and
    the orientation tensors a2, a4 average over the other particles (NaN if there are none).

    ``bond_strain_max`` measures every listed bond, |r - d| / d. Bonds of zero stiffness do
    not exist here: a :class:`~openmm_fibre.particles.species.Species` refuses them, so a bond
    that stretches is always a bond that holds.
    """

    def __init__(self, particles, layout, viscosity):
        self.particles = list(particles)
        self.offsets = layout.offsets
        self.viscosity = float(viscosity)
        self.aspect = np.array([p.effective_aspect_ratio for p in self.particles])
        b = layout.bonds
        self.bi, self.bj = (b[:, 0], b[:, 1]) if len(b) else (np.zeros(0, int),) * 2
        self.r0 = layout.rest_lengths
        self.bond_particle = layout.particle_of[self.bi] if len(b) else np.zeros(0, int)
        self.mass = layout.mass
        self.radius = layout.radius

    def __call__(self, x, v, contacts=(0, np.inf)) -> dict:
        """Observables of one frame; ``contacts`` = (contact events, smallest gap) as
        :meth:`FibreSimulation.contacts` measures them."""
        P = len(self.particles)
        out = {k: np.zeros((P,) + s) for k, s in OBSERVABLE_SHAPES.items()}
        re = subunit_reynolds(np.linalg.norm(v, axis=1), self.mass, self.radius, self.viscosity)
        for k, (sp, a, b) in enumerate(zip(self.particles, self.offsets[:-1], self.offsets[1:])):
            xs = x[a:b]
            out["center_of_mass"][k] = xs.mean(axis=0)
            out["orientation"][k] = orientation_vector(xs, sp.orientation_kind, sp.orientation_ref)
            out["reynolds_max"][k] = re[a:b].max()
            out["tracer"][k] = xs[0]
        out["orbit_constant"] = np.array([orbit_constant(P, r) if sp.has_orientation else np.nan
                                          for sp, P, r in zip(self.particles, out["orientation"], self.aspect)])
        if len(self.bi):
            r = np.linalg.norm(x[self.bj] - x[self.bi], axis=1)
            strain = np.abs(r - self.r0) / self.r0
            np.maximum.at(out["bond_strain_max"], self.bond_particle, strain)
        out["a2"], out["a4"] = orientation_tensors(out["orientation"])
        out["contacts"] = np.asarray(float(contacts[0]))
        out["min_gap"] = np.asarray(float(contacts[1]))
        return out
