"""The package's engines and LAMMPS side by side in one run, on the rods of scripts/benchmark.py.

Same particles, same physics (scripts/lammps_peer.py maps a layout to LAMMPS: harmonic bonds,
``fix brownian`` without noise plus ``fix addforce`` zeta v_inf for the overdamped scheme, velocity
Verlet with rescaled drag for an exact copy of the inertial ``exponential`` scheme), timed the
way scripts/benchmark.py times (warm-up that calibrates the step count, >= ``--seconds`` of
``step(n)`` per configuration, ``--repeats`` passes over all configurations, the fastest kept and
the spread between passes reported). Engines:

* NumPy reference engine (``engine="reference"``), the baseline of every ratio;
* OpenMM CPU with the CustomIntegrator (``engine="openmm", platform="CPU"``, and
  ``integrator="custom"`` where FibreSimulation takes that argument);
* OpenMM CPU with the compiled integrator (``integrator="compiled"``), where FibreSimulation
  accepts it and it builds (otherwise the column is left out and the reason printed);
* LAMMPS on one MPI rank, plain styles (1 thread) and the OPENMP package's styles on 2 threads
  (``-sf omp -pk omp 2``; fix brownian, addforce and viscous have no /omp variant and stay serial).

Particle sets (thesis square rods, E = G = 8000, m = 0.1, eta = 5, shear rate 1, dt = 1e-3):
160 subunits (1 rod of 40 levels), 3,016 (the 22 rods of Table 5.2), 30,080 (188 rods of 40
levels), 300,800 (1,880 rods of 40 levels). ``--sizes 160,3000`` picks the sets nearest those sizes.

Also measured: the Jeffery period of the 40-level rod on the NumPy engine and on LAMMPS (the same
sampling, zero crossings of P_x, analysis.orbit_period), and with ``--suspension N`` a sheared
periodic suspension with lubrication of about N subunits (scripts/benchmark_suspension.py's
16-subunit chains at phi = 0.08) on NumPy and OpenMM (LAMMPS has no lubrication).

Writes the section "lammps" of docs/PERFORMANCE.md (other sections kept). Run from the
repository root (LAMMPS: ``pip install "lammps[mpi]"``, or the ``benchmark`` extra)::

    python3 scripts/benchmark_lammps.py                                # about 15 min
    python3 scripts/benchmark_lammps.py --sizes 160,3000 --seconds 0.5 --repeats 1 --no-periods --suspension 0
"""

from __future__ import annotations

import argparse
import dataclasses
import inspect
import math
import os
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
for p in (str(ROOT / "scripts"), str(ROOT)):
    if p not in sys.path:
        sys.path.insert(0, p)

import lammps_peer  # noqa: E402

LAMMPS, LAMMPS_WHY = lammps_peer.load_lammps()
if LAMMPS is None and "does not load" in (LAMMPS_WHY or ""):
    lammps_peer.reexec_with_library_path()  # returns only where re-running cannot help

from _sections import write_section  # noqa: E402
from benchmark import MASS, VISCOSITY, DT, TABLE_5_2_LEVELS, Timer, machine, rods  # noqa: E402
from openmm_fibre.analysis.orientation import orbit_period, orientation_vector  # noqa: E402
from openmm_fibre.engines.simulation import FibreSimulation  # noqa: E402
from openmm_fibre.errors import ParameterError  # noqa: E402
from openmm_fibre.flows.linear import SimpleShear  # noqa: E402
from openmm_fibre.particles.layout import SubunitLayout  # noqa: E402

SCHEMES = ("overdamped", "exponential")
SET_SPECS = [(160, "1 rod, 40 levels", [40]), (3016, "22 rods of Table 5.2", list(TABLE_5_2_LEVELS)),
             (30080, "188 rods, 40 levels", [40] * 188), (300800, "1880 rods, 40 levels", [40] * 1880)]
COMMAND = "python3 scripts/benchmark_lammps.py"
NUMPY = "NumPy reference"
SAMPLE = 50  # steps between orientation samples in the period runs (0.05 strain)


