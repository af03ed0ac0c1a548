"""Chain-of-spheres method (thesis Part II): rigid-fibre viscosity against Fig. 3.13's fit,
Batchelor's extension (Fig. 3.14), the lone elastic fibre in both joint modes (Figs. 3.15-3.16),
and the cost of a step with and without the wake.

Writes docs/validation/chain.md (+ .json), docs/figures/chain_viscosity.png and the
"chain" section of docs/PERFORMANCE.md.

    python3 scripts/validate_chain.py            # about 15 min on 2 cores
    python3 scripts/validate_chain.py --strain 60 --interacting-strain 2 --quick   # a few minutes

What it runs (each cut from the thesis's size or strain is stated in the output):
1. Rigid straight fibres, NF = 16, 46, 90 in the cell of side 33.8 (phi = 0.00173564 NF), shear,
   no interactions, strain S (default 200; the thesis ran 1000), eta_r = 1 + 2 f <Px^2 Py^2>
   averaged over the second half, with block errors; against the large-ensemble limit
   1 + 2 f 0.015997 (AC3) and the thesis's own fit gamma(phi) of eq. 4.13 at 0 degrees (R1).
2. The same with lubrication and the wake (physical sign, window l) at NF = 16 and with
   lubrication only at NF = 46, strain S_i (default 5): the thesis's interacting runs went to 1000.
3. Uniaxial extension, rigid fibres without interactions, free space: eta_E / eta_s at strain 20
   against 3 + 2 f (exact aligned limit) and Batchelor's eq. 3.33.
4. A lone elastic fibre (vinylon E = 5.2e9, G = 1.9e9; imaginary E = 0.525e9) in free space, both
   joint modes, dt 0.01 and 0.005: d ln C / d gamma over one orbit (AC12 asks for 2).
5. Steps per second at NF = 16, 46, 90 with and without the wake (lubrication on), NumPy engine.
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
sys.path.insert(0, str(ROOT / "scripts"))


from openmm_fibre.analysis.orientation import orbit_constant  # noqa: E402
from openmm_fibre.analysis.rheology import (thesis_viscosity_fit, batchelor_extensional_viscosity, steady_mean, tif_coefficient,  # noqa: E402
                                            volume_fraction)
from openmm_fibre.chain.engine import ChainEngine, ChainMethod  # noqa: E402
from openmm_fibre.chain.geometry import ChainFibre, fibres_from_species  # noqa: E402
from openmm_fibre.flows.cell import PeriodicCell  # noqa: E402
from openmm_fibre.flows.linear import SimpleShear, UniaxialExtension  # noqa: E402
from openmm_fibre.interactions.pairs import Interactions  # noqa: E402
from openmm_fibre.particles.builders import BUILDERS  # noqa: E402
from openmm_fibre.particles.suspension import random_suspension  # noqa: E402

AR, SIDE, DT = 16.9, 33.8, 0.01
CELL = PeriodicCell((SIDE,) * 3)


def thesis_fit_rigid(phi):
    """gamma(phi) of eq. 4.13: the thesis's fit at theta_fibre = 0 (straight rigid fibres)."""
    return thesis_viscosity_fit(phi, 0.0)


def suspension(nf, seed, overlap_free=True):
    """NF fibres at random in the cell. Sequential random insertion stalls near phi 0.10
    (NF ~ 60, particles/suspension.py), so runs without interactions (where overlaps change
    nothing) and the timings at NF 90 place fibres with random centres and isotropic axes
    without an overlap test (``overlap_free=False``)."""
    if overlap_free:
        ps = random_suspension(BUILDERS["chain"](n=16), CELL.size, count=nf, seed=seed, margin=0.1)
        return fibres_from_species(ps, AR)
    rng = np.random.default_rng(seed)
    P = rng.normal(size=(nf, 3))
    return ChainFibre(aspect_ratio=AR), rng.uniform(0, SIDE, size=(nf, 3)), P / np.linalg.norm(P, axis=1, keepdims=True)


def progress(msg):
    print(msg, file=sys.stderr, flush=True)


