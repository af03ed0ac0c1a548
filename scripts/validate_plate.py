"""The square plate's Jeffery orbit and its orbit constancy against Reynolds number.

Thesis section 5.3.3-5.3.4, Figs. 5.21 and 5.24-5.25.

(a) Orbit (Fig. 5.21): the 10 x 10 x 2 plate of systems/plate_orbit.toml (E = G = 5000, m = 0.1,
    eta = 10, normal started in the xz plane 60 degrees from z), run for three orbits and
    compared with three independent results: the exact orbit of the same subunits held perfectly
    rigid without inertia or hydrodynamic interaction (theory.integrate_rigid_free_draining),
    Jeffery's equation (2.2) with the plate's free-draining effective aspect ratio (the same
    orbit, by a different route), and Jeffery's oblate disc of a_r = 1/10, the thesis's theory
    curve. The orbit constant C (eq. 2.4, effective aspect ratio) is followed as well for an
    inertialess copy (flexibility alone) and a ten times stiffer plate (E = G = 50000).
(b) Re sweep (Figs. 5.24-5.25): the plates of systems/plate_reynolds.toml (eta = 1, subunit
    masses 0.001 ... 50, nominal Re_max(thesis) = 1.0743 m / eta = 0.0011 ... 53.7), each run
    alone with its own time step (about half its stability limit, at most 1e-3) for strain 200,
    plus an inertialess copy (the m -> 0 limit). C(gamma) in two conventions: ours, eq. 2.4 with
    the effective aspect ratio (conserved by the rigid orbit), and the thesis's, eq. 2.4 with
    a_r = 10, which gives its C_0 = 0.1732 for this start but is not conserved along an oblate
    orbit (it oscillates). dC/dgamma is the slope of a straight-line fit over 0..200.

Writes docs/figures/fig5_21_plate_orbit.png, fig5_24_plate_C_vs_strain.png,
fig5_25_plate_drift_vs_re.png and docs/validation/plate.md, plate.json.

Usage::

    PYTHONPATH=. python3 scripts/validate_plate.py
"""

from __future__ import annotations

import argparse
import json
import math
import time
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from openmm_fibre.particles.builders import BUILDERS  # noqa: E402
from openmm_fibre.analysis.orientation import (THESIS_REYNOLDS_FACTOR, orbit_constant, orbit_period,  # noqa: E402
                                   orientation_vector, subunit_reynolds)
from openmm_fibre.flows.linear import SimpleShear  # noqa: E402
from openmm_fibre.scenario import load_scenario  # noqa: E402
from openmm_fibre.engines.simulation import FibreSimulation  # noqa: E402
from openmm_fibre.engines.stability import stable_time_step  # noqa: E402
from openmm_fibre.analysis.theory import integrate_jeffery, integrate_rigid_free_draining, jeffery_period  # noqa: E402

ROOT = Path(__file__).resolve().parent.parent
SYSTEMS = ROOT / "systems"
SAMPLE = 0.1  # strain between samples
MAX_DT = 1e-3  # the top of the thesis's accuracy range 1e-4..1e-3
THESIS_AR = 0.1  # the thesis's theory disc (Fig. 5.21)
THESIS_C_AR = 10.0  # eq. 2.4 with this ratio gives the thesis's C_0 = 0.1732 (analysis.orbit_constant)
SWEEP_STRAIN = 200.0
STIFF_E = 50000.0


def time_step(particles, viscosity, scheme):
    """About half the stability limit, at most MAX_DT, and a whole fraction of SAMPLE."""
    limit, _ = stable_time_step(particles, viscosity, scheme)
    return SAMPLE / math.ceil(SAMPLE / min(MAX_DT, 0.5 * limit))


def simulate(species, viscosity, scheme, strain, dt=None):
    """One particle alone in shear: samples of strain, orientation P and the largest subunit
    speed (frame 0 included: subunits start with the fluid's velocity)."""
    dt = dt or time_step([species], viscosity, scheme)
    sim = FibreSimulation([species], SimpleShear(), viscosity, dt, scheme)
    S, P, V = [], [], []
    t0 = time.perf_counter()
    for k in range(int(round(strain / SAMPLE)) + 1):
        sim.run_to(k * SAMPLE)
        x, v = sim.state()
        S.append(sim.strain)
        P.append(orientation_vector(x, species.orientation_kind, species.orientation_ref))
        V.append(np.linalg.norm(v, axis=1).max())
    return {"strain": np.array(S), "P": np.array(P), "speed": np.array(V), "dt": dt,
            "wall": time.perf_counter() - t0}


