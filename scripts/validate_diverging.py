"""A rigid rod through the 30-degree diverging channel, against the centre-sampled director model.

Thesis chapter 7 (section 7.4, Figs. 7.5-7.8): the 84-subunit twisted rod of Fig. 6.1
(a_r = 17.72, E = G = 3000) is started at the mouth of the divergence on the ray at beta from the
origin (the wedge's apex), at the angle theta to that ray, and followed through the divergence.

* beta = 15 deg, start (1.732, 0.464) w: theta = -10, -5, -1, +1, +5, +7, +10, +15, +18, +20, +30 deg;
* beta = 0 deg, start (1.732, 0) w: theta = +1, +5, +10 deg.

Sign convention. The rod's orientation vector P points from its trailing end to its leading
(downstream) end; alpha = atan2(P_y, P_x) is its in-plane angle, anticlockwise from the
centreline's flow direction (+x), unwrapped along the path. theta > 0 when the leading end points
below the trajectory ray (clockwise from it), so alpha_initial = beta - theta, as in the thesis.

Each rod is run as in systems/diverging_beta15.toml (creeping limit: overdamped Heun, eta = 5,
dt = 4e-3 strain, OpenMM Reference platform) until its centre of mass passes the end of the
divergence (x = 17.32 w) or a subunit leaves the mesh. Beside each rod, the director model
(openmm_fibre.analysis.director: Jeffery's equation for one vector carried along the streamline through the
centre, the flow gradient sampled there only, the approach of Vincent and Agassant) is integrated
from the same start and orientation to the same x, with the rod's free-draining effective aspect
ratio a_e and with the nominal a_r = 17.72.

Beyond the thesis's angles: rods at theta = 9, 10.5, 11, 12 (beta = 15), around the separatrix near
theta = +10; a director-only scan of theta (both aspect ratios); a stiffness check (the rods at
theta = -5, 7, 10, 11, 12, 20 with E = G = 30000, i.e. eta / 10, dt / 10: E = 3000 at eta = 5 buckles
in the compressive flow at the mouth); a time-step check (theta = +10 at dt / 2). About 15 min on
two shared cores (most of it the stiff rods and the director integrations).

Writes docs/figures/fig7_5_diverging_paths_beta15.png, fig7_6_diverging_paths_beta0.png,
fig7_7_diverging_alpha.png, fig7_8_diverging_final_and_rate.png and docs/validation/diverging.md,
diverging.json.

Usage::

    PYTHONPATH=. python3 scripts/validate_diverging.py            # all 14 rods, 2 worker processes
    PYTHONPATH=. python3 scripts/validate_diverging.py --quick    # three angles, for development
    PYTHONPATH=. python3 scripts/validate_diverging.py --replot   # figures and .md from diverging.json
"""

from __future__ import annotations

import argparse
import json
import math
import multiprocessing as mp
import time
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from openmm_fibre.analysis.orientation import orientation_vector  # noqa: E402
from openmm_fibre.analysis.director import director_path  # noqa: E402
from openmm_fibre.scenario import load_scenario  # noqa: E402
from openmm_fibre.engines.simulation import FibreSimulation  # noqa: E402

ROOT = Path(__file__).resolve().parent.parent
SYSTEMS = ROOT / "systems"
SAMPLE = 0.5  # strain between samples
MAX_STRAIN = 400.0  # safety cap (the centre reaches the end of the divergence near strain 100)
THETAS = {15: [-10, -5, -1, 1, 5, 7, 10, 15, 18, 20, 30], 0: [1, 5, 10]}  # the thesis's angles
EXTRA = {15: [9, 10.5, 11, 12], 0: []}  # ours: around the director's separatrix near theta = +10
QUICK = {15: [-5, 10, 20], 0: []}
SCAN = sorted(set(range(-10, 31, 2)) | {8.0 + 0.5 * k for k in range(11)})  # director-only scan, beta = 15
DT_CHECK = (15, 10)  # this rod is rerun at dt / 2
STIFF_E = 30000.0  # a ten times stiffer rod (the same as eta / 10): only E / eta matters without inertia
STIFF_THETAS = [-5, 7, 10, 11, 12, 20]
STARTS = {15: (1.732, 0.464), 0: (1.732, 0.0)}  # FE units (w)
SCENARIO = {15: "diverging_beta15.toml", 0: "diverging_beta0.toml"}
THESIS_FINAL = 145.0  # thesis: "alpha_final ~ 145 deg" for beta = 15
THESIS_BAND = (8.0, 18.0)  # thesis Fig. 7.8: "transition band" of altered dynamics
TWO_WORKERS = 2

_STATE = {}


def _scenario(beta):
    if beta not in _STATE:
        _STATE[beta] = load_scenario(SYSTEMS / SCENARIO[beta])
    return _STATE[beta]


def _direction(alpha_deg):
    a = math.radians(alpha_deg)
    return np.array([math.cos(a), math.sin(a), 0.0])


def _cut(strain, x, x_end, *arrays):
    """Truncate sampled curves where x first passes x_end, the last point interpolated there."""
    i = np.flatnonzero(x >= x_end)
    if len(i) == 0 or i[0] == 0:
        return (strain, x) + arrays, False
    k = i[0]
    f = (x_end - x[k - 1]) / (x[k] - x[k - 1])
    out = []
    for a in (strain, x) + arrays:
        a = np.asarray(a, float)
        last = a[k - 1] + f * (a[k] - a[k - 1])
        out.append(np.concatenate([a[:k], last[None]]))
    return tuple(out), True


# ---------------------------------------------------------------------------- runs
def _key(theta):
    return f"{theta:g}"


def run_rod(beta, theta, dt=None, E=None):
    """The particle simulation of one rod; samples every SAMPLE strain. ``E``: bond moduli E = G
    instead of the scenario's, with dt scaled by their ratio (the stability limit scales so)."""
    sc = _scenario(beta)
    dt = sc.dt if dt is None else dt
    flow = sc.flow
    x_end = flow.field.metadata["x_diverge_end"] * flow.scale
    base = sc.particles[0]
    E0 = float(base.E[0])
    if E is not None and E != E0:
        base = base.with_moduli(E=E, G=E)
        dt = dt * E0 / E
    alpha0 = beta - theta
    rod = base.oriented(_direction(alpha0)).centred_at(np.r_[np.array(STARTS[beta]) * flow.scale, 0.0])
    sim = FibreSimulation([rod], flow, sc.viscosity, dt, sc.scheme, engine="openmm", platform="Reference")
    kind, ref = rod.orientation_kind, rod.orientation_ref
    n_sample = int(round(SAMPLE / dt))
    S, C, P, L, B = [], [], [], [], []
    flips = 0
    ended = f"strain cap {MAX_STRAIN:g}"
    t0 = time.perf_counter()
    while True:
        x, _ = sim.state()
        p = orientation_vector(x, kind, ref)
        if P and np.dot(p, P[-1]) < 0:  # body-fixed sign: should never flip; count if it does
            p, flips = -p, flips + 1
        S.append(sim.strain)
        C.append(x.mean(axis=0))
        P.append(p)
        L.append(np.linalg.norm(x[ref[1]] - x[ref[0]]))
        d = x - C[-1]
        B.append(np.linalg.norm(d - np.outer(d @ p, p), axis=1).max())  # farthest subunit from the axis
        if C[-1][0] >= x_end:
            ended = "centre passed the end of the divergence"
            break
        if flow.outside_mesh(x).any():
            ended = f"a subunit left the mesh at strain {sim.strain:.1f}"
            break
        if sim.strain >= MAX_STRAIN:
            break
        sim.step(n_sample)
    wall = time.perf_counter() - t0
    S, C, P, L = np.array(S), np.array(C), np.array(P), np.array(L)
    alpha = np.degrees(np.unwrap(np.arctan2(P[:, 1], P[:, 0])))
    steps = int(round(S[-1] / dt))
    (S, X, Y, A, PZ, LL), passed = _cut(S, C[:, 0], x_end, C[:, 1], alpha, P[:, 2], L)
    tag = ("" if dt == sc.dt else f" dt {dt:g}") + ("" if E is None else f" E {E:g}")
    print(f"  rod      beta {beta:2d} theta {theta:+5g}{tag}: alpha {A[0]:7.2f} -> {A[-1]:8.2f} deg at strain {S[-1]:6.1f}, "
          f"{ended}; {wall:.0f} s ({steps / wall:.0f} steps/s)", flush=True)
    return {"model": "rod", "beta": beta, "theta": theta, "strain": S.tolist(), "x": (X / flow.scale).tolist(),
            "y": (Y / flow.scale).tolist(), "alpha": A.tolist(), "Pz": PZ.tolist(),
            "end_to_end_rel": (LL / LL[0]).tolist(), "sign_flips": flips, "E": float(base.E[0]),
            "max_bow": float(np.max(B) - B[0]), "axis_distance_start": float(B[0]), "ended": ended, "passed_end": passed,
            "wall_seconds": wall, "steps": steps, "dt": dt, "scheme": sc.scheme, "viscosity": sc.viscosity}


