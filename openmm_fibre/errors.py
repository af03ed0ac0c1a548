"""The package's exceptions, in one place.

Two families, told apart by the command line:

* :class:`InputError` and its subclasses: the user's input was refused (a scenario key, a
  particle file, a parameter out of range, a time step above the stability limit, a combination
  the capability table does not offer). The CLI prints the message on one line and exits with
  code 2. Each is also a :class:`ValueError`, so ``except ValueError`` keeps working.
* :class:`SimulationBlowUp`: a run that started but diverged, or (:class:`StabilityStop`) was
  stopped because it was about to; exit code 3, frames kept.

Anything else reaching the CLI is a bug in this package: it is shown with its traceback and
exit code 1, never dressed up as a user error.
"""

from __future__ import annotations

__all__ = ["FibreError", "InputError", "ParameterError", "ScenarioError", "PrimitiveFileError", "FieldError",
           "CellError", "SuspensionError", "TimeStepError", "CapabilityError", "RunError", "SweepError",
           "PluginMissingError", "SimulationBlowUp", "StabilityStop", "FieldDomainError"]


class FibreError(Exception):
    """Base of every exception this package raises on purpose."""


class InputError(FibreError, ValueError):
    """Input refused before (or instead of) running: the message names the value and the reason."""


class ParameterError(InputError):
    """A parameter of a library call out of its range (a modulus, a radius, a step, ...)."""


class ScenarioError(InputError):
    """A scenario file that cannot be run; the message names the file, the table and the key."""


class PrimitiveFileError(InputError):
    """A malformed primitive-matrix file; the message starts with ``"{path}:{line}: "``.

    Attributes
    ----------
    path : str
        The file (or the ``source`` label of parsed text).
    line : int
        1-based line number of the offending row.
    reason : str
        What is wrong, without the location prefix.
    """

    def __init__(self, path, line, reason):
        self.path = str(path)
        self.line = int(line)
        self.reason = reason
        super().__init__(f"{self.path}:{self.line}: {reason}")


class FieldError(InputError):
    """A 2D flow field (mesh or velocity file) that cannot be used."""


class CellError(InputError):
    """A periodic cell that cannot hold the particles or the flow asked of it."""


class SuspensionError(InputError):
    """A random suspension that cannot be placed."""


class TimeStepError(InputError):
    """A time step above the stability limit."""


class CapabilityError(InputError):
    """A combination of scheme, interactions, cell, platform and engine that is not offered
    (:mod:`openmm_fibre.capabilities`)."""


class RunError(InputError):
    """A run that cannot start: its output folder, or a resume that does not match."""


class SweepError(InputError):
    """A parameter-sweep grid that cannot be run (:mod:`openmm_fibre.sweep`): a key the scenario has
    no table for, an empty axis, a bad scheduler address or one that does not answer, a missing
    Dask; the message names the grid file and the key."""


class PluginMissingError(InputError, ImportError):
    """The compiled plugin (lubrication and wake forces) is not importable."""


class SimulationBlowUp(FibreError, RuntimeError):
    """The integration diverged; the message names the strain and the particle."""


class StabilityStop(SimulationBlowUp):
    """A run stopped before it diverged: its configuration moved to where its time step is above
    the stability limit (the Oseen wake's coupling between particles that came close); the
    message names the strain, the cause, the new limit and what to change."""


class FieldDomainError(FibreError, RuntimeError):
    """A subunit left the region where a flow field is tabulated."""
