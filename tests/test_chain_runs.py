"""The chain method through scenarios and the CLI: a run's rheology against an independent
Jeffery integration (AC3), the fluid's forces and stresslet of a lone rigid fibre against its
known motion (acceptance 4), and bad input for the new keys (acceptance 6)."""

import subprocess
import sys

import h5py
import numpy as np
import pytest

from openmm_fibre.analysis.rheology import tif_coefficient, volume_fraction
from openmm_fibre.analysis.theory import integrate_jeffery
from openmm_fibre.chain.engine import ChainEngine
from openmm_fibre.chain.geometry import ChainFibre, straight_offsets
from openmm_fibre.flows.linear import SimpleShear
from openmm_fibre.runner import run_scenario
from openmm_fibre.scenario import parse_scenario

AR = 16.9

SCENARIO = """
[fluid]
viscosity = 1.0
[flow]
kind = "shear"
[integrator]
kind = "overdamped"
dt = 0.01
strain = 4.0
[output]
interval = 0.5
[method]
kind = "chain"
{method}
[engine]
name = "reference"
[cell]
size = [33.8, 33.8, 33.8]
[suspension]
species = "chain"
n = 16
count = 16
seed = 3
"""


def test_non_interacting_suspension_viscosity_is_tif_of_per_fibre_jeffery(tmp_path):
    """AC3: eta_r(gamma) = 1 + 2 f(phi) <P_x^2 P_y^2>(gamma) in observables.h5 matches an
    independent per-fibre integration of eq. 2.2 from the same initial P (second-order step
    error at dt 0.01), with phi = 0.00173564 NF."""
    sc = parse_scenario(SCENARIO.format(method=""))
    run_scenario(sc, tmp_path / "run", progress=False, plots=False, formats=())
    with h5py.File(tmp_path / "run" / "observables.h5") as f:
        strain, P, eta = f["strain"][:], f["orientation"][:], f["viscosity"][:, 0]
    phi = volume_fraction(16, 16, 1.0, 33.8)
    assert phi == pytest.approx(0.00173564 * 16, rel=1e-5)
    two_f = 2 * tif_coefficient(phi, AR)
    ref = np.empty_like(P)
    for k in range(16):
        ref[:, k] = integrate_jeffery(P[0, k], strain[-1], SimpleShear().unit_gradient, AR, t_eval=strain)[1]
    expected = 1 + two_f * np.mean(ref[..., 0] ** 2 * ref[..., 1] ** 2, axis=1)
    assert np.abs(eta - expected).max() < 1e-5
    # P is the chord: sign-free against the reference.
    assert np.abs(np.abs(np.einsum("tki,tki->tk", P, ref)) - 1).max() < 1e-8


def test_lone_rigid_fibre_fluid_forces_and_stresslet_from_its_known_motion():
    """Acceptance 4: a lone rigid fibre turning by Jeffery in shear. The fluid's force on each
    bead is -zeta (w_J x R - K.R) (the centre moves with the flow), computed here from the
    orientation alone. The engine's forces are those of the last step's mean velocity at its
    midpoint, so they are compared with the mean of the exact forces at the step's two ends
    (agreement O(dt^2)); the stresslet sum R F then against its closed form
    zeta sum s^2 sym((K - [w_J]x) P P)."""
    dt = 0.005
    P0 = np.array([[0.3, 0.8, 0.52]])
    e = ChainEngine(ChainFibre(), [[0, 0, 0]], P0, SimpleShear(), 1.0, dt)
    K = SimpleShear().unit_gradient
    r2 = AR**2
    zeta = 6 * np.pi

    def exact():
        x = e.state()[0]
        P = e.orientations[0]
        wJ = np.cross(P, (r2 / (r2 + 1)) * K @ P - (1 / (r2 + 1)) * K.T @ P)
        R = x - x.mean(axis=0)
        return P, R, wJ, -zeta * (np.cross(wJ, R) - R @ K.T)

    e.step(99)
    F0 = exact()[3]
    e.step(1)
    P, R, wJ, F1 = exact()
    F = e.fluid_forces()
    assert np.abs(F - 0.5 * (F0 + F1)).max() < 1e-4 * np.abs(F1).max()
    S = np.einsum("ni,nj->ij", R, F)
    S1 = np.einsum("ni,nj->ij", R, F1)
    assert np.abs(S - S1).max() < 5e-3 * np.abs(S1).max()
    # The fibre turns more slowly than affinely (lambda < 1): the fluid keeps a torque on it.
    assert np.linalg.norm(np.cross(R, F).sum(axis=0)) > 0
    s2 = np.sum(straight_offsets(16, 2.0) ** 2)
    A = K - np.array([[0, -wJ[2], wJ[1]], [wJ[2], 0, -wJ[0]], [-wJ[1], wJ[0], 0]])
    M = zeta * s2 * np.outer(A @ P, P).T
    assert np.allclose(S1, M, rtol=0, atol=1e-9 * np.abs(M).max())


