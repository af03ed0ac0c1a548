"""Plots of a finished (or partial) run: orientation against strain, the orbit, the orbit constant;
for suspensions the orientation tensor; for runs in a 2D field the tracer paths inside the flow
domain's boundary and the tracers' distance from the field's origin.

Figures are :class:`matplotlib.figure.Figure` objects drawn on their own Agg canvas: importing
this module or plotting never selects a backend, imports pyplot or registers a figure with it,
so a notebook that uses it keeps its own backend and figure list. The ``*_figure`` functions
return the figure (a notebook shows it as it is); :func:`plot_run` writes them all as PNG files.

Particles without an orientation (one-subunit spheres: NaN orientation and orbit constant) are
left out of the orientation plots, and the plots say so.
"""

from __future__ import annotations

import inspect
import json
import textwrap
import tomllib
from pathlib import Path

import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.collections import LineCollection
from matplotlib.figure import Figure
from matplotlib.lines import Line2D
from matplotlib.ticker import MaxNLocator

from openmm_fibre.io.output import read_observables

__all__ = ["plot_run", "orientation_figure", "orbit_figure", "orbit_constant_figure", "suspension_figure",
           "tracers_figure", "field_boundary"]

#: At most this many particles are drawn in the per-particle plots (the first ones with an orientation):
#: one colour each from matplotlib's ten-colour cycle, the same particle in the same colour everywhere.
MAX_LINES = 10
DPI = 120
_NO_ORIENTATION = "no particle has an orientation: one-subunit spheres"


def _figure(**kwargs) -> Figure:
    """A figure on its own Agg canvas: nothing global (backend, pyplot's figure list) is touched."""
    fig = Figure(layout="constrained", **kwargs)
    FigureCanvasAgg(fig)
    return fig


def _names(d) -> list[str]:
    return json.loads(d["attrs"].get("particle_names", "[]"))


def _label(d, k) -> str:
    names = _names(d)
    return f"{k}: {names[k]}" if k < len(names) else str(k)


def _oriented(d) -> np.ndarray:
    """Indices of the particles with a defined orientation in at least one frame."""
    P = np.asarray(d["orientation"], float)
    return np.flatnonzero(np.isfinite(P).all(axis=2).any(axis=0))


def _shown(d) -> tuple[list[int], str]:
    """The particles drawn (first :data:`MAX_LINES` with an orientation) and a note on the rest."""
    n = d["orientation"].shape[1]
    ok = _oriented(d)
    notes = []
    if len(ok) == 0:
        return [], _NO_ORIENTATION
    if len(ok) < n:
        notes.append(f"{n - len(ok)} without an orientation left out")
    if len(ok) > MAX_LINES:
        notes.append(f"first {MAX_LINES} of {len(ok)} shown")
    return [int(k) for k in ok[:MAX_LINES]], "; ".join(notes)


def _title(text, note):
    return f"{text}\n({note})" if note else text


def _empty(ax, note, strain=None):
    """Say on an axes why it is empty (keeping the run's strain range on its x axis)."""
    ax.text(0.5, 0.7, note, transform=ax.transAxes, ha="center", va="center", color="0.4",
            bbox={"facecolor": "white", "edgecolor": "none"})
    if strain is not None and len(strain) > 1 and strain[-1] > strain[0]:
        ax.set_xlim(strain[0], strain[-1])


def _jeffery_curves(d, show) -> dict:
    """Jeffery's equation (2.2) from each particle's initial orientation, with its free-draining
    aspect ratio: the orbit a rigid copy would follow (only for a steady linear flow, and only for
    particles with a finite aspect ratio and an orientation at the first frame)."""
    from openmm_fibre.analysis.theory import integrate_jeffery

    attrs = d["attrs"]
    if "flow_unit_gradient" not in attrs or json.loads(attrs.get("flow_schedule", "[]")):
        return {}
    s = np.asarray(d["strain"], float)
    if len(s) < 2 or np.any(np.diff(s) <= 0):
        return {}  # the integrator needs increasing output times
    K = np.asarray(attrs["flow_unit_gradient"], float) * float(attrs["flow_rate"])
    ratios = np.atleast_1d(np.asarray(attrs.get("orbit_aspect_ratio", []), float))
    out = {}
    for k in show:
        P0 = np.asarray(d["orientation"][0, k], float)
        if k < len(ratios) and np.isfinite(ratios[k]) and ratios[k] > 0 and np.all(np.isfinite(P0)):
            # Integrated from strain 0: shift the run's strains (a run may not start at 0).
            t, P = integrate_jeffery(P0, s[-1] - s[0], K, ratios[k], t_eval=s - s[0])
            out[k] = (t + s[0], P)
    return out