# ----------------------------------------------------------------------------- engines
def compiled_support():
    """(kwargs for the CustomIntegrator, kwargs for the compiled one or None, why not)."""
    if "integrator" not in inspect.signature(FibreSimulation.__init__).parameters:
        return {}, None, "FibreSimulation takes no integrator= argument in this checkout (no compiled integrator yet)"
    probe = rods([2])
    try:
        sim = FibreSimulation(probe, SimpleShear(), VISCOSITY, DT, "overdamped", engine="openmm", platform="CPU",
                              integrator="compiled", check_stability=False)
        sim.step(2)
        x, _ = sim.state()
        if not np.all(np.isfinite(x)):
            return {"integrator": "custom"}, None, "the compiled integrator gave non-finite positions"
    except Exception as e:  # TypeError, ParameterError, a failed plugin build...: no column, and why
        return {"integrator": "custom"}, None, f"integrator=\"compiled\" refused: {type(e).__name__}: {e}"
    return {"integrator": "custom"}, {"integrator": "compiled"}, None


def engine_list(args):
    custom, compiled, why = compiled_support()
    engs = [(NUMPY, "numpy", dict(engine="reference")),
            ("OpenMM CPU custom", "openmm", dict(engine="openmm", platform="CPU", **custom))]
    notes = []
    if compiled is not None:
        engs.append(("OpenMM CPU compiled", "openmm", dict(engine="openmm", platform="CPU", **compiled)))
    else:
        notes.append(f"OpenMM CPU compiled: column absent, {why}.")
    if LAMMPS is not None:
        for th in args.threads:
            engs.append((f"LAMMPS {th} thread" + ("s" if th > 1 else ""), "lammps", dict(threads=th)))
    else:
        notes.append(f"LAMMPS: skipped, {LAMMPS_WHY}.")
    return engs, notes


def build(kind, kw, parts, layout, scheme, prepared):
    if kind == "lammps":
        return lammps_peer.LammpsPeer(layout, SimpleShear(), VISCOSITY, DT, scheme, prepared=prepared, **kw)
    return FibreSimulation(parts, SimpleShear(), VISCOSITY, DT, scheme, check_stability=False, **kw)


def positions(sim):
    return sim.positions() if isinstance(sim, lammps_peer.LammpsPeer) else sim.state()[0]


def close(sim):
    if isinstance(sim, lammps_peer.LammpsPeer):
        sim.close()


def lammps_version():
    if LAMMPS is None:
        return None
    lmp = LAMMPS.lammps(cmdargs=["-log", "none", "-screen", "none", "-nocite"])
    try:
        return lmp.version()
    finally:
        lmp.close()


# ----------------------------------------------------------------------------- periods
def period_numpy(rod, scheme, max_strain=1000.0):
    """(steps, sample strains, P frames, period) of the NumPy engine: sampled every SAMPLE steps
    until P_x has crossed zero three times (one whole period) and a little more."""
    sim = FibreSimulation([rod], SimpleShear(), VISCOSITY, DT, scheme, engine="reference", check_stability=False)
    S, P = [0.0], [orientation_vector(sim.state()[0], rod.orientation_kind, rod.orientation_ref)]
    while True:
        sim.step(SAMPLE)
        S.append(len(S) * SAMPLE * DT)  # as on LAMMPS (the engine's own strain is a running sum)
        P.append(orientation_vector(sim.state()[0], rod.orientation_kind, rod.orientation_ref))
        if len(S) % 200 == 0 or S[-1] > max_strain:
            try:
                op = orbit_period(S, P, component=0)
                if len(op.crossings) >= 3 and S[-1] > op.crossings[2] + 2.0:
                    break
            except ParameterError:
                if S[-1] > max_strain:
                    raise
    return (len(S) - 1) * SAMPLE, np.array(S), np.array(P), op


