"""A random suspension of 16-subunit fibres at phi = 0.08, sheared 100 strain with lubrication in a
Lees-Edwards cell on the CPU platform (systems/suspension_phi008.toml; thesis section 3.5.2: NF = 46
fibres in a cell of side 33.8).

Runs the scenario through the normal runner (trajectory, observables.h5 with a2 and a4 per frame,
plots) into runs/suspension_phi008, then reports: the realised volume fraction, the closest gap
between particles and the contact events over the run (overlap tolerance 0.05 a), the largest
bond strain, the evolution of the orientation tensor a2, and the wall time.

Writes docs/validation/suspension.md and docs/figures/suspension_phi008.png.

Usage::

    python3 scripts/validate_suspension.py              # strain 100, about 25 min on one core
    python3 scripts/validate_suspension.py --strain 5   # a quick look
"""

from __future__ import annotations

import argparse
import json
import shutil
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

from openmm_fibre.io.output import read_observables  # noqa: E402
from openmm_fibre.runner import run_scenario  # noqa: E402
from openmm_fibre.scenario import load_scenario, parse_scenario  # noqa: E402

SCENARIO = ROOT / "systems" / "suspension_phi008.toml"


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--strain", type=float, default=None, help="shorter run (default: the scenario's 100)")
    ap.add_argument("--output", default=str(ROOT / "runs" / "suspension_phi008"))
    ap.add_argument("--report-only", action="store_true",
                    help="report the frames an earlier (possibly unfinished) run has written; no simulation")
    args = ap.parse_args(argv)
    sc = load_scenario(SCENARIO)
    if args.strain is not None:
        text = sc.text.replace("strain = 100.0", f"strain = {args.strain}")
        sc = parse_scenario(text, str(SCENARIO), SCENARIO.parent)
    t0 = time.time()
    if args.report_only:
        from openmm_fibre.io.plots import plot_run

        plot_run(args.output)
        platform, rate = "CPU", float("nan")
    else:
        res = run_scenario(sc, args.output, overwrite=True, progress=True)
        platform, rate = res.platform, res.steps_per_second
    wall = time.time() - t0
    d = read_observables(Path(args.output) / "observables.h5")
    s, a2 = d["strain"], d["a2"]
    gaps = d["min_gap"][np.isfinite(d["min_gap"])]
    tol = json.loads(d["attrs"]["interactions"])["overlap_tolerance"]
    lines = ["## A random suspension at phi = 0.08 under shear (scripts/validate_suspension.py)", "",
             f"`systems/suspension_phi008.toml`: {d['orientation'].shape[1]} chains of 16 subunits (E = 5000, bending "
             f"joints), placed at random (seed 1) in a Lees-Edwards cell of side 33.8 (phi = "
             f"{float(d['attrs']['volume_fraction']):.4f}; the thesis's NF 46 -> 0.0798), eta = 1, lubrication "
             "L_lub = 0.2a, eps_gap = 1e-3 (thesis form, resistance floor 1e-6), overdamped Euler, dt = 1e-3, on OpenMM "
             f"{platform}; sheared to strain {s[-1]:g}" + ("" if d["attrs"].get("complete") else
                                                            f" of {sc.strain:g} (the run was stopped there; "
                                                            "`python3 -m openmm_fibre run systems/suspension_phi008.toml "
                                                            "--output runs/suspension_phi008 --resume` continues it)") + ".", "",
             "| quantity | value |", "|---|---|",
             f"| frames | {len(s)} |",
             f"| wall time | {wall / 60:.1f} min ({rate:.0f} steps/s) |" if not args.report_only else
             (f"| wall time | {d['attrs']['wall_seconds'] / 60:.1f} min ({d['attrs']['steps_per_second']:.0f} steps/s; "
              "the last invocation of the run) |" if "wall_seconds" in d["attrs"] else "| wall time | (not recorded) |"),
             f"| closest gap between particles (any frame) | {gaps.min() if len(gaps) else float('nan'):.3g} a |",
             f"| frames with contact events (gap < eps_gap) | {int(np.count_nonzero(d['contacts']))} of {len(s)} |",
             f"| most contact events in a frame | {int(d['contacts'].max())} |",
             f"| largest bond strain | {d['bond_strain_max'].max():.3g} |",
             *([f"| lubrication solver | {d['attrs'].get('lubrication_solver', 'integrator')} |"]
               if "lubrication_cg_iterations_max" in d["attrs"] else []),
             *([f"| CG iterations per velocity solve (mean) | {d['attrs']['lubrication_cg_iterations_mean']:.1f} |"]
               if "lubrication_cg_iterations_mean" in d["attrs"] else []),
             *([f"| CG iterations per velocity solve (max) | {d['attrs']['lubrication_cg_iterations_max']:.0f} |",
                f"| solves stopped at the iteration limit | {d['attrs']['lubrication_cg_unconverged']:.0f} |"]
               if "lubrication_cg_iterations_max" in d["attrs"] else []),
             f"| a2 at the start (xx, yy, zz, xy) | {a2[0, 0, 0]:.3f}, {a2[0, 1, 1]:.3f}, {a2[0, 2, 2]:.3f}, {a2[0, 0, 1]:.3f} |",
             f"| a2 at the end (xx, yy, zz, xy) | {a2[-1, 0, 0]:.3f}, {a2[-1, 1, 1]:.3f}, {a2[-1, 2, 2]:.3f}, {a2[-1, 0, 1]:.3f} |",
             "", (f"No overlap exceeded the tolerance ({tol:g} a): the closest gap, {gaps.min():.3g} a, is above -{tol:g} a."
                  if len(gaps) and gaps.min() > -tol else
                  f"An overlap exceeded the tolerance ({tol:g} a): closest gap {gaps.min() if len(gaps) else float('nan'):.3g} a."),
             "", f"Reproduce: `python3 scripts/validate_suspension.py` (figure: docs/figures/suspension_phi008.png)", ""]
    (ROOT / "docs" / "validation").mkdir(parents=True, exist_ok=True)
    (ROOT / "docs" / "figures").mkdir(parents=True, exist_ok=True)
    (ROOT / "docs" / "validation" / "suspension.md").write_text("\n".join(lines))
    shutil.copy(Path(args.output) / "suspension.png", ROOT / "docs" / "figures" / "suspension_phi008.png")
    print("\n".join(lines))


if __name__ == "__main__":
    main()
