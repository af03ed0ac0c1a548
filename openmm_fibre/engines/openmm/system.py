"""Turning particles into an OpenMM System and Topology (an explicit step, STYLE.md rule 2)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import openmm as mm
import openmm.app as app

from openmm_fibre.engines.openmm.forces import bending_forces, bond_force
from openmm_fibre.particles.species import Species, combine

__all__ = ["ParticleSystem", "build_system", "build_topology"]


@dataclass(eq=False)
class ParticleSystem:
    """An OpenMM System of several particles, with its Topology and global subunit arrays."""

    system: mm.System
    topology: app.Topology
    particles: list
    layout: dict

    @property
    def n_subunits(self) -> int:
        return len(self.layout.positions)


def build_topology(particles) -> app.Topology:
    """One chain, one residue per particle, one atom (element None) per subunit, bonds included
    so that trajectory readers and DCD writers keep each particle whole."""
    top = app.Topology()
    chain = top.addChain("A")
    for k, p in enumerate(particles):
        res = top.addResidue((p.name[:3] or "PRT").upper(), chain, id=str(k + 1))
        atoms = [top.addAtom("S", None, res) for _ in range(p.n_subunits)]
        seen = set()
        for i, j in p.bonds:
            if (i, j) not in seen:
                seen.add((i, j))
                top.addBond(atoms[i], atoms[j])
    return top


def build_system(particles, cell=None) -> ParticleSystem:
    """An OpenMM System holding the particles' subunits (masses), bonds and bending joints; in a
    :class:`openmm_fibre.flows.cell.PeriodicCell`, a periodic System whose bonds use the nearest image
    (OpenCL and CUDA wrap positions internally)."""
    particles = list(particles)
    if not all(isinstance(p, Species) for p in particles):
        raise TypeError("particles must be openmm_fibre.particles.species.Species objects")
    layout = combine(particles)
    system = mm.System()
    for m in layout.mass:
        system.addParticle(float(m))
    periodic = cell is not None
    if periodic:
        a, b, c = cell.box_vectors(0.0)
        # GPU platforms cannot turn a rectangular box triclinic later: start with a tiny tilt.
        b[0] = b[0] or 1e-9 * a[0]
        system.setDefaultPeriodicBoxVectors(*(mm.Vec3(*v) for v in (a, b, c)))
    f = bond_force(layout.bonds, layout.rest_lengths, layout.k_bond, periodic=periodic)
    if f.getNumBonds():
        system.addForce(f)
    for bend in bending_forces(layout.angles, layout.rest_angles, layout.k_angle, periodic=periodic):
        system.addForce(bend)
    return ParticleSystem(system, build_topology(particles), particles, layout)
