"""What the fluid does: imposed linear flows (:mod:`.linear`), 2D finite-element fields
(:mod:`.field`, :mod:`.fieldflow`, :mod:`.fieldio`, solved by :mod:`.stokes`) and the
Lees-Edwards periodic cell they shear (:mod:`.cell`)."""

from openmm_fibre.flows.linear import LinearFlow, PlanarExtension, SimpleShear, UniaxialExtension, flow_from_gradient

__all__ = ["LinearFlow", "SimpleShear", "PlanarExtension", "UniaxialExtension", "flow_from_gradient"]