# ----------------------------------------------------------------------------- orientation

def orientation_figure(d) -> Figure:
    """P_x, P_y, P_z against strain; Jeffery's orbit (eq. 2.2) of a rigid copy dashed on top.

    Parameters
    ----------
    d : dict
        :func:`~openmm_fibre.io.output.read_observables` of a run.
    """
    s, P = d["strain"], d["orientation"]
    show, note = _shown(d)
    theory = _jeffery_curves(d, show)
    fig = _figure(figsize=(9.5, 6.5))
    axes = fig.subplots(3, 1, sharex=True)
    handles = []
    for c, ax in enumerate(axes):
        for k in show:
            colour = f"C{k % 10}"
            # Wide and pale under the theory's thin dashes: both stay visible where they agree.
            line, = ax.plot(s, P[:, k, c], lw=2.2, alpha=0.55, color=colour, zorder=2, label=_label(d, k))
            if c == 0:
                handles.append(line)
            if k in theory:
                ax.plot(theory[k][0], theory[k][1][:, c], ls=(0, (4, 3)), lw=1.0, color=colour, zorder=3)
        ax.set_ylabel(f"$P_{'xyz'[c]}$")
        ax.set_ylim(-1.05, 1.05)
        ax.axhline(0.0, color="0.85", lw=0.6, zorder=1)
    if not show:
        _empty(axes[1], _NO_ORIENTATION, s)
    axes[-1].set_xlabel("strain $\\gamma$")
    axes[0].set_title(_title("Particle orientation", note))
    if theory:
        handles.append(Line2D([], [], ls=(0, (4, 3)), lw=1.0, color="0.2",
                              label="Jeffery, eq. 2.2\n(rigid, free-draining $a_e$)"))
    if handles:
        fig.legend(handles=handles, loc="outside right upper", fontsize=8)
    return fig


def orbit_figure(d) -> Figure:
    """The orientation vector's path on the unit sphere and its projection on the shear plane
    (circle: first frame)."""
    P = d["orientation"]
    show, note = _shown(d)
    fig = _figure(figsize=(11, 4.8))
    ax3 = fig.add_subplot(1, 2, 1, projection="3d")
    u, v = np.mgrid[0:2 * np.pi:40j, 0:np.pi:20j]
    ax3.plot_wireframe(np.cos(u) * np.sin(v), np.sin(u) * np.sin(v), np.cos(v), color="0.85", lw=0.4)
    ax = fig.add_subplot(1, 2, 2)
    handles = []
    for k in show:
        colour = f"C{k % 10}"
        ax3.plot(P[:, k, 0], P[:, k, 1], P[:, k, 2], lw=0.9, color=colour)
        handles.append(ax.plot(P[:, k, 0], P[:, k, 1], lw=0.8, color=colour, label=_label(d, k))[0])
        first = np.flatnonzero(np.isfinite(P[:, k]).all(axis=1))[0]
        ax.plot(P[first, k, 0], P[first, k, 1], "o", ms=4, color=colour)
        ax3.plot(P[first:first + 1, k, 0], P[first:first + 1, k, 1], P[first:first + 1, k, 2], "o", ms=3,
                 color=colour)
    for axis in (ax3.xaxis, ax3.yaxis, ax3.zaxis):
        axis.set_ticks([-1.0, 0.0, 1.0])  # a unit sphere: more ticks only crowd the labels
    ax3.set_box_aspect((1, 1, 1))
    ax3.set_xlabel("$P_x$ (flow)")
    ax3.set_ylabel("$P_y$ (gradient)")
    ax3.set_zlabel("$P_z$ (vorticity)")
    ax3.set_title("Orbit of the orientation vector (o: start)")
    ax.set_aspect("equal")
    ax.set_xlim(-1.05, 1.05)
    ax.set_ylim(-1.05, 1.05)
    ax.set_xlabel("$P_x$")
    ax.set_ylabel("$P_y$")
    ax.set_title(_title("Projection on the shear plane", note))
    if not show:
        _empty(ax, _NO_ORIENTATION)
    if handles:
        fig.legend(handles=handles, loc="outside right upper", fontsize=8)
    return fig