def run_director(beta, theta, label, aspect_ratio, strain, scan=False):
    """The director model from the rod's start; ``scan``: only to ``strain`` (the centre's strain at
    x_end), few output points and a looser tolerance (the final angle for the theta scan)."""
    sc = _scenario(beta)
    flow = sc.flow
    x_end = flow.field.metadata["x_diverge_end"] * flow.scale
    t0 = time.perf_counter()
    start = np.r_[np.array(STARTS[beta]) * flow.scale, 0.0]
    if scan:
        d = director_path(flow, start, _direction(beta - theta), strain, aspect_ratio, n_out=6, rtol=1e-7, atol=1e-7)
        A = d["alpha"]
        return {"model": label, "beta": beta, "theta": theta, "scan": True, "alpha_initial": float(A[0]),
                "alpha_final": float(A[-1]), "strain_end": float(d["strain"][-1]),
                "x_end": float(d["position"][-1, 0] / flow.scale), "wall_seconds": time.perf_counter() - t0}
    d = director_path(flow, start, _direction(beta - theta), strain, aspect_ratio,
                      n_out=int(round(strain / SAMPLE)) + 1)
    wall = time.perf_counter() - t0
    (S, X, Y, A, PZ), passed = _cut(d["strain"], d["position"][:, 0], x_end, d["position"][:, 1], d["alpha"],
                                    d["orientation"][:, 2])
    print(f"  director beta {beta:2d} theta {theta:+5g} ({label}): alpha {A[0]:7.2f} -> {A[-1]:8.2f} deg at strain "
          f"{S[-1]:6.1f}; {wall:.0f} s", flush=True)
    return {"model": label, "beta": beta, "theta": theta, "aspect_ratio": aspect_ratio, "strain": S.tolist(),
            "x": (X / flow.scale).tolist(), "y": (Y / flow.scale).tolist(), "alpha": A.tolist(), "Pz": PZ.tolist(),
            "ended": d["ended"], "passed_end": passed, "wall_seconds": wall}


def _task(args):
    kind = args[0]
    if kind == "rod":
        return run_rod(*args[1:])
    return run_director(*args[1:])


def centre_strain(beta):
    """Strain at which the streamline through the start passes x = 17.32 w (the director's centre)."""
    sc = _scenario(beta)
    flow = sc.flow
    x_end = flow.field.metadata["x_diverge_end"]
    d = director_path(flow, np.r_[np.array(STARTS[beta]) * flow.scale, 0.0], [1.0, 0.0, 0.0], 250.0, 10.0,
                      n_out=126, rtol=1e-7, atol=1e-7)
    x = d["position"][:, 0] / flow.scale
    return float(np.interp(x_end, x, d["strain"])) if x[-1] >= x_end else float(d["strain"][-1])


def local_flow(beta, centre_fe, alpha_deg):
    """At a rod placed at ``centre_fe`` (w) along ``alpha_deg``: the non-linear part of the FE velocity over
    its subunits, max |v(x_i) - v(c) - L(c)(x_i - c)| / max |L(c)(x_i - c)|, and the direction (deg, mod 180)
    of the stretching axis of the rate of strain at the centre."""
    sc = _scenario(beta)
    flow = sc.flow
    c = np.r_[np.asarray(centre_fe, float) * flow.scale, 0.0]
    x = sc.particles[0].oriented(_direction(alpha_deg)).centred_at(c).positions
    v = flow.exact_velocity(x)
    v0 = flow.exact_velocity(c[None])[0]
    G = flow.exact_gradient(c[None])[0]
    lin = (x - c) @ G.T
    rel = float(np.linalg.norm(v - v0 - lin, axis=1).max() / np.linalg.norm(lin, axis=1).max())
    D = 0.5 * (G + G.T)[:2, :2]
    w, vec = np.linalg.eigh(D)
    return rel, float(np.degrees(np.arctan2(vec[1, 1], vec[0, 1])) % 180.0)


# ---------------------------------------------------------------------------- summary numbers
def summarise(r):
    S, A = np.array(r["strain"]), np.array(r["alpha"])
    a0, a1 = A[0], A[-1]
    net = a1 - a0
    final_mod = float(np.mod(a1, 180.0))
    shift = 180.0 * round((final_mod - a1) / 180.0)  # the "+180 correction": k * 180 bringing the end into 0..180
    half = S >= 0.5 * S[-1]
    late_rate = float(np.polyfit(S[half], A[half], 1)[0]) if half.sum() > 2 else float("nan")
    out = {
        "alpha_initial": float(a0), "alpha_final_unwrapped": float(a1), "alpha_final_mod180": final_mod,
        "net_rotation": float(net), "direction": "anticlockwise" if net > 0 else "clockwise",
        "mean_rate": float(net / S[-1]), "fit_rate": float(np.polyfit(S, A, 1)[0]), "late_rate": late_rate,
        "late_direction": "anticlockwise" if late_rate > 0 else "clockwise",
        "min_excursion": float(A.min() - a0), "max_excursion": float(A.max() - a0),
        "shift": float(shift), "reversed": bool(shift != 0.0), "strain_end": float(S[-1]),
        "y_end": float(r["y"][-1]), "x_end": float(r["x"][-1]), "max_abs_Pz": float(np.abs(r["Pz"]).max()),
        "passed_end": r["passed_end"], "ended": r["ended"],
    }
    if "end_to_end_rel" in r:
        out["max_shortening"] = float(1.0 - np.min(r["end_to_end_rel"]))
        out["max_bow"] = r["max_bow"]
    return out


# ---------------------------------------------------------------------------- figures
def channel_walls(meta):
    w, xa, xb, xo, W = (meta["half_width"], meta["x_diverge"], meta["x_diverge_end"], meta["x_outlet"],
                        meta["outlet_half_width"])
    return np.array([0.0, xa, xb, xo]), np.array([w, w, W, W])