def rigid_orbit(species, t):
    r0 = species.positions - species.centroid
    _, R = integrate_rigid_free_draining(r0, SimpleShear().gradient, float(t[-1]), t_eval=t)
    return np.array([orientation_vector(r0 @ Rk.T, species.orientation_kind, species.orientation_ref) for Rk in R])


def orbit_part(out):
    """(a): the Fig. 5.21 set-up against the rigid orbit and Jeffery's equation."""
    sc = load_scenario(SYSTEMS / "plate_orbit.toml")
    plate = sc.particles[0]
    ar = plate.effective_aspect_ratio
    P0 = plate.orientation()
    T_rigid_formula = jeffery_period(ar)
    strain = 3.0 * T_rigid_formula
    runs = {
        "E5000": simulate(plate, sc.viscosity, sc.scheme, strain, dt=sc.dt),
        "E5000_inertialess": simulate(plate, sc.viscosity, "overdamped", strain),
        "E50000": simulate(plate.with_moduli(E=STIFF_E, G=STIFF_E), sc.viscosity, sc.scheme, strain),
        "E50000_inertialess": simulate(plate.with_moduli(E=STIFF_E, G=STIFF_E), sc.viscosity, "overdamped", strain),
        # The thesis gives no bond pattern: the nearest-shell bracing, for contrast with the default.
        "bracing1": simulate(BUILDERS["plate"](E=plate.E[0], G=plate.G[0], mass=plate.mass, bracing=1).oriented(P0),
                             sc.viscosity, sc.scheme, strain, dt=sc.dt),
    }
    t = runs["E5000"]["strain"]
    P_rigid = rigid_orbit(plate, t)
    _, P_jeff = integrate_jeffery(P0, float(t[-1]), SimpleShear().gradient, ar, t_eval=t)
    _, P_disc = integrate_jeffery(P0, float(t[-1]), SimpleShear().gradient, THESIS_AR, t_eval=t)
    T_rigid = orbit_period(t, P_rigid).period
    res = {"effective_aspect_ratio": ar, "thesis_aspect_ratio": THESIS_AR, "P0": P0.tolist(),
           "C0": float(orbit_constant(P0, ar)), "C0_thesis_convention": float(orbit_constant(P0, THESIS_C_AR)),
           "period_rigid": T_rigid, "period_jeffery_effective": T_rigid_formula,
           "period_jeffery_thesis_disc": jeffery_period(THESIS_AR),
           "period_jeffery_a_r_1_9": jeffery_period(1 / 9), "strain": float(t[-1]), "runs": {}}
    res["rigid_vs_jeffery_max_dP"] = float(np.abs(P_rigid - P_jeff).max())
    for key, r in runs.items():
        op = orbit_period(r["strain"], r["P"])
        C = orbit_constant(r["P"], ar)
        rel = C / C[0] - 1.0
        two = r["strain"] <= 2.0 * T_rigid + 1e-9
        one = r["strain"] <= T_rigid + 1e-9
        dP = np.linalg.norm(r["P"] - P_rigid, axis=1)
        mass = None if key.endswith("inertialess") else plate.mass
        vmax = float(r["speed"].max())
        re = None if mass is None else float(subunit_reynolds(vmax, mass, plate.radius, sc.viscosity))
        res["runs"][key] = {
            "dt": r["dt"], "wall_seconds": r["wall"], "period": op.period, "periods": op.periods.tolist(),
            "period_rel_error": op.period / T_rigid - 1.0,
            "C_rel_change_max_one_period": float(np.abs(rel[one]).max()),
            "C_rel_change_max_two_periods": float(np.abs(rel[two]).max()),
            "C_rel_change_at_two_periods": float(np.interp(2 * T_rigid, r["strain"], rel)),
            "C_rel_change_at_end": float(rel[-1]),
            "max_dP_vs_rigid_first_period": float(dP[one].max()),
            "reynolds_max": re, "reynolds_max_thesis": None if re is None else re * THESIS_REYNOLDS_FACTOR,
        }
    # Drift per strain over the run, and its E scaling (the thesis: dC/dt ~ 1/E, eq. 3.34).
    for key in runs:
        r = runs[key]
        C = orbit_constant(r["P"], ar)
        res["runs"][key]["dC_dgamma_rel"] = float(np.polyfit(r["strain"], C / C[0], 1)[0])
    rr = res["runs"]
    res["drift_ratio_E5000_over_E50000"] = rr["E5000"]["dC_dgamma_rel"] / rr["E50000"]["dC_dgamma_rel"]
    # Without inertia only E / eta matters, so this ratio isolates the elastic part.
    res["drift_ratio_inertialess_E5000_over_E50000"] = (rr["E5000_inertialess"]["dC_dgamma_rel"]
                                                        / rr["E50000_inertialess"]["dC_dgamma_rel"])
    out["orbit"] = res
    return runs, t, P_rigid, P_jeff, P_disc


