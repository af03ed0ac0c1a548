"""Cost of a sheared periodic suspension with lubrication, side by side on every engine (docs/PERFORMANCE.md).

Random suspensions of 16-subunit chains (E = 5000, bending joints) at phi = 0.08 in a cubic
Lees-Edwards cell, about 1e3, 1e4 and 1e5 subunits; lubrication L_lub = 0.2a, eps_gap = 1e-3;
overdamped Euler at dt = 1e-3 in shear (with the wake, 0.9 of its stability limit). Each engine runs the same suspension from the same start:
the NumPy reference engine (cKDTree pairs, sparse direct solve), OpenMM Reference, OpenMM CPU and
OpenMM OpenCL. On this machine OpenCL runs on the CPU through PoCL: those numbers say nothing
about a GPU. The Oseen wake (O(N^2 (2L + 1)^3) per step) is timed at 1e3 subunits only, with one
image layer.

Each engine first takes a few untimed steps, then runs until SECONDS have passed (at least one
step); the table gives steps per second, the cost per subunit-step, and the ratio to the NumPy
engine's steps per second measured in the same run.

Writes the section "suspension" of docs/PERFORMANCE.md (other sections are kept)::

    python3 scripts/benchmark_suspension.py                 # about 10 min
    python3 scripts/benchmark_suspension.py --sizes 1000    # one size
"""

from __future__ import annotations

import argparse
import dataclasses
import os
import platform as pyplatform
import sys
import time
from pathlib import Path

import openmm as mm

ROOT = Path(__file__).resolve().parent.parent
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

from _sections import write_section  # noqa: E402
from openmm_fibre.particles import builders  # noqa: E402
from openmm_fibre.flows.cell import PeriodicCell  # noqa: E402
from openmm_fibre.flows.linear import SimpleShear  # noqa: E402
from openmm_fibre.interactions.pairs import Interactions  # noqa: E402
from openmm_fibre.engines.simulation import FibreSimulation  # noqa: E402
from openmm_fibre.engines.stability import stable_time_step, wake_factor  # noqa: E402
from openmm_fibre.particles.suspension import particle_volume, random_suspension  # noqa: E402

PHI, DT, SECONDS, WARMUP = 0.08, 1e-3, float(os.environ.get("BENCH_SECONDS", 8.0)), 2
# (engine, platform, precision, lubrication solver): "force" is the plugin force's own solve
# (Reference and CPU), "integrator" the CustomIntegrator's CG over the force (every platform; on
# Reference it is timed too, beside the force's solve on the same platform).
ENGINES = [("reference", None, None, "auto"), ("openmm", "Reference", None, "force"),
           ("openmm", "Reference", None, "integrator"), ("openmm", "CPU", None, "force"),
           ("openmm", "OpenCL", "mixed", "integrator")]


def suspension(n_subunits, spacing=2.0, per_chain=16):
    chain = builders.chain(n=per_chain, E=5000.0, spacing=spacing)
    count = max(1, round(n_subunits / chain.n_subunits))
    side = (count * particle_volume(chain) / PHI) ** (1 / 3)
    cell = PeriodicCell((side, side, side))
    return random_suspension(chain, cell.size, count=count, seed=1), cell


