"""A rod and a rectangle in the y^4 channel (thesis section 6.4.5, Figs. 6.10-6.12): run, measure, draw,
report.

The field v_x = y^4 on the unit square, periodic in x (a particle leaving at the outlet re-enters at the
inlet), scaled x150; strain is counted at the wall shear rate dv_x/dy = 4 at y = 1. Two particles, each
alone (systems/y4_channel_rod.toml: the twisted rod of Fig. 6.1, E = G = 150, started along y;
systems/y4_channel_rectangle.toml: the 10 x 5 x 2 rectangle, E = G = 1000; both m = 1, eta = 1, centred
in the square), each run twice to strain 500:

* inertial - the scenario (exponential scheme), the thesis's runs;
* inertialess - the same particle in the creeping limit (overdamped Heun), to separate inertia from the
  non-linear shear gradient.

Measured: tracer paths of both ends folded into the unit square (positions are unwrapped), the centre
of mass's y against strain and its net lateral drift (the thesis: towards low shear, i.e. smaller y),
Re_max at the start against the thesis's 4.641 (rod) and 2.6183 (rectangle), the periods traversed.

A balance worth stating before the numbers: with the same drag and mass on every subunit and internal
forces that sum to zero, the centre of mass obeys M dV/dt = 6 pi eta a sum_i (u(x_i) - v_i), so its
y velocity relaxes to the mean of u_y over the subunits, which is zero in this field; without inertia
V_y is that mean directly. Neither inertia nor a non-linear shear can then move the centre of mass
across the streamlines of a unidirectional flow in this (free-draining) model.

Writes docs/figures/fig6_11_y4_rod.png, fig6_12_y4_rectangle.png and docs/validation/y4.md, y4.json.

Usage::

    python3 scripts/validate_y4.py               # strain 500, about 2 min
    python3 scripts/validate_y4.py --strain 50   # a quick check
"""

from __future__ import annotations

import argparse
import json
import math
import multiprocessing as mp
import sys
import time
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

ROOT = Path(__file__).resolve().parent.parent
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

from openmm_fibre.analysis.orientation import subunit_reynolds  # noqa: E402
from openmm_fibre.scenario import load_scenario  # noqa: E402
from openmm_fibre.engines.simulation import FibreSimulation  # noqa: E402
from openmm_fibre.engines.stability import stable_time_step  # noqa: E402
from openmm_fibre.analysis.theory import jeffery_period  # noqa: E402

SYSTEMS = ROOT / "systems"
SAMPLE = 0.2  # strain between samples
TAIL = 50.0  # strain window at the end over which positions are averaged
PARTICLES = {"rod": ("y4_channel_rod.toml", 4.641, "Fig. 6.11", "fig6_11_y4_rod.png"),
             "rectangle": ("y4_channel_rectangle.toml", 2.6183, "Fig. 6.12", "fig6_12_y4_rectangle.png")}
THESIS_TOP_SPEED_ROD = 19.44  # the thesis's scaled flow speed at the rod's top tracer


def inertialess_dt(species, viscosity, rate, sample=SAMPLE):
    """About two thirds of the Heun stability limit, a whole fraction of the sample interval."""
    limit, _ = stable_time_step([species], viscosity, "heun", rate)
    return sample / math.ceil(sample / (0.67 * limit))