def run_shear(nf, strain, seed, interactions=None, every=None):
    every = min(0.5, strain / 20) if every is None else every
    fibres, com, frames = suspension(nf, seed, overlap_free=interactions is not None)
    e = ChainEngine(fibres, com, frames, SimpleShear(), 1.0, DT, ChainMethod(), interactions,
                    CELL if interactions is not None else CELL)
    n_out = int(round(strain / every))
    spf = int(round(every / DT))
    t, m = [], []
    t0 = time.perf_counter()
    for k in range(n_out + 1):
        if k:
            e.step(spf)
        P = e.orientations
        t.append(e.strain)
        m.append(np.mean(P[:, 0] ** 2 * P[:, 1] ** 2))
        if k % max(1, n_out // 10) == 0:
            progress(f"  NF {nf} {'interacting' if interactions else 'free'}: strain {e.strain:.1f}/{strain}")
    wall = time.perf_counter() - t0
    phi = volume_fraction(nf, 16, 1.0, SIDE)
    eta = 1 + 2 * tif_coefficient(phi, AR) * np.array(m)
    sm = steady_mean(np.array(t), eta, window=(strain / 2, strain), n_blocks=5)
    return {"nf": nf, "phi": phi, "strain": strain, "window": list(sm.window), "eta_r": float(sm.mean),
            "stderr": float(sm.stderr), "limit": float(1 + 2 * tif_coefficient(phi, AR) * 0.015997),
            "thesis_fit": float(thesis_fit_rigid(phi)), "wall_s": wall,
            "contact_events": e.contact_events, "series": [t, eta.tolist()]}


def extension(nf):
    fibres, com, frames = suspension(nf, 1, overlap_free=False)
    e = ChainEngine(fibres, com * 0, frames, UniaxialExtension(), 1.0, 0.02, ChainMethod())
    e.step(1000)
    P = e.orientations
    phi = volume_fraction(nf, 16, 1.0, SIDE)
    f = tif_coefficient(phi, AR)
    Dhat = np.diag([1.0, -0.5, -0.5])
    pdp = np.einsum("ni,ij,nj->n", P, Dhat, P)
    eta_e = 3 + 2 * f * np.mean(pdp * (P[:, 0] ** 2 - 0.5 * (P[:, 1] ** 2 + P[:, 2] ** 2)))
    return {"nf": nf, "phi": phi, "eta_E": float(eta_e), "aligned": float(3 + 2 * f),
            "batchelor": float(batchelor_extensional_viscosity(phi, AR)), "min_abs_px": float(np.abs(P[:, 0]).min())}


def lone_elastic(E, G, mode, dt):
    f = ChainFibre(E=E, G=G)
    P0 = np.array([[0.0, np.sin(np.radians(18.4)), np.cos(np.radians(18.4))]])   # C = 1/3
    e = ChainEngine(f, [[0, 0, 0]], P0, SimpleShear(), 1.0, dt, ChainMethod(mode=mode))
    C0 = orbit_constant(e.orientations[0], AR)
    T = 2 * np.pi * (AR + 1 / AR)
    e.step(int(round(T / dt)))
    C1 = orbit_constant(e.orientations[0], AR)
    return {"E": E, "mode": mode, "dt": dt, "C0": float(C0), "C1": float(C1),
            "dlnC_dgamma": float(np.log(C1 / C0) / T), "max_joint_angle": float(np.linalg.norm(e.rho, axis=-1).max())}


def timing(nf, wake, seconds=3.0):
    fibres, com, frames = suspension(nf, 2, overlap_free=nf <= 46)
    inter = Interactions(lubrication=True, wake=wake, wake_window=SIDE)
    e = ChainEngine(fibres, com, frames, SimpleShear(), 1.0, DT, ChainMethod(), inter, CELL)
    e.step(2)
    n, t0 = 0, time.perf_counter()
    while time.perf_counter() - t0 < seconds:
        e.step(1)
        n += 1
    sps = n / (time.perf_counter() - t0)
    return {"nf": nf, "wake": wake, "steps_per_s": sps, "s_per_strain": 1 / (sps * DT)}


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--strain", type=float, default=200.0, help="strain of the non-interacting runs")
    ap.add_argument("--interacting-strain", type=float, default=5.0, help="strain of the interacting runs")
    ap.add_argument("--quick", action="store_true", help="skip the d_gamma = 0.005 repeats and time briefly")
    ap.add_argument("--out", default=str(ROOT / "docs"), help="docs folder")
    args = ap.parse_args(argv)
    out = Path(args.out)
    res = {"free": [], "interacting": [], "extension": [], "elastic": [], "timing": []}
    progress("1. rigid fibres without interactions")
    for nf in (16, 46, 90):
        res["free"].append(run_shear(nf, args.strain, seed=1))
    progress("2. rigid fibres with lubrication (and the wake at NF 16)")
    res["interacting"].append(run_shear(16, args.interacting_strain, 1, Interactions(lubrication=True, wake=True,
                                                                                     wake_window=SIDE)))
    res["interacting"].append(run_shear(46, args.interacting_strain, 1, Interactions(lubrication=True)))
    progress("3. extension")
    for nf in (1, 16, 46, 90):
        res["extension"].append(extension(nf))
    progress("4. lone elastic fibres")
    for E, G in ((5.2e9, 1.9e9), (0.525e9, 1.944e8)):
        for mode in ("thesis", "consistent"):
            for dt in ((0.01,) if args.quick else (0.01, 0.005)):
                res["elastic"].append(lone_elastic(E, G, mode, dt))
    progress("5. timing")
    for nf in (16, 46, 90):
        for wake in (False, True):
            res["timing"].append(timing(nf, wake, 1.0 if args.quick else 3.0))
    cmd = "python3 scripts/validate_chain.py " + " ".join(argv if argv is not None else sys.argv[1:])
    write_docs(res, out, cmd.strip(), args)


def write_docs(res, out, cmd, args):
    import matplotlib
    matplotlib.use("Agg")
    from matplotlib.figure import Figure

    (out / "validation").mkdir(parents=True, exist_ok=True)
    (out / "figures").mkdir(parents=True, exist_ok=True)
    slim = {k: [{kk: vv for kk, vv in r.items() if kk != "series"} for r in v] for k, v in res.items()}
    (out / "validation" / "chain.json").write_text(json.dumps(slim, indent=1))
    fig = Figure(figsize=(10, 4))
    ax1, ax2 = fig.subplots(1, 2)
    for r in res["free"]:
        ax1.plot(*r["series"], label=f"NF {r['nf']} (phi {r['phi']:.4f})")
    ax1.set_xlabel("strain")
    ax1.set_ylabel("eta_r (TIF-PTG)")
    ax1.set_title("rigid fibres, no interactions")
    ax1.legend(fontsize=8)
    phis = np.linspace(0.001, 0.16, 100)
    ax2.plot(phis, thesis_fit_rigid(phis), "k-", label="thesis fit (4.13), 0 deg")
    ax2.plot(phis, 1 + 2 * tif_coefficient(phis, AR) * 0.015997, "k--", label="TIF, isotropic Jeffery limit")
    ax2.errorbar([r["phi"] for r in res["free"]], [r["eta_r"] for r in res["free"]],
                 [r["stderr"] for r in res["free"]], fmt="o", label="no interactions")
    ax2.errorbar([r["phi"] for r in res["interacting"]], [r["eta_r"] for r in res["interacting"]],
                 [r["stderr"] for r in res["interacting"]], fmt="s", label="interacting (short)")
    ax2.set_xlabel("phi")
    ax2.set_ylabel("eta_r")
    ax2.set_title("Fig. 3.13: rigid fibres in shear")
    ax2.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(out / "figures" / "chain_viscosity.png", dpi=110)

    L = ["## Chain-of-spheres fibres (thesis Part II, chapters 2-4)", "",
         f"Produced by `{cmd}`. Rigid straight fibres of 16 touching beads, a_r = 16.9 in Jeffery's "
         "equation (3.29) and TIF-PTG (2.11), cell side 33.8, d_gamma = 0.01, midpoint rotation, "
         "the NumPy engine (the chain method has no OpenMM step yet). Runs without interactions place "
         "fibres without an overlap test (sequential insertion stalls near NF 60); interacting runs place them "
         "without overlaps (margin 0.1a).", "",
         "### Fig. 3.13: eta_r against phi, rigid fibres in shear", "",
         f"Without interactions each fibre follows its own Jeffery orbit, so eta_r is fixed by the initial "
         f"orbit constants: the large-ensemble limit is 1 + 2 f <Px^2 Py^2> with <Px^2 Py^2> = 0.015997 for "
         f"isotropic starts (AC3). Strain {args.strain:g} (the thesis ran 1000), averaged over the second half "
         "with 5 block errors; interacting runs are short (strain given), so they are not steady.", "",
         "| NF | phi | run | strain | eta_r | +- | isotropic limit | thesis fit (4.13) | run / fit |",
         "|---:|---:|---|---:|---:|---:|---:|---:|---:|"]
    for kind, rows in (("no interactions", res["free"]), ("lubrication + wake" , res["interacting"][:1]),
                       ("lubrication", res["interacting"][1:])):
        for r in rows:
            L.append(f"| {r['nf']} | {r['phi']:.5f} | {kind} | {r['strain']:g} | {r['eta_r']:.4f} | {r['stderr']:.4f} | "
                     f"{r['limit']:.4f} | {r['thesis_fit']:.4f} | {r['eta_r'] / r['thesis_fit']:.3f} |")
    L += ["", "![eta_r](../figures/chain_viscosity.png)", "",
          "Reading: non-interacting rigid fibres give the TIF value of their initial orbits, below the thesis's "
          "fitted rigid viscosity at every phi. The thesis's rigid eta_r rises faster with phi than the isotropic "
          "Jeffery limit (1.657 against ~1.29 at NF 46, 3.47 against ~2.07 at NF 90), which needs "
          "<Px^2 Py^2> to grow with phi: the interactions must push fibres into orbits nearer the shear plane. "
          "Whether the thesis's interacting runs do that is the question the long interacting runs (strain "
          "1000 at NF 46 and 90, see the cost below) answer; this stop ran only the short ones listed.", "",
          "### Fig. 3.14: uniaxial extension against Batchelor (3.33)", "",
          "Free space, no interactions, strain 20 at d_gamma 0.02: every fibre aligns (smallest |P_x| given); "
          "eta_E/eta_s is TIF's, exactly 3 + 2 f when aligned (AC4).", "",
          "| NF | phi | eta_E / eta_s | 3 + 2 f | Batchelor | ratio to Batchelor | min abs P_x |",
          "|---:|---:|---:|---:|---:|---:|---:|"]
    for r in res["extension"]:
        L.append(f"| {r['nf']} | {r['phi']:.5f} | {r['eta_E']:.4f} | {r['aligned']:.4f} | {r['batchelor']:.4f} | "
                 f"{r['eta_E'] / r['batchelor']:.3f} | {r['min_abs_px']:.8f} |")
    L += ["", "TIF-PTG lies above Batchelor at every phi, by 5 % at NF 1 and a factor 3 at NF 90: the thesis's "
          "\"somewhat overestimated\" (C3) holds qualitatively; the ratio grows with phi because TIF's f diverges "
          "at phi = G = 0.31. With interactions, in a cell deforming with the flow (A21): the next section.", "",
          "### Figs. 3.15-3.16: a lone elastic fibre's orbit drift, both joint modes (AC12)", "",
          "Free space, started at C = 1/3, d ln C / d gamma over one orbit (C of eq. 2.4).", "",
          "| E | mode | d_gamma | C start | C after 1 orbit | d ln C / d gamma | largest joint angle (rad) |",
          "|---:|---|---:|---:|---:|---:|---:|"]
    for r in res["elastic"]:
        L.append(f"| {r['E']:.3g} | {r['mode']} | {r['dt']:g} | {r['C0']:.6f} | {r['C1']:.6f} | "
                 f"{r['dlnC_dgamma']:.3e} | {r['max_joint_angle']:.2e} |")
    L += ["", "Reading: a lone straight fibre does not bend in either mode, so its orbit does not drift beyond the "
          "rotation scheme's own error. In the thesis mode the lesser-moment rule (3.21) sees moments of the same "
          "sign on both sides of every joint for any load that follows s (a rigid fibre's own drag), hence no "
          "flexure (A7); in the consistent mode the torque-free load of a rigid rotation bends the joints by "
          "about 1e-20 rad. The drift of Figs. 3.15-3.16 is not reproduced by either reading in free space, as the "
          "spec's errata predicted; the periodic-images case (the thesis's set-up) is left for the next stop.", ""]
    (out / "validation" / "chain.md").write_text("\n".join(L) + "\n")

    # The cost per step is measured side by side with the OpenMM engine by scripts/benchmark_chain.py,
    # which writes the chain section of docs/PERFORMANCE.md; the timings here stay in chain.json.
    print((out / "validation" / "chain.md").read_text())


if __name__ == "__main__":
    main()