def _bounded(C):
    """C / (1 + C): 0 on the vorticity axis (C = 0), 1 in the shear plane (C = inf)."""
    C = np.asarray(C, float)
    with np.errstate(invalid="ignore", over="ignore"):
        return np.where(np.isinf(C), 1.0, C / (1.0 + C))


#: Orbit constants below this (above its inverse) are rounding away from 0 (inf): a particle along
#: the vorticity axis (in the shear plane), whose relative change would be noise.
_C_TINY = 1e-9


def _fmt(c) -> str:
    return "0" if c < _C_TINY else "inf" if c > 1 / _C_TINY else f"{c:.4g}"


def orbit_constant_figure(d) -> Figure:
    """The orbit constant C (eq. 2.4) against strain, on linear axes, each particle with its
    initial value as a dashed reference (Jeffery's orbits keep C constant in simple shear).

    Top: C / (1 + C), which holds C = 0 (along the vorticity axis) and C = inf (in the shear
    plane) on one bounded axis [0, 1]. Bottom: the relative change C / C_0 - 1 in percent, for the
    particles with 0 < C_0 < inf (beyond rounding), on an axis fitted to it, which shows a
    drift of any size.
    """
    s = d["strain"]
    C = np.asarray(d["orbit_constant"], float)
    show, note = _shown(d)
    # An orientation without an orbit constant (no aspect ratio) cannot be drawn either.
    show = [k for k in show if np.any(~np.isnan(C[:, k]))]
    fig = _figure(figsize=(9.5, 6))
    ax, ax2 = fig.subplots(2, 1, sharex=True)
    handles = []
    relative = False
    for k in show:
        colour = f"C{k % 10}"
        c = C[:, k]
        c0 = c[np.flatnonzero(~np.isnan(c))[0]]
        b = _bounded(c)
        handles.append(ax.plot(s, b, lw=2.2, alpha=0.55, color=colour,
                               label=f"{_label(d, k)}, $C_0$ = {_fmt(c0)}")[0])
        ax.axhline(float(_bounded(c0)), ls="--", lw=0.9, color=colour, zorder=3)
        if _C_TINY <= c0 <= 1 / _C_TINY:
            with np.errstate(invalid="ignore", over="ignore"):
                rel = 100.0 * (c / c0 - 1.0)
            ax2.plot(s, np.where(np.isfinite(rel), rel, np.nan), lw=2.2, alpha=0.55, color=colour)
            relative = True
    # The whole bounded range: where each orbit lies; the variation is the lower panel's.
    ax.set_ylim(-0.04, 1.04)
    ax.set_ylabel("$C/(1+C)$\n0: vorticity axis, 1: shear plane")
    ax.set_title(_title("Orbit constant $C$ (eq. 2.4); dashed: its initial value, kept by Jeffery's orbits "
                        "in shear", note))
    if not show:
        _empty(ax, "no particle has an orbit constant" if len(_oriented(d)) else _NO_ORIENTATION, s)
    ax2.axhline(0.0, ls="--", lw=0.9, color="k", zorder=3)
    if not relative:
        ax2.set_ylim(-1.0, 1.0)
        if show:
            _empty(ax2, "every $C_0$ is 0 or inf: no relative change to show")
    ax2.set_ylabel("$C/C_0 - 1$ (%)")
    ax2.set_xlabel("strain $\\gamma$")
    if handles:
        handles.append(Line2D([], [], ls="--", lw=0.9, color="0.2", label="initial value $C_0$"))
        fig.legend(handles=handles, loc="outside right upper", fontsize=8)
    return fig


# ----------------------------------------------------------------------------- suspension

