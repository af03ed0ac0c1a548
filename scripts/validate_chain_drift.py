"""A lone flexible chain fibre's orbit drift in the periodic cell (thesis Figs. 3.15-3.16, spec AC12).

The thesis's set-up: one elastic fibre of 16 touching beads (a_r 16.9) in the Lees-Edwards cell of
side 33.8, its own periodic images in the wake (single reflection, physical sign, window of the
cell side), no lubrication (a lone fibre never comes within 0.2a of its images here). Started at
orbit constant C = 3 (the thesis's "initially low" C in its inverted convention) and at C = 0.3,
moduli E = 0.525e9 (imaginary), 2e9 (nylon), 5.2e9 (vinylon, G = 1.9e9) and 75e9 (glass), G from
nu = 0.35 otherwise; both joint modes at d_gamma = 0.01, and d_gamma = 0.005 from C = 3. Measured:
d ln C / d gamma over the first two Jeffery orbits (a least-squares slope of ln C against strain),
the log-log slope of the rate against E (the thesis's eq. 3.34 asks for -1), and the largest joint
angle. C decreasing means drifting towards the vorticity axis (C = 0), as the thesis reports.

Writes docs/validation/chain_drift.md (+ .json) and docs/figures/chain_drift.png; each finished run
is kept in the JSON, and a rerun skips the runs already there (--fresh starts over).

    python3 scripts/validate_chain_drift.py     # about 30 min on one core
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from openmm_fibre.analysis.orientation import orbit_constant  # noqa: E402
from openmm_fibre.chain.engine import ChainEngine, ChainMethod  # noqa: E402
from openmm_fibre.chain.geometry import ChainFibre  # noqa: E402
from openmm_fibre.flows.cell import PeriodicCell  # noqa: E402
from openmm_fibre.flows.linear import SimpleShear  # noqa: E402
from openmm_fibre.interactions.pairs import Interactions  # noqa: E402

AR, SIDE = 16.9, 33.8
CELL = PeriodicCell((SIDE,) * 3)
ORBIT = 2 * np.pi * (AR + 1 / AR)
RIGID = ("rigid", None, None)   # the control: what the images alone do to the orbit
MATERIALS = [("imaginary", 0.525e9, 0.525e9 / 2.7), ("nylon", 2e9, 2e9 / 2.7), ("vinylon", 5.2e9, 1.9e9),
             ("glass", 75e9, 75e9 / 2.7)]


def start_orientation(C):
    """P in the y-z plane (phi = 90 deg from the flow direction) with orbit constant C (eq. 2.4)."""
    lo, hi = 1e-6, np.pi / 2 - 1e-6
    for _ in range(100):   # C grows with the angle from the vorticity axis z
        mid = 0.5 * (lo + hi)
        if orbit_constant(np.array([0.0, np.sin(mid), np.cos(mid)]), AR) < C:
            lo = mid
        else:
            hi = mid
    return np.array([[0.0, np.sin(lo), np.cos(lo)]])


def drift(name, E, G, mode, C0, dt, orbits=2.0):
    method = ChainMethod() if E is None else ChainMethod(mode=mode, E=E, G=G)
    e = ChainEngine(ChainFibre(E=E, G=G), [[SIDE / 2] * 3], start_orientation(C0), SimpleShear(), 1.0, dt,
                    method, Interactions(wake=True, wake_window=SIDE), CELL)
    every = max(1, int(round(0.5 / dt)))
    n_out = int(round(orbits * ORBIT / (every * dt)))
    t, C, joint = [0.0], [float(orbit_constant(e.orientations[0], AR))], 0.0
    t0 = time.perf_counter()
    for _ in range(n_out):
        e.step(every)
        t.append(e.strain)
        C.append(float(orbit_constant(e.orientations[0], AR)))
        if E is not None:
            joint = max(joint, float(np.linalg.norm(e.rho, axis=-1).max()))
    t, C = np.array(t), np.array(C)
    rate = float(np.polyfit(t, np.log(C), 1)[0])
    return {"material": name, "E": E, "G": G, "mode": mode, "C_start": C0, "dt": dt, "strain": float(t[-1]),
            "C_end": float(C[-1]), "dlnC_dgamma": rate, "max_joint_angle": joint,
            "wall_s": time.perf_counter() - t0, "series": [t.tolist(), C.tolist()]}


def plan():
    for dt in (0.01, 0.005):
        for C0 in ((3.0, 0.3) if dt == 0.01 else (3.0,)):
            yield RIGID + ("rigid", C0, dt)
    for mode in ("thesis", "consistent"):
        for C0 in (3.0, 0.3):
            for name, E, G in MATERIALS:
                yield name, E, G, mode, C0, 0.01
        for name, E, G in MATERIALS:
            yield name, E, G, mode, 3.0, 0.005


def key(r):
    return (r["material"], r["mode"], r["C_start"], r["dt"])


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--fresh", action="store_true", help="ignore the runs already in the JSON")
    ap.add_argument("--out", default=str(ROOT / "docs"))
    args = ap.parse_args(argv)
    out = Path(args.out)
    path = out / "validation" / "chain_drift.json"
    done = {} if args.fresh or not path.exists() else {key(r): r for r in json.loads(path.read_text())["runs"]}
    runs = []
    todo = list(plan())
    for k, (name, E, G, mode, C0, dt) in enumerate(todo):
        if (name, mode, C0, dt) in done:
            runs.append(done[(name, mode, C0, dt)])
            continue
        r = drift(name, E, G, mode, C0, dt)
        runs.append(r)
        print(f"[{k + 1}/{len(todo)}] {name} {mode} C0 {C0:g} dt {dt:g}: d ln C/d gamma {r['dlnC_dgamma']:.3e}, "
              f"C {C0:g} -> {r['C_end']:.4f}, joints {r['max_joint_angle']:.2e} rad ({r['wall_s']:.0f} s)",
              file=sys.stderr, flush=True)
        path.write_text(json.dumps({"command": "python3 scripts/validate_chain_drift.py", "runs": runs}, indent=1))
    write(runs, out)


def write(runs, out):
    from matplotlib.figure import Figure

    fig = Figure(figsize=(11, 4))
    ax1, ax2 = fig.subplots(1, 2)
    for r in runs:
        if r["dt"] == 0.01 and "series" in r and (r["mode"] == "thesis" or r["material"] == "rigid"):
            ax1.semilogy(*r["series"], lw=0.8, ls="-" if r["mode"] == "thesis" else "--",
                         label=f"{r['material']} {r['mode']} C0 {r['C_start']:g}")
    ax1.set_xlabel("strain")
    ax1.set_ylabel("orbit constant C (eq. 2.4)")
    ax1.legend(fontsize=5, ncol=2)
    for mode, mk in (("thesis", "o"), ("consistent", "s")):
        sel = [r for r in runs if r["mode"] == mode and r["C_start"] == 3.0 and r["dt"] == 0.01]
        ax2.loglog([r["E"] for r in sel], [abs(r["dlnC_dgamma"]) + 1e-16 for r in sel], mk, label=f"{mode}, C0 3")
    ax2.set_xlabel("E")
    ax2.set_ylabel("|d ln C / d gamma|")
    ax2.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(out / "figures" / "chain_drift.png", dpi=110)
    L = ["## A lone flexible fibre's orbit drift in the periodic cell (Figs. 3.15-3.16, AC12)", "",
         "Produced by `python3 scripts/validate_chain_drift.py`. One fibre of 16 touching beads (a_r 16.9) at the "
         "centre of the Lees-Edwards cell of side 33.8, its own periodic images in the wake (single reflection, "
         "physical sign, window 33.8), no lubrication; d ln C / d gamma is the least-squares slope of ln C over "
         "the first two Jeffery orbits (213 strain). C falling means drifting towards the vorticity axis.", "",
         "| material | E | G | mode | C start | d_gamma | C after 2 orbits | d ln C / d gamma | largest joint angle (rad) |",
         "|---|---:|---:|---|---:|---:|---:|---:|---:|"]
    for r in runs:
        L.append(f"| {r['material']} | {r['E'] or 0:.3g} | {r['G'] or 0:.3g} | {r['mode']} | {r['C_start']:g} | {r['dt']:g} | "
                 f"{r['C_end']:.5f} | {r['dlnC_dgamma']:.3e} | {r['max_joint_angle']:.2e} |")
    L += [""]
    rigid = {(r["C_start"], r["dt"]): r["dlnC_dgamma"] for r in runs if r["material"] == "rigid"}
    for (C0, dt), rate in sorted(rigid.items()):
        L.append(f"- rigid fibre (the control: its images alone), C start {C0:g}, d_gamma {dt:g}: d ln C / d gamma = "
                 f"{rate:.3e}.")
    for mode in ("thesis", "consistent"):
        for C0 in (3.0, 0.3):
            sel = [r for r in runs if r["mode"] == mode and r["C_start"] == C0 and r["dt"] == 0.01]
            rates = np.array([r["dlnC_dgamma"] for r in sel])
            if len(sel) == len(MATERIALS) and np.all(rates != 0) and (np.all(rates > 0) or np.all(rates < 0)):
                slope = np.polyfit(np.log([r["E"] for r in sel]), np.log(np.abs(rates)), 1)[0]
                L.append(f"- {mode} mode, C start {C0:g}: log-log slope of |rate| against E = {slope:.2f} "
                         "(eq. 3.34: -1).")
            elif len(sel) == len(MATERIALS):
                L.append(f"- {mode} mode, C start {C0:g}: the rates change sign across E, so no power law.")
        for name, _, _ in MATERIALS:
            pair = {r["dt"]: r["dlnC_dgamma"] for r in runs if r["mode"] == mode and r["C_start"] == 3.0
                    and r["material"] == name}
            if 0.01 in pair and 0.005 in pair and pair[0.01] != 0:
                L.append(f"- {mode} mode, {name}, C start 3: halving d_gamma changes the rate by "
                         f"{100 * (pair[0.005] / pair[0.01] - 1):+.1f} %.")
    L += [""]
    for (C0, dt), rate in sorted(rigid.items()):
        flex = [r for r in runs if r["material"] != "rigid" and r["C_start"] == C0 and r["dt"] == dt]
        if flex:
            dev = max(abs(r["dlnC_dgamma"] - rate) for r in flex)
            L.append(f"- C start {C0:g}, d_gamma {dt:g}: the flexible fibres' rates differ from the rigid control's by "
                     f"at most {dev:.2e}; largest joint angle {max(r['max_joint_angle'] for r in flex):.1e} rad.")
    L += ["", "Reading. The fibre (chord 30, 32 with the end beads) nearly spans the cell of side 33.8, so its own "
          "images come within a bead diameter of its ends whenever it lies near the flow direction. From C = 0.3 "
          "(an orbit near the vorticity axis, away from its images) every material drifts exactly as the rigid "
          "control does, the images' own effect: no drift from flexibility, and no E dependence (eq. 3.34's "
          "slope -1 is not reproduced). From C = 3 the orbit passes through the flow direction, where the images "
          "act strongly and C (eq. 2.4) is ill-conditioned; the rigid control itself ends at very different C "
          "when d_gamma is halved, so those rates measure the images and the step, not the stiffness. The joints "
          "bend by at most about 4e-7 rad in either mode: as in free space (docs/validation/chain.md), neither "
          "reading of the joints reproduces the drift of Figs. 3.15-3.16, as the spec's errata predicted (A7, A14).",
          "", "![drift](../figures/chain_drift.png)", ""]
    (out / "validation" / "chain_drift.md").write_text("\n".join(L) + "\n")
    print("\n".join(L))


if __name__ == "__main__":
    main()
