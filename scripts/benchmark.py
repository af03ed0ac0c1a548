"""Steps per second of the engines side by side, for square rods of ~40 to ~30,000 subunits.

Every configuration (particle set x scheme x engine) is built, warmed up, and timed over enough
steps to take at least ``--seconds`` (default 2 s) with ``time.perf_counter`` around
``sim.step(n)`` only: no ``getState`` inside the timed region. The whole list is run in
``--repeats`` passes (default 3, one Context alive at a time) and the fastest pass is kept: the
machine may be shared, and the spread between passes is reported. On the GPU-style platforms
(OpenCL, CUDA), where ``step`` returns before the kernels finish, the integrator's ``strain``
global is read after the steps to wait for them (a few microseconds). All engines run the same
equations (tests require agreement to 1e-8), so the figure that matters is the ratio to the NumPy
reference engine on the same machine; absolute numbers depend on the machine.

Particle sets (thesis square rods, E = G = 8000, m = 0.1, eta = 5, shear rate 1, dt = 1e-3, half
the inertial scheme's stability limit):

* 40 subunits: one 10-level rod;
* 160 subunits: one 40-level rod (Fig. 5.7);
* 3,016 subunits: the 22 rods of Table 5.2 (levels 2..180), the ensemble of validate_rods.py;
* 30,080 subunits: 188 rods of 40 levels.

Writes docs/PERFORMANCE.md. Run from the repository root::

    PYTHONPATH=. python3 scripts/benchmark.py
"""

from __future__ import annotations

import argparse
import math
import os
import platform as _platform
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

import openmm as mm  # noqa: E402

from openmm_fibre.particles.builders import BUILDERS  # noqa: E402
from openmm_fibre.flows.linear import SimpleShear  # noqa: E402
from openmm_fibre.engines.simulation import FibreSimulation  # noqa: E402

TABLE_5_2_LEVELS = (2, 3, 4, 5, 6, 7, 8, 9, 10, 12, 14, 16, 18, 20, 25, 30, 35, 40, 70, 100, 140, 180)
START = np.array([math.sin(math.pi / 3), 0.0, math.cos(math.pi / 3)])
MASS, VISCOSITY, DT = 0.1, 5.0, 1e-3
SCHEMES = ("overdamped", "exponential")
COMMAND = "PYTHONPATH=. python3 scripts/benchmark.py"


def rods(levels_list):
    """Rods of the given levels at START, centroids spaced along z (they do not interact)."""
    out, z = [], 0.0
    for lv in levels_list:
        r = BUILDERS["square_rod"](levels=lv, E=8000.0, G=8000.0, mass=MASS).oriented(START)
        out.append(r.centred_at([0.0, 0.0, z + 3.0 * lv]))
        z += 6.0 * lv + 20.0
    return out


def particle_sets():
    return [
        ("1 rod, 10 levels", rods([10])),
        ("1 rod, 40 levels", rods([40])),
        ("22 rods of Table 5.2", rods(TABLE_5_2_LEVELS)),
        ("188 rods, 40 levels", rods([40] * 188)),
    ]


def engines():
    """(label, engine, platform) for every engine available here, and notes on the missing ones."""
    names = [mm.Platform.getPlatform(i).getName() for i in range(mm.Platform.getNumPlatforms())]
    out = [("NumPy reference", "reference", "Reference")]
    out += [(f"OpenMM {p}", "openmm", p) for p in ("Reference", "CPU", "OpenCL", "CUDA") if p in names]
    notes = []
    if "OpenCL" not in names:
        notes.append("OpenCL: not available (the OpenCL plugin needs libOpenCL.so.1 and an ICD such as "
                     "pocl-opencl-icd; none is installed here), skipped.")
    if "CUDA" not in names:
        notes.append("CUDA: not available (needs the openmm[cuda12] extra and a GPU), skipped.")
    return out, notes


class Timer:
    """Times ``sim.step(n)`` of one configuration; ``n`` calibrated to last >= ``seconds``."""

    def __init__(self, sim, seconds, gpu):
        self.sim, self.gpu = sim, gpu
        self.run(1)  # first step: kernel compilation, caches
        n = 1
        while True:  # warm-up that also calibrates the step count
            t = self.run(n)
            if t >= 0.25 * seconds:
                break
            n *= 4 if t < 0.02 * seconds else 2
        self.n = max(1, int(math.ceil(n * seconds / t)))
        self.times = []

    def run(self, n):
        t0 = time.perf_counter()
        self.sim.step(n)
        if self.gpu:
            _ = self.sim.strain  # reading a global waits for the queued kernels
        return time.perf_counter() - t0

    def timed(self, seconds):
        """One timed run of >= ``seconds`` (recalibrated if load changed since the warm-up)."""
        while True:
            t = self.run(self.n)
            if t >= 0.9 * seconds:
                self.times.append(t)
                return
            self.n = int(math.ceil(self.n * seconds / t))


