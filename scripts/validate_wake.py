"""The Oseen wake and the Jeffery periods of the Table 5.2 rods (thesis section 5.3.1, Fig. 5.9).

The thesis reports that its rods' orbit periods with the long-range hydrodynamic interaction
(eqs. 5.6-5.8, the wake of a rod's own subunits, from the previous step's forces) are on average
15.1 % longer than without. Each rod here (square section, corners (+-3, +-3), level height 6,
E = G = 8000, eta = 5, started in the xz plane 60 degrees from z) runs alone in simple shear three
times: free-draining, with the wake in the physical sign convention (Stokeslet strength = the
force a subunit exerts on the fluid) and in the thesis's literal sign (eqs. 3.8, 5.8: the drag
force on the subunit). The wake runs need the overdamped scheme (with inertia its lagged
iteration diverges), so all three runs here are overdamped Euler (the thesis's m = 0.1 gives
Re_max < 0.01, the creeping limit), at dt = 0.9 of the stability limit (free-draining, times
stability.wake_factor with the wake).

A second series puts one rod (8 levels) in a periodic cubic cell of side 48 (Lees-Edwards shear)
with 0, 1, 2 and 3 layers of image cells in the wake sum (the thesis uses one: a 3 x 3 x 3
lattice), to show how the period moves with the images.

Only rods up to MAX_LEVELS levels run by default: the cost of a period grows as levels^3 (an
O(N^2) wake sum over a period that grows with the aspect ratio), and rods of 18 levels and more
already bend at E = 8000 free-draining (docs/VALIDATION.md, rods; marked in the table).

Writes docs/validation/wake.md, wake.json and docs/figures/wake_periods.png.

Usage::

    python3 scripts/validate_wake.py                   # rods of 2..40 levels and the image series, ~10 min on 2 cores
    python3 scripts/validate_wake.py --max-levels 180  # all 22 rods (the long ones until they fold), ~50 min on 2 cores
    python3 scripts/validate_wake.py --levels 140 180  # only these rods, replaced in wake.json (~15 min)
    python3 scripts/validate_wake.py --max-levels 8    # a quick look
    python3 scripts/validate_wake.py --merge --layers 3    # add a cell run with 3 image layers (~15 min)
"""

from __future__ import annotations

import argparse
import json
import math
import multiprocessing as mp
import sys
import time
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

ROOT = Path(__file__).resolve().parent.parent
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

from openmm_fibre.analysis.orientation import orbit_period, orientation_vector  # noqa: E402
from openmm_fibre.particles.builders import square_rod  # noqa: E402
from openmm_fibre.flows.cell import PeriodicCell  # noqa: E402
from openmm_fibre.flows.linear import SimpleShear  # noqa: E402
from openmm_fibre.interactions.pairs import Interactions  # noqa: E402
from openmm_fibre.engines.simulation import FibreSimulation  # noqa: E402
from openmm_fibre.engines.stability import oseen_coupling_range, stable_time_step, wake_factor  # noqa: E402
from openmm_fibre.analysis.theory import jeffery_period, oseen_rigid_aspect_ratio  # noqa: E402

LEVELS = (2, 3, 4, 5, 6, 7, 8, 9, 10, 12, 14, 16, 18, 20, 25, 30, 35, 40, 70, 100, 140, 180)
MAX_LEVELS = 40
VISCOSITY, E_SIM = 5.0, 8000.0
START = np.array([math.sin(math.pi / 3), 0.0, math.cos(math.pi / 3)])
THESIS_WAKE_FACTOR = 1.151
CELL_SIDE, CELL_LEVELS, CELL_LAYERS = 48.0, 8, (0, 1, 2, 3)
VARIANTS = ("free", "physical", "thesis")
# A rod with a bond stretched or compressed by this fraction has run away (not a period; the run
# stops there): an unstable mode grows without bound (to 1e13 within a few strain if let run). Long rods at E = 8000 bend
# elastically as they tumble (end-to-end length down to 0.70 at 40 levels free-draining, bonds
# strained by about 20 %), and from 70 levels they fold (end-to-end 0.2-0.5, bonds compressed by
# up to 56 %); both are reported ("bent", "folds"), not counted as running away.
UNSTABLE_STRETCH = 1.0
BENT = 0.95  # end-to-end length below this fraction of its rest value: the period is a bent rod's
FOLDED = 0.75  # below this the rod has folded: no Jeffery period is taken from it


