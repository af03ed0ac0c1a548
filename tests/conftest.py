import sys
from pathlib import Path

import pytest

# Test modules share small fixtures by import (e.g. test_platforms uses test_engines' particles).
sys.path.insert(0, str(Path(__file__).resolve().parent))


@pytest.fixture(autouse=True)
def _fresh_shape_cache():
    """Each test computes stiffness spectra for its own particles: the stability module's shape
    cache would otherwise hand a test a value computed on a turned copy in an earlier test (equal
    to round-off), so a test near a stability limit would depend on which tests ran before it in
    its worker."""
    from openmm_fibre.engines.stability import _SHAPES

    _SHAPES.clear()
    yield
