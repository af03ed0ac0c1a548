"""Scenario files: a TOML description of one run, validated before anything runs.

Two steps: :mod:`~openmm_fibre.scenario.models` checks the TOML data against typed models of
its tables (pure data; its JSON schema is what ``openmm-fibre schema`` writes), and
:mod:`~openmm_fibre.scenario.build` turns the checked data into particles, flows, the cell,
interactions and a suspension. Every problem is reported as one :class:`ScenarioError` naming
the file, the key and the reason (the CLI prints it on one line and exits with code 2). See
``systems/`` for examples and the README for the keys.
"""

from openmm_fibre.errors import ScenarioError
from openmm_fibre.scenario.build import (Scenario, build_particle, build_scenario, builder_kwargs, load_scenario,
                                         parse_scenario, read_scenario_text)
from openmm_fibre.scenario.models import ScenarioModel, scenario_schema, validate_data

__all__ = ["Scenario", "ScenarioError", "load_scenario", "parse_scenario", "build_scenario", "build_particle",
           "builder_kwargs", "read_scenario_text", "ScenarioModel", "scenario_schema", "validate_data"]