def _draw_channel(ax, meta, xmax, ylim):
    xs, ys = channel_walls(meta)
    for s in (1, -1):
        ax.plot(xs, s * ys, "k-", lw=1.0)
    ax.plot([0, 0], [-meta["half_width"], meta["half_width"]], ":", color="0.6", lw=0.8)
    ax.axvline(meta["x_diverge_end"], color="0.85", lw=0.6, zorder=0)
    ax.set_xlim(-0.3, xmax)
    ax.set_ylim(*ylim)
    ax.set_aspect("equal")


def _glyphs(ax, r, length, n_glyph, color, lw, alpha=1.0, label=None):
    """The path, and the rod's axis (``length`` long, a dot at the leading end) at points equally
    spaced along the path."""
    X, Y, A = (np.array(r[k]) for k in ("x", "y", "alpha"))
    ax.plot(X, Y, "-", color=color, lw=0.5, alpha=0.5)
    s = np.r_[0.0, np.cumsum(np.hypot(np.diff(X), np.diff(Y)))]
    marks = np.unique(np.r_[np.searchsorted(s, np.linspace(0.0, s[-1], n_glyph)), len(s) - 1].clip(0, len(s) - 1))
    for n, k in enumerate(marks):
        a = math.radians(A[k])
        dx, dy = 0.5 * length * math.cos(a), 0.5 * length * math.sin(a)
        ax.plot([X[k] - dx, X[k] + dx], [Y[k] - dy, Y[k] + dy], "-", color=color, lw=lw, alpha=alpha,
                label=label if n == 0 else None, solid_capstyle="round")
        ax.plot([X[k] + dx], [Y[k] + dy], "o", color=color, ms=1.2 + lw, alpha=alpha)


def _thesis_keys(out, beta):
    runs = out["runs"].get(str(beta), {})
    return [k for k in sorted(runs, key=float) if not runs[k].get("extra")]


def draw_paths(out, beta, path):
    runs = out["runs"][str(beta)]
    meta = out["geometry"]
    keys = _thesis_keys(out, beta)
    if not keys:
        return
    ncol = min(4, len(keys))
    nrow = math.ceil(len(keys) / ncol)
    W = meta["outlet_half_width"]
    ylim = (-2.0, W + 0.5) if beta > 0 else (-W - 0.5, W + 0.5)
    h = (ylim[1] - ylim[0]) / (meta["x_diverge_end"] + 2.0)
    fig, axes = plt.subplots(nrow, ncol, figsize=(4.3 * ncol, 4.3 * h * nrow + 0.9), squeeze=False)
    length = 5 * out["rod_length_fe"]  # 5x the true length, as the thesis's Fig. 7.5
    for ax, k in zip(axes.flat, keys):
        rr = runs[k]
        _draw_channel(ax, meta, meta["x_diverge_end"] + 1.5, ylim)
        _glyphs(ax, rr["rod"], length, 13, "C3", 3.5, alpha=0.45, label="rod simulation")
        _glyphs(ax, rr["director_ae"], length, 13, "k", 0.9, label="director model, a_e")
        s = rr["summary"]
        ax.set_title(f"theta = {float(k):+g} deg: final alpha rod {s['rod']['alpha_final_mod180']:.0f}, "
                     f"director {s['director_ae']['alpha_final_mod180']:.0f} deg", fontsize=8)
        ax.tick_params(labelsize=7)
    for ax in list(axes.flat)[len(keys):]:
        ax.axis("off")
    axes.flat[0].legend(fontsize=7, loc="upper left")
    fig.suptitle(f"Rods through the diverging channel, beta = {beta} deg (thesis Fig. {'7.5' if beta else '7.6'}): "
                 "axis glyphs equally spaced along the path, 5x the rod's true length, dot = leading end; x, y in w",
                 fontsize=9)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def _legend(a, **kw):
    if a.get_legend_handles_labels()[0]:
        a.legend(**kw)


def draw_alpha(out, path):
    fig, ax = plt.subplots(2, 2, figsize=(13, 9.5))
    runs15 = out["runs"].get("15", {})
    keys = _thesis_keys(out, 15)
    cols = plt.cm.viridis(np.linspace(0.0, 0.92, max(1, len(keys))))
    for k, c in zip(keys, cols):
        rr = runs15[k]
        r, s = rr["rod"], rr["summary"]["rod"]
        lab = f"theta {float(k):+g}"
        ax[0, 0].plot(r["strain"], r["alpha"], "-", color=c, lw=1.1, label=lab)
        ax[0, 1].plot(r["strain"], np.array(r["alpha"]) + s["shift"], "-", color=c, lw=1.1,
                      label=lab + (f" ({s['shift']:+.0f})" if s["reversed"] else ""))
        d, n = rr["director_ae"], rr["director_nominal"]
        ax[1, 0].plot(d["strain"], d["alpha"], "-", color=c, lw=1.1, label=lab)
        ax[1, 0].plot(n["strain"], n["alpha"], ":", color=c, lw=1.0)
    ax[0, 0].set_title("Rod simulation, beta = 15 deg: alpha against strain (Fig. 7.7 left)", fontsize=9)
    ax[0, 1].set_title("The same, shifted by the k x 180 deg that brings the end into 0..180 (Fig. 7.7 right)",
                       fontsize=9)
    ax[0, 1].axhline(THESIS_FINAL, color="k", ls="--", lw=0.7, label="thesis: ~145 deg")
    ax[1, 0].set_title("Director model, beta = 15 deg (solid: a_e; dotted: a_r = 17.72)", fontsize=9)
    runs0 = out["runs"].get("0", {})
    k0 = _thesis_keys(out, 0)
    for k, c in zip(k0, plt.cm.plasma(np.linspace(0.0, 0.8, max(1, len(k0))))):
        rr = runs0[k]
        ax[1, 1].plot(rr["rod"]["strain"], rr["rod"]["alpha"], "-", color=c, lw=1.2, label=f"rod, theta {float(k):+g}")
        ax[1, 1].plot(rr["director_ae"]["strain"], rr["director_ae"]["alpha"], "--", color=c, lw=1.0,
                      label=f"director a_e, theta {float(k):+g}")
    ax[1, 1].set_title("beta = 0 deg (on the centreline): rod (solid) and director a_e (dashed)", fontsize=9)
    for a in ax.flat:
        a.set_xlabel("strain $\\gamma$ (inlet centreline speed / w)")
        a.set_ylabel("alpha (deg, unwrapped)")
        a.axhline(0.0, color="0.8", lw=0.5)
        _legend(a, fontsize=6.5, ncol=2)
    fig.suptitle("In-plane angle alpha of the rod axis (towards the leading end) to the centreline, through the "
                 "divergence (thesis Fig. 7.7)", fontsize=10)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def draw_final_and_rate(out, path):
    fig, ax = plt.subplots(1, 3, figsize=(17, 5))
    styles = (("rod", "o", "-", "C3", "rod simulation"), ("director_ae", "s", "--", "0.25", "director, a_e"),
              ("director_nominal", "^", ":", "C0", "director, a_r = 17.72"))
    for beta in (15, 0):
        runs = out["runs"].get(str(beta), {})
        keys = sorted(runs, key=float)
        if not keys:
            continue
        th = [float(k) for k in keys]
        for key, mk, ls, col, lab in styles:
            sm = [runs[k]["summary"][key] for k in keys]
            kw = dict(color=col, ms=5, lw=0.8, ls=ls if beta else "none", marker=mk, label=f"{lab}, beta = {beta}",
                      mfc=col if beta else "none")
            ax[0].plot(th, [s["alpha_final_mod180"] for s in sm], **kw)
            ax[1].plot(th, [s["mean_rate"] for s in sm], **kw)
            ax[2].plot(th, [s["late_rate"] for s in sm], **kw)
    st = out.get("stiff") or {}
    if st:
        ks = sorted(st, key=float)
        sm = [st[k]["summary"] for k in ks]
        kw = dict(color="C1", marker="D", ms=6, ls="none", mfc="none", mew=1.5,
                  label=f"rod, E = {out['stiff_E']:g}, beta = 15")
        ax[0].plot([float(k) for k in ks], [s["alpha_final_mod180"] for s in sm], **kw)
        ax[1].plot([float(k) for k in ks], [s["mean_rate"] for s in sm], **kw)
        ax[2].plot([float(k) for k in ks], [s["late_rate"] for s in sm], **kw)
    for key, col, lab in (("director_ae", "0.25", "a_e"), ("director_nominal", "C0", "a_r = 17.72")):
        sc = out.get("scan", {}).get(key)
        if sc:
            th = [c["theta"] for c in sc]
            ax[0].plot(th, [c["alpha_final"] % 180 for c in sc], "-", color=col, lw=0.6, alpha=0.7,
                       label=f"director scan, {lab}, beta = 15")
            ax[1].plot(th, [(c["alpha_final"] - c["alpha_initial"]) / c["strain_end"] for c in sc], "-", color=col,
                       lw=0.6, alpha=0.7, label=f"director scan, {lab}, beta = 15")
    ax[0].axhline(THESIS_FINAL, color="k", lw=0.7, ls="-.", label="thesis: ~145 deg (beta = 15)")
    ax[0].set_ylabel("final alpha mod 180 (deg)")
    ax[0].set_ylim(0, 180)
    ax[0].set_title("Final axis angle at x = 17.32 w against initial theta", fontsize=9)
    ax[1].set_ylabel("mean d alpha / d gamma = net rotation / strain (deg)")
    ax[1].set_title("Mean rotation rate (Fig. 7.8); > 0 anticlockwise", fontsize=9)
    ax[2].set_ylabel("late d alpha / d gamma: slope over the second half (deg)")
    ax[2].set_title("Late rotation rate (after the initial adjustment)", fontsize=9)
    for a in ax:
        a.axvspan(*THESIS_BAND, color="0.92", zorder=0)
        a.axhline(0.0, color="0.8", lw=0.5)
        a.set_xlabel("initial theta (deg); grey: the thesis's band 8-18 deg")
        _legend(a, fontsize=6.5)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


