"""Rods in the inner-rotating Couette cell (thesis chapter 6, sections 6.4.1-6.4.4, Figs. 6.4-6.9,
Table 6.1): run, measure, draw, report.

Series (each a set of non-interacting rods in one simulation, OpenMM engine, Reference platform;
eta is the scenarios' viscosity, 1):

* rigid_low    - systems/couette_rigid_low_re.toml: three 'rigid' twisted rods (E = G = 8000) in
                 the creeping limit (overdamped Heun), Figs. 6.4-6.5. Strain 300.
* rigid_low_eta5 - the same rods at eta = 5 (E/eta = 1600, Heun, dt scaled with eta): they fold
                 at their tumbles and migrate inwards (the sensitivity to E/eta). Strain 300.
* flexible_low - systems/couette_flexible_low_re.toml: the same with E = G = 400, Figs. 6.6-6.7.
* thesis_low   - the rigid rods with inertia (exponential scheme) and the subunit mass that gives
                 the innermost tracer the thesis's Re_max = 1.5381 (Table 6.1) at its start:
                 m = Re (4/3 pi a^3) eta / (|v| a) at the tracer's flow speed |v|, as the
                 high-Re scenario's header derives its m from Re_max 76.9071. Strain 300, as its
                 creeping twin rigid_low.
* high         - systems/couette_rigid_high_re.toml: six rigid rods, inertial, Figs. 6.8-6.9.
* flexible_low_tilted - the flexible rods started 10 degrees out of the shear plane (the thesis's
                 transition to rolling about the vorticity axis needs a way out of the plane).
* time-step checks: the innermost rod alone for strain 100, at the series' dt and dt/2 (high), at
  1, 1/2 and 1/4 times the series' dt (thesis_low; 2 dt would be above the stability limit).
* rigidity checks: the rod alone in simple shear at the innermost rod's local shear rate, at the
  scenario's eta and at eta = 5 (creeping limit: only E/eta matters), and at the scenario's eta at
  the (higher) shear rate at the rod's inner end.

The thesis ran every series to strain 1000; here the flexible and high-Re series do, while the
rigid creeping series (dt = 2.5e-4 at eta = 1: 4 million Heun steps for 1000 strain, about 35 min)
and its inertial and eta = 5 twins stop at strain 300.

Independent checks of the drift:
* a point particle with the subunits' relaxation time tau = m / (6 pi eta a) in the exact Couette
  flow slips outwards at dr/dt = tau v_theta(r)^2 / r (centrifugal; its velocity lags the curved
  streamline). For free-draining subunits of equal mass and drag, with internal forces that sum to
  zero, the centre of mass obeys the point particle's equation with the flow averaged over the
  subunits, so a rod differs from the point only through its shape and orientation;
* the same rods held perfectly rigid (an exact rigid-body, free-draining integration in the exact
  flow, with or without the subunits' inertia: rigid_reference).

Writes docs/figures/fig6_4_rigid_low_paths.png, fig6_5_rigid_low_radius.png,
fig6_6_flexible_low_paths.png, fig6_7_flexible_low_radius.png, fig6_8_high_re_path.png,
fig6_9_high_re_radius.png, fig6_drift_rate.png and docs/validation/couette.md, couette.json.

Usage::

    python3 scripts/validate_couette.py               # the strains above, about 12-13 min on 2 cores
    python3 scripts/validate_couette.py --strain 20   # a quick check: every series capped at strain 20
"""

from __future__ import annotations

import argparse
import json
import math
import multiprocessing as mp
import pickle
import sys
import time
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from scipy.integrate import solve_ivp  # noqa: E402

ROOT = Path(__file__).resolve().parent.parent
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

from openmm_fibre.analysis.orientation import orientation_vector, subunit_reynolds  # noqa: E402
from openmm_fibre.scenario import load_scenario  # noqa: E402
from openmm_fibre.engines.simulation import FibreSimulation  # noqa: E402
from openmm_fibre.analysis.theory import jeffery_period  # noqa: E402

SYSTEMS = ROOT / "systems"
SAMPLE = 0.2  # strain between samples (a whole number of steps for every dt used)
CHECK_STRAIN = 100.0  # strain of the time-step checks
TAIL = 100.0  # the drift is the mean COM radius over the last TAIL strain (at most a third of the run)
# Strain of each series (the thesis: 1000 for all). The rigid creeping run needs dt = 2.5e-4 at eta = 1
# (Heun limit 3.2e-4): 1000 strain would be 4 million steps, ~35 min; its inertial and eta = 5 twins
# are compared with it rod by rod, so they stop at the same strain. --strain caps all of them.
STRAINS = {"rigid_low": 300.0, "rigid_low_eta5": 300.0, "thesis_low": 300.0, "flexible_low": 1000.0,
           "flexible_low_tilted": 1000.0, "high": 1000.0}
# The thesis's-low-Re inertial series: dt / tau = 0.374 (tau = 0.00167), 320 steps per sample; the
# exponential scheme's stability limit at that mass is checked in main(), the error in the dt checks.
DT_LOW = 6.25e-4
ETA_FOLD = 5.0  # the viscosity of the folding comparison (rigidity check and rigid_low_eta5)
FOLDED, STRAIGHT = 0.75, 0.95  # end-to-end / rest below which a rod counts as folded, above which as straight
SC_RIGID, SC_FLEX, SC_HIGH = "couette_rigid_low_re.toml", "couette_flexible_low_re.toml", "couette_rigid_high_re.toml"
# Table 6.1: radial position -> (low Re, high Re) Re_max of subunit #1.
TABLE_6_1 = {1.368: (1.5381, 76.9071), 1.7398: (None, 48.0669), 2.1115: (0.6088, 30.4424),
             2.4833: (None, 20.8290), 2.855: (None, 12.8179), 3.2639: (0.1282, 6.4089)}
THESIS_LOW_RE = 1.5381  # Table 6.1, innermost rod, low-Re series
THESIS_HIGH_RE = 76.9071


# ---------------------------------------------------------------------------- simulation
def mass_for_reynolds(species, flow, viscosity, reynolds):
    """Subunit mass giving the tracer (subunit 0) the Reynolds number ``reynolds`` at its flow speed."""
    a = species.radius
    v = float(np.linalg.norm(flow.velocity(species.positions[:1])[0]))
    return reynolds * (4.0 / 3.0 * math.pi * a**3) * viscosity / (v * a), v


