"""Cost of sampling a 2D finite-element field, per subunit-step, on every engine (docs/PERFORMANCE.md).

Each subunit samples the imposed flow at its own position every step. Here the same particles
are stepped in simple shear (a linear flow: a few multiply-adds per subunit) and in the Couette
field of thesis ch. 6 (the tabulated bicubic spline, :mod:`openmm_fibre.flows.fieldflow`), side by side
in one run, on the NumPy reference engine and the OpenMM platforms. Two particle sets:

* free subunits (no bonds): the step is almost only the flow, so the difference is the sampling;
* rods of Fig. 6.1 (84 subunits each, E = G = 8000): the sampling beside a realistic force load.

The cost of sampling is (1/steps_per_s(field) - 1/steps_per_s(shear)) / subunits. Overdamped
Euler, dt = 1e-4 strain (small, so nothing moves far during timing); each configuration warmed
up, then timed over >= ``--seconds`` of ``sim.step(n)``, best of ``--repeats`` passes.

Writes the section "field-sampling" of docs/PERFORMANCE.md (other sections are kept)::

    python3 scripts/benchmark_field.py
"""

from __future__ import annotations

import argparse
import os
import platform as pyplatform
import time
from pathlib import Path

import numpy as np
import openmm as mm

from _sections import write_section  # noqa: E402
from openmm_fibre.particles.builders import BUILDERS
from openmm_fibre.flows.fieldflow import FieldFlow
from openmm_fibre.flows.fieldio import read_field
from openmm_fibre.flows.linear import SimpleShear
from openmm_fibre.engines.simulation import FibreSimulation
from openmm_fibre.particles.species import Species

ROOT = Path(__file__).resolve().parent.parent
FIELD = ROOT / "systems" / "fields" / "couette.vtu"
SCALE = 269.0
DT = 1e-4


def particle_sets(rng):
    sets = []
    for n in (1000, 10000):
        r = rng.uniform(1.3, 3.4, n) * SCALE
        t = rng.uniform(0, 2 * np.pi, n)
        sets.append((f"{n} free subunits", [Species(f"s{i}", [[ri * np.cos(ti), ri * np.sin(ti), 0.0]],
                                                   np.zeros((0, 2), int), [], []) for i, (ri, ti) in enumerate(zip(r, t))]))
    rods = []
    for k in range(12):
        ang = 2 * np.pi * k / 12
        c = 2.2 * SCALE * np.array([np.cos(ang), np.sin(ang), 0.0])
        rods.append(BUILDERS["twisted_rod"]().oriented([np.cos(ang), np.sin(ang), 0]).centred_at(c))
    sets.append(("12 rods of Fig. 6.1", rods))
    return sets


def engines():
    names = [mm.Platform.getPlatform(i).getName() for i in range(mm.Platform.getNumPlatforms())]
    out = [("NumPy reference", "reference", None)]
    for p in ("Reference", "CPU", "OpenCL", "CUDA"):
        if p in names:
            out.append((f"OpenMM {p}", "openmm", p))
    return out


