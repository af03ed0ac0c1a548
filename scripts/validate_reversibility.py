"""Time reversal of a sheared suspension with lubrication (Stokes reversibility, thesis section 3.3.3).

Twenty particles are placed at random (seed 1) in a Lees-Edwards cell, sheared to strain 10 at
rate +1 and back to 0 at rate -1 (overdamped Heun, dt a stated fraction of the stability limit),
with lubrication (eps_gap = 1e-3). In Stokes flow, rigid particles that never touch return
exactly to their start; each case reports the largest subunit displacement between start and
return, the contact events (gaps below eps_gap summed over 20 frames per leg) and the closest gap.

Three things break reversibility in this model, and the cases separate them:

* elasticity: a flexible particle's shape lags its load by zeta / k (and by c / k once the
  lubrication resistance c dominates), which does not reverse with the flow: error ~ 1/E;
* the thesis's sharp cutoff: the resistance jumps from 0 to 3 pi eta a^2 / L_lub when a gap
  crosses L_lub, so every explicit step across it is first-order accurate: error ~ dt per
  crossing. The "shifted" form (zero at the cutoff) removes it, and so do steps split at the
  cutoff (``resolve_cutoff``), which keep the thesis's law;
* contacts (gaps below eps_gap), irreversible by construction, as in the thesis.

Writes docs/validation/reversibility.md, reversibility.json and docs/figures/reversibility.png.

Usage::

    python3 scripts/validate_reversibility.py     # 19 cases, about 25 min on 2 cores (one takes 22)
"""

from __future__ import annotations

import argparse
import json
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

from openmm_fibre.particles import builders  # noqa: E402
from openmm_fibre.flows.cell import PeriodicCell  # noqa: E402
from openmm_fibre.flows.linear import SimpleShear  # noqa: E402
from openmm_fibre.interactions.pairs import Interactions, contact_statistics  # noqa: E402
from openmm_fibre.engines.simulation import FibreSimulation  # noqa: E402
from openmm_fibre.engines.stability import stable_time_step  # noqa: E402
from openmm_fibre.particles.suspension import random_suspension, volume_fraction  # noqa: E402

STRAIN = 10.0
N_PARTICLES = 20

# (label, subunits per chain, cell side, L_lub, form, E, dt fraction of the stability limit,
#  lubrication, steps split at the cutoff)
CASES = [
    ("dumbbells", 2, 14.0, 0.5, "shifted", 5e3, 0.9, True, False),
    ("dumbbells", 2, 14.0, 0.5, "shifted", 5e4, 0.9, True, False),
    ("dumbbells", 2, 14.0, 0.5, "shifted", 5e3, 0.9, False, False),
    ("dumbbells", 2, 14.0, 0.5, "thesis", 5e3, 0.9, True, False),
    ("dumbbells", 2, 14.0, 0.5, "thesis", 5e3, 0.45, True, False),
    ("dumbbells", 2, 14.0, 0.5, "thesis", 5e3, 0.225, True, False),
    ("dumbbells", 2, 14.0, 0.5, "thesis", 5e3, 0.9, True, True),
    ("dumbbells", 2, 14.0, 0.5, "thesis", 5e4, 0.9, True, True),
    ("3-subunit rods", 3, 20.0, 0.5, "thesis", 5e3, 0.9, False, False),
    ("3-subunit rods", 3, 20.0, 0.5, "thesis", 5e3, 0.9, True, False),
    ("3-subunit rods", 3, 20.0, 0.5, "thesis", 5e3, 0.9, True, True),
    ("3-subunit rods", 3, 20.0, 0.5, "thesis", 5e4, 0.9, True, True),
    ("3-subunit rods", 3, 20.0, 0.5, "thesis", 1e5, 0.9, True, True),
    ("4-subunit rods", 4, 16.0, 2.0, "thesis", 5e3, 0.9, True, False),
    ("4-subunit rods", 4, 16.0, 2.0, "thesis", 5e3, 0.9, False, False),
    ("4-subunit rods", 4, 16.0, 2.0, "thesis", 2e4, 0.9, True, False),
    ("4-subunit rods", 4, 40.0, 0.5, "thesis", 5e3, 0.9, True, True),
    ("4-subunit rods", 4, 40.0, 0.5, "thesis", 2e4, 0.9, True, True),
    ("4-subunit rods", 4, 40.0, 0.5, "thesis", 1e6, 0.9, True, True),   # 3.2 million steps, ~22 min
]


