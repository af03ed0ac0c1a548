"""What a particle is: immutable spaceframes of subunit spheres (:mod:`.species`), the thesis's
builders (:mod:`.builders`), the primitive-matrix file (:mod:`.primitive`) and random
suspensions of them in a periodic cell (:mod:`.suspension`)."""

from openmm_fibre.particles.species import Species

__all__ = ["Species"]