def run_job(job):
    """One particle alone: samples of COM, both end tracers, the in-plane long axis and speeds."""
    t0 = time.perf_counter()
    sc = load_scenario(SYSTEMS / job["scenario"])
    sp = sc.particles[0]
    sim = FibreSimulation([sp], sc.flow, sc.viscosity, job["dt"], job["scheme"], engine="openmm",
                          platform="Reference")
    far = int(np.argmax(np.linalg.norm(sp.positions - sp.positions[0], axis=1)))
    n = int(round(job["strain"] / SAMPLE))
    rec = {k: [] for k in ("strain", "com", "end_a", "end_b", "axis", "speed", "mean_vy")}
    for k in range(n + 1):
        if k:
            sim.run_to(k * SAMPLE)
        x, v = sim.state()
        c = x.mean(axis=0)
        r = x - c
        w, vecs = np.linalg.eigh(r[:, :2].T @ r[:, :2])  # in-plane long axis, sign fixed by end a -> end b
        ax = vecs[:, 1]
        if np.dot(ax, x[far, :2] - x[0, :2]) < 0:
            ax = -ax
        rec["strain"].append(sim.strain)
        rec["com"].append(c)
        rec["end_a"].append(x[0])
        rec["end_b"].append(x[far])
        rec["axis"].append(ax)
        rec["speed"].append(np.linalg.norm(v, axis=1).max())
        rec["mean_vy"].append(v[:, 1].mean())
        if n >= 10 and k % (n // 5) == 0 and k:
            print(f"  [{job['name']}] strain {sim.strain:6.1f} / {job['strain']:g}  {time.perf_counter() - t0:5.0f} s",
                  flush=True)
    res = {k: np.array(v) for k, v in rec.items()}
    res.update(name=job["name"], dt=job["dt"], scheme=job["scheme"], x_first=sp.positions.copy(), x_last=x,
               far=far, mass=sp.mass if job["scheme"] == "exponential" else None, radius=sp.radius,
               viscosity=sc.viscosity, E=float(sp.E[0]), aspect_e=sp.effective_aspect_ratio,
               wall=time.perf_counter() - t0, steps=int(round(sim.strain / job["dt"])), n_subunits=sp.n_subunits)
    print(f"  [{job['name']}] done in {res['wall']:.0f} s", flush=True)
    return res


def make_jobs(strain):
    jobs = []
    for key, (fname, _, _, _) in PARTICLES.items():
        sc = load_scenario(SYSTEMS / fname)
        jobs.append(dict(name=key, scenario=fname, scheme=sc.scheme, dt=sc.dt, strain=strain))
        jobs.append(dict(name=f"{key}_inertialess", scenario=fname, scheme="heun",
                         dt=inertialess_dt(sc.particles[0], sc.viscosity, sc.flow.rate), strain=strain))
    for j in jobs:
        j["cost"] = j["strain"] / j["dt"] * (2 if j["scheme"] == "heun" else 1)
    return sorted(jobs, key=lambda j: -j["cost"])


# ---------------------------------------------------------------------------- analysis
def summarize(res, flow, thesis_re):
    S = res["strain"]
    sc = flow.scale
    tail = S >= S[-1] - min(TAIL, 0.1 * S[-1]) - 1e-9
    y_com = res["com"][:, 1] / sc
    ya, yb = res["end_a"][:, 1] / sc, res["end_b"][:, 1] / sc
    phi = np.unwrap(np.arctan2(res["axis"][:, 1], res["axis"][:, 0]))
    x_com = res["com"][:, 0] / sc
    period = flow.field.periodic_x[1] - flow.field.periodic_x[0]
    t = S / flow.rate  # particle (= FE) time
    u_com = (x_com[-1] - x_com[0]) * sc / (t[-1] - t[0])  # mean streamwise speed, particle units
    y0 = float(y_com[0])
    d = {"y_com0": y0, "y_com_tail_mean": float(y_com[tail].mean()), "y_com_end": float(y_com[-1]),
         "lateral_drift_fe": float(y_com[tail].mean() - y0), "lateral_drift_subunit_radii": float((y_com[tail].mean() - y0) * sc),
         "max_abs_y_com_change_fe": float(np.abs(y_com - y0).max()),
         "max_abs_mean_vy": float(np.abs(res["mean_vy"]).max()),
         "end_a_y0": float(ya[0]), "end_a_y_tail_mean": float(ya[tail].mean()),
         "end_a_y_range": [float(ya.min()), float(ya.max())],
         "end_b_y0": float(yb[0]), "end_b_y_tail_mean": float(yb[tail].mean()),
         "end_b_y_range": [float(yb.min()), float(yb.max())],
         "rotation_deg": float(np.degrees(phi[-1] - phi[0])), "axis_angle0_deg": float(np.degrees(phi[0])),
         "axis_angle_end_deg": float(np.degrees(phi[-1])),
         "periods_traversed": float((x_com[-1] - x_com[0]) / period), "mean_streamwise_speed": float(u_com),
         "local_shear_rate_at_com_per_strain": float(4 * y0**3 / 4.0),
         "jeffery_period_strain": float(jeffery_period(res["aspect_e"]) / (4 * y0**3 / 4.0)),
         "top_speed0": float(res["speed"][0]), "strain": float(S[-1])}
    if res["mass"] is not None:
        d["reynolds_max_start"] = float(subunit_reynolds(res["speed"][0], res["mass"], res["radius"], res["viscosity"]))
        d["reynolds_max_run"] = float(subunit_reynolds(res["speed"].max(), res["mass"], res["radius"], res["viscosity"]))
        d["thesis_reynolds_max"] = thesis_re
        # where the thesis's Re puts the fastest subunit: speed = Re (4/3 pi a^3) eta / (m a) = 150 y^4
        v_th = thesis_re * (4.0 / 3.0 * math.pi * res["radius"] ** 3) * res["viscosity"] / (res["mass"] * res["radius"])
        d["thesis_top_speed"] = float(v_th)
        d["thesis_top_y"] = float((v_th / (flow.rate * sc / flow.field.reference_rate)) ** 0.25)
        d["our_top_y"] = float(max(ya[0], yb[0]))
    return d


# ---------------------------------------------------------------------------- figures
def _folded(path_xy, scale, period=1.0):
    """Fold unwrapped x into [0, period) and break the line at each wrap."""
    x = np.mod(path_xy[:, 0] / scale, period)
    y = path_xy[:, 1] / scale
    jump = np.flatnonzero(np.abs(np.diff(x)) > 0.5 * period)
    return np.insert(x, jump + 1, np.nan), np.insert(y, jump + 1, np.nan)


def _particle_folded(x, scale, period=1.0):
    """Subunit positions shifted by whole periods so that the centroid lies in [0, period)."""
    c = x[:, 0].mean() / scale
    shift = math.floor(c / period) * period
    return x[:, 0] / scale - shift, x[:, 1] / scale


def draw(key, inertial, inertialess, flow, path, title):
    fig, ax = plt.subplots(1, 2, figsize=(14, 6.3), gridspec_kw={"width_ratios": [1, 1.25]})
    a = ax[0]
    gx, gy = np.meshgrid(np.linspace(0.05, 0.95, 10), np.linspace(0.05, 0.95, 19))
    a.quiver(gx, gy, gy**4, 0 * gy, color="0.75", scale=4, width=0.003)
    for res, st, lab in ((inertial, "-", "inertial"), (inertialess, ":", "inertialess")):
        for end, col in (("end_a", "C0"), ("end_b", "C3")):
            xf, yf = _folded(res[end], flow.scale)
            name = "subunit 0" if end == "end_a" else f"subunit {res['far']}"
            a.plot(xf, yf, st, lw=0.6, color=col, label=f"{lab}: {name}")
    for xs, col, ms, lab in ((inertial["x_first"], "k", 1.5, "start"), (inertialess["x_last"], "m", 3.5, "end, inertialess"),
                             (inertial["x_last"], "r", 1.5, "end, inertial")):
        px, py = _particle_folded(xs, flow.scale)
        a.plot(px, py, "o", ms=ms, color=col, label=lab)
    a.set_xlim(0, 1)
    a.set_ylim(0, 1)
    a.set_aspect("equal")
    a.set_xlabel("x (folded into the period)")
    a.set_ylabel("y")
    a.set_title("Tracer paths of both ends, folded (grey: v_x = y^4)", fontsize=9)
    a.legend(fontsize=6.5, loc="upper left")
    b = ax[1]
    for res, st, lab in ((inertial, "-", "inertial"), (inertialess, "--", "inertialess")):
        S = res["strain"]
        b.plot(S, res["com"][:, 1] / flow.scale, st, color="k", lw=1.4, label=f"centre of mass, {lab}")
        b.plot(S, res["end_a"][:, 1] / flow.scale, st, color="C0", lw=0.7, label=f"subunit 0, {lab}")
        b.plot(S, res["end_b"][:, 1] / flow.scale, st, color="C3", lw=0.7, label=f"subunit {res['far']}, {lab}")
    b.set_xlabel("strain $\\gamma$ (at the wall shear rate 4)")
    b.set_ylabel("y")
    b.set_title("Lateral position against strain", fontsize=9)
    b.legend(fontsize=7)
    fig.suptitle(title, fontsize=10)
    fig.tight_layout()
    fig.savefig(path, dpi=130)
    plt.close(fig)


# ---------------------------------------------------------------------------- report
def report(out, md, command):
    L = ["## Chapter 6: a rod and a rectangle in the y^4 channel (section 6.4.5, Figs. 6.10-6.12)", "",
         "Reproduce: `" + command + "` (`--strain N` for a shorter check). Wall time of the run that wrote this: "
         f"{out['wall_seconds'] / 60:.1f} min ({out['workers']} worker processes, OpenMM Reference platform, strain "
         f"{out['strain']:g}). Raw numbers: `docs/validation/y4.json`.", ""]
    f = out["field"]
    te = f["tabulation_error"]
    L += ["### Set-up", "",
          f"Field `systems/fields/y4.vtu`: v_x = y^4, v_y = 0 on the unit square, periodic in x, scaled x{f['scale']:g} "
          f"(velocities too). Tabulation error against the FE solution: max {te['max']:.1e}, rms {te['rms']:.1e} "
          "of the largest speed. Strain is counted at the wall shear rate dv_x/dy = 4 (y = 1); see the note below. "
          "Each particle runs alone, started at the centre of the square: the inertial run is the scenario, the "
          "inertialess one the same particle in the creeping limit (overdamped Heun).", "",
          "| particle | scenario | E = G | m | eta | scheme | dt | strain | wall |", "|---|---|---|---|---|---|---|---|---|"]
    for key in PARTICLES:
        for name in (key, f"{key}_inertialess"):
            r = out["runs"][name]
            m = "-" if r["mass"] is None else f"{r['mass']:g}"
            L.append(f"| {key}{'' if name == key else ', inertialess'} | `{PARTICLES[key][0]}` | {r['E']:g} | "
                     f"{m} | {r['viscosity']:g} | {r['scheme']} | {r['dt']:g} | "
                     f"{r['summary']['strain']:g} | {r['wall']:.0f} s |")
    L += [""]
    for key, (fname, thesis_re, figname, png) in PARTICLES.items():
        ri, rl = out["runs"][key]["summary"], out["runs"][f"{key}_inertialess"]["summary"]
        far = out["runs"][key]["far"]
        L += [f"### The {key} ({figname})", "", f"![{figname}](figures/{png})", "",
              "| quantity | inertial | inertialess |", "|---|---|---|",
              f"| Re_max at the start (largest over the run) | {ri['reynolds_max_start']:.3f} ({ri['reynolds_max_run']:.3f}) | - |",
              f"| fastest subunit at the start: y, flow speed | {ri['our_top_y']:.4f}, {ri['top_speed0']:.2f} | |",
              f"| COM y: start, mean over the last {min(TAIL, 0.1 * ri['strain']):g} strain | {ri['y_com0']:.6f}, "
              f"{ri['y_com_tail_mean']:.6f} | {rl['y_com0']:.6f}, {rl['y_com_tail_mean']:.6f} |",
              f"| net lateral drift of the COM (FE units; subunit radii) | {ri['lateral_drift_fe']:+.2e}; "
              f"{ri['lateral_drift_subunit_radii']:+.2e} | {rl['lateral_drift_fe']:+.2e}; {rl['lateral_drift_subunit_radii']:+.2e} |",
              f"| largest COM excursion in y (FE units) | {ri['max_abs_y_com_change_fe']:.1e} | {rl['max_abs_y_com_change_fe']:.1e} |",
              f"| subunit 0: y start -> mean over the last {min(TAIL, 0.1 * ri['strain']):g} (range) | "
              f"{ri['end_a_y0']:.3f} -> {ri['end_a_y_tail_mean']:.3f} ({ri['end_a_y_range'][0]:.3f}-{ri['end_a_y_range'][1]:.3f}) | "
              f"{rl['end_a_y0']:.3f} -> {rl['end_a_y_tail_mean']:.3f} ({rl['end_a_y_range'][0]:.3f}-{rl['end_a_y_range'][1]:.3f}) |",
              f"| subunit {far} (the other end): y start -> mean over the last (range) | "
              f"{ri['end_b_y0']:.3f} -> {ri['end_b_y_tail_mean']:.3f} ({ri['end_b_y_range'][0]:.3f}-{ri['end_b_y_range'][1]:.3f}) | "
              f"{rl['end_b_y0']:.3f} -> {rl['end_b_y_tail_mean']:.3f} ({rl['end_b_y_range'][0]:.3f}-{rl['end_b_y_range'][1]:.3f}) |",
              f"| in-plane long axis: start -> end angle to x (deg) | {ri['axis_angle0_deg']:.1f} -> {ri['axis_angle_end_deg']:.1f} | "
              f"{rl['axis_angle0_deg']:.1f} -> {rl['axis_angle_end_deg']:.1f} |",
              f"| periods of the channel traversed by the COM | {ri['periods_traversed']:.2f} | {rl['periods_traversed']:.2f} |", ""]
        L += ["| thesis | here |", "|---|---|",
              f"| Re_max = {thesis_re} | {ri['reynolds_max_start']:.3f} at the start. The thesis's value is the flow speed "
              f"{ri['thesis_top_speed']:.2f} (m = eta = a = 1), i.e. its fastest subunit at y = {ri['thesis_top_y']:.4f}; ours "
              f"starts at y = {ri['our_top_y']:.4f} |",
              "| a clear drift towards the low-shear region (smaller y) | the COM does not drift: "
              f"{ri['lateral_drift_fe']:+.1e} (inertial), {rl['lateral_drift_fe']:+.1e} (inertialess) in FE units. The "
              f"ends' y changes only as the particle turns (by {ri['rotation_deg']:+.0f} deg) and bends about its COM: "
              f"subunit 0 {ri['end_a_y0']:.3f} -> {ri['end_a_y_tail_mean']:.3f}, subunit {far} {ri['end_b_y0']:.3f} -> "
              f"{ri['end_b_y_tail_mean']:.3f} |",
              ("| the tracer path folds over twice (exits at the outlet and re-enters twice) | "
               if key == "rod" else "| (periods traversed not stated) | ")
              + f"{ri['periods_traversed']:.1f} periods |", ""]
    rod = out["runs"]["rod"]["summary"]
    implied = out["implied_reference_rate"]
    L += ["### Reference strain rate", "",
          "The thesis does not define the gamma of this case. Here it is counted at the wall shear rate 4, so strain "
          f"{rod['strain']:g} is time {rod['strain'] / out['field']['rate']:g} (FE units = particle units). At the centre line the local shear rate 4 y^3 is 0.5, so the rod "
          f"there sees a local strain of only {rod['strain']:g}/8 = {rod['strain'] / 8:g}; a rigid rod's Jeffery period "
          f"(free-draining effective aspect ratio {out['runs']['rod']['aspect_e']:.2f}) is {rod['jeffery_period_strain']:.0f} "
          f"in this strain, and our (flexible, E = 150) rod turns by {abs(rod['rotation_deg']):.0f} deg in the run. With gamma counted at unit rate (mean shear rate of the channel, or the FE velocity unit) the "
          "thesis's run would be four times longer in time than ours. The thesis's statement that the path folds over "
          f"twice in its gamma 500 would, at our rod's mean streamwise speed {rod['mean_streamwise_speed']:.2f}, imply a "
          f"reference rate of about {implied:.0f} per FE time unit, none of the natural choices (wall 4, mean 1, centre "
          "line 0.5): its particle or field must have differed from ours in speed (see the Re mismatch above).", ""]
    L += ["### Discussion", "",
          "* **The lateral drift is not reproduced, and cannot be in this model.** With equal drag and mass on every "
          "subunit and internal forces that cancel in pairs, the COM's y velocity obeys tau dV_y/dt = <u_y> - V_y "
          "(inertial) or V_y = <u_y> (inertialess), <u_y> the mean flow over the subunits, which is exactly zero in a "
          "unidirectional field; the particles start with the fluid's velocity, so V_y = 0 for all time. The runs "
          "confirm it to round-off: largest COM excursions "
          + ", ".join(f"{out['runs'][k]['summary']['max_abs_y_com_change_fe']:.0e}" for k in out["runs"])
          + " (FE units; rod, rod inertialess, rectangle, rectangle inertialess in the order run), with or without inertia. "
          "The non-linear shear gradient and inertia therefore do not produce migration by themselves here.",
          "* **What moves is the particle's orientation.** Started across the flow, the rod's top end sits in faster "
          "fluid than its bottom, so the rod turns into the flow direction and its ends approach the centre line: "
          f"the top tracer (subunit {out['runs']['rod']['far']}) comes down from y = {rod['end_b_y0']:.3f} to as low as "
          f"{rod['end_b_y_range'][0]:.3f}, towards the low-shear side, and the bottom one rises from "
          f"{rod['end_a_y0']:.3f} to as high as {rod['end_a_y_range'][1]:.3f}, towards the high-shear side, while the "
          "COM stays put. A path of the top tracer alone looks like a drift towards low shear.",
          "* **Where the thesis's drift may come from.** Our core engine has no hydrodynamic interaction between "
          "subunits (the Oseen wake of thesis eqs. 5.7-5.8), which makes the drag on a subunit depend on its "
          "neighbours and can break the balance above; the thesis's method includes it. A second possibility is its "
          "field: v_x = y^4 is not a Navier-Stokes solution without a body force (a unidirectional flow needs "
          "d^2 v_x/dy^2 constant), so a FastFlo solve with this profile imposed would not stay exactly unidirectional "
          "(v_y != 0). Ours is the profile itself, v_y = 0 at every node.",
          f"* Re_max: ours ({rod['reynolds_max_start']:.2f} for the rod) is higher than the thesis's "
          f"{PARTICLES['rod'][1]} because our rod's top subunit starts at y = {rod['our_top_y']:.3f} (a 60-radius rod "
          f"centred at 0.5 spans 0.3-0.7 at scale 150), where the flow speed is {rod['top_speed0']:.1f}; the thesis's "
          f"speed {THESIS_TOP_SPEED_ROD} puts its top subunit at y = {rod['thesis_top_y']:.3f}. The rectangle's "
          f"{out['runs']['rectangle']['summary']['reynolds_max_start']:.3f} is "
          f"{out['runs']['rectangle']['summary']['reynolds_max_start'] / PARTICLES['rectangle'][1]:.3f} x the thesis's "
          f"{PARTICLES['rectangle'][1]} (its top row at y = {out['runs']['rectangle']['summary']['our_top_y']:.4f}, the "
          f"thesis's value implies {out['runs']['rectangle']['summary']['thesis_top_y']:.4f}).",
          ""]
    md.write_text("\n".join(L))


# ---------------------------------------------------------------------------- main
def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--strain", type=float, default=500.0, help="strain of every run (default 500)")
    ap.add_argument("--workers", type=int, default=2, help="parallel simulation processes (default 2)")
    ap.add_argument("--docs", default=str(ROOT / "docs"), help="docs folder to write figures/ and validation/ into")
    args = ap.parse_args(argv)
    docs = Path(args.docs)
    (docs / "figures").mkdir(parents=True, exist_ok=True)
    (docs / "validation").mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    jobs = make_jobs(args.strain)
    print(f"running {len(jobs)} simulations on {args.workers} workers (strain {args.strain:g})", flush=True)
    if args.workers <= 1:
        runs = {j["name"]: run_job(j) for j in jobs}
    else:
        with mp.get_context("spawn").Pool(min(args.workers, len(jobs))) as pool:
            runs = {r["name"]: r for r in pool.imap_unordered(run_job, jobs)}
    flow = load_scenario(SYSTEMS / PARTICLES["rod"][0]).flow
    out = {"strain": args.strain, "workers": args.workers,
           "field": {"scale": flow.scale, "rate": flow.rate, "reference": flow.field.reference,
                     "periodic_x": flow.field.periodic_x, "tabulation_error": flow.tabulation_error()},
           "runs": {}}
    for key, (fname, thesis_re, figname, png) in PARTICLES.items():
        for name in (key, f"{key}_inertialess"):
            r = runs[name]
            out["runs"][name] = {"scenario": fname, "scheme": r["scheme"], "dt": r["dt"], "mass": r["mass"],
                                 "viscosity": r["viscosity"], "E": r["E"], "far": r["far"], "aspect_e": r["aspect_e"],
                                 "wall": r["wall"], "steps": r["steps"], "summary": summarize(r, flow, thesis_re)}
        draw(key, runs[key], runs[f"{key}_inertialess"], flow, docs / "figures" / png,
             f"The {key} in the y^4 channel ({figname}): inertial (the thesis's run) and inertialess")
    rod = out["runs"]["rod"]["summary"]
    # Reference rate implied by "folds over twice in gamma 500" at our rod's mean streamwise speed.
    t_two = 2 * flow.scale / rod["mean_streamwise_speed"]
    out["implied_reference_rate"] = 500.0 / t_two
    out["wall_seconds"] = time.perf_counter() - t0
    (docs / "validation" / "y4.json").write_text(json.dumps(out, indent=1))
    report(out, docs / "validation" / "y4.md", "python3 scripts/validate_y4.py")
    print(f"wrote docs/validation/y4.md, y4.json and 2 figures in {out['wall_seconds']:.0f} s")


if __name__ == "__main__":
    main()