# ---------------------------------------------------------------------------- analysis of the set
def _fmt(ts):
    return ", ".join(f"{t:+g}" for t in ts) if ts else "none"


def _sign_changes(th, net):
    """Brackets [theta_i, theta_i+1] across which the sign of the net rotation changes."""
    out = []
    for a, b, na, nb in zip(th[:-1], th[1:], net[:-1], net[1:]):
        if (na > 0) != (nb > 0):
            out.append([a, b])
    return out


def _axis_diff(a, b):
    return abs(((a - b) + 90.0) % 180.0 - 90.0)


def analyse(out):
    res = {}
    for b, runs in out["runs"].items():
        keys = sorted(runs, key=float)
        th = [float(k) for k in keys]
        r = {"theta": th, "thesis_theta": [float(k) for k in keys if not runs[k].get("extra")]}
        for m in ("rod", "director_ae", "director_nominal"):
            sm = [runs[k]["summary"][m] for k in keys]
            fin = np.array([s["alpha_final_mod180"] for s in sm])
            med = float(np.median(fin))
            close = [t for t, f in zip(th, fin) if _axis_diff(f, med) <= 10.0]
            r[m] = {"median_final": med, "within_10_of_median": close,
                    "outliers": [t for t in th if t not in close],
                    "anticlockwise": [t for t, s in zip(th, sm) if s["net_rotation"] > 0],
                    "clockwise": [t for t, s in zip(th, sm) if s["net_rotation"] <= 0],
                    "late_anticlockwise": [t for t, s in zip(th, sm) if s["late_rate"] > 0],
                    "late_clockwise": [t for t, s in zip(th, sm) if s["late_rate"] <= 0],
                    "reversed": [t for t, s in zip(th, sm) if s["reversed"]],
                    "sign_change_brackets": _sign_changes(th, [s["net_rotation"] for s in sm]),
                    "final_range": [float(fin.min()), float(fin.max())]}
        diffs = [_axis_diff(runs[k]["summary"]["rod"]["alpha_final_unwrapped"],
                            runs[k]["summary"]["director_ae"]["alpha_final_unwrapped"]) for k in keys]
        r["rod_vs_director_ae_final"] = dict(zip(keys, diffs))
        r["director_ae_vs_nominal_final"] = {k: _axis_diff(runs[k]["summary"]["director_ae"]["alpha_final_unwrapped"],
                                                           runs[k]["summary"]["director_nominal"]["alpha_final_unwrapped"])
                                             for k in keys}
        res[b] = r
    for key, sc in out.get("scan", {}).items():
        th = [c["theta"] for c in sc]
        res.setdefault("scan", {})[key] = {
            "sign_change_brackets": _sign_changes(th, [c["alpha_final"] - c["alpha_initial"] for c in sc]),
            "final_mod180": {f"{c['theta']:g}": c["alpha_final"] % 180 for c in sc}}
    return res