def free_draining_aspect(levels):
    return 6.0 * math.sqrt((levels * levels - 1.0) / 12.0) / 3.0


def rod(levels):
    return square_rod(levels=levels, E=E_SIM, G=E_SIM, mass=0.1).oriented(START)


def run(levels, variant, layers=None):
    """One rod; returns its measured period. ``layers``: in the periodic cell with that many image
    layers (physical sign), else in free space."""
    r = rod(levels)
    cell = None
    if layers is not None:
        cell = PeriodicCell((CELL_SIDE,) * 3)
        r = r.centred_at([CELL_SIDE / 2] * 3)
    inter = None
    if variant != "free":
        inter = Interactions(wake=True, wake_sign=variant, wake_layers=layers or 0)
    dt = 0.9 * stable_time_step([r], VISCOSITY, "overdamped", 1.0)[0]
    if variant != "free":
        dt *= wake_factor(r, variant)
    ae = free_draining_aspect(levels) if levels > 2 else 1.0
    strain = 1.6 * jeffery_period(max(ae, 1.05), 1.0) * (1.3 if variant != "free" else 1.0)
    sim = FibreSimulation([r], SimpleShear(), VISCOSITY, dt, "overdamped", interactions=inter, cell=cell,
                          platform="Reference")
    kind = "end_to_end" if levels == 2 else r.orientation_kind
    S, P = [], []
    t0 = time.time()
    interval = strain / 400
    length0 = np.linalg.norm(r.positions[-1] - r.positions[0])
    b = r.bonds
    rest = np.linalg.norm(r.positions[b[:, 0]] - r.positions[b[:, 1]], axis=1)
    stretch, shortest, folded_at = 0.0, 1.0, None
    while sim.strain < strain:
        x = sim.state()[0]
        S.append(sim.strain)
        P.append(orientation_vector(x, kind, r.orientation_ref))
        with np.errstate(all="ignore"):
            bond = np.abs(np.linalg.norm(x[b[:, 0]] - x[b[:, 1]], axis=1) / rest - 1).max()
            stretch = max(stretch, bond if np.isfinite(bond) else np.inf)
            shortest = min(shortest, np.linalg.norm(x[-1] - x[0]) / length0)
        if not np.all(np.isfinite(x)) or stretch > UNSTABLE_STRETCH:
            break
        if shortest < FOLDED:
            # Folded: no Jeffery period can come from this run any more, so it stops here.
            folded_at = float(sim.strain)
            break
        sim.run_to(sim.strain + interval)
    try:
        period = orbit_period(np.array(S), np.array(P)).period
    except ValueError:
        period = float("nan")
    unstable = stretch >= UNSTABLE_STRETCH
    if shortest < FOLDED:
        period = float("nan")
    g_min, g_max = oseen_coupling_range(r)
    return {"levels": levels, "variant": variant, "layers": layers, "dt": dt, "strain": float(S[-1]),
            "period": float("nan") if unstable else float(period), "max_stretch": float(stretch),
            "end_to_end_min": float(shortest), "folded_at": folded_at,
            "unstable": bool(unstable), "g_min": g_min, "g_max": g_max, "seconds": time.time() - t0}


def _run(args):
    return run(*args)