def suspension_figure(d) -> Figure:
    """The suspension's orientation tensor a2 (eq. 2.7) against strain, and, with interactions,
    the contact events and the closest gap between particles."""
    s, a2 = d["strain"], d["a2"]
    interacting = "interactions" in d["attrs"]
    fig = _figure(figsize=(8, 6 if interacting else 3.5))
    axes = fig.subplots(2 if interacting else 1, 1, sharex=True, squeeze=False)[:, 0]
    ax = axes[0]
    for (i, j) in ((0, 0), (1, 1), (2, 2), (0, 1)):
        ax.plot(s, a2[:, i, j], lw=0.9, label=f"$a_{{{'xyz'[i]}{'xyz'[j]}}}$")
    ax.set_ylabel("orientation tensor $a_2$")
    n = d["orientation"].shape[1]
    missing = n - len(_oriented(d))
    ax.set_title(f"Suspension of {n} particles" + (f" ({missing} without an orientation)" if missing else ""))
    ax.legend(fontsize=8, ncol=4)
    if interacting:
        ax = axes[1]
        gap = np.where(np.isfinite(d["min_gap"]), d["min_gap"], np.nan)
        ax.plot(s, gap, lw=0.9, color="k")
        ax.set_ylabel("closest gap (a)")
        ax2 = ax.twinx()
        contacts = np.asarray(d["contacts"], float)
        ax2.step(s, contacts, where="post", color="tab:red", lw=0.8)
        ax2.set_ylabel("contact events", color="tab:red")
        # A count: from 0, whole numbers (no negative range when there were none).
        top = np.max(contacts[np.isfinite(contacts)], initial=0.0)
        ax2.set_ylim(0.0, max(1.0, 1.05 * top))
        ax2.yaxis.set_major_locator(MaxNLocator(integer=True))
    axes[-1].set_xlabel("strain $\\gamma$")
    return fig


# ----------------------------------------------------------------------------- field runs

def _boundary_polylines(points, cells) -> list[np.ndarray]:
    """Mesh edges used by one triangle only, each as corner - (mid-edge node) - corner, so the
    curved boundary of an isoparametric 6-node mesh is drawn through its mid-edge nodes."""
    cells = np.asarray(cells)
    pairs = ((0, 1), (1, 2), (2, 0))
    corners = np.concatenate([cells[:, list(p)] for p in pairs])
    key = np.sort(corners, axis=1)
    _, first, count = np.unique(key, axis=0, return_index=True, return_counts=True)
    once = first[count == 1]
    if cells.shape[1] == 6:
        mids = np.concatenate([cells[:, 3 + i] for i in range(3)])
        nodes = np.column_stack([corners[:, 0], mids, corners[:, 1]])[once]
    else:
        nodes = corners[once]
    return [np.asarray(points, float)[row] for row in nodes]


def _mesh_of_geometry(name: str, options: dict):
    """(points, cells) of a shipped geometry's mesh as :mod:`~openmm_fibre.flows.stokes` builds it
    for ``[flow] geometry``, without solving (the boundary needs the mesh only)."""
    from openmm_fibre.flows import stokes

    builder = stokes.GEOMETRIES[name]
    kw = {k: p.default for k, p in inspect.signature(builder).parameters.items() if p.kind is p.KEYWORD_ONLY}
    kw.update(options)
    if name == "couette":
        return stokes.annulus_mesh(kw["r_inner"], kw["r_outer"], kw["n_radial"], kw["n_theta"])
    if name == "channel":
        w = kw["half_width"]
        return stokes.rectangle_mesh(0.0, kw["length"], -w, w, kw["n_x"], kw["n_y"])
    if name == "diverging":
        pts, cells, _ = stokes.diverging_mesh(kw["half_width"], kw["angle"], kw["width_ratio"],
                                              kw["outlet_length"], kw["n_y"], kw["aspect"], kw["wall_grading"])
        return pts, cells
    if name == "y4":
        return stokes.rectangle_mesh(0.0, 1.0, 0.0, 1.0, kw["n_x"], kw["n_y"])
    raise KeyError(name)


def _scenario_flow(folder: Path, d) -> dict:
    text = d["attrs"].get("config")
    if not isinstance(text, str) and (folder / "scenario.toml").is_file():
        text = (folder / "scenario.toml").read_text()
    try:
        return tomllib.loads(text).get("flow", {}) if isinstance(text, str) else {}
    except tomllib.TOMLDecodeError:
        return {}