@pytest.mark.parametrize("extra, suspension, message", [
    ("mode = \"fast\"", "", "[method] mode"),
    ("aspect_ratio = 0.5", "", "[method] aspect_ratio"),
    ("rotations = \"euler\"", "", "[method] rotations: unknown key"),
    ("", "n = 1", "n=1 is invalid; n must be an integer in 2"),
    ("", "shape = \"arc\"\ncurvature_deg = -3.0", "curvature_deg must be a finite number >= 0"),
    ("G = 1e9", "", "[method] G"),
    ("hard_core_solve = \"nearest\"", "", "[method] hard_core_solve: must be one of 'contacts', 'push'"),
])
def test_bad_chain_keys_give_one_line_and_exit_2(tmp_path, extra, suspension, message):
    # A [suspension] key replaces the scenario's own value (n = 16) rather than repeating it.
    text = SCENARIO.format(method=extra)
    if suspension.startswith("n = "):
        text = text.replace("n = 16", suspension)
    else:
        text += suspension + "\n"
    path = tmp_path / "bad.toml"
    path.write_text(text)
    r = subprocess.run([sys.executable, "-m", "openmm_fibre.cli", "run", str(path), "--output", str(tmp_path / "o")],
                       capture_output=True, text=True)
    assert r.returncode == 2, r.stderr
    lines = [l for l in r.stderr.strip().splitlines() if l.strip()]
    assert len(lines) == 1 and message in lines[0], r.stderr
    assert not (tmp_path / "o").exists()


def test_chain_keys_without_the_chain_method_are_refused():
    with pytest.raises(Exception, match=r"\[method\] mode: is a key of the chain method"):
        parse_scenario(SCENARIO.replace('kind = "chain"', 'kind = "subunit"').format(method="mode = \"thesis\""))


def test_chain_method_on_a_gpu_platform_is_refused_by_the_table():
    with pytest.raises(Exception, match="chain-reference-cpu"):
        parse_scenario(SCENARIO.format(method="").replace('name = "reference"', 'name = "openmm"\nplatform = "OpenCL"'))


def test_chain_scenario_on_the_openmm_engine_matches_the_numpy_engine(tmp_path):
    """The same scenario (AC3's non-interacting suspension) through both engines: the frames'
    orientations in observables.h5 agree to round-off (the compiled step is a port)."""
    pytest.importorskip("openmm_fibre_plugin")
    out = {}
    for name in ("reference", "openmm"):
        text = SCENARIO.format(method="").replace('name = "reference"', f'name = "{name}"').replace("strain = 4.0",
                                                                                                  "strain = 1.0")
        run_scenario(parse_scenario(text), tmp_path / name, progress=False, plots=False, formats=())
        with h5py.File(tmp_path / name / "observables.h5") as f:
            out[name] = f["orientation"][:]
    assert np.abs(out["openmm"] - out["reference"]).max() < 1e-12