def report(rows, out_md, out_json, out_png):
    out_json.write_text(json.dumps(rows, indent=1))
    table, coupling, unstable, bent, folded = {}, {}, {}, {}, {}
    for r in rows:
        if r["layers"] is None:
            ran_away = r["max_stretch"] >= UNSTABLE_STRETCH or not np.isfinite(r["max_stretch"])
            e2e = r.get("end_to_end_min", 1.0)
            table.setdefault(r["levels"], {})[r["variant"]] = float("nan") if ran_away or e2e < FOLDED else r["period"]
            if not ran_away and e2e < FOLDED:
                folded.setdefault(r["levels"], {})[r["variant"]] = (e2e, r.get("folded_at"))
            elif not ran_away and e2e < BENT:
                bent.setdefault(r["levels"], {})[r["variant"]] = e2e
            coupling[r["levels"]] = (r["g_min"], r["g_max"])
            if ran_away:
                unstable.setdefault(r["variant"], []).append(r["levels"])
    lines = ["## The Oseen wake and the Table 5.2 rod periods (scripts/validate_wake.py)", "",
             "Each rod alone in simple shear (eta = 5, E = G = 8000, overdamped Euler at 0.9 of the stability "
             "limit, times stability.wake_factor with the wake), period T from the zero crossings of P_y. Wake: the rod's own subunits, from the previous "
             "step's point forces. Physical sign: Stokeslet strength = force on the fluid, zeta (v - v_inf); thesis "
             "sign: the drag force on the subunit (eqs. 3.8, 5.8).", "",
             "| levels | zeta Omega eigenvalues | free-draining T | T, wake (physical) | ratio | T, wake (thesis sign) | ratio |",
             "|---|---|---|---|---|---|---|"]
    ratios = {"physical": [], "thesis": []}
    for lv in sorted(table):
        t = table[lv]
        def mark(v):
            e = bent.get(lv, {}).get(v)
            return "" if e is None else f" (bent, {e:.2f})"

        def value(v):
            if v in folded.get(lv, {}):
                e, at = folded[lv][v]
                return f"folds ({e:.3f})" if at is None else f"folds (strain {at:.0f})"
            if lv in unstable.get(v, []):
                return "ran away"
            T = t.get(v, float("nan"))
            return f"{T:.3f}{mark(v)}" if np.isfinite(T) else "-"

        cells = [f"{lv}", f"{coupling[lv][0]:.2f} ... {coupling[lv][1]:.2f}", value("free")]
        for v in ("physical", "thesis"):
            ratio = t.get(v, float("nan")) / t.get("free", float("nan"))
            if np.isfinite(ratio):
                ratios[v].append(ratio)
                cells += [value(v), f"{ratio:.4f}"]
            else:
                cells += [value(v), "-"]
        lines.append("| " + " | ".join(cells) + " |")
    missing = [lv for lv in LEVELS if lv not in table]
    if unstable.get("thesis"):
        lines += ["", f"- The thesis's literal sign gives the mode of zeta Omega eigenvalue g the mobility (1 - g) / zeta: "
                  f"negative where g > 1, which every rod of 3 or more levels has (table). Such a mode grows at any "
                  f"time step; the rods of {', '.join(map(str, sorted(unstable['thesis'])))} levels ran away (a bond "
                  f"length off by {100 * UNSTABLE_STRETCH:.0f} % or more) within the run, the shorter ones did not yet. "
                  "With the physical sign every mobility (1 + g) / zeta is positive here (g > -1)."]
    lines.append("")
    for v in ("physical", "thesis"):
        if ratios[v]:
            lines.append(f"- {v} sign: the wake changes the period by {100 * (np.mean(ratios[v]) - 1):+.1f} % on average "
                         f"(range {100 * (min(ratios[v]) - 1):+.1f} ... {100 * (max(ratios[v]) - 1):+.1f} %); the thesis: "
                         f"+{100 * (THESIS_WAKE_FACTOR - 1):.1f} % on average.")
    if bent:
        lines.append(f"- (bent, e): the rod bends as it tumbles (E = {E_SIM:g} is not rigid for long rods), its end-to-end "
                     "length falling to e of its rest value at the least; its period is that elastic rod's, and the "
                     "ratio compares two bent rods, not Jeffery's rigid ones.")
    if folded:
        old = any(at is None for f in folded.values() for _, at in f.values())
        lines.append(f"- folds (strain s): the rod folds up as it tumbles, its end-to-end length falling below {FOLDED:g} "
                     f"of its rest value at strain s, where the run stops"
                     + (" (folds (e): a run that went on, e its least end-to-end length)" if old else "")
                     + f": at E = {E_SIM:g} " + "; ".join(
                         f"{name} the rods of {', '.join(str(lv) for lv in sorted(folded) if v in folded[lv])} levels"
                         for v, name in (("free", "free-draining"), ("physical", "with the physical wake"))
                         if any(v in folded[lv] for lv in folded))
                     + " fold during their first tumble and are no longer rods; no Jeffery period is taken from them. "
                     "The rigid model below gives those rods' periods.")
    if missing:
        lines.append(f"- Not run (cost): the rods of {', '.join(map(str, missing))} levels.")
    # The exact rigid-body bead model (Kirkwood-Riseman, the wake solved, not lagged) for all 22 rods.
    lines += ["", "The same rods held rigid, with the wake solved exactly instead of lagged a step "
              "(theory.oseen_rigid_aspect_ratio: force- and torque-free beads with the Oseen mobility; an "
              "independent calculation), for all 22 rods of Table 5.2:", "",
              "| levels | T free-draining | T physical wake | ratio | T thesis-sign wake | ratio |", "|---|---|---|---|---|---|"]
    kr = {"physical": [], "thesis": []}
    agree = {"straight": [], "bent": []}     # |T simulated / T rigid - 1|, free and physical
    for lv in LEVELS:
        p = square_rod(levels=lv).positions
        t0 = jeffery_period(oseen_rigid_aspect_ratio(p, wake_sign=None))
        tp = jeffery_period(oseen_rigid_aspect_ratio(p, wake_sign="physical"))
        ae_thesis = oseen_rigid_aspect_ratio(p, wake_sign="thesis")
        tt = jeffery_period(ae_thesis) if np.isfinite(ae_thesis) else float("nan")
        kr["physical"].append(tp / t0)
        kr["thesis"].append(tt / t0)
        for v, rigid in (("free", t0), ("physical", tp)):
            sim_t = table.get(lv, {}).get(v, float("nan"))
            if np.isfinite(sim_t):
                agree["bent" if v in bent.get(lv, {}) else "straight"].append(abs(sim_t / rigid - 1))
        thesis_cells = f"{tt:.3f} | {tt / t0:.4f}" if np.isfinite(tt) else "no orbit | -"
        lines.append(f"| {lv} | {t0:.3f} | {tp:.3f} | {tp / t0:.4f} | {thesis_cells} |")
    no_orbit = [lv for lv, r in zip(LEVELS, kr["thesis"]) if not np.isfinite(r)]
    # The thesis-sign ratios grow smoothly with the rod's length up to some rod, then jump about
    # (the indefinite mobility makes the rigid-body system nearly singular): the smooth part.
    smooth = 1
    while smooth < len(LEVELS) and np.isfinite(kr["thesis"][smooth]) and kr["thesis"][smooth] >= kr["thesis"][smooth - 1]:
        smooth += 1
    lines += ["", f"- Rigid, all 22 rods: the physical wake changes the period by {100 * (np.mean(kr['physical']) - 1):+.1f} % "
              f"on average (range {100 * (min(kr['physical']) - 1):+.1f} ... {100 * (max(kr['physical']) - 1):+.1f} %); the "
              f"thesis: +15.1 % on average. The thesis's sign lengthens the period smoothly for the rods of 2 to "
              f"{LEVELS[smooth - 1]} levels ({100 * (np.mean(kr['thesis'][:smooth]) - 1):+.1f} % on average, up to "
              f"{100 * (kr['thesis'][smooth - 1] - 1):+.0f} %); for longer rods its rigid-body system is nearly singular and "
              "the periods jump about."
              + (f" Where both exist, the simulated elastic rods above (free-draining and physical wake) differ from "
                 f"these rigid values by {100 * max(agree['straight']):.2f} % at most" if agree["straight"] else "")
              + (f", the bent ones by up to {100 * max(agree['bent']):.1f} %." if agree["bent"] else ".")]
    if no_orbit:
        lines.append(f"- With the thesis's sign the rigid rods of {', '.join(map(str, no_orbit))} levels have no Jeffery "
                     "orbit at all: the spins with the axis along x and along y have opposite signs (a_e^2 < 0), another "
                     "face of the indefinite mobility.")
    cell_rows = sorted([r for r in rows if r["layers"] is not None], key=lambda r: (r["variant"] != "free", r["layers"]))
    if cell_rows:
        lines += ["", f"One rod of {CELL_LEVELS} levels in a periodic cubic cell of side {CELL_SIDE:g} (Lees-Edwards), "
                  "wake with the physical sign summed over (2L + 1)^3 image cells around each subunit's nearest copy:", "",
                  "| image layers L | period T |", "|---|---|"]
        free = table.get(CELL_LEVELS, {}).get("free", float("nan"))
        lines.append(f"| no wake (free space) | {free:.3f} |")
        for r in cell_rows:
            if r["variant"] != "free":
                lines.append(f"| {r['layers']} | {r['period']:.3f} |")
    lines += ["", "Reproduce: `python3 scripts/validate_wake.py`", ""]
    out_md.write_text("\n".join(lines))
    fig, ax = plt.subplots(figsize=(6, 4))
    lv = sorted(table)
    for v, mark in (("free", "o"), ("physical", "s"), ("thesis", "^")):
        ax.plot([free_draining_aspect(x) for x in lv], [table[x].get(v, np.nan) for x in lv], mark + "-",
                label={"free": "free-draining", "physical": "wake, physical sign", "thesis": "wake, thesis sign"}[v])
    ax.set_xlabel("free-draining aspect ratio")
    ax.set_ylabel("Jeffery period (strain)")
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(out_png, dpi=120)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--max-levels", type=int, default=MAX_LEVELS)
    ap.add_argument("--jobs", type=int, default=2)
    ap.add_argument("--layers", type=int, nargs="+", default=list(CELL_LAYERS), help="image layers of the cell series")
    ap.add_argument("--report-only", action="store_true", help="rewrite the report from docs/validation/wake.json")
    ap.add_argument("--merge", action="store_true",
                    help="run only the cell series and add it to the existing docs/validation/wake.json")
    ap.add_argument("--levels", type=int, nargs="+",
                    help="run only these rods (all three variants) and replace them in docs/validation/wake.json")
    args = ap.parse_args(argv)
    if args.levels:
        cases = [(lv, v) for lv in args.levels for v in VARIANTS]
    else:
        cases = [] if args.merge else [(lv, v) for lv in LEVELS if lv <= args.max_levels for v in VARIANTS]
        cases += [(CELL_LEVELS, "physical", L) for L in args.layers]
    cases.sort(key=lambda c: -(c[0] ** 3) * (1 if c[1] == "free" else 3) * (1 + (2 * (c[2] if len(c) > 2 else 0) + 1) ** 3 / 8))
    rows = []
    if args.merge or args.report_only or args.levels:
        old = json.loads((ROOT / "docs/validation/wake.json").read_text())
        rows = [r for r in old if not (r["layers"] is not None and r["layers"] in args.layers and args.merge)
                and not (args.levels and r["layers"] is None and r["levels"] in args.levels)]
    if args.report_only:
        cases = []
    with mp.Pool(max(1, args.jobs)) as pool:
        for r in pool.imap_unordered(_run, cases):
            print(f"levels {r['levels']:3d} {r['variant']:8s} layers {r['layers']}: T = {r['period']:.3f} "
                  f"({r['seconds']:.0f} s)", flush=True)
            rows.append(r)
    (ROOT / "docs" / "validation").mkdir(parents=True, exist_ok=True)
    (ROOT / "docs" / "figures").mkdir(parents=True, exist_ok=True)
    report(rows, ROOT / "docs/validation/wake.md", ROOT / "docs/validation/wake.json", ROOT / "docs/figures/wake_periods.png")
    print((ROOT / "docs/validation/wake.md").read_text())


if __name__ == "__main__":
    main()
