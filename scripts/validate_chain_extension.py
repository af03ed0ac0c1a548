"""Thesis Fig. 3.14 with the interactions on: rigid chain fibres in uniaxial extension in a periodic
cell that deforms with the flow (spec A21, AC4), against Batchelor (3.33) and the aligned limit
3 + 2 f.

Each run: NF rigid straight fibres of 16 touching beads (a_r 16.9) placed at random in the
thesis's cell (side 33.8), uniaxial extension K = diag(1, -1/2, -1/2) at d_gamma 0.01, the cell's
edges L exp(K_ii gamma), lubrication (eq. 3.10, cutoff 0.2 a) solved implicitly with the
deviational motion and the hard core; the wake only where asked (--wake-nf), since in a cell this
thin its window and image layers follow the cell's edges and the wake of an aligned suspension
would be the lattice's, not the fluid's. The cell is too thin for lubrication's reach beyond
strain 2 ln(0.4 L / 2.2 a) = 3.63; the runs stop at 3 and average over 2-3 (misalignment decays
as exp(-1.5 gamma): by strain 2 tan(theta) has fallen 20-fold; A21's reading asks for 4-6, which
this cell cannot reach), and the interacting ones go on to 3.5 only to measure the overlaps
there: a fibre still lying across the axis is pinched by the images of the aligned ones, which
the hard core cannot separate. eta_E / eta_s is TIF-PTG's (the thesis's
estimate): 3 + 2 f <(P.D.P)(P_x^2 - (P_y^2 + P_z^2)/2)>. The same seeds without interactions
(still in the deforming cell) give the reference each run is compared with.

    python3 scripts/validate_chain_extension.py                 # NF 5 16 46 90, seeds 1 2 3
    python3 scripts/validate_chain_extension.py --nf 16 --seeds 1 --strain 2.5 --window 1.5 2.5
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

from openmm_fibre.analysis.rheology import batchelor_extensional_viscosity, tif_coefficient, volume_fraction  # noqa: E402
from openmm_fibre.chain.compiled import CompiledChainEngine  # noqa: E402
from openmm_fibre.chain.engine import ChainEngine, ChainMethod  # noqa: E402
from openmm_fibre.chain.geometry import fibres_from_species  # noqa: E402
from openmm_fibre.chain.hydro import bead_pairs  # noqa: E402
from openmm_fibre.flows.cell import PeriodicCell  # noqa: E402
from openmm_fibre.flows.linear import UniaxialExtension  # noqa: E402
from openmm_fibre.interactions.pairs import Interactions  # noqa: E402
from openmm_fibre.particles.builders import BUILDERS  # noqa: E402
from openmm_fibre.particles.suspension import random_suspension  # noqa: E402

AR = 16.9
SIDE = 33.8
CELL = PeriodicCell((SIDE,) * 3)
DHAT = np.diag([1.0, -0.5, -0.5])
LOST = 0.1   # a run whose beads overlap deeper than this (in a) is not judged


def eta_extension(P, f):
    """TIF-PTG's uniaxial eta_E / eta_s for orientations P (NF, 3) (spec section 1.12)."""
    pdp = np.einsum("ni,ij,nj->n", P, DHAT, P)
    return 3 + 2 * f * np.mean(pdp * (P[:, 0] ** 2 - 0.5 * (P[:, 1] ** 2 + P[:, 2] ** 2)))


