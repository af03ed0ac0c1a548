"""The chain method's Oseen wake in the periodic cell (PART2_SPEC AC6, A4, A20): how the wake of a
random NF = 16 suspension depends on the image layers N_L and the window of influence, and the
spectral radii behind the lagged iteration's instability.

    python3 scripts/validate_chain_wake.py       # under a minute

Writes docs/validation/chain_wake.md. There is no pass/fail on convergence (the lattice sum of
stresslets is conditionally convergent, A20): the numbers are reported.
"""

import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from openmm_fibre.chain import hydro  # noqa: E402
from openmm_fibre.chain.geometry import straight_offsets  # noqa: E402
from openmm_fibre.flows.cell import PeriodicCell  # noqa: E402
from openmm_fibre.particles.builders import BUILDERS  # noqa: E402
from openmm_fibre.particles.suspension import random_suspension  # noqa: E402

SIDE = 33.8


def main():
    cell = PeriodicCell((SIDE,) * 3)
    ps = random_suspension(BUILDERS["chain"](n=16), cell.size, count=16, seed=1, margin=0.1)
    x = np.array([p.positions for p in ps])
    # Force-free loads: the drag of rigid fibres held still in uniaxial strain about their centres.
    R = x - x.mean(axis=1, keepdims=True)
    F = 6 * np.pi * R @ np.diag([1.0, -0.5, -0.5]).T
    rows = [("free space", dict(cell=None)), ("window l/2 (minimum image), N_L 1", dict(cell=cell, window=SIDE / 2)),
            ("window l, N_L 1", dict(cell=cell, window=SIDE, layers=1)),
            ("window l, N_L 2", dict(cell=cell, window=SIDE, layers=2)),
            ("no window (every copy of the N_L lattice), N_L 1", dict(cell=cell, window=1e9, layers=1)),
            ("no window (every copy of the N_L lattice), N_L 2", dict(cell=cell, window=1e9, layers=2))]
    L = ["## The chain method's wake in the periodic cell (AC6, A4, A20)", "",
         "Produced by `python3 scripts/validate_chain_wake.py`. NF 16 rigid fibres at random (seed 1) in the cell of "
         "side 33.8; the sources are the force-free drag loads of fibres held still in uniaxial strain. Physical "
         "sign. RMS of the wake velocity V' over all beads:", "", "| lattice | RMS V' | change from the previous row |",
         "|---|---:|---:|"]
    prev = None
    for name, kw in rows:
        v = hydro.wake_velocity(x, F, **kw)
        rms = float(np.sqrt(np.mean(np.sum(v * v, axis=-1))))
        L.append(f"| {name} | {rms:.4f} | {'' if prev is None else f'{rms - prev:+.4f}'} |")
        prev = rms
    chain = straight_offsets(16, 2.0)[None]
    two = lambda s: np.stack([straight_offsets(16, 2.0), straight_offsets(16, 2.0) + [0, s, 0]])  # noqa: E731
    L += ["", "Spectral radius of zeta Omega (the lagged iteration F_n = b + A F_(n-1) diverges above 1, A4):", "",
          "| set | spectral radius |", "|---|---:|",
          f"| one straight 16-bead touching chain (all pairs) | {hydro.wake_spectral_radius(chain):.4f} |"]
    for s in (2.001, 3.0, 5.0):
        L.append(f"| two parallel chains {s:g} apart, between the chains only | "
                 f"{hydro.wake_spectral_radius(two(s), same_fibre=False):.4f} |")
    L += ["", "The window decides the wake (N_L matters only without one); the thesis gives neither (A20). The radii "
          "above 1 are why the default is a single reflection from the bare forces of the undisturbed motion, not "
          "the lagged fixed point."]
    (ROOT / "docs" / "validation" / "chain_wake.md").write_text("\n".join(L) + "\n")
    print("\n".join(L))


if __name__ == "__main__":
    main()