def run_job(job):
    """One simulation: samples every SAMPLE strain of each rod's centre of mass, tracer (subunit 0),
    far end, axis and largest subunit speed. Stops early if a subunit leaves the mesh."""
    if job.get("kind") == "shear":
        return run_shear_job(job)
    t0 = time.perf_counter()
    sc = load_scenario(SYSTEMS / job["scenario"])
    parts = [sc.particles[i] for i in job["rods"]]
    if job.get("mass") is not None:
        parts = [p.with_mass(job["mass"]) for p in parts]
    if job.get("tilt"):
        parts = [tilted(p, job["tilt"]) for p in parts]
    eta = job.get("viscosity", sc.viscosity)
    if job.get("exact"):  # the NumPy engine in the analytic Couette flow: no mesh, no spline, no OpenMM
        sim = FibreSimulation(parts, ExactCouetteFlow(sc.flow), eta, job["dt"], job["scheme"], engine="reference")
    else:
        sim = FibreSimulation(parts, sc.flow, eta, job["dt"], job["scheme"], engine="openmm",
                              platform="Reference")
    off = sim.layout.offsets
    far = [int(np.argmax(np.linalg.norm(p.positions - p.positions[0], axis=1))) for p in parts]
    n = int(round(job["strain"] / SAMPLE))
    rec = {k: [] for k in ("strain", "com", "tracer", "far", "axis", "speed")}
    ended = None
    x_first = None
    t_run = time.perf_counter()
    for k in range(n + 1):
        if k:
            sim.run_to(k * SAMPLE)
        x, v = sim.state()
        if x_first is None:
            x_first = x.copy()
        sp = np.linalg.norm(v, axis=1)
        rec["strain"].append(sim.strain)
        rec["com"].append([x[a:b].mean(axis=0) for a, b in zip(off[:-1], off[1:])])
        rec["tracer"].append([x[a] for a in off[:-1]])
        rec["far"].append([x[a + f] for a, f in zip(off[:-1], far)])
        rec["axis"].append([orientation_vector(x[a:b], p.orientation_kind, p.orientation_ref)
                            for p, a, b in zip(parts, off[:-1], off[1:])])
        rec["speed"].append([sp[a:b].max() for a, b in zip(off[:-1], off[1:])])
        out = sc.flow.outside_mesh(x)
        if np.any(out):
            i = int(np.flatnonzero(out)[0])
            ended = f"a subunit (index {i}) left the mesh at strain {sim.strain:.1f}"
            break
        if n >= 10 and k % (n // 10) == 0 and k:
            el = time.perf_counter() - t_run
            steps = sim.strain / job["dt"]
            print(f"  [{job['name']}] strain {sim.strain:7.1f} / {job['strain']:g}  {el:6.0f} s  "
                  f"{steps / el:6.0f} steps/s", flush=True)
    res = {k: np.array(v) for k, v in rec.items()}
    res.update(name=job["name"], dt=job["dt"], scheme=job["scheme"], viscosity=eta,
               mass=parts[0].mass if job["scheme"] in ("exponential", "trapezoidal") else None,
               radius=parts[0].radius, ended=ended, x_first=x_first, x_last=x, offsets=np.array(off),
               wall=time.perf_counter() - t0, steps=int(round(sim.strain / job["dt"])),
               n_subunits=int(off[-1]), E=float(parts[0].E[0]), aspect_e=parts[0].effective_aspect_ratio)
    print(f"  [{job['name']}] done: strain {sim.strain:.1f} in {res['wall']:.0f} s"
          + (f" ({ended})" if ended else ""), flush=True)
    return res


TILT_DEG = 10.0  # the tilted flexible copy: rods turned this far out of the shear plane


SHEAR_CHECK_STRAIN = 60.0  # covers the first flip (at about half a Jeffery period, 38) of a rod started across the flow


def run_shear_job(job):
    """Rigidity check: the scenario's rod alone in simple shear at rate job['rate'] (the local shear rate
    at the innermost rod) with viscosity job['viscosity'], started along the gradient; creeping limit."""
    from openmm_fibre.flows.linear import SimpleShear
    from openmm_fibre.engines.stability import stable_time_step

    t0 = time.perf_counter()
    sp = load_scenario(SYSTEMS / job["scenario"]).particles[0].oriented([0.0, 1.0, 0.0]).centred_at([0.0, 0.0, 0.0])
    far = int(np.argmax(np.linalg.norm(sp.positions - sp.positions[0], axis=1)))
    rest = float(np.linalg.norm(sp.positions[far] - sp.positions[0]))
    limit, _ = stable_time_step([sp], job["viscosity"], "heun", job["rate"])
    dt = SAMPLE / math.ceil(SAMPLE / (0.7 * limit))
    sim = FibreSimulation([sp], SimpleShear(job["rate"]), job["viscosity"], dt, "heun", engine="openmm",
                          platform="Reference")
    e2e = []
    for k in range(1, int(round(job["strain"] / SAMPLE)) + 1):
        sim.run_to(k * SAMPLE)
        x, _ = sim.state()
        e2e.append(np.linalg.norm(x[far] - x[0]) / rest)
    print(f"  [{job['name']}] done in {time.perf_counter() - t0:.0f} s", flush=True)
    return {"name": job["name"], "kind": "shear", "rate": job["rate"], "where": job.get("where", "com"),
            "viscosity": job["viscosity"], "dt": dt,
            "E": float(sp.E[0]), "e2e_min": float(min(e2e)), "e2e_max": float(max(e2e)), "strain": job["strain"],
            "wall": time.perf_counter() - t0, "steps": int(round(job["strain"] / dt))}


def tilted(species, deg):
    """A copy turned by ``deg`` about the y axis through its centroid (out of the xy shear plane)."""
    a = math.radians(deg)
    R = np.array([[math.cos(a), 0.0, -math.sin(a)], [0.0, 1.0, 0.0], [math.sin(a), 0.0, math.cos(a)]])
    return species.rotated(R)


def make_jobs(cap, m_low, dt_low):
    """The simulations, longest first. ``cap``: an upper bound on every series' strain (None: STRAINS).
    ``dt_low``: the inertial low-Re time step (tau = 0.0017 is of the order of dt; see the dt checks)."""
    from openmm_fibre.engines.stability import stable_time_step

    hi = load_scenario(SYSTEMS / SC_HIGH)
    lo = load_scenario(SYSTEMS / SC_RIGID)
    fl = load_scenario(SYSTEMS / SC_FLEX)

    def strain(name):
        return STRAINS[name] if cap is None else min(STRAINS[name], cap)

    check = CHECK_STRAIN if cap is None else min(CHECK_STRAIN, cap)
    jobs = [
        dict(name="rigid_low", scenario=SC_RIGID, scheme=lo.scheme, dt=lo.dt, rods=[0, 1, 2],
             strain=strain("rigid_low")),
        dict(name="thesis_low", scenario=SC_RIGID, scheme="exponential", dt=dt_low, mass=m_low, rods=[0, 1, 2],
             strain=strain("thesis_low")),
        dict(name="high", scenario=SC_HIGH, scheme=hi.scheme, dt=hi.dt, rods=list(range(len(hi.particles))),
             strain=strain("high")),
        dict(name="flexible_low", scenario=SC_FLEX, scheme=fl.scheme, dt=fl.dt, rods=[0, 1, 2],
             strain=strain("flexible_low")),
        dict(name="flexible_low_tilted", scenario=SC_FLEX, scheme=fl.scheme, dt=fl.dt, rods=[0, 1, 2],
             strain=strain("flexible_low_tilted"), tilt=TILT_DEG),
        dict(name="high_inner_dt", scenario=SC_HIGH, scheme=hi.scheme, dt=hi.dt, rods=[0], strain=check),
        dict(name="high_inner_dt2", scenario=SC_HIGH, scheme=hi.scheme, dt=hi.dt / 2, rods=[0], strain=check),
    ]
    if ETA_FOLD != lo.viscosity:  # the creeping rigid rods at eta = 5: the Heun limit grows with eta
        dt5 = lo.dt * ETA_FOLD / lo.viscosity
        lim5, _ = stable_time_step(lo.particles, ETA_FOLD, lo.scheme, lo.flow.rate)
        if dt5 > lim5:
            dt5 = SAMPLE / math.ceil(SAMPLE / lim5)
        jobs.append(dict(name="rigid_low_eta5", scenario=SC_RIGID, scheme=lo.scheme, dt=dt5, viscosity=ETA_FOLD,
                         rods=[0, 1, 2], strain=strain("rigid_low_eta5")))
    cou = Couette(lo.flow)
    p0 = lo.particles[0]
    rate = cou.shear(float(np.linalg.norm(p0.centroid[:2])) / lo.flow.scale)
    rate_in = cou.shear(float(np.linalg.norm(p0.positions[:, :2], axis=1).min()) / lo.flow.scale)
    checks = [(eta, rate, "com") for eta in sorted({lo.viscosity, ETA_FOLD})] + [(lo.viscosity, rate_in, "inner_end")]
    for eta, rt, where in checks:  # rigidity of the rod at the innermost rod's local shear rate (and at its inner end's)
        lim, _ = stable_time_step(lo.particles[:1], eta, "heun", rt)
        jobs.append(dict(name=f"shear_check_eta{eta:g}" + ("" if where == "com" else "_" + where), kind="shear",
                         scenario=SC_RIGID, scheme="heun", rate=rt, where=where,
                         viscosity=eta, strain=SHEAR_CHECK_STRAIN, rods=[0],
                         dt=0.7 * lim))  # dt here only for the cost estimate (run_shear_job sets its own)
    for f in (1, 0.5, 0.25):  # the low-Re inertial innermost rod at dt_low, dt_low / 2, dt_low / 4
        jobs.append(dict(name=f"thesis_low_inner_dt{f:g}", scenario=SC_RIGID, scheme="exponential", dt=dt_low * f,
                         mass=m_low, rods=[0], strain=check))
    # The innermost creeping rods again on the NumPy engine in the exact analytic flow (and the
    # flexible one at half the step): separates the model's own migration from field and integrator error.
    jobs += [dict(name="rigid_low_exact", scenario=SC_RIGID, scheme=lo.scheme, dt=lo.dt, rods=[0],
                  strain=strain("rigid_low"), exact=True),
             dict(name="flexible_low_exact", scenario=SC_FLEX, scheme=fl.scheme, dt=fl.dt, rods=[0],
                  strain=strain("flexible_low"), exact=True),
             dict(name="flexible_low_exact_dt2", scenario=SC_FLEX, scheme=fl.scheme, dt=fl.dt / 2, rods=[0],
                  strain=strain("flexible_low"), exact=True)]
    for j in jobs:  # cost ~ steps x subunits x force evaluations per step (NumPy: ~3x OpenMM Reference)
        j["cost"] = (j["strain"] / j["dt"] * 84 * len(j["rods"]) * (2 if j["scheme"] == "heun" else 1)
                     * (3 if j.get("exact") else 1))
    return sorted(jobs, key=lambda j: -j["cost"])


def run_all(jobs, workers):
    if workers <= 1:
        return {j["name"]: run_job(j) for j in jobs}
    with mp.get_context("spawn").Pool(min(workers, len(jobs))) as pool:
        return {r["name"]: r for r in pool.imap_unordered(run_job, jobs)}


# ---------------------------------------------------------------------------- theory
class Couette:
    """The exact inner-rotating Couette flow of the field's metadata, in FE units (strain = Omega t)."""

    def __init__(self, flow):
        md = flow.field.metadata
        self.ri, self.ro, self.omega = float(md["r_inner"]), float(md["r_outer"]), float(md.get("omega", 1.0))
        self.scale = flow.scale
        self.rate = flow.rate  # strain per unit particle time

    def v(self, r):
        """v_theta(r) in FE units (per FE time, = per strain at Omega = 1)."""
        return self.omega * self.ri**2 * (self.ro**2 / r - r) / (self.ro**2 - self.ri**2)

    def shear(self, r):
        """|r d(v/r)/dr|: the shear rate seen in the frame turning with the orbit, per strain."""
        return 2.0 * self.ri**2 * self.ro**2 / ((self.ro**2 - self.ri**2) * r**2)

    def drift_rate(self, r, tau):
        """dr/dstrain (FE units) of a point particle of relaxation time tau (particle time units):
        dr_p/dt = tau v_p^2 / r_p with r_p = scale r, v_p = scale v per FE time, t = strain / rate."""
        return tau * self.rate * self.v(r) ** 2 / (self.omega**2 * r)

    def slip_per_revolution(self, r, tau):
        """Relative radial slip dr/r over one revolution at radius r: 2 pi tau rate v / (Omega r)."""
        return self.drift_rate(r, tau) * (2 * np.pi * r * self.omega / self.v(r)) / r

    def integrate(self, r0, tau, strain):
        s = solve_ivp(lambda t, r: self.drift_rate(r, tau), (0.0, float(strain[-1])), [r0], t_eval=strain,
                      rtol=1e-10, atol=1e-12)
        return s.y[0]


class ExactCouetteFlow:
    """The analytic Couette flow of a field's metadata (:class:`Couette`) as a flow for the NumPy
    engine, in particle units like :class:`FieldFlow` (velocity = rate * unit_velocity)."""

    def __init__(self, flow):
        self.couette = Couette(flow)
        self.scale, self.rate = flow.scale, flow.rate
        self._unit = flow.scale / flow.field.reference_rate  # FE velocity -> unit velocity, as the field's

    def unit_velocity(self, x):
        x = np.asarray(x, float)
        r = np.hypot(x[..., 0], x[..., 1])
        v = self._unit * self.couette.v(r / self.scale)
        out = np.zeros(x.shape)
        out[..., 0] = -v * x[..., 1] / r
        out[..., 1] = v * x[..., 0] / r
        return out


def point_scheme_error(cou, tau, dt, strain, r0):
    """Relative error of the exponential scheme's radial drift for a point particle (the same update as
    the integrator: v' = w + (v - w) exp(-dt/tau), x' = x + dt v', w the flow at x) against the exact
    point-particle ODE with inertia, after ``strain``."""
    S = cou.scale

    def u(x):
        r = math.hypot(x[0], x[1])
        vt = S * cou.v(r / S)
        return np.array([-x[1], x[0]]) * vt / r

    def rhs(t, y):
        return np.r_[y[2:], (u(y[:2]) - y[2:]) / tau]

    x0 = np.array([r0 * S, 0.0])
    exact = solve_ivp(rhs, (0, strain), np.r_[x0, u(x0)], method="DOP853", rtol=1e-10, atol=1e-8).y[:2, -1]
    x, v, E = x0.copy(), u(x0), math.exp(-dt / tau)
    for _ in range(int(round(strain / dt))):
        w = u(x)
        v = w + (v - w) * E
        x = x + dt * v
    d_exact = math.hypot(*exact) / S - r0
    d_num = math.hypot(*x) / S - r0
    return {"strain": strain, "dt": dt, "drift_exact": d_exact, "drift_scheme": d_num,
            "rel_error": d_num / d_exact - 1.0}


def rigid_reference(cou, species, strain, tau=None, sample=SAMPLE):
    """The same rod held perfectly rigid and free-draining in the exact Couette flow.

    Inertialess (tau None): the centroid moves with the mean flow over the subunits, V = <u(x_i)>, and
    the rod turns at Omega = J^-1 sum_i r_i x (u(x_i) - V) (J = sum_i |r_i|^2 I - r_i r_i^T; about z
    for this planar, z-symmetric set-up). With inertia (subunit relaxation time tau, in particle time):
    tau dV/dt = <u> - V and tau dOmega/dt = J^-1 sum_i r_i x (u(x_i) - V) - Omega, started with the
    fluid's velocity as the simulations are. Returns samples of the COM and the tracer (subunit 0)."""
    S = cou.scale
    x0 = species.positions
    c0 = x0.mean(axis=0)
    rb = x0 - c0
    jzz = float(np.sum(rb[:, 0] ** 2 + rb[:, 1] ** 2))
    k = 1.0 / cou.rate  # particle time per strain

    def place(y):
        c, sn = math.cos(y[2]), math.sin(y[2])
        rr = np.column_stack([c * rb[:, 0] - sn * rb[:, 1], sn * rb[:, 0] + c * rb[:, 1]])
        return rr, rr + y[:2]

    def drive(y):
        """(<u>, J^-1 sum r x (u - <u>)) per strain at the configuration y."""
        rr, xy = place(y)
        r = np.hypot(xy[:, 0], xy[:, 1])
        vt = S * cou.v(r / S) / cou.omega  # per strain
        u = np.column_stack([-xy[:, 1], xy[:, 0]]) * (vt / r)[:, None]
        V = u.mean(axis=0)
        w = u - V
        return V, float(np.sum(rr[:, 0] * w[:, 1] - rr[:, 1] * w[:, 0])) / jzz

    if tau is None:
        def rhs(t, y):
            V, om = drive(y)
            return [V[0], V[1], om]
        y0, method = [c0[0], c0[1], 0.0], "DOP853"
    else:
        ts = tau / k  # relaxation time in strain

        def rhs(t, y):
            V, om = drive(y)
            return [y[3], y[4], y[5], (V[0] - y[3]) / ts, (V[1] - y[4]) / ts, (om - y[5]) / ts]
        V0, om0 = drive([c0[0], c0[1], 0.0])
        y0, method = [c0[0], c0[1], 0.0, V0[0], V0[1], om0], ("LSODA" if ts < 0.01 else "DOP853")
    n = int(round(strain / sample))
    t_eval = np.linspace(0.0, n * sample, n + 1)
    sol = solve_ivp(rhs, (0.0, t_eval[-1]), y0, t_eval=t_eval, method=method, rtol=1e-9, atol=1e-9)
    com = np.zeros((len(sol.t), 1, 3))
    tracer = np.zeros((len(sol.t), 1, 3))
    for i, y in enumerate(sol.y.T):
        rr, xy = place(y)
        com[i, 0, :2] = y[:2]
        tracer[i, 0, :2] = xy[0]
    return {"strain": sol.t, "com": com, "tracer": tracer}


# ---------------------------------------------------------------------------- analysis
def radii(res, scale):
    """COM and tracer radius (frames, rods) in R_i."""
    return (np.linalg.norm(res["com"][..., :2], axis=-1) / scale,
            np.linalg.norm(res["tracer"][..., :2], axis=-1) / scale)


def tail_width(s_end):
    """Width W of the windows: TAIL, at most a third of the run (so [W, 2W] ends where the tail starts)."""
    return min(TAIL, s_end / 3.0)


def windows(S):
    """Boolean masks of the early window [W, 2W] and the tail [S_end - W, S_end], W = tail_width(S_end)."""
    W = tail_width(S[-1])
    return (S >= W - 1e-9) & (S <= 2 * W + 1e-9), S >= S[-1] - W - 1e-9


def tracer_turns(com, tracer):
    """Rotation (in half-turns) of the COM-to-tracer vector relative to the local radial direction,
    unwrapped: a rigid rod's tumbles in the frame turning with its orbit; also defined while a rod folds."""
    rhat = com[..., :2] / np.linalg.norm(com[..., :2], axis=-1, keepdims=True)
    d = tracer[..., :2] - com[..., :2]
    ang = np.arctan2(rhat[..., 0] * d[..., 1] - rhat[..., 1] * d[..., 0], np.einsum("...k,...k->...", rhat, d))
    return np.unwrap(ang, axis=0) / np.pi


def half_turns(res):
    """Half-turns of each rod over the run (|net rotation of the tracer about the COM| / pi)."""
    t = tracer_turns(res["com"], res["tracer"])
    return [float(abs(t[-1, k] - t[0, k])) for k in range(t.shape[1])]


def expected_half_turns(cou, r_com, strain, aspect_e):
    """Jeffery half-turns of a rigid free-draining rod in the local shear |G(r)| (in the frame turning
    with the orbit the flow is simple shear), integrated along the measured COM radius."""
    return float(2.0 * np.trapezoid(cou.shear(r_com), strain) / jeffery_period(aspect_e))


def geometric_excursion(res, k, cou):
    """Estimated largest inward COM excursion (R_i) of a rigid rod turning from radial to aligned in the
    creeping limit: the COM moves at -omega'(r) <s_r s_theta> (the rod samples the curved flow over its
    length); integrated over a Jeffery quarter-turn this is about <s^2> ln(a_e) / r."""
    a, b = res["offsets"][k], res["offsets"][k + 1]
    x = res["x_first"][a:b]
    c = x.mean(axis=0)
    p = res["axis"][0, k]
    s2 = float(np.mean(((x - c) @ p) ** 2)) / cou.scale**2
    r0 = float(np.linalg.norm(c[:2])) / cou.scale
    return s2 * math.log(res["aspect_e"]) / r0


def rate_between(S, r, early, tail):
    return float((r[tail].mean() - r[early].mean()) / (S[tail].mean() - S[early].mean()))


def drift_rate_curve(strain, r, window):
    """(r_mid, dr/dstrain) from straight-line fits over consecutive windows of ``window`` strain."""
    n = max(2, int(round(window / SAMPLE)))
    rm, rate = [], []
    for i0 in range(0, len(strain) - n, n):
        s, y = strain[i0:i0 + n + 1], r[i0:i0 + n + 1]
        rate.append(np.polyfit(s, y, 1)[0])
        rm.append(y.mean())
    return np.array(rm), np.array(rate)


def summarize(res, cou, tau=None, twin=None, refs=None):
    """Per rod: COM radius at the start, over the early window and the tail, drifts, tracer range,
    half-turns, end-to-end length, Re; with tau the point-particle theory; with ``twin`` (the creeping
    series' summary input) the inertial-minus-creeping difference for rods starting at the same radius."""
    S = res["strain"]
    rc, rt = radii(res, cou.scale)
    early, tail = windows(S)
    ht = half_turns(res)
    e2e = np.linalg.norm(res["far"] - res["tracer"], axis=-1)
    twin_r = None
    if twin is not None:
        trc, _ = radii(twin, cou.scale)
        twin_r = {round(float(trc[0, j]), 4): trc[:, j] for j in range(trc.shape[1])}
    rods = []
    for k in range(rc.shape[1]):
        r0 = float(rc[0, k])
        d = {"r0": r0, "r_tracer0": float(rt[0, k]), "r_com_end": float(rc[-1, k]),
             "r_com_early_mean": float(rc[early, k].mean()), "r_com_tail_mean": float(rc[tail, k].mean()),
             "drift_percent": 100.0 * (float(rc[tail, k].mean()) / r0 - 1.0),
             "drift_early_to_tail_percent": 100.0 * (float(rc[tail, k].mean() / rc[early, k].mean()) - 1.0),
             "max_abs_com_change_percent": float(100.0 * np.abs(rc[:, k] / r0 - 1.0).max()),
             "geometric_excursion_estimate_percent": 100.0 * geometric_excursion(res, k, cou) / r0,
             "tracer_r_min": float(rt[:, k].min()), "tracer_r_max": float(rt[:, k].max()),
             "half_turns": ht[k],
             "half_turns_jeffery": expected_half_turns(cou, rc[:, k], S, res["aspect_e"]),
             "local_shear_rate_start": float(cou.shear(r0)),
             "end_to_end_rest": float(e2e[0, k]), "end_to_end_tail_mean_rel": float(e2e[tail, k].mean() / e2e[0, k]),
             "end_to_end_min_rel": float(e2e[:, k].min() / e2e[0, k]),
             "end_to_end_max_rel": float(e2e[:, k].max() / e2e[0, k]),
             "first_fold_strain": (float(S[np.argmax(e2e[:, k] / e2e[0, k] < FOLDED)])
                                   if np.any(e2e[:, k] / e2e[0, k] < FOLDED) else None),
             "axis_z_start": float(res["axis"][0, k, 2]),
             "axis_z_tail_mean_abs": float(np.abs(res["axis"][tail, k, 2]).mean()),
             "axis_z_max_abs": float(np.abs(res["axis"][:, k, 2]).max()),
             "tracer_speed0": float(res["speed"][0, k])}
        if refs is not None:
            ref = refs[k]
            rr, _ = radii(ref, cou.scale)
            _, rtail = windows(ref["strain"])
            d["rigid_ref_drift_percent"] = 100.0 * (float(rr[rtail, 0].mean()) / r0 - 1.0)
            d["rigid_ref_max_change_percent"] = float(100.0 * np.abs(rr[:, 0] / r0 - 1.0).max())
            d["rigid_ref_half_turns"] = half_turns(ref)[0]
        if res["mass"] is not None:
            d["reynolds_max_start"] = float(subunit_reynolds(res["speed"][0, k], res["mass"], res["radius"],
                                                             res["viscosity"]))
            d["reynolds_max_run"] = float(subunit_reynolds(res["speed"][:, k].max(), res["mass"], res["radius"],
                                                           res["viscosity"]))
        if tau is not None:
            th = cou.integrate(r0, tau, S)
            d["theory_r_end"] = float(th[-1])
            d["theory_r_tail_mean"] = float(th[tail].mean())
            d["theory_drift_percent"] = 100.0 * (d["theory_r_tail_mean"] / r0 - 1.0)
            d["max_abs_com_minus_theory"] = float(np.abs(rc[:, k] - th).max())
            d["rate_early_to_tail"] = rate_between(S, rc[:, k], early, tail)
            d["theory_rate_early_to_tail"] = rate_between(S, th, early, tail)
            d["theory_rate_start"] = float(cou.drift_rate(r0, tau))
            d["slip_per_revolution_start"] = float(cou.slip_per_revolution(r0, tau))
            tw = None if twin_r is None else twin_r.get(round(r0, 4))
            if tw is not None and len(tw) >= len(S):
                diff = rc[:, k] - tw[:len(S)]
                d["minus_creeping_tail_percent"] = 100.0 * float(diff[tail].mean()) / r0
                d["theory_minus_start_tail_percent"] = 100.0 * float((th[tail] - r0).mean()) / r0
        rods.append(d)
    return rods


def curves(res, cou, every=25):
    rc, _ = radii(res, cou.scale)
    return {"strain": res["strain"][::every].tolist(), "r_com": rc[::every].T.tolist()}


# ---------------------------------------------------------------------------- figures
def _walls(ax, cou):
    t = np.linspace(0, 2 * np.pi, 400)
    for R in (cou.ri, cou.ro):
        ax.plot(R * np.cos(t), R * np.sin(t), "k-", lw=1.0)


def _rod_xy(ax, x, off, scale, **kw):
    for a, b in zip(off[:-1], off[1:]):
        ax.plot(x[a:b, 0] / scale, x[a:b, 1] / scale, "o", ms=1.2, **kw)


def draw_paths(panels, cou, path, title):
    fig, axes = plt.subplots(1, len(panels), figsize=(6.2 * len(panels), 6.4), squeeze=False)
    for ax, (res, sub) in zip(axes[0], panels):
        _walls(ax, cou)
        tr = res["tracer"] / cou.scale
        for k in range(tr.shape[1]):
            ax.plot(tr[:, k, 0], tr[:, k, 1], "-", lw=0.25, color=f"C{k}", label=f"rod {k + 1} tracer")
        _rod_xy(ax, res["x_first"], res["offsets"], cou.scale, color="k")
        _rod_xy(ax, res["x_last"], res["offsets"], cou.scale, color="r")
        ax.set_aspect("equal")
        ax.set_xlabel("x (R_i)")
        ax.set_ylabel("y (R_i)")
        ax.set_title(f"{sub}, to strain {res['strain'][-1]:.0f}", fontsize=9)
        ax.legend(fontsize=7, loc="upper right")
    fig.suptitle(title + " (black: rods at the start, red: at the end)", fontsize=10)
    fig.tight_layout()
    fig.savefig(path, dpi=130)
    plt.close(fig)


def draw_radius(panels, cou, path, title):
    fig, axes = plt.subplots(len(panels), 1, figsize=(11, 3.9 * len(panels)), squeeze=False)
    for ax, (res, sub, tau, refs) in zip(axes[:, 0], panels):
        S = res["strain"]
        rc, rt = radii(res, cou.scale)
        for k, ref in enumerate(refs or []):
            ax.plot(ref["strain"], radii(ref, cou.scale)[0][:, 0], "k:", lw=1.0,
                    label="perfectly rigid rod (COM)" if k == 0 else None)
        for k in range(rc.shape[1]):
            ax.plot(S, rt[:, k], "-", lw=0.3, color=f"C{k}", label="tracer (subunit 0)" if k == 0 else None)
            ax.plot(S, rc[:, k], "-", lw=1.4, color=f"C{k}", label="centre of mass" if k == 0 else None)
            if tau is not None:
                ax.plot(S, cou.integrate(rc[0, k], tau, S), "k--", lw=0.9,
                        label="point particle, dr/dt = tau v^2/r" if k == 0 else None)
        ax.set_xlabel("strain $\\gamma$ = $\\Omega t$")
        ax.set_ylabel("radius (R_i)")
        ax.set_title(sub, fontsize=9)
        ax.legend(fontsize=7, loc="best")
    fig.suptitle(title, fontsize=10)
    fig.tight_layout()
    fig.savefig(path, dpi=130)
    plt.close(fig)


def draw_flexible(res, tilted_res, cou, path):
    eta = res["viscosity"]
    S = res["strain"]
    rc, rt = radii(res, cou.scale)
    e2e = np.linalg.norm(res["far"] - res["tracer"], axis=-1)
    fig, ax = plt.subplots(3, 1, figsize=(11, 9.5), sharex=True)
    for k in range(rc.shape[1]):
        ax[0].plot(S, rt[:, k], "-", lw=0.3, color=f"C{k}")
        ax[0].plot(S, rc[:, k], "-", lw=1.4, color=f"C{k}", label=f"rod {k + 1}: tracer (thin), COM (thick)")
        ax[1].plot(S, e2e[:, k] / e2e[0, k], "-", lw=0.5, color=f"C{k}", label=f"rod {k + 1}")
        ax[2].plot(tilted_res["strain"], np.abs(tilted_res["axis"][:, k, 2]), "-", lw=0.6, color=f"C{k}",
                   label=f"rod {k + 1}, started {TILT_DEG:g} deg out of the plane")
    ax[0].set_ylabel("radius (R_i)")
    ax[0].legend(fontsize=7)
    ax[0].set_title("Tracer and COM radius against strain (Fig. 6.7)", fontsize=9)
    ax[1].set_ylabel("end-to-end / rest length")
    ax[1].set_title("Tracer-to-far-end distance over the rest length (below 1: the rod bends or folds)", fontsize=9)
    ax[1].legend(fontsize=7)
    ax[2].set_ylabel("|axis . z|")
    ax[2].set_xlabel("strain $\\gamma$")
    ax[2].legend(fontsize=7)
    ax[2].set_title("Tilted copy: component of the principal axis along the vorticity (1 = rolling about it)",
                    fontsize=9)
    fig.suptitle(f"'Flexible' rods (E = G = {res['E']:g}, eta = {eta:g}, E/eta = {res['E'] / eta:g}), creeping limit "
                 "(Heun)", fontsize=10)
    fig.tight_layout()
    fig.savefig(path, dpi=130)
    plt.close(fig)


def draw_high_path(res, cou, path):
    fig, ax = plt.subplots(figsize=(7.5, 7.5))
    g = np.linspace(-cou.ro, cou.ro, 25)
    X, Y = np.meshgrid(g, g)
    R = np.hypot(X, Y)
    ok = (R > cou.ri * 1.05) & (R < cou.ro * 0.98)
    Rs = np.where(ok, R, 1.0)
    V = cou.v(Rs)
    ax.quiver(X[ok], Y[ok], (-Y / Rs * V)[ok], (X / Rs * V)[ok], color="0.75", scale=25, width=0.002)
    _walls(ax, cou)
    tr = res["tracer"] / cou.scale
    ax.plot(tr[:, 0, 0], tr[:, 0, 1], "-", lw=0.3, color="C0", label="rod 1 tracer (subunit 0)")
    _rod_xy(ax, res["x_first"], res["offsets"], cou.scale, color="k")
    _rod_xy(ax, res["x_last"], res["offsets"], cou.scale, color="r")
    ax.set_aspect("equal")
    ax.set_xlabel("x (R_i)")
    ax.set_ylabel("y (R_i)")
    ax.legend(fontsize=8, loc="upper right")
    ax.set_title(f"High Re (m = {res['mass']:.4g}): innermost tracer path to strain {res['strain'][-1]:.0f}; "
                 "rods at the start (black), end (red)", fontsize=9)
    fig.tight_layout()
    fig.savefig(path, dpi=130)
    plt.close(fig)


def draw_drift_rate(series, cou, path):
    fig, ax = plt.subplots(figsize=(8.5, 5.8))
    r = np.linspace(1.15, 3.6, 300)
    for (res, label, tau, window), marker in zip(series, ("o", "s")):
        rc, _ = radii(res, cou.scale)
        for k in range(rc.shape[1]):
            rm, rate = drift_rate_curve(res["strain"], rc[:, k], window)
            good = rate > 0
            ax.semilogy(rm[good], rate[good], marker, ms=3, color=f"C{k}", alpha=0.7, mfc="none" if marker == "s" else None,
                        label=f"{label}, {window:g}-strain fits" if k == 0 else None)
        ax.semilogy(r, cou.drift_rate(r, tau), "k--", lw=1.0)
        ax.text(r[-1], cou.drift_rate(r[-1], tau), f" tau = {tau:.3g}", fontsize=7, va="center")
    ax.set_xlabel("COM radius r (R_i)")
    ax.set_ylabel("outward drift dr/d$\\gamma$ (R_i per strain; positive fits only)")
    ax.set_title("Drift rate against radius (colour: rod) and the point-particle centrifugal slip\n"
                 "dr/dt = tau v_theta(r)^2 / r (dashed)", fontsize=9)
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=130)
    plt.close(fig)