def run(nf, seed, strain, window, dt, interacting, wake=False, probe=0.0, scale=1, engine="numpy"):
    """One run to ``strain`` (its eta_E series and end state), continued to ``probe`` where that
    is larger only to measure the overlaps beyond it."""
    # the thesis's phi for NF fibres in its cell, in a cell ``scale`` times its side (scale^3 NF fibres)
    placement = "insertion" if nf <= 46 else "relaxation"
    cell = PeriodicCell((SIDE * scale,) * 3)
    ps = random_suspension(BUILDERS["chain"](n=16), cell.size, count=nf * scale ** 3, seed=seed, margin=0.1,
                           placement=placement)
    fibres, com, frames = fibres_from_species(ps, AR, None, None)
    inter = Interactions(lubrication=True, wake=wake, wake_window=SIDE) if interacting else None
    make = CompiledChainEngine if engine == "openmm" else ChainEngine
    e = make(fibres, com, frames, UniaxialExtension(1.0), 1.0, dt, ChainMethod(), inter, cell)
    phi = volume_fraction(nf, 16, 1.0, SIDE)
    f = tif_coefficient(phi, AR)
    every = max(1, int(round(0.1 / dt)))
    t0 = time.perf_counter()

    def deepest_overlap():
        cell, shear = e.lattice()
        gap = bead_pairs(e.state()[0], 16, 1.0, 0.0, cell, shear)[3]
        return float(-gap.min()) if len(gap) and gap.min() < 0 else 0.0

    gam, eta, worst, beyond = [0.0], [eta_extension(e.orientations, f)], 0.0, 0.0
    while e.strain < strain - 1e-9:
        e.step(every)
        gam.append(e.strain)
        eta.append(eta_extension(e.orientations, f))
        worst = max(worst, deepest_overlap()) if interacting else 0.0
    P, cell_end = e.orientations, list(e.lattice()[0].size)
    stats = e.lubrication_statistics() or {"contact_events": 0, "hard_core_moves": 0}
    counts = (stats["contact_events"], stats["hard_core_moves"])
    wall = time.perf_counter() - t0
    while interacting and e.strain < probe - 1e-9:
        e.step(every)
        beyond = max(beyond, deepest_overlap())
    gam, eta = np.array(gam), np.array(eta)
    sel = (gam >= window[0] - 1e-9) & (gam <= window[1] + 1e-9)
    return {"nf": nf, "seed": seed, "phi": phi, "strain": strain, "dt": dt, "placement": placement,
            "scale": scale, "fibres": nf * scale ** 3, "engine": engine,
            "interactions": ("lubrication + wake" if wake else "lubrication") if interacting else "none",
            "window": list(window), "eta_E": float(eta[sel].mean()), "eta_E_end": float(eta[-1]),
            "aligned": float(3 + 2 * f), "batchelor": float(batchelor_extensional_viscosity(phi, AR)),
            "min_abs_px": float(np.abs(P[:, 0]).min()), "cell_end": cell_end,
            "strain_limit": float(e.strain_limit) if interacting else None,
            "contact_events": counts[0], "hard_core_moves": counts[1], "worst_overlap": worst,
            "probe": probe if interacting else None, "overlap_beyond": beyond,
            "wall_s": wall, "series": [gam.tolist(), eta.tolist()]}


def summarise(runs):
    """Per (NF, interactions): mean and standard error over seeds of eta_E and its ratios."""
    out = {}
    for r in runs:
        out.setdefault((r["nf"], r["interactions"]), []).append(r)
    rows = []
    for (nf, kind), rs in sorted(out.items(), key=lambda kv: (kv[0][0], kv[0][1] != "none", kv[0][1])):
        v = np.array([r["eta_E"] for r in rs])
        se = float(v.std(ddof=1) / np.sqrt(len(v))) if len(v) > 1 else float("nan")
        rows.append({"nf": nf, "interactions": kind, "seeds": len(rs), "phi": rs[0]["phi"], "eta_E": float(v.mean()),
                     "se": se, "aligned": rs[0]["aligned"], "batchelor": rs[0]["batchelor"],
                     "min_abs_px": min(r["min_abs_px"] for r in rs),
                     "hard_core_moves": int(sum(r["hard_core_moves"] for r in rs)),
                     "worst_overlap": max(r["worst_overlap"] for r in rs),
                     "overlap_beyond": max(r.get("overlap_beyond", 0.0) for r in rs),
                     "contact_events": int(sum(r["contact_events"] for r in rs)),
                     "wall_s": float(sum(r["wall_s"] for r in rs))})
    return rows


