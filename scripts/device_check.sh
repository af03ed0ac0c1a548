#!/usr/bin/env bash
# One prepared check for a machine with an NVIDIA GPU (run from the repository root):
#   1. install OpenMM's CUDA platform matching the installed OpenMM (openmm[cuda12]==8.6.1) and
#      reinstall this package so its plugin is rebuilt against it;
#   2. the platform-agreement tests on CUDA (tests/test_platforms.py: double, mixed and single
#      precision against the NumPy engine; they are skipped where CUDA is absent);
#   3. steps/s on CUDA (and the compiled integrator where FibreSimulation takes integrator=) at
#      30,080, 300,800 and 3,008,000 subunits of 40-level rods, with the NumPy engine at 30,080
#      as the baseline of the ratios.
# Every step has its own timeout (about ten minutes in all) and the script goes on past a failing
# step; each step's exit code and output go to one file, $OUT/device_check.txt (or
# device_check_results/device_check.txt where OUT is unset). Wheels for an offline machine: put
# them in $WHEELS (pip then installs with --no-index --find-links "$WHEELS"). A dry run on a
# machine without a GPU: SKIP="install" leaves out the two installing steps (keys: smi, install,
# platforms, plugin, tests, bench).
# The reinstall builds the plugin's CUDA kernels (libFibrePluginCUDA.so: the compiled integrator,
# and the lubrication and wake forces from the OpenCL source) against the CUDA platform just
# installed; the capability table still refuses lubrication and the wake on CUDA until this check
# has passed on a GPU.
set -u

DEST="${OUT:-device_check_results}"
mkdir -p "$DEST"
REPORT="$DEST/device_check.txt"
PY="${PYTHON:-python3}"
: > "$REPORT"
declare -a SUMMARY=()

note() { printf '%s\n' "$*" | tee -a "$REPORT"; }

# step KEY NAME SECONDS COMMAND...: run COMMAND under a timeout, output into the report, record
# the exit code (or skip it where KEY is in $SKIP)
step() {
    local key="$1" name="$2" limit="$3"; shift 3
    if [[ ",${SKIP:-}," == *",$key,"* ]]; then
        note ""; note "===== $name: skipped (SKIP=$SKIP)"; SUMMARY+=("$name: skipped"); return 0
    fi
    note ""
    note "===== $name (timeout ${limit} s): $*"
    local t0=$SECONDS rc
    timeout --kill-after=10 "$limit" "$@" >> "$REPORT" 2>&1
    rc=$?
    note "----- $name: exit code $rc$( [ $rc -eq 124 ] && echo ' (timed out)'), $((SECONDS - t0)) s"
    SUMMARY+=("$name: exit $rc, $((SECONDS - t0)) s")
    return 0
}

note "device check $(date -u +%Y-%m-%dT%H:%M:%SZ) on $(hostname), commit $(git rev-parse --short HEAD 2>/dev/null || echo '?')"
step smi "nvidia-smi" 30 nvidia-smi

OPENMM_VERSION="$("$PY" -c 'import openmm; print(openmm.__version__)' 2>/dev/null || echo 8.6.1)"
PIP_SOURCE=()
[ -n "${WHEELS:-}" ] && PIP_SOURCE=(--no-index --find-links "$WHEELS")
step install "pip install openmm[cuda12]==$OPENMM_VERSION" 150 \
    "$PY" -m pip install "${PIP_SOURCE[@]}" "openmm[cuda12]==$OPENMM_VERSION"
# The build needs scikit-build-core, swig and cmake, and must see the CUDA platform just installed:
# an isolated build environment would hold plain openmm only (no libOpenMMCUDA.so, no cuda.h), so
# the build tools go into this environment and the package is built without isolation.
step install "pip install the build tools" 120 \
    "$PY" -m pip install "${PIP_SOURCE[@]}" "scikit-build-core>=0.10" "swig>=4.2" cmake
step install "reinstall the package (plugin build)" 240 bash -c \
    "\"$PY\" -m pip install --no-deps --no-build-isolation ${PIP_SOURCE[*]} . || \"$PY\" -m pip install --no-deps ${PIP_SOURCE[*]} ."

step platforms "OpenMM platforms" 60 "$PY" - <<'EOF'
import openmm as mm
print("OpenMM", mm.__version__, "plugin load failures:", mm.Platform.getPluginLoadFailures())
for i in range(mm.Platform.getNumPlatforms()):
    p = mm.Platform.getPlatform(i)
    print(" ", p.getName(), p.getSpeed())
