"""Validation against thesis section 5.3.1: the 22 square rods of Table 5.2 in simple shear.

Reproduces Figs. 5.9, 5.10 and 5.12 for the series *without* long-range hydrodynamic interaction
(the thesis's open circles): the core engine has no Oseen wake. All 22 rods (levels 2..180, square
section with corners (+-3, +-3), level height 6, E = G = 8000, m = 0.1, eta = 5) run side by side
in one ensemble FibreSimulation, shear rate 1, each started in the xz plane 60 degrees from z
towards x. The rods do not interact, and their centroids sit at y = 0 on the z axis, where the
shear flow is zero, so placing them apart along z changes nothing in their dynamics.

Per rod we measure the Jeffery period (analysis.orbit_period), the number of spins about the rod
axis per orbit (analysis.spins_per_orbit, the quantity of eqs. 5.18-5.20), the orbit constant C
(eq. 2.4) and Re_max, and compare with

* the exact rigid free-draining period, Jeffery's formula (eq. 5.17) at the exact
  equivalent-ellipsoid aspect ratio Species.effective_aspect_ratio (cross-checked for two rods by
  integrating the rigid-body torque balance, theory.integrate_rigid_free_draining);
* eq. 5.17 with the equal-area aspect ratio corrected by lambda_corr = 0.7 and 0.7124;
* eqs. 5.18-5.20 with a_e = 0.7124 a_r and with the free-draining a_e.

The Fig. 5.10 exercise is repeated: the lambda_corr that best fits our periods with eq. 5.17,
excluding the 140 and 180 level rods as the thesis does.

Outputs: docs/figures/fig5_9_period_vs_aspect.png, fig5_12_spins.png, fig5_10_lambda_fit.png,
docs/validation/rods.json and rods.md. The raw time series are cached (``--cache``), so the
analysis can be redone without the simulation (``--analyse-only``).

Run from the repository root::

    PYTHONPATH=. nice python3 scripts/validate_rods.py
"""

from __future__ import annotations

import argparse
import json
import math
import os
import platform as _platform
import sys
import time
from pathlib import Path

import numpy as np
from scipy.optimize import brentq, minimize_scalar

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

import matplotlib  # noqa: E402

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import openmm  # noqa: E402

from openmm_fibre.analysis.orientation import (  # noqa: E402
    THESIS_REYNOLDS_FACTOR, axial_spin_angle, orbit_constant, orbit_period, orientation_vector,
    spins_per_orbit, subunit_reynolds)
from openmm_fibre.particles.builders import BUILDERS  # noqa: E402
from openmm_fibre.flows.linear import SimpleShear  # noqa: E402
from openmm_fibre.engines.simulation import FibreSimulation  # noqa: E402
from openmm_fibre.engines.stability import stable_time_step  # noqa: E402
from openmm_fibre.analysis import theory  # noqa: E402

# ---------------------------------------------------------------------------- the thesis set-up
#: Levels of the 22 rods and Table 5.2's aspect ratio and Re_max for each.
TABLE_5_2 = {
    2: (1.8, 0.0095), 3: (2.6, 0.0143), 4: (3.5, 0.0191), 5: (4.4, 0.0239), 6: (5.3, 0.0286),
    7: (6.2, 0.0334), 8: (7.1, 0.0382), 9: (8.0, 0.0430), 10: (8.9, 0.0477), 12: (10.6, 0.0573),
    14: (12.4, 0.0668), 16: (14.2, 0.0764), 18: (16.0, 0.0859), 20: (17.7, 0.0955),
    25: (22.1, 0.1194), 30: (26.6, 0.1432), 35: (31.0, 0.1671), 40: (35.4, 0.1910),
    70: (62.0, 0.3342), 100: (88.6, 0.4775), 140: (124.1, 0.6685), 180: (159.5, 0.8594),
}
LEVELS = tuple(TABLE_5_2)
SIDE, LEVEL_HEIGHT = 6.0, 6.0
E_SIM = G_SIM = 8000.0
MASS, VISCOSITY, RATE = 0.1, 5.0, 1.0
START = np.array([math.sin(math.pi / 3), 0.0, math.cos(math.pi / 3)])  # 60 deg from z towards x
EXCLUDED_FROM_FIT = (140, 180)  # "diverge excessively" in Fig. 5.9; omitted in Fig. 5.10
WAKE_FACTOR = 1.151  # thesis: periods with the Oseen wake are on average 15.1 % longer
C_THESIS = 0.08  # the thesis's nominal C_initial for every rod (see analysis.orbit_constant)
DEFORMED_RMSD = 1.0  # a rod whose shape leaves a rigid rotation of its start by > 1 radius RMS

DOCS = ROOT / "docs"
COMMAND = "PYTHONPATH=. nice python3 scripts/validate_rods.py"


def build_rods():
    """The 22 rods, oriented at START, centroids on the z axis with gaps between them."""
    rods, z = [], 0.0
    for lv in LEVELS:
        rod = BUILDERS["square_rod"](levels=lv, side=SIDE, level_height=LEVEL_HEIGHT, E=E_SIM,
                                     G=G_SIM, mass=MASS).oriented(START)
        half = 0.5 * lv * LEVEL_HEIGHT
        rods.append(rod.centred_at([0.0, 0.0, z + half]))
        z += 2.0 * half + 20.0
    return rods


def orientation_kind(rod):
    """The cube (2 levels) has an isotropic gyration tensor: its principal axis is set by tiny
    elastic strains, not by the body, so use its body-fixed reference pair instead."""
    w = np.linalg.eigvalsh(rod.gyration_tensor)
    return "end_to_end" if w[2] - w[1] < 1e-2 * w[2] else rod.orientation_kind


def free_draining_aspect(levels):
    """Exact free-draining equivalent aspect ratio of a square rod, continuous in ``levels``:
    sqrt(S_par / S_perp), S_par = h^2 (n^2 - 1) / 12, S_perp = side^2 / 4."""
    n = np.asarray(levels, float)
    return LEVEL_HEIGHT * np.sqrt((n * n - 1.0) / 12.0) / (SIDE / 2.0)


# ---------------------------------------------------------------------------- simulation
def choose_engine(rods, dt, candidates):
    """Time ~0.5 s of each candidate (after a short warm-up) and return the fastest."""
    best, rates = None, {}
    for engine, plat in candidates:
        sim = FibreSimulation(rods, SimpleShear(RATE), VISCOSITY, dt, "exponential", engine=engine,
                              platform=plat, check_stability=False)
        sim.step(10)
        n, t = 20, 0.0
        while t < 0.5:
            n *= 2
            t0 = time.perf_counter()
            sim.step(n)
            t = time.perf_counter() - t0
        rates[f"{engine}/{plat}"] = n / t
        print(f"  {engine:9s} {plat:9s} {n / t:8.0f} steps/s", flush=True)
        if best is None or n / t > best[2]:
            best = (engine, plat, n / t)
    return best[0], best[1], rates