# ---------------------------------------------------------------------------- report
def _f(v, fmt="{:.4g}"):
    return "-" if v is None else fmt.format(v)


def _join(vals, fmt):
    return ", ".join(fmt.format(v) for v in vals)


def exact_flow_lines(ex):
    """The innermost creeping rods rerun on the NumPy engine in the analytic Couette flow."""
    if not ex:
        return []
    L = ["**Is the migration the model's own?** The innermost rod (rod 1) of the creeping series again, alone, on the "
         "NumPy engine (`openmm_fibre.engines.reference.engine`) in the analytic Couette flow v_theta(r) (`ExactCouetteFlow` in the "
         "script: no mesh, no spline, no OpenMM), same scheme:", "",
         "| rod 1 of | dt | strain | drift vs r_0, exact flow (NumPy) | drift vs r_0, FE field (OpenMM) | "
         "max abs COM radius difference / r_0 | min end-to-end / rest |", "|---|---|---|---|---|---|---|"]
    for name, e in ex.items():
        L.append(f"| {e['series']} | {e['dt']:g} | {e['strain']:g} | {e['drift_percent']:+.3f} % | "
                 f"{e['field_drift_percent']:+.3f} % | {e['max_abs_com_difference_rel']:.1e} | {e['end_to_end_min_rel']:.2f} |")
    same = [e["max_abs_com_difference_rel"] for n, e in ex.items() if not n.endswith("_dt2")]
    diffs = max(same) if same else np.nan
    dstep = (abs(ex["flexible_low_exact_dt2"]["drift_percent"] - ex["flexible_low_exact"]["drift_percent"])
             if {"flexible_low_exact", "flexible_low_exact_dt2"} <= set(ex) else np.nan)
    L += ["", f"At the same step the two engines, one in the FE field and one in the exact flow, follow the same COM "
          f"radius to {diffs:.1e} of r_0 over the whole run; halving the step changes the flexible rod's drift by "
          f"{dstep:.3f} percentage points."]
    if diffs < 1e-3 and dstep < 0.1:
        L[-1] += (" The drift of these rods is therefore what the thesis's equations (free-draining Stokes drag on "
                  "each subunit, elastic spaceframe bonds, no torque law) give in this flow at their moduli, not an "
                  "error of the field, its tabulation or the time step. Where it exceeds 1 %, the thesis's 'no drift' "
                  "is not reproduced by its own model; the perfectly rigid rods (exact rigid-body integration, "
                  "above) keep their radius within 1 %.")
    return L + [""]