def write(runs, out, cmd, args):
    rows = summarise(runs)
    scale, engine = runs[0].get("scale", 1), runs[0].get("engine", "numpy")
    side = SIDE * scale
    where = ("the thesis's cell (side 33.8" if scale == 1 else
             f"a cell {scale} times the thesis's side ({side:.1f}), with {scale ** 3} times NF fibres for the thesis's "
             f"phi (NF {', '.join(str(r['nf'] * scale ** 3) for r in rows if r['interactions'] == 'none')} here")
    L = ["## Fig. 3.14 with interactions: uniaxial extension in a deforming cell (A21, AC4)"
         + ("" if scale == 1 else f", {scale} times the thesis's cell"), "",
         f"Produced by `{cmd}`. Rigid straight fibres of 16 touching beads (a_r 16.9) at random in {where}; "
         "insertion up to the thesis's NF 46, relaxation beyond), uniaxial extension K = diag(1, -1/2, -1/2) at "
         f"d_gamma {args.dt}, the cell deforming with the flow (edges L exp(K_ii gamma): "
         f"{runs[-1]['cell_end'][0]:.0f} x {runs[-1]['cell_end'][1]:.2f} x {runs[-1]['cell_end'][2]:.2f} at strain "
         f"{args.strain}), lubrication (3.10, cutoff 0.2 a) solved implicitly with the hard core, "
         f"{'the NumPy engine' if engine == 'numpy' else 'the OpenMM engine (the compiled chain step)'}; the cell is "
         f"too thin for lubrication's reach beyond strain {2 * np.log(0.4 * side / 2.2):.2f}. NF is the thesis's (its phi). eta_E / eta_s "
         f"is TIF-PTG's, averaged over strain {args.window[0]}-{args.window[1]} and then over seeds "
         f"({', '.join(map(str, args.seeds))}; +- the standard error over seeds). Rows without interactions are the "
         "same seeds in the same cell.", "",
         "| NF | phi | interactions | seeds | eta_E / eta_s | +- | 3 + 2 f | ratio to 3 + 2 f | Batchelor (3.33) | "
         "ratio to Batchelor | min abs P_x at the end | contact events | hard-core moves | deepest overlap (a) | "
         f"deepest overlap, strain {args.strain}-{args.probe} (a) | wall s |",
         "|---:|---:|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|"]
    for r in rows:
        L.append(f"| {r['nf']} | {r['phi']:.4f} | {r['interactions']} | {r['seeds']} | {r['eta_E']:.4f} | {r['se']:.4f} | "
                 f"{r['aligned']:.4f} | {r['eta_E'] / r['aligned']:.4f} | {r['batchelor']:.4f} | "
                 f"{r['eta_E'] / r['batchelor']:.3f} | {r['min_abs_px']:.6f} | {r['contact_events']} | "
                 f"{r['hard_core_moves']} | {r['worst_overlap']:.3f} | {r['overlap_beyond']:.3f} | {r['wall_s']:.0f} |")
    base = {r["nf"]: r for r in rows if r["interactions"] == "none"}
    notes = []
    for r in rows:
        b = base.get(r["nf"])
        if r["interactions"] != "none" and b is not None:
            se = np.hypot(r["se"], b["se"])
            notes.append(f"NF {r['nf']} ({r['interactions']}): {100 * (r['eta_E'] / b['eta_E'] - 1):+.2f} % against "
                         f"no interactions ({(r['eta_E'] - b['eta_E']) / se:+.1f} combined standard errors)" if se > 0
                         else f"NF {r['nf']}: {100 * (r['eta_E'] / b['eta_E'] - 1):+.2f} % against no interactions")
    inter = [r for r in rows if r["interactions"] != "none"]
    lost = [r for r in inter if r["worst_overlap"] > LOST]
    kept = [r for r in inter if r not in lost]
    held = [r for r in kept if 1.0 <= r["eta_E"] / r["batchelor"] <= r["aligned"] / r["batchelor"]]
    missed = [r for r in kept if r not in held]
    def names(rs, ratio=False):
        return ", ".join(f"NF {r['nf']} ({r['interactions']}" + (f": {r['eta_E'] / r['batchelor']:.3f})" if ratio else ")")
                         for r in rs)

    verdict = f"it holds for {names(held) or 'no row'}" + (f" and fails for {names(missed, True)}" if missed else "")
    if lost:
        verdict += ("; not judged: " + ", ".join("NF {} ({}, overlaps to {:.2f} a)".format(r["nf"], r["interactions"],
                                                                                        r["worst_overlap"]) for r in lost)
                    + f", where the hard core lost the fibres (beads of different fibres overlapping by more than {LOST} a "
                    "within the run: chain_hard_core.md), so those runs are not a suspension's")
    free = [r["eta_E"] / r["aligned"] for r in rows if r["interactions"] == "none"]
    alignment = (f"Without interactions the window's eta_E is {min(free):.3f}-{max(free):.3f} of 3 + 2 f"
                 + (": the window is not yet aligned (the fibres that started nearly across the stretching axis)."
                    if min(free) < 0.99 else ", aligned to within 1 %.")) if free else ""
    probed_lost = any(r["overlap_beyond"] > LOST for r in rows if r["interactions"] == "lubrication")
    L += ["", "Measured: " + "; ".join(notes) + ".", "",
          "Reading. AC4 asks that with interactions eta_E / Batchelor lie between 1 and the aligned ratio "
          f"(3 + 2 f) / Batchelor: {verdict}. TIF-PTG's eta_E depends on the orientations alone, and extension aligns "
          "every fibre whatever lubrication does, so at this strain the interactions can only slow the alignment or "
          "speed it, and lubrication alone barely does either; the stress the lubrication forces themselves carry is "
          "not in TIF-PTG's estimate, which is the thesis's (its Fig. 3.14). " + alignment + " "
          + (f"Beyond strain {args.strain:g} the cell is under {min(runs[-1]['cell_end'][1:]):.1f} a across while a "
             "fibre that started nearly across the stretching axis can still span more than that: the images of the "
             "aligned fibres pinch it from every side, the hard core's pushes (each fibre moved by its deepest overlap, "
             "three sweeps) cannot separate them all, and the overlaps grow (the last column); these runs stop at "
             f"{args.strain:g} for that reason. " if probed_lost else "")
          + ("With the wake the run is no suspension's: as the cell thins the wake's window and its 3 x 3 x 3 image "
             "lattice follow the cell's edges, the wake of each fibre's close transverse images turns the fibres, the "
             "hard core's moves enter the next step's velocities and so the wake's sources, and the suspension jams "
             "(tens of thousands of hard-core moves, fibres held across the axis); a wake in a deforming cell needs a "
             "lattice sum that does not depend on the cell's shape (Ewald, A20's later option). "
             if any(r["interactions"] == "lubrication + wake" for r in rows) else "") +
          "The thesis ran to strain 100-200 in a cube with re-entry, which collapses the suspension onto the "
          "stretching axis (A21); a deforming cell of the thesis's size cannot reach that strain. The thesis's \"somewhat overestimated\" against Batchelor is the gap between 3 + 2 f and "
          "Batchelor, which lubrication leaves as it is.", "",
          f"![extension](../figures/{out.stem}.png)", ""]
    out.write_text("\n".join(L))


