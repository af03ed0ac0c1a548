"""The compiled Stokes integrator on the GPU platforms (plugin/common/CommonFibreStokesKernel.cpp,
one source for OpenCL and CUDA through OpenMM's common compute layer) against the NumPy engine and
the CustomIntegrator on the same platform: independent implementations of the same equations.
OpenCL runs on the CPU through PoCL here and in CI, compiling the kernels a GPU would run; CUDA is
checked where a GPU is present (scripts/device_check.sh). Tolerances are the platform-agreement
ones (tests/test_platforms.py): double and mixed precision accumulate forces in 2^-32 fixed point."""

import shutil
import subprocess
from pathlib import Path

import numpy as np
import openmm as mm
import pytest

from openmm_fibre.engines.simulation import FibreSimulation
from openmm_fibre.errors import CapabilityError
from openmm_fibre.flows.cell import PeriodicCell
from openmm_fibre.flows.fieldflow import FieldFlow
from openmm_fibre.flows.linear import SimpleShear
from openmm_fibre.flows.stokes import channel_field
from openmm_fibre.interactions.pairs import Interactions
from openmm_fibre.particles import builders
from test_engines import GENERAL_FLOW, flexible_particles

AVAILABLE = {mm.Platform.getPlatform(i).getName() for i in range(mm.Platform.getNumPlatforms())}
GPU = [pytest.param(p, marks=pytest.mark.skipif(p not in AVAILABLE, reason=f"OpenMM platform {p} is not available here"))
       for p in ("OpenCL", "CUDA")]
TOL = {"double": 1e-7, "mixed": 1e-7, "single": 1e-5}


def _relative(a, b):
    return np.abs(a - b).max() / np.abs(b).max()


@pytest.mark.parametrize("platform", GPU)
@pytest.mark.parametrize("precision", ["double", "mixed", "single"])
@pytest.mark.parametrize("scheme", ["overdamped", "heun", "exponential"])
def test_compiled_gpu_steps_equal_the_numpy_engine_and_the_custom_integrator(scheme, precision, platform):
    """Bent and straight joints, cross braces, a general linear flow, 1,000 steps; the bonded
    forces in OpenMM's device kernels, the step in the plugin's."""
    parts = flexible_particles()
    ref = FibreSimulation(parts, GENERAL_FLOW, 2.0, 1e-3, scheme, engine="reference")
    ref.step(1000)
    xr, vr = ref.state()
    assert np.abs(xr - np.concatenate([p.positions for p in parts])).max() > 0.1
    runs = {}
    for kind in ("compiled", "custom"):
        sim = FibreSimulation(parts, GENERAL_FLOW, 2.0, 1e-3, scheme, engine="openmm", platform=platform,
                              precision=precision, integrator=kind)
        assert sim.engine.kind == kind and sim.engine.platform == platform
        sim.step(1000)
        runs[kind] = sim.state()
        assert sim.strain == pytest.approx(ref.strain, rel=1e-12)
    x, v = runs["compiled"]
    assert _relative(x, xr) <= TOL[precision]
    assert _relative(v, vr) <= 10 * TOL[precision]
    # (the CustomIntegrator's own agreement on this platform, for scale)
    assert _relative(runs["custom"][0], xr) <= TOL[precision]


@pytest.mark.parametrize("platform", GPU)
def test_compiled_gpu_follows_a_tabulated_field(platform):
    """A flexible chain in a periodic channel field across the x wrap: the device spline is
    SplineFitter's bicubic spline, so Reference (OpenMM's own evaluation) agrees to rounding."""
    flow = FieldFlow(channel_field(length=4.0, half_width=1.0, periodic=True), scale=40.0)
    chain = builders.chain(n=6, E=200, bending_E=200).oriented([1, 0.3, 0]).centred_at([157.0, 12.0, 0.0])
    runs = {}
    for name in ("Reference", platform):
        sim = FibreSimulation([chain], flow, 1.0, 2e-3, "heun", engine="openmm", platform=name,
                              precision="double" if name != "Reference" else None, integrator="compiled")
        sim.step(400)
        runs[name] = sim.state()[0]
    assert np.abs(runs["Reference"] - chain.positions).max() > 1.0
    assert _relative(runs[platform], runs["Reference"]) < 1e-9


def _cell_pair():
    cell = PeriodicCell((16.0, 16.0, 16.0))
    rod = builders.chain(n=3, E=500, bending_E=500, mass=0.05)
    # tilted against the shear, so the bonds carry force and the wake has sources
    parts = [rod.oriented([1, 0.6, 0]).centred_at([4.0, 14.9, 8.0]), rod.oriented([0, 0.6, 1]).centred_at([6.0, 0.9, 12.0])]
    return cell, parts


