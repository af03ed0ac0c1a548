"""Hinch's limp thread in shear (thesis section 5.3.2, Fig. 5.14): run, measure, draw, report.

A 21-subunit chain laid out as one sine period across the shear gradient, with nearly
inextensible bonds and no bending stiffness (E_b = 0), is left to drift in simple shear for
strain 6, facing into (+1, "S") and against (-1, reversed S) the flow, at the thesis's low
(m = 0.1, eta = 10, E = 5000) and high (m = 1, eta = 1, E = 2000) Reynolds numbers
(systems/hinch_low_re.toml, systems/hinch_high_re.toml; G = 0 in both).

Besides the two thesis runs, three inertialess ("overdamped") controls separate the causes of
any shape difference: the low-Re and high-Re threads without inertia (same eta and E), and a
nearly inextensible thread (E / eta = 50000), the closest to Hinch's (1976) inextensible
thread. Low-Re minus its inertialess twin measures residual inertia; high-Re minus its twin
measures inertia at Re_max ~ 1; the twins differ from each other only by extensibility (our
bonds stretch under the flow's tension by about 12 eta / E per unit tension, so eta = 10,
E = 5000 is five times softer than eta = 1, E = 2000). A run at half the time step checks that
the low-Re shapes are converged.

Measured: straightness (end-to-end distance / contour length), the angle of the end-to-end
vector to the flow axis (compared with a material line, atan(1/gamma), which is what a straight
thread of infinite aspect ratio follows by Jeffery's eq. 2.2 with lambda = 1), the largest
bond strain, Re_max (ours and the thesis's convention, 1/3 of ours), and the RMS distance
between two runs' subunits after subtracting centroids, relative to the rest contour length.

Writes docs/figures/fig5_14_hinch.png, docs/validation/hinch.md and docs/validation/hinch.json.

Usage::

    PYTHONPATH=. python3 scripts/validate_hinch.py
"""

from __future__ import annotations

import argparse
import json
import math
import time
from dataclasses import dataclass
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from openmm_fibre.analysis.orientation import THESIS_REYNOLDS_FACTOR, subunit_reynolds  # noqa: E402
from openmm_fibre.flows.linear import SimpleShear  # noqa: E402
from openmm_fibre.scenario import load_scenario  # noqa: E402
from openmm_fibre.engines.simulation import FibreSimulation  # noqa: E402
from openmm_fibre.engines.stability import stable_time_step  # noqa: E402

ROOT = Path(__file__).resolve().parent.parent
SYSTEMS = ROOT / "systems"
FACINGS = (1, -1)  # particle order in both scenario files
FACING_NAMES = {1: 'facing +1 ("S", right facing)', -1: 'facing -1 (reversed S, left facing)'}
SAMPLE = 0.05  # strain between stored frames
GAMMAS = (0, 1, 2, 3, 4, 5, 6)
THESIS_RE = {"low": 0.0119, "high": 1.1937}
INEXTENSIBLE_E = 50000.0  # with eta = 1: E / eta = 50000, 25 x stiffer than the high-Re thread


@dataclass
class Run:
    """Frames of one run: strain (frames,), positions and velocities (frames, particles, n, 3)."""

    label: str
    viscosity: float
    E: float
    mass: float | None  # None: overdamped
    dt: float
    strain: np.ndarray
    x: np.ndarray
    v: np.ndarray
    wall: float

    def at(self, gamma):
        return self.x[int(np.argmin(np.abs(self.strain - gamma)))]


def simulate(label, particles, viscosity, dt, scheme, strain=6.0, platform="CPU") -> Run:
    """Run the particles (sampled every SAMPLE strain) on the OpenMM engine."""
    sim = FibreSimulation(particles, SimpleShear(), viscosity, dt, scheme, platform=platform)
    n = particles[0].n_subunits
    S, X, V = [], [], []
    t0 = time.perf_counter()
    for k in range(int(round(strain / SAMPLE)) + 1):
        sim.run_to(k * SAMPLE)
        x, v = sim.state()
        S.append(sim.strain)
        X.append(x.reshape(len(particles), n, 3))
        V.append(v.reshape(len(particles), n, 3))
    wall = time.perf_counter() - t0
    mass = None if scheme == "overdamped" else particles[0].mass
    return Run(label, viscosity, float(particles[0].E[0]), mass, dt, np.array(S), np.array(X), np.array(V), wall)


