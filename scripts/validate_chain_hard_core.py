"""How well the chain method's hard core keeps fibres apart, by volume fraction, and what that
does to the viscosity: the contact solve against the push, side by side.

The hard core (chain.resistance.hard_core, ported in the compiled step) moves whole fibres apart
where beads of different fibres overlap after a step, up to three passes. "contacts" (the
default): every overlap at once, each fibre translated and turned, the displacements of least
drag that leave no pair within the lubrication cutoff overlapping. "push" (the earlier rule):
each fibre translated by half its deepest overlap along that pair's normal. Both run here in the
thesis's cell (side 33.8) under simple shear at d_gamma 0.01 with lubrication (cutoff 0.2 a,
implicit) on the compiled engine, NF 16, 31, 46, 64 and 90 (above 46 placed by relaxation),
seed 1, to strain 20; the runs are validate_chain_suspension.run's (eta_r from the orientation
tensors by TIF-PTG, eta from the fibres' own stresslets, means over strain 10-20), and the
deepest overlap (2a minus the smallest centre distance between beads of different fibres,
nearest images) is sampled every 0.5 strain.

    python3 scripts/validate_chain_hard_core.py             # about 12 min on one core
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "scripts"))

from validate_chain_suspension import run  # noqa: E402

SOLVES = ("push", "contacts")


def held_text(rs, tolerance=0.01):
    """Which NF a solve holds apart (deepest overlap within ``tolerance`` a)."""
    held = [r for r in rs if r["deepest_overlap"] <= tolerance]
    lost = [r for r in rs if r["deepest_overlap"] > tolerance]
    text = (f"holds NF {', '.join(str(r['nf']) for r in held)} apart to {max(r['deepest_overlap'] for r in held):.1e} a"
            if held else "holds no NF apart")
    if lost:
        text += f" and not NF {', '.join(str(r['nf']) for r in lost)} (to {max(r['deepest_overlap'] for r in lost):.3f} a)"
    return text


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--nf", type=int, nargs="+", default=[16, 31, 46, 64, 90])
    ap.add_argument("--strain", type=float, default=20.0)
    args = ap.parse_args(argv)
    cmd = "python3 scripts/validate_chain_hard_core.py" + ("" if not (argv or sys.argv[1:]) else
                                                           " " + " ".join(argv or sys.argv[1:]))
    runs = []
    for nf in args.nf:
        for solve in SOLVES:
            r = run(nf, args.strain, wake=False, engine="openmm", hard_core_solve=solve, label=solve)
            r.pop("series", None)
            runs.append(r)
            print(f"  NF {nf}, {solve}: deepest overlap {r['deepest_overlap']:.2e} a, eta_r {r['eta_r']:.3f}, "
                  f"{r['wall_s']:.0f} s", flush=True)
    out = ROOT / "docs" / "validation"
    (out / "chain_hard_core.json").write_text(json.dumps({"command": cmd, "runs": runs}, indent=1))
    L = ["## The chain method's hard core at the thesis's volume fractions: contact solve and push", "",
         f"Produced by `{cmd}`. Simple shear in the Lees-Edwards cell of side 33.8, d_gamma 0.01, lubrication 0.2 a "
         "solved implicitly, the hard core after every step (three passes), compiled engine, seed 1 (NF 64 and 90 "
         "placed by relaxation). contacts: every overlap at once, fibres translated and turned by the displacements "
         "of least drag (chain.resistance.contact_displacements); push: each fibre moved by half its deepest overlap. "
         "Deepest overlap: 2a minus the smallest centre distance between beads of different fibres (nearest "
         "images), sampled every 0.5 strain. eta_r: TIF-PTG from the orientation tensors; eta (stresslet): "
         f"1 + tau_xy of the fibres' own stresslets; both means over strain {args.strain / 2:g}-{args.strain:g} "
         "(standard error of 5 blocks).", "",
         "| NF | phi | hard core | deepest overlap (a) | overlaps met | eta_r | eta (stresslet) | C_i | wall s |",
         "|---:|---:|---|---:|---:|---:|---:|---:|---:|"]
    for r in runs:
        L.append(f"| {r['nf']} | {r['phi']:.4f} | {r['hard_core_solve']} | {r['deepest_overlap']:.2e} | "
                 f"{r['hard_core_moves']} | {r['eta_r']:.3f} +- {r['eta_se']:.3f} | "
                 f"{r['eta_particle']:.3f} +- {r['eta_particle_se']:.3f} | {r['ci']:.2e} | {r['wall_s']:.0f} |")
    by = {s: [r for r in runs if r["hard_core_solve"] == s] for s in SOLVES}
    pairs = [(p, c) for p in by["push"] for c in by["contacts"] if p["nf"] == c["nf"]]
    L += ["", "Reading. The contact solve " + held_text(by["contacts"]) + "; the push " + held_text(by["push"])
          + ". Moving each fibre by its deepest overlap, whole and without turning it, pushes it into its other "
          "neighbours once the fibres touch several at a time (above phi ~ 0.1); "
          "the contact solve takes every contact of the pass together. What the interpenetration did to the "
          "viscosity, contacts against push at the same NF: "
          + "; ".join(f"NF {p['nf']}: eta_r {c['eta_r']:.3f} against {p['eta_r']:.3f}, stresslet eta "
                      f"{c['eta_particle']:.3f} against {p['eta_particle']:.3f}" for p, c in pairs)
          + f". Strain {args.strain:g} is short for these means (chain_suspension.md runs strain 200): read the differences "
          "against the standard errors.", ""]
    (out / "chain_hard_core.md").write_text("\n".join(L))
    print("\n".join(L))


if __name__ == "__main__":
    main()
