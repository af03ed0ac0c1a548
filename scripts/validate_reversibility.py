"""Time reversal of a sheared suspension with lubrication (Stokes reversibility, thesis section 3.3.3).

Twenty 4-subunit rods (chains, spacing 2, bending joints, E = G = E_bend) are placed at random
(seed 1) in a Lees-Edwards cell of side 16 (phi = 0.082), with lubrication (L_lub = 2a, the
thesis's part III value, eps_gap = 1e-3), sheared to strain 10 at rate +1 and back to 0 at rate
-1 (overdamped Heun, dt 0.9 of the stability limit). In Stokes flow rigid particles that never
touch return exactly to their start; each run reports the largest subunit displacement between
start and return, the contact events (gaps below eps_gap) and the closest approach.

The rods are elastic, and an elastic particle's shape lags its load by the relaxation time
zeta / k, which does not reverse with the flow: the return error of free (non-interacting)
rods falls as 1/E. The same run without lubrication separates that from the interactions.

Writes docs/validation/reversibility.md, reversibility.json and docs/figures/reversibility.png.

Usage::

    python3 scripts/validate_reversibility.py                 # E = 5e3, 5e4, 2e5: about 25 min on 2 cores
    python3 scripts/validate_reversibility.py --moduli 5000   # one modulus, about 2 min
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

from openmm_fibre import builders  # noqa: E402
from openmm_fibre.cell import PeriodicCell  # noqa: E402
from openmm_fibre.flows import SimpleShear  # noqa: E402
from openmm_fibre.interactions import Interactions  # noqa: E402
from openmm_fibre.simulation import FibreSimulation  # noqa: E402
from openmm_fibre.stability import stable_time_step  # noqa: E402
from openmm_fibre.suspension import random_suspension, volume_fraction  # noqa: E402

SIDE = 16.0
STRAIN = 10.0
N_RODS = 20


def suspension(E):
    rod = builders.chain(n=4, E=E, bending_E=E)
    cell = PeriodicCell((SIDE, SIDE, SIDE))
    return random_suspension(rod, cell.size, count=N_RODS, seed=1, margin=0.2), cell


def reversal(E, lubrication=True, strain=STRAIN, frames=20, platform="Reference"):
    """Shear forward and back; returns a dict of the measurements."""
    rods, cell = suspension(E)
    inter = Interactions(lubrication=lubrication, cutoff=2.0, contact_gap=1e-3)
    limit, _ = stable_time_step(rods, 1.0, "heun", 1.0)
    dt = 0.9 * limit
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
                n, g = sim.contacts()
                contacts, min_gap = contacts + n, min(min_gap, g)
    x1 = sim.state()[0]
    error = np.abs(cell.minimum_image(x1 - x0, sim.engine.shear)).max()
    return {"E": E, "lubrication": lubrication, "dt": dt, "steps": int(round(2 * strain / dt)),
            "return_error": float(error), "contact_events": int(contacts), "min_gap": float(min_gap),
            "cg_iterations_max": float(sim.engine.integrator.getGlobalVariableByName("lub_iterations_max"))
            if lubrication else 0.0,
            "phi": volume_fraction(rods, cell.size), "seconds": time.time() - t0}


def _run(args):
    return reversal(*args)


def report(results, out_md, out_json, out_png):
    out_json.write_text(json.dumps(results, indent=1))
    lines = ["## Time reversal with lubrication (scripts/validate_reversibility.py)", "",
             f"{N_RODS} four-subunit rods, random (seed 1) in a Lees-Edwards cell of side {SIDE:g} "
             f"(phi = {results[0]['phi']:.3f}), lubrication L_lub = 2a, eps_gap = 1e-3, eta = 1; sheared to "
             f"strain {STRAIN:g} and back (overdamped Heun, dt = 0.9 of the stability limit).", "",
             "| E = G | lubrication | dt | steps | return error (a) | contact events | closest gap | CG iterations (max) |",
             "|---|---|---|---|---|---|---|---|"]
    for r in sorted(results, key=lambda r: (r["E"], r["lubrication"])):
        gap = "-" if not r["lubrication"] else f"{r['min_gap']:.3g}"
        lines.append(f"| {r['E']:g} | {'on' if r['lubrication'] else 'off'} | {r['dt']:.3g} | {r['steps']} | "
                     f"{r['return_error']:.3g} | {r['contact_events'] if r['lubrication'] else '-'} | {gap} | "
                     f"{r['cg_iterations_max']:.0f} |")
    lub = sorted([r for r in results if r["lubrication"]], key=lambda r: r["E"])
    if len(lub) >= 2:
        slope = np.polyfit(np.log([r["E"] for r in lub]), np.log([r["return_error"] for r in lub]), 1)[0]
        lines += ["", f"The return error with lubrication falls as E^{slope:.2f} (1/E expected from the elastic lag); "
                  "it is the rods' flexibility, not the interactions or the integrator, that breaks reversibility."]
    lines += ["", "Reproduce: `python3 scripts/validate_reversibility.py`", ""]
    out_md.write_text("\n".join(lines))
    fig, ax = plt.subplots(figsize=(5, 4))
    for flag, mark in ((True, "o-"), (False, "s--")):
        rs = sorted([r for r in results if r["lubrication"] == flag], key=lambda r: r["E"])
        if rs:
            ax.loglog([r["E"] for r in rs], [r["return_error"] for r in rs], mark,
                      label="lubrication" if flag else "no interactions")
    ax.axhline(1e-3, color="grey", lw=0.8, ls=":")
    ax.set_xlabel("E = G (E_sim)")
    ax.set_ylabel("return error after strain 10 and back (a)")
    ax.legend()
    fig.tight_layout()
    fig.savefig(out_png, dpi=120)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--moduli", type=float, nargs="+", default=[5e3, 5e4, 2e5])
    ap.add_argument("--jobs", type=int, default=2)
    args = ap.parse_args(argv)
    cases = [(E, lub) for E in args.moduli for lub in (True, False)]
    # The slowest (stiffest, lubricated) first, so the pool stays busy.
    cases.sort(key=lambda c: -c[0] * (2 if c[1] else 1))
    with mp.Pool(args.jobs) as pool:
        results = []
        for r in pool.imap_unordered(_run, cases):
            print(f"E = {r['E']:g} lubrication {r['lubrication']}: return error {r['return_error']:.3g}, "
                  f"contacts {r['contact_events']}, {r['seconds']:.0f} s", flush=True)
            results.append(r)
    (ROOT / "docs" / "validation").mkdir(parents=True, exist_ok=True)
    (ROOT / "docs" / "figures").mkdir(parents=True, exist_ok=True)
    report(results, ROOT / "docs/validation/reversibility.md", ROOT / "docs/validation/reversibility.json",
           ROOT / "docs/figures/reversibility.png")
    print("wrote docs/validation/reversibility.md")


if __name__ == "__main__":
    main()