def period_lammps(rod, scheme, steps):
    layout = SubunitLayout.from_particles([rod])
    peer = lammps_peer.LammpsPeer(layout, SimpleShear(), VISCOSITY, DT, scheme, strain=steps * DT)
    try:
        frames = peer.trajectory(steps, SAMPLE)
    finally:
        peer.close()
    S = np.arange(len(frames)) * SAMPLE * DT
    P = np.array([orientation_vector(x, rod.orientation_kind, rod.orientation_ref) for x in frames])
    return S, P, orbit_period(S, P, component=0)


def periods():
    rod = rods([40])[0]
    out = []
    for scheme in SCHEMES:
        t0 = time.perf_counter()
        steps, S, P, op = period_numpy(rod, scheme)
        t_np = time.perf_counter() - t0
        print(f"period {scheme}: NumPy {op.period:.10g} ({steps} steps, {t_np:.0f} s)", flush=True)
        peers = [(scheme, "LAMMPS, exact mapping")] + ([("verlet", "LAMMPS, velocity Verlet with drag zeta")]
                                                      if scheme == "exponential" else [])
        for lscheme, label in peers:
            t0 = time.perf_counter()
            S2, P2, op2 = period_lammps(rod, lscheme, steps)
            n = min(len(P), len(P2))
            out.append(dict(scheme=scheme, peer=label, numpy=op.period, lammps=op2.period,
                            rel=op2.period / op.period - 1.0, strain=S[-1], steps=steps,
                            dP=float(np.abs(P2[:n] - P[:n]).max()), t_lammps=time.perf_counter() - t0, t_numpy=t_np))
            print(f"period {scheme}: {label} {op2.period:.10g}, relative difference {out[-1]['rel']:.2e}, "
                  f"max |P difference| {out[-1]['dP']:.2e}", flush=True)
    return out


# ----------------------------------------------------------------------------- suspension
def suspension_timings(size, seconds, repeats, custom, compiled, why_compiled):
    from benchmark_suspension import suspension
    from openmm_fibre.interactions.pairs import Interactions

    parts, cell = suspension(size)
    n = sum(p.n_subunits for p in parts)
    inter = Interactions(lubrication=True, cutoff=0.2, contact_gap=1e-3)
    engs = [(NUMPY + " (direct solve)", dict(engine="reference", interactions=inter)),
            ("OpenMM CPU custom, force's solve",
             dict(engine="openmm", platform="CPU", interactions=dataclasses.replace(inter, solver="force"), **custom))]
    notes = []
    if compiled is not None:
        engs.append(("OpenMM CPU compiled", dict(engine="openmm", platform="CPU", interactions=inter, **compiled)))
    else:
        notes.append(f"OpenMM CPU compiled: absent, {why_compiled}.")
    res = {}
    for rep in range(repeats):
        for label, kw in engs:
            try:
                t0 = time.perf_counter()
                sim = FibreSimulation(parts, SimpleShear(), 1.0, 1e-3, "overdamped", cell=cell, **kw)
                setup = time.perf_counter() - t0
                tm = Timer(sim, seconds, False)
                tm.timed(seconds)
            except Exception as e:  # the compiled integrator may not do lubrication
                notes.append(f"{label}: {type(e).__name__}: {e}")
                engs = [x for x in engs if x[0] != label]
                continue
            res.setdefault(label, []).append((tm.n / tm.times[0], setup))
            print(f"suspension {n} subunits {label:36s} {tm.n / tm.times[0]:9.3g} steps/s", flush=True)
            del tm, sim
    rows = []
    base = max(s for s, _ in res[engs[0][0]])
    for label, v in res.items():
        sps = max(s for s, _ in v)
        rows.append(dict(engine=label, sps=sps, spread=sps / min(s for s, _ in v) - 1.0, ratio=sps / base,
                         ns=1e9 / (sps * n), setup=min(t for _, t in v)))
    return dict(n=n, particles=len(parts), side=cell.size[0], rows=rows, notes=notes)