@pytest.mark.parametrize("platform", GPU)
@pytest.mark.parametrize("scheme", ["heun", "exponential"])
def test_compiled_gpu_in_a_sheared_cell_equals_the_numpy_engine(scheme, platform):
    """Two rods across the Lees-Edwards boundary, the box moved inside the step; with the wake
    (one image layer) for the overdamped scheme. The inertial scheme runs in a cell on the GPU
    platforms only with the compiled step (positions kept unwrapped): the CustomIntegrator is refused."""
    cell, parts = _cell_pair()
    # (the plugin's wake kernel is not offered on CUDA yet: capability plugin-forces-not-cuda)
    inter = Interactions(wake=True, wake_layers=1) if scheme == "heun" and platform == "OpenCL" else None
    runs = {}
    for key, kw in (("numpy", {"engine": "reference"}),
                    ("gpu", {"engine": "openmm", "platform": platform, "precision": "double"})):
        sim = FibreSimulation(parts, SimpleShear(), 1.0, 2e-3, scheme, interactions=inter, cell=cell, **kw)
        sim.run_to(1.0)
        runs[key] = sim.state()
        if key == "gpu":
            assert sim.engine.kind == "compiled"      # auto: the only integrator offered for the inertial case
            assert sim.engine.shear == pytest.approx(1.0, rel=1e-12)
    x0 = np.concatenate([p.positions for p in parts])
    assert np.abs(runs["numpy"][0] - x0).max() > 1.0                        # they crossed the cell's boundary
    assert np.abs(runs["gpu"][0] - runs["numpy"][0]).max() < 1e-6
    assert np.abs(runs["gpu"][1] - runs["numpy"][1]).max() < 1e-6
    if scheme == "exponential":
        with pytest.raises(CapabilityError, match="inertial-cell-custom-gpu"):
            FibreSimulation(parts, SimpleShear(), 1.0, 2e-3, scheme, engine="openmm", platform=platform, cell=cell,
                            integrator="custom")


@pytest.mark.parametrize("platform", GPU)
def test_compiled_gpu_resume_from_a_checkpoint_is_exact(platform):
    """The wake's sources live on the device between steps: a checkpoint copies them out, a
    restore puts them back, and the rerun is bit for bit the first."""
    if platform == "CUDA":
        pytest.skip("the wake is not offered on CUDA yet (capability plugin-forces-not-cuda)")
    cell, parts = _cell_pair()

    def sim(interactions):
        return FibreSimulation(parts, SimpleShear(), 1.0, 2e-3, "heun", engine="openmm", platform=platform,
                               precision="double", interactions=interactions, cell=cell, integrator="compiled")

    waked = sim(Interactions(wake=True, wake_layers=1))
    waked.step(50)
    saved = waked.engine.checkpoint()
    waked.step(50)
    first = waked.state()
    waked.engine.restore(saved)
    waked.step(50)
    again = waked.state()
    assert np.array_equal(first[0], again[0]) and np.array_equal(first[1], again[1])
    # the sources were real: without the wake the same steps end elsewhere
    bare = sim(None)
    bare.step(100)
    assert np.abs(bare.state()[0] - first[0]).max() > 1e-6


@pytest.mark.parametrize("platform", GPU)
@pytest.mark.parametrize("scheme", ["overdamped", "heun", "exponential"])
def test_compiled_gpu_lubrication_equals_the_numpy_engine(scheme, platform):
    """20 four-subunit rods packed in a sheared cell with L_lub = 2a (every rod in range of others;
    the exponential scheme with two masses, so two relaxation times): the step's own conjugate
    gradients over the force's product, against the NumPy engine's direct solve and the
    CustomIntegrator's CG on the same platform."""
    from test_interactions import _dense_rods

    if platform == "CUDA":
        pytest.skip("lubrication is not offered on CUDA yet (capability plugin-forces-not-cuda)")
    masses = [0.05, 0.08] * 10 if scheme == "exponential" else None
    ref = _dense_rods(scheme, "auto", "reference", masses=masses)
    x0 = ref.state()[0]
    ref.step(40)
    runs = {}
    # (the inertial scheme in a cell runs on the GPU platforms with the compiled step only)
    for kind in ("compiled",) + (("custom",) if scheme != "exponential" else ()):
        sim = _dense_rods(scheme, "auto", "openmm", platform, masses=masses, integrator=kind, precision="double")
        assert sim.engine.kind == kind
        sim.step(40)
        runs[kind] = sim
    assert np.abs(ref.state()[0] - x0).max() > 1e-3
    stats = runs["compiled"].engine.lubrication_statistics()
    assert stats["solver"] == "compiled" and stats["solves"] == 40 * (2 if scheme == "heun" else 1)
    assert stats["unconverged"] == 0 and stats["iterations_max"] > 3
    for kind, sim in runs.items():
        assert np.abs(sim.state()[0] - ref.state()[0]).max() < 1e-8, kind