def simulate(rods, dt, strain, interval, engine, plat):
    """Run the ensemble; return per-frame orientation, tracer offset, max speed, bond strain and
    deviation from the rigid shape of every rod."""
    sim = FibreSimulation(rods, SimpleShear(RATE), VISCOSITY, dt, "exponential", engine=engine,
                          platform=plat)
    lay = sim.layout
    off = lay["offsets"]
    kinds = [orientation_kind(r) for r in rods]
    bi, bj = lay["bonds"].T
    r0 = lay["rest_lengths"]
    bond_owner = lay["particle_of"][bi]
    shapes0 = [r.positions - r.centroid for r in rods]
    every = int(round(interval / dt))
    n_frames = int(math.ceil(strain / (every * dt)))
    nr = len(rods)
    S = np.zeros(n_frames + 1)
    P = np.zeros((n_frames + 1, nr, 3))
    tracer = np.zeros((n_frames + 1, nr, 3))
    vmax = np.zeros((n_frames + 1, nr))
    bond_strain = np.zeros((n_frames + 1, nr))
    rmsd = np.zeros((n_frames + 1, nr))

    def record(f):
        x, v = sim.state()
        S[f] = sim.strain
        speed = np.linalg.norm(v, axis=1)
        for k, rod in enumerate(rods):
            xs = x[off[k]:off[k + 1]]
            P[f, k] = orientation_vector(xs, kinds[k], rod.orientation_ref)
            c = xs.mean(axis=0)
            tracer[f, k] = xs[0] - c
            vmax[f, k] = speed[off[k]:off[k + 1]].max()
            rmsd[f, k] = rigid_shape_deviation(shapes0[k], xs)
        bs = np.abs(np.linalg.norm(x[bj] - x[bi], axis=1) - r0) / r0
        m = np.zeros(nr)
        np.maximum.at(m, bond_owner, bs)
        bond_strain[f] = m

    record(0)
    t0 = time.perf_counter()
    next_report = 0.05
    for f in range(1, n_frames + 1):
        sim.step(every)
        record(f)
        frac = f / n_frames
        if frac >= next_report - 1e-12 or f == n_frames:
            el = time.perf_counter() - t0
            print(f"  strain {S[f]:8.1f} / {S[-1] if f == n_frames else n_frames * every * dt:.1f}"
                  f" ({100 * frac:3.0f}%)  elapsed {el:7.1f} s  {f * every / el:6.0f} steps/s"
                  f"  ETA {el * (1 - frac) / frac:6.0f} s", flush=True)
            while next_report <= frac + 1e-12:
                next_report += 0.05
    wall = time.perf_counter() - t0
    return dict(strain=S, P=P, tracer=tracer, vmax=vmax, bond_strain=bond_strain, rmsd=rmsd,
                wall=wall, steps=n_frames * every)


# ---------------------------------------------------------------------------- analysis
def rigid_shape_deviation(shape0, x):
    """RMS distance (radii) between x and the best rigid rotation of shape0 (Kabsch)."""
    y = x - x.mean(axis=0)
    U, _, Vt = np.linalg.svd(shape0.T @ y)
    d = np.sign(np.linalg.det(U @ Vt))
    R = U @ np.diag([1.0, 1.0, d]) @ Vt
    return float(np.sqrt(np.mean(np.sum((shape0 @ R - y) ** 2, axis=1))))


def rigid_cross_check(rod, periods=2.3, dt_out=0.05):
    """Period and spins of the exact rigid free-draining orbit of ``rod`` (ODE for R(t))."""
    ae = rod.effective_aspect_ratio
    strain = periods * theory.jeffery_period(ae, RATE)
    r_rel = rod.positions - rod.centroid
    t, R = theory.integrate_rigid_free_draining(r_rel, SimpleShear(RATE).gradient, strain,
                                                t_eval=np.arange(0.0, strain, dt_out))
    kind = orientation_kind(rod)
    P = np.array([orientation_vector(r_rel @ Rk.T, kind, rod.orientation_ref) for Rk in R])
    tr = np.array([r_rel[0] @ Rk.T for Rk in R])
    return dict(levels=int(rod.metadata["arguments"]["levels"]), period=orbit_period(t, P).period,
                spins=spins_per_orbit(t, P, tr), jeffery_period_fd=theory.jeffery_period(ae, RATE),
                spins_theory_fd=spins_theory(ae, orbit_constant(P[0], ae)))


def spins_theory(ae, C):
    # The cube (a_e = 1) is the limit a_e -> 1 of eqs. 5.18-5.20: n = 1 / sqrt(1 + C^2).
    return float(theory.spins_per_orbit(max(ae, 1.0 + 1e-9), C))


def single_rod_run(levels, E, scheme, strain, dt=None, interval=0.25):
    """One rod of the set-up with moduli E = G, alone: orientation, tracer, rigid-shape deviation."""
    rod = BUILDERS["square_rod"](levels=levels, side=SIDE, level_height=LEVEL_HEIGHT, E=E, G=E,
                                 mass=MASS).oriented(START)
    if dt is None:
        half = 0.5 * stable_time_step([rod], VISCOSITY, scheme, RATE)[0]
        dt = float(f"{half:.1g}") if float(f"{half:.1g}") <= half else float(f"{half:.2g}")
    sim = FibreSimulation([rod], SimpleShear(RATE), VISCOSITY, dt, scheme, engine="reference")
    shape0 = rod.positions - rod.centroid
    every = int(round(interval / dt))
    S, P, tr, dev = [0.0], [rod.orientation()], [shape0[0]], [0.0]
    while sim.strain < strain - 1e-9:
        sim.step(every)
        x, _ = sim.state()
        S.append(sim.strain)
        P.append(orientation_vector(x, orientation_kind(rod), rod.orientation_ref))
        tr.append(x[0] - x.mean(axis=0))
        dev.append(rigid_shape_deviation(shape0, x))
    return rod, dt, np.array(S), np.array(P), np.array(tr), np.array(dev)