def suspension(n, side, E):
    rod = builders.chain(n=n, E=E, bending_E=E)
    cell = PeriodicCell((side, side, side))
    return random_suspension(rod, cell.size, count=N_PARTICLES, seed=1, margin=0.2), cell


def reversal(label, n, side, cutoff, form, E, dt_fraction, lubrication, resolve=False, strain=STRAIN, frames=20,
             platform="Reference"):
    """Shear forward and back; returns a dict of the measurements."""
    rods, cell = suspension(n, side, E)
    inter = Interactions(lubrication=True, cutoff=cutoff, contact_gap=1e-3, form=form,
                         resolve_cutoff=resolve and lubrication)
    limit, _ = stable_time_step(rods, 1.0, "heun", 1.0)
    dt = dt_fraction * limit
    sim = FibreSimulation(rods, SimpleShear(), 1.0, dt, "heun", interactions=inter if lubrication else None,
                          cell=cell, platform=platform, rates=(-1.0,))
    x0 = sim.state()[0]
    contacts, min_gap = 0, np.inf
    t0 = time.time()
    for direction in (1.0, -1.0):
        sim.set_rate(direction)
        start = sim.strain
        for k in range(frames):
            sim.run_to(start + strain * (k + 1) / frames)
            if lubrication:
                n_c, g = contact_statistics(sim.state()[0], sim.layout.particle_of, sim.layout.radius, inter,
                                            cell, sim.engine.shear)
                contacts, min_gap = contacts + n_c, min(min_gap, g)
    x1 = sim.state()[0]
    error = np.abs(cell.minimum_image(x1 - x0, sim.engine.shear)).max()
    steps = int(round(2 * strain / dt))
    substeps = sim.engine.lubrication_statistics().get("substeps", steps) if lubrication else steps
    return {"label": label, "n": n, "side": side, "cutoff": cutoff, "form": form, "E": E, "dt_fraction": dt_fraction,
            "lubrication": lubrication, "resolve": resolve, "dt": dt, "steps": steps, "substeps": int(substeps),
            "return_error": float(error), "contact_events": int(contacts), "min_gap": float(min_gap),
            "phi": volume_fraction(rods, cell.size), "seconds": time.time() - t0}


def _run(args):
    return reversal(*args)


