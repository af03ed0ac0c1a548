"""Interacting chain-method suspensions (thesis sections 3.5.2-3.5.4): rigid fibres with
lubrication (and the wake where it is affordable) sheared to a steady window, their TIF-PTG
viscosity and normal stress coefficients, the particle-stress viscosity beside them, and the
interaction coefficient C_i (Fig. 3.23); then the stiffness result of Figs. 3.18-3.22 at NF 46
in both joint modes with the step halved.

Writes docs/validation/chain_suspension.md (+ .json) and docs/figures/chain_suspension.png.

    python3 scripts/validate_chain_suspension.py                       # about 1 h on 2 cores
    python3 scripts/validate_chain_suspension.py --strain 40 --stiff-strain 10   # ~10 min

Cuts from the thesis (strain 1000, the wake at every NF, NF up to 90, 3 seeds) are listed in
the output with the measured cost of the full runs (docs/PERFORMANCE.md, section chain).
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from openmm_fibre.analysis.orientation import orientation_tensors  # noqa: E402
from openmm_fibre.analysis.rheology import (thesis_viscosity_fit, interaction_coefficient, particle_stress, steady_mean,  # noqa: E402
                                            tif_coefficient, tif_stress, shear_functions, volume_fraction)
from openmm_fibre.chain.compiled import CompiledChainEngine  # noqa: E402
from openmm_fibre.chain.engine import ChainEngine, ChainMethod  # noqa: E402
from openmm_fibre.chain.geometry import fibres_from_species  # noqa: E402
from openmm_fibre.chain.hydro import bead_pairs  # noqa: E402
from openmm_fibre.flows.cell import PeriodicCell  # noqa: E402
from openmm_fibre.flows.linear import SimpleShear  # noqa: E402
from openmm_fibre.interactions.pairs import Interactions  # noqa: E402
from openmm_fibre.particles.builders import BUILDERS  # noqa: E402
from openmm_fibre.particles.suspension import random_suspension  # noqa: E402

AR, SIDE = 16.9, 33.8
CELL = PeriodicCell((SIDE,) * 3)


def thesis_fit_rigid(phi):
    """gamma(phi) of eq. 4.13: the thesis's fit at theta_fibre = 0 (straight rigid fibres)."""
    return thesis_viscosity_fit(phi, 0.0)


