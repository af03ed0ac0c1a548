"""Scenario text for the tests of whole runs (test_runs, test_io_defects, test_io_formats): one
header of fluid, shear flow, integrator, output and engine, and the particles (or cell) after it."""

ROD = """
[[particles]]
species = "square_rod"
levels = {levels}
orientation = [0.8660254, 0.0, 0.5]
"""


def run_text(particles, strain=1.0, *, kind="overdamped", engine="openmm", platform="Reference",
             integrator=None) -> str:
    """A scenario of ``particles`` (TOML after the header) sheared to ``strain`` at dt 1e-3,
    frames every 0.1 strain, checkpoints every 0.5; ``kind`` "inertial" gives the subunits mass 0.2."""
    mass = "subunit_mass = 0.2\n" if kind == "inertial" else ""
    engine_keys = f'name = "{engine}"\nplatform = "{platform}"\n'
    if integrator is not None:
        engine_keys += f'integrator = "{integrator}"\n'
    return (f'\n[fluid]\nviscosity = 5.0\n[flow]\nkind = "shear"\n[integrator]\nkind = "{kind}"\n{mass}dt = 1e-3\n'
            f'strain = {strain}\n[output]\ninterval = 0.1\ncheckpoint_interval = 0.5\n[engine]\n{engine_keys}'
            + particles)


def rod_text(strain=1.0, levels=3, **kw) -> str:
    """:func:`run_text` of one square rod of ``levels`` levels tilted 30 degrees from the vorticity axis."""
    return run_text(ROD.format(levels=levels), strain, **kw)
