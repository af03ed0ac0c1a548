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
    # Rheology (analysis.rheology): the summed first moment sum R F of the fluid's forces on the
    # subunits about each particle's centroid (eq. 2.12 without 1/V), the particle stress (that
    # over the cell volume; NaN in free space), the TIF-PTG stress of eq. 2.11 (the whole
    # deviatoric stress, solvent included; NaN without a cell, whose volume fraction it needs, or
    # an aspect ratio), and from each of the two, [TIF, particle]: the relative viscosity
    # (shear: sigma_xy / (eta rate); uniaxial / planar extension: the extensional viscosity over
    # eta) and the normal stress coefficients [Psi_1, Psi_2] / eta (shear only; NaN otherwise).
    "stresslet_sum": (3, 3),
    "particle_stress": (3, 3),
    "tif_stress": (3, 3),
    "viscosity": (2,),
    "normal_stress_coefficients": (2, 2),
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

    def __init__(self, particles, layout, viscosity, *, flow=None, cell=None, aspect_ratio=None):
        """``aspect_ratio``: one a_r for every particle's orbit constant and TIF stress (the chain
        method's stated a_r); default each particle's free-draining effective aspect ratio for
        the orbit constant and its built ``aspect_ratio`` (if every particle has one) for TIF."""
        self.particles = list(particles)
        self.offsets = layout.offsets
        self.viscosity = float(viscosity)
        self.aspect = np.array([p.effective_aspect_ratio if aspect_ratio is None else aspect_ratio
                                for p in self.particles])
        self.rheology = _Rheology(self.particles, layout, viscosity, flow, cell, aspect_ratio)
        b = layout.bonds
        self.bi, self.bj = (b[:, 0], b[:, 1]) if len(b) else (np.zeros(0, int),) * 2
        self.r0 = layout.rest_lengths
        self.bond_particle = layout.particle_of[self.bi] if len(b) else np.zeros(0, int)
        self.mass = layout.mass
        self.radius = layout.radius

    def __call__(self, x, v, contacts=(0, np.inf), forces=None) -> dict:
        """Observables of one frame; ``contacts`` = (contact events, smallest gap) as
        :meth:`FibreSimulation.contacts` measures them; ``forces`` the fluid's force on each
        subunit (:meth:`Engine.fluid_forces`; without it the particle stress is NaN)."""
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
        out.update(self.rheology(x, forces, out["orientation"], out["a4"]))
        return out


class _Rheology:
    """The rheology columns of :data:`SUSPENSION_SHAPES` for one frame."""

    def __init__(self, particles, layout, viscosity, flow, cell, aspect_ratio):
        from openmm_fibre.capabilities import flow_kind

        self.offsets = np.asarray(layout.offsets)
        self.viscosity = float(viscosity)
        self.volume = None if cell is None else float(cell.volume)
        self.flow = flow
        self.kind = None
        if flow is not None and hasattr(flow, "unit_gradient"):
            K = np.asarray(flow.unit_gradient)
            if flow_kind(flow) == "shear":
                self.kind = "shear"
            elif np.allclose(K, np.diag([1.0, -0.5, -0.5])):
                self.kind = "uniaxial"
            elif np.allclose(K, np.diag([1.0, -1.0, 0.0])):
                self.kind = "planar"
        ratios = [aspect_ratio] if aspect_ratio is not None else [getattr(p, "aspect_ratio", None) for p in particles]
        self.tif_aspect = None
        if ratios and all(r is not None and r > 2.25 for r in ratios) and len(set(ratios)) == 1:
            self.tif_aspect = float(ratios[0])
        self.phi = None
        if cell is not None:
            from openmm_fibre.particles.suspension import volume_fraction

            self.phi = volume_fraction(particles, cell.size)

    def _material(self, sigma, rate):
        """(relative viscosity, [Psi_1, Psi_2]) of a deviatoric stress (solvent included)."""
        from openmm_fibre.analysis.rheology import extensional_viscosity, shear_functions

        nan2 = np.full(2, np.nan)
        if self.kind == "shear":
            sf = shear_functions(sigma, rate)
            return sf.viscosity / self.viscosity, np.array([sf.psi1, sf.psi2]) / self.viscosity
        if self.kind in ("uniaxial", "planar"):
            return extensional_viscosity(sigma, rate, self.kind) / self.viscosity, nan2
        return np.nan, nan2

    def __call__(self, x, forces, orientations, a4) -> dict:
        from openmm_fibre.analysis.rheology import particle_stress, tif_stress

        nan33 = np.full((3, 3), np.nan)
        out = {"stresslet_sum": nan33, "particle_stress": nan33, "tif_stress": nan33,
               "viscosity": np.full(2, np.nan), "normal_stress_coefficients": np.full((2, 2), np.nan)}
        if forces is not None:
            out["stresslet_sum"] = particle_stress(x, forces, self.offsets, 1.0).tensor
        if self.flow is None or not hasattr(self.flow, "unit_gradient"):
            return out   # a field flow has no one rate of strain to divide by
        rate = float(self.flow.rate)
        D = 0.5 * (self.flow.gradient + self.flow.gradient.T)
        if forces is not None:
            if self.volume is not None:
                tau_p = out["stresslet_sum"] / self.volume
                out["particle_stress"] = tau_p
                sym = 0.5 * (tau_p + tau_p.T)
                out["viscosity"][1], out["normal_stress_coefficients"][1] = self._material(
                    2 * self.viscosity * D + sym, rate)
        if self.phi is not None and self.tif_aspect is not None and np.all(np.isfinite(orientations)):
            tau = tif_stress(None, self.flow.gradient, self.phi, self.tif_aspect, self.viscosity, a4=a4)
            out["tif_stress"] = tau
            out["viscosity"][0], out["normal_stress_coefficients"][0] = self._material(tau, rate)
        return out
