"""Where threads pay for the compiled integrator: one against two (or more) CPU threads, side by
side in one run, on the rods of scripts/benchmark.py (overdamped and exponential schemes).

The threading threshold (FibreStokesIntegrator::setThreadingThreshold, and ``platform = "auto"``
in openmm_fibre.engines.openmm.engine) is set from this measurement. Each configuration is a
Context on the CPU platform with the threshold lowered to 0, warmed up, then timed over
``--seconds`` of ``step(n)`` in ``--repeats`` passes, the fastest kept. Writes the section
``compiled-threads`` of docs/PERFORMANCE.md. Run from the repository root::

    PYTHONPATH=. python3 scripts/benchmark_compiled_threads.py
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "scripts"))

import openmm as mm  # noqa: E402

from _sections import write_section  # noqa: E402
from benchmark import TABLE_5_2_LEVELS, rods  # noqa: E402
from openmm_fibre.engines.openmm.compiled import compiled_integrator  # noqa: E402
from openmm_fibre.engines.openmm.engine import COMPILED_THREADING_THRESHOLD  # noqa: E402
from openmm_fibre.engines.openmm.system import build_system  # noqa: E402
from openmm_fibre.flows.linear import SimpleShear  # noqa: E402

COMMAND = "PYTHONPATH=. python3 scripts/benchmark_compiled_threads.py"
SETS = {"160": ("1 rod, 40 levels", [40]), "3016": ("22 rods of Table 5.2", list(TABLE_5_2_LEVELS)),
        "30080": ("188 rods, 40 levels", [40] * 188), "300800": ("1880 rods, 40 levels", [40] * 1880)}


def steps_per_second(psys, scheme, threads, seconds):
    integ = compiled_integrator(1e-3, SimpleShear(), 5.0, psys.layout.radius, scheme, threads=threads)
    integ.setThreadingThreshold(0)
    ctx = mm.Context(psys.system, integ, mm.Platform.getPlatformByName("CPU"))
    ctx.setPositions(psys.layout.positions)
    ctx.setVelocities(SimpleShear().velocity(psys.layout.positions))
    integ.step(3)
    n, t0 = 0, time.perf_counter()
    k = 1
    while time.perf_counter() - t0 < seconds:
        integ.step(k)
        n += k
        k *= 2
    used = integ.getNumThreadsUsed()
    return n / (time.perf_counter() - t0), used


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--sizes", default="160,3016,30080,300800")
    ap.add_argument("--threads", default="1,2")
    ap.add_argument("--seconds", type=float, default=1.0)
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--out", default=str(ROOT / "docs" / "PERFORMANCE.md"))
    args = ap.parse_args(argv)
    sizes = [s for s in args.sizes.split(",") if s]
    threads = [int(t) for t in args.threads.split(",")]
    load0, start = os.getloadavg()[0], time.perf_counter()
    best = {}
    for rep in range(args.repeats):
        for size in sizes:
            psys = build_system(rods(SETS[size][1]))
            for scheme in ("overdamped", "exponential"):
                for t in threads:
                    sps, used = steps_per_second(psys, scheme, t, args.seconds)
                    best[size, scheme, t] = max(best.get((size, scheme, t), 0.0), sps)
                    print(f"pass {rep + 1} {size:>7} {scheme:<11} {t} threads ({used} used) {sps:.4g} steps/s", flush=True)
    rows = ["| subunits | particles | scheme | " + " | ".join(f"{t} thread{'s' * (t > 1)} steps/s" for t in threads)
            + " | " + " | ".join(f"{t} / {threads[0]}" for t in threads[1:]) + " |",
            "|---:|---|---|" + "---:|" * (2 * len(threads) - 1)]
    for size in sizes:
        for scheme in ("overdamped", "exponential"):
            v = [best[size, scheme, t] for t in threads]
            rows.append(f"| {size} | {SETS[size][0]} | {scheme} | " + " | ".join(f"{x:.4g}" for x in v) + " | "
                        + " | ".join(f"**{x / v[0]:.2f}**" for x in v[1:]) + " |")
    body = f"""## Threads in the compiled integrator (scripts/benchmark_compiled_threads.py)

The compiled integrator on the CPU platform with 1 and more threads (OpenMM's ThreadPool over bonds,
with per-thread force buffers, and over subunits), side by side in one run; the threading threshold
the package uses is {COMPILED_THREADING_THRESHOLD} subunits (below it: one thread).

```
{COMMAND}
```

- {os.cpu_count()} cores, load average {load0:.2f} before and {os.getloadavg()[0]:.2f} after; >= {args.seconds} s per
  configuration, {args.repeats} passes, the fastest kept; whole run {(time.perf_counter() - start) / 60:.1f} min.

{chr(10).join(rows)}
"""
    write_section(args.out, "compiled-threads", body)
    print(f"wrote section 'compiled-threads' of {args.out}")


if __name__ == "__main__":
    main()