def field_boundary(folder, d=None, field=None):
    """The flow domain's boundary of a field run, in subunit radii (FE coordinates x ``scale``,
    as the tracers are).

    Where the field comes from, first found first: ``field`` (a FlowField or a field file);
    the scenario's ``[flow] file`` when absolute, else relative to the run folder, else to the
    working directory (a relative path is relative to the original scenario's folder, which the
    run folder does not record); for ``[flow] geometry`` the shipped geometry's mesh, rebuilt
    without solving. A file that is found but whose name or extent does not match the run is
    not drawn.

    Parameters
    ----------
    folder : str or Path
        The run folder.
    d : dict, optional
        Its observables (read from ``folder`` when not given).
    field : FlowField or str or Path, optional
        The run's field, when the caller has it.

    Returns
    -------
    polylines : list of (k, 2) arrays
        Boundary edges; empty when the field could not be found.
    note : str
        Why nothing is drawn (empty when the boundary was found).
    """
    from openmm_fibre.flows.field import FieldError, FlowField
    from openmm_fibre.flows.fieldio import read_field

    folder = Path(folder)
    d = read_observables(folder / "observables.h5") if d is None else d
    info = json.loads(d["attrs"]["flow_field"])
    scale = float(info["scale"])
    flow = _scenario_flow(folder, d)
    mesh, given, relative, mismatch = None, None, False, False
    if isinstance(field, FlowField):
        mesh = (field.points, field.cells)
    else:
        candidates = []
        if field is not None:
            given = str(field)
            candidates = [Path(field)]
        elif isinstance(flow.get("file"), str):
            given = flow["file"]
            p = Path(given)
            relative = not p.is_absolute()
            candidates = [folder / p, Path.cwd() / p] if relative else [p]
        for p in candidates:
            if not p.is_file():
                continue
            try:
                f = read_field(p)
            except FieldError:
                mismatch = True
                continue
            if f.name == info.get("field") and _fits(f.points * scale, d, info):
                mesh = (f.points, f.cells)
                break
            mismatch = True
        if mesh is None and given is None and isinstance(flow.get("geometry"), str):
            try:
                mesh = _mesh_of_geometry(flow["geometry"], dict(flow.get("geometry_options", {})))
            except (KeyError, TypeError, ValueError, FieldError):
                return [], f"boundary not drawn: geometry {flow['geometry']!r} could not be rebuilt"
    if mesh is None:
        if given is None:
            return [], "boundary not drawn: the run records no field file"
        if mismatch:
            return [], f"boundary not drawn: {given} is not this run's field (unreadable, or its name or extent differ)"
        where = " beside the run or in the working directory" if relative else ""
        return [], f"boundary not drawn: field file {given} not found{where}"
    return [scale * line for line in _boundary_polylines(*mesh)], ""


def _fits(points, d, info) -> bool:
    """Whether the first tracer positions lie in the field's bounding box (x wrapped if periodic):
    a file found by a relative path must be this run's field."""
    T = np.asarray(d["tracer"], float)
    if T.shape[0] == 0:
        return True
    x, y = T[0, :, 0], T[0, :, 1]
    ok = np.isfinite(x) & np.isfinite(y)
    lo, hi = points.min(axis=0), points.max(axis=0)
    slack = 1e-6 * float(np.max(hi - lo))
    if info.get("periodic_x"):
        x = lo[0] + np.mod(x - lo[0], hi[0] - lo[0])
    inside = (x >= lo[0] - slack) & (x <= hi[0] + slack) & (y >= lo[1] - slack) & (y <= hi[1] + slack)
    return bool(np.all(inside[ok]))


def _seam(line, periodic, scale) -> bool:
    """Whether a boundary edge is the periodic seam (on x = x0 or x = x1), not a wall."""
    x0, x1 = (scale * float(v) for v in periodic)
    tol = 1e-9 * abs(x1 - x0)
    return bool(np.all(np.abs(line[:, 0] - x0) < tol) or np.all(np.abs(line[:, 0] - x1) < tol))