def straightness(x):
    """End-to-end distance over the contour length (sum of bond lengths), for (..., n, 3)."""
    contour = np.linalg.norm(np.diff(x, axis=-2), axis=-1).sum(axis=-1)
    return np.linalg.norm(x[..., -1, :] - x[..., 0, :], axis=-1) / contour


def flow_angle(x):
    """Angle (degrees, in (-90, 90]) of the end-to-end vector's xy projection to the flow axis x;
    positive when the thread leans towards +y downstream (the extensional quadrant)."""
    e = x[..., -1, :] - x[..., 0, :]
    return np.degrees(np.arctan2(e[..., 1] * np.sign(e[..., 0]), np.abs(e[..., 0])))


def shape_difference(a, b, length):
    """RMS distance between corresponding subunits of two (n, 3) shapes after subtracting each
    one's centroid, relative to ``length``."""
    da = a - a.mean(axis=0)
    db = b - b.mean(axis=0)
    return float(np.sqrt(np.mean(np.sum((da - db) ** 2, axis=1))) / length)


def max_bond_strain(run, rest):
    r = np.linalg.norm(np.diff(run.x, axis=-2), axis=-1)
    return float(np.abs(r / rest - 1.0).max())


def reynolds(run):
    """Largest subunit Re over all frames, per particle (ours), or None for overdamped runs."""
    if run.mass is None:
        return None
    speed = np.linalg.norm(run.v, axis=-1).max(axis=(0, 2))
    return [float(subunit_reynolds(s, run.mass, 1.0, run.viscosity)) for s in speed]


def thesis_runs():
    """The two scenario files, their overdamped twins, the inextensible control and a dt/2 check."""
    lo = load_scenario(SYSTEMS / "hinch_low_re.toml")
    hi = load_scenario(SYSTEMS / "hinch_high_re.toml")
    runs = {}
    runs["low"] = simulate("low Re (thesis)", lo.particles, lo.viscosity, lo.dt, lo.scheme)
    runs["high"] = simulate("high Re (thesis)", hi.particles, hi.viscosity, hi.dt, hi.scheme)
    runs["low_dt2"] = simulate("low Re, dt/2", lo.particles, lo.viscosity, lo.dt / 2, lo.scheme)
    # The thesis's own trapezoidal scheme (eq. 5.16), at a step inside its smaller stability limit.
    limit, _ = stable_time_step(hi.particles, hi.viscosity, "trapezoidal")
    dt = SAMPLE / math.ceil(SAMPLE / min(hi.dt, 0.5 * limit))
    runs["high_trap"] = simulate("high Re, trapezoidal scheme", hi.particles, hi.viscosity, dt, "trapezoidal")
    for key, sc in (("low_stokes", lo), ("high_stokes", hi)):
        limit, _ = stable_time_step(sc.particles, sc.viscosity, "overdamped")
        dt = SAMPLE / math.ceil(SAMPLE / min(sc.dt, 0.5 * limit))
        runs[key] = simulate(f"{key.split('_')[0]} Re parameters, inertialess", sc.particles, sc.viscosity, dt,
                             "overdamped")
    stiff = [p.with_moduli(E=INEXTENSIBLE_E) for p in hi.particles]
    limit, _ = stable_time_step(stiff, 1.0, "overdamped")
    dt = SAMPLE / math.ceil(SAMPLE / (0.5 * limit))
    runs["inextensible"] = simulate("nearly inextensible, inertialess", stiff, 1.0, dt, "overdamped")
    return lo, hi, runs