def run(nf, strain, *, wake, seed=1, dt=0.01, E=None, G=None, mode="consistent", label="", curvature=0.0,
        engine="numpy", hard_core_solve="contacts"):
    chain = BUILDERS["chain"](n=16, shape="arc", curvature_deg=curvature) if curvature else BUILDERS["chain"](n=16)
    # Insertion as before up to NF 46; beyond it stalls (near NF 60), and the relaxation packs them.
    placement = "insertion" if nf <= 46 else "relaxation"
    ps = random_suspension(chain, CELL.size, count=nf, seed=seed, margin=0.1, placement=placement)
    fibres, com, frames = fibres_from_species(ps, AR, E, G)
    inter = Interactions(lubrication=True, wake=wake, wake_window=SIDE)
    # the compiled step gives the NumPy engine's trajectory to round-off (tests/test_chain_compiled.py)
    make = CompiledChainEngine if engine == "openmm" else ChainEngine
    e = make(fibres, com, frames, SimpleShear(), 1.0, dt, ChainMethod(mode=mode, E=E, G=G, hard_core_solve=hard_core_solve), inter, CELL)
    every = 0.5
    spf = int(round(every / dt))
    n_out = int(round(strain / every))
    offsets = np.arange(nf + 1) * 16
    phi = volume_fraction(nf, 16, 1.0, SIDE)
    rec = {"strain": [], "P": [], "tau_p": []}
    deepest = 0.0   # the deepest overlap between beads of different fibres at the samples (chain_hard_core.md)
    t0 = time.perf_counter()
    for k in range(n_out + 1):
        if k:
            e.step(spf)
        x, _ = e.state()
        rec["strain"].append(e.strain)
        rec["P"].append(e.orientations.copy())
        rec["tau_p"].append(particle_stress(x, e.fluid_forces(), offsets, CELL.volume).stresslet)
        gap = bead_pairs(x, 16, 1.0, 0.0, *e.lattice())[3]
        deepest = max(deepest, float(-gap.min()) if len(gap) and gap.min() < 0 else 0.0)
        if k % max(1, n_out // 10) == 0:
            el = time.perf_counter() - t0
            print(f"  {label} NF {nf}: strain {e.strain:.1f}/{strain} ({el:.0f} s)", file=sys.stderr, flush=True)
    wall = time.perf_counter() - t0
    t = np.array(rec["strain"])
    P = np.array(rec["P"])
    a2, a4 = orientation_tensors(P)
    K = SimpleShear().unit_gradient
    tau = tif_stress(None, K, phi, AR, a4=a4)
    sf = shear_functions(tau, 1.0)
    tau_p = np.array(rec["tau_p"])
    eta_p = 1.0 + tau_p[:, 0, 1]
    window = (strain / 2, strain)
    eta = steady_mean(t, sf.viscosity, window, 5)
    psi1 = steady_mean(t, sf.psi1, window, 5)
    psi2 = steady_mean(t, sf.psi2, window, 5)
    etap = steady_mean(t[1:], eta_p[1:], window, 5)
    m2 = steady_mean(t, a2, window, 5).mean
    m4 = steady_mean(t, a4, window, 5).mean
    ci = interaction_coefficient(m2, m4, K, AR)
    return {"label": label, "curvature": curvature, "nf": nf, "phi": phi, "strain": strain, "dt": dt, "wake": wake, "E": E, "mode": mode,
            "seed": seed, "placement": placement, "engine": engine, "hard_core_solve": hard_core_solve,
            "window": list(window), "eta_r": eta.mean, "eta_se": eta.stderr, "psi1": psi1.mean, "psi1_se": psi1.stderr,
            "psi2": psi2.mean, "psi2_se": psi2.stderr, "eta_particle": etap.mean, "eta_particle_se": etap.stderr,
            "ci": ci.ci, "ci_thesis_style": ci.thesis_ci, "ci_rank": int(ci.rank),
            "thesis_fit": float(thesis_fit_rigid(phi)), "deepest_overlap": deepest, **{k: v for k, v in e.lubrication_statistics().items() if k != "solver"}, "wall_s": wall, "series": [t.tolist(), sf.viscosity.tolist()]}


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--strain", type=float, default=200.0, help="strain of the rigid runs")
    ap.add_argument("--wake-strain", type=float, default=60.0, help="strain of the NF 16 run with the wake")
    ap.add_argument("--stiff-strain", type=float, default=30.0, help="strain of each stiffness run (NF 46)")
    ap.add_argument("--skip-stiffness", action="store_true")
    ap.add_argument("--nf", type=int, nargs="*", default=[5, 16, 31, 46], help="fibre counts of the rigid runs")
    ap.add_argument("--seeds", type=int, nargs="+", default=[1], help="placement seeds of the rigid and stiffness runs")
    ap.add_argument("--stiff-nf", type=int, default=46, help="fibre count of the stiffness runs")
    ap.add_argument("--engine", choices=("numpy", "openmm"), default="numpy",
                    help="engine of the rigid and stiffness runs")
    ap.add_argument("--no-wake-run", action="store_true", help="skip the NF 16 run with the wake")
    ap.add_argument("--stiff-dts", type=float, nargs="+", default=[0.01, 0.005], help="steps of the stiffness runs")
    ap.add_argument("--stiff-modes", nargs="+", default=["thesis", "consistent"], help="joint modes of the stiffness runs")
    ap.add_argument("--name", default="chain_suspension", help="doc section name (docs/validation/NAME.md)")
    ap.add_argument("--from-json", action="store_true",
                    help="re-render docs/validation/NAME.md from its JSON (no runs; the figure loses its time series)")
    ap.add_argument("--curved", action="store_true",
                    help="only the curved fibres of Figs. 4.7-4.10 (NF 46, 0, 4 and 10 degrees; docs/validation/chain_curved.md)")
    ap.add_argument("--curvatures", type=float, nargs="+", default=[0.0, 4.0, 10.0],
                    help="theta_fibre values (degrees) of --curved, e.g. 0 0.01 0.1 for AC10's continuity check")
    ap.add_argument("--curved-name", default="chain_curved", help="doc section of --curved (docs/validation/NAME.md)")
    ap.add_argument("--resume", action="store_true",
                    help="keep the runs already in docs/validation/NAME.json that match a planned run (same label, NF, "
                         "strain, dt, mode, wake), and save the JSON after each new run, so an interrupted sweep goes on")
    ap.add_argument("--hard-core-solve", choices=("contacts", "push"), default="contacts",
                    help="the hard core's rule (push: as the runs before the contact solve were made)")
    ap.add_argument("--jobs", type=int, default=1, help="runs at once, one process each (each keeps its own order)")
    ap.add_argument("--out", default=str(ROOT / "docs"))
    args = ap.parse_args(argv)
    out = Path(args.out)
    if args.from_json and args.curved:
        saved = json.loads((out / "validation" / f"{args.curved_name}.json").read_text())
        write_curved(saved["runs"], out, saved["command"], args.curved_name)
        return
    if args.from_json:
        res = json.loads((out / "validation" / f"{args.name}.json").read_text())
        write(res, out, res.get("command", "(see the JSON)"), args)
        return
    if args.curved:
        res = [run(46, args.strain, wake=False, curvature=t, label=f"{t:g} deg", engine=args.engine,
                   hard_core_solve=args.hard_core_solve)
               for t in args.curvatures]
        write_curved(res, out, "python3 scripts/validate_chain_suspension.py " + " ".join(argv or sys.argv[1:]),
                     args.curved_name)
        return
    cmd = ("python3 scripts/validate_chain_suspension.py " + " ".join(argv if argv is not None else sys.argv[1:])).strip()
    path = out / "validation" / f"{args.name}.json"
    done = json.loads(path.read_text()) if args.resume and path.exists() else {}
    res = {"rigid": [], "stiffness": []}

    pending = []   # (group, slot, nf, strain, kw) of the runs not kept from the JSON

    def planned(group, nf, strain, **kw):
        kw.setdefault("dt", 0.01)
        kw.setdefault("mode", "consistent")
        for r in done.get(group, []):
            if (r["label"], r["nf"], r["strain"], r["dt"], r["mode"], r["wake"], r.get("hard_core_solve", "push")) == (
                    kw["label"], nf, strain, kw["dt"], kw["mode"], kw["wake"], args.hard_core_solve):
                print(f"  {kw['label']} NF {nf} dt {kw['dt']:g}: kept from {path.name}", file=sys.stderr)
                res[group].append(r)
                return
        res[group].append(None)
        pending.append((group, len(res[group]) - 1, nf, strain,
                        dict(kw, engine=args.engine, hard_core_solve=args.hard_core_solve)))

    if not args.no_wake_run:
        planned("rigid", 16, args.wake_strain, wake=True, label="rigid, lubrication + wake")
    def seeded(label, seed):   # seed 1 keeps the label of the runs made before there were seeds
        return label if seed == 1 else f"{label}, seed {seed}"

    for seed in args.seeds:
        for nf in args.nf:
            planned("rigid", nf, args.strain, wake=False, seed=seed, label=seeded("rigid, lubrication", seed))
    if not args.skip_stiffness:
        for seed in args.seeds:
            for dt in args.stiff_dts:
                planned("stiffness", args.stiff_nf, args.stiff_strain, wake=False, dt=dt, seed=seed,
                        label=seeded("rigid", seed))
                for mode in args.stiff_modes:
                    planned("stiffness", args.stiff_nf, args.stiff_strain, wake=False, dt=dt, E=1e8, G=1e8 / 2.7,
                            mode=mode, seed=seed, label=seeded(f"E 1e8 {mode}", seed))
    # The runs are independent: --jobs of them at once, the JSON saved after each (with --resume).
    with _pool(args.jobs) as pool:
        for (group, slot, *_), r in zip(pending, pool.imap(_run_spec, [p[2:] for p in pending])):
            res[group][slot] = r
            if args.resume:
                save_json({k: [x for x in v if x is not None] for k, v in res.items()}, path, cmd + " (partial)")
    write(res, out, cmd, args)


def hard_core_text(runs):
    """The hard-core rule of the runs (those made before the contact solve, with no record of it,
    used the push)."""
    solves = sorted({r.get("hard_core_solve", "push") for r in runs})
    names = {"contacts": "the contact solve, every overlap at once", "push": "the push of each fibre along its "
             "deepest overlap, which leaves NF 64-90 interpenetrating: chain_hard_core.md"}
    return "; ".join(names[s] for s in solves)


def _run_spec(spec):
    nf, strain, kw = spec
    return run(nf, strain, **kw)


class _Serial:
    """A stand-in for a process pool of one: the runs in this process, in order."""

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        return False

    def imap(self, f, items):
        return map(f, items)


def _pool(jobs):
    if jobs <= 1:
        return _Serial()
    import multiprocessing

    return multiprocessing.get_context("spawn").Pool(jobs)


def save_json(res, path, cmd):
    """The results without their time series, and the command that made them."""
    slim = {k: [{kk: vv for kk, vv in r.items() if kk != "series"} for r in v] for k, v in res.items()
            if k != "command"}
    slim["command"] = cmd
    path.write_text(json.dumps(slim, indent=1, default=float))


def r0_transient(res):
    """Whether the runs are shorter than two Jeffery half-periods (their windows are transient)."""
    return all(r["strain"] < 106.6 for r in res)


def write_curved(res, out, cmd, name="chain_curved"):
    curvatures = ", ".join(f"{r['curvature']:g}" for r in res)
    title = ("## Curved rigid fibres (thesis ch. 4, Figs. 4.7-4.10)" if name == "chain_curved" else
             f"## Curved rigid fibres at {curvatures} degrees (thesis ch. 4; spec AC10's continuity)")
    L = [title, "",
         f"Produced by `{cmd}`. NF 46 (phi 0.0798) rigid arcs of 16 touching beads, total curvature theta_fibre "
         "spread equally over the 14 joints in one plane (A31), P the chord, TIF-PTG on P (4.9), lubrication "
         "solved implicitly, hard core, no wake" + engines_used(res) + "; second-half means with 5 block errors, "
         "one seed.", "",
         "| theta_fibre (deg) | strain | eta_r (TIF) | +- | <Px^2 Py^2> implied | thesis fit (4.12) | run / fit | "
         "C_i | hard-core moves |", "|---:|---:|---:|---:|---:|---:|---:|---:|---:|"]
    for r in res:
        fit = float(thesis_viscosity_fit(r["phi"], r["curvature"]))
        implied = (r["eta_r"] - 1) / (2 * tif_coefficient(r["phi"], AR))
        L.append(f"| {r['curvature']:g} | {r['strain']:g} | {r['eta_r']:.4f} | {r['eta_se']:.4f} | {implied:.4f} | "
                 f"{fit:.3f} | {r['eta_r'] / fit:.3f} | {r['ci']:.2e} | {r['hard_core_moves']} |")
    base = res[0]
    spread = [(r["eta_r"] - base["eta_r"]) / np.hypot(r["eta_se"], base["eta_se"]) for r in res[1:]]
    L += ["", "The thesis's fit rises steeply from 0 to 4 degrees (1.657 to 2.466 at this phi: +49 %; about 0.3 "
          "eta_r per degree near 0), which needs <Px^2 Py^2> to grow from about 0.037 to 0.083. Alone, a curved "
          "fibre's chord follows Jeffery exactly (A31: no spin, no curved-fibre drift in this model), so any rise "
          "must come from the interactions. Measured: each curvature's eta_r differs from the first row's by "
          + ", ".join(f"{z:+.1f}" for z in spread) + " combined standard errors"
          + (f"; the window ({base['strain'] / 2:g}-{base['strain']:g}) is shorter than two Jeffery half-periods, "
             "so it is transient (the suspension section says why)" if r0_transient(res) else "") + "."]
    slim = [{k: v for k, v in r.items() if k != "series"} for r in res]
    (out / "validation" / f"{name}.json").write_text(json.dumps({"command": cmd, "runs": slim}, indent=1, default=float))
    (out / "validation" / f"{name}.md").write_text("\n".join(L) + "\n")
    print("\n".join(L))


def overlap(r):
    """The run's deepest bead overlap in a, or "not measured" (runs before it was recorded)."""
    return f"{r['deepest_overlap']:.3f}" if "deepest_overlap" in r else "not measured"


def engines_used(runs):
    """Which runs took the OpenMM engine's compiled chain step, as their records say ('' if none)."""
    def kinds(on):
        return sorted({"elastic" if r.get("E") is not None else "rigid" for r in runs
                       if (r.get("engine") == "openmm") == on})
    on, off = kinds(True), kinds(False)
    if not on:
        return ""
    return (f"; the {' and '.join(on)} runs on the OpenMM engine (the compiled chain step)"
            + (f", the {' and '.join(off)} on NumPy" if off else ""))


def write(res, out, cmd, args):
    import matplotlib
    matplotlib.use("Agg")
    from matplotlib.figure import Figure

    save_json(res, out / "validation" / f"{args.name}.json", cmd)
    fig = Figure(figsize=(11, 4))
    ax1, ax2 = fig.subplots(1, 2)
    for r in res["rigid"] + res["stiffness"]:
        if "series" not in r:   # re-rendered from the JSON (--from-json): no time series
            continue
        ax1.plot(*r["series"], lw=0.8, label=f"{r['label']} NF {r['nf']} dt {r['dt']:g}")
    ax1.set_xlabel("strain")
    ax1.set_ylabel("eta_r (TIF-PTG)")
    if any("series" in r for r in res["rigid"] + res["stiffness"]):
        ax1.legend(fontsize=6)
    phis = np.linspace(0.001, 0.09, 50)
    ax2.plot(phis, thesis_fit_rigid(phis), "k-", label="thesis fit (4.13), rigid")
    ax2.plot(phis, 1 + 2 * tif_coefficient(phis, AR) * 0.015997, "k--", label="no interactions (isotropic)")
    rl = [r for r in res["rigid"] if not r["wake"]]
    ax2.errorbar([r["phi"] for r in rl], [r["eta_r"] for r in rl], [r["eta_se"] for r in rl], fmt="o",
                 label="lubrication")
    rw = [r for r in res["rigid"] if r["wake"]]
    ax2.errorbar([r["phi"] for r in rw], [r["eta_r"] for r in rw], [r["eta_se"] for r in rw], fmt="s",
                 label="lubrication + wake")
    ax2.set_xlabel("phi")
    ax2.set_ylabel("eta_r")
    ax2.legend(fontsize=7)
    fig.tight_layout()
    plotted = any("series" in r for r in res["rigid"] + res["stiffness"])
    if plotted:
        fig.savefig(out / "figures" / f"{args.name}.png", dpi=110)
    strains = sorted({r["strain"] for r in res["rigid"] + res["stiffness"]})
    runs = res["rigid"] + res["stiffness"]
    seeds = sorted({r.get("seed", 1) for r in runs})
    nfs = sorted({r["nf"] for r in runs})
    relaxed = sorted({r["nf"] for r in runs if r.get("placement") == "relaxation"})
    L = [f"## Chain-method suspensions with interactions (thesis 3.5.2-3.5.4), strain "
         f"{', '.join(f'{x:g}' for x in strains)}", "",
         f"Produced by `{cmd}`. Rigid straight fibres (16 touching beads, a_r 16.9) placed without overlap "
         f"(margin 0.1a; seed{'s' if len(seeds) > 1 else ''} {', '.join(map(str, seeds))}; sequential insertion"
         + (f", and at NF {', '.join(map(str, relaxed))} insertion in a dilute cell compressed by hard-particle "
            "Monte Carlo (placement relaxation)" if relaxed else "") + ")"
         + engines_used(runs)
         + ", simple shear in the Lees-Edwards cell of side 33.8, lubrication (3.10, 3 pi, cutoff 0.2a, eps_gap "
         "1e-3a) solved implicitly with the deviational motion, and the hard core (its moves counted; "
         + hard_core_text(runs) + ")"
         + ("; the wake (single reflection from the drag of the undisturbed motion, physical sign, window l) only "
            "at NF 16, for cost" if any(r["wake"] for r in runs) else "; no wake")
         + ". Means over the second half of each run with 5 block errors. Cut from the "
         "thesis: " + ", ".join(c for c in (
             "strain (1000 there)" if max(strains) < 1000 else "",
             "one seed (3 asked by A33)" if len(seeds) < 3 else "",
             "NF 90" if 90 not in nfs else "",
             "the wake at NF > 16") if c) + ".", "",
         "| run | NF | phi | strain | eta_r (TIF) | +- | thesis fit (4.13) | Psi_1 | Psi_2 | eta_r (particle stress) | "
         "C_i (isotropic LS) | C_i thesis-style (gauge-dependent) | contact events | hard-core moves | deepest overlap (a) | "
         "wall s |",
         "|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|"]
    for r in res["rigid"]:
        L.append(f"| {r['label']} | {r['nf']} | {r['phi']:.4f} | {r['strain']:g} | {r['eta_r']:.4f} | {r['eta_se']:.4f} | "
                 f"{r['thesis_fit']:.4f} | {r['psi1']:.4f} | {r['psi2']:.4f} | {r['eta_particle']:.4f} | "
                 f"{r['ci']:.2e} | {r['ci_thesis_style']:.2e} | {r['contact_events']} | {r['hard_core_moves']} | "
                 f"{overlap(r)} | {r['wall_s']:.0f} |")
    for nf in nfs:
        rows = [r for r in res["rigid"] if r["nf"] == nf and not r["wake"]]
        if len(rows) > 1:
            eta = np.array([r["eta_r"] for r in rows])
            L += ["", f"NF {nf} over {len(rows)} seeds: eta_r (TIF) {eta.mean():.4f} +- "
                  f"{eta.std(ddof=1) / np.sqrt(len(eta)):.4f} (standard error across seeds); the thesis fit "
                  f"(4.13) {rows[0]['thesis_fit']:.4f}."]
    if res["stiffness"]:
        stiff_nf = res["stiffness"][0]["nf"]
        L += ["", f"### Stiffness (Figs. 3.18-3.22): NF {stiff_nf}, lubrication, E = 1e8 against rigid, both modes, "
              "dt halved", "",
              "The thesis reports +41 % for soft fibres at NF 46 and +65 % at NF 90 (eq. 3.37's sigmoid: +39 % for "
              "E = 1e8 at NF 46).", "",
              "| run | dt | strain | eta_r (TIF) | +- | ratio to rigid (same dt and seed) | C_i | hard-core moves | "
              "deepest overlap (a) |",
              "|---|---:|---:|---:|---:|---:|---:|---:|---:|"]

        def base_of(r):
            return next(b for b in res["stiffness"] if b["dt"] == r["dt"] and b.get("seed", 1) == r.get("seed", 1)
                        and b["E"] is None)

        for dt in sorted({r["dt"] for r in res["stiffness"]}, reverse=True):
            for r in (r for r in res["stiffness"] if r["dt"] == dt):
                L.append(f"| {r['label']} | {dt:g} | {r['strain']:g} | {r['eta_r']:.4f} | {r['eta_se']:.4f} | "
                         f"{r['eta_r'] / base_of(r)['eta_r']:.3f} | {r['ci']:.2e} | {r.get('hard_core_moves', '')} | {overlap(r)} |")
        L.append("")
        for mode in sorted({r["mode"] for r in res["stiffness"] if r["E"] is not None}):
            parts = []
            for dt in sorted({r["dt"] for r in res["stiffness"]}, reverse=True):
                soft = [r for r in res["stiffness"] if r["dt"] == dt and r["E"] is not None and r["mode"] == mode]
                if not soft:
                    continue
                pct = np.array([100 * (r["eta_r"] / base_of(r)["eta_r"] - 1) for r in soft])
                z = [(r["eta_r"] - base_of(r)["eta_r"]) / np.hypot(r["eta_se"], base_of(r)["eta_se"]) for r in soft]
                if len(soft) == 1:
                    parts.append(f"{pct[0]:+.1f} % ({z[0]:+.1f} combined standard errors) at dt {dt:g}")
                else:
                    parts.append(f"{pct.mean():+.1f} % +- {pct.std(ddof=1) / np.sqrt(len(pct)):.1f} over {len(pct)} "
                                 f"seeds ({', '.join(f'{p:+.1f}' for p in pct)}) at dt {dt:g}")
            L.append(f"- E 1e8 {mode} against rigid: " + "; ".join(parts) + ".")
        base_rows = [r for r in res["stiffness"] if r["E"] is None and r.get("seed", 1) == seeds[0]]
        if len(base_rows) > 1:
            L.append(f"- rigid itself: {base_rows[0]['eta_r']:.4f} at dt {base_rows[0]['dt']:g}, "
                     f"{base_rows[-1]['eta_r']:.4f} at dt {base_rows[-1]['dt']:g} "
                     f"({100 * (base_rows[-1]['eta_r'] / base_rows[0]['eta_r'] - 1):+.1f} %): the runs are not "
                     "converged in the step.")
    figure = out / "figures" / f"{args.name}.png"
    L += ["", f"![suspensions](../figures/{args.name}.png)" if plotted else
          (f"![suspensions](../figures/{args.name}.png) (the figure of the run that wrote the JSON; re-rendered "
           "from the JSON)" if figure.exists() else "(Re-rendered from the JSON: no figure.)"), "",
          "Reading. (1) A window shorter than the Jeffery half-period (53 strain) is not steady: fibres started "
          "at random turn into the flow direction within a few strain and stay near it for most of an orbit, "
          "so eta_r falls from its isotropic start towards 1 before the first flips; only windows of several "
          "periods (the thesis's 1000 strain) compare with Figs. 3.13 and 3.18-3.23, and C_i from a transient "
          "window is not the steady coefficient. (2) At d_gamma = 0.01 bead ends move up to ~0.3 a per step "
          "relative to a neighbour, more than the lubrication range 0.2 a, so pairs step from outside the "
          "range into overlap; the hard core separates them (moves counted) and its displacements enter the "
          "finite-difference velocities (3.32), so the particle-stress viscosity is polluted wherever moves "
          "are many (it is a diagnostic, A34)." + (
              " (3) The wake's sources are the drag of the undisturbed motion (chain_wake_sources.md): with "
              "lubrication among them, as the wake row was first run, the wake fed back through touching pairs and "
              "the run blew up (12419 contact events and 46911 hard-core moves in strain 10)."
              if any(r["wake"] for r in res["rigid"]) else ""), ""]
    (out / "validation" / f"{args.name}.md").write_text("\n".join(L) + "\n")
    print("\n".join(L))


if __name__ == "__main__":
    main()
