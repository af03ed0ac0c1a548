"""Plots of a finished (or partial) run: orientation against strain, the orbit, the orbit constant;
for runs in a 2D field also the tracer paths and the tracers' distance from the field's origin."""

from __future__ import annotations

import json
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from openmm_fibre.io.output import read_observables  # noqa: E402

MAX_LINES = 12


def _jeffery_curves(d, show):
    """Jeffery's equation (2.2) from each particle's initial orientation, with its free-draining
    aspect ratio: the orbit a rigid copy would follow (only for a steady flow)."""
    from openmm_fibre.analysis.theory import integrate_jeffery

    attrs = d["attrs"]
    if "flow_unit_gradient" not in attrs or json.loads(attrs.get("flow_schedule", "[]")):
        return {}
    K = np.asarray(attrs["flow_unit_gradient"]) * float(attrs["flow_rate"])
    ratios = np.asarray(attrs["orbit_aspect_ratio"], float)
    s = d["strain"]
    if len(s) < 2:
        return {}
    out = {}
    for k in show:
        if np.isfinite(ratios[k]):
            out[k] = integrate_jeffery(d["orientation"][0, k], s[-1], K, ratios[k], t_eval=s)
    return out


def plot_run(folder) -> list[Path]:
    """Write orientation.png, orbit.png and orbit_constant.png into ``folder``; return their paths."""
    folder = Path(folder)
    d = read_observables(folder / "observables.h5")
    s, P, C = d["strain"], d["orientation"], d["orbit_constant"]
    names = json.loads(d["attrs"].get("particle_names", "[]"))
    n = P.shape[1]
    show = range(min(n, MAX_LINES))
    label = lambda k: f"{k}: {names[k]}" if k < len(names) else str(k)  # noqa: E731
    paths = []

    theory = _jeffery_curves(d, show)
    fig, axes = plt.subplots(3, 1, sharex=True, figsize=(8, 6.5))
    for c, ax in enumerate(axes):
        for k in show:
            line, = ax.plot(s, P[:, k, c], lw=0.9, label=label(k) if c == 0 else None)
            if k in theory:
                ax.plot(theory[k][0], theory[k][1][:, c], ls=":", lw=0.9, color=line.get_color())
        ax.set_ylabel(f"$P_{'xyz'[c]}$")
        ax.set_ylim(-1.05, 1.05)
    axes[-1].set_xlabel("strain $\\gamma$")
    axes[0].set_title("Particle orientation" + (" (dotted: Jeffery, eq. 2.2, rigid free-draining a_e)" if theory else ""))
    if n > 1:
        axes[0].legend(fontsize=7, ncol=3, loc="upper right")
    fig.tight_layout()
    paths.append(folder / "orientation.png")
    fig.savefig(paths[-1], dpi=120)
    plt.close(fig)

    fig = plt.figure(figsize=(10, 4.5))
    ax3 = fig.add_subplot(1, 2, 1, projection="3d")
    u, v = np.mgrid[0:2 * np.pi:40j, 0:np.pi:20j]
    ax3.plot_wireframe(np.cos(u) * np.sin(v), np.sin(u) * np.sin(v), np.cos(v), color="0.85", lw=0.4)
    for k in show:
        ax3.plot(P[:, k, 0], P[:, k, 1], P[:, k, 2], lw=0.9)
    ax3.set_xlabel("$P_x$ (flow)")
    ax3.set_ylabel("$P_y$ (gradient)")
    ax3.set_zlabel("$P_z$ (vorticity)")
    ax3.set_title("Orbit of the orientation vector")
    ax = fig.add_subplot(1, 2, 2)
    for k in show:
        ax.plot(P[:, k, 0], P[:, k, 1], lw=0.8)
    ax.set_aspect("equal")
    ax.set_xlim(-1.05, 1.05)
    ax.set_ylim(-1.05, 1.05)
    ax.set_xlabel("$P_x$")
    ax.set_ylabel("$P_y$")
    ax.set_title("Projection on the shear plane")
    fig.tight_layout()
    paths.append(folder / "orbit.png")
    fig.savefig(paths[-1], dpi=120)
    plt.close(fig)

    fig, ax = plt.subplots(figsize=(8, 3.5))
    for k in show:
        c = C[:, k]
        ax.plot(s, np.where(np.isfinite(c), c, np.nan), lw=0.9, label=label(k))
    ax.set_yscale("log")
    ax.set_xlabel("strain $\\gamma$")
    ax.set_ylabel("orbit constant $C$ (eq. 2.4)")
    if n > 1:
        ax.legend(fontsize=7, ncol=3)
    fig.tight_layout()
    paths.append(folder / "orbit_constant.png")
    fig.savefig(paths[-1], dpi=120)
    plt.close(fig)
    if d["attrs"].get("flow_kind") == "field":
        paths += _plot_field_run(folder, d, show, label)
    if "a2" in d and n > 1:
        paths += _plot_suspension(folder, d)
    return paths