def sweep_part(out):
    """(b): every plate of plate_reynolds.toml alone, plus an inertialess copy."""
    sc = load_scenario(SYSTEMS / "plate_reynolds.toml")
    cases = []
    plates = list(sc.particles) + [None]
    for sp in plates:
        if sp is None:
            sp0 = sc.particles[0]
            r = simulate(sp0, sc.viscosity, "overdamped", SWEEP_STRAIN)
            mass, label, sp = None, "inertialess", sp0
        else:
            r = simulate(sp, sc.viscosity, sc.scheme, SWEEP_STRAIN)
            mass, label = sp.mass, f"m = {sp.mass:g}"
        ar = sp.effective_aspect_ratio
        S, P = r["strain"], r["P"]
        C = orbit_constant(P, ar)
        Ct = orbit_constant(P, THESIS_C_AR)
        rel = C / C[0]
        below = np.flatnonzero(rel < 0.1)
        re = None if mass is None else float(subunit_reynolds(r["speed"].max(), mass, sp.radius, sc.viscosity))
        case = {
            "label": label, "mass": mass, "viscosity": sc.viscosity, "dt": r["dt"], "wall_seconds": r["wall"],
            "reynolds_nominal_thesis": None if mass is None else 1.0743 * mass / sc.viscosity,
            "reynolds_max": re, "reynolds_max_thesis": None if re is None else re * THESIS_REYNOLDS_FACTOR,
            "C0": float(C[0]), "C0_thesis_convention": float(Ct[0]),
            "C_rel_at": {str(g): float(np.interp(g, S, rel)) for g in (25, 50, 100, 150, 200)},
            "C_rel_min": float(rel.min()),
            "dC_dgamma_rel": float(np.polyfit(S, rel, 1)[0]),
            "dC_dgamma_thesis_convention": float(np.polyfit(S, Ct, 1)[0]),
            "gamma_C_rel_below_0.1": None if len(below) == 0 else float(S[below[0]]),
            "curve_strain": S[::10].tolist(), "curve_C_rel": rel[::10].tolist(),
            "curve_C_thesis_convention": Ct[::10].tolist(),
        }
        cases.append(case)
        print(f"  plate {label}: dt {r['dt']:.3g}, Re_th {case['reynolds_max_thesis']}, C/C0(200) "
              f"{case['C_rel_at']['200']:.3f}, {r['wall']:.0f} s", flush=True)
    out["sweep"] = {"strain": SWEEP_STRAIN, "viscosity": sc.viscosity, "cases": cases}
    return cases