@pytest.mark.parametrize("platform", GPU)
@pytest.mark.parametrize("scheme", ["overdamped", "exponential"])
def test_compiled_gpu_keeps_positions_unwrapped(scheme, platform):
    """A rod placed two cells up (y = 40 in a cell of 16) moves with the flow there, u_x = 40, as on
    Reference: the compiled step never lets OpenMM translate particles into the box (a wrap without
    the Lees-Edwards velocity jump would give the inertial scheme u_x = 8)."""
    cell = PeriodicCell((16.0, 16.0, 16.0))
    rod = builders.chain(n=3, E=500, bending_E=500, mass=0.05).oriented([1, 0.6, 0]).centred_at([5.0, 40.0, 8.0])
    sim = FibreSimulation([rod], SimpleShear(), 1.0, 2e-3, scheme, engine="openmm", platform=platform, cell=cell,
                          precision="double", integrator="compiled")
    sim.step(10)
    x, v = sim.state()
    assert x[:, 1].mean() == pytest.approx(40.0, abs=1e-6)
    assert v[:, 0].mean() == pytest.approx(40.0, rel=1e-6)


# The macros and types OpenMM's CUDA platform puts before a common-compute source (its
# compute header, 8.6.1), for the three precisions: enough for nvcc to compile the plugin's
# kernel sources as device code where no GPU is lent (a host helper called from a kernel, a
# missing DEVICE, a type error). Running them stays with scripts/device_check.sh.
CUDA_PREAMBLE = """#define KERNEL extern "C" __global__
#define DEVICE __device__
#define LOCAL __shared__
#define LOCAL_ARG
#define GLOBAL
#define RESTRICT __restrict__
#define LOCAL_ID threadIdx.x
#define LOCAL_SIZE blockDim.x
#define GLOBAL_ID (blockIdx.x*blockDim.x+threadIdx.x)
#define GLOBAL_SIZE (blockDim.x*gridDim.x)
#define SYNC_THREADS __syncthreads();
#define RSQRT rsqrt
typedef long long mm_long;
"""
CUDA_TYPES = {
    "double": "typedef double real; typedef double mixed; typedef double4 real4; typedef double4 mixed4;\n"
              "#define make_real4 make_double4\n#define make_mixed4 make_double4\n",
    "mixed": "#define USE_MIXED_PRECISION\ntypedef float real; typedef double mixed; typedef float4 real4; "
             "typedef double4 mixed4;\n#define make_real4 make_float4\n#define make_mixed4 make_double4\n",
    "single": "typedef float real; typedef float mixed; typedef float4 real4; typedef float4 mixed4;\n"
              "#define make_real4 make_float4\n#define make_mixed4 make_float4\n"}


def _kernel_source(path, name):
    text = (Path(__file__).resolve().parents[1] / path).read_text()
    start = text.index(f"const char* {name} = R\"(") + len(f"const char* {name} = R\"(")
    return text[start:text.index(')";', start)]


@pytest.mark.skipif(shutil.which("nvcc") is None, reason="nvcc (a CUDA toolkit) is not installed here")
@pytest.mark.parametrize("precision,field", [("double", 0), ("mixed", 1), ("single", 0)])
def test_the_kernel_sources_compile_as_cuda_device_code(precision, field, tmp_path):
    """The compiled step's and the wake force's kernels through nvcc as CUDA would build them
    (the defines the kernels set, a linear flow or a field): it caught helpers without DEVICE."""
    defines = {"NUM_ATOMS": 100, "PADDED_NUM_ATOMS": 128, "FIELD": field, "WAKE": 1, "WAKE_SIGN": "((mixed) 1)",
               "DOT_SIZE": 128, "NX": 10, "NY": 10, "WRAP": 1, "X0": "((mixed) 0)", "X1": "((mixed) 4)",
               "PERIODIC": 1, "LAYERS": 1, "EXCLUDE": 0, "WINDOW": 1, "WINDOW2": "((real) 4)",
               "OSEEN": "((real) 0.04)", "DRAG": "((real) 18.8)", **{f"K{k}": "((mixed) 0.5)" for k in range(9)}}
    head = CUDA_PREAMBLE + CUDA_TYPES[precision] + "".join(f"#define {k} {v}\n" for k, v in defines.items())
    for path, name in (("plugin/common/CommonFibreStokesKernel.cpp", "stokesSource"),
                       ("plugin/common/CommonFibreKernels.cpp", "wakeSource")):
        cu = tmp_path / f"{name}.cu"
        cu.write_text(head + _kernel_source(path, name))
        out = subprocess.run(["nvcc", "-c", "-arch=sm_80", "-o", str(tmp_path / "k.o"), str(cu)],
                             capture_output=True, text=True)
        assert out.returncode == 0, out.stderr[-3000:]
