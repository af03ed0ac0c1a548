"""How particles interact with each other: squeeze-film lubrication and the Oseen wake
(:mod:`.pairs`: the settings, the plugin forces and the NumPy versions of both)."""

from openmm_fibre.interactions.pairs import Interactions

__all__ = ["Interactions"]