# ---------------------------------------------------------------------------- figures
def draw_orbit(runs, t, P_rigid, P_jeff, P_disc, res, path):
    fig, ax = plt.subplots(2, 2, figsize=(12, 8.5))
    sim = runs["E5000"]
    every = 8
    for c, name in enumerate("xyz"):
        col = f"C{c}"
        ax[0, 0].plot(sim["strain"][::every], sim["P"][::every, c], "o", ms=2.5, color=col, label=f"$n_{name}$ simulated")
        ax[0, 0].plot(t, P_rigid[:, c], "-", lw=1.0, color=col, label="rigid free-draining" if c == 0 else None)
        ax[0, 0].plot(t, P_jeff[:, c], "--", lw=0.8, color="k", label=f"Jeffery, a_e = {res['effective_aspect_ratio']:.3f}" if c == 0 else None)
        ax[0, 0].plot(t, P_disc[:, c], ":", lw=1.0, color=col, label="Jeffery, a_r = 1/10 (thesis)" if c == 0 else None)
    ax[0, 0].set_xlabel("strain $\\gamma$")
    ax[0, 0].set_ylabel("plate normal n")
    ax[0, 0].set_ylim(-1.05, 1.75)
    ax[0, 0].legend(fontsize=7, ncol=3, loc="upper center")
    ax[0, 0].set_title("n against strain (E = 5000, m = 0.1, $\\eta$ = 10)", fontsize=9)

    a = ax[0, 1]
    phi = lambda P: np.degrees(np.arctan2(P[:, 1], P[:, 0]))  # noqa: E731 (azimuth in the shear plane)
    a.plot(phi(P_disc), P_disc[:, 2], ".", ms=1.5, color="0.5", label="Jeffery, a_r = 1/10 (thesis)")
    a.plot(phi(P_rigid), P_rigid[:, 2], ".", ms=1.5, color="C3", label="rigid free-draining")
    a.plot(phi(sim["P"][::every]), sim["P"][::every, 2], "o", ms=2.5, color="C0", label="simulated")
    a.set_xlabel("azimuth of n in the shear plane, atan2($n_y$, $n_x$) (deg)")
    a.set_ylabel("$n_z$ (vorticity component)")
    a.set_xlim(-180, 180)
    a.set_title("The orbit: n_z against the azimuth of n (Fig. 5.21)", fontsize=9)
    a.legend(fontsize=7, markerscale=4)

    ar = res["effective_aspect_ratio"]
    T = res["period_rigid"]
    for key, lab, st in (("E5000", "E = 5000, inertial (the thesis's plate)", "-"),
                         ("E5000_inertialess", "E = 5000, inertialess", "--"),
                         ("E50000", "E = 50000, inertial", "-"),
                         ("E50000_inertialess", "E = 50000, inertialess", "--")):
        r = runs[key]
        C = orbit_constant(r["P"], ar)
        ax[1, 0].plot(r["strain"], C / C[0], st, lw=1.2, label=lab)
    ax[1, 0].axhline(1.0, color="k", lw=0.8, label="rigid (exactly conserved)")
    for k in (1, 2, 3):
        ax[1, 0].axvline(k * T, color="0.8", lw=0.6)
    ax[1, 0].axhspan(0.95, 1.05, color="0.93", zorder=0)
    ax[1, 0].set_xlabel("strain $\\gamma$ (grey lines: whole rigid periods)")
    ax[1, 0].set_ylabel("$C / C_0$ (eq. 2.4, effective aspect ratio)")
    ax[1, 0].legend(fontsize=7)
    ax[1, 0].set_title("Orbit constant: a slow drift from flexibility (rate ~ 1/E)", fontsize=9)

    for key, lab in (("E5000", "E = 5000"), ("E50000", "E = 50000")):
        r = runs[key]
        ax[1, 1].semilogy(r["strain"], np.linalg.norm(r["P"] - P_rigid, axis=1) + 1e-12, lw=1.0, label=lab)
    ax[1, 1].set_ylim(1e-5, 1.0)
    ax[1, 1].set_xlabel("strain $\\gamma$")
    ax[1, 1].set_ylabel("|n - n_rigid|")
    ax[1, 1].legend(fontsize=7)
    ax[1, 1].set_title("Distance from the exact rigid orbit", fontsize=9)
    fig.suptitle("Square plate 10 x 10 x 2 in shear, n started 60 deg from z in the xz plane (thesis Figs. 5.20-5.21)",
                 fontsize=10)
    fig.tight_layout()
    fig.savefig(path, dpi=130)
    plt.close(fig)


def _re_label(c):
    if c["mass"] is None:
        return "inertialess"
    return f"Re$_{{max}}$ {c['reynolds_max_thesis']:.3g} (nominal {c['reynolds_nominal_thesis']:.3g}), m = {c['mass']:g}"


def draw_sweep(cases, path):
    fig, ax = plt.subplots(1, 2, figsize=(15, 5))
    colours = plt.cm.plasma(np.linspace(0.0, 0.85, len(cases) - 1))
    for c, col in zip(cases, list(colours) + ["k"]):
        st = "--" if c["mass"] is None else "-"
        ax[0].plot(c["curve_strain"], c["curve_C_thesis_convention"], st, color=col, lw=1.0, label=_re_label(c))
        ax[1].plot(c["curve_strain"], c["curve_C_rel"], st, color=col, lw=1.0, label=_re_label(c))
    ax[0].set_xlabel("strain $\\gamma$")
    ax[0].set_ylabel("C, thesis's convention (eq. 2.4, a_r = 10)")
    ax[0].set_title("As Fig. 5.24: $C_0$ = 0.1732; oscillates even on an exact oblate orbit", fontsize=9)
    ax[1].set_xlabel("strain $\\gamma$")
    ax[1].set_ylabel("$C / C_0$ (eq. 2.4, effective aspect ratio)")
    ax[1].set_title("Our orbit constant (conserved by the rigid plate) relative to its start", fontsize=9)
    ax[1].axhline(0.1, color="0.6", lw=0.6)
    ax[1].legend(fontsize=7, loc="upper left", bbox_to_anchor=(1.01, 1.0), title="Re$_{max}$: thesis convention")
    fig.suptitle("Square plate in shear at eta = 1, subunit mass m set for each Re_max (thesis convention); "
                 "thesis Fig. 5.24", fontsize=10)
    fig.tight_layout()
    fig.savefig(path, dpi=130)
    plt.close(fig)


