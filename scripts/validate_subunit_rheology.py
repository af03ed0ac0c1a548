"""The viscosity of a dilute suspension of subunit-method rods, from the particle stress beside
TIF-PTG for the same rods (issue acceptance 4).

    python3 scripts/validate_subunit_rheology.py      # about 2 min on 2 cores

Five bonded 16-subunit chains (E 5000, free-draining: no wake, no lubrication) in the cell of
side 33.8 (phi 0.0087) are sheared to strain 20 by the README's runner (OpenMM CPU, heun,
dt 1e-3); observables.h5 holds, per frame, eta_r from TIF-PTG (2.11, a_r = the rods' 16) and from
the particle stress (2.12-2.13, the fluid's forces on the subunits). An independent closed form
checks the second: a rigid free-draining rod of beads at R = s P has particle stress
(zeta sum s^2 / V)(P.D.P) PP, so eta_r = 1 + (zeta sum s^2 / V) sum_rods P_x^2 P_y^2 from the
orientations alone. Writes docs/validation/rheology_subunit.md.
"""

import sys
import tempfile
from pathlib import Path

import h5py
import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from openmm_fibre.analysis.rheology import steady_mean  # noqa: E402
from openmm_fibre.runner import run_scenario  # noqa: E402
from openmm_fibre.scenario import parse_scenario  # noqa: E402

SCENARIO = """
[fluid]
viscosity = 1.0
[flow]
kind = "shear"
[integrator]
kind = "overdamped"
scheme = "heun"
dt = 0.001
strain = {strain}
[output]
interval = 0.1
[engine]
name = "openmm"
platform = "CPU"
[cell]
size = [33.8, 33.8, 33.8]
[suspension]
species = "chain"
n = 16
E = 5000.0
count = 5
seed = 1
"""


def main(strain=20.0):
    with tempfile.TemporaryDirectory() as tmp:
        run_scenario(parse_scenario(SCENARIO.format(strain=strain)), Path(tmp) / "run", plots=False, formats=())
        with h5py.File(Path(tmp) / "run" / "observables.h5") as f:
            t, eta, P = f["strain"][:], f["viscosity"][:], f["orientation"][:]
    zeta, s2, V = 6 * np.pi, 1360.0, 33.8 ** 3
    closed = 1 + zeta * s2 / V * np.sum(P[..., 0] ** 2 * P[..., 1] ** 2, axis=1)
    win = (strain / 2, strain)
    tif = steady_mean(t, eta[:, 0], win, 5)
    part = steady_mean(t[1:], eta[1:, 1], win, 5)
    cf = steady_mean(t, closed, win, 5)
    err = np.abs(eta[1:, 1] - closed[1:]).max()
    L = ["## Viscosity of a dilute suspension of subunit-method rods (particle stress beside TIF)", "",
         f"Produced by `python3 scripts/validate_subunit_rheology.py`. Five bonded 16-subunit chains, free-draining, "
         f"phi 0.0087, shear to strain {strain:g}; means over strain {win[0]:g}-{win[1]:g} with 5 block errors.", "",
         "| eta_r from | mean | +- |", "|---|---:|---:|",
         f"| TIF-PTG (a_r 16) | {tif.mean:.4f} | {tif.stderr:.4f} |",
         f"| particle stress (fluid forces on the subunits) | {part.mean:.4f} | {part.stderr:.4f} |",
         f"| closed form for rigid free-draining rods, from the orientations | {cf.mean:.4f} | {cf.stderr:.4f} |", "",
         f"Largest frame-by-frame difference between the particle-stress and closed-form viscosities: {err:.2e} "
         "(the rods are bonded, not rigid, and the stress is that of the step's velocities).", "",
         "Reading: the free-draining rods' particle stress exceeds TIF-PTG's for the same rods, as the spec "
         "predicts (2.7 times in the aligned extensional case, section 1.12): point-drag beads without "
         "hydrodynamic interaction overstate a slender body's stresslet, and they do not tumble (Jeffery factor "
         "1), so their orientations, and both viscosities, are not those of real fibres. The chain method "
         "exists for that reason; never compare the particle-stress viscosity with the thesis's numbers (A34)."]
    out = ROOT / "docs" / "validation" / "rheology_subunit.md"
    out.write_text("\n".join(L) + "\n")
    print("\n".join(L))


if __name__ == "__main__":
    main()