def report(out, md, command):
    s = out["series"]
    eta, eta5 = out["viscosity"], out["eta_fold"]
    s5 = s.get("rigid_low_eta5")

    def Wof(key):
        return float(f"{tail_width(s[key]['strain_reached']):.4g}")

    planned = out["strains"]

    def shape(e):
        return "stays straight" if e >= STRAIGHT else ("bends" if e >= FOLDED else "folds")

    def shapes(rods):
        """'rod 1 folds (0.47), rod 2 bends (0.91), ...' from the smallest end-to-end distances."""
        return ", ".join(f"rod {k + 1} {shape(r['end_to_end_min_rel'])} ({r['end_to_end_min_rel']:.2f})"
                         for k, r in enumerate(rods))

    def rod_list(ks):
        ks = [k + 1 for k in ks]
        return "none" if not ks else ("rod " if len(ks) == 1 else "rods ") + ", ".join(str(k) for k in ks)

    def within(rods):
        return [k for k, r in enumerate(rods) if abs(r["drift_percent"]) < 1]
    if out["strain_cap"] is None:
        strain_note = ("strain 300 for the rigid creeping series and its inertial and eta = "
                       f"{eta5:g} twins, 1000 for the flexible and high-Re series")
    else:
        strain_note = f"every series capped at strain {out['strain_cap']:g} (a development run)"
    L = ["## Chapter 6: rods in the Couette cell (sections 6.4.1-6.4.4, Figs. 6.4-6.9, Table 6.1)", "",
         "Reproduce: `" + command + "` (`--strain N` caps every series at strain N for a quick check). Wall time of "
         f"the run that wrote this: {out['wall_seconds'] / 60:.1f} min ({out['workers']} worker processes, OpenMM "
         f"Reference platform; {strain_note}). Raw numbers: `docs/validation/couette.json`.", ""]
    f = out["field"]
    te = f["tabulation_error"]
    rl = s["rigid_low"]
    est_1000 = 1000.0 / rl["dt"] / rl["steps_per_second"] / 60.0
    L += ["### Set-up", "",
          f"Field `systems/fields/couette.vtu` (R_i = {f['r_inner']:g}, R_o = {f['r_outer']:g}, inner cylinder at "
          f"Omega = 1, scaled x{f['scale']:g}; strain = Omega t). Tabulation error of the spline the engines sample, "
          f"against the FE solution ({te['points']} random points in the mesh, relative to the FE solution's largest "
          f"speed {f['fe_max_speed']:.4g}): max {te['max']:.2e}, rms {te['rms']:.2e}, max more than two grid cells "
          f"from the walls {te['max_away_from_walls']:.2e}. Twisted rods of Fig. 6.1 (84 subunits, length "
          f"{out['rod_length']:.0f} between end levels, free-draining effective aspect ratio {out['aspect_e']:.3f}), "
          "started radially with the tracer (subunit 0, the thesis's subunit #1) at the inner end. Viscosity eta = "
          f"{eta:g}, the scenarios' (the thesis gives none for the Couette runs; eta = {eta:g} is its y^4 case's), so "
          f"E/eta = {rl['E'] / eta:g} for the 'rigid' and {s['flexible_low']['E'] / eta:g} for the 'flexible' rods.", "",
          "| series | scenario | scheme | eta | dt | subunit mass | tau = m/(6 pi eta a) | rods | strain reached | wall |",
          "|---|---|---|---|---|---|---|---|---|---|"]
    labels = {"rigid_low": "rigid, low Re (creeping limit)", "thesis_low": "rigid, the thesis's low Re (inertial)",
              "rigid_low_eta5": f"rigid, creeping, at eta = {eta5:g} (sensitivity)",
              "flexible_low": f"flexible (E = G = {s['flexible_low']['E']:g}), creeping",
              "flexible_low_tilted": f"flexible, started {TILT_DEG:g} deg out of the shear plane",
              "high": "rigid, high Re"}
    for key, lab in labels.items():
        if key not in s:
            continue
        r = s[key]
        extra = {"thesis_low": " + mass, dt", "flexible_low_tilted": " + tilt",
                 "rigid_low_eta5": " + eta, dt"}.get(key, "")
        L.append(f"| {lab} | `{r['scenario']}`{extra} | {r['scheme']} | {r['viscosity']:g} | {r['dt']:g} | "
                 f"{_f(r['mass'])} | {_f(r['tau'])} | {len(r['rods'])} | {r['strain_reached']:.1f}"
                 f"{' (' + r['ended'] + ')' if r['ended'] else ''} | {r['wall'] / 60:.1f} min |")
    tl = s["thesis_low"]
    L += ["", f"**Strain.** The thesis ran every series to strain 1000 ({1000 / (2 * math.pi):.1f} inner-cylinder "
          "revolutions). Here the flexible and high-Re series do"
          + ("" if out["strain_cap"] is None else f" (in the full run; this one is capped at {out['strain_cap']:g})")
          + f"; the rigid creeping series stops at {planned['rigid_low']:g}: at eta = {eta:g} its Heun step must stay "
          f"below {out['dt_rigid_limit']:.2g} (dt = {rl['dt']:g}), and 1000 strain would be "
          f"{1000 / rl['dt'] / 1e6:.0f} million steps, about {est_1000:.0f} min at this run's "
          f"{rl['steps_per_second']:.0f} steps/s. Its inertial twin (the thesis's low Re) and its eta = {eta5:g} copy "
          "stop at the same strain, so that the three can be compared rod by rod. Drifts are means of the COM "
          f"radius over the last {TAIL:g} strain (at most a third of a run) against the start.", "",
          f"The thesis does not state its low-Re mass; here m = Re (4/3 pi a^3) eta / (|v| a) with Re = "
          f"{THESIS_LOW_RE} at the innermost tracer's flow speed |v| = {out['tracer_speed_inner']:.4g}, so m = "
          f"{out['m_low']:.5g} and tau = {out['tau_low']:.3g} (the same formula with Re = {THESIS_HIGH_RE} gives "
          f"{out['m_high_formula']:.5g}; the high-Re scenario uses {out['m_high']:g}). Its dt = {tl['dt']:g} is "
          f"{tl['dt'] / tl['tau']:.3f} tau, {tl['dt'] / out['dt_low_limit']:.2f} of the exponential scheme's "
          f"stability limit {out['dt_low_limit']:.3g} at this mass; its error is in the time-step checks.", ""]

    # ---- Table 6.1
    hi = {round(r["r0"], 4): r for r in s["high"]["rods"]}
    lo = {round(r["r0"], 4): r for r in s["thesis_low"]["rods"]}
    L += ["### Reynolds numbers reached (Table 6.1)", "",
          "Re_max = rho |v| a / eta of the fastest subunit at the start (the tracer; subunits start with the fluid "
          "velocity); in brackets the largest over the whole run.", "",
          "| radial position | thesis, low Re | here (thesis_low) | thesis, high Re | here (high) | here / thesis |",
          "|---|---|---|---|---|---|"]
    for rpos, (tl_, th) in TABLE_6_1.items():
        h, l_ = hi.get(round(rpos, 4)), lo.get(round(rpos, 4))
        L.append(f"| {rpos:.4f} | {_f(tl_)} | "
                 + (f"{l_['reynolds_max_start']:.4f} ({l_['reynolds_max_run']:.4f})" if l_ else "-")
                 + f" | {_f(th)} | " + (f"{h['reynolds_max_start']:.4f} ({h['reynolds_max_run']:.4f})" if h else "-")
                 + " | " + (f"{h['reynolds_max_start'] / th:.3f}" if h else "-") + " |")
    t61 = out["table_6_1"]
    L += ["", "The innermost values agree by construction (the masses were set from them). Further out ours are "
          f"higher, by up to {100 * (t61['max_ratio'] - 1):.0f} %: the thesis's high-Re column is "
          f"{THESIS_HIGH_RE} x ({_join(t61['thesis_in_48ths'], '{:.3f}')}) / 48, a sequence of near-whole 48ths "
          "(its low-Re column is the high-Re one times " + _join(t61["low_over_high"], "{:.5f}") + "), while the exact "
          f"Couette speed at our tracers gives ({_join(t61['ours_in_48ths'], '{:.2f}')}) / 48. The thesis calls the "
          "table 'approximate'; its speeds at the outer rods look like rounded readings of the field, not the flow "
          "speed at their tracers.", ""]

    # ---- rod tables
    def rod_table(key, theory=False, flex=False, ref=False):
        W = Wof(key)
        head = ("| rod | r_0 (COM) | tracer r range | mean COM r, last " + f"{W:g}" + " | drift vs r_0 | drift, "
                + f"[{W:g}, {2 * W:g}] to last {W:g} | max abs COM change | min end-to-end / rest | ")
        sep = "|---|---|---|---|---|---|---|---|"
        if theory:
            head += "point theory, drift vs r_0 | max abs(COM - theory) (R_i) | "
            sep += "---|---|"
        if ref:
            head += "rigid rod: drift vs r_0 (max abs change) | "
            sep += "---|"
        head += "half-turns (Jeffery)" + (" [rigid rod]" if ref else "") + " |"
        sep += "---|"
        if flex:
            head += " end-to-end / rest, mean over the last " + f"{W:g}" + " |"
            sep += "---|"
        rows = [head, sep]
        for k, r in enumerate(s[key]["rods"]):
            row = (f"| {k + 1} | {r['r0']:.4f} | {r['tracer_r_min']:.3f}-{r['tracer_r_max']:.3f} | "
                   f"{r['r_com_tail_mean']:.4f} | {r['drift_percent']:+.3f} % | {r['drift_early_to_tail_percent']:+.3f} % | "
                   f"{r['max_abs_com_change_percent']:.3f} % | {r['end_to_end_min_rel']:.2f} | ")
            if theory:
                row += f"{r['theory_drift_percent']:+.3f} % | {r['max_abs_com_minus_theory']:.2e} | "
            if ref:
                row += f"{r['rigid_ref_drift_percent']:+.3f} % ({r['rigid_ref_max_change_percent']:.3f} %) | "
            row += f"{r['half_turns']:.1f} ({r['half_turns_jeffery']:.1f})"
            row += f" [{r['rigid_ref_half_turns']:.1f}] |" if ref else " |"
            if flex:
                row += f" {r['end_to_end_tail_mean_rel']:.2f} |"
            rows.append(row)
        return rows

    fx, ft, h = s["flexible_low"], s["flexible_low_tilted"], s["high"]
    W_r = Wof("rigid_low")
    worst = max(abs(r["drift_percent"]) for r in rl["rods"])
    worst_exc = max(r["max_abs_com_change_percent"] for r in rl["rods"])
    ref_worst = max(abs(r["rigid_ref_drift_percent"]) for r in rl["rods"])
    ref_max = max(r["rigid_ref_max_change_percent"] for r in rl["rods"])
    checks = {(c["viscosity"], c["where"]): c for c in out["shear_check"]}
    sc_s, sc_f, sc_in = checks[(eta, "com")], checks.get((eta5, "com")), checks.get((eta, "inner_end"))
    G = out["shear_inner_rod"]
    ok_rods = within(rl["rods"])
    L += ["### Rigid rods, low Re, creeping limit (Figs. 6.4-6.5)", "",
          "![Fig. 6.4](figures/fig6_4_rigid_low_paths.png)", "",
          "![Fig. 6.5](figures/fig6_5_rigid_low_radius.png)", "",
          f"Fig. 6.4 left, Fig. 6.5 top: the creeping limit (the scenario, eta = {eta:g}), with the same rods held "
          "perfectly rigid (dotted: an exact rigid-body, inertialess, free-draining integration in the exact "
          "Couette flow, `rigid_reference` in the script); Fig. 6.4 right, Fig. 6.5 middle: the thesis's own low Re "
          "(next section)"
          + (f"; Fig. 6.5 bottom: the creeping limit at eta = {eta5:g} (sensitivity, below)" if s5 else "")
          + ". Half-turns: net rotation of the tracer about the COM relative to the local radial direction, over pi; "
          "Jeffery: 2 integral |G(r)| dgamma / T_J for the rod's free-draining aspect ratio, |G(r)| = 2 R_i^2 R_o^2 / "
          "((R_o^2 - R_i^2) r^2) being the shear rate in the frame turning with the orbit.", ""]
    L += rod_table("rigid_low", ref=True)
    fold1 = rl["rods"][0]["first_fold_strain"]
    L += ["", f"Rigidity check (the rod alone in simple shear at the innermost rod's local shear rate "
          f"{sc_s['rate']:.3f}, at its COM, started across the flow, creeping limit, {sc_s['strain']:g} strain, one "
          f"flip): the end-to-end distance falls to {sc_s['e2e_min']:.2f} of its rest value at eta = "
          f"{sc_s['viscosity']:g} (E/eta = {sc_s['E'] / sc_s['viscosity']:g}, the scenario)"
          + (f" and to {sc_f['e2e_min']:.2f} at eta = {sc_f['viscosity']:g} (E/eta = {sc_f['E'] / sc_f['viscosity']:g})"
             if sc_f else "")
          + (f"; at eta = {eta:g} and the shear rate at the rod's inner end, {sc_in['rate']:.3f}, to "
             f"{sc_in['e2e_min']:.2f}" if sc_in else "") + "."
          + (f" In the Couette cell, though, the innermost rod at eta = {eta:g} folds (end-to-end down to "
             f"{rl['rods'][0]['end_to_end_min_rel']:.2f}, below {FOLDED:g} first at strain {fold1:.0f}, its first "
             "flip): simple shear at its local rates does not predict this, so the folding presumably comes from "
             "the way the Couette flow departs from simple shear over the rod's length (the shear falls as 1/r^2, "
             f"from {G['inner_end']:.3f} at its inner end to {G['outer_end']:.3f} at its outer end, and the "
             "streamlines are curved), not from the shear rate alone."
             if fold1 is not None and sc_in and sc_in["e2e_min"] >= FOLDED else ""), "",
          "| thesis (6.4.2) | here |", "|---|---|",
          "| tracers move in concentric circles of roughly the same radius; the radius generally does not change | "
          f"the scenario's rods: mean COM radius over the last {W_r:g} strain within {worst:.2f} % of its start "
          f"(criterion 1 %: {'met' if worst < 1 else 'NOT met'}"
          + ("" if worst < 1 or not ok_rods else
             f"; met by {rod_list(ok_rods)}, within {max(abs(rl['rods'][k]['drift_percent']) for k in ok_rods):.2f} %")
          + f"; largest excursion along the run {worst_exc:.2f} %); "
          f"the same rods perfectly rigid: within {ref_worst:.2f} % (largest excursion {ref_max:.2f} %) |",
          f"| 'rigid' fibres (E = G = {rl['E']:g}) | through their tumbles at eta = {eta:g}: {shapes(rl['rods'])} "
          "(smallest end-to-end distance over the rest length)"
          + (f"; at eta = {eta5:g}: {shapes(s5['rods'])}" if s5 else "") + " |",
          "| 'pulses' are tumbles, their frequency dropping with radius | half-turns "
          + _join([r["half_turns"] for r in rl["rods"]], "{:.1f}") + " (inner to outer); perfectly rigid "
          + _join([r["rigid_ref_half_turns"] for r in rl["rods"]], "{:.1f}") + "; Jeffery "
          + _join([r["half_turns_jeffery"] for r in rl["rods"]], "{:.1f}") + " |", ""]
    if s5:
        L += [f"Sensitivity: the same rods, creeping, at eta = {eta5:g} (E/eta = {s5['E'] / eta5:g}; Heun, dt = "
              f"{s5['dt']:g}):", ""]
        L += rod_table("rigid_low_eta5")
        L += [""]

    # ---- thesis low
    W_t = Wof("thesis_low")
    L += [f"### Rigid rods at the thesis's own low Re (inertial, m = {tl['mass']:.5g})", "",
          "The same three rods with inertia (Fig. 6.4 right, Fig. 6.5 middle, above; dashed: the point-particle "
          "theory from each rod's start). 'Rigid rod': the exact rigid-body integration with the subunits' inertia "
          "(tau dV/dt = <u> - V, the same for the rotation). 'Inertial minus creeping': the difference from the "
          "creeping twin, which removes roughly what shape and orientation do without inertia.", ""]
    L += rod_table("thesis_low", theory=True, ref=True)
    L += ["", "| rod | r_0 | Re_max at start | slip per revolution 2 pi tau v / r | inertial minus creeping, last "
          f"{W_t:g} | point theory | orbit-averaged rate [{W_t:g}, {2 * W_t:g}] to last {W_t:g} | theory | "
          "point theory to strain 1000 (the thesis's) |",
          "|---|---|---|---|---|---|---|---|---|"]
    for k, r in enumerate(tl["rods"]):
        L.append(f"| {k + 1} | {r['r0']:.4f} | {r['reynolds_max_start']:.4f} | {r['slip_per_revolution_start']:.2e} | "
                 f"{_f(r.get('minus_creeping_tail_percent'), '{:+.3f} %')} | "
                 f"{_f(r.get('theory_minus_start_tail_percent'), '{:+.3f} %')} | {r['rate_early_to_tail']:.2e} | "
                 f"{r['theory_rate_early_to_tail']:.2e} | {r['theory_drift_percent_1000']:+.2f} % |")
    L += [""]

    # ---- flexible
    W_f = Wof("flexible_low")
    worst_f = max(abs(r["drift_percent"]) for r in fx["rods"])
    worst_f_exc = max(r["max_abs_com_change_percent"] for r in fx["rods"])
    worst_f_net = max(abs(r["drift_early_to_tail_percent"]) for r in fx["rods"])
    fold_f = min(r["end_to_end_min_rel"] for r in fx["rods"])
    L += ["### Flexible rods, low Re, creeping limit (Figs. 6.6-6.7)", "",
          "![Fig. 6.6](figures/fig6_6_flexible_low_paths.png)", "",
          "![Fig. 6.7](figures/fig6_7_flexible_low_radius.png)", ""]
    L += rod_table("flexible_low", flex=True)
    L += ["", "| thesis (6.4.3) | here |", "|---|---|",
          "| concentric circles, the radius does not change much; flexibility alone gives no migration | mean COM "
          f"radius over the last {W_f:g} strain within {worst_f:.2f} % of its start (criterion 1 %: "
          f"{'met' if worst_f < 1 else 'NOT met'}; largest excursion {worst_f_exc:.2f} %); between the windows "
          f"[{W_f:g}, {2 * W_f:g}] and the last {W_f:g}: within {worst_f_net:.2f} % |",
          "| pulses fade as the rods go over from tumbling to rolling about the vorticity axis | from the in-plane "
          f"start the rods stay in the shear plane (max abs(axis . z) {max(r['axis_z_max_abs'] for r in fx['rods']):.1e}; "
          "rod and flow are mirror-symmetric in z, only round-off breaks it). Started "
          f"{TILT_DEG:g} deg out of the plane (abs(axis . z) = {abs(ft['rods'][0]['axis_z_start']):.3f}), the mean "
          "abs(axis . z) over the last " + f"{Wof('flexible_low_tilted'):g}" + " strain is "
          + _join([r["axis_z_tail_mean_abs"] for r in ft["rods"]], "{:.3f}") + " (1: principal axis along the "
          "vorticity). End-to-end distance down to "
          + _join([r["end_to_end_min_rel"] for r in fx["rods"]], "{:.2f}") + " of the rest length"
          + (", so neither tumbling nor an axis is well defined once folded |" if fold_f < 0.5 else " |"), ""]
    L += exact_flow_lines(out.get("exact_flow", {}))

    # ---- high
    W_h = Wof("high")
    L += ["### Rigid rods, high Re (Figs. 6.8-6.9)", "",
          "![Fig. 6.8](figures/fig6_8_high_re_path.png)", "",
          "![Fig. 6.9](figures/fig6_9_high_re_radius.png)", "",
          "![Drift rate](figures/fig6_drift_rate.png)", ""]
    L += rod_table("high", theory=True, ref=True)
    twin_cols = any(r.get("minus_creeping_tail_percent") is not None for r in h["rods"])
    L += ["", "| rod | r_0 | Re_max at start | point theory rate at r_0 | orbit-averaged rate [" + f"{W_h:g}, {2 * W_h:g}"
          + f"] to last {W_h:g} | theory | ratio |"
          + (f" inertial minus creeping, last {W_h:g} | point theory |" if twin_cols else ""),
          "|---|---|---|---|---|---|---|" + ("---|---|" if twin_cols else "")]
    for k, r in enumerate(h["rods"]):
        L.append(f"| {k + 1} | {r['r0']:.4f} | {r['reynolds_max_start']:.2f} | {r['theory_rate_start']:.2e} | "
                 f"{r['rate_early_to_tail']:.2e} | {r['theory_rate_early_to_tail']:.2e} | "
                 f"{r['rate_early_to_tail'] / r['theory_rate_early_to_tail']:.3f} |"
                 + (f" {_f(r.get('minus_creeping_tail_percent'), '{:+.2f} %')} | "
                    f"{_f(r.get('theory_minus_start_tail_percent'), '{:+.2f} %')} |" if twin_cols else ""))
    rates = [r["rate_early_to_tail"] for r in h["rods"]]
    falls = all(a > b for a, b in zip(rates, rates[1:]))
    th_rates = [r["theory_rate_start"] for r in h["rods"]]
    L += ["", "| thesis (6.4.4) | here |", "|---|---|",
          "| a clear outward drift for all six rods | COM drift over the run "
          + _join([r["drift_percent"] for r in h["rods"]], "{:+.1f} %") + "; ends at r = "
          + _join([r["r_com_tail_mean"] for r in h["rods"]], "{:.3f}") + " |",
          "| the drift rate diminishes with radius | the rates at the start (theory "
          + _join(th_rates, "{:.1e}") + ") fall with radius; the orbit-averaged rates over the run "
          + ("fall monotonically" if falls else "do not fall monotonically") + " (" + _join(rates, "{:.1e}")
          + "), the inner rods having moved out to slower flow |",
          "| tumbles at roughly regular intervals, aligned with the flow between them | half-turns "
          + _join([r["half_turns"] for r in h["rods"]], "{:.1f}") + " (Jeffery along the measured path "
          + _join([r["half_turns_jeffery"] for r in h["rods"]], "{:.0f}") + ") |", ""]

    # ---- time step
    c = out["dt_check"]
    L += ["### Time-step error of the inertial runs", "",
          f"The innermost rod alone for strain {c['strain']:g}: its COM drift at several dt, and the same exponential "
          "update applied to a point particle against the exact point-particle ODE with inertia.", "",
          "| series | dt | dt / tau | COM drift (R_i) | relative to the finest dt | point particle: scheme error | "
          "point error / that at dt/2 |", "|---|---|---|---|---|---|---|"]
    order = {}
    for key, lab in (("high", "high Re"), ("thesis_low", "thesis's low Re")):
        runs_ = c[key]["runs"]
        order[key] = []
        for i, d in enumerate(runs_):
            ratio = None
            if i + 1 < len(runs_) and abs(runs_[i + 1]["dt"] - d["dt"] / 2) < 1e-12 * d["dt"]:
                ratio = d["point"]["rel_error"] / runs_[i + 1]["point"]["rel_error"]
                order[key].append(ratio)
            L.append(f"| {lab} | {d['dt']:g} | {d['dt_over_tau']:.3f} | {d['drift']:.5f} | {d['rel_to_finest']:+.2e} | "
                     f"{d['point']['rel_error']:+.2e} | {_f(ratio, '{:.2f}')} |")
    L += [""]

    # ---- discussion
    rl0, tl0, h0 = rl["rods"][0], tl["rods"][0], h["rods"][0]
    cs = c["thesis_low"]["runs"]
    used = next(d for d in cs if abs(d["dt"] - tl["dt"]) < 1e-12)
    half = next((d for d in cs if abs(d["dt"] - tl["dt"] / 2) < 1e-12), None)
    finest = min(cs, key=lambda d: d["dt"])
    hc = next(d for d in c["high"]["runs"] if abs(d["dt"] - h["dt"]) < 1e-12)
    hfin = min(c["high"]["runs"], key=lambda d: d["dt"])
    n_r = len(rl["rods"])
    bad = [k for k in range(n_r) if k not in ok_rods]
    head = ("agrees with the thesis" if not bad else "disagrees with the thesis" if not ok_rods else
            f"agrees with the thesis for {rod_list(ok_rods)}, not for {rod_list(bad)}")
    L += ["### Discussion", "",
          f"* **Creeping limit, rigid rods (eta = {eta:g}): {head}.** "
          f"A perfectly rigid rod circles at constant radius (COM within {ref_max:.2f} % of its start over "
          f"{rl['strain_reached']:.0f} strain, no net drift). Its COM is not perfectly still: the rod samples the "
          "curved flow along its length, and its COM moves radially at -omega'(r) <s_r s_theta> (omega = v/r, s the "
          "subunit offsets), inwards while the rod turns from radial to aligned and back out as it turns on to "
          "radial again; integrated over a Jeffery quarter-turn this is about <s^2> ln(a_e) / r = "
          + _join([r["geometric_excursion_estimate_percent"] for r in rl["rods"]], "{:.2f} %")
          + " of r_0 (the rigid rods' largest excursions: "
          + _join([r["rigid_ref_max_change_percent"] for r in rl["rods"]], "{:.2f} %")
          + "). The rods start radial, at the top of this oscillation. Their tumbles (the tracer-radius 'pulses' "
          "of Fig. 6.5, half a rod length deep) become rarer outwards as the local shear falls as 1/r^2, close to "
          f"Jeffery's count. The scenario's rods (E/eta = {rl['E'] / eta:g}): {shapes(rl['rods'])} at their tumbles; "
          "mean COM radius over the last " + f"{W_r:g}" + " strain "
          + _join([r["drift_percent"] for r in rl["rods"]], "{:+.2f} %") + " from the start (perfectly rigid: "
          + _join([r["rigid_ref_drift_percent"] for r in rl["rods"]], "{:+.2f} %") + "), largest excursions "
          + _join([r["max_abs_com_change_percent"] for r in rl["rods"]], "{:.2f} %") + ", half-turns "
          + _join([r["half_turns"] for r in rl["rods"]], "{:.1f}") + " (rigid "
          + _join([r["rigid_ref_half_turns"] for r in rl["rods"]], "{:.1f}") + "). The criterion (mean radius "
          f"within 1 % over the run, here {rl['strain_reached']:.0f} strain rather than the thesis's 1000) is "
          + ("met by every rod" if not bad else "NOT met by any rod" if not ok_rods else
             f"met by {rod_list(ok_rods)} but NOT by {rod_list(bad)}")
          + "; between the windows " f"[{W_r:g}, {2 * W_r:g}] and the last {W_r:g} the mean radius changes by "
          + _join([r["drift_early_to_tail_percent"] for r in rl["rods"]], "{:+.3f} %")
          + (f", so {rod_list(bad)} is still moving inwards" if len(bad) == 1 and rl["rods"][bad[0]]["drift_early_to_tail_percent"] < -0.1
             else "")
          + "."]
    if s5 and sc_f:
        fold5 = min(r["end_to_end_min_rel"] for r in s5["rods"])
        comp = out["compression_inner"]
        ok5 = within(s5["rods"])
        inward = all(r["drift_percent"] < 0 for r in s5["rods"])
        faster = [k for k in range(n_r) if abs(s5["rods"][k]["drift_percent"]) > 1.2 * abs(rl["rods"][k]["drift_percent"])]
        L += [f"* **E/eta matters: at eta = {eta5:g} the same rods " + ("fold and " if fold5 < FOLDED else "")
              + ("migrate inwards" if inward else "migrate") + ".** "
              f"At eta = {eta5:g} (E/eta = {s5['E'] / eta5:g}): {shapes(s5['rods'])} (in simple shear "
              f"{sc_f['e2e_min']:.2f}, against {sc_s['e2e_min']:.2f} at eta = {eta:g}). The compression in the "
              f"compressional quadrant of the shear, about zeta |G| n L^2 / 16 = {comp[f'{eta5:g}']:.3g} at the "
              f"innermost rod (n subunits per length), is {eta5 / eta:g} times that at eta = {eta:g} "
              f"({comp[f'{eta:g}']:.3g}), and E/eta sets how far the braced frame gives under it (its bending "
              "stiffness comes from stretching the diagonal bonds only; the builder has no bending joints). Folding, "
              f"un-symmetric rods migrate: in {s5['strain_reached']:.0f} strain the mean COM radius moves "
              + _join([r["drift_percent"] for r in s5["rods"]], "{:+.2f} %") + " (inner to outer)"
              + (", towards the inner cylinder" if inward else "")
              + f", against {_join([r['drift_percent'] for r in rl['rods']], '{:+.2f} %')} at eta = {eta:g}"
              + (f" (faster for {rod_list(faster)})" if faster else "")
              + ", and is still moving (" + _join([r["drift_early_to_tail_percent"] for r in s5["rods"]], "{:+.2f} %")
              + f" between the windows [{Wof('rigid_low_eta5'):g}, {2 * Wof('rigid_low_eta5'):g}] and the last "
              f"{Wof('rigid_low_eta5'):g}). The 1 % criterion is met by {rod_list(ok5)} at eta = {eta5:g} and by "
              f"{rod_list(ok_rods)} at eta = {eta:g}. The thesis gives no viscosity for chapter 6; in this "
              "free-draining model its description of the 'rigid' rods (tumbling on circles, no radial drift) holds "
              f"at E/eta = {rl['E'] / eta:g} for {rod_list(ok_rods)}"
              + (f" and would need a stiffer rod (or less drag) for {rod_list(bad)}." if bad else ".")]
    # thesis low Re
    tw = [r.get("minus_creeping_tail_percent") for r in tl["rods"]]
    gap_t = max(r["max_abs_com_minus_theory"] for r in tl["rods"])
    short = [r["theory_drift_percent"] - r["drift_percent"] for r in tl["rods"]]
    lo_b, hi_b = sorted((tl0["drift_percent"], tl0["rigid_ref_drift_percent"]))
    L += [f"* **The thesis's low Re: a drift the thesis does not report.** At Re_max = {tl0['reynolds_max_start']:.3f} "
          f"(m = {tl['mass']:.4g}, tau = {tl['tau']:.3g}) the innermost rod's mean COM radius ends "
          f"{tl0['drift_percent']:+.2f} % from its start after {tl['strain_reached']:.0f} strain, the middle one "
          f"{tl['rods'][1]['drift_percent']:+.2f} %, the outer {tl['rods'][2]['drift_percent']:+.3f} %; a point "
          "particle with the subunits' tau drifts "
          + _join([r["theory_drift_percent"] for r in tl["rods"]], "{:+.2f} %")
          + f" (largest gap between rod and point along the run {gap_t:.3f} R_i). "
          "A subunit with mass cannot follow a curved streamline exactly: the drag has to supply the centripetal "
          "force m v^2/r, which takes an outward slip v_r = tau v^2/r. It is small per revolution (relative "
          f"{tl0['slip_per_revolution_start']:.1e} at the inner rod) but never changes sign, and the inner cylinder "
          f"turns {tl['strain_reached'] / (2 * math.pi):.0f} times in the run. With equal mass and drag on every "
          "subunit and internal forces that sum to zero, the COM obeys exactly the point particle's equation with "
          "the flow averaged over the subunits; the rod departs from the point particle through that average, i.e. "
          "through its shape and orientation. A perfectly rigid rod with the same inertia drifts "
          + _join([r["rigid_ref_drift_percent"] for r in tl["rods"]], "{:+.2f} %")
          + ". The rods fall short of the point theory by " + _join(short, "{:.2f}") + " percentage points"
          + (f"; their creeping twins drift {_join([r['drift_percent'] for r in rl['rods']], '{:+.2f} %')} without "
             "inertia, and inertial minus creeping, " + _join(tw, "{:+.2f} %") + ", is within "
             f"{max(abs(a - r['theory_drift_percent']) for a, r in zip(tw, tl['rods'])):.2f} percentage points of "
             f"the point theory ({100 * (tw[0] / tl0['theory_drift_percent'] - 1):+.0f} % at the innermost rod): the "
             "centrifugal drift and the folding rod's own inward migration roughly add"
             if all(v is not None for v in tw) else "")
          + f". Over the thesis's strain 1000 the point theory gives "
          + _join([r["theory_drift_percent_1000"] for r in tl["rods"]], "{:+.1f} %")
          + f". Already in {tl['strain_reached']:.0f} strain the innermost rod moves "
          + (f"out by {lo_b:.1f}-{hi_b:.1f} %" if lo_b > 0 else f"by {lo_b:+.2f} to {hi_b:+.2f} %")
          + " of its radius (rod, perfectly rigid rod), which Fig. 6.5 of the thesis would show and does not: either "
          "its low-Re runs had a much smaller subunit mass than Table 6.1 implies, or a drift of this size went "
          "unnoticed."]
    # high Re
    fold_h = min(r["end_to_end_min_rel"] for r in h["rods"])
    ratio_h = [r["rate_early_to_tail"] / r["theory_rate_early_to_tail"] for r in h["rods"]]
    L += [f"* **High Re: agrees with the thesis qualitatively and with the centrifugal theory quantitatively.** "
          f"Every rod spirals outwards, the innermost from r = {h0['r0']:.3f} to {h0['r_com_tail_mean']:.3f} (point "
          f"theory {h0['theory_r_tail_mean']:.3f}; largest gap to the theory along the run "
          f"{max(r['max_abs_com_minus_theory'] for r in h['rods']):.3f} R_i over all rods; orbit-averaged rates "
          f"{min(ratio_h):.3f}-{max(ratio_h):.3f} of the theory's); the drift rate falls steeply with radius (v^2/r), "
          "and the rods crowd towards the slow outer region. The thesis's reading (inertia, not shear-induced "
          "migration) is borne out: a rigid rod without inertia does not migrate. At their tumbles "
          + shapes(h["rods"])
          + ("; the bending does not show in the COM motion, which the centrifugal drift dominates." if fold_h < STRAIGHT
             else ".")]
    # time step
    o_all = order["high"] + order["thesis_low"]
    o_txt = (f"{min(o_all):.1f}" if max(o_all) - min(o_all) < 0.05 else f"{min(o_all):.1f}-{max(o_all):.1f}")
    L += [f"* **Time step.** The exponential scheme's drift error is second order in dt / tau: the point particle's "
          f"error against the exact ODE falls {o_txt}-fold per halving of dt. At the "
          f"high-Re dt = {hc['dt']:g} (dt/tau = {hc['dt_over_tau']:.3f}) the rod's drift differs by "
          f"{hc['rel_to_finest']:+.1e} from that at dt = {hfin['dt']:g}. At the thesis's low Re, dt/tau = "
          f"{used['dt_over_tau']:.3f}: the rod's drift at the series' dt = {used['dt']:g} differs by "
          f"{used['rel_to_finest']:+.1e} from that at dt = {finest['dt']:g}"
          + (f" (dt/2: {half['rel_to_finest']:+.1e})" if half is not None and half is not finest else "")
          + "; twice that dt would be above the stability limit at this mass."]
    # flexible
    tilt_words = [("along the vorticity" if r["axis_z_tail_mean_abs"] > 0.7 else
                   "back in the plane" if r["axis_z_tail_mean_abs"] < 0.1 else "in between") for r in ft["rods"]]
    L += [f"* **Flexible rods.** At E/eta = {fx['E'] / eta:g} the rods "
          + (f"stretch to {max(r['end_to_end_max_rel'] for r in fx['rods']):.2f} of rest and "
             if max(r["end_to_end_max_rel"] for r in fx["rods"]) > 1.1 else "")
          + ("buckle and fold up (end-to-end distance down to " if fold_f < 0.5 else
             "bend in their tumbles (end-to-end distance down to " if fold_f < 0.9 else
             "stay nearly straight (end-to-end distance at least ")
          + _join([r["end_to_end_min_rel"] for r in fx["rods"]], "{:.2f}") + "; mean over the last "
          + f"{W_f:g} strain " + _join([r["end_to_end_tail_mean_rel"] for r in fx["rods"]], "{:.2f}")
          + "). The mean COM radius moves by "
          + _join([r["drift_percent"] for r in fx["rods"]], "{:+.2f} %") + " from its start over "
          + f"{fx['strain_reached']:.0f} strain (criterion 1 %: "
          + ("met" if worst_f < 1 else "NOT met" + (f"; met by {rod_list(within(fx['rods']))}" if within(fx["rods"]) else ""))
          + ")"
          + (", mostly while the rod first deforms" if all(abs(r["drift_early_to_tail_percent"]) < 0.5 * abs(r["drift_percent"])
                                                           for r in fx["rods"]) else "")
          + f"; between the windows [{W_f:g}, {2 * W_f:g}] and the last {W_f:g} it moves by "
          + _join([r["drift_early_to_tail_percent"] for r in fx["rods"]], "{:+.2f} %")
          + (" - no steady migration, as the thesis says." if worst_f_net < 1 else
             " - a steady " + ("inward " if all(r["drift_early_to_tail_percent"] < 0 for r in fx["rods"]) else "")
             + "migration, which the thesis does not report, like that of the folding 'rigid' rods above.")
          + " The thesis's transition to rolling about the vorticity axis cannot happen in this model from an "
          "in-plane start (rod and flow are mirror-symmetric in z; only round-off breaks it). From a "
          f"{TILT_DEG:g} degree tilt the mean abs(axis . z) at the end is "
          + _join([r["axis_z_tail_mean_abs"] for r in ft["rods"]], "{:.2f}")
          + " (rods 1-3): " + (f"all {tilt_words[0]}" if len(set(tilt_words)) == 1 else ", ".join(tilt_words))
          + (", but for a rod folded this much the principal axis says little about rolling." if fold_f < 0.5 else ".")
          + " The result depends on E/eta, which the thesis does not give for chapter 6.", ""]
    md.write_text("\n".join(L))