def draw_drift(cases, path):
    inert = [c for c in cases if c["mass"] is not None]
    floor = [c for c in cases if c["mass"] is None][0]
    re = np.array([c["reynolds_max_thesis"] for c in inert])
    fig, ax = plt.subplots(1, 2, figsize=(12, 4.8))
    ax[0].semilogx(re, [c["dC_dgamma_thesis_convention"] for c in inert], "o-", label="simulated")
    ax[0].axhline(floor["dC_dgamma_thesis_convention"], color="k", ls="--", lw=0.8, label="inertialess")
    ax[0].axhline(0.0, color="0.7", lw=0.6)
    ax[0].set_xlabel("Re$_{max}$ (thesis convention, measured)")
    ax[0].set_ylabel("dC/d$\\gamma$ (thesis's C, linear fit over 0..200)")
    ax[0].set_title("As Fig. 5.25", fontsize=9)
    ax[0].legend(fontsize=8)
    total = -np.array([c["dC_dgamma_rel"] for c in inert])
    excess = total + floor["dC_dgamma_rel"]  # the inertial part: total minus the elastic floor
    ax[1].loglog(re, total, "o-", label="simulated")
    ax[1].loglog(re[excess > 0], excess[excess > 0], "s--", ms=4, label="simulated minus inertialess (inertia alone)")
    ax[1].axhline(-floor["dC_dgamma_rel"], color="k", ls="--", lw=0.8, label="inertialess (flexibility alone)")
    # Below Re ~ 0.005 the inertial part is under the resolution of the two fits' difference.
    small = (re > 0.005) & (re < 0.5) & (excess > 0)
    k = np.exp(np.mean(np.log(excess[small]) - np.log(re[small])))
    xs = np.geomspace(re.min(), 1.0, 20)
    ax[1].loglog(xs, k * xs, ":", color="0.5", label="proportional to Re$_{max}$ (fit over 0.005-0.5)")
    ax[1].set_xlabel("Re$_{max}$ (thesis convention, measured)")
    ax[1].set_ylabel("-d(C/$C_0$)/d$\\gamma$ (ours, linear fit over 0..200)")
    ax[1].legend(fontsize=7)
    ax[1].set_title("Drift rate of our (conserved) orbit constant", fontsize=9)
    fig.suptitle("Orbit drift rate of the square plate against Re_max (thesis Fig. 5.25)", fontsize=10)
    fig.tight_layout()
    fig.savefig(path, dpi=130)
    plt.close(fig)


# ---------------------------------------------------------------------------- report
def _f(v, fmt="{:.3g}"):
    return "-" if v is None else fmt.format(v)