def machine():
    cpu = next((ln.split(":", 1)[1].strip() for ln in open("/proc/cpuinfo") if ln.startswith("model name")),
               _platform.processor())
    return dict(nproc=os.cpu_count(), cpu=cpu, openmm=mm.__version__, numpy=np.__version__,
                python=_platform.python_version(), load=os.getloadavg())


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--seconds", type=float, default=2.0, help="minimum timed duration per configuration")
    ap.add_argument("--repeats", type=int, default=3,
                    help="passes over all configurations, one timed run each (the best is kept)")
    ap.add_argument("--out", default=str(ROOT / "docs" / "PERFORMANCE.md"), help="markdown report to write")
    args = ap.parse_args(argv)

    mach = machine()
    engs, notes = engines()
    print(f"{mach['nproc']} x {mach['cpu']}, OpenMM {mach['openmm']}, load {mach['load'][0]:.2f}")
    for n in notes:
        print("note:", n)
    results, devices = [], {}
    t_all = time.perf_counter()
    sets = particle_sets()
    timings = {}  # (set, scheme, engine) -> list of steps/s, one per pass
    info = {}
    for rep in range(args.repeats):
        # Passes over the whole list (one Context alive at a time), best pass kept: the machine is
        # shared, and spreading the repeats over minutes spreads them over its load.
        print(f"pass {rep + 1}/{args.repeats}", flush=True)
        for set_name, parts in sets:
            n_sub = sum(p.n_subunits for p in parts)
            for scheme in SCHEMES:
                for label, engine, plat in engs:
                    t0 = time.perf_counter()
                    # the CustomIntegrators: the compiled integrator's timings are scripts/benchmark_lammps.py's
                    kw = {"integrator": "custom"} if engine == "openmm" else {}
                    sim = FibreSimulation(parts, SimpleShear(), VISCOSITY, DT, scheme, engine=engine,
                                          platform=plat, check_stability=False, **kw)
                    setup = time.perf_counter() - t0
                    if plat in ("OpenCL", "CUDA") and label not in devices:
                        ctx = sim.engine.context
                        devices[label] = ctx.getPlatform().getPropertyValue(ctx, "DeviceName")
                    tm = Timer(sim, args.seconds, plat in ("OpenCL", "CUDA"))
                    tm.timed(args.seconds)
                    x, _ = sim.state()
                    if not np.all(np.isfinite(x)):
                        raise RuntimeError(f"{label} {scheme} {set_name}: non-finite positions")
                    key = (set_name, n_sub, scheme, label)
                    timings.setdefault(key, []).append(tm.n / tm.times[0])
                    info[key] = dict(steps=tm.n, seconds=tm.times[0], setup=setup)
                    print(f"{n_sub:6d} {scheme:11s} {label:16s} {tm.n / tm.times[0]:10.1f} steps/s  "
                          f"({tm.n} steps in {tm.times[0]:.2f} s, setup {setup:.2f} s)", flush=True)
                    del tm, sim
    for (set_name, n_sub, scheme, label), v in timings.items():
        results.append(dict(set=set_name, n=n_sub, scheme=scheme, engine=label, sps=max(v),
                            spread=max(v) / min(v) - 1.0, **info[(set_name, n_sub, scheme, label)]))
    total = time.perf_counter() - t_all
    mach["load_after"] = os.getloadavg()

    # ratio to the NumPy engine of the same size and scheme
    base = {(r["n"], r["scheme"]): r["sps"] for r in results if r["engine"] == "NumPy reference"}
    for r in results:
        r["ratio"] = r["sps"] / base[(r["n"], r["scheme"])]
    print(f"\n{'subunits':>8} {'scheme':11s} {'engine':16s} {'steps/s':>10} {'subunit-steps/s':>15} {'x NumPy':>8}")
    for r in results:
        print(f"{r['n']:8d} {r['scheme']:11s} {r['engine']:16s} {r['sps']:10.1f} {r['sps'] * r['n']:15.3g} "
              f"{r['ratio']:8.2f}")
    print(f"total {total:.0f} s")
    write_report(Path(args.out), results, mach, notes, total, args.seconds, [e[0] for e in engs], devices,
                 args.repeats)
    print(f"wrote {args.out}")


