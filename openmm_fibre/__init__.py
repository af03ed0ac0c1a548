"""openmm-fibre: particles built from spherical subunits in viscous flow, on OpenMM.

After C. G. Joung, *Direct Simulation Studies of Suspended Particles and Fibre-filled
Suspensions*, PhD thesis, University of Sydney (2003). All quantities are non-dimensional:
subunit radius a = 1, time in strain units, moduli E_sim = E / (shear rate * viscosity).
"""

__version__ = "0.1.0"

from openmm_fibre.flows.linear import LinearFlow, PlanarExtension, SimpleShear, UniaxialExtension, flow_from_gradient  # noqa: E402
from openmm_fibre.particles.species import Species  # noqa: E402

__all__ = ["__version__", "Species", "LinearFlow", "SimpleShear", "PlanarExtension", "UniaxialExtension",
           "flow_from_gradient"]
