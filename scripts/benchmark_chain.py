"""Steps per second and cost per strain of the chain method, NumPy engine and compiled OpenMM
engine side by side in one run (issue 12, acceptance 7), for NF = 16, 46 and 90 rigid and elastic fibres of 16
beads in the thesis's cell (side 33.8), lubrication 0.2 a with the hard core, with and without the
wake (window l), random suspensions (seed 1; NF 90 by placement "relaxation", as insertion stalls
near NF 60). Writes docs/validation/chain_benchmark.md (and .json) and the chain section of docs/PERFORMANCE.md.

    python3 scripts/benchmark_chain.py            # about 6 min on one core
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _sections import write_section  # noqa: E402
from openmm_fibre.chain.compiled import CompiledChainEngine  # noqa: E402
from openmm_fibre.chain.engine import ChainEngine, ChainMethod  # noqa: E402
from openmm_fibre.chain.geometry import fibres_from_species  # noqa: E402
from openmm_fibre.flows.cell import PeriodicCell  # noqa: E402
from openmm_fibre.flows.linear import SimpleShear  # noqa: E402
from openmm_fibre.interactions.pairs import Interactions  # noqa: E402
from openmm_fibre.particles.builders import BUILDERS  # noqa: E402
from openmm_fibre.particles.suspension import random_suspension  # noqa: E402

SIDE = 33.8
CELL = PeriodicCell((SIDE,) * 3)
DT = 0.01
OUT = Path(__file__).resolve().parents[1] / "docs" / "validation"


def start(nf, E=None):
    """(fibres, centres, frames) of a random suspension (insertion up to NF 46, then relaxation);
    elastic fibres with E (and G = E / 2.7, as the stiffness runs) where given."""
    ps = random_suspension(BUILDERS["chain"](n=16), CELL.size, count=nf, seed=1, margin=0.1,
                           placement="insertion" if nf <= 46 else "relaxation")
    return fibres_from_species(ps, 16.9, E, None if E is None else E / 2.7)


# (label, wake, E, joint mode) of each measured case
CASES = [("rigid", False, None, "consistent"), ("rigid", True, None, "consistent"),
         ("E 1e8 consistent", False, 1e8, "consistent"), ("E 1e8 thesis", False, 1e8, "thesis")]


def timed(engine, steps):
    t = time.perf_counter()
    engine.step(steps)
    return steps / (time.perf_counter() - t)


def write(rows, cmd, nfs):
    """chain_benchmark.md and .json, and docs/PERFORMANCE.md's chain section, from the measured rows."""
    lines = ["## The chain method's cost per step (issue 12, acceptance 7)", "",
             f"Produced by `{cmd}` on {platform.processor() or platform.machine()}, one process, side by side in "
             "one run. 16-bead fibres in the cell of side 33.8, rigid or elastic (E = 1e8, G = E / 2.7, both joint "
             "modes), d_gamma 0.01, lubrication 0.2 a (implicit) with the hard core; the wake with window l and one "
             "image layer. Random suspensions (seed 1; NF 90 "
             "by placement relaxation, insertion stalling near NF 60). The OpenMM engine is the compiled "
             f"FibreChainIntegrator on the CPU platform ({os.cpu_count()} threads for the wake's sum; the rest of "
             "the step is serial) and, where measured, on the Reference platform (the same kernel, one thread; its "
             "positions end where the CPU platform's do, last column). No GPU platform runs the chain step: OpenCL "
             "(here PoCL on the CPU) and CUDA are refused by name (capability chain-reference-cpu). Both engines take the same steps from the "
             "same start; 'positions apart' is how far apart their bead positions end (largest difference over the "
             "largest coordinate), and the last column the same for the NumPy engine against itself started with "
             "every centre 1e-13 away: where the suspension amplifies round-off (dense contacts, the hard core), "
             "the two engines part as a perturbed run does. Cost per strain = 100 steps.", "",
             "| NF | fibres | wake | NumPy steps/s | OpenMM steps/s | OpenMM / NumPy | NumPy s per strain | OpenMM s per strain "
             "| steps | positions apart | NumPy vs NumPy 1e-13 away | OpenMM Reference steps/s | Reference vs CPU apart |",
             "|---:|---|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|"]
    for r in rows:
        lines.append(f"| {r['nf']} | {r['fibres']} | {'yes' if r['wake'] else 'no'} | {r['numpy_steps_per_s']:.2f} | "
                     f"{r['openmm_steps_per_s']:.2f} | {r['ratio']:.2f} | {1 / (DT * r['numpy_steps_per_s']):.2f} | "
                     f"{1 / (DT * r['openmm_steps_per_s']):.2f} | {r['steps']} | {r['apart']:.1e} | {r['own']:.1e} | "
                     + (f"{r['reference_steps_per_s']:.2f} | {r['reference_apart']:.1e} |" if "reference_steps_per_s" in r
                        else "not measured | |"))
    full = [r for r in rows if r["nf"] == max(nfs) and r["wake"] and r["fibres"] == "rigid"]
    if full:
        lines += ["", f"The thesis's longest run, strain 1000 at NF {full[0]['nf']} with the wake, would take "
                  f"{1000 / (DT * full[0]['openmm_steps_per_s']) / 3600:.1f} h on the OpenMM engine and "
                  f"{1000 / (DT * full[0]['numpy_steps_per_s']) / 3600:.1f} h on the NumPy engine ({os.cpu_count()} cores)."]
    (OUT / "chain_benchmark.md").write_text("\n".join(lines) + "\n")
    # docs/PERFORMANCE.md's chain section: the same table, and how the compiled step spends its time
    perf = ["## Chain method", ""] + lines[2:] + [
        "", "The OpenMM engine finds bead pairs with a cell list in the Lees-Edwards cell's sheared coordinates "
        "(the deforming cell's own edges in extension) and solves the implicit lubrication per connected cluster "
        "of fibres (block-sparse Cholesky in minimum-degree order for clusters of more than 4; at NF 90 the "
        "clusters percolate); elastic fibres add one implicit joint step per fibre. With the wake on, the "
        "O((NF NE)^2) Oseen sum over the image cells dominates both engines."]
    write_section(OUT.parent / "PERFORMANCE.md", "chain", "\n".join(perf))
    (OUT / "chain_benchmark.json").write_text(json.dumps({"command": cmd, "rows": rows}, indent=1) + "\n")


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--nf", type=int, nargs="+", default=[16, 46, 90])
    p.add_argument("--seconds", type=float, default=6.0, help="rough time per measurement")
    p.add_argument("--rewrite", action="store_true", help="write the docs again from the saved JSON")
    args = p.parse_args(argv)
    if args.rewrite:
        saved = json.loads((OUT / "chain_benchmark.json").read_text())
        write(saved["rows"], saved["command"], sorted({r["nf"] for r in saved["rows"]}))
        return
    rows = []
    for nf in args.nf:
        for label, wake, E, mode in CASES:
            fibres, com, frames = start(nf, E)
            inter = Interactions(lubrication=True, wake=wake, wake_window=SIDE)
            method = ChainMethod(mode=mode, E=E, G=None if E is None else E / 2.7)
            run = (fibres, com, frames, SimpleShear(), 1.0, DT, method, inter, CELL)
            engines = {"numpy": ChainEngine(*run), "openmm": CompiledChainEngine(*run, platform="CPU"),
                       "reference": CompiledChainEngine(*run, platform="Reference")}
            steps = max(2, int(timed(engines["numpy"], 2) * args.seconds))
            timed(engines["openmm"], 2)
            timed(engines["reference"], 2)
            # the same steps on both, from the same start: the rate, and how far apart they end
            rates = {name: timed(e, steps) for name, e in engines.items()}
            # the suspension's own sensitivity: the NumPy engine against itself from centres 1e-13 away
            shifted = ChainEngine(fibres, np.asarray(com) + 1e-13, frames, *run[3:])
            shifted.step(steps + 2)
            x = {name: e.state()[0] for name, e in engines.items()}
            apart = float(np.abs(x["numpy"] - x["openmm"]).max() / np.abs(x["numpy"]).max())
            own = float(np.abs(x["numpy"] - shifted.state()[0]).max() / np.abs(x["numpy"]).max())
            row = {"nf": nf, "fibres": label, "wake": wake, "steps": steps + 2, **{f"{k}_steps_per_s": v for k, v in rates.items()},
                   "ratio": rates["openmm"] / rates["numpy"], "apart": apart, "own": own,
                   "reference_apart": float(np.abs(x["reference"] - x["openmm"]).max() / np.abs(x["numpy"]).max())}
            rows.append(row)
            print(f"NF {nf:3d} {label:16s} wake {str(wake):5s}: numpy {rates['numpy']:8.2f} steps/s, openmm (CPU) "
                  f"{rates['openmm']:8.2f} steps/s, x{row['ratio']:.2f}, (Reference) {rates['reference']:8.2f}; after {steps + 2} steps positions "
                  f"{apart:.1e} apart (NumPy from a start 1e-13 away: {own:.1e})", flush=True)
    cmd = "python3 scripts/benchmark_chain.py" + ("" if argv is None and len(sys.argv) == 1 else
                                                  " " + " ".join(sys.argv[1:] if argv is None else argv))
    write(rows, cmd, args.nf)
    print(f"wrote {OUT / 'chain_benchmark.md'}")


if __name__ == "__main__":
    main()