def report(results, out_md, out_json, out_png):
    out_json.write_text(json.dumps(results, indent=1))
    order = {c: k for k, c in enumerate(CASES)}
    results = sorted(results, key=lambda r: order[(r["label"], r["n"], r["side"], r["cutoff"], r["form"], r["E"],
                                                   r["dt_fraction"], r["lubrication"], r["resolve"])])
    lines = ["## Time reversal with lubrication (scripts/validate_reversibility.py)", "",
             f"{N_PARTICLES} chains (spacing 2, bending joints of the same modulus) at random (seed 1) in a "
             f"Lees-Edwards cell, eta = 1, eps_gap = 1e-3; sheared to strain {STRAIN:g} at rate +1 and back at "
             "rate -1 with overdamped Heun. Return error: the largest subunit displacement between start and "
             "return. Contact events: gaps below eps_gap, summed over 20 frames per leg. Steps: fixed, or split "
             "where a gap crosses L_lub (`resolve_cutoff`), with the sub-steps taken in all.", "",
             "| particles | cell side (phi) | L_lub | form | E = G | dt / limit | lubrication | steps | sub-steps | return error (a) | contact events | closest gap |",
             "|---|---|---|---|---|---|---|---|---|---|---|---|"]
    for r in results:
        gap = "-" if not r["lubrication"] else f"{r['min_gap']:.3g}"
        lub = "off" if not r["lubrication"] else "on, split steps" if r["resolve"] else "on"
        lines.append(f"| {r['label']} | {r['side']:g} ({r['phi']:.3f}) | {r['cutoff']:g} | {r['form']} | {r['E']:g} | "
                     f"{r['dt_fraction']:g} | {lub} | {r['steps']} | {r['substeps'] if r['resolve'] else '-'} | "
                     f"{r['return_error']:.3g} | {r['contact_events'] if r['lubrication'] else '-'} | {gap} |")
    pick = lambda **kw: [r for r in results if all(r[k] == v for k, v in kw.items())]  # noqa: E731
    shifted = sorted(pick(label="dumbbells", form="shifted", lubrication=True), key=lambda r: r["E"])
    thesis = sorted(pick(label="dumbbells", form="thesis", lubrication=True, resolve=False),
                    key=lambda r: r["dt_fraction"])
    split = sorted(pick(label="dumbbells", form="thesis", lubrication=True, resolve=True), key=lambda r: r["E"])
    rods3 = sorted(pick(label="3-subunit rods", lubrication=True, resolve=True), key=lambda r: r["E"])
    rods3_fixed = pick(label="3-subunit rods", lubrication=True, resolve=False)
    rods3_free = pick(label="3-subunit rods", lubrication=False)
    lines.append("")
    if len(shifted) == 2:
        ratio = shifted[0]["return_error"] / shifted[1]["return_error"]
        lines.append(f"- Shifted form, no contacts: ten times stiffer dumbbells return {ratio:.2f} times closer "
                     f"({shifted[0]['return_error']:.2g} -> {shifted[1]['return_error']:.2g} a): the remaining error "
                     "is the particles' elasticity (1/E).")
    if len(thesis) >= 2:
        errs = ", ".join(f"{r['return_error']:.3g}" for r in thesis)
        fractions = ", ".join(f"{r['dt_fraction']:g}" for r in thesis)
        slope = np.polyfit(np.log([r["dt"] for r in thesis]), np.log([r["return_error"] for r in thesis]), 1)[0]
        lines.append(f"- Thesis form (resistance jumping at the cutoff), fixed steps: {errs} a at dt / limit = "
                     f"{fractions}: the error falls only slowly with dt (as dt^{slope:.2f} here), because a fixed step "
                     "across the jump is first-order accurate at best.")
    if split and thesis:
        fixed = next(r for r in thesis if r["dt_fraction"] == split[0]["dt_fraction"])
        extra = split[0]["substeps"] - split[0]["steps"]
        lines.append(f"- Thesis form with steps split at the cutoff (`resolve_cutoff`): the dumbbells return to "
                     f"{split[0]['return_error']:.2g} a instead of {fixed['return_error']:.2g} a at the same dt, for "
                     f"{extra} extra sub-steps ({100 * extra / split[0]['steps']:.1f} %); "
                     + (f"ten times stiffer, {split[-1]['return_error']:.2g} a, {split[0]['return_error'] / split[-1]['return_error']:.2f} "
                        "times closer: what remains is the elastic lag, as with the shifted form."
                        if len(split) > 1 else "what remains is the elastic lag."))
    if rods3:
        errs = ", ".join(f"{r['return_error']:.2g} a at E = {r['E']:g}" for r in rods3)
        met = [r for r in rods3 if r["return_error"] < 1e-3 and r["contact_events"] == 0]
        text = (f"- 20 three-subunit rods (thesis form, split steps, L_lub = 0.5, no contact events, closest gap "
                f"{min(r['min_gap'] for r in rods3):.2g} a): {errs}, falling as 1/E")
        if rods3_fixed:
            text += f"; with fixed steps {rods3_fixed[0]['return_error']:.2g} a at E = {rods3_fixed[0]['E']:g}"
        if rods3_free:
            text += f", without lubrication {rods3_free[0]['return_error']:.2g} a"
        text += (". **Within 1e-3 a at E = " + ", ".join(f"{r['E']:g}" for r in met) + "** (the slow test "
                 "tests/test_cutoff_crossing.py checks E = 1e5)." if met else ".")
        lines.append(text)
    dense = sorted(pick(label="4-subunit rods", side=16.0, lubrication=True), key=lambda r: r["E"])
    sparse = sorted(pick(label="4-subunit rods", side=40.0, lubrication=True), key=lambda r: r["E"])

    def trend(rows):
        return " -> ".join(f"{r['return_error']:.2g}" for r in rows) + " a for E = " + \
            " -> ".join(f"{r['E']:g}" for r in rows)

    if dense and sparse:
        lines.append(f"- Four-subunit rods: in the denser cell with L_lub = 2a gaps close below eps_gap (contact events; "
                     f"{trend(dense)}). In the cell of side 40 there are no contact events, but pairs come within "
                     f"{min(r['min_gap'] for r in sparse):.2g} a, where the lubrication resistance is "
                     f"{0.5 / min(r['min_gap'] for r in sparse):.0f} zeta; it slows the rods' elastic relaxation (time "
                     f"c / k), and the return error is {trend(sparse)}"
                     + (f" ({sparse[0]['return_error'] / sparse[-1]['return_error']:.2f} times closer for "
                        f"{sparse[-1]['E'] / sparse[0]['E']:g} times the modulus)" if len(sparse) > 1 else "")
                     + ": the elastic lag, falling as 1/E, not the time stepping"
                     + (f"; within 1e-3 a at E = {sparse[-1]['E']:g} ({sparse[-1]['steps']} steps)"
                        if sparse[-1]["return_error"] < 1e-3 and sparse[-1]["contact_events"] == 0 else "")
                     + ". Without contact events the 1e-3 a of time reversal therefore needs particles stiff enough "
                     "for their closest approach.")
    lines += ["", "Reproduce: `python3 scripts/validate_reversibility.py`", ""]
    out_md.write_text("\n".join(lines))
    fig, (ax, ax2) = plt.subplots(1, 2, figsize=(9, 3.8))
    for series, style, name in ((shifted, "o-", "dumbbells, shifted"), (split, "s-", "dumbbells, thesis, split"),
                                (rods3, "^-", "3-subunit rods, thesis, split"),
                                (sparse, "v-", "4-subunit rods (side 40), thesis, split")):
        if series:
            ax.loglog([r["E"] for r in series], [r["return_error"] for r in series], style, label=name)
    if rods3:
        e = np.array([r["E"] for r in rods3])
        ax.loglog(e, rods3[0]["return_error"] * rods3[0]["E"] / e, "k:", lw=0.8, label="1/E")
    ax.axhline(1e-3, color="grey", lw=0.8, ls="--")
    ax.set_xlabel("E = G")
    ax.set_ylabel("return error (a)")
    ax.legend(fontsize=8)
    if thesis:
        ax2.loglog([r["dt"] for r in thesis], [r["return_error"] for r in thesis], "s-", label="dumbbells, thesis, fixed steps")
    if split:
        ax2.loglog([split[0]["dt"]], [split[0]["return_error"]], "r*", ms=10, label="the same, split steps")
    ax2.axhline(1e-3, color="grey", lw=0.8, ls="--")
    ax2.set_xlabel("dt (strain)")
    ax2.legend(fontsize=8)
    fig.suptitle(f"Strain {STRAIN:g} and back, {N_PARTICLES} particles with lubrication")
    fig.tight_layout()
    fig.savefig(out_png, dpi=120)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--jobs", type=int, default=2)
    args = ap.parse_args(argv)
    # The slowest (stiffest, smallest dt) first, so the pool stays busy.
    cases = sorted(CASES, key=lambda c: -c[5] / c[6])
    with mp.Pool(args.jobs) as pool:
        results = []
        for r in pool.imap_unordered(_run, cases):
            print(f"{r['label']} {r['form']} E = {r['E']:g} dt/limit {r['dt_fraction']:g} lubrication "
                  f"{r['lubrication']} split {r['resolve']}: return error {r['return_error']:.3g}, contacts {r['contact_events']}, "
                  f"{r['seconds']:.0f} s", flush=True)
            results.append(r)
    (ROOT / "docs" / "validation").mkdir(parents=True, exist_ok=True)
    (ROOT / "docs" / "figures").mkdir(parents=True, exist_ok=True)
    report(results, ROOT / "docs/validation/reversibility.md", ROOT / "docs/validation/reversibility.json",
           ROOT / "docs/figures/reversibility.png")
    print("wrote docs/validation/reversibility.md")


if __name__ == "__main__":
    main()