def measure(lo, runs):
    rest = lo.particles[0].rest_lengths
    length = float(rest.sum())  # rest contour length, 40 radii
    out = {"contour_length": length, "runs": {}, "differences": {}}
    for key, run in runs.items():
        s = straightness(run.x)
        a = flow_angle(run.x)
        re = reynolds(run)
        out["runs"][key] = {
            "label": run.label, "viscosity": run.viscosity, "E": run.E, "mass": run.mass, "dt": run.dt,
            "wall_seconds": run.wall, "max_bond_strain": max_bond_strain(run, rest),
            "straightness": {str(g): [float(s[np.argmin(np.abs(run.strain - g)), k]) for k in range(2)]
                             for g in GAMMAS},
            "angle_deg": {str(g): [float(a[np.argmin(np.abs(run.strain - g)), k]) for k in range(2)]
                          for g in GAMMAS if g > 0},
            "reynolds_max": re,
            "reynolds_max_thesis": None if re is None else [r * THESIS_REYNOLDS_FACTOR for r in re],
        }
    pairs = {
        "low_vs_high": ("low", "high"),
        "low_vs_low_stokes": ("low", "low_stokes"),
        "high_vs_high_stokes": ("high", "high_stokes"),
        "low_stokes_vs_high_stokes": ("low_stokes", "high_stokes"),
        "high_stokes_vs_inextensible": ("high_stokes", "inextensible"),
        "low_vs_inextensible": ("low", "inextensible"),
        "high_vs_inextensible": ("high", "inextensible"),
        "low_vs_low_dt2": ("low", "low_dt2"),
        "high_vs_high_trap": ("high", "high_trap"),
    }
    for name, (p, q) in pairs.items():
        out["differences"][name] = {
            str(g): [shape_difference(runs[p].at(g)[k], runs[q].at(g)[k], length) for k in range(2)]
            for g in GAMMAS if g > 0}
    out["material_line_angle_deg"] = {str(g): math.degrees(math.atan(1.0 / g)) for g in GAMMAS if g > 0}
    return out


def draw(runs, path):
    """2 x 2 figure: rows the two facings, columns low and high Re, shapes at gamma = 0..6 in xy;
    beneath, in grey, the nearly inextensible inertialess thread (low-Re panels, dashed) and the
    low-Re shapes (high-Re panels, solid)."""
    fig, axes = plt.subplots(2, 2, figsize=(11, 9.5), sharex=True, sharey=True)
    colours = plt.cm.viridis(np.linspace(0.0, 0.9, len(GAMMAS)))
    for row, facing in enumerate(FACINGS):
        for col, (key, under, under_style) in enumerate((("low", "inextensible", "--"), ("high", "low", "-"))):
            ax = axes[row, col]
            for g, c in zip(GAMMAS, colours):
                b = runs[under].at(g)[row]
                ax.plot(b[:, 0], b[:, 1], under_style, color="0.6", lw=1.0, zorder=1)
                x = runs[key].at(g)[row]
                ax.plot(x[:, 0], x[:, 1], "-", color=c, lw=1.4, zorder=2)
                ax.plot(x[:, 0], x[:, 1], "o", color=c, ms=3, zorder=3, label=f"$\\gamma$ = {g}" if row == 0 and col == 0 else None)
            title = "low Re: m = 0.1, $\\eta$ = 10, E = 5000" if key == "low" else "high Re: m = 1, $\\eta$ = 1, E = 2000"
            ax.set_title(f"{title}\n{FACING_NAMES[facing]}", fontsize=9)
            ax.set_aspect("equal")
            ax.grid(alpha=0.3)
            if row == 1:
                ax.set_xlabel("x (flow)")
            if col == 0:
                ax.set_ylabel("y (gradient)")
    axes[0, 0].legend(fontsize=8, loc="lower right")
    fig.suptitle("Hinch's limp thread in shear, shapes at $\\gamma$ = 0..6 (thesis Fig. 5.14)\n"
                 "grey dashed (left): a nearly inextensible thread without inertia (Hinch's limit); "
                 "grey solid (right): the low-Re shapes", fontsize=10)
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=130)
    plt.close(fig)