# ---------------------------------------------------------------------------- report
def report(out, md, command):
    an = out["analysis"] = analyse(out)
    meta = out["geometry"]
    L = [
        "## Chapter 7: diverging channel",
        "",
        "The rod of Fig. 6.1 (84 subunits, a_r = 17.72, E = G = 3000; free-draining effective aspect ratio "
        f"a_e = {out['effective_aspect_ratio']:.2f}; length {out['rod_length_fe']:.3f} w, "
        f"{out['rod_length_fe'] / (2 * meta['half_width']):.3f} of the inlet width, thesis 0.08) is started at the",
        "mouth of the divergence on the ray at beta from the wedge's apex (the origin), at theta to that ray, and run",
        "as in `systems/diverging_beta15.toml` / `diverging_beta0.toml`: creeping limit (overdamped Heun, "
        f"eta = {out['viscosity']:g}, dt = {out['dt']:g} strain),",
        "OpenMM Reference platform, free-draining (no hydrodynamic interaction), until its centre of mass passes",
        f"the end of the divergence (x = {meta['x_diverge_end']:.2f} w) or a subunit leaves the mesh. Field: inlet "
        "half-width w = 1, v_x = 1 - y^2,",
        "walls at 30 deg from x = 1.732 w to half-width 10 w, then a straight outlet; scale 375; strain = inlet",
        "centreline speed / w times t. The thesis does not define its strain unit (its axis runs to ~4000), so",
        "strain values are not compared, only shapes and angles.",
        "Beside each rod, the **director model** (`openmm_fibre.analysis.director`: Jeffery's equation for one vector carried",
        "along the streamline through the centre, the FE velocity gradient sampled there only; the Vincent-Agassant",
        "approach) from the same start and orientation to the same x, with a_e (the Jeffery ratio the rigid",
        "free-draining rod follows in a linear flow) and with the nominal a_r = 17.72.",
        f"Besides the thesis's angles, rods at theta = {_fmt(out['extra_thetas'])} (marked *extra*) and a",
        f"director-only scan ({len(out.get('scan', {}).get('director_ae', []))} angles, both ratios) locate the "
        "separatrix near theta = +10.",
        "",
        "Sign convention: P points from the trailing to the leading (downstream) end; alpha = atan2(P_y, P_x) is",
        "measured anticlockwise from the centreline's flow direction (+x) and unwrapped; theta > 0 when the leading",
        "end points below (clockwise from) the trajectory ray, so alpha_initial = beta - theta, the thesis's relation",
        f"(every run's measured alpha_initial equals beta - theta to {out['alpha_initial_max_error']:.1e} deg). Final",
        "alpha is quoted mod 180 in 0..180 (an axis angle); the '+180 correction' of Fig. 7.7 right is the k x 180 deg",
        "shift that brings the unwrapped final angle into 0..180, and 'reversed' marks a run that needs it. Mean rate",
        "= (alpha_final - alpha_initial) / strain at the end (the sign is the direction of the net rotation: > 0",
        "anticlockwise); late rate = straight-line slope of alpha over the second half of the strain.",
        "",
        "```",
        command,
        "```",
        "",
        f"Wall time: {out['wall_seconds'] / 60:.1f} min ({out['workers']} worker processes on 2 shared CPU cores; "
        f"each rod run {out['rod_steps_per_second']:.0f} steps/s on average, OpenMM Reference).",
        "",
        "![Fig. 7.7](figures/fig7_7_diverging_alpha.png)",
        "",
        "![Fig. 7.5](figures/fig7_5_diverging_paths_beta15.png)",
        "",
    ]
    if out["runs"].get("0"):
        L += ["![Fig. 7.6](figures/fig7_6_diverging_paths_beta0.png)", ""]
    L += ["![Fig. 7.8](figures/fig7_8_diverging_final_and_rate.png)", "",
          "| beta | theta | alpha_0 | rod: final alpha mod 180 | net rotation | mean rate | late rate | "
          "first clockwise dip | reversed | strain at end | y_end (w) | max \\|P_z\\| | max shortening | max bow | "
          "director a_e: final | net | mean rate | late rate | director a_r = 17.72: final | net |",
          "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|"]
    for beta in ("15", "0"):
        runs = out["runs"].get(beta, {})
        for k in sorted(runs, key=float):
            s = runs[k]["summary"]
            r, d, n = s["rod"], s["director_ae"], s["director_nominal"]
            L.append(f"| {beta} | {float(k):+g}{' (extra)' if runs[k].get('extra') else ''} | {r['alpha_initial']:.1f} | "
                     f"**{r['alpha_final_mod180']:.1f}** | {r['net_rotation']:+.1f} | {r['mean_rate']:+.3f} | "
                     f"{r['late_rate']:+.3f} | {r['min_excursion']:+.1f} | {'yes' if r['reversed'] else 'no'} | "
                     f"{r['strain_end']:.1f} | {r['y_end']:.2f} | {r['max_abs_Pz']:.1e} | "
                     f"{100 * r['max_shortening']:.1f} % | {r['max_bow']:.1f} | "
                     f"**{d['alpha_final_mod180']:.1f}** | {d['net_rotation']:+.1f} | {d['mean_rate']:+.3f} | "
                     f"{d['late_rate']:+.3f} | {n['alpha_final_mod180']:.1f} | {n['net_rotation']:+.1f} |")
    L += ["", "Rates in degrees per strain. 'First clockwise dip': the lowest alpha reached, relative to alpha_0. "
          "Max shortening: largest relative loss of end-to-end length (compression and buckling); max bow: largest "
          "growth of the farthest subunit's distance from the axis line, in subunit radii (the straight rod's own "
          f"half-width is {out['rod_half_width']:.1f}). "
          "The director's centre reaches x = 17.32 w at strain "
          + ", ".join(f"{v:.1f} (beta = {b})" for b, v in out["centre_strain"].items()) + "; the rods at the strains "
          "in the table (their centres move with the mean of the fluid velocity over their subunits).", ""]
    st = out.get("stiff") or {}
    if st:
        runs15 = out["runs"]["15"]
        L += [f"Stiffness check (beta = 15): the same rods with E = G = {out['stiff_E']:g} (ten times stiffer; without "
              "inertia only E / eta matters, so this is also eta / 10), dt scaled by 1/10.", "",
              f"| theta | final alpha, E = 3000 | final alpha, E = {out['stiff_E']:g} | director a_e | "
              f"\\|rod - director\\|, E = 3000 | E = {out['stiff_E']:g} | max shortening, E = 3000 / {out['stiff_E']:g} | "
              f"max bow (radii), E = 3000 / {out['stiff_E']:g} |",
              "|---|---|---|---|---|---|---|---|"]
        for k in sorted(st, key=float):
            r1 = runs15[k]["summary"]["rod"]
            r2 = st[k]["summary"]
            d = runs15[k]["summary"]["director_ae"]
            L.append(f"| {float(k):+g} | {r1['alpha_final_mod180']:.1f} | {r2['alpha_final_mod180']:.1f} | "
                     f"{d['alpha_final_mod180']:.1f} | "
                     f"{_axis_diff(r1['alpha_final_unwrapped'], d['alpha_final_unwrapped']):.1f} | "
                     f"{_axis_diff(r2['alpha_final_unwrapped'], d['alpha_final_unwrapped']):.1f} | "
                     f"{100 * r1['max_shortening']:.1f} / {100 * r2['max_shortening']:.1f} % | "
                     f"{r1['max_bow']:.1f} / {r2['max_bow']:.1f} |")
        L.append("")
    dtc = out.get("dt_check")
    if dtc:
        L += [f"Time-step check: the rod at beta = {dtc['beta']}, theta = {dtc['theta']:+g} (the most sensitive "
              f"case) rerun at dt = {dtc['dt']:g} ends at alpha = {dtc['alpha_final_dt2']:.2f} deg against "
              f"{dtc['alpha_final']:.2f} deg at dt = {out['dt']:g}.", ""]
    if "15" in an:
        a = an["15"]
        rod, dae, dnom = a["rod"], a["director_ae"], a["director_nominal"]
        scan = an.get("scan", {})
        br = lambda m: "; ".join(f"{x:+g} ... {y:+g}" for x, y in m["sign_change_brackets"]) or "none"  # noqa: E731
        runs = out["runs"]["15"]
        k10 = "10" if "10" in runs else None
        L += [
            "| thesis (beta = 15 deg) | rod simulation | director model, a_e (a_r = 17.72) |",
            "|---|---|---|",
            f"| -10 < theta < +7 rotate anticlockwise and end near alpha_final ~ 145 deg; +15 ... +30 the same after a "
            f"-180 deg shift | final alpha within 10 deg of {rod['median_final']:.0f} deg for theta = "
            f"{_fmt(rod['within_10_of_median'])}; not for {_fmt(rod['outliers'])} | within 10 deg of "
            f"{dae['median_final']:.0f} deg for {_fmt(dae['within_10_of_median'])}; not for {_fmt(dae['outliers'])} "
            f"({_fmt(dnom['outliers'])}) |",
            f"| theta = +15 ... +30 tumble backwards first (clockwise), curve shifted by -180 deg | needing the "
            f"180 deg correction: theta = {_fmt(rod['reversed'])} | {_fmt(dae['reversed'])} "
            f"({_fmt(dnom['reversed'])}) |",
            f"| Rotation *always anticlockwise* (beta > 0), after a short clockwise start for steep theta | net "
            f"rotation anticlockwise for theta = {_fmt(rod['anticlockwise'])}, clockwise for "
            f"{_fmt(rod['clockwise'])}; over the second half anticlockwise for {_fmt(rod['late_anticlockwise'])}, "
            f"clockwise for {_fmt(rod['late_clockwise'])} | net anticlockwise for {_fmt(dae['anticlockwise'])}, "
            f"clockwise for {_fmt(dae['clockwise'])}; late clockwise for {_fmt(dae['late_clockwise'])} |",
            f"| theta = +10 the outlier (*), a band 8-18 deg of altered dynamics, seen only with a 3D particle | "
            f"the sign of the net rotation changes between theta = {br(rod)}"
            + (f"; theta = +10 ends at {runs[k10]['summary']['rod']['alpha_final_mod180']:.0f} deg" if k10 else "")
            + f" | between {br(dae)} ({br(dnom)}); scan: {br(scan['director_ae']) if 'director_ae' in scan else '-'} "
            f"({br(scan['director_nominal']) if 'director_nominal' in scan else '-'})"
            + (f"; theta = +10 ends at {runs[k10]['summary']['director_ae']['alpha_final_mod180']:.0f} "
               f"({runs[k10]['summary']['director_nominal']['alpha_final_mod180']:.0f}) deg" if k10 else "") + " |",
            f"| Vincent-Agassant (director): final alpha varies smoothly, in proportion to theta; direction set by "
            f"the sign of theta | - | final alpha {dae['final_range'][0]:.0f} ... {dae['final_range'][1]:.0f} deg; the "
            f"direction changes sign at theta ~ +10, not at 0 |",
            f"| Apparent = actual orientation (negligible out-of-plane motion) | max \\|P_z\\| = "
            f"{max(runs[k]['summary']['rod']['max_abs_Pz'] for k in runs):.1e} | 0 (a 2D field) |",
            "",
        ]
    if "0" in an:
        runs0 = out["runs"]["0"]
        ks = sorted(runs0, key=float)
        L += [
            "| thesis (beta = 0 deg, Figs. 7.1, 7.6) | rod simulation | director model, a_e |",
            "|---|---|---|",
            "| On the centreline the fibre turns to an almost perpendicular orientation | final alpha: "
            + ", ".join(f"{runs0[k]['summary']['rod']['alpha_final_mod180']:.1f} (theta {float(k):+g})" for k in ks)
            + " | " + ", ".join(f"{runs0[k]['summary']['director_ae']['alpha_final_mod180']:.1f} (theta {float(k):+g})"
                                for k in ks) + " |",
            "",
        ]
    L += discussion(out)
    L += ["Raw numbers (every curve, every summary, the scan): `docs/validation/diverging.json`.", ""]
    md.write_text("\n".join(L))