def plot(runs, path):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    rows = summarise(runs)
    fig, (ax, bx) = plt.subplots(1, 2, figsize=(11, 4.2))
    colours = {}
    for r in runs:
        c = colours.setdefault(r["nf"], f"C{len(colours)}")
        gam, eta = r["series"]
        ls = {"none": ":", "lubrication": "-"}.get(r["interactions"], "--")
        ax.plot(gam, np.array(eta) / r["aligned"], color=c, lw=0.8, ls=ls,
                label=f"NF {r['nf']}, {r['interactions']}" if r["seed"] == min(x["seed"] for x in runs) else None)
    ax.set_xlabel("strain")
    ax.set_ylabel("eta_E / (3 + 2 f)")
    ax.set_title("alignment in uniaxial extension (TIF-PTG)")
    ax.legend(fontsize=7)
    for kind, m in (("none", "o"), ("lubrication", "s"), ("lubrication + wake", "^")):
        sel = [r for r in rows if r["interactions"] == kind]
        if sel:
            bx.errorbar([r["phi"] for r in sel], [r["eta_E"] / r["batchelor"] for r in sel],
                        yerr=[r["se"] / r["batchelor"] for r in sel], fmt=m, label=f"run, {kind}", capsize=3)
    phi = np.linspace(0.005, 0.17, 100)
    bx.plot(phi, [(3 + 2 * tif_coefficient(p, AR)) / batchelor_extensional_viscosity(p, AR) for p in phi], "k-", lw=1,
            label="(3 + 2 f) / Batchelor: aligned TIF-PTG")
    bx.axhline(1.0, color="k", ls="--", lw=1, label="Batchelor (3.33)")
    bx.set_xlabel("phi")
    bx.set_ylabel("eta_E / Batchelor")
    bx.set_title("Fig. 3.14 with interactions (window mean)")
    bx.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--nf", type=int, nargs="+", default=[5, 16, 46, 90])
    ap.add_argument("--seeds", type=int, nargs="+", default=[1, 2, 3])
    ap.add_argument("--strain", type=float, default=3.0)
    ap.add_argument("--window", type=float, nargs=2, default=[2.0, 3.0])
    ap.add_argument("--probe", type=float, default=3.5,
                    help="continue the interacting runs to this strain to measure the overlaps beyond --strain")
    ap.add_argument("--dt", type=float, default=0.01)
    ap.add_argument("--wake-nf", type=int, nargs="*", default=[16], help="NF values also run with the wake")
    ap.add_argument("--name", default="chain_extension")
    ap.add_argument("--scale", type=int, default=1,
                    help="cell side in thesis cells (scale^3 times the fibres, the same phi): a larger cell runs further")
    ap.add_argument("--engine", choices=["numpy", "openmm"], default="numpy")
    ap.add_argument("--rewrite", action="store_true", help="write the section and plot again from the saved JSON")
    args = ap.parse_args(argv)
    docs = ROOT / "docs" / "validation"
    if args.rewrite:
        saved = json.loads((docs / f"{args.name}.json").read_text())
        plot(saved["runs"], ROOT / "docs" / "figures" / f"{args.name}.png")
        write(saved["runs"], docs / f"{args.name}.md", saved["command"], args)
        print((docs / f"{args.name}.md").read_text())
        return
    cmd = "python3 scripts/validate_chain_extension.py" + ("" if argv is None and len(sys.argv) == 1 else
                                                            " " + " ".join(sys.argv[1:] if argv is None else argv))
    runs = []
    for nf in args.nf:
        for seed in args.seeds:
            kinds = [(False, False), (True, False)] + ([(True, True)] if nf in args.wake_nf else [])
            for interacting, wake in kinds:
                r = run(nf, seed, args.strain, args.window, args.dt, interacting, wake, args.probe if interacting else 0.0,
                        args.scale, args.engine)
                runs.append(r)
                print(f"  NF {nf} seed {seed} {r['interactions']}: eta_E {r['eta_E']:.4f} (3 + 2 f {r['aligned']:.4f}), "
                      f"{r['hard_core_moves']} hard-core moves, {r['wall_s']:.0f} s", flush=True)
    (docs / f"{args.name}.json").write_text(json.dumps({"command": cmd, "runs": runs}, indent=1))
    plot(runs, ROOT / "docs" / "figures" / f"{args.name}.png")
    write(runs, docs / f"{args.name}.md", cmd, args)
    print((docs / f"{args.name}.md").read_text())


if __name__ == "__main__":
    main()