def _pair(v, fmt="{:.3f}"):
    return " / ".join(fmt.format(x) for x in v)


def report(res, md_path, fig_rel, command, total_wall):
    R, D = res["runs"], res["differences"]
    L = res["contour_length"]
    lines = [
        "# Hinch's limp thread in shear (thesis Fig. 5.14)",
        "",
        "## Setup",
        "",
        "A 21-subunit chain (spacing 2, rest contour length {:.0f} radii) laid out as one sine period".format(L),
        "(amplitude 5) across the shear gradient, bonds only (G = 0, bending off: E_b = 0), in simple",
        "shear of rate 1 for strain 6, both facings in one run (`systems/hinch_low_re.toml`,",
        "`systems/hinch_high_re.toml`, inertial exponential scheme, dt = 1e-3, OpenMM CPU platform).",
        "",
        "| run | m | eta | E | dt | what it isolates |",
        "|---|---|---|---|---|---|",
        "| low Re (thesis) | 0.1 | 10 | 5000 | {:.0e} | Fig. 5.14 centre right |".format(R["low"]["dt"]),
        "| high Re (thesis) | 1 | 1 | 2000 | {:.0e} | Fig. 5.14 far right |".format(R["high"]["dt"]),
        "| low Re, inertialess | - | 10 | 5000 | {:.2g} | residual inertia at low Re |".format(R["low_stokes"]["dt"]),
        "| high Re, inertialess | - | 1 | 2000 | {:.2g} | inertia at Re_max ~ 1 |".format(R["high_stokes"]["dt"]),
        "| nearly inextensible, inertialess | - | 1 | {:.0f} | {:.2g} | Hinch's inextensible limit |".format(
            INEXTENSIBLE_E, R["inextensible"]["dt"]),
        "| low Re, dt/2 | 0.1 | 10 | 5000 | {:.0e} | time-step convergence |".format(R["low_dt2"]["dt"]),
        "| high Re, trapezoidal scheme | 1 | 1 | 2000 | {:.2g} | the thesis's integrator (eq. 5.16) |".format(
            R["high_trap"]["dt"]),
        "",
        f"![Fig. 5.14]({fig_rel})",
        "",
        "## Numbers",
        "",
        "Each cell gives facing +1 / facing -1. Straightness = end-to-end distance / current contour",
        "length. Angle = end-to-end vector to the flow axis (xy projection); a material line started",
        "along y, which a straight thread of infinite aspect ratio follows (Jeffery, lambda = 1), is at",
        "atan(1/6) = {:.2f} deg at gamma = 6. Shape difference = RMS subunit distance after subtracting".format(
            res["material_line_angle_deg"]["6"]),
        "centroids, over the rest contour length {:.0f}.".format(L),
        "",
        "| run | straightness gamma 0 | straightness gamma 6 | angle at 6 (deg) | max bond strain | Re_max ours | Re_max thesis conv. | thesis Re_max |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for key in ("low", "high", "low_stokes", "high_stokes", "inextensible", "low_dt2", "high_trap"):
        r = R[key]
        re = "-" if r["reynolds_max"] is None else _pair(r["reynolds_max"], "{:.4g}")
        ret = "-" if r["reynolds_max_thesis"] is None else _pair(r["reynolds_max_thesis"], "{:.4g}")
        th = str(THESIS_RE[key]) if key in THESIS_RE else "-"
        lines.append(f"| {r['label']} | {_pair(r['straightness']['0'])} | {_pair(r['straightness']['6'], '{:.4f}')} | "
                     f"{_pair(r['angle_deg']['6'], '{:.2f}')} | {r['max_bond_strain']:.3f} | {re} | {ret} | {th} |")
    lines += [
        "",
        "Straightening over time (straightness at gamma = 0..6, facing +1 / -1):",
        "",
        "| run | " + " | ".join(f"gamma {g}" for g in GAMMAS) + " |",
        "|---|" + "---|" * len(GAMMAS),
    ]
    for key in ("low", "high", "inextensible"):
        lines.append(f"| {R[key]['label']} | " + " | ".join(_pair(R[key]['straightness'][str(g)]) for g in GAMMAS) + " |")
    lines += [
        "",
        "Shape differences (relative RMS, facing +1 / -1):",
        "",
        "| pair | gamma 1 | gamma 2 | gamma 3 | gamma 6 |",
        "|---|---|---|---|---|",
    ]
    names = {
        "low_vs_high": "low Re vs high Re (the thesis's comparison)",
        "high_vs_high_stokes": "high Re vs its inertialess twin (inertia)",
        "low_vs_low_stokes": "low Re vs its inertialess twin (residual inertia)",
        "low_stokes_vs_high_stokes": "the two inertialess twins (extensibility)",
        "high_stokes_vs_inextensible": "high-Re twin vs nearly inextensible",
        "low_vs_inextensible": "low Re vs nearly inextensible",
        "high_vs_inextensible": "high Re vs nearly inextensible",
        "low_vs_low_dt2": "low Re, dt vs dt/2 (convergence)",
        "high_vs_high_trap": "high Re, exponential vs trapezoidal scheme",
    }
    for k, label in names.items():
        d = D[k]
        lines.append(f"| {label} | " + " | ".join(_pair(d[str(g)], "{:.2g}") for g in (1, 2, 3, 6)) + " |")
    lo_hi = D["low_vs_high"]
    inertia = D["high_vs_high_stokes"]
    ext = D["low_stokes_vs_high_stokes"]
    lines += [
        "",
        "## Against the thesis",
        "",
        "| thesis (section 5.3.2, Fig. 5.14) | here |",
        "|---|---|",
        "| The thread straightens and aligns with the flow by gamma = 6 (Hinch 1976, Part II, low-Re run) | "
        "straightness at gamma 6: low Re {}, high Re {}; angle to the flow {} / {} deg (material line {:.2f}) |".format(
            _pair(R["low"]["straightness"]["6"], "{:.4f}"), _pair(R["high"]["straightness"]["6"], "{:.4f}"),
            _pair(R["low"]["angle_deg"]["6"], "{:.1f}"), _pair(R["high"]["angle_deg"]["6"], "{:.1f}"),
            res["material_line_angle_deg"]["6"]),
        "| Low Re: Re_max = 0.0119 | {} (ours {}) |".format(
            _pair(R["low"]["reynolds_max_thesis"], "{:.4f}"), _pair(R["low"]["reynolds_max"], "{:.4f}")),
        "| High Re: Re_max = 1.1937 | {} (ours {}) |".format(
            _pair(R["high"]["reynolds_max_thesis"], "{:.3f}"), _pair(R["high"]["reynolds_max"], "{:.3f}")),
        "| The low-Re run reproduces Hinch's shapes well | low Re vs a nearly inextensible thread: {} at gamma 1, {} at 2 "
        "(the high-Re run: {}, {}) |".format(
            _pair(D["low_vs_inextensible"]["1"], "{:.3f}"), _pair(D["low_vs_inextensible"]["2"], "{:.3f}"),
            _pair(D["high_vs_inextensible"]["1"], "{:.3f}"), _pair(D["high_vs_inextensible"]["2"], "{:.3f}")),
        "| At high Re the shapes differ visibly, most at gamma = 1 and 2 (inertial overshoot) | "
        "low vs high Re: {} at gamma 1, {} at 2, {} at 6 |".format(
            _pair(lo_hi["1"], "{:.3f}"), _pair(lo_hi["2"], "{:.3f}"), _pair(lo_hi["6"], "{:.3f}")),
        "",
        "## Reading",
        "",
        "* Both facings straighten (straightness from {:.3f} at gamma 0 to above {:.3f} at gamma 6) and lie".format(
            R["low"]["straightness"]["0"][0],
            min(min(R[k]["straightness"]["6"]) for k in ("low", "high")) - 0.0005),
        "  within a few degrees of the material-line angle at gamma = 6, as in Hinch's result and Fig. 5.14.",
        "* The low- and high-Re shapes differ by {} (gamma 1) and {} (gamma 2) of the thread length,".format(
            _pair(lo_hi["1"], "{:.3f}"), _pair(lo_hi["2"], "{:.3f}")),
        "  versus {} at gamma 6, when both threads are straight.".format(_pair(lo_hi["6"], "{:.3f}")),
        "* Not all of that difference is inertia. The thesis's two runs also differ in extensibility:",
        "  our bond stiffness is (pi a / 2) E against a drag 6 pi eta a, so the low-Re thread",
        "  (E / eta = 500) stretches by up to {:.0f} % under the flow's tension and the high-Re thread".format(
            100 * R["low"]["max_bond_strain"]),
        "  (E / eta = 2000) by {:.0f} %: \"E = 5000 approximates inextensibility\" does not hold at eta = 10".format(
            100 * R["high"]["max_bond_strain"]),
        "  in this model. Without inertia the two parameter sets differ by {} (gamma 1) and {} (gamma 2);".format(
            _pair(ext["1"], "{:.3f}"), _pair(ext["2"], "{:.3f}")),
        "  inertia alone (high Re vs its inertialess twin) accounts for {} and {}.".format(
            _pair(inertia["1"], "{:.3f}"), _pair(inertia["2"], "{:.3f}")),
        "  The thesis's own trapezoidal scheme gives the same high-Re shapes (difference {} at gamma 2),".format(
            _pair(D["high_vs_high_trap"]["2"], "{:.1e}")),
        "  so the small inertial effect is not an artefact of our integrator: at a Stokes number",
        "  m / (6 pi eta a) = 0.053 a subunit lags its inertialess path by little.",
        "* So in this model the thesis's high-Re thread, being stiffer relative to drag, is the closer of the two",
        "  to Hinch's inextensible thread ({} vs {} at gamma 2), the opposite of the thesis's reading.".format(
            _pair(D["high_vs_inextensible"]["2"], "{:.3f}"), _pair(D["low_vs_inextensible"]["2"], "{:.3f}")),
        "  The acceptance (\"shapes differ visibly at high Re\") holds, but through extensibility, not inertia.",
        "* The low-Re run is inertialess for practical purposes (difference to its twin {} at gamma 2)".format(
            _pair(D["low_vs_low_stokes"]["2"], "{:.1e}")),
        "  and converged in dt (dt vs dt/2: {} at gamma 2).".format(_pair(D["low_vs_low_dt2"]["2"], "{:.1e}")),
        "* Our Re_max uses the largest subunit speed over all frames: the thread's ends start at |y| = 16.8",
        "  moving with the fluid, and reach 17-18 while the thread straightens. In the thesis's convention it is",
        "  1.1-1.2 x the thesis's values; the thesis does not say how its speeds were taken.",
        "",
        "## Reproduce",
        "",
        "```",
        command,
        "```",
        "",
        f"Wall time of the whole script: {total_wall:.0f} s (seven runs of strain 6 on the OpenMM CPU platform).",
        "Raw numbers: `hinch.json` next to this file.",
        "",
    ]
    md_path.parent.mkdir(parents=True, exist_ok=True)
    md_path.write_text("\n".join(lines))


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--docs", default=str(ROOT / "docs"), help="docs folder to write figures/ and validation/ into")
    args = ap.parse_args(argv)
    t0 = time.perf_counter()
    docs = Path(args.docs)
    lo, hi, runs = thesis_runs()
    res = measure(lo, runs)
    fig = docs / "figures" / "fig5_14_hinch.png"
    draw(runs, fig)
    total = time.perf_counter() - t0
    res["wall_seconds"] = total
    md = docs / "validation" / "hinch.md"
    report(res, md, "figures/fig5_14_hinch.png", "PYTHONPATH=. python3 scripts/validate_hinch.py", total)
    (docs / "validation" / "hinch.json").write_text(json.dumps(res, indent=1))
    print(f"wrote {fig}, {md} and {md.with_suffix('.json')} in {total:.0f} s")


if __name__ == "__main__":
    main()