def discussion(out):
    """Reading of the results: every number is computed from the runs."""
    an = out["analysis"]
    if "15" not in an:
        return []
    a = an["15"]
    runs = out["runs"]["15"]
    st = out.get("stiff") or {}
    rod, dae = a["rod"], a["director_ae"]
    keys = sorted(runs, key=float)
    diffs = a["rod_vs_director_ae_final"]
    scan = an.get("scan", {})
    brackets = (scan.get("director_ae", {}).get("sign_change_brackets") or dae["sign_change_brackets"]
                or rod["sign_change_brackets"])
    sep = float(np.mean(brackets[0])) if brackets else None
    far = [k for k in keys if sep is None or abs(float(k) - sep) > 3.0]
    near = [k for k in keys if k not in far]
    same_sign = sum((runs[k]["summary"]["rod"]["net_rotation"] > 0) == (runs[k]["summary"]["director_ae"]["net_rotation"] > 0)
                    for k in keys)
    late_cw_rev = [t for t in rod["late_clockwise"] if t in rod["reversed"]]
    shorten = {k: runs[k]["summary"]["rod"]["max_shortening"] for k in keys}
    kmax = max(shorten, key=shorten.get)
    br = lambda bs: "; ".join(f"{x:+g} and {y:+g}" for x, y in bs) or "nowhere in the set"  # noqa: E731
    pz = max(runs[k]["summary"]["rod"]["max_abs_Pz"] for k in keys)
    lo = [k for k in far if sep is not None and float(k) < sep]
    hi = [k for k in far if sep is not None and float(k) > sep]
    rate = lambda ks, m="rod": [runs[k]["summary"][m]["mean_rate"] for k in ks]  # noqa: E731
    rng = lambda v: f"{min(v):+.2f} ... {max(v):+.2f}" if v else "-"  # noqa: E731
    short_k = sorted(shorten, key=shorten.get)
    kmin = short_k[0]
    rev = [k for k in keys if runs[k]["summary"]["rod"]["reversed"]]
    monotone = [k for k in rev if abs(runs[k]["summary"]["rod"]["min_excursion"]
                                      - runs[k]["summary"]["rod"]["net_rotation"]) < 1.0]
    L = ["### Discussion", ""]
    L.append(
        f"* **What agrees with the thesis.** The rods collapse onto one final axis angle: "
        f"{len(rod['within_10_of_median'])} of {len(keys)} initial angles end within 10 deg of "
        f"{rod['median_final']:.0f} deg (thesis: ~145 deg); the steep positive ones ({_fmt(rod['reversed'])}) "
        "reach it only after the 180 deg correction, as the thesis's second group; and the angle(s) "
        f"{_fmt(rod['outliers'])}, next to theta = +10, are the outliers, like the thesis's (*) curve. The mean rate "
        f"against theta (Fig. 7.8) has two plateaus, {rng(rate(lo))} deg per strain for theta = "
        f"{_fmt([float(k) for k in lo])} and {rng(rate(hi))} for {_fmt([float(k) for k in hi])}, with a narrow "
        f"transition band between them, as the thesis's Fig. 7.8 (its band: 8 ... 18 deg). The rods stay "
        f"in the plane (max |P_z| = {pz:.0e}; the thesis: apparent = actual orientation); the body-fixed sign of "
        f"the measured axis never flipped ({out.get('sign_flips', 0)} flips over all runs).")
    L.append(
        f"* **The director model shows the same features.** Sampled at the centre only, on the same FE field, "
        f"it ends within 10 deg of {dae['median_final']:.0f} deg for {len(dae['within_10_of_median'])} of "
        f"{len(keys)} angles, needs the 180 deg correction for {_fmt(dae['reversed'])}, and has the outlier(s) "
        f"{_fmt(dae['outliers'])}. Its net rotation changes sign between theta = {br(brackets)} (scan), the rod's "
        f"between {br(rod['sign_change_brackets'])}. Rod and director agree on the direction of the net rotation for "
        f"{same_sign} of {len(keys)} angles. So the collapse onto a master curve, the backward turn of the "
        "steep-theta fibres and the outlier near +10 are properties of Jeffery dynamics in this flow: there is a "
        "separatrix between orientations that turn anticlockwise through the transverse direction and those that "
        "turn back clockwise, and both basins end on the same axis"
        + (f" (near the stretching axis of the local rate of strain, {out['local_flow']['15']['stretch_axis_end']:.0f} deg "
           "at the end point, turned by the vorticity)" if "local_flow" in out and "15" in out["local_flow"] else "")
        + ". They are not "
        "signatures of the rod's finite width. Runs near the separatrix leave the divergence before settling, so "
        "their final angles depend strongly on details (the a_r = 17.72 director differs from the a_e one by up to "
        f"{max(a['director_ae_vs_nominal_final'][k] for k in near or keys):.0f} deg there, at most "
        f"{max([a['director_ae_vs_nominal_final'][k] for k in far] or [0.0]):.1f} deg elsewhere).")
    txt = (f"* **Rod against director, and flexibility.** Away from the separatrix (|theta - {sep:+.1f}| > 3 deg) the "
           if sep is not None else "* **Rod against director, and flexibility.** The ")
    txt += (f"final axis angles of the rod (E = 3000) and the director (a_e) differ by at most "
            f"{max(diffs[k] for k in far):.1f} deg"
            + (f"; near it by up to {max(diffs[k] for k in near):.1f} deg" if near else "") + ". "
            f"E = G = 3000 at eta = {out['viscosity']:g} is not rigid in this flow: the flow is compressive along the "
            "ray (the radial velocity falls as 1/r), so a rod entering nearly along the ray is squeezed and buckles; "
            f"the largest shortening is {100 * shorten[kmax]:.0f} % (theta = {float(kmax):+g}, bow "
            f"{runs[kmax]['summary']['rod']['max_bow']:.1f} radii, i.e. it buckles), the smallest "
            f"{100 * shorten[kmin]:.1f} % (theta = {float(kmin):+g}, the start farthest from the ray).")
    if st:
        d3 = {k: diffs[k] for k in st}
        d30 = {k: _axis_diff(st[k]["summary"]["alpha_final_unwrapped"],
                             runs[k]["summary"]["director_ae"]["alpha_final_unwrapped"]) for k in st}
        mv = {k: _axis_diff(st[k]["summary"]["alpha_final_unwrapped"],
                            runs[k]["summary"]["rod"]["alpha_final_unwrapped"]) for k in st}
        sfar = [k for k in st if k in far]
        snear = [k for k in st if k in near]
        ks = sorted(st, key=float)
        sbr = _sign_changes([float(k) for k in ks], [st[k]["summary"]["net_rotation"] for k in ks])
        kmv = max(mv, key=mv.get)
        txt += (f" The ten times stiffer rod (E = {out['stiff_E']:g}: shortening at most "
                f"{100 * max(st[k]['summary']['max_shortening'] for k in st):.1f} %) moves the final angles by "
                f"{min(mv.values()):.1f} ... {max(mv.values()):.1f} deg (the most at theta = {float(kmv):+g}), changes "
                f"the sign of its net rotation between theta = {br(sbr)} (the director: {br(brackets)}), and ends within "
                + (f"{max(d30[k] for k in sfar):.1f} deg of the director away from the separatrix" if sfar else "-")
                + (f" and within {max(d30[k] for k in snear):.1f} deg near it (E = 3000: "
                   f"{max(d3[k] for k in snear):.1f} deg)" if snear else "")
                + ". What remains between the stiff rod and the director is the finite size alone (the subunits "
                "sample the non-linear flow over the rod's length and width, the director only the gradient at its "
                "centre), and it is "
                + ("small: the differences between the E = 3000 rod and the director, and the shift of the separatrix, "
                   "come from the rod's flexibility (buckling at the mouth), not from its width."
                   if max(d30.values()) < 0.5 * max(d3.values()) else
                   "comparable with the effect of flexibility.") )
        out["_stiff_small"] = bool(max(d30.values()) < 0.5 * max(d3.values()))
    L.append(txt)
    L.append(
        "* **What disagrees with the thesis.** (i) The direction of rotation: the thesis reports that every fibre "
        "(beta > 0) turns anticlockwise in the end, the steep ones after a brief clockwise tumble. Here the net "
        f"rotation is clockwise for theta = {_fmt(rod['clockwise'])}"
        + (f", and these rods ({_fmt(late_cw_rev)}) still turn clockwise over the second half of the path: they "
           "approach the common final axis from the other side, as the director does." if late_cw_rev else ".")
        + (f" For {len(monotone)} of the {len(rev)} reversed rods the lowest angle is reached at the end (within 1 deg): "
           "no clockwise-then-anticlockwise tumble." if rev else "")
        + " (ii) The thesis attributes the collapse and the band to the finite width of a 3D particle; the "
        "centre-sampled director shows both"
        + (", and the stiff rod follows the director; the E = 3000 rod departs from it only near the separatrix, "
           "through its flexibility." if out.get("_stiff_small") else ".")
        + " Whether the thesis's rod was as flexible relative to its flow is not known (it gives no viscosity "
        "for chapter 7; only E / eta matters here). (iii) The thesis quotes "
        "Vincent and Agassant's director result as a final alpha varying smoothly in proportion to theta, with the "
        "direction of rotation set by the sign of theta. Our director gives neither in this geometry: the direction "
        "changes near theta = +10, not 0, and the final angle is flat except near the separatrix. We cannot check "
        "[120] itself (its flow field, its a_r = 20 fibre and where its final angle was read are not in the thesis); "
        "a final angle read before the orientation settles would keep a memory of theta.")
    L.append(
        "* **Finite width against centre-only sampling.** The rod is "
        f"{out['rod_length_fe']:.3f} w long and ~{out['rod_width_fe']:.3f} w wide, while the velocity gradient varies "
        "on the scale of the distance from the wedge's apex (1.7 ... 17 w); the non-linear part of the flow over the rod "
        + (f"is {100 * out['local_flow']['15']['nonlinear_start']:.1f} % of the linear part at the mouth and "
           f"{100 * out['local_flow']['15']['nonlinear_end']:.1f} % at the end of the divergence (beta = 15; the largest "
           "deviation of the FE velocity at the subunits from its linear expansion about the centre). "
           if "local_flow" in out and "15" in out["local_flow"] else "is small. ")
        + "That is why the two models agree "
        "closely except where the dynamics amplify small differences (the separatrix). The thesis's own estimate of "
        "a +-4 deg 'stable alignment' range from the width (11 < alpha < 19 deg) is not resolved here as a separate "
        "effect.")
    L.append(
        "* **Strain and rates.** Our strain reaches "
        f"{np.median([runs[k]['summary']['rod']['strain_end'] for k in keys]):.0f} at the end of the divergence (the "
        "thesis's axis runs to ~4000 in an undefined unit), so Fig. 7.8's rates are compared in shape only. Our "
        "mean rate is positive (anticlockwise) below the separatrix and negative above it; the thesis's two plateaus "
        "are both positive, consistent with its (unconfirmed here) anticlockwise rotation after the tumble.")
    if "0" in an:
        runs0 = out["runs"]["0"]
        k0 = sorted(runs0, key=float)
        L.append(
            "* **beta = 0.** On the centreline the flow is pure extension with no vorticity: both models turn the "
            "rod towards the transverse direction, net rotation "
            + ", ".join(f"{runs0[k]['summary']['rod']['net_rotation']:+.0f}" for k in k0) + " deg for the rod and "
            + ", ".join(f"{runs0[k]['summary']['director_ae']['net_rotation']:+.0f}" for k in k0)
            + " deg for the director (final "
            + ", ".join(f"{runs0[k]['summary']['rod']['alpha_final_mod180']:.0f}" for k in k0) + " deg for the rod, "
            + ", ".join(f"{runs0[k]['summary']['director_ae']['alpha_final_mod180']:.0f}" for k in k0)
            + " deg for the director, at theta = " + ", ".join(f"{float(k):+g}" for k in k0) + "), as Fig. 7.1.")
    dtc = out.get("dt_check")
    if dtc:
        L.append(f"* **Time step.** Halving dt moves the most sensitive rod's final angle (theta = {dtc['theta']:+g}) by "
                 f"{abs(dtc['alpha_final_dt2'] - dtc['alpha_final']):.2f} deg.")
    L.append("")
    return L