def _plot_suspension(folder, d):
    """The suspension's orientation tensor a2 (eq. 2.7) against strain, and, with interactions,
    the contact events and the closest gap between particles."""
    s, a2 = d["strain"], d["a2"]
    interacting = "interactions" in d["attrs"]
    fig, axes = plt.subplots(2 if interacting else 1, 1, sharex=True, figsize=(8, 6 if interacting else 3.5),
                             squeeze=False)
    ax = axes[0, 0]
    for (i, j) in ((0, 0), (1, 1), (2, 2), (0, 1)):
        ax.plot(s, a2[:, i, j], lw=0.9, label=f"$a_{{{'xyz'[i]}{'xyz'[j]}}}$")
    ax.set_ylabel("orientation tensor $a_2$")
    ax.set_title(f"Suspension of {d['orientation'].shape[1]} particles")
    ax.legend(fontsize=8, ncol=4)
    if interacting:
        ax = axes[1, 0]
        gap = np.where(np.isfinite(d["min_gap"]), d["min_gap"], np.nan)
        ax.plot(s, gap, lw=0.9, color="k", label="closest gap between particles")
        ax.set_ylabel("closest gap (a)")
        ax2 = ax.twinx()
        ax2.step(s, d["contacts"], where="post", color="tab:red", lw=0.8)
        ax2.set_ylabel("contact events", color="tab:red")
    axes[-1, 0].set_xlabel("strain $\\gamma$")
    fig.tight_layout()
    path = folder / "suspension.png"
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return [path]


def _plot_field_run(folder, d, show, label):
    """Tracer (subunit 0) paths in field units, and their distance from the field origin (the
    Couette radius) against strain."""
    info = json.loads(d["attrs"]["flow_field"])
    scale = float(info["scale"])
    s, T = d["strain"], d["tracer"] / scale
    fig, (ax, ax2) = plt.subplots(1, 2, figsize=(11, 4.5))
    per = info.get("periodic_x")
    for k in show:
        x = T[:, k, 0]
        if per:
            x0, x1 = per
            x = x0 + np.mod(x - x0, x1 - x0)
            jumps = np.flatnonzero(np.abs(np.diff(x)) > 0.5 * (x1 - x0))
            x = np.insert(x, jumps + 1, np.nan)
            y = np.insert(T[:, k, 1], jumps + 1, np.nan)
        else:
            y = T[:, k, 1]
        ax.plot(x, y, lw=0.7, label=label(k))
    ax.set_aspect("equal")
    ax.set_xlabel("x (field units)")
    ax.set_ylabel("y (field units)")
    ax.set_title(f"Tracer paths in the {info['field']} field")
    for k in show:
        ax2.plot(s, np.hypot(T[:, k, 0], T[:, k, 1]), lw=0.8, label=label(k))
    ax2.set_xlabel("strain $\\gamma$ (" + info.get("reference", "") + ")")
    ax2.set_ylabel("tracer distance from the origin (field units)")
    if len(list(show)) > 1:
        ax2.legend(fontsize=7)
    fig.tight_layout()
    path = folder / "tracers.png"
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return [path]