def time_engine(parts, cell, inter, engine, platform, precision, dt, solver):
    kw = {"engine": engine, "interactions": dataclasses.replace(inter, solver=solver), "cell": cell}
    if platform:
        # the CustomIntegrator (scripts/benchmark_lammps.py times the compiled one)
        kw.update(platform=platform, precision=precision, integrator="custom")
    t0 = time.perf_counter()
    sim = FibreSimulation(parts, SimpleShear(), 1.0, dt, "overdamped", **kw)
    sim.step(WARMUP)
    sim.state()
    setup = time.perf_counter() - t0
    n, t0 = 0, time.perf_counter()
    while True:
        sim.step(1)
        n += 1
        el = time.perf_counter() - t0
        if el > SECONDS:
            break
    sim.state()
    el = time.perf_counter() - t0
    return n / el, setup


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sizes", type=int, nargs="+", default=[1000, 10000, 100000])
    ap.add_argument("--out", default=str(ROOT / "docs" / "PERFORMANCE.md"))
    args = ap.parse_args(argv)
    names = [mm.Platform.getPlatform(i).getName() for i in range(mm.Platform.getNumPlatforms())]
    rows = []
    for size in args.sizes:
        parts, cell = suspension(size)
        n = sum(p.n_subunits for p in parts)
        cases = [("lubrication", Interactions(lubrication=True, cutoff=0.2, contact_gap=1e-3), DT)]
        if size <= 1000:
            # With the wake: 8-subunit chains at spacing 3a (at 2a the point-force Oseen tensor between
            # touching subunits has a negative mobility, unstable at any step; 16 at 3a would not fit
            # this cell), as many subunits at the same phi; the lagged wake lowers the stable step
            # (stability.wake_factor).
            wparts, wcell = suspension(size, spacing=3.0, per_chain=8)
            wdt = 0.9 * stable_time_step(wparts[:1], 1.0, "overdamped", 1.0)[0] * wake_factor(wparts[0], "physical")
            cases.append(("lubrication + wake (1 layer), 8-chains at spacing 3a",
                          Interactions(lubrication=True, cutoff=0.2, contact_gap=1e-3, wake=True, wake_layers=1), wdt,
                          wparts, wcell))
        for label, inter, dt, *own in cases:
            cparts, ccell = own if own else (parts, cell)
            base = None
            for engine, platform, precision, solver in ENGINES:
                if platform and platform not in names:
                    continue
                sps, setup = time_engine(cparts, ccell, inter, engine, platform, precision, dt, solver)
                base = sps if engine == "reference" else base
                name = "NumPy reference (direct solve)" if engine == "reference" else f"OpenMM {platform}, " + (
                    "force's solve" if solver == "force" else "integrator's CG") + (
                    " (PoCL on the CPU, not a GPU)" if platform == "OpenCL" else "")
                rows.append((n, len(cparts), ccell.size[0], label, name, sps, 1e9 / (sps * n), sps / base, setup))
                print(f"{n:7d} subunits {label:28s} {name:36s} {sps:9.3g} steps/s  x{sps / base:.2f}  "
                      f"setup {setup:.1f} s", flush=True)
    L = ["", "## A sheared periodic suspension with lubrication (scripts/benchmark_suspension.py)", "",
         f"16-subunit chains at phi = {PHI} (random, seed 1) in a cubic Lees-Edwards cell, lubrication "
         f"L_lub = 0.2a, eps_gap = 1e-3, overdamped Euler, dt = {DT} (with the wake 0.9 of its lower stability limit); {SECONDS:g} s of stepping per engine "
         f"after {WARMUP} untimed steps. Machine: {pyplatform.processor() or pyplatform.machine()}, "
         f"{os.cpu_count()} cores, OpenMM {mm.Platform.getOpenMMVersion()}. "
         "Command: `python3 scripts/benchmark_suspension.py`.", "",
         "| subunits | particles | cell side | interactions | engine | steps/s | ns per subunit-step | x NumPy | setup s |",
         "|---:|---:|---:|---|---|---:|---:|---:|---:|"]
    for n, p, side, label, name, sps, ns, ratio, setup in rows:
        L.append(f"| {n} | {p} | {side:.1f} | {label} | {name} | {sps:.3g} | {ns:.0f} | {ratio:.2f} | {setup:.1f} |")
    L += ["", "Lubrication solvers: the NumPy engine factorises the sparse system (D + L) v = D v_free + g directly. "
          "On Reference and CPU the plugin force solves it itself by conjugate gradients in C++, one force evaluation "
          "per velocity solve, with its own cell list for the pairs (`Interactions.solver = \"force\"`, the default "
          "there). The integrator's CG (`\"integrator\"`, the only one on OpenCL/CUDA) costs a force evaluation and "
          "a handful of per-DOF passes per iteration, single-threaded Reference code on Reference and CPU. From a "
          "random start the suspensions have few close pairs and the CG converges in a few iterations; near contacts "
          "it needs tens to hundreds (docs/validation/suspension.md), where the force's solve gains most. The wake is "
          "an all-pairs sum over 27 image cells; at 1e4 subunits it would take minutes per step on these engines, so "
          "it is not timed there.", ""]
    write_section(args.out, "suspension", "\n".join(L))
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