# ---------------------------------------------------------------------------- main
def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--docs", default=str(ROOT / "docs"), help="docs folder to write figures/ and validation/ into")
    ap.add_argument("--quick", action="store_true", help="only theta = -5, +10, +20 at beta = 15 (development)")
    ap.add_argument("--workers", type=int, default=TWO_WORKERS)
    ap.add_argument("--replot", action="store_true", help="only redraw figures and rewrite the .md from diverging.json")
    args = ap.parse_args(argv)
    docs = Path(args.docs)
    (docs / "figures").mkdir(parents=True, exist_ok=True)
    (docs / "validation").mkdir(parents=True, exist_ok=True)
    command = "PYTHONPATH=. python3 scripts/validate_diverging.py" + (" --quick" if args.quick else "")
    js = docs / "validation" / "diverging.json"
    if args.replot:
        out = json.loads(js.read_text())
        command = out.get("command", command)
    else:
        out = simulate_all(args.quick, args.workers, command)
    figs = docs / "figures"
    draw_alpha(out, figs / "fig7_7_diverging_alpha.png")
    draw_paths(out, 15, figs / "fig7_5_diverging_paths_beta15.png")
    if out["runs"].get("0"):
        draw_paths(out, 0, figs / "fig7_6_diverging_paths_beta0.png")
    draw_final_and_rate(out, figs / "fig7_8_diverging_final_and_rate.png")
    report(out, docs / "validation" / "diverging.md", command)
    js.write_text(json.dumps(out, indent=1))
    print(f"wrote {docs / 'validation' / 'diverging.md'} and figures ({out['wall_seconds']:.0f} s of runs)")


