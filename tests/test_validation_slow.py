"""Long physics validations of thesis chapter 5 (run with ``pytest -m slow``).

Thresholds come from the measured numbers in docs/validation/hinch.md and plate.md (produced by
scripts/validate_hinch.py and scripts/validate_plate.py); each test says which independent result
it checks against.
"""

import math
from pathlib import Path

import numpy as np
import pytest

from openmm_fibre.analysis.orientation import orbit_constant, orientation_vector
from openmm_fibre.particles.builders import plate
from openmm_fibre.flows.linear import SimpleShear
from openmm_fibre.scenario import load_scenario
from openmm_fibre.engines.simulation import FibreSimulation
from openmm_fibre.engines.stability import stable_time_step

pytestmark = pytest.mark.slow

SYSTEMS = Path(__file__).resolve().parent.parent / "systems"
START = [math.sin(math.pi / 3), 0.0, math.cos(math.pi / 3)]  # 60 deg from z towards x


# ---------------------------------------------------------------------------- Hinch thread
def _thread_frames(particles, viscosity, dt, scheme, gammas):
    sim = FibreSimulation(particles, SimpleShear(), viscosity, dt, scheme)
    n = particles[0].n_subunits
    out = {}
    for g in gammas:
        sim.run_to(g)
        out[g] = sim.state()[0].reshape(len(particles), n, 3)
    return out


def _straightness(x):
    return np.linalg.norm(x[-1] - x[0]) / np.linalg.norm(np.diff(x, axis=0), axis=1).sum()


def _shape_difference(a, b, length):
    da, db = a - a.mean(axis=0), b - b.mean(axis=0)
    return np.sqrt(np.mean(np.sum((da - db) ** 2, axis=1))) / length


@pytest.fixture(scope="module")
def hinch():
    lo = load_scenario(SYSTEMS / "hinch_low_re.toml")
    hi = load_scenario(SYSTEMS / "hinch_high_re.toml")
    gammas = (1.0, 2.0, 6.0)
    return {
        "length": float(lo.particles[0].rest_lengths.sum()),
        "low": _thread_frames(lo.particles, lo.viscosity, lo.dt, lo.scheme, gammas),
        "high": _thread_frames(hi.particles, hi.viscosity, hi.dt, hi.scheme, gammas),
        "high_stokes": _thread_frames(hi.particles, hi.viscosity, hi.dt, "overdamped", gammas),
    }


def test_hinch_thread_straightens_and_aligns_with_the_flow(hinch):
    """Acceptance 5, first half (Fig. 5.14): the limp S-shaped thread, both facings, at both Re,
    is straight by gamma = 6 and lies along the material line that an infinitely thin straight
    thread follows (Jeffery's eq. 2.2 with lambda = 1: started along y, at atan(1/gamma) to the
    flow), as Hinch (1976) found.

    Measured: straightness 0.841 at gamma 0 and 1.0000 at gamma 6 in all four cases (0.95-0.99
    already at gamma 1); angle at gamma 6 between 8.9 and 9.9 deg against atan(1/6) = 9.46.
    Thresholds: straightness > 0.995 (a residual S of amplitude 1 radius would give about 0.99);
    angle within 2 deg of the material line."""
    line = math.degrees(math.atan(1.0 / 6.0))
    for key in ("low", "high"):
        for k in range(2):
            x = hinch[key][6.0][k]
            assert _straightness(x) > 0.995, (key, k)
            e = x[-1] - x[0]
            angle = math.degrees(math.atan2(e[1] * np.sign(e[0]), abs(e[0])))
            assert abs(angle - line) < 2.0, (key, k, angle)