# ----------------------------------------------------------------------------- main
def pick_sets(sizes):
    if not sizes:
        return SET_SPECS
    want = [float(s) for s in sizes.split(",") if s]
    out = []
    for w in want:
        best = min(SET_SPECS, key=lambda spec: abs(math.log(spec[0] / w)))
        if best not in out:
            out.append(best)
    return sorted(out)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--sizes", default="", help="comma-separated subunit counts (nearest sets), default all four")
    ap.add_argument("--seconds", type=float, default=2.0, help="minimum timed duration per configuration")
    ap.add_argument("--seconds-large", type=float, default=0.5,
                    help="the same for the sets above 1e5 subunits (a step there takes ~0.1 s)")
    ap.add_argument("--repeats", type=int, default=3, help="passes over all configurations (the best is kept)")
    ap.add_argument("--threads", default="1,2", help="LAMMPS OpenMP thread counts (one MPI rank)")
    ap.add_argument("--no-periods", action="store_true", help="skip the Jeffery period comparison")
    ap.add_argument("--suspension", type=int, default=10000,
                    help="subunits of the lubricated suspension to time (0: none)")
    ap.add_argument("--out", default=str(ROOT / "docs" / "PERFORMANCE.md"), help="markdown file to write into")
    args = ap.parse_args(argv)
    args.threads = [int(t) for t in args.threads.split(",") if t]
    argv_used = sys.argv[1:] if argv is None else list(argv)

    mach = machine()
    mach["lammps"] = lammps_version()
    engs, notes = engine_list(args)
    print(f"{mach['nproc']} x {mach['cpu']}, OpenMM {mach['openmm']}, LAMMPS {mach['lammps']}, "
          f"load {mach['load'][0]:.2f}", flush=True)
    for n in notes:
        print("note:", n)
    t_all = time.perf_counter()
    period_rows = [] if args.no_periods or LAMMPS is None else periods()

    specs = pick_sets(args.sizes)
    work = tempfile.TemporaryDirectory(prefix="fibre-bench-lammps-")
    sets = []
    for n_nominal, name, levels in specs:
        parts = rods(levels)
        layout = SubunitLayout.from_particles(parts)
        prepared = None
        if LAMMPS is not None:
            d = Path(work.name) / str(layout.n_subunits)
            d.mkdir()
            prepared = lammps_peer.prepare(layout, SimpleShear(), 1e4, d)
        sets.append((name, parts, layout, prepared))
    timings, info = {}, {}
    for rep in range(args.repeats):
        print(f"pass {rep + 1}/{args.repeats}", flush=True)
        for name, parts, layout, prepared in sets:
            n_sub = layout.n_subunits
            seconds = args.seconds_large if n_sub > 1e5 else args.seconds
            for scheme in SCHEMES:
                for label, kind, kw in engs:
                    t0 = time.perf_counter()
                    sim = build(kind, kw, parts, layout, scheme, prepared)
                    setup = time.perf_counter() - t0
                    tm = Timer(sim, seconds, False)
                    tm.timed(seconds)
                    if not np.all(np.isfinite(positions(sim))):
                        raise RuntimeError(f"{label} {scheme} {name}: non-finite positions")
                    key = (n_sub, scheme, label)
                    timings.setdefault(key, []).append(tm.n / tm.times[0])
                    info[key] = dict(set=name, steps=tm.n, seconds=tm.times[0], setup=setup)
                    print(f"{n_sub:7d} {scheme:11s} {label:20s} {tm.n / tm.times[0]:10.4g} steps/s  "
                          f"({tm.n} steps in {tm.times[0]:.2f} s, setup {setup:.2f} s)", flush=True)
                    close(sim)
                    del tm, sim
    work.cleanup()
    results = []
    for key, v in timings.items():
        n_sub, scheme, label = key
        results.append(dict(n=n_sub, scheme=scheme, engine=label, sps=max(v), spread=max(v) / min(v) - 1.0,
                            **info[key]))
    base = {(r["n"], r["scheme"]): r["sps"] for r in results if r["engine"] == NUMPY}
    for r in results:
        r["ratio"] = r["sps"] / base[(r["n"], r["scheme"])]

    susp = None
    if args.suspension:
        custom, compiled, why = compiled_support()
        susp = suspension_timings(args.suspension, args.seconds, args.repeats, custom, compiled, why)
    total = time.perf_counter() - t_all
    mach["load_after"] = os.getloadavg()
    labels = [e[0] for e in engs]
    print(f"\n{'subunits':>8} {'scheme':11s} {'engine':20s} {'steps/s':>10} {'x NumPy':>8} {'spread':>7}")
    for r in sorted(results, key=lambda r: (r["n"], r["scheme"], labels.index(r["engine"]))):
        print(f"{r['n']:8d} {r['scheme']:11s} {r['engine']:20s} {r['sps']:10.4g} {r['ratio']:8.2f} "
              f"{100 * r['spread']:6.0f}%")
    print(f"total {total / 60:.1f} min")
    body = report(results, labels, notes, mach, period_rows, susp, total, args, argv_used)
    write_section(args.out, "lammps", body)
    print(f"wrote section 'lammps' of {args.out}")


