"""The LAMMPS peer of scripts/benchmark_lammps.py (scripts/lammps_peer.py) runs the package's
physics: its bonded forces equal the package's conservative forces, and its overdamped and
exponential runs follow the NumPy engine's trajectories to rounding. Skipped where LAMMPS does not
load (the benchmark extra, ``pip install "lammps[mpi]"``, is not part of the test extras)."""

import sys
from pathlib import Path

import numpy as np
import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "scripts"))

import lammps_peer  # noqa: E402

_, WHY = lammps_peer.load_lammps()
pytestmark = pytest.mark.skipif(WHY is not None, reason=f"LAMMPS not available: {WHY}")

from openmm_fibre.engines.reference.engine import _ForceField  # noqa: E402
from openmm_fibre.engines.simulation import FibreSimulation  # noqa: E402
from openmm_fibre.flows.linear import SimpleShear  # noqa: E402
from openmm_fibre.particles import builders  # noqa: E402
from openmm_fibre.particles.layout import SubunitLayout  # noqa: E402

START = np.array([np.sin(np.pi / 3), 0.0, np.cos(np.pi / 3)])


def _sets():
    return {
        "square rod (bonds only)": [builders.square_rod(levels=5, E=8000.0, G=8000.0, mass=0.1).oriented(START)],
        "straight chain (angle_style cosine)": [builders.chain(n=8, E=5000.0, mass=0.5).oriented(START)],
        "arc (angle_style harmonic)": [builders.chain(n=8, E=5000.0, shape="arc", curvature_deg=20.0, mass=0.5)],
        "both (angle_style hybrid)": [
            builders.chain(n=6, E=5000.0, mass=0.5).oriented(START),
            builders.chain(n=6, E=5000.0, shape="arc", curvature_deg=30.0, mass=0.5).centred_at([20.0, 0.0, 0.0])],
    }


@pytest.mark.parametrize("name", list(_sets()))
def test_forces_and_energy_equal_the_package(name):
    layout = SubunitLayout.from_particles(_sets()[name])
    x = layout.positions + 0.05 * np.random.default_rng(3).standard_normal(layout.positions.shape)
    ff = _ForceField(layout.n_subunits, layout.bonds, layout.rest_lengths, layout.k_bond, layout.angles,
                     layout.rest_angles, layout.k_angle)
    peer = lammps_peer.LammpsPeer(layout, SimpleShear(), 5.0, 1e-3, None)
    try:
        peer.set_positions(x)
        f = ff.forces(x)
        np.testing.assert_allclose(peer.forces(), f, rtol=0, atol=1e-12 * np.abs(f).max())
        assert peer.energy() == pytest.approx(ff.energy(x), rel=1e-12)
    finally:
        peer.close()


@pytest.mark.parametrize("scheme", ["overdamped", "exponential"])
@pytest.mark.parametrize("name", ["square rod (bonds only)", "both (angle_style hybrid)"])
def test_trajectory_follows_the_numpy_engine(name, scheme):
    parts = _sets()[name]
    layout = SubunitLayout.from_particles(parts)
    sim = FibreSimulation(parts, SimpleShear(), 5.0, 1e-3, scheme, engine="reference", check_stability=False)
    peer = lammps_peer.LammpsPeer(layout, SimpleShear(), 5.0, 1e-3, scheme)
    try:
        frames = peer.trajectory(600, 200)
        for k in range(1, 4):
            sim.step(200)
            x = sim.state()[0]
            moved = np.abs(x - layout.positions).max()
            assert moved > 0.1
            np.testing.assert_allclose(frames[k], x, rtol=0, atol=1e-11 * max(1.0, np.abs(x).max()))
    finally:
        peer.close()


def test_two_openmp_threads_give_the_same_forces():
    layout = SubunitLayout.from_particles(_sets()["both (angle_style hybrid)"])
    x = layout.positions + 0.05 * np.random.default_rng(4).standard_normal(layout.positions.shape)
    one = lammps_peer.LammpsPeer(layout, SimpleShear(), 5.0, 1e-3, None)
    two = lammps_peer.LammpsPeer(layout, SimpleShear(), 5.0, 1e-3, None, threads=2)
    try:
        one.set_positions(x)
        two.set_positions(x)
        np.testing.assert_allclose(two.forces(), one.forces(), rtol=0, atol=1e-12 * np.abs(one.forces()).max())
    finally:
        one.close()
        two.close()
