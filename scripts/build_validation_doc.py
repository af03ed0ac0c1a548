"""Assemble docs/VALIDATION.md from the sections the validation scripts write.

Each script in scripts/ writes its own section (docs/validation/NAME.md, with the numbers it
measured and the command that reproduces them); this script only concatenates them in order.

    python3 scripts/build_validation_doc.py
"""

from pathlib import Path

DOCS = Path(__file__).resolve().parents[1] / "docs"
ORDER = ["rods", "plate", "hinch", "couette", "y4", "diverging", "wake", "reversibility", "suspension", "chain",
         "chain_extension", "chain_extension_large", "chain_hinch", "chain_wake", "chain_wake_sources", "chain_suspension", "chain_hard_core", "chain_stiffness_long", "chain_nf90", "chain_nf90_long", "chain_nf90_stiffness", "chain_curved", "chain_curved_continuity", "chain_drift", "chain_benchmark", "rheology_subunit"]

HEADER = """# Validation against the thesis

Every number below is produced by a script in `scripts/`; each section names its command.
Regenerate this file with `python3 scripts/build_validation_doc.py` after running them.

The chapter 5-7 sections run **without hydrodynamic interaction between subunits**: they compare
with the thesis's *free-draining* runs, "without long-range hydrodynamic interaction" (the open
circles of Figs. 5.9 and 5.12). The Oseen wake (eqs. 5.6-5.8) and lubrication (5.13-5.14) are
separate options; the last sections measure them: the Table 5.2 rod periods with the wake in both
sign conventions and with periodic images, time reversal of sheared suspensions with
lubrication, and a random phi = 0.08 suspension sheared in a Lees-Edwards cell. The lubrication
force itself is checked by the test suite against the two-body equation of motion solved
independently (`tests/test_interactions.py`, to 1e-3 of the gap on both engines and every
scheme), and the wake against the relaxation of a stretched dumbbell, whose rate the Oseen tensor
gives in closed form.

Conventions used throughout: shear flow along x, gradient along y, vorticity along z, rate 1;
time in strain. Re = rho |v| a / eta with rho = m / (4/3 pi a^3); the thesis's tabulated Re_max
values of chapter 5 are 1/3 of this convention (both are given), while chapter 6 uses this
convention itself (its y^4 example: m = eta = a = 1, |v| = 19.44, Re = 4.641). The orbit constant
C is eq. 2.4 evaluated with each particle's free-draining equivalent aspect ratio.

Chapters 6 and 7 (particles in 2D finite-element fields: the Couette cell, the y^4 channel, the
diverging channel) use fields solved by `openmm_fibre.flows.stokes` (P2/P1 Taylor-Hood; the Couette
field's accuracy and convergence rate against the exact solution are checked by
`tests/test_stokes.py`) and sampled through the tabulated
spline both engines share; each section states the spline's error against the FE solution. Strain
there is counted at each field's stated reference rate.

"""


def main():
    parts = [HEADER]
    names = ORDER + sorted(p.stem for p in (DOCS / "validation").glob("*.md") if p.stem not in ORDER)
    for name in names:
        p = DOCS / "validation" / f"{name}.md"
        if p.is_file():
            parts.append(p.read_text().strip() + "\n\n")
        else:
            parts.append(f"## {name}\n\n*Not yet produced: run `python3 scripts/validate_{name}.py`.*\n\n")
    (DOCS / "VALIDATION.md").write_text("".join(parts))
    print(f"wrote {DOCS / 'VALIDATION.md'}")


if __name__ == "__main__":
    main()