def side_checks():
    """Two small runs that say why the ensemble deviates from the rigid free-draining orbit.

    * stiffness: the 40-level rod with 10x stiffer bonds (E = G = 80000), 1.6 periods;
    * orbit drift: the 5-level rod over 150 strain, inertial vs overdamped (inertia) and
      E = 8000 vs 80000 (flexibility).
    """
    out = {}
    t0 = time.perf_counter()
    rod, dt, S, P, tr, dev = single_rod_run(40, 10 * E_SIM, "exponential",
                                            1.6 * theory.jeffery_period(free_draining_aspect(40), RATE))
    ae = rod.effective_aspect_ratio
    C = orbit_constant(P, ae)
    out["stiff_40_levels"] = dict(
        levels=40, E=10 * E_SIM, dt=dt, strain=float(S[-1]), period=orbit_period(S, P).period,
        period_free_draining=theory.jeffery_period(ae, RATE), spins=spins_per_orbit(S, P, tr),
        spins_theory_free_draining=spins_theory(ae, float(C[0])), max_rigid_rmsd=float(dev.max()),
        C_initial=float(C[0]), C_final=float(C[-1]))
    print(f"  stiff 40-level rod done ({time.perf_counter() - t0:.0f} s)", flush=True)
    drift = []
    for scheme, E in (("exponential", E_SIM), ("overdamped", E_SIM), ("exponential", 10 * E_SIM),
                      ("overdamped", 10 * E_SIM)):
        rod, dt, S, P, tr, dev = single_rod_run(5, E, scheme, 150.0)
        C = orbit_constant(P, rod.effective_aspect_ratio)
        drift.append(dict(levels=5, scheme=scheme, E=E, dt=dt, strain=float(S[-1]), C_initial=float(C[0]),
                          C_final=float(C[-1]), C_rel_change=float(C[-1] / C[0] - 1.0),
                          max_rigid_rmsd=float(dev.max())))
    out["drift_5_levels"] = drift
    print(f"  side checks done ({time.perf_counter() - t0:.0f} s)", flush=True)
    return out


