"""Every OpenMM platform present runs the same equations: agreement with the NumPy reference
engine after 1,000 steps (an independent implementation). OpenCL runs on the CPU through PoCL in
CI, compiling the kernels a GPU would run; CUDA is checked where a GPU is present."""

import numpy as np
import openmm as mm
import pytest

from openmm_fibre.engines.simulation import FibreSimulation
from test_engines import GENERAL_FLOW, flexible_particles

AVAILABLE = {mm.Platform.getPlatform(i).getName() for i in range(mm.Platform.getNumPlatforms())}
CASES = [("Reference", None, 1e-12), ("CPU", None, 1e-12), ("Reference-custom", None, 1e-12), ("CPU-custom", None, 1e-12),
         ("OpenCL", "double", 1e-7), ("OpenCL", "mixed", 1e-7), ("OpenCL", "single", 1e-5),
         ("CUDA", "double", 1e-7), ("CUDA", "mixed", 1e-7), ("CUDA", "single", 1e-5)]


@pytest.mark.parametrize("platform,precision,tol", CASES, ids=[f"{p}-{q}" for p, q, _ in CASES])
@pytest.mark.parametrize("scheme", ["overdamped", "exponential", "trapezoidal"])
def test_platform_matches_reference_engine(platform, precision, tol, scheme):
    # Every platform runs the compiled integrator where it steps the scheme ("auto"; on OpenCL and
    # CUDA the common-compute kernels, tests/test_compiled_gpu.py), and the CustomIntegrators as "-custom"
    platform, _, integrator = platform.partition("-")
    if platform not in AVAILABLE:
        pytest.skip(f"OpenMM platform {platform} is not available here")
    parts = flexible_particles()
    ref = FibreSimulation(parts, GENERAL_FLOW, 2.0, 1e-3, scheme, engine="reference")
    sim = FibreSimulation(parts, GENERAL_FLOW, 2.0, 1e-3, scheme, engine="openmm", platform=platform,
                          precision=precision, integrator=integrator or "auto")
    assert sim.engine.kind == (integrator or ("custom" if scheme == "trapezoidal" else "compiled"))
    ref.step(1000)
    sim.step(1000)
    xr, vr = ref.state()
    x, v = sim.state()
    assert np.abs(x - xr).max() <= tol * np.abs(xr).max()
    assert sim.strain == pytest.approx(ref.strain, rel=1e-12)
