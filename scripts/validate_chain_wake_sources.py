"""The chain method's wake sources: the drag of the undisturbed motion (the default) against drag
plus lubrication (spec A4 as written), NF 16 rigid fibres in the thesis's cell, 5 seeds, strain 2.
Writes docs/validation/chain_wake_sources.md (and .json). About 1 min (compiled engine).

    python3 scripts/validate_chain_wake_sources.py
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from openmm_fibre.chain.compiled import CompiledChainEngine  # noqa: E402
from openmm_fibre.chain.engine import ChainMethod  # noqa: E402
from openmm_fibre.chain.geometry import fibres_from_species  # noqa: E402
from openmm_fibre.flows.cell import PeriodicCell  # noqa: E402
from openmm_fibre.flows.linear import SimpleShear  # noqa: E402
from openmm_fibre.interactions.pairs import Interactions  # noqa: E402
from openmm_fibre.particles.builders import BUILDERS  # noqa: E402
from openmm_fibre.particles.suspension import random_suspension  # noqa: E402

SIDE = 33.8
CELL = PeriodicCell((SIDE,) * 3)
OUT = Path(__file__).resolve().parents[1] / "docs" / "validation"
STRAIN, EVERY = 2.0, 0.2


def run(seed, sources):
    ps = random_suspension(BUILDERS["chain"](n=16), CELL.size, count=16, seed=seed, margin=0.1)
    fibres, com, frames = fibres_from_species(ps, 16.9, None, None)
    inter = Interactions(lubrication=True, wake=True, wake_window=SIDE)
    e = CompiledChainEngine(fibres, com, frames, SimpleShear(), 1.0, 0.01, ChainMethod(wake_sources=sources), inter,
                            CELL)
    wake, force = [], []
    while e.strain < STRAIN - 1e-9:
        e.step(int(round(EVERY / 0.01)))
        wake.append(float(np.abs(e.wake_velocities()).max()))
        force.append(float(np.abs(e.fluid_forces()).max()))
    return {"seed": seed, "sources": sources, "wake_max": wake, "force_max": force, **e.lubrication_statistics()}


def main():
    rows = [run(seed, sources) for seed in (1, 2, 3, 4, 5) for sources in ("drag", "drag+lubrication")]
    lines = ["## The chain method's wake sources (spec A4)", "",
             "Produced by `python3 scripts/validate_chain_wake_sources.py`. NF 16 rigid fibres at random in the cell of "
             "side 33.8 (phi 0.028), simple shear, d_gamma 0.01, lubrication 0.2 a solved implicitly with the hard "
             "core, the wake with window l, physical sign, to strain 2, on the compiled engine (the NumPy engine "
             "agrees to round-off while the run is bounded, tests/test_chain_compiled.py). Largest |V'| and largest "
             "bead force over the run:", "",
             "| seed | wake sources | max V' | max force | contact events | hard-core moves |",
             "|---:|---|---:|---:|---:|---:|"]
    for r in rows:
        lines.append(f"| {r['seed']} | {r['sources']} | {max(r['wake_max']):.3g} | {max(r['force_max']):.3g} | "
                     f"{r['contact_events']} | {r['hard_core_moves']} |")
    lines += ["", "Reading. With lubrication among the sources every seed blows up: between touching fibres the implicit "
              "lubrication cancels the relative velocity the wake imposes, that force is the next step's Stokeslet, "
              "and the wake it makes at the partner is larger (zeta Omega between touching chains is about 3, "
              "chain_wake.md), alternating in sign from step to step. A lubrication force is an equal and opposite "
              "pair 2a apart: eq. 3.10 is already the near field of that pair, and far away its Oseen field cancels "
              "to a force dipole, so counting it again as two Stokeslets double counts the interaction it represents. "
              "The default sources are the drag of each bead's undisturbed motion; the spec's reading stays as "
              "[method] wake_sources = \"drag+lubrication\". The NF 16 wake row of chain_suspension.md takes the "
              "default (its first run, with lubrication among the sources, blew up: 46911 hard-core moves in strain "
              "10)."]
    (OUT / "chain_wake_sources.md").write_text("\n".join(lines) + "\n")
    (OUT / "chain_wake_sources.json").write_text(json.dumps(rows, indent=1) + "\n")
    print("\n".join(lines))


if __name__ == "__main__":
    main()
