"""The subunits of several particles as one set of global arrays (thesis section 5.2.1, the global
subunits matrix), and the three material laws every engine uses.

The laws live here once (non-dimensional, subunit radius a, viscosity eta, moduli E, G):

* Stokes drag of a sphere, zeta = 6 pi eta a (eq. 5.4); its mobility 1 / zeta;
* bond extension stiffness k_e = (pi a / 2) E (eqs. 5.9a, 5.10a);
* bending stiffness k_b = (pi a^3 / 8) E (eqs. 5.9b, 5.10b).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from openmm_fibre.errors import ParameterError

__all__ = ["SubunitLayout", "stokes_drag", "extension_stiffness", "bending_stiffness"]


def stokes_drag(viscosity, radius):
    """Stokes drag coefficient zeta = 6 pi eta a of a sphere of radius a (thesis eq. 5.4)."""
    return 6.0 * np.pi * viscosity * np.asarray(radius, float)


def extension_stiffness(radius, E):
    """Bond extension stiffness k_e = (pi a / 2) E (thesis eqs. 5.9a, 5.10a)."""
    return 0.5 * np.pi * np.asarray(radius, float) * np.asarray(E, float)


def bending_stiffness(radius, E):
    """Bending stiffness k_b = (pi a^3 / 8) E (thesis eqs. 5.9b, 5.10b)."""
    return np.pi * np.asarray(radius, float) ** 3 / 8.0 * np.asarray(E, float)


def _frozen(a, dtype, shape=None):
    a = np.array(a, dtype=dtype)
    if shape is not None:
        a = a.reshape(shape)
    a.setflags(write=False)
    return a


@dataclass(frozen=True, eq=False)
class SubunitLayout:
    """Global arrays of N subunits in P particles, read-only.

    Attributes
    ----------
    positions : (N, 3) float
        Subunit centres (subunit radii).
    particle_of : (N,) int
        Index of each subunit's particle.
    offsets : (P + 1,) int
        Particle k holds subunits ``offsets[k]:offsets[k + 1]``.
    bonds : (B, 2) int
        Global subunit indices of each bond.
    rest_lengths, k_bond : (B,) float
        Bond rest length and extension stiffness k_e = (pi a / 2) E.
    angles : (A, 3) int
        Bending joints i-j-k (j the apex).
    rest_angles, k_angle : (A,) float
        Rest angle (radians) and bending stiffness (pi a^3 / 8) E.
    radius, mass : (N,) float
        Subunit radius a and mass (the inertial schemes only).
    """

    positions: np.ndarray
    particle_of: np.ndarray
    offsets: np.ndarray
    bonds: np.ndarray
    rest_lengths: np.ndarray
    k_bond: np.ndarray
    angles: np.ndarray
    rest_angles: np.ndarray
    k_angle: np.ndarray
    radius: np.ndarray
    mass: np.ndarray
    _drag: dict = field(default_factory=dict, repr=False)

    def __post_init__(self):
        for name, dtype, shape in (("positions", float, (-1, 3)), ("particle_of", np.int64, None),
                                   ("offsets", np.int64, None), ("bonds", np.int64, (-1, 2)),
                                   ("rest_lengths", float, None), ("k_bond", float, None),
                                   ("angles", np.int64, (-1, 3)), ("rest_angles", float, None),
                                   ("k_angle", float, None), ("radius", float, None), ("mass", float, None)):
            object.__setattr__(self, name, _frozen(getattr(self, name), dtype, shape))

    @classmethod
    def from_particles(cls, particles) -> "SubunitLayout":
        """The layout of several :class:`~openmm_fibre.particles.species.Species`, in order."""
        parts = list(particles)
        if not parts:
            raise ParameterError("at least one particle is needed")
        offsets = np.cumsum([0] + [p.n_subunits for p in parts])

        def cat(xs, shape):
            return np.concatenate(xs) if xs else np.zeros(shape)

        return cls(
            positions=np.concatenate([p.positions for p in parts]),
            particle_of=np.concatenate([np.full(p.n_subunits, k) for k, p in enumerate(parts)]),
            offsets=offsets,
            bonds=cat([p.bonds + o for p, o in zip(parts, offsets)], (0, 2)),
            rest_lengths=cat([p.rest_lengths for p in parts], (0,)),
            k_bond=cat([extension_stiffness(p.radius, p.E) for p in parts], (0,)),
            angles=cat([p.angles + o for p, o in zip(parts, offsets)], (0, 3)),
            rest_angles=cat([p.rest_angles for p in parts], (0,)),
            k_angle=cat([bending_stiffness(p.radius, p.bending_E) for p in parts], (0,)),
            radius=np.concatenate([np.full(p.n_subunits, p.radius) for p in parts]),
            mass=np.concatenate([np.full(p.n_subunits, p.mass) for p in parts]),
        )

    @classmethod
    def free_spheres(cls, particle_of, radius=1.0, mass=1.0, positions=None) -> "SubunitLayout":
        """Unbonded spheres, subunit i belonging to particle ``particle_of[i]`` (for force tests)."""
        particle_of = np.asarray(particle_of, np.int64)
        n = len(particle_of)
        counts = np.bincount(particle_of) if n else np.zeros(0, int)
        return cls(positions=np.zeros((n, 3)) if positions is None else positions, particle_of=particle_of,
                   offsets=np.concatenate([[0], np.cumsum(counts)]), bonds=np.zeros((0, 2)),
                   rest_lengths=np.zeros(0), k_bond=np.zeros(0), angles=np.zeros((0, 3)), rest_angles=np.zeros(0),
                   k_angle=np.zeros(0), radius=np.broadcast_to(radius, (n,)), mass=np.broadcast_to(mass, (n,)))

    @property
    def n_subunits(self) -> int:
        return len(self.positions)

    @property
    def n_particles(self) -> int:
        return len(self.offsets) - 1

    def drag(self, viscosity) -> np.ndarray:
        """(N,) Stokes drag zeta = 6 pi eta a of each subunit, computed once per viscosity."""
        key = float(viscosity)
        if key not in self._drag:
            self._drag[key] = _frozen(stokes_drag(key, self.radius), float)
        return self._drag[key]

    def mobility(self, viscosity) -> np.ndarray:
        """(N,) 1 / zeta of each subunit."""
        return 1.0 / self.drag(viscosity)

    def relaxation_time(self, viscosity) -> np.ndarray:
        """(N,) m / zeta, the inertial relaxation time of each subunit."""
        return self.mass / self.drag(viscosity)
