"""How well the chain method's hard core keeps fibres apart, by volume fraction.

The hard core (chain.resistance.hard_core, ported in the compiled step) moves whole fibres apart
where beads of different fibres overlap: each fibre by half its deepest overlap along that pair's
normal, up to three sweeps a step. This measures the deepest overlap left after the step (bead
pairs with centre distance below 2a, nearest images), sampled every 0.1 strain, in the thesis's
cell (side 33.8) under simple shear at d_gamma 0.01 with lubrication (cutoff 0.2 a, implicit) on the
compiled engine, NF 16, 31, 46, 64 and 90 (above 46 placed by relaxation), seed 1; and, at NF 90, the same
with 50 sweeps on the NumPy engine (the only one whose sweeps can be changed), to show whether more
passes of the same rule would separate them.

    python3 scripts/validate_chain_hard_core.py             # about 6 min on one core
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

import openmm_fibre.chain.resistance as resistance  # noqa: E402
from openmm_fibre.chain.compiled import CompiledChainEngine  # noqa: E402
from openmm_fibre.chain.engine import ChainEngine, ChainMethod  # noqa: E402
from openmm_fibre.chain.geometry import fibres_from_species  # noqa: E402
from openmm_fibre.chain.hydro import bead_pairs  # noqa: E402
from openmm_fibre.flows.cell import PeriodicCell  # noqa: E402
from openmm_fibre.flows.linear import SimpleShear  # noqa: E402
from openmm_fibre.interactions.pairs import Interactions  # noqa: E402
from openmm_fibre.particles.builders import BUILDERS  # noqa: E402
from openmm_fibre.particles.suspension import random_suspension  # noqa: E402

SIDE = 33.8
CELL = PeriodicCell((SIDE,) * 3)


def run(nf, strain, engine="openmm", sweeps=3, seed=1):
    placement = "insertion" if nf <= 46 else "relaxation"
    ps = random_suspension(BUILDERS["chain"](n=16), CELL.size, count=nf, seed=seed, margin=0.1, placement=placement)
    fibres, com, frames = fibres_from_species(ps, 16.9, None, None)
    args = (fibres, com, frames, SimpleShear(1.0), 1.0, 0.01, ChainMethod(), Interactions(lubrication=True), CELL)
    original = resistance.hard_core
    if sweeps != 3:
        resistance.hard_core = lambda x, c, r, cell=None, shear=0.0, sweeps_=sweeps: original(x, c, r, cell, shear,
                                                                                           sweeps=sweeps_)
    try:
        e = CompiledChainEngine(*args) if engine == "openmm" else ChainEngine(*args)
        t0 = time.perf_counter()
        gam, deepest, overlapping = [], [], []
        while e.strain < strain - 1e-9:
            e.step(10)
            cell, shear = e.lattice()
            gap = bead_pairs(e.state()[0], 16, 1.0, 0.0, cell, shear)[3]
            gam.append(e.strain)
            deepest.append(float(-gap.min()) if len(gap) and gap.min() < 0 else 0.0)
            overlapping.append(int(np.sum(gap < -0.01)))
        wall = time.perf_counter() - t0
    finally:
        resistance.hard_core = original
    deepest = np.array(deepest)
    half = np.array(gam) > strain / 2
    return {"nf": nf, "phi": nf * 16 * (4 / 3) * np.pi / SIDE ** 3, "engine": engine, "sweeps": sweeps,
            "strain": strain, "placement": placement, "deepest": float(deepest.max()),
            "deepest_second_half_mean": float(deepest[half].mean()),
            "pairs_over_0.01_mean": float(np.mean(np.array(overlapping)[half])),
            "hard_core_moves": int(e.lubrication_statistics()["hard_core_moves"]), "wall_s": wall,
            "series": [gam, deepest.tolist()]}


def held_text(shear, tolerance=0.05):
    """Which volume fractions the hard core holds apart (deepest overlap within ``tolerance`` a)."""
    held = [r for r in shear.values() if r["deepest"] <= tolerance]
    lost = [r for r in shear.values() if r["deepest"] > tolerance]
    text = (f"Up to NF {max(r['nf'] for r in held)} (phi {max(r['phi'] for r in held):.3f}) the hard core holds the "
            f"fibres apart to {max(r['deepest'] for r in held):.3f} a" if held else "The hard core holds no NF apart")
    if lost:
        text += (f"; at NF {', '.join(str(r['nf']) for r in lost)} (phi from {min(r['phi'] for r in lost):.3f}) it "
                 "does not")
    return text


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--nf", type=int, nargs="+", default=[16, 31, 46, 64, 90])
    ap.add_argument("--strain", type=float, default=20.0)
    ap.add_argument("--sweeps-strain", type=float, default=4.0, help="strain of the NF 90 sweeps comparison")
    args = ap.parse_args(argv)
    cmd = "python3 scripts/validate_chain_hard_core.py" + ("" if not (argv or sys.argv[1:]) else
                                                           " " + " ".join(argv or sys.argv[1:]))
    runs = []
    for nf in args.nf:
        runs.append(run(nf, args.strain))
        print(f"  NF {nf}: deepest overlap {runs[-1]['deepest']:.3f} a", flush=True)
    for sweeps in (3, 50):
        runs.append(run(90, args.sweeps_strain, engine="numpy", sweeps=sweeps))
        print(f"  NF 90, NumPy, {sweeps} sweeps: deepest overlap {runs[-1]['deepest']:.3f} a", flush=True)
    out = ROOT / "docs" / "validation"
    (out / "chain_hard_core.json").write_text(json.dumps({"command": cmd, "runs": runs}, indent=1))
    L = ["## The chain method's hard core at the thesis's volume fractions", "",
         f"Produced by `{cmd}`. Simple shear in the Lees-Edwards cell of side 33.8, d_gamma 0.01, lubrication 0.2 a "
         "solved implicitly, the hard core after every step (each fibre moved whole by half its deepest overlap, "
         "three sweeps), seed 1 (NF 90 placed by relaxation). The deepest overlap is 2a minus the smallest centre "
         "distance between beads of different fibres (nearest images), sampled every 0.1 strain.", "",
         "| NF | phi | engine | sweeps | strain | deepest overlap (a) | mean deepest, second half (a) | "
         "pairs overlapping > 0.01 a, second half | hard-core moves | wall s |",
         "|---:|---:|---|---:|---:|---:|---:|---:|---:|---:|"]
    for r in runs:
        L.append(f"| {r['nf']} | {r['phi']:.4f} | {r['engine']} | {r['sweeps']} | {r['strain']:g} | {r['deepest']:.3f} | "
                 f"{r['deepest_second_half_mean']:.3f} | {r['pairs_over_0.01_mean']:.1f} | {r['hard_core_moves']} | "
                 f"{r['wall_s']:.0f} |")
    shear = {r["nf"]: r for r in runs if r["engine"] == "openmm"}
    three, fifty = [r for r in runs if r["engine"] == "numpy"]
    L += ["", "Reading. " + "; ".join(f"NF {nf}: deepest {r['deepest']:.3f} a" for nf, r in shear.items()) + ". "
          + held_text(shear) + ": beads of different fibres stay overlapped by tenths of a radius while the suspension "
          "shears, "
          f"and 50 sweeps of the same rule leave {fifty['deepest']:.3f} a at strain {fifty['strain']:g} against "
          f"{three['deepest']:.3f} a with three (at {fifty['hard_core_moves'] / max(three['hard_core_moves'], 1):.0f} "
          "times the moves): moving each fibre by its deepest overlap, whole and without turning it, pushes it into "
          "its other neighbours, and the passes do not converge. The NF 90 viscosities (chain_nf90*.md) are "
          "therefore of fibres that interpenetrate by up to this much, and how far that lowers eta_r these runs "
          "cannot tell; separating a jammed packing of rigid fibres needs a simultaneous solve over "
          "every contact, translations and rotations together (a contact-constraint problem), which is not built.",
          ""]
    (out / "chain_hard_core.md").write_text("\n".join(L))
    print("\n".join(L))


if __name__ == "__main__":
    main()