def write_report(path, results, mach, notes, total, seconds, labels, devices, repeats):
    sizes = sorted({r["n"] for r in results})
    get = {(r["n"], r["scheme"], r["engine"]): r for r in results}
    L = ["# Performance\n"]
    L.append("Steps per second of the engines on the same particles, measured side by side in one run "
             "of `scripts/benchmark.py`. All engines integrate the same equations (the tests require "
             "agreement to 1e-8 relative), so the **ratio to the NumPy reference engine** is the figure to "
             "read; absolute numbers depend on the machine and on what else runs on it.\n")
    L.append("## Machine and command\n")
    L.append(f"- {mach['nproc']} cores ({mach['cpu']}), OpenMM {mach['openmm']}, NumPy {mach['numpy']}, "
             f"Python {mach['python']}; load average {mach['load'][0]:.2f} before and "
             f"{mach['load_after'][0]:.2f} after the run (the machine is shared).")
    L.append("- Square rods of the thesis (E = G = 8000, m = 0.1, eta = 5), simple shear rate 1, dt = 1e-3 "
             "strain; each configuration warmed up, then timed over >= "
             f"{seconds:g} s of `sim.step(n)` (`time.perf_counter`, no `getState` in the timed region), "
             f"in {repeats} passes over all configurations (one Context alive at a time), the fastest pass "
             f"kept; the slowest pass was up to "
             f"{100 * max(r['spread'] for r in results):.0f} % slower (median "
             f"{100 * float(np.median([r['spread'] for r in results])):.0f} %), a measure of the noise from "
             f"other work on the machine. Whole benchmark: {total / 60:.1f} min.")
    for n in notes:
        L.append(f"- {n}")
    L.append(f"\n```\n{COMMAND}\n```\n")
    L.append("## Results\n")
    sets = {r["n"]: r["set"] for r in results}
    for scheme in SCHEMES:
        title = "overdamped (forward Euler)" if scheme == "overdamped" else "inertial, `exponential` scheme"
        L.append(f"### {title}\n")
        L.append("| subunits | particles | " + " | ".join(f"{e} steps/s" for e in labels)
                 + " | " + " | ".join(f"{e} x NumPy" for e in labels[1:]) + " |")
        L.append("|---:|---|" + "---:|" * (2 * len(labels) - 1))
        for n in sizes:
            rs = [get[(n, scheme, e)] for e in labels]
            L.append(f"| {n} | {sets[n]} | " + " | ".join(f"{r['sps']:.4g}" for r in rs) + " | "
                     + " | ".join(f"**{r['ratio']:.2f}**" for r in rs[1:]) + " |")
        L.append("")
        L.append("Subunit-steps per second (steps/s x subunits):\n")
        L.append("| subunits | " + " | ".join(labels) + " |")
        L.append("|---:|" + "---:|" * len(labels))
        for n in sizes:
            L.append(f"| {n} | " + " | ".join(f"{get[(n, scheme, e)]['sps'] * n:.3g}" for e in labels) + " |")
        L.append("")

    # interpretation, from the numbers just measured
    def r(n, scheme, e):
        return get[(n, scheme, e)]

    def sps(n, scheme, e):
        return r(n, scheme, e)["sps"]

    def ns(n, scheme, e):
        return 1e9 / (sps(n, scheme, e) * n)

    def compare(x):
        return "no faster than" if x < 1.15 else f"{x:.1f} x as fast as"

    big, small = sizes[-1], sizes[0]
    L.append("## Interpretation\n")
    fastest = {}
    for n in sizes:
        for scheme in SCHEMES:
            best = max(labels, key=lambda e: sps(n, scheme, e))
            fastest.setdefault(best, []).append(f"{n} {scheme}")
    L.append("- Fastest engine (subunits, scheme): " + "; ".join(f"{e}: {', '.join(v)}" for e, v in fastest.items())
             + ".")
    cpu_labels = [e for e in labels if e in ("NumPy reference", "OpenMM Reference", "OpenMM CPU")]
    if len(cpu_labels) < len(labels):
        fastest = {}
        for n in sizes:
            for scheme in SCHEMES:
                best = max(cpu_labels, key=lambda e: sps(n, scheme, e))
                fastest.setdefault(best, []).append(f"{n} {scheme}")
        L.append("- Among the double-precision CPU engines (" + ", ".join(cpu_labels) + "): "
                 + "; ".join(f"{e}: {', '.join(v)}" for e, v in fastest.items()) + ".")
    L.append("- Noise: passes of the same configuration differed by a median "
             f"{100 * float(np.median([x['spread'] for x in results])):.0f} % on this shared machine; the best "
             "pass is kept, but ratios that differ by less than ~15 % should not be read as differences.")
    L.append(
        f"- Cost per subunit-step at {big} subunits (overdamped / exponential): "
        + "; ".join(f"{e} {ns(big, 'overdamped', e):.0f} / {ns(big, 'exponential', e):.0f} ns" for e in labels)
        + ". A rod of n levels has 22 n - 16 bonds on 4 n subunits (about 5.5 bonds per subunit), so the "
        "bonded force is a large part of every step.")
    if "OpenMM CPU" in labels and "OpenMM Reference" in labels:
        q = {s_: sps(big, s_, "OpenMM CPU") / sps(big, s_, "OpenMM Reference") for s_ in SCHEMES}
        L.append(
            f"- The OpenMM CPU platform is {compare(max(q.values()))} the OpenMM Reference platform "
            f"(CPU / Reference at {big} subunits: {q['overdamped']:.2f} overdamped, {q['exponential']:.2f} "
            "exponential). This is what the shared OpenMM notes (OPENMM_NOTES.md beside the checkout) leads one to expect: on the CPU "
            "platform a CustomIntegrator's per-DOF steps *and* bonded forces run the single-threaded "
            "Reference code (about 60 ns per particle per scalar per-DOF step, ~230 ns with vector "
            "functions such as the flow term `rate*vector(...*_y(x), 0, 0)`); the CPU platform's own "
            "speed (SIMD, threads, neighbour lists) is in nonbonded forces, which the core engine does "
            "not use, so the second core hardly helps.")
        L.append(
            f"- At {small} subunits OpenMM runs {sps(small, 'overdamped', 'OpenMM CPU'):.3g} (CPU) and "
            f"{sps(small, 'overdamped', 'OpenMM Reference'):.3g} (Reference) overdamped steps/s against NumPy's "
            f"{sps(small, 'overdamped', 'NumPy reference'):.3g}: at this size the cost is the fixed per-step "
            "overhead (NumPy's per-call overhead, the CustomIntegrator's per-step bookkeeping), not the "
            "subunits. OPENMM_NOTES records ~2e4 steps/s for a 40-subunit rod and ~9e3 for a 160-subunit "
            f"rod on OpenMM CPU; here {sps(small, 'overdamped', 'OpenMM CPU'):.3g} and "
            f"{sps(sizes[1], 'overdamped', 'OpenMM CPU'):.3g}.")
        e_o = {e: sps(big, "overdamped", e) / sps(big, "exponential", e) for e in labels}
        L.append(
            f"- Inertial `exponential` against overdamped, at {big} subunits (steps/s ratio overdamped / "
            "exponential): " + ", ".join(f"{e} {v:.2f}" for e, v in e_o.items()) + ". On OpenMM the "
            "exponential step has three per-DOF expressions (one with the vector flow term, one with "
            "`exp`) instead of two, each a pass over all subunits in the Reference code; on NumPy the "
            "bond force dominates either way.")
    if any(e in labels for e in ("OpenMM OpenCL", "OpenMM CUDA")):
        for e, d in devices.items():
            L.append(
                f"- {e} ran on `{d}`. " + (
                    "That is pocl, an OpenCL implementation on this machine's CPU cores (threads and SIMD "
                    "over the same kernels a GPU would run); per OPENMM_NOTES it is there to exercise GPU "
                    "code paths, and its timings say nothing about a GPU. It does use every core, unlike "
                    "the CPU platform's Reference-code integrator (it ran in the default mixed precision). "
                    "Its speed relative to NumPy, by size: "
                    + ", ".join(f"{n}: {r(n, 'overdamped', e)['ratio']:.2f} / {r(n, 'exponential', e)['ratio']:.2f}"
                                for n in sizes) + " x NumPy (overdamped / exponential)."
                    if "pthread" in d or "Portable" in d else "A GPU device."))
    else:
        L.append("- No GPU platform could be measured on this machine.")
    L.append(
        "- Until the wake or lubrication arrive (they need velocities, hence a C++ plugin per "
        "OPENMM_NOTES) or a GPU is used, pick on a CPU whichever engine the table shows fastest at the "
        "run's size; `scripts/validate_rods.py` times the candidates briefly at start-up and picks the "
"fastest among NumPy, OpenMM Reference and OpenMM CPU (NumPy, for its 3,016 subunits, in the run "
        "of docs/validation/rods.md). It leaves pocl's OpenCL out on purpose: OpenMM calls pocl an "
        "unsupported OpenCL implementation whose results may be incorrect, and it runs in mixed "
        "precision; on a machine with a CUDA device that platform is timed as well.\n")
    text = "\n".join(L)
    # Sections other scripts write into this file (between "<!-- section: NAME -->" and
    # "<!-- end section -->") are kept.
    if path.is_file():
        old = path.read_text()
        at = old.find("\n<!-- section: ")
        if at >= 0:
            text = text.rstrip("\n") + "\n" + old[at:]
    path.write_text(text)


if __name__ == "__main__":
    main()