def simulate_all(quick, workers, command):
    t0 = time.perf_counter()
    thetas = QUICK if quick else THETAS
    extra = {b: [] for b in THETAS} if quick else EXTRA
    sc = _scenario(15)
    meta = dict(sc.flow.field.metadata)
    print("field metadata:", meta, flush=True)
    rod = sc.particles[0]
    a_e, a_r = rod.effective_aspect_ratio, rod.aspect_ratio
    P0 = rod.orientation()
    along = rod.positions @ P0
    across = np.linalg.norm(rod.positions - np.outer(along, P0) - (rod.centroid - (rod.centroid @ P0) * P0), axis=1)
    length_fe = (float(np.ptp(along)) + 2 * rod.radius) / sc.flow.scale
    width_fe = (2 * float(across.max()) + 2 * rod.radius) / sc.flow.scale
    betas = [b for b in THETAS if thetas[b] or extra[b]]
    cstrain = {}
    for b in betas:
        cstrain[b] = centre_strain(b)
        print(f"the director's centre from beta = {b} reaches x_end at strain {cstrain[b]:.1f}", flush=True)
    every = {b: list(thetas[b]) + list(extra[b]) for b in betas}
    tasks = [("rod", b, t) for b in betas for t in every[b]]
    if not quick:
        tasks.append(("rod", DT_CHECK[0], DT_CHECK[1], 0.5 * _scenario(DT_CHECK[0]).dt))
        tasks[:0] = [("rod", 15, t, None, STIFF_E) for t in STIFF_THETAS]  # the longest runs first
    for b in betas:
        S = min(MAX_STRAIN, 1.05 * cstrain[b] + 2.0)
        for t in every[b]:
            tasks.append(("director", b, t, "director_ae", a_e, S))
            tasks.append(("director", b, t, "director_nominal", a_r, S))
    if not quick:
        for t in SCAN:
            for label, ar in (("director_ae", a_e), ("director_nominal", a_r)):
                tasks.append(("director", 15, t, label, ar, cstrain[15], True))
    print(f"{len(tasks)} runs on {workers} workers", flush=True)
    ctx = mp.get_context("fork")
    with ctx.Pool(workers, maxtasksperchild=8) as pool:
        results = pool.map(_task, tasks, chunksize=1)
    runs, scan, dt_check, stiff = {}, {}, None, {}
    E0 = float(sc.particles[0].E[0])
    for r in results:
        if r.get("scan"):
            scan.setdefault(r["model"], []).append(r)
            continue
        if r["model"] == "rod" and r["E"] != E0:
            stiff[_key(r["theta"])] = {"rod": r, "summary": summarise(r)}
            continue
        if r["model"] == "rod" and r["dt"] != _scenario(r["beta"]).dt:
            dt_check = r
            continue
        entry = runs.setdefault(str(r["beta"]), {}).setdefault(_key(r["theta"]), {})
        entry[r["model"]] = r
        entry["extra"] = r["theta"] in extra[r["beta"]]
    for b in runs:
        for k in runs[b]:
            rr = runs[b][k]
            rr["summary"] = {m: summarise(rr[m]) for m in ("rod", "director_ae", "director_nominal")}
    for v in scan.values():
        v.sort(key=lambda c: c["theta"])
    rods = [runs[b][k]["rod"] for b in runs for k in runs[b]]
    out = {
        "command": command, "geometry": meta, "effective_aspect_ratio": a_e, "aspect_ratio": a_r,
        "rod_length_fe": length_fe, "rod_width_fe": width_fe, "rod_half_width": float(across.max()) + rod.radius, "viscosity": sc.viscosity, "dt": sc.dt,
        "scheme": sc.scheme, "scale": sc.flow.scale, "starts": {str(b): STARTS[b] for b in betas},
        "thetas": {str(b): thetas[b] for b in betas}, "extra_thetas": [t for b in betas for t in extra[b]],
        "centre_strain": {str(b): cstrain[b] for b in betas}, "workers": workers,
        "alpha_initial_max_error": max(abs(runs[b][k][m]["alpha"][0] - (int(b) - float(k)))
                                       for b in runs for k in runs[b] for m in ("rod", "director_ae")),
        "rod_steps_per_second": float(np.mean([r["steps"] / r["wall_seconds"] for r in rods])),
        "max_end_to_end_change": float(max(np.abs(np.array(r["end_to_end_rel"]) - 1).max() for r in rods)),
        "sign_flips": int(sum(r["sign_flips"] for r in rods)),
        "runs": runs, "scan": scan, "stiff": stiff, "stiff_E": STIFF_E,
    }
    if dt_check is not None:
        ref = runs[str(DT_CHECK[0])][_key(DT_CHECK[1])]["rod"]
        out["dt_check"] = {"beta": DT_CHECK[0], "theta": DT_CHECK[1], "dt": dt_check["dt"],
                           "alpha_final_dt2": dt_check["alpha"][-1], "alpha_final": ref["alpha"][-1],
                           "strain_end_dt2": dt_check["strain"][-1], "run": dt_check}
    out["local_flow"] = {}
    for b in runs:
        k = min(runs[b], key=lambda k: runs[b][k]["summary"]["rod"]["max_shortening"])  # any settled run
        r = runs[b][k]["rod"]
        start = local_flow(int(b), STARTS[int(b)], r["alpha"][0])
        end = local_flow(int(b), (r["x"][-1], r["y"][-1]), r["alpha"][-1])
        out["local_flow"][b] = {"theta": float(k), "nonlinear_start": start[0], "stretch_axis_start": start[1],
                                "nonlinear_end": end[0], "stretch_axis_end": end[1]}
    out["wall_seconds"] = time.perf_counter() - t0
    return out


if __name__ == "__main__":
    main()