def time_steps(sim, seconds):
    sim.step(10)
    sim.state()
    n = 10
    while True:
        t0 = time.perf_counter()
        sim.step(n)
        sim.state()  # forces GPU work to finish
        el = time.perf_counter() - t0
        if el >= seconds:
            return n / el
        n = int(n * max(2.0, 1.2 * seconds / max(el, 1e-6)))


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--seconds", type=float, default=1.5)
    ap.add_argument("--repeats", type=int, default=2)
    ap.add_argument("--out", default=str(ROOT / "docs" / "PERFORMANCE.md"))
    args = ap.parse_args(argv)
    t_all = time.perf_counter()
    t0 = time.perf_counter()
    field = read_field(FIELD)
    flow = FieldFlow(field, SCALE)
    t_tab = time.perf_counter() - t0
    err = flow.tabulation_error()
    shear = SimpleShear(1.0)
    sets = particle_sets(np.random.default_rng(1))
    engs = engines()
    best = {}
    for rep in range(args.repeats):
        for set_name, parts in sets:
            for label, engine, plat in engs:
                for fname, f in (("shear", shear), ("field", flow)):
                    t0 = time.perf_counter()
                    kw = {"integrator": "custom"} if engine == "openmm" else {}   # the CustomIntegrator's spline
                    sim = FibreSimulation(parts, f, 5.0, DT, "overdamped", engine=engine, platform=plat or "auto",
                                          check_stability=False, **kw)
                    setup = time.perf_counter() - t0
                    sps = time_steps(sim, args.seconds)
                    key = (set_name, label, fname)
                    best[key] = max(best.get(key, 0.0), sps)
                    best[key + ("setup",)] = setup
                    print(f"pass {rep + 1}: {set_name:22s} {label:16s} {fname:6s} {sps:10.1f} steps/s "
                          f"(setup {setup:.2f} s)", flush=True)
                    del sim
    total = time.perf_counter() - t_all
    rows = []
    for set_name, parts in sets:
        n = sum(p.n_subunits for p in parts)
        base = best[(set_name, "NumPy reference", "field")]
        for label, _, _ in engs:
            a, b = best[(set_name, label, "shear")], best[(set_name, label, "field")]
            cost = (1.0 / b - 1.0 / a) / n * 1e9
            rows.append((set_name, n, label, a, b, cost, b / base, best[(set_name, label, "field", "setup")]))
    L = ["", "## Sampling a 2D field (thesis ch. 6-7)", ""]
    L.append("Written by `python3 scripts/benchmark_field.py` "
             f"({os.cpu_count()} cores, {pyplatform.processor() or pyplatform.machine()}, OpenMM {mm.__version__}; "
             f"load average {os.getloadavg()[0]:.2f} at the end; whole benchmark {total / 60:.1f} min). "
             "The same particles stepped in simple shear and in the Couette field (overdamped Euler, "
             f"dt = {DT:g}); best of {args.repeats} passes of >= {args.seconds:g} s each. "
             "**Sampling cost** = (1/steps/s in the field - 1/steps/s in shear) / subunits: the extra time one "
             "subunit-step costs for looking the flow up in the tabulated field instead of evaluating K.x.\n")
    L.append(f"- Field: `systems/fields/couette.vtu` ({len(field.points)} nodes, {len(field.cells)} quadratic "
             f"triangles), tabulated on a {len(flow.gx)} x {len(flow.gy)} grid (spacing {flow.grid_spacing:.4g} R_i) "
             f"in {t_tab:.2f} s. Spline against the FE solution at {err['points']} random points: max "
             f"{err['max']:.2e}, rms {err['rms']:.2e} of the largest speed; {err['max_away_from_walls']:.2e} "
             "more than two grid cells from a wall.")
    L.append("- OpenMM OpenCL here is pocl on this machine's CPU cores, **not a GPU timing**." if any(
        "OpenCL" in e[0] for e in engs) else "- No OpenCL platform here.")
    L.append("")
    L.append("| particles | subunits | engine | steps/s, shear | steps/s, field | sampling cost, ns per subunit-step | "
             "field run x NumPy | setup s (field) |")
    L.append("|---|---:|---|---:|---:|---:|---:|---:|")
    for set_name, n, label, a, b, cost, ratio, setup in rows:
        L.append(f"| {set_name} | {n} | {label} | {a:.4g} | {b:.4g} | {cost:.0f} | {ratio:.2f} | {setup:.2f} |")
    L.append("")
    L.append("Reading: on the OpenMM Reference and CPU platforms the per-DOF CustomIntegrator runs "
             "single-threaded Reference code, which evaluates the tabulated spline per subunit; the NumPy engine "
             "evaluates it vectorised. Negative or tiny costs mean the sampling is lost in the noise of the "
             "rest of the step.")
    L.append("")
    path = Path(args.out)
    write_section(path, "field-sampling", "\n".join(L))
    print(f"wrote {path}")


if __name__ == "__main__":
    main()