# ---------------------------------------------------------------------------- main
def main(argv=None):
    from openmm_fibre.engines.stability import stable_time_step

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--strain", type=float, default=None,
                    help="cap on every series' strain (development; default: " + ", ".join(
                        f"{k} {v:g}" for k, v in STRAINS.items()) + ")")
    ap.add_argument("--workers", type=int, default=2, help="parallel simulation processes (default 2)")
    ap.add_argument("--docs", default=str(ROOT / "docs"), help="docs folder to write figures/ and validation/ into")
    ap.add_argument("--cache", default=None, help="pickle of the raw series, reused if present (development)")
    args = ap.parse_args(argv)
    docs = Path(args.docs)
    (docs / "figures").mkdir(parents=True, exist_ok=True)
    (docs / "validation").mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()

    hi_sc = load_scenario(SYSTEMS / SC_HIGH)
    lo_sc = load_scenario(SYSTEMS / SC_RIGID)
    fl_sc = load_scenario(SYSTEMS / SC_FLEX)
    etas = {lo_sc.viscosity, hi_sc.viscosity, fl_sc.viscosity}
    if len(etas) != 1:
        raise SystemExit(f"the Couette scenarios disagree on the viscosity: {sorted(etas)}")
    eta = lo_sc.viscosity
    flow = hi_sc.flow
    cou = Couette(flow)
    m_low, v_in = mass_for_reynolds(lo_sc.particles[0], lo_sc.flow, eta, THESIS_LOW_RE)
    m_high_formula, _ = mass_for_reynolds(hi_sc.particles[0], hi_sc.flow, eta, THESIS_HIGH_RE)
    dt_low = DT_LOW
    dt_low_limit, _ = stable_time_step([p.with_mass(m_low) for p in lo_sc.particles], eta, "exponential",
                                       lo_sc.flow.rate)
    if dt_low > dt_low_limit:
        raise SystemExit(f"DT_LOW = {dt_low:g} is above the stability limit {dt_low_limit:.4g} at m = {m_low:.5g}")
    tau_low = m_low / (6 * math.pi * eta * lo_sc.particles[0].radius)
    print(f"eta {eta:g}; thesis low-Re mass {m_low:.5g} (tracer flow speed {v_in:.4g}, tau {tau_low:.4g}, dt "
          f"{dt_low:g} = {dt_low / tau_low:.3f} tau, stability limit {dt_low_limit:.4g}); high-Re formula "
          f"{m_high_formula:.5g}, scenario {hi_sc.particles[0].mass:g}", flush=True)
    jobs = make_jobs(args.strain, m_low, dt_low)

    cache = Path(args.cache) if args.cache else None
    t_setup = time.perf_counter() - t0
    if cache is not None and cache.is_file():
        saved = pickle.loads(cache.read_bytes())
        runs, sim_wall = saved["runs"], saved["wall"]
        print(f"loaded {cache}")
    else:
        print(f"running {len(jobs)} simulations on {args.workers} workers ("
              + ", ".join(f"{j['name']} {j['strain']:g}" for j in jobs if j["name"] in STRAINS) + ")", flush=True)
        ts = time.perf_counter()
        runs = run_all(jobs, args.workers)
        sim_wall = time.perf_counter() - ts
        if cache is not None:
            cache.parent.mkdir(parents=True, exist_ok=True)
            cache.write_bytes(pickle.dumps({"runs": runs, "wall": sim_wall}))
    t_analysis = time.perf_counter()

    rod0 = hi_sc.particles[0]
    ax0 = rod0.orientation()
    proj = (rod0.positions - rod0.centroid) @ ax0
    f = flow
    fe_max_speed = abs(f.rate) * f.scale / f.field.reference_rate * float(np.sqrt((f.field.velocity**2).sum(axis=1)).max())
    # compression in the compressional quadrant of the local shear at the innermost rod, zeta |G| n L^2 / 16
    compression = {f"{e:g}": float(6 * math.pi * e * rod0.radius * cou.shear(
        float(np.linalg.norm(rod0.centroid[:2])) / cou.scale) * rod0.n_subunits / np.ptp(proj) * np.ptp(proj) ** 2 / 16)
        for e in sorted({eta, ETA_FOLD})}
    out = {"strain_cap": args.strain, "strains": {j["name"]: j["strain"] for j in jobs if j["name"] in STRAINS},
           "workers": args.workers, "viscosity": eta, "eta_fold": ETA_FOLD,
           "m_low": m_low, "m_high": rod0.mass, "tau_low": tau_low,
           "m_high_formula": m_high_formula, "tracer_speed_inner": v_in, "dt_low": dt_low, "dt_low_limit": dt_low_limit,
           "dt_rigid_limit": stable_time_step(lo_sc.particles, eta, lo_sc.scheme, lo_sc.flow.rate)[0],
           "aspect_e": rod0.effective_aspect_ratio, "rod_length": float(np.ptp(proj)),
           "compression_inner": compression,
           "shear_inner_rod": {"com": float(cou.shear(float(np.linalg.norm(rod0.centroid[:2])) / cou.scale)),
                               "inner_end": float(cou.shear(float(np.linalg.norm(rod0.positions[:, :2], axis=1).min())
                                                            / cou.scale)),
                               "outer_end": float(cou.shear(float(np.linalg.norm(rod0.positions[:, :2], axis=1).max())
                                                            / cou.scale))},
           "field": {"r_inner": cou.ri, "r_outer": cou.ro, "scale": flow.scale, "rate": flow.rate,
                     "max_speed": flow.max_speed, "fe_max_speed": fe_max_speed,
                     "tabulation_error": flow.tabulation_error()},
           "series": {}, "jobs": {}}
    scen = {j["name"]: j for j in jobs}
    print("rigid-body references (exact rigid rods in the exact flow)", flush=True)
    tr = time.perf_counter()
    refs = {"rigid_low": [rigid_reference(cou, sp, float(runs["rigid_low"]["strain"][-1])) for sp in lo_sc.particles]}
    refs["flexible_low"] = [rigid_reference(cou, sp, float(runs["flexible_low"]["strain"][-1])) for sp in lo_sc.particles]
    if "rigid_low_eta5" in runs:  # inertialess rigid rods do not depend on eta
        refs["rigid_low_eta5"] = refs["rigid_low"] if np.isclose(runs["rigid_low_eta5"]["strain"][-1], runs["rigid_low"]["strain"][-1]) \
            else [rigid_reference(cou, sp, float(runs["rigid_low_eta5"]["strain"][-1])) for sp in lo_sc.particles]
    for key, sc_ in (("thesis_low", lo_sc), ("high", hi_sc)):
        r = runs[key]
        tau = r["mass"] / (6 * math.pi * r["viscosity"] * r["radius"])
        refs[key] = [rigid_reference(cou, sp, float(r["strain"][-1]), tau=tau) for sp in sc_.particles]
    print(f"  done in {time.perf_counter() - tr:.0f} s", flush=True)
    for key in ("rigid_low", "rigid_low_eta5", "flexible_low", "flexible_low_tilted", "thesis_low", "high"):
        if key not in runs:
            continue
        r = runs[key]
        tau = None if r["mass"] is None else r["mass"] / (6 * math.pi * r["viscosity"] * r["radius"])
        rods = summarize(r, cou, tau, twin=runs["rigid_low"] if tau is not None else None, refs=refs.get(key))
        out["series"][key] = {"scenario": scen[key]["scenario"], "scheme": r["scheme"], "dt": r["dt"], "mass": r["mass"],
                              "tau": tau, "E": r["E"], "viscosity": r["viscosity"], "rods": rods,
                              "strain_reached": float(r["strain"][-1]), "strain_planned": scen[key]["strain"],
                              "ended": r["ended"], "wall": r["wall"], "steps": r["steps"],
                              "steps_per_second": r["steps"] / r["wall"], "curves": curves(r, cou)}
    # the thesis's low Re: the point theory run on to the thesis's strain 1000
    s1000 = np.linspace(0.0, 1000.0, 5001)
    for d in out["series"]["thesis_low"]["rods"]:
        th = cou.integrate(d["r0"], out["series"]["thesis_low"]["tau"], s1000)
        d["theory_drift_percent_1000"] = 100.0 * (float(th[s1000 >= 900.0 - 1e-9].mean()) / d["r0"] - 1.0)
    # the innermost rods in the exact flow on the NumPy engine, against the OpenMM field series' rod 1
    out["exact_flow"] = {}
    for name, series in (("rigid_low_exact", "rigid_low"), ("flexible_low_exact", "flexible_low"),
                         ("flexible_low_exact_dt2", "flexible_low")):
        if name not in runs or series not in out["series"]:
            continue
        ex = summarize(runs[name], cou)[0]
        rc_ex, _ = radii(runs[name], cou.scale)
        rc_fe, _ = radii(runs[series], cou.scale)
        n = min(len(rc_ex), len(rc_fe))
        out["exact_flow"][name] = {"series": series, "dt": runs[name]["dt"], "strain": float(runs[name]["strain"][n - 1]),
                                   "drift_percent": ex["drift_percent"],
                                   "field_drift_percent": out["series"][series]["rods"][0]["drift_percent"],
                                   "max_abs_com_difference_rel": float(np.abs(rc_ex[:n, 0] - rc_fe[:n, 0]).max()
                                                                       / rc_fe[0, 0]),
                                   "end_to_end_min_rel": ex["end_to_end_min_rel"]}
    for name, r in runs.items():
        out["jobs"][name] = {"wall": r["wall"], "steps": r["steps"], "dt": r["dt"],
                             "strain": float(np.max(r["strain"]))}
    out["shear_check"] = [{k: runs[n].get(k, "com") if k == "where" else runs[n][k]
                           for k in ("rate", "where", "viscosity", "E", "dt", "e2e_min", "e2e_max", "strain")}
                          for n in sorted((n for n in runs if n.startswith("shear_check")),
                                          key=lambda n: (runs[n]["viscosity"], runs[n]["rate"]))]
    # Table 6.1 in 48ths of the innermost value
    th_hi = [v[1] for v in TABLE_6_1.values()]
    ours = [r["reynolds_max_start"] for r in out["series"]["high"]["rods"]]
    out["table_6_1"] = {"thesis_in_48ths": [48 * v / th_hi[0] for v in th_hi],
                        "ours_in_48ths": [48 * v / ours[0] for v in ours],
                        "max_ratio": max(o / t for o, t in zip(ours, th_hi)),
                        "low_over_high": [lo_ / hi_ for lo_, hi_ in TABLE_6_1.values() if lo_ is not None]}

    # time-step checks: the innermost rod alone
    out["dt_check"] = {"strain": CHECK_STRAIN if args.strain is None else min(CHECK_STRAIN, args.strain)}
    for key, names in (("high", ["high_inner_dt", "high_inner_dt2"]),
                       ("thesis_low", [n for n in runs if n.startswith("thesis_low_inner_dt")])):
        rs = sorted((runs[n] for n in names), key=lambda r: -r["dt"])
        n = min(len(r["strain"]) for r in rs)
        drifts = [float(radii(r, cou.scale)[0][n - 1, 0] - radii(r, cou.scale)[0][0, 0]) for r in rs]
        tau = rs[0]["mass"] / (6 * math.pi * rs[0]["viscosity"] * rs[0]["radius"])
        r0 = float(radii(rs[0], cou.scale)[0][0, 0])
        out["dt_check"][key] = {"tau": tau, "runs": [
            {"dt": r["dt"], "dt_over_tau": r["dt"] / tau, "drift": d, "rel_to_finest": d / drifts[-1] - 1.0,
             "point": point_scheme_error(cou, tau, r["dt"], float(r["strain"][n - 1]), r0)}
            for r, d in zip(rs, drifts)]}
        print(f"  dt check {key}: " + ", ".join(f"dt {r['dt']:g}: {d:.5f}" for r, d in zip(rs, drifts)), flush=True)

    fig = docs / "figures"
    tau_low = out["series"]["thesis_low"]["tau"]
    tau_high = out["series"]["high"]["tau"]
    E_r = out["series"]["rigid_low"]["E"]
    draw_paths([(runs["rigid_low"], f"creeping limit (overdamped, Heun), eta = {eta:g}"),
                (runs["thesis_low"], f"the thesis's low Re: inertial, m = {m_low:.4g}, Re_max {THESIS_LOW_RE}")],
               cou, fig / "fig6_4_rigid_low_paths.png",
               f"'Rigid' rods (E = G = {E_r:g}, eta = {eta:g}), low Re: tracer paths (Fig. 6.4)")
    panels = [(runs["rigid_low"], f"creeping limit (overdamped, Heun), eta = {eta:g} (E/eta = {E_r / eta:g})", None,
               refs["rigid_low"]),
              (runs["thesis_low"], f"the thesis's low Re: inertial, m = {m_low:.4g} (tau = {tau_low:.3g}), eta = {eta:g}",
               tau_low, None)]
    if "rigid_low_eta5" in runs:
        panels.append((runs["rigid_low_eta5"], f"sensitivity: creeping limit at eta = {ETA_FOLD:g} "
                       f"(E/eta = {E_r / ETA_FOLD:g}): the rods fold at their tumbles", None, refs["rigid_low_eta5"]))
    draw_radius(panels, cou, fig / "fig6_5_rigid_low_radius.png",
                "'Rigid' rods, low Re: tracer radius (thin) and COM radius (thick) against strain (Fig. 6.5)")
    draw_paths([(runs["flexible_low"], f"creeping limit (overdamped, Heun), eta = {eta:g}")], cou,
               fig / "fig6_6_flexible_low_paths.png",
               f"'Flexible' rods (E = G = {out['series']['flexible_low']['E']:g}): tracer paths (Fig. 6.6)")
    draw_flexible(runs["flexible_low"], runs["flexible_low_tilted"], cou, fig / "fig6_7_flexible_low_radius.png")
    draw_high_path(runs["high"], cou, fig / "fig6_8_high_re_path.png")
    draw_radius([(runs["high"], f"inertial, m = {runs['high']['mass']:.4g} (tau = {tau_high:.3g}), eta = {eta:g}",
                  tau_high, None)], cou,
                fig / "fig6_9_high_re_radius.png",
                "'Rigid' rods, high Re: tracer radius (thin), COM radius (thick), point theory (dashed) (Fig. 6.9)")
    s_low = float(runs["thesis_low"]["strain"][-1])
    draw_drift_rate([(runs["high"], f"high Re (m = {runs['high']['mass']:.4g})", tau_high, 10.0),
                     (runs["thesis_low"], f"thesis's low Re (m = {m_low:.4g})", tau_low,
                      max(SAMPLE * 2, min(100.0, s_low / 6)))], cou,
                    fig / "fig6_drift_rate.png")
    out["simulation_wall_seconds"] = sim_wall
    out["wall_seconds"] = t_setup + sim_wall + (time.perf_counter() - t_analysis)
    (docs / "validation" / "couette.json").write_text(json.dumps(out, indent=1))
    report(out, docs / "validation" / "couette.md", "python3 scripts/validate_couette.py")
    print(f"wrote docs/validation/couette.md, couette.json and 7 figures in {out['wall_seconds']:.0f} s")


if __name__ == "__main__":
    main()