def report(out, md, command):
    o, cases = out["orbit"], out["sweep"]["cases"]
    R = o["runs"]
    inert = [c for c in cases if c["mass"] is not None]
    floor = [c for c in cases if c["mass"] is None][0]
    near10 = min(inert, key=lambda c: abs(math.log(c["reynolds_nominal_thesis"] / 10.74)))
    near001 = min(inert, key=lambda c: abs(math.log(c["reynolds_nominal_thesis"] / 0.0107)))
    to_zero = [c for c in inert if c["gamma_C_rel_below_0.1"] is not None]
    first_zero = min(to_zero, key=lambda c: c["reynolds_max_thesis"]) if to_zero else None
    L = [
        "# The square plate: Jeffery orbit and orbit constancy (thesis Figs. 5.21, 5.24-5.25)",
        "",
        "## Setup",
        "",
        "The 10 x 10 x 2 plate (200 subunits, pitch 2; `bracing = 2`: every pair within 2 sqrt(3) bonded and the",
        "second neighbours along the x and y rows, in a layer and across, 25 bonds per interior subunit), E = G = 5000,",
        "normal n started in the xz plane 60 degrees from z, simple shear of rate 1, inertial",
        "exponential scheme on the OpenMM engine (platform auto, i.e. Reference). Its free-draining effective aspect ratio is",
        f"a_e = {o['effective_aspect_ratio']:.4f} (the thesis: a_r = 1/9 geometric, 1/10 in its theory curve).",
        "",
        "* (a) Orbit: `systems/plate_orbit.toml` (m = 0.1, eta = 10, dt = 1e-3), three orbits, against the",
        "  exact rigid free-draining orbit of the same subunits (`theory.integrate_rigid_free_draining`),",
        "  Jeffery's eq. 2.2 with a_e, and Jeffery's disc of a_r = 1/10. Also an inertialess copy and a",
        f"  ten times stiffer plate (E = G = {STIFF_E:.0f}, dt = {R['E50000']['dt']:.3g}).",
        "* (b) Re sweep: the plates of `systems/plate_reynolds.toml` (eta = 1, m = 0.001 ... 50), each run",
        "  alone with its own dt (about half its stability limit, at most 1e-3) for strain 200, and an",
        "  inertialess copy. C by eq. 2.4 with a_e (ours: conserved by a rigid plate) and with a_r = 10",
        "  (the thesis's convention, which gives its C_0 = 0.1732 but is not conserved on an oblate orbit).",
        "  Re_max: largest subunit speed over all frames; thesis convention = ours / 3.",
        "",
        "![Fig. 5.21](figures/fig5_21_plate_orbit.png)",
        "",
        "## (a) Orbit (Fig. 5.21)",
        "",
        "| quantity | value |",
        "|---|---|",
        f"| period, exact rigid free-draining orbit | {o['period_rigid']:.3f} |",
        f"| period, Jeffery 2 pi (a_e + 1/a_e) | {o['period_jeffery_effective']:.3f} (rigid orbit and Jeffery differ by at most {o['rigid_vs_jeffery_max_dP']:.1e} in n) |",
        f"| period, Jeffery a_r = 1/10 (thesis's theory) / 1/9 | {o['period_jeffery_thesis_disc']:.2f} / {o['period_jeffery_a_r_1_9']:.2f} |",
        f"| C_0 (ours, eq. 2.4 with a_e) / thesis convention | {o['C0']:.3f} / {o['C0_thesis_convention']:.4f} |",
        "",
        "| run | dt | period | vs rigid | max \\|C/C_0 - 1\\| 1st period | over 2 periods | C/C_0 - 1 at 2 periods | at 3 periods | d(C/C_0)/dgamma | max \\|n - n_rigid\\|, 1st period | Re_max ours / thesis conv. |",
        "|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for key, lab in (("E5000", "E = 5000 (thesis)"), ("E5000_inertialess", "E = 5000, inertialess"),
                     ("E50000", f"E = {STIFF_E:.0f}"), ("E50000_inertialess", f"E = {STIFF_E:.0f}, inertialess"),
                     ("bracing1", "E = 5000, nearest-shell bracing only (bracing = 1)")):
        r = R[key]
        L.append(f"| {lab} | {r['dt']:.3g} | {r['period']:.3f} | {100 * r['period_rel_error']:+.3f} % | "
                 f"{100 * r['C_rel_change_max_one_period']:.2f} % | {100 * r['C_rel_change_max_two_periods']:.2f} % | "
                 f"{100 * r['C_rel_change_at_two_periods']:+.2f} % | {100 * r['C_rel_change_at_end']:+.2f} % | "
                 f"{r['dC_dgamma_rel']:.2e} | {r['max_dP_vs_rigid_first_period']:.2e} | "
                 f"{_f(r['reynolds_max'], '{:.4f}')} / {_f(r['reynolds_max_thesis'], '{:.4f}')} |")
    e5, e50, ei, e50i = R["E5000"], R["E50000"], R["E5000_inertialess"], R["E50000_inertialess"]
    L += [
        "",
        "| thesis | here |",
        "|---|---|",
        f"| The plate follows Jeffery's oblate orbit; \"the simulation compares very well against the theoretical result\" | "
        f"period {e5['period']:.2f} vs {o['period_rigid']:.2f} for the exact rigid orbit ({100 * e5['period_rel_error']:+.2f} %); "
        f"n within {e5['max_dP_vs_rigid_first_period']:.3f} of it over the first orbit. Against the thesis's a_r = 1/10 "
        f"disc the period is {100 * (e5['period'] / o['period_jeffery_thesis_disc'] - 1):+.0f} %: a_r = 1/10 is not this plate's "
        "hydrodynamic aspect ratio in a free-draining model |",
        f"| \"A very slight drift in C\" from \"deformation and/or residual inertial effect\" | C/C_0 - 1 = "
        f"{100 * e5['C_rel_change_at_two_periods']:+.1f} % after two periods; the same without inertia "
        f"({100 * ei['C_rel_change_at_two_periods']:+.1f} %), and {100 * e50['C_rel_change_at_two_periods']:+.2f} % at E = {STIFF_E:.0f} "
        f"({100 * e50i['C_rel_change_at_two_periods']:+.2f} % without inertia). Without inertia the drift rate falls "
        f"{o['drift_ratio_inertialess_E5000_over_E50000']:.1f}-fold for 10-fold stiffer bonds (rate ~ 1/E, as eq. 3.34 for fibres): "
        f"at E = 5000 it is flexibility, not inertia. Inertia (m / eta = 0.01) adds "
        f"{e5['dC_dgamma_rel'] - ei['dC_dgamma_rel']:.1e} per strain at E = 5000 and {e50['dC_dgamma_rel'] - e50i['dC_dgamma_rel']:.1e} at E = {STIFF_E:.0f}, "
        "comparable with the elastic drift left at E = 50000 |",
        f"| Re_max = 0.0107 | {_f(e5['reynolds_max_thesis'], '{:.4f}')} in the thesis's convention ({_f(e5['reynolds_max'], '{:.4f}')} ours) |",
        "",
        "Acceptance (\"period within 1 % of the independent rigid-body result; C within 5 % of its start over",
        f"two periods\"): the period is {'met' if abs(e5['period_rel_error']) < 0.01 else 'NOT met'} "
        f"({100 * e5['period_rel_error']:+.2f} %); C changes by at most {100 * e5['C_rel_change_max_two_periods']:.1f} % over two periods "
        f"({'met' if e5['C_rel_change_max_two_periods'] < 0.05 else 'NOT met'}). With only the nearest-shell bracing the same plate "
        f"drifts {100 * R['bracing1']['C_rel_change_max_two_periods']:.1f} % over two periods: the thesis does not give its plate's "
        "bond pattern, and the drift is set by the plate's bending flexibility.",
        "",
        "## (b) Orbit constancy against Re_max (Figs. 5.24-5.25)",
        "",
        "![Fig. 5.24](figures/fig5_24_plate_C_vs_strain.png)",
        "",
        "![Fig. 5.25](figures/fig5_25_plate_drift_vs_re.png)",
        "",
        "| m | dt | Re_max nominal (thesis conv.) | Re_max measured, thesis conv. | ours | C/C_0 at 50 | 100 | 200 | min | gamma where C/C_0 < 0.1 | d(C/C_0)/dgamma | dC/dgamma, thesis's C |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for c in cases:
        L.append(f"| {_f(c['mass'], '{:g}') if c['mass'] is not None else 'inertialess'} | {c['dt']:.3g} | "
                 f"{_f(c['reynolds_nominal_thesis'], '{:.4g}')} | {_f(c['reynolds_max_thesis'], '{:.4g}')} | "
                 f"{_f(c['reynolds_max'], '{:.4g}')} | {c['C_rel_at']['50']:.3f} | {c['C_rel_at']['100']:.3f} | "
                 f"{c['C_rel_at']['200']:.3f} | {c['C_rel_min']:.3f} | {_f(c['gamma_C_rel_below_0.1'], '{:.1f}')} | "
                 f"{c['dC_dgamma_rel']:.2e} | {c['dC_dgamma_thesis_convention']:.2e} |")
    ratios = [c["reynolds_max_thesis"] / c["reynolds_nominal_thesis"] for c in inert]
    L += [
        "",
        "| thesis (section 5.3.4) | here |",
        "|---|---|",
        f"| 6.4458 <= Re_max <= 53.7148: C drops rapidly to 0 (n aligns with the vorticity axis) | C/C_0 < 0.1 by gamma = "
        + ", ".join(f"{c['gamma_C_rel_below_0.1']:.0f} (m = {c['mass']:g})" for c in to_zero) + " |",
        f"| Re_max <= 1.0743: C roughly constant, oscillating but not drifting; no drift for 0.002 < Re_max < 1 | "
        "C/C_0 at gamma = 200: " + ", ".join(f"{c['C_rel_at']['200']:.2f} (m = {c['mass']:g})" for c in inert if c['mass'] <= 2) +
        "; the drift rate grows in proportion to Re_max down to the inertialess floor "
        f"({floor['dC_dgamma_rel']:.1e} per strain, flexibility) |",
        "| Re_max = 0.0011: numerical errors (too small a mass) | no trouble with the exponential scheme: "
        f"C/C_0(200) = {cases[0]['C_rel_at']['200']:.3f}, the inertialess value is {floor['C_rel_at']['200']:.3f} |",
        "",
        "Acceptance (\"plate at Re_max near 10 drifts to C near 0 within 200 strain; at Re_max about 0.01 it",
        f"does not\"): at nominal Re_max {near10['reynolds_nominal_thesis']:.3g} (m = {near10['mass']:g}, measured "
        f"{near10['reynolds_max_thesis']:.3g}) C/C_0 falls below 0.1 at gamma = {_f(near10['gamma_C_rel_below_0.1'], '{:.1f}')} "
        f"and ends at {near10['C_rel_at']['200']:.2e}; at nominal 0.0107 (m = {near001['mass']:g}, measured "
        f"{near001['reynolds_max_thesis']:.3g}) C/C_0 = {near001['C_rel_at']['200']:.3f} at gamma = 200.",
        "",
        "## Reading",
        "",
        f"* The lightest Re_max at which C reaches ~0 (C/C_0 < 0.1) within 200 strain is "
        + (f"nominal {first_zero['reynolds_nominal_thesis']:.3g} (measured {first_zero['reynolds_max_thesis']:.3g}, m = {first_zero['mass']:g}, "
           f"at gamma = {first_zero['gamma_C_rel_below_0.1']:.0f})." if first_zero else "none."),
        "* Unlike the thesis, we see no window of constant C between Re_max 0.002 and 1. Over 200 strain the",
        f"  inertialess plate loses {100 * (1 - floor['C_rel_at']['200']):.1f} % of C (flexibility); inertia adds "
        + ", ".join(f"{100 * (c['C_rel_at']['200'] - floor['C_rel_at']['200']):+.1f} % at Re_max {c['reynolds_max_thesis']:.2g}"
                    for c in inert if c["mass"] is not None and 0.005 < c["reynolds_max_thesis"] < 0.5) + ".",
        "  The inertial part of the drift rate grows in proportion to Re_max (first order in the Stokes",
        "  number m / (6 pi eta a); Fig. 5.25 right) until C is used up within the 200 strain, which is why",
        "  the straight-line slopes fall again above Re_max ~ 1.",
        "  The thesis's C (eq. 2.4 with a_r = 10) oscillates along an orbit, which can hide a slow drift; its",
        "  Fig. 5.25 slopes were fitted to that oscillating quantity. The drift direction (C -> 0, the plate",
        "  spinning about the vorticity axis) agrees with the thesis, and with the tendency of a spinning",
        "  body with inertia to settle into rotation about its axis of largest moment of inertia (for a",
        "  plate, its normal).",
        f"* Measured Re_max is {min(ratios):.2f}-{max(ratios):.2f} x the nominal value (the nominal scaling is the thesis's",
        "  plate value 0.0107 at m / eta = 0.01): our fastest subunit, a plate corner, moves more slowly than the",
        "  thesis's numbers imply. How the thesis took its speeds is not stated.",
        "* At eta = 1 the plates are ten times stiffer relative to drag than at eta = 10 (deformation scales",
        "  as eta / E), so their flexibility drift is ten times smaller than in part (a).",
        "",
        "## Reproduce",
        "",
        "```",
        command,
        "```",
        "",
        f"Wall time of the whole script: {out['wall_seconds'] / 60:.1f} min (one CPU core, OpenMM Reference platform).",
        "Raw numbers: `plate.json` next to this file.",
        "",
    ]
    md.write_text("\n".join(L))


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--docs", default=str(ROOT / "docs"), help="docs folder to write figures/ and validation/ into")
    ap.add_argument("--replot", action="store_true",
                    help="only redraw Figs. 5.24-5.25 and rewrite plate.md from an existing plate.json")
    args = ap.parse_args(argv)
    docs = Path(args.docs)
    if args.replot:
        out = json.loads((docs / "validation" / "plate.json").read_text())
        draw_sweep(out["sweep"]["cases"], docs / "figures" / "fig5_24_plate_C_vs_strain.png")
        draw_drift(out["sweep"]["cases"], docs / "figures" / "fig5_25_plate_drift_vs_re.png")
        report(out, docs / "validation" / "plate.md", "PYTHONPATH=. python3 scripts/validate_plate.py")
        return
    (docs / "figures").mkdir(parents=True, exist_ok=True)
    (docs / "validation").mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    out = {}
    print("(a) plate orbit", flush=True)
    runs, t, P_rigid, P_jeff, P_disc = orbit_part(out)
    draw_orbit(runs, t, P_rigid, P_jeff, P_disc, out["orbit"], docs / "figures" / "fig5_21_plate_orbit.png")
    print("(b) Re sweep", flush=True)
    cases = sweep_part(out)
    draw_sweep(cases, docs / "figures" / "fig5_24_plate_C_vs_strain.png")
    draw_drift(cases, docs / "figures" / "fig5_25_plate_drift_vs_re.png")
    out["wall_seconds"] = time.perf_counter() - t0
    (docs / "validation" / "plate.json").write_text(json.dumps(out, indent=1))
    report(out, docs / "validation" / "plate.md", "PYTHONPATH=. python3 scripts/validate_plate.py")
    print(f"wrote docs/validation/plate.md and three figures in {out['wall_seconds']:.0f} s")


if __name__ == "__main__":
    main()
