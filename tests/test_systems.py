"""Every scenario in systems/ loads, builds and steps; the file-species torus is the thesis's.

These are the shipped examples of thesis chapter 5, so a broken key, a time step above the
stability limit or a moved particle file must fail here rather than in a user's hour-long run.
"""

import re
from pathlib import Path

import numpy as np
import pytest

from openmm_fibre.analysis.orientation import orientation_vector
from openmm_fibre.particles.builders import torus
from openmm_fibre.scenario import load_scenario
from openmm_fibre.engines.simulation import FibreSimulation

SYSTEMS = Path(__file__).resolve().parent.parent / "systems"
FILES = sorted(SYSTEMS.glob("*.toml"))
START = np.array([np.sin(np.pi / 3), 0.0, np.cos(np.pi / 3)])  # 60 deg from z towards x


CHAPTER_5 = ("quickstart", "rod_orbit", "plate_orbit", "plate_reynolds", "hinch_low_re", "hinch_high_re",
             "flexible_rod", "rectangle", "torus", "small_ball", "big_ball", "pompom")


def test_systems_folder_has_the_chapter_5_cases():
    assert set(CHAPTER_5) <= {p.stem for p in FILES}


@pytest.mark.parametrize("path", FILES, ids=[p.stem for p in FILES])
def test_scenario_loads_and_steps_on_the_reference_engine(path):
    sc = load_scenario(path)
    chain = sc.method is not None   # the chain method with its cell and interactions (cheap at 5 steps)
    sim = FibreSimulation(sc.particles, sc.flow, sc.viscosity, sc.dt, sc.scheme, engine="reference", method=sc.method,
                          interactions=sc.interactions if chain else None, cell=sc.cell if chain else None)
    x0, _ = sim.state()
    sim.step(5)
    x, v = sim.state()
    assert np.all(np.isfinite(x)) and np.all(np.isfinite(v))
    assert sim.strain == pytest.approx(5 * sc.dt)
    # Five small steps in a unit-rate flow move nothing by more than a few step lengths of the
    # fastest fluid velocity: a blow-up would show here first.
    # (The chain method re-enters whole fibres into the cell: compare nearest images.)
    d = sc.cell.minimum_image(x - x0, sim.engine.shear) if chain and sc.cell is not None else x - x0
    assert np.abs(d).max() < 10 * 5 * sc.dt * (1 + np.abs(x0).max())


@pytest.mark.parametrize("name", CHAPTER_5)
def test_header_says_how_to_run_it(name):
    path = SYSTEMS / f"{name}.toml"
    head = "".join(line for line in path.read_text().splitlines(True) if line.startswith("#"))
    assert f"systems/{path.name}" in head
    assert "Wall time" in head
    assert re.search(r"(Fig|Table)s?\.", head)


def test_torus_file_species_is_the_84_subunit_torus_tilted_like_the_plate():
    """The primitive-matrix path: 84 subunits read from forcefields/torus84.prim (relative to the
    scenario's folder), the builder's geometry and E = G = 2000, normal 60 degrees from z in xz."""
    sc = load_scenario(SYSTEMS / "torus.toml")
    ref = torus()
    for p in sc.particles:
        assert p.n_subunits == 84
        assert len(p.bonds) == len(ref.bonds)
        assert np.all(p.E == 2000.0) and np.all(p.G == 2000.0)
        assert np.allclose(np.sort(p.rest_lengths), np.sort(ref.rest_lengths), rtol=1e-12)
        # Section centres 0, 4 and 8 span the torus plane (the builder's "normal" reference).
        n = orientation_vector(p.positions, "normal", (0, 28, 56))
        assert np.allclose(n, START, atol=1e-6)
    assert [p.mass for p in sc.particles] == [0.0217, 0.173, 0.346, 1.73]


def test_plate_reynolds_spans_the_thesis_reynolds_range():
    """Re_max(thesis) = 0.0107 at m = 0.1, eta = 10, scaling as m / eta: 0.0011 ... 53.7."""
    sc = load_scenario(SYSTEMS / "plate_reynolds.toml")
    re_nominal = np.array([1.0743 * p.mass / sc.viscosity for p in sc.particles])
    assert re_nominal.min() == pytest.approx(0.0011, rel=0.05)
    assert re_nominal.max() == pytest.approx(53.7148, rel=1e-3)
    z = np.array([p.centroid[2] for p in sc.particles])
    assert np.all(np.diff(z) >= 30.0)  # apart along z, same shear in every z plane
    for p in sc.particles:
        assert np.allclose(p.orientation(), START, atol=1e-6)


@pytest.mark.parametrize("name", ["hinch_low_re", "hinch_high_re"])
def test_hinch_scenarios_hold_both_facings_of_the_limp_thread(name):
    sc = load_scenario(SYSTEMS / f"{name}.toml")
    assert [p.metadata["arguments"]["facing"] for p in sc.particles] == [1, -1]
    for p in sc.particles:
        assert p.n_subunits == 21 and len(p.angles) == 0 and np.all(p.G == 0.0)
        assert np.allclose(p.positions[:, 2], p.positions[0, 2])  # in a plane of constant z
    assert sc.strain == 6.0 and sc.interval <= 0.1