def tracers_figure(d, boundary=(), note="") -> Figure:
    """Tracer (subunit 0) paths inside the flow domain's boundary, and their distance from the
    field's origin (for the Couette cell, the radius) against strain, in subunit radii.

    Parameters
    ----------
    d : dict
        :func:`~openmm_fibre.io.output.read_observables` of a field run.
    boundary : list of (k, 2) arrays
        The domain boundary's edges in subunit radii (:func:`field_boundary`).
    note : str
        Said in the title (e.g. why no boundary is drawn).
    """
    info = json.loads(d["attrs"]["flow_field"])
    scale = float(info["scale"])
    s, T = d["strain"], np.asarray(d["tracer"], float)
    n = T.shape[1]
    show = list(range(min(n, MAX_LINES)))
    per = info.get("periodic_x")
    fig = _figure(figsize=(12, 5))
    ax, ax2 = fig.subplots(1, 2, width_ratios=[1.3, 1])
    if boundary:
        seams = [line for line in boundary if per and _seam(line, per, scale)]
        walls = [line for line in boundary if not (per and _seam(line, per, scale))]
        ax.add_collection(LineCollection(walls, colors="k", lw=1.3, label="flow domain boundary"))
        if seams:
            ax.add_collection(LineCollection(seams, colors="0.55", lw=0.9, linestyles=":",
                                             label="periodic in x (re-entry)"))
    for k in show:
        x, y = T[:, k, 0], T[:, k, 1]
        if per:
            x0, x1 = (scale * float(v) for v in per)
            x = x0 + np.mod(x - x0, x1 - x0)
            # Break the line where the tracer re-enters, rather than draw a chord across.
            jumps = np.flatnonzero(np.abs(np.diff(x)) > 0.5 * (x1 - x0))
            x = np.insert(x, jumps + 1, np.nan)
            y = np.insert(y, jumps + 1, np.nan)
        colour = f"C{k % 10}"
        ax.plot(x, y, lw=0.8, color=colour, label=_label(d, k))
        ax.plot(x[:1], y[:1], "o", ms=4, color=colour)
    ax.autoscale_view()
    # Equal scales by widening the data limits, not by shrinking the axes to a sliver (a path
    # along a straight line).
    ax.set_aspect("equal", adjustable="datalim")
    ax.set_xlabel("x (a)")
    ax.set_ylabel("y (a)")
    title = f"Tracer paths in the {info['field']} field (o: start; 1 field unit = {scale:g} a)"
    extra = [t for t in (note, f"first {MAX_LINES} of {n} shown" if n > MAX_LINES else "") if t]
    ax.set_title("\n".join([title] + [textwrap.fill(t, 75) for t in extra]), fontsize=10)
    for k in show:
        ax2.plot(s, np.hypot(T[:, k, 0], T[:, k, 1]), lw=0.8, color=f"C{k % 10}")
    ax2.set_xlabel("strain $\\gamma$ (" + info.get("reference", "") + ")")
    ax2.set_ylabel("tracer distance from the origin (a)")
    fig.legend(*ax.get_legend_handles_labels(), loc="outside right upper", fontsize=8)
    return fig


# ----------------------------------------------------------------------------- driver

def plot_run(folder, field=None) -> list[Path]:
    """Write orientation.png, orbit.png and orbit_constant.png into a run folder, and
    suspension.png (more than one particle) and tracers.png (runs in a 2D field) where they apply.

    Parameters
    ----------
    folder : str or Path
        The run folder (holds observables.h5).
    field : FlowField or str or Path, optional
        The field of a field run, for its boundary (found from the scenario when not given; see
        :func:`field_boundary`).

    Returns
    -------
    list of Path
        The files written.
    """
    folder = Path(folder)
    d = read_observables(folder / "observables.h5")
    figures = {"orientation.png": orientation_figure(d), "orbit.png": orbit_figure(d),
               "orbit_constant.png": orbit_constant_figure(d)}
    if d["attrs"].get("flow_kind") == "field":
        figures["tracers.png"] = tracers_figure(d, *field_boundary(folder, d, field))
    if "a2" in d and d["orientation"].shape[1] > 1:
        figures["suspension.png"] = suspension_figure(d)
    paths = []
    for name, fig in figures.items():
        paths.append(folder / name)
        fig.savefig(paths[-1], dpi=DPI)
    return paths