def test_hinch_shapes_differ_between_low_and_high_re(hinch):
    """Acceptance 5, second half: at Re_max ~ 1.2 (thesis convention) the shapes at gamma 1-2
    differ visibly from the low-Re ones, as the thesis's Fig. 5.14 far right panel.

    Measured RMS subunit distance (centroids removed) / contour length 40, low vs high Re: facing
    +1: 0.011 (gamma 1), 0.077 (gamma 2); facing -1: 0.039, 0.106; the time-step error is 1e-5.
    Threshold: above 0.03 at gamma 1 or 2 for each facing (3000 x the discretisation error).
    In this model the difference comes mostly from the threads' different extensibility (E / eta
    = 500 vs 2000): the high-Re thread against its own inertialess twin (an independent,
    overdamped integration) differs by at most 0.004, which is checked too."""
    L = hinch["length"]
    for k in range(2):
        d = [_shape_difference(hinch["low"][g][k], hinch["high"][g][k], L) for g in (1.0, 2.0)]
        assert max(d) > 0.03, (k, d)
        inertia = [_shape_difference(hinch["high"][g][k], hinch["high_stokes"][g][k], L) for g in (1.0, 2.0)]
        assert max(inertia) < 0.01, (k, inertia)
        assert max(inertia) < 0.2 * max(d)


# ---------------------------------------------------------------------------- plate vs Re
def _plate_C(mass, strain, stop_below=None):
    """Orbit constant history C/C0 (eq. 2.4, free-draining effective aspect ratio) of the
    10 x 10 x 2 plate alone at eta = 1, as in systems/plate_reynolds.toml."""
    sp = plate(E=5000.0, G=5000.0, mass=mass).oriented(START)
    eta = 1.0
    limit, _ = stable_time_step([sp], eta, "exponential")
    dt = 0.1 / math.ceil(0.1 / min(1e-3, 0.5 * limit))
    sim = FibreSimulation([sp], SimpleShear(), eta, dt, "exponential")
    ar = sp.effective_aspect_ratio
    C0 = orbit_constant(sp.orientation(), ar)
    S, rel = [0.0], [1.0]
    for k in range(1, int(round(strain)) + 1):
        sim.run_to(float(k))
        x, _ = sim.state()
        S.append(sim.strain)
        rel.append(orbit_constant(orientation_vector(x, sp.orientation_kind, sp.orientation_ref), ar) / C0)
        if stop_below is not None and rel[-1] < stop_below:
            break
    return np.array(S), np.array(rel)


def test_plate_at_re_near_10_drifts_to_the_vorticity_axis_within_200_strain():
    """Acceptance 6, high Re: m = 10 at eta = 1 (nominal Re_max(thesis) = 10.7; measured 7.3,
    the plate's corners moving slower than the thesis's numbers imply) loses its Jeffery orbit:
    C -> 0, the normal along the vorticity axis, as the thesis reports for Re_max >= 6.4 and as
    particle-inertia theory predicts (drift towards rotation about the axis of largest moment of
    inertia, the plate's normal). The inertialess plate keeps C (0.977 of it after 200 strain),
    and the exact rigid free-draining orbit conserves it. Measured: C/C0 < 0.1 at gamma = 17
    (6 at m = 50, 33 at m = 6). Threshold: C/C0 < 0.1 within 200 strain."""
    S, rel = _plate_C(10.0, 200.0, stop_below=0.1)
    # _plate_C stops early once C/C0 < 0.1, or runs the whole 200 strain
    assert rel[-1] < 0.1, f"C/C0 = {rel[-1]:.3f} at strain {S[-1]:.0f}"


def test_plate_at_re_near_0_01_keeps_its_orbit_over_200_strain():
    """Acceptance 6, low Re: m = 0.01 at eta = 1 (nominal Re_max(thesis) = 0.0107, measured
    0.0089) stays on its Jeffery orbit, whose orbit constant the exact rigid free-draining
    motion conserves (C/C0 = 1). What remains is a slow drift towards C = 0: elastic (the
    inertialess plate ends at C/C0 = 0.977 after 200 strain; rate ~ 1/E) plus a little inertia.
    Measured: C/C0 = 0.991, 0.983, 0.964 at gamma 50, 100, 200. Threshold: |C/C0 - 1| < 0.1 at
    every strain up to 200, three times the measured drift and below the 0.17 measured at ten
    times the Reynolds number (m = 0.1), so the test tells the two apart."""
    S, rel = _plate_C(0.01, 200.0)
    assert S[-1] == pytest.approx(200.0, abs=1e-6)
    assert np.abs(rel - 1.0).max() < 0.1
    assert rel[-1] < 1.0  # it does drift, slowly, towards C = 0 (flexibility and a little inertia)