if "CUDA" in [mm.Platform.getPlatform(i).getName() for i in range(mm.Platform.getNumPlatforms())]:
    system = mm.System()
    system.addParticle(1.0)
    ctx = mm.Context(system, mm.VerletIntegrator(0.001), mm.Platform.getPlatformByName("CUDA"))
    print("CUDA device:", ctx.getPlatform().getPropertyValue(ctx, "DeviceName"))
EOF

step plugin "plugin libraries loaded" 60 "$PY" -c \
    "import openmm_fibre_plugin as P; print('loaded', P.LOADED); print('failed', P.FAILED)"

step tests "platform-agreement tests on CUDA (CustomIntegrator and compiled)" 240 \
    "$PY" -m pytest tests/test_platforms.py tests/test_compiled_gpu.py -k CUDA -p no:xdist -o addopts="" -v -rs

step bench "steps/s on CUDA at 3e4, 3e5, 3e6 subunits" 300 "$PY" - <<'EOF'
"""CUDA (mixed precision, and the compiled integrator where offered) against the NumPy engine at
30,080 subunits; CUDA alone at 300,800 and 3,008,000. Each line is printed as soon as it is
measured, so a timeout still leaves the sizes done."""
import inspect, math, sys, time
sys.path.insert(0, "scripts")
import numpy as np
import openmm as mm
from benchmark import START, MASS, VISCOSITY, DT
from openmm_fibre.particles.builders import BUILDERS
from openmm_fibre.flows.linear import SimpleShear
from openmm_fibre.engines.simulation import FibreSimulation

names = [mm.Platform.getPlatform(i).getName() for i in range(mm.Platform.getNumPlatforms())]
rod = BUILDERS["square_rod"](levels=40, E=8000.0, G=8000.0, mass=MASS).oriented(START)
engines = [("NumPy", dict(engine="reference"), 40000)]
if "CUDA" in names:
    if "integrator" in inspect.signature(FibreSimulation.__init__).parameters:
        engines.append(("OpenMM CUDA custom", dict(engine="openmm", platform="CUDA", integrator="custom"), 10**7))
        engines.append(("OpenMM CUDA compiled", dict(engine="openmm", platform="CUDA", integrator="compiled"), 10**7))
        engines.append(("OpenMM CPU compiled", dict(engine="openmm", platform="CPU", integrator="compiled"), 40000))
    else:
        engines.append(("OpenMM CUDA", dict(engine="openmm", platform="CUDA"), 10**7))
        print("no integrator= argument: the compiled integrator is not in this checkout")
else:
    print("no CUDA platform: only the NumPy baseline is timed")
base = {}
for count in (188, 1880, 18800):
    t0 = time.perf_counter()
    parts = [rod.centred_at([0.0, 0.0, 260.0 * k]) for k in range(count)]
    n = sum(p.n_subunits for p in parts)
    print(f"{n} subunits: particles built in {time.perf_counter() - t0:.1f} s", flush=True)
    for label, kw, max_n in engines:
        if n > max_n:
            continue
        for scheme in ("overdamped", "exponential"):
            try:
                t0 = time.perf_counter()
                sim = FibreSimulation(parts, SimpleShear(), VISCOSITY, DT, scheme, check_stability=False, **kw)
                sim.step(2); _ = sim.strain; sim.state()
                setup = time.perf_counter() - t0
                steps, el = 1, 0.0
                while el < 1.0:  # >= 1 s of stepping, the GPU waited for by a state read
                    steps *= 2
                    t0 = time.perf_counter(); sim.step(steps); x, _ = sim.state(); el = time.perf_counter() - t0
                sps = steps / el
                if not np.all(np.isfinite(x)):
                    print(f"{n} {scheme} {label}: non-finite positions"); continue
                if label == "NumPy":
                    base[(n, scheme)] = sps
                ratio = f"{sps / base[(n, scheme)]:.2f} x NumPy" if (n, scheme) in base else ""
                print(f"{n:8d} {scheme:11s} {label:22s} {sps:10.4g} steps/s {ratio} (setup {setup:.1f} s)", flush=True)
                del sim
            except Exception as e:
                print(f"{n} {scheme} {label}: {type(e).__name__}: {e}", flush=True)
EOF

note ""
note "===== summary"
for s in "${SUMMARY[@]}"; do note "$s"; done
exit 0