def orbit_by_orbit(S, P, tracer, ae):
    """Per orbit j (crossings 2j .. 2j+2 of P_y): spins measured, mean C, eq. 5.18 at that C."""
    op = orbit_period(S, P)
    psi = axial_spin_angle(P, tracer)
    C = orbit_constant(P, ae)
    tc = op.crossings
    out = []
    for j in range((len(tc) - 1) // 2):
        a, b = tc[2 * j], tc[2 * j + 2]
        n = abs(np.interp(b, S, psi) - np.interp(a, S, psi)) / (2 * np.pi)
        inside = (S >= a) & (S <= b)
        Cj = float(np.mean(C[inside]))
        out.append((float(b - a), float(n), Cj, spins_theory(ae, Cj)))
    return np.array(out).reshape(-1, 4)


def fit_lambda(ar, T):
    """lambda_corr fitting eq. 5.17 to periods T(a_r), three ways (thesis Fig. 5.10).

    * "l2_area": minimise sqrt(integral (T - T_5.17)^2 da_r), trapezoid over the data points (the
      root of the squared area difference between the curves);
    * "signed_area": the zero of integral (T - T_5.17) da_r (equal areas under both curves);
    * "log_lsq": least squares of log T (every rod weighted alike).
    """
    order = np.argsort(ar)
    ar, T = np.asarray(ar)[order], np.asarray(T)[order]

    def l2(lam):
        return float(np.sqrt(np.trapezoid((T - theory.jeffery_period(ar, RATE, lam)) ** 2, ar)))

    def signed(lam):
        return float(np.trapezoid(T - theory.jeffery_period(ar, RATE, lam), ar))

    def loglsq(lam):
        return float(np.sum(np.log(T / theory.jeffery_period(ar, RATE, lam)) ** 2))

    lo, hi = 0.2, 1.5
    # Equal areas may be out of reach (eq. 5.17 cannot go below 4 pi, the cube's period).
    root = brentq(signed, lo, hi, xtol=1e-10) if signed(lo) * signed(hi) < 0 else float("nan")
    out = dict(l2_area=minimize_scalar(l2, bounds=(lo, hi), method="bounded", options={"xatol": 1e-7}).x,
               signed_area=root,
               log_lsq=minimize_scalar(loglsq, bounds=(lo, hi), method="bounded", options={"xatol": 1e-7}).x)
    return {k: float(v) for k, v in out.items()}, l2


def analyse(rods, data):
    S, P, tr = data["strain"], data["P"], data["tracer"]
    rows = []
    for k, rod in enumerate(rods):
        lv = int(rod.metadata["arguments"]["levels"])
        ar, ae = float(rod.aspect_ratio), float(rod.effective_aspect_ratio)
        ae_j = theory.LAMBDA_JOUNG * ar
        C_fd = orbit_constant(P[:, k], ae)
        row = dict(levels=lv, n_subunits=rod.n_subunits, a_r=ar, a_r_table=TABLE_5_2[lv][0],
                   a_e_free_draining=ae, lambda_free_draining=ae / ar, a_e_joung=ae_j,
                   C_initial_free_draining=float(C_fd[0]),
                   C_initial_joung=float(orbit_constant(START, ae_j)),
                   period_free_draining=theory.jeffery_period(ae, RATE),
                   period_517_lambda_0_7=theory.jeffery_period(ar, RATE, theory.LAMBDA_TREVELYAN_MASON),
                   period_517_lambda_0_7124=theory.jeffery_period(ar, RATE, theory.LAMBDA_JOUNG),
                   spins_theory_joung=spins_theory(ae_j, orbit_constant(START, ae_j)),
                   spins_theory_free_draining=spins_theory(ae, float(C_fd[0])),
                   max_bond_strain=float(data["bond_strain"][:, k].max()),
                   max_rigid_rmsd=float(data["rmsd"][:, k].max()))
        row["deformed"] = row["max_rigid_rmsd"] > DEFORMED_RMSD
        try:
            op = orbit_period(S, P[:, k])
            orbits = orbit_by_orbit(S, P[:, k], tr[:, k], ae)
            # First orbit only: C has not drifted yet (the theory is evaluated at C_initial).
            first = S <= op.crossings[2] + 0.5 * (op.crossings[3] - op.crossings[2]) \
                if len(op.crossings) > 3 else np.ones(len(S), bool)
            row.update(period=op.period, period_first=float(op.periods[0]),
                       period_spread=float(np.ptp(op.periods)), orbits_measured=int(len(orbits)),
                       spins=spins_per_orbit(S, P[:, k], tr[:, k]),
                       spins_first_orbit=spins_per_orbit(S[first], P[first, k], tr[first, k]),
                       spins_ratio_at_orbit_C=float(np.mean(orbits[:, 1] / orbits[:, 3])),
                       C_final=float(orbits[-1, 2]), C_rel_change=float(orbits[-1, 2] / C_fd[0] - 1.0),
                       per_orbit=dict(period=orbits[:, 0].tolist(), spins=orbits[:, 1].tolist(),
                                      C_mean=orbits[:, 2].tolist(), spins_theory_at_C=orbits[:, 3].tolist()))
            row["period_vs_free_draining"] = row["period"] / row["period_free_draining"] - 1.0
            row["period_vs_517_0_7124"] = row["period"] / row["period_517_lambda_0_7124"] - 1.0
            row["spins_first_vs_free_draining"] = row["spins_first_orbit"] / row["spins_theory_free_draining"] - 1.0
        except ValueError as exc:
            row.update(period=None, period_first=None, period_spread=None, orbits_measured=0, spins=None,
                       spins_first_orbit=None, spins_ratio_at_orbit_C=None, C_final=None, C_rel_change=None,
                       error=str(exc))
        re = subunit_reynolds(float(data["vmax"][:, k].max()), MASS, 1.0, VISCOSITY)
        row.update(Re_max=re, Re_max_thesis_convention=re * THESIS_REYNOLDS_FACTOR,
                   Re_max_table_5_2=TABLE_5_2[lv][1])
        rows.append(row)
    return rows


# ---------------------------------------------------------------------------- figures
def _rod_curve():
    lv = np.geomspace(2, 200, 400)
    return lv, lv * LEVEL_HEIGHT / (2 * SIDE / math.sqrt(math.pi))


def _split(rows, key, x):
    ok = [r for r in rows if r[key] is not None and not r["deformed"]]
    bad = [r for r in rows if r[key] is not None and r["deformed"]]
    return ([x(r) for r in ok], [r[key] for r in ok]), ([x(r) for r in bad], [r[key] for r in bad])


def plot_period(rows, path):
    lv, a = _rod_curve()
    fig, ax = plt.subplots(figsize=(6.8, 5.0))
    ax.loglog(a, theory.jeffery_period(a, RATE), "k-", lw=1, label="eq. 5.17, $a_e = a_r$")
    ax.loglog(a, theory.jeffery_period(a, RATE, 0.7), "k-.", lw=1, label=r"eq. 5.17, $\lambda_{corr}$ = 0.7")
    ax.loglog(a, theory.jeffery_period(a, RATE, 0.7124), "b--", lw=1, label=r"eq. 5.17, $\lambda_{corr}$ = 0.7124")
    ax.loglog(a, theory.jeffery_period(a, RATE, 0.7124) / WAKE_FACTOR, "b:", lw=1,
              label=r"thesis $\circ$ implied: 0.7124 curve / 1.151")
    ax.loglog(a, theory.jeffery_period(free_draining_aspect(lv), RATE), "r-", lw=1.2,
              label="exact rigid free-draining")
    (xo, yo), (xb, yb) = _split(rows, "period", lambda r: r["a_r"])
    ax.loglog(xo, yo, "o", mfc="none", mec="k", ms=6, label=r"this engine, no wake ($\circ$)")
    ax.loglog(xb, yb, "s", mfc="none", mec="m", ms=6,
              label=f"this engine, deformed (RMS dev. from rigid > {DEFORMED_RMSD:g} a)")
    ax.set_xlabel("aspect ratio $a_r$ (equal-area diameter)")
    ax.set_ylabel(r"Jeffery period $T\dot\gamma$")
    ax.set_title("Fig. 5.9: orbit period of the square rods (E = G = 8000)")
    ax.legend(fontsize=7.5)
    ax.grid(True, which="both", lw=0.3)
    fig.tight_layout()
    fig.savefig(path, dpi=130)
    plt.close(fig)


def plot_spins(rows, path):
    lam = theory.LAMBDA_JOUNG
    lv, a = _rod_curve()
    ae_j = lam * a
    n_j = [spins_theory(x, math.sqrt(3.0) / x) for x in ae_j]
    n_fd = [spins_theory(x, math.sqrt(3.0) / x) for x in free_draining_aspect(lv)]
    fig, ax = plt.subplots(figsize=(6.8, 5.0))
    ax.loglog(ae_j, n_j, "k-", lw=1, label=r"eqs. 5.18-5.20, $a_e = 0.7124\,a_r$, $C_0$")
    ax.loglog(ae_j, n_fd, "r-", lw=1.2, label=r"eqs. 5.18-5.20, free-draining $a_e$, $C_0$")
    (xo, yo), (xb, yb) = _split(rows, "spins_first_orbit", lambda r: lam * r["a_r"])
    ax.loglog(xo, yo, "o", mfc="none", mec="k", ms=6, label=r"this engine, first orbit ($\circ$)")
    ax.loglog(xb, yb, "s", mfc="none", mec="m", ms=6, label="this engine, first orbit, deformed")
    (xo, yo), _ = _split(rows, "spins", lambda r: lam * r["a_r"])
    ax.loglog(xo, yo, "+", color="0.4", ms=6, label="this engine, mean over all orbits (C drifts)")
    ax.set_xlabel(r"effective aspect ratio $0.7124\,a_r$")
    ax.set_ylabel("spins per orbit $n$")
    ax.set_title("Fig. 5.12: spins about the rod axis per Jeffery orbit")
    ax.legend(fontsize=7.5)
    ax.grid(True, which="both", lw=0.3)
    fig.tight_layout()
    fig.savefig(path, dpi=130)
    plt.close(fig)


def plot_lambda(curves, path):
    lam = np.linspace(0.3, 0.85, 551)
    fig, ax = plt.subplots(figsize=(6.8, 5.0))
    tr = ax.get_xaxis_transform()
    for (label, fit, l2, style), y in zip(curves, (0.04, 0.10, 0.16)):
        vals = np.array([l2(x) for x in lam])
        ax.plot(lam, vals / vals.min(), style, lw=1.2, label=f"{label}: min at {fit['l2_area']:.4f}")
        ax.axvline(fit["l2_area"], color=style[0], lw=0.8, ls="--")
        ax.text(fit["l2_area"], y, f" {fit['l2_area']:.4f}", fontsize=8, color=style[0], transform=tr)
    ax.axvline(theory.LAMBDA_JOUNG, color="g", lw=0.8, label="thesis 0.7124")
    ax.axvline(theory.LAMBDA_TREVELYAN_MASON, color="g", lw=0.8, ls="-.", label="Trevelyan-Mason 0.7")
    ax.set_yscale("log")
    ax.set_xlabel(r"$\lambda_{corr}$")
    ax.set_ylabel(r"$\sqrt{\int (T_{sim} - T_{5.17})^2\, da_r}$ / its minimum")
    ax.set_title(r"Fig. 5.10: $\lambda_{corr}$ fitting eq. 5.17 to the measured periods")
    ax.legend(fontsize=7, loc="upper right", framealpha=0.9)
    ax.grid(True, which="both", lw=0.3)
    fig.tight_layout()
    fig.savefig(path, dpi=130)
    plt.close(fig)


# ---------------------------------------------------------------------------- report
def _f(x, fmt):
    return "-" if x is None else format(x, fmt)


def _pct(x, digits=2):
    return "-" if x is None else f"{100 * x:+.{digits}f} %"


def _levels(rs):
    return ", ".join(str(r["levels"]) for r in rs) or "none"


def write_markdown(path, meta, rows, fits, cross, side):
    rigid = [r for r in rows if r["period"] is not None and not r["deformed"]]
    deformed = [r for r in rows if r["deformed"]]
    dev_fd = np.array([r["period_vs_free_draining"] for r in rigid])
    worst_fd = rigid[int(np.argmax(np.abs(dev_fd)))]
    sfd = np.array([r["spins_first_vs_free_draining"] for r in rigid])
    worst_s = rigid[int(np.argmax(np.abs(sfd)))]
    ratio_all = np.array([r["spins_ratio_at_orbit_C"] for r in rigid])
    stiff = side["stiff_40_levels"]
    r40 = next(r for r in rows if r["levels"] == 40)
    drift = {(d["scheme"], d["E"]): d for d in side["drift_5_levels"]}
    d_base, d_od = drift[("exponential", E_SIM)], drift[("overdamped", E_SIM)]
    d_stiff, d_stiff_od = drift[("exponential", 10 * E_SIM)], drift[("overdamped", 10 * E_SIM)]
    L = []
    L.append("## Square rods in shear: Jeffery period and spin (thesis 5.3.1, Table 5.2, Figs. 5.9-5.12)\n")
    L.append("### Set-up\n")
    L.append(
        f"- The 22 rods of Table 5.2 (`square_rod`, levels {', '.join(map(str, LEVELS))}): square section, "
        f"corners (+-3, +-3), level height 6, E = G = {E_SIM:g}, subunit mass m = {MASS}, radius a = 1; "
        f"solvent viscosity eta = {VISCOSITY:g}; simple shear v = (y, 0, 0), rate {RATE:g}.")
    L.append(
        "- Every rod starts in the xz plane, 60 degrees from z towards x, P = (sin 60, 0, cos 60), with "
        "every subunit at the fluid's velocity; centroids on the z axis (rods spaced along z: they do "
        "not interact, and the flow is zero on the z axis).")
    L.append(
        f"- All 22 rods ({meta['n_subunits']} subunits) in **one** ensemble `FibreSimulation`, inertial "
        f"`exponential` scheme, dt = {meta['dt']:g} strain = {meta['dt'] / meta['stable_dt']:.2f} of the "
        f"stability limit {meta['stable_dt']:.4g} (`stable_time_step`), to strain {meta['strain']:g} "
        f"({meta['strain'] / rows[-1]['period_free_draining']:.2f} free-draining periods of the 180-level "
        f"rod); orientation and tracer subunit 0 (relative to its rod's centroid) recorded every "
        f"{meta['interval']:g} strain. The thesis quotes Re_max < 1 for all rods; we keep inertia anyway "
        "(the side check below shows it adds only a small drift of the orbit constant).")
    L.append(
        f"- Engine: `{meta['engine']}` (platform `{meta['platform']}`), the fastest in a short timing at "
        "this size: " + ", ".join(f"{k} {v:.0f} steps/s" for k, v in meta["engine_rates"].items())
        + f". Simulation wall time {meta['wall_s'] / 60:.1f} min ({meta['steps']} steps, "
        f"{meta['steps'] / meta['wall_s']:.0f} steps/s) on {meta['machine']}, OpenMM {meta['openmm']}.")
    L.append(
        "- No hydrodynamic interaction (the Oseen wake V' of eq. 5.6 is a later feature): these are the "
        "thesis's *without long-range interaction* runs, the open circles of Figs. 5.9 and 5.12.")
    L.append(
        "- a_r: the thesis's equal-area aspect ratio L / d_eq, L = 6 x levels, d_eq = 12 / sqrt(pi) (Table "
        "5.2 truncates where we round: 2.6 / 2.7 for 3 levels, 22.1 / 22.2 for 25). a_e (f-d): the exact "
        "equivalent-ellipsoid aspect ratio of a rigid free-draining cluster, sqrt(S_par / S_perp) of the "
        "gyration tensor (`Species.effective_aspect_ratio`) = sqrt((n^2 - 1) / 3) for n levels, so "
        "a_e / a_r -> 0.6515 for long rods. Eq. 5.17 at a_e (f-d) is the exact period of a perfectly "
        "rigid free-draining rod.")
    L.append(
        "- Period: `analysis.orbit_period`, the mean over all pairs of same-direction zero crossings of "
        "P_y. Spins: `analysis.spins_per_orbit`, the rotation about the rod axis (the quantity of eqs. "
        "5.18-5.20), over the first orbit (where C is still C_0) and over all orbits. C: eq. 2.4 with the "
        "aspect ratio of the theory it goes with, C_0 = sqrt(3) / a_e at the start (the thesis quotes "
        f"C_initial = {C_THESIS} for every rod, which eq. 2.4 cannot give for all; treated as nominal).")
    L.append(
        "- The 2-level rod is a cube: its gyration tensor is isotropic, so its orientation is the "
        "body-fixed vector from subunit 0 to subunit 7 (a face diagonal) rather than a principal axis; "
        "its free-draining a_e is 1 and it turns with the fluid (period 4 pi). Its eq. 5.18 value is "
        "the limit a_e -> 1, n = 1 / sqrt(1 + C^2).")
    L.append(
        f"- 'Deformed': the rod's largest RMS distance from a rigid rotation of its initial shape over "
        f"the run (Kabsch fit) exceeds {DEFORMED_RMSD:g} subunit radius. Re_max: the largest subunit "
        "speed of the run, Re = rho V a / eta with rho = m / (4/3 pi a^3); Table 5.2's values are 1/3 of "
        "that definition (`analysis.THESIS_REYNOLDS_FACTOR`).\n")

    L.append("### Periods\n")
    L.append("| levels | a_r | a_e (f-d) | orbits | T measured | first orbit | T f-d exact | measured / f-d "
             "| T 5.17, 0.7 | T 5.17, 0.7124 | max RMS dev. from rigid | max bond strain |")
    L.append("|" + "---:|" * 12)
    for r in rows:
        flag = " (deformed)" if r["deformed"] else ""
        L.append(
            f"| {r['levels']}{flag} | {r['a_r']:.1f} | {r['a_e_free_draining']:.2f} | {r['orbits_measured']} "
            f"| {_f(r['period'], '.2f')} | {_f(r['period_first'], '.2f')} | {r['period_free_draining']:.2f} "
            f"| {_pct(r.get('period_vs_free_draining'))} | {r['period_517_lambda_0_7']:.2f} "
            f"| {r['period_517_lambda_0_7124']:.2f} | {r['max_rigid_rmsd']:.3g} | {r['max_bond_strain']:.2g} |")
    L.append("")
    L.append("### Spins and orbit constant\n")
    L.append("| levels | C_0 (f-d) | C at last orbit | n first orbit | n 5.18, f-d a_e, C_0 | first / theory "
             "| n all orbits | all orbits / 5.18 at each orbit's C | n 5.18, 0.7124 a_r |")
    L.append("|" + "---:|" * 9)
    for r in rows:
        flag = " (deformed)" if r["deformed"] else ""
        L.append(
            f"| {r['levels']}{flag} | {r['C_initial_free_draining']:.4f} | {_f(r['C_final'], '.4f')} "
            f"| {_f(r['spins_first_orbit'], '.3f')} | {r['spins_theory_free_draining']:.3f} "
            f"| {_pct(r.get('spins_first_vs_free_draining'))} | {_f(r['spins'], '.3f')} "
            f"| {_f(r['spins_ratio_at_orbit_C'], '.4f')} | {r['spins_theory_joung']:.3f} |")
    L.append("")
    L.append("### Reynolds numbers\n")
    L.append("| levels | Re_max ours | ours / 3 (thesis convention) | Table 5.2 |")
    L.append("|---:|---:|---:|---:|")
    for r in rows:
        L.append(f"| {r['levels']} | {r['Re_max']:.4f} | {r['Re_max_thesis_convention']:.4f} "
                 f"| {r['Re_max_table_5_2']:.4f} |")
    L.append("")
    L.append(
        "Table 5.2 estimates the tip speed as (shear rate) x L/2, a rod tumbling in the shear plane. "
        "Started at 60 degrees from z, these rods are on orbits of small C that pass the gradient "
        "direction close to the vorticity axis, so their fastest subunits are slower and our values "
        "(thesis convention) are lower than the table's, the more so the longer the rod; all are far "
        "below 1.\n")

    L.append("### Summary\n")
    L.append(
        f"- **Rods that stay rigid** (levels {_levels(rigid)}): the measured period matches the exact rigid "
        f"free-draining orbit, mean {_pct(dev_fd.mean(), 3)}, largest {_pct(dev_fd[np.argmax(np.abs(dev_fd))], 3)} "
        f"({worst_fd['levels']} levels). First-orbit spins match eq. 5.18 at the free-draining a_e and C_0 "
        f"within {100 * np.abs(sfd).max():.2f} % ({worst_s['levels']} levels), the shortfall being the drift of "
        f"C within that first orbit; evaluated at each orbit's own mean C, measured / eq. 5.18 is "
        f"{ratio_all.min():.4f} .. {ratio_all.max():.4f} over all orbits.")
    for c in cross:
        L.append(
            f"- Cross-check, {c['levels']} levels: the rigid-body torque balance integrated directly "
            f"(`theory.integrate_rigid_free_draining`) gives T = {c['period']:.4f} (eq. 5.17 at a_e: "
            f"{c['jeffery_period_fd']:.4f}) and n = {c['spins']:.4f} (eq. 5.18 at a_e: "
            f"{c['spins_theory_fd']:.4f}); the ensemble run gave T = {_f(c['simulated_period'], '.4f')}, "
            f"first-orbit n = {_f(c['simulated_spins_first'], '.4f')}.")
    mild = [r for r in deformed if r["period"] is not None and abs(r["period_vs_free_draining"]) < 0.05]
    spin_bad = [r for r in deformed if r["spins_first_orbit"] is not None
                and abs(r["spins_first_vs_free_draining"]) > 0.05]
    L.append(
        f"- **Deformed rods** (levels {_levels(deformed)}): with E = G = {E_SIM:g} and eta = {VISCOSITY:g} the "
        "longer free-draining rods are not rigid; the largest RMS deviations from the rigid shape reach "
        "tens of radii and the rods bend (inspected separately, outside this script: the level centroids "
        "of the 40-level rod bow out, mostly in the plane of P and the vorticity axis, roughly "
        "exponentially over the first 20 strain). The likely mechanism is "
        "buckling: in the half of each orbit where the rod turns into the compressional quadrant "
        "(P_x P_y < 0) the axial drag compresses it with a force growing as L^2 (free-draining drag per "
        "unit length is constant), against an Euler load falling as 1/L^2. "
        f"Periods stay within 5 % of the rigid value for levels {_levels(mild)}; first-orbit spins are off "
        f"by more than 5 % for levels {_levels(spin_bad)} (a bent rod no longer spins about its axis), and "
        "the rods of 70 levels and more fold up, so their 'periods' and spins mean nothing.")
    L.append(
        f"- Stiffness side check: the 40-level rod alone with E = G = {stiff['E']:g} (10 x), dt {stiff['dt']:g}, "
        f"{stiff['strain']:.0f} strain: period {stiff['period']:.2f} against the rigid {stiff['period_free_draining']:.2f} "
        f"({_pct(stiff['period'] / stiff['period_free_draining'] - 1)}), spins {stiff['spins']:.3f} against "
        f"{stiff['spins_theory_free_draining']:.3f}, max RMS deviation {stiff['max_rigid_rmsd']:.2f} (at E = 8000 in "
        f"the ensemble: period {_f(r40['period'], '.2f')}, spins {_f(r40['spins'], '.3f')}, max RMS deviation "
        f"{r40['max_rigid_rmsd']:.1f}). The deviations of the long rods are the bonds' flexibility.")
    L.append(
        f"- **Orbit drift**: C grows (towards tumbling in the shear plane) for every rod that stays "
        f"rigid except the cube; e.g. {rows[1]['levels']} levels {rows[1]['C_initial_free_draining']:.3f} -> "
        f"{_f(rows[1]['C_final'], '.3f')}, 10 levels {rows[8]['C_initial_free_draining']:.3f} -> "
        f"{_f(rows[8]['C_final'], '.3f')} over {meta['strain']:g} strain. Side check on the 5-level rod over "
        f"{d_base['strain']:.0f} strain, change of C: E = {E_SIM:g}: {_pct(d_base['C_rel_change'])} inertial, "
        f"{_pct(d_od['C_rel_change'])} overdamped; E = {10 * E_SIM:g}: {_pct(d_stiff['C_rel_change'])} inertial, "
        f"{_pct(d_stiff_od['C_rel_change'])} overdamped. The overdamped drift falls about as 1/E: it is the "
        "elastic flexibility, as the orbit tests found for the plate; inertia (m = 0.1) adds a small part "
        f"of its own, about {_pct(0.5 * (d_base['C_rel_change'] - d_od['C_rel_change'] + d_stiff['C_rel_change'] - d_stiff_od['C_rel_change']))} "
        f"over {d_base['strain']:.0f} strain whatever E. The drift does not change the period (independent of "
        "C) but lowers the spins per orbit, which is why the all-orbit spins fall below eq. 5.18 at C_0; "
        "at each orbit's own C the theory still holds.\n")

    fit_t, fit_r, fit_rw, fit_fd = fits["thesis_selection"], fits["rigid_rods"], fits["rigid_rods_x_wake"], \
        fits["exact_free_draining"]
    L.append("### Fitted shape correction (Fig. 5.10 exercise)\n")
    L.append("lambda_corr fitting eq. 5.17 to the periods, three error measures (the thesis minimised the root "
             "of the squared area between the curves):\n")
    L.append("| periods fitted | rods | root squared area | equal areas | log least squares |")
    L.append("|---|---|---:|---:|---:|")
    L.append(f"| ours, thesis's selection | all but 140, 180 levels | **{fit_t['l2_area']:.4f}** "
             f"| {fit_t['signed_area']:.4f} | {fit_t['log_lsq']:.4f} |")
    L.append(f"| ours, rigid rods only | {_levels(fits['rigid_rods_rows'])} levels | **{fit_r['l2_area']:.4f}** "
             f"| {fit_r['signed_area']:.4f} | {fit_r['log_lsq']:.4f} |")
    L.append(f"| ours, rigid rods x 1.151 (thesis's wake effect) | same | {fit_rw['l2_area']:.4f} "
             f"| {fit_rw['signed_area']:.4f} | {fit_rw['log_lsq']:.4f} |")
    L.append(f"| exact rigid free-draining | all but 140, 180 levels | {fit_fd['l2_area']:.4f} "
             f"| {fit_fd['signed_area']:.4f} | {fit_fd['log_lsq']:.4f} |")
    L.append("| thesis (with wake) | all but 140, 180 levels | 0.7124 | | |")
    L.append("")
    L.append(
        f"With the thesis's selection our lambda_corr is {fit_t['l2_area']:.4f} (thesis 0.7124, Trevelyan and "
        "Mason 0.7): the folded 70- and 100-level rods, with far too short 'periods', dominate the area "
        f"measure. On the rods that stay rigid it is {fit_r['l2_area']:.4f}, which is what an exactly rigid "
        f"free-draining rod gives over the same rods; over all rods up to 100 levels the exact "
        f"free-draining body would give {fit_fd['l2_area']:.4f} (a_e / a_r -> 0.6515 for long rods). Scaling "
        f"our rigid-rod periods by the thesis's average wake effect (x 1.151) gives {fit_rw['l2_area']:.4f}. "
        "The thesis's own open-circle series is not tabulated: the curve 'thesis o implied' in Fig. 5.9 is "
        "the 0.7124 curve divided by 1.151.\n")
    L.append("### What needs the wake (or stiffer rods)\n")
    L.append(
        "- The thesis's filled-circle series (with the Oseen wake, eqs. 5.7-5.8) has periods on average "
        "15.1 % longer than its open circles, and lambda_corr = 0.7124 was fitted to it. Matching 0.7124 "
        "and Fig. 5.9's filled circles needs the wake; our periods compare with the open circles, and the "
        "rigid ones are the exact free-draining values.")
    L.append(
        "- The thesis found the wake improves the spin prediction at low aspect ratio (3 < a_r < 12) and "
        "raises spins per orbit roughly evenly; that also needs the wake. Without it our first-orbit spins "
        "follow eqs. 5.18-5.20 at the free-draining a_e, not at 0.7124 a_r.")
    L.append(
        "- The thesis reports no qualitative difference between its two series and deformation only for "
        f"140 and 180 levels; here every rod from {deformed[0]['levels'] if deformed else '-'} levels deforms "
        "measurably and from 70 levels folds. The wake lowers the drag per unit length of a slender rod "
        "(by a factor growing logarithmically with a_r), hence its compressive load: with the physical wake "
        "(docs/validation/wake.md) the rods of 35 and 40 levels only bend where the free-draining ones fold, "
        "but those of 70 levels and more still fold at E = 8000, so the wake alone does not explain the "
        "thesis's straight long rods; whether its no-wake rods buckled is not stated. Reproducing "
        "Fig. 5.9 beyond ~20 levels without the wake needs stiffer bonds (see the stiffness check) or "
        "the wake.\n")
    L.append("Figures: `docs/figures/fig5_9_period_vs_aspect.png`, `docs/figures/fig5_10_lambda_fit.png`, "
             "`docs/figures/fig5_12_spins.png`; raw numbers (per-orbit periods, spins and C included) "
             "`docs/validation/rods.json`.\n")
    L.append("Reproduce (about 20 min on 2 cores; `--analyse-only` redoes the analysis from the cached series):\n")
    L.append("```\n" + COMMAND + "\n```\n")
    path.write_text("\n".join(L))


# ---------------------------------------------------------------------------- main
def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--periods", type=float, default=1.75,
                    help="strain to run, in free-draining periods of the longest rod (default 1.75)")
    ap.add_argument("--interval", type=float, default=0.25, help="strain between frames (default 0.25)")
    ap.add_argument("--dt", type=float, default=None, help="strain step (default: ~half the stability limit)")
    ap.add_argument("--engine", default="auto",
                    help="auto (time the candidates), reference, or openmm:<Platform> (e.g. openmm:CPU)")
    ap.add_argument("--cache", default="/tmp/openmm_fibre_validate_rods.npz",
                    help="where the raw time series are saved (npz; side checks beside it as .side.json)")
    ap.add_argument("--analyse-only", action="store_true", help="skip the simulations, reuse --cache")
    ap.add_argument("--docs", default=str(DOCS), help="folder receiving figures/ and validation/ (default docs/)")
    args = ap.parse_args(argv)
    FIGURES, VALIDATION = Path(args.docs) / "figures", Path(args.docs) / "validation"

    rods = build_rods()
    n_sub = sum(r.n_subunits for r in rods)
    limit, _ = stable_time_step(rods, VISCOSITY, "exponential", RATE)
    if args.dt is None:
        half = 0.5 * limit
        dt = float(f"{half:.1g}") if float(f"{half:.1g}") <= half else float(f"{half:.2g}")
    else:
        dt = args.dt
    strain = math.ceil(args.periods * theory.jeffery_period(rods[-1].effective_aspect_ratio, RATE) / 10) * 10
    print(f"{len(rods)} rods, {n_sub} subunits; stability limit {limit:.4g}, dt {dt:g}; strain {strain}")

    cache = Path(args.cache)
    side_cache = cache.with_suffix(".side.json")
    if args.analyse_only:
        z = np.load(cache, allow_pickle=False)
        data = {k: z[k] for k in z.files}
        meta = json.loads(str(data.pop("meta")))
        side = json.loads(side_cache.read_text())
    else:
        if args.engine == "auto":
            print("choosing the engine:")
            # OpenCL here would be pocl on the same CPU cores (OPENMM_NOTES: for testing GPU code
            # paths, not for speed); a CUDA device, where present, is a candidate.
            cands = [("reference", "Reference"), ("openmm", "CPU"), ("openmm", "Reference")]
            if "CUDA" in [openmm.Platform.getPlatform(i).getName() for i in range(openmm.Platform.getNumPlatforms())]:
                cands.append(("openmm", "CUDA"))
            engine, plat, rates = choose_engine(rods, dt, cands)
        elif args.engine == "reference":
            engine, plat, rates = "reference", "Reference", {}
        else:
            engine, plat = args.engine.split(":")
            rates = {}
        print(f"running on {engine}/{plat}")
        data = simulate(rods, dt, strain, args.interval, engine, plat)
        cpu = next((ln.split(":", 1)[1].strip() for ln in open("/proc/cpuinfo") if ln.startswith("model name")),
                   _platform.processor())
        meta = dict(dt=dt, stable_dt=limit, strain=float(data["strain"][-1]), interval=args.interval,
                    engine=engine, platform="numpy" if engine == "reference" else plat, engine_rates=rates,
                    wall_s=float(data.pop("wall")), steps=int(data.pop("steps")), n_subunits=n_sub,
                    machine=f"{os.cpu_count()} x {cpu}", openmm=openmm.__version__)
        np.savez(cache, meta=json.dumps(meta), **data)
        print(f"simulation done in {meta['wall_s']:.0f} s; raw series in {cache}")
        print("side checks (single rods):")
        side = side_checks()
        side_cache.write_text(json.dumps(side))

    rows = analyse(rods, data)
    cross = []
    for lv in (5, 20):
        k = LEVELS.index(lv)
        c = rigid_cross_check(rods[k])
        c.update(simulated_period=rows[k]["period"], simulated_spins_first=rows[k]["spins_first_orbit"])
        cross.append(c)
    sel = [r for r in rows if r["period"] is not None and r["levels"] not in EXCLUDED_FROM_FIT]
    rig = [r for r in sel if not r["deformed"]]
    arr = lambda rs, key: np.array([r[key] for r in rs])  # noqa: E731
    fit_t, l2_t = fit_lambda(arr(sel, "a_r"), arr(sel, "period"))
    fit_r, l2_r = fit_lambda(arr(rig, "a_r"), arr(rig, "period"))
    fit_rw, l2_rw = fit_lambda(arr(rig, "a_r"), WAKE_FACTOR * arr(rig, "period"))
    fit_fd, _ = fit_lambda(arr(sel, "a_r"), arr(sel, "period_free_draining"))
    fits = dict(thesis_selection=fit_t, rigid_rods=fit_r, rigid_rods_x_wake=fit_rw, exact_free_draining=fit_fd,
                thesis=theory.LAMBDA_JOUNG, rigid_rods_rows=rig)

    FIGURES.mkdir(parents=True, exist_ok=True)
    VALIDATION.mkdir(parents=True, exist_ok=True)
    plot_period(rows, FIGURES / "fig5_9_period_vs_aspect.png")
    plot_spins(rows, FIGURES / "fig5_12_spins.png")
    plot_lambda([("ours, thesis's selection (up to 100 levels)", fit_t, l2_t, "m-"),
                 ("ours, rigid rods only", fit_r, l2_r, "k-"),
                 (r"ours, rigid rods $\times$ 1.151 (wake)", fit_rw, l2_rw, "b-")],
                FIGURES / "fig5_10_lambda_fit.png")
    fits_json = {k: v for k, v in fits.items() if k != "rigid_rods_rows"}
    fits_json["rigid_rods_levels"] = [r["levels"] for r in rig]
    out = dict(description="Thesis 5.3.1 square rods without hydrodynamic interaction (open-circle series)",
               command=COMMAND, setup=dict(levels=list(LEVELS), side=SIDE, level_height=LEVEL_HEIGHT, E=E_SIM,
                                           G=G_SIM, mass=MASS, viscosity=VISCOSITY, rate=RATE,
                                           start_orientation=START.tolist(), scheme="exponential",
                                           deformed_if_rms_deviation_above=DEFORMED_RMSD),
               run=meta, lambda_corr_fit=fits_json, excluded_from_fit=list(EXCLUDED_FROM_FIT),
               wake_factor_thesis=WAKE_FACTOR, rigid_cross_check=cross, side_checks=side, rods=rows)
    (VALIDATION / "rods.json").write_text(json.dumps(out, indent=1))
    write_markdown(VALIDATION / "rods.md", meta, rows, fits, cross, side)

    print(f"\n{'lv':>4} {'a_r':>6} {'a_e':>6} {'T':>8} {'T_fd':>8} {'T.7124':>8} {'n_1st':>7} {'n_fd':>7}"
          f" {'n.7124':>7} {'C0':>6} {'C_end':>6} {'rmsd':>6} {'Re/3':>7} {'Tab5.2':>7}")
    for r in rows:
        print(f"{r['levels']:4d} {r['a_r']:6.1f} {r['a_e_free_draining']:6.2f} {_f(r['period'], '8.2f')} "
              f"{r['period_free_draining']:8.2f} {r['period_517_lambda_0_7124']:8.2f} "
              f"{_f(r['spins_first_orbit'], '7.3f')} {r['spins_theory_free_draining']:7.3f} "
              f"{r['spins_theory_joung']:7.3f} {r['C_initial_free_draining']:6.3f} {_f(r['C_final'], '6.3f')} "
              f"{r['max_rigid_rmsd']:6.2f} {r['Re_max_thesis_convention']:7.4f} {r['Re_max_table_5_2']:7.4f}")
    print(f"lambda_corr (root squared area): thesis selection {fit_t['l2_area']:.4f}, rigid rods "
          f"{fit_r['l2_area']:.4f}, rigid x1.151 {fit_rw['l2_area']:.4f}, exact free-draining "
          f"{fit_fd['l2_area']:.4f}; thesis 0.7124")
    print(f"side checks: {json.dumps(side)}")
    print(f"wrote {VALIDATION / 'rods.md'}, rods.json and 3 figures in {FIGURES}")


if __name__ == "__main__":
    main()