def report(results, labels, notes, mach, period_rows, susp, total, args, argv_used):
    get = {(r["n"], r["scheme"], r["engine"]): r for r in results}
    sizes = sorted({r["n"] for r in results})
    cmd = COMMAND + ("" if not argv_used else " " + " ".join(argv_used))
    L = ["", "## The package's engines and LAMMPS (scripts/benchmark_lammps.py)", "",
         "The square rods of the tables above, run on the NumPy engine, OpenMM CPU (CustomIntegrator"
         + (" and compiled integrator" if any("compiled" in e for e in labels) else "")
         + ") and LAMMPS, side by side in one run: the same subunits, bonds and flow, the same step "
         "(scripts/lammps_peer.py; tests/test_lammps_peer.py checks that LAMMPS's forces and trajectories "
         "equal the package's to rounding). **Ratios to the NumPy engine** are the figures to read.", "",
         f"```\n{cmd}\n```", "",
         f"- Machine: {mach['nproc']} cores ({mach['cpu']}), load average {mach['load'][0]:.2f} before and "
         f"{mach['load_after'][0]:.2f} after (a shared machine); OpenMM "
         f"{mach['openmm']}, NumPy {mach['numpy']}, Python {mach['python']}, LAMMPS {mach['lammps']} "
         "(PyPI wheel `lammps[mpi]`, MPICH).",
         f"- Timing as in scripts/benchmark.py: per configuration a warm-up that calibrates the step count, "
         f"then >= {args.seconds:g} s of `step(n)` ({args.seconds_large:g} s above 1e5 subunits), "
         f"{args.repeats} passes over all configurations, the fastest kept. The slowest pass was up to "
         f"{100 * max(r['spread'] for r in results):.0f} % slower (median "
         f"{100 * float(np.median([r['spread'] for r in results])):.0f} %). Whole run {total / 60:.1f} min.",
         "- LAMMPS set-up: `units lj`, `atom_style angle`, `boundary f f f` (a fixed box holding the run), "
         "`bond_style harmonic` with K = k_e / 2 (LAMMPS's E = K (r - r0)^2), one bond type per distinct "
         "(k_e, rest length) (joints, absent in these rods: `angle_style cosine` K = k_b for straight, "
         "`harmonic` K = k_b / 2 for bent ones, `hybrid` for both), `pair_style zero` (no pair forces; "
         "without a pair style the OPENMP bonded styles return unreduced forces on 2 threads), no "
         "neighbour-list rebuilds during runs (one rank, nothing migrates). LAMMPS's `fix brownian` and "
         "`fix viscous` know no background flow, so the flow enters as a force: "
         "overdamped = `fix brownian 1.0 1 rng none gamma_t zeta` (noise off; it insists on T > 0, "
         "which then enters nothing) + `fix addforce` zeta v_inf(r) (an atom-style variable), i.e. "
         "x' = x + dt (v_inf + f / zeta), the package's forward Euler. Inertial = `fix nve` + `fix viscous "
         "gamma` + `fix addforce gamma v_inf` with the bond stiffness scaled by gamma / zeta, gamma = m (1 - "
         "exp(-dt zeta / m)) / dt: velocity Verlet's half-step velocity then follows the package's "
         "`exponential` scheme exactly, v' = w + (v - w) exp(-dt zeta / m), r' = r + dt v'.",
         "- LAMMPS threads: one MPI rank in every column (the wheel's MPICH works, but ranks need "
         "`mpirun` and ghost atoms across a decomposed box); 2 threads = the OPENMP package's `/omp` "
         "bond styles (`-sf omp -pk omp 2`, OMP_WAIT_POLICY=" + lammps_peer.OMP_WAIT_POLICY + ": passive waits, "
         "since spinning threads lose whole time slices on a shared machine); fix brownian, nve, viscous and addforce have no /omp "
         "version and stay serial. The OpenMM CPU platform runs its CustomIntegrator's steps and "
         "bonded forces in single-threaded Reference code (see above)."]
    for n in notes:
        L.append(f"- {n}")
    if period_rows:
        L += ["", "### Jeffery period of the 40-level rod, LAMMPS against the NumPy engine", "",
              f"Sampled every {SAMPLE} steps ({SAMPLE * DT:g} strain), the period from the zero crossings of P_x "
              "(`analysis.orbit_period`, crossings k and k + 2), the same run length on both.", "",
              "| scheme | LAMMPS run | strain | NumPy period | LAMMPS period | relative difference | max abs P difference |",
              "|---|---|---:|---:|---:|---:|---:|"]
        for p in period_rows:
            L.append(f"| {p['scheme']} | {p['peer']} | {p['strain']:.1f} | {p['numpy']:.10g} | {p['lammps']:.10g} | "
                     f"{p['rel']:.2e} | {p['dP']:.2e} |")
        L += ["", "The exact mappings run the package's own equations, so they agree to rounding (far below the "
              "5e-7 of the issue). Velocity Verlet with the physical drag zeta (what a LAMMPS user would "
              "write first) integrates the same equation of motion with another scheme: its period differs by "
              "the scheme's error at this dt."]
    for scheme in SCHEMES:
        title = "overdamped (forward Euler)" if scheme == "overdamped" else "inertial, `exponential` scheme"
        L += ["", f"### Steps per second, {title}", "",
              "| subunits | particles | " + " | ".join(labels) + " | " + " | ".join(f"{e} x NumPy" for e in labels[1:])
              + " | spread (max) |",
              "|---:|---|" + "---:|" * (2 * len(labels))]
        for n in sizes:
            rs = [get.get((n, scheme, e)) for e in labels]
            L.append(f"| {n} | {rs[0]['set']} | " + " | ".join(f"{r['sps']:.4g}" for r in rs) + " | "
                     + " | ".join(f"**{r['ratio']:.2f}**" for r in rs[1:]) + " | "
                     + f"{100 * max(r['spread'] for r in rs):.0f} % |")
        L += ["", "ns per subunit-step: " + "; ".join(
            f"{n}: " + ", ".join(f"{e} {1e9 / (get[(n, scheme, e)]['sps'] * n):.0f}" for e in labels) for n in sizes)
            + "."]
    if susp:
        L += ["", f"### A sheared suspension with lubrication, {susp['n']} subunits", "",
              f"{susp['particles']} chains of 16 subunits at phi = 0.08 in a Lees-Edwards cell of side {susp['side']:.1f} "
              "(scripts/benchmark_suspension.py's suspension), lubrication L_lub = 0.2a, eps_gap = 1e-3, overdamped "
              "Euler, dt = 1e-3, timed as above. LAMMPS is not in this table: it has no lubrication of this form.", "",
              "| engine | steps/s | ns per subunit-step | x NumPy | spread | setup s |", "|---|---:|---:|---:|---:|---:|"]
        for r in susp["rows"]:
            L.append(f"| {r['engine']} | {r['sps']:.3g} | {r['ns']:.0f} | **{r['ratio']:.2f}** | "
                     f"{100 * r['spread']:.0f} % | {r['setup']:.1f} |")
        for n in susp["notes"]:
            L.append(f"\n- {n}")
    L.append("")
    return "\n".join(L)


if __name__ == "__main__":
    main()
