"""The package's subunit particles as a LAMMPS system: the peer of scripts/benchmark_lammps.py.

A :class:`~openmm_fibre.particles.layout.SubunitLayout` in a linear flow becomes a LAMMPS run
(``units lj``, ``atom_style angle``, no pair interactions, a fixed non-periodic box):

* bonds: ``bond_style harmonic``, E = K (r - r0)^2, so K = k_e / 2 (the package's U = k_e (r - d)^2 / 2);
* straight joints (rest angle within ``STRAIGHT_TOLERANCE`` of pi, as in
  :mod:`openmm_fibre.engines.openmm.forces`): ``angle_style cosine``, E = K (1 + cos theta), K = k_b;
  bent joints: ``angle_style harmonic``, E = K (theta - theta0)^2, K = k_b / 2, theta0 in degrees;
  ``angle_style hybrid cosine harmonic`` when a layout has both;
* one bond (angle) type per distinct (stiffness, rest length (angle)) pair, coefficients written
  with 17 significant digits, so LAMMPS sees the package's numbers exactly.

Dynamics, with zeta = 6 pi eta a per subunit and v_inf(r) = rate K_hat r the imposed flow
(LAMMPS's ``fix brownian`` and ``fix viscous`` know no background flow, so the flow enters as an
external force, ``fix addforce`` with atom-style variables):

* ``overdamped``: ``fix brownian`` with ``gamma_t`` zeta and ``rng none`` (no noise; its
  temperature argument must be > 0 but then enters nothing), plus the force zeta v_inf(r):
  x' = x + dt (f + zeta v_inf) / zeta = x + dt (v_inf + f / zeta), the package's forward Euler.
* ``exponential`` (the package's inertial scheme v' = w + (v - w) e, e = exp(-dt zeta / m),
  w = v_inf + f / zeta, r' = r + dt v'): ``fix nve`` (velocity Verlet) with the drag
  ``fix viscous`` gamma plus ``fix addforce`` gamma v_inf and the conservative forces scaled by
  gamma / zeta, where gamma = m (1 - e) / dt. Velocity Verlet's half-step velocities then obey
  v_h' = v_h + (dt / m) gamma (w - v_h) = w + (v_h - w) e and r' = r + dt v_h': exactly the
  exponential scheme, with the package's velocity being LAMMPS's half-step velocity. One LAMMPS
  ``run`` must cover the whole trajectory for that identity to hold (each new ``run`` recomputes
  the forces with the full-step velocity, a change of O(dt) in that one step's drag); the
  period measurement therefore reads positions from a dump, not between runs. Timing runs may
  be split freely (the cost does not depend on it).
* ``verlet``: the plain alternative, velocity Verlet with the physical drag zeta (gamma = zeta,
  forces unscaled): the same equation of motion, m dv/dt = zeta (v_inf - v) + f, integrated by a
  different (explicit, first-order in the drag) scheme.

:func:`load_lammps` imports the PyPI wheel (``pip install "lammps[mpi]"``), whose liblammps needs
the MPICH wheel's libmpi.so.12, installed under ``<prefix>/lib`` where the loader does not look:
it is loaded first by its full path (then liblammps finds it); :func:`reexec_with_library_path`
is the fallback for scripts (re-exec with LD_LIBRARY_PATH).
"""

from __future__ import annotations

import ctypes
import glob
import os
import sys
import tempfile
from dataclasses import dataclass
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

from openmm_fibre.engines.openmm.forces import is_straight  # noqa: E402
from openmm_fibre.particles.layout import stokes_drag  # noqa: E402

SCHEMES = ("overdamped", "exponential", "verlet")

# OpenMP threads that wait for each other by spinning ("active", libgomp's default) lose whole
# time slices when the cores are shared: on this 2-core machine with two other busy processes, 2
# threads ran a 160-subunit rod at 870 steps/s with spinning and 1.8e4 with passive waits (1
# thread: 2.2e4 to 3.4e4). libgomp reads the policy when liblammps loads it, which is at the first
# lammps.lammps(); a value set by the user is kept.
OMP_WAIT_POLICY = os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")
_REEXEC_FLAG = "OPENMM_FIBRE_LAMMPS_REEXEC"


def _library_dirs():
    """Where the MPICH wheel's libmpi.so.12 may be: <prefix>/lib of this interpreter (a venv or
    not), <site-packages>/../.. and the files the mpich distribution lists."""
    dirs = [Path(sys.prefix) / "lib", Path(sys.base_prefix) / "lib"]
    try:
        import lammps

        dirs.append(Path(lammps.__file__).resolve().parents[3])  # site-packages/../../ = <prefix>/lib
    except ImportError:
        pass
    try:
        from importlib import metadata

        for f in metadata.files("mpich") or ():
            if f.name.startswith("libmpi.so"):
                dirs.append(Path(f.locate()).resolve().parent)
    except Exception:  # mpich not installed (a LAMMPS built without MPI needs none)
        pass
    out = []
    for d in dirs:
        if d.is_dir() and d not in out:
            out.append(d)
    return out


def _preload_mpi():
    for d in _library_dirs():
        for lib in sorted(glob.glob(str(d / "libmpi.so.*"))):
            try:
                ctypes.CDLL(lib, mode=ctypes.RTLD_GLOBAL)
                return lib
            except OSError:
                continue
    return None


def load_lammps():
    """(the ``lammps`` module, None) if a LAMMPS instance can be made here, else (None, why)."""
    try:
        import lammps
    except ImportError as e:
        return None, f"the lammps Python module is not installed ({e}); pip install \"lammps[mpi]\""
    try:
        lammps.lammps(cmdargs=["-log", "none", "-screen", "none", "-nocite"]).close()
        return lammps, None
    except OSError as first:
        if _preload_mpi() is None:
            return None, f"liblammps does not load ({first}) and no libmpi.so.* was found in {_library_dirs()}"
        try:
            lammps.lammps(cmdargs=["-log", "none", "-screen", "none", "-nocite"]).close()
            return lammps, None
        except OSError as e:
            return None, f"liblammps does not load ({e})"


def reexec_with_library_path():
    """Re-run this script with the library directories on LD_LIBRARY_PATH (once); returns only
    where that was already tried or there is nothing to add."""
    if os.environ.get(_REEXEC_FLAG):
        return
    dirs = [str(d) for d in _library_dirs()]
    old = os.environ.get("LD_LIBRARY_PATH", "")
    if not dirs or all(d in old.split(":") for d in dirs):
        return
    env = dict(os.environ, LD_LIBRARY_PATH=":".join(dirs + ([old] if old else [])), **{_REEXEC_FLAG: "1"})
    os.execve(sys.executable, [sys.executable] + sys.argv, env)


def _f(v):
    """A number as LAMMPS reads it back exactly (17 significant digits)."""
    return repr(float(v))


def _types(values):
    """Type index (1-based) of each row of ``values`` and the distinct rows, in first-seen order."""
    values = np.asarray(values, float)
    if not len(values):
        return np.zeros(0, int), values.reshape(0, values.shape[-1] if values.ndim == 2 else 1)
    uniq, first, inverse = np.unique(values, axis=0, return_index=True, return_inverse=True)
    order = np.argsort(first)
    rank = np.empty_like(order)
    rank[order] = np.arange(len(order))
    return rank[inverse.reshape(-1)] + 1, uniq[order]


def write_data(path, layout, box):
    """A LAMMPS data file (atom_style angle) of the layout: returns (atom types (N,) 1-based, their
    (radius, mass) rows, bond coefficient rows (K, r0), straight-angle flags and coefficient rows
    (K, theta0 degrees) of the angle types)."""
    x = np.asarray(layout.positions, float)
    n = len(x)
    atype, amix = _types(np.column_stack([layout.radius, layout.mass]))
    keep_b = np.asarray(layout.k_bond) > 0
    bonds = np.asarray(layout.bonds)[keep_b]
    btype, bco = _types(np.column_stack([np.asarray(layout.k_bond)[keep_b] / 2.0,
                                         np.asarray(layout.rest_lengths)[keep_b]]))
    keep_a = np.asarray(layout.k_angle) > 0
    angles = np.asarray(layout.angles)[keep_a]
    rest = np.asarray(layout.rest_angles, float)[keep_a]
    kb = np.asarray(layout.k_angle, float)[keep_a]
    straight = is_straight(rest)
    # straight: (1, K = kb, 180); bent: (0, K = kb / 2, theta0 in degrees)
    arow = np.column_stack([straight.astype(float), np.where(straight, kb, kb / 2.0),
                            np.where(straight, 180.0, np.degrees(rest))])
    atyp, aco = _types(arow)
    lines = ["LAMMPS data file from openmm_fibre (scripts/lammps_peer.py)", "",
             f"{n} atoms", f"{len(bonds)} bonds", f"{len(angles)} angles",
             f"{len(amix)} atom types", f"{max(len(bco), 1)} bond types", f"{len(aco)} angle types", ""]
    for (lo, hi), ax in zip(box, "xyz"):
        lines.append(f"{_f(lo)} {_f(hi)} {ax}lo {ax}hi")
    lines += ["", "Masses", ""]
    lines += [f"{t + 1} {_f(m)}" for t, (_, m) in enumerate(amix)]
    with open(path, "w") as fh:
        fh.write("\n".join(lines) + "\n\nAtoms # angle\n\n")
        ids = np.arange(1, n + 1)
        mol = np.asarray(layout.particle_of) + 1
        np.savetxt(fh, np.column_stack([ids, mol, atype, x]), fmt=["%d", "%d", "%d", "%.17g", "%.17g", "%.17g"])
        if len(bonds):
            fh.write("\nBonds\n\n")
            np.savetxt(fh, np.column_stack([np.arange(1, len(bonds) + 1), btype, bonds + 1]), fmt="%d")
        if len(angles):
            fh.write("\nAngles\n\n")
            np.savetxt(fh, np.column_stack([np.arange(1, len(angles) + 1), atyp, angles + 1]), fmt="%d")
    return atype, amix, bco, aco


def box_of(layout, strain=0.0, rate=1.0, unit_gradient=None, margin=10.0):
    """A box holding the subunits over ``strain`` of flow: each particle turns about its centroid
    within its own largest extent, and the flow carries centroids by up to |K x| strain."""
    x = np.asarray(layout.positions, float)
    reach = 0.0
    cent = np.zeros((layout.n_particles, 3))
    for k in range(layout.n_particles):
        xs = x[layout.offsets[k]:layout.offsets[k + 1]]
        cent[k] = xs.mean(axis=0)
        reach = max(reach, float(np.max(np.linalg.norm(xs - cent[k], axis=1))))
    drift = np.zeros(3)
    if unit_gradient is not None:
        drift = np.max(np.abs(cent @ np.asarray(unit_gradient).T), axis=0) * abs(strain)
    pad = reach + float(np.max(layout.radius)) + margin + drift
    lo, hi = cent.min(axis=0) - pad, cent.max(axis=0) + pad
    return list(zip(lo, hi))


@dataclass(frozen=True)
class PreparedData:
    path: Path
    box: list
    meta: tuple


def prepare(layout, flow, strain, workdir):
    """Write the data file of ``layout`` (box for ``strain`` of ``flow``) into ``workdir``."""
    box = box_of(layout, strain, float(flow.rate), np.asarray(flow.unit_gradient, float))
    path = Path(workdir) / "fibre.data"
    return PreparedData(path, box, write_data(path, layout, box))


class LammpsPeer:
    """One LAMMPS instance running ``layout`` in the linear flow ``flow``.

    Parameters
    ----------
    layout : SubunitLayout
    flow : LinearFlow
    viscosity : float
    dt : float
        Step in strain (the time step is dt / |rate|, as in the package).
    scheme : {"overdamped", "exponential", "verlet", None}
        None: forces only (no integration fix; :meth:`forces`).
    threads : int
        OpenMP threads (the OPENMP package's ``/omp`` styles, ``-sf omp -pk omp N``) for
        threads > 1; one MPI rank always.
    strain : float
        How much strain the box must hold (it is fixed, ``boundary f f f``).
    prepared : PreparedData, optional
        The data file of this layout from :func:`prepare` (written once for several runs).
    """

    def __init__(self, layout, flow, viscosity, dt, scheme="overdamped", *, threads=1, strain=10.0,
                 workdir=None, prepared=None):
        lammps, why = load_lammps()
        if lammps is None:
            raise RuntimeError(why)
        if scheme not in SCHEMES + (None,):
            raise ValueError(f"scheme must be one of {SCHEMES} or None, got {scheme!r}")
        self.layout, self.flow, self.scheme = layout, flow, scheme
        self.n = layout.n_subunits
        self.rate = float(flow.rate)
        self.dt_time = float(dt) / abs(self.rate)
        self.strain_step = float(dt)
        self.steps = 0
        args = ["-log", "none", "-screen", "none", "-nocite"]
        if threads > 1:
            args += ["-sf", "omp", "-pk", "omp", str(int(threads))]
        self.lmp = lmp = lammps.lammps(cmdargs=args)
        self._tmp = None
        if workdir is None:
            self._tmp = tempfile.TemporaryDirectory(prefix="fibre-lammps-")
            workdir = self._tmp.name
        self.workdir = Path(workdir)
        K = np.asarray(flow.unit_gradient, float)
        if prepared is None:
            prepared = prepare(layout, flow, strain, self.workdir)
        path, box, (atype, amix, bco, aco) = prepared.path, prepared.box, prepared.meta
        c = lmp.command
        c("units lj")
        c("atom_style angle")
        c("atom_modify map array sort 0 0.0")  # positions are read back by atom ID; keep the input order
        c("boundary f f f")
        # No pair interactions. With one rank and a box that holds the whole run no atom changes
        # owner, so the bonded lists built at set-up stay valid: no rebuilds during runs.
        volume = float(np.prod([hi - lo for lo, hi in box]))
        c("neighbor 0.0 bin")
        c(f"neigh_modify every 100000000 delay 0 check no binsize {_f(max(2.0, (volume / 1e6) ** (1 / 3)))}")
        self.atom_types = atype
        c(f"read_data {path}")
        # pair_style zero computes nothing, but without any pair style the OPENMP package's
        # bonded styles leave their per-thread forces unreduced (wrong forces with 2 threads,
        # LAMMPS 2025.7.22 wheel; tests/test_lammps_peer.py checks it)
        c("pair_style zero 0.1")
        c("pair_coeff * *")
        # The conservative forces are scaled by gamma / zeta in the exact mapping of the
        # exponential scheme (see the module docstring): one factor per atom type.
        zeta = stokes_drag(viscosity, amix[:, 0])
        mass = amix[:, 1]
        if scheme == "exponential":
            decay = np.exp(-self.dt_time * zeta / mass)
            gamma = mass * (1.0 - decay) / self.dt_time
        else:
            decay, gamma = None, zeta
        scale = gamma / zeta
        if len(np.unique(scale)) > 1 and (len(bco) or len(aco)):
            raise NotImplementedError("the exponential mapping needs one (radius, mass) per layout (bonds join "
                                      "subunits of different drag)")
        s = float(scale[0])
        self.force_scale = s
        if len(bco):
            c("bond_style harmonic")
            for t, (k, r0) in enumerate(bco, start=1):
                c(f"bond_coeff {t} {_f(s * k)} {_f(r0)}")
        else:
            c("bond_style zero")
            c("bond_coeff * 1.0")
        if len(aco):
            kinds = {int(r[0]) for r in aco}
            hybrid = len(kinds) == 2
            c("angle_style " + ("hybrid cosine harmonic" if hybrid else ("cosine" if 1 in kinds else "harmonic")))
            for t, (st, k, th0) in enumerate(aco, start=1):
                style = ("cosine " if st else "harmonic ") if hybrid else ""
                c(f"angle_coeff {t} {style}{_f(s * k)}" + ("" if st else f" {_f(th0)}"))
        c("special_bonds lj/coul 1.0 1.0 1.0")
        c(f"timestep {_f(self.dt_time)}")
        c("thermo 0")
        c("compute pe_fibre all pe bond angle")
        c("thermo_style custom step c_pe_fibre")  # evaluated on every run's last step
        if scheme is not None:
            comps = ("x", "y", "z")
            for t in range(1, len(amix) + 1):
                g = f"t{t}"
                c(f"group {g} type {t}")
                fx = []
                for i in range(3):
                    # gamma v_inf,i = sum_j (gamma rate K_ij) x_j, coefficients folded
                    coef = [(float(gamma[t - 1] * self.rate * K[i, j]), comps[j]) for j in range(3) if K[i, j] != 0.0]
                    if not coef:  # a constant component: no per-atom variable to evaluate
                        fx.append("0.0")
                        continue
                    expr = "".join((f"{_f(a)}*{q}" if k == 0 else f" {'-' if a < 0 else '+'} {_f(abs(a))}*{q}")
                                   for k, (a, q) in enumerate(coef))
                    name = f"flow_{g}_{comps[i]}"
                    c(f"variable {name} atom {expr}")
                    fx.append(f"v_{name}")
                if scheme == "overdamped":
                    c(f"fix move_{g} {g} brownian 1.0 1 rng none gamma_t {_f(zeta[t - 1])}")
                else:
                    if t == 1:
                        c("fix move all nve")
                    c(f"fix drag_{g} {g} viscous {_f(gamma[t - 1])}")
                c(f"fix flow_{g} {g} addforce {' '.join(fx)}")
            if scheme != "overdamped":
                # velocity Verlet's half-step velocity must be the package's start velocity
                # v0 = v_inf(x0) after the first half kick: v_L0 = w + 2 e / (1 + e) (v0 - w)
                # for the exponential mapping (w = v_inf + f / zeta); for plain Verlet v_L0 = v0.
                x = np.asarray(layout.positions, float)
                v0 = self.rate * x @ K.T
                if scheme == "exponential":
                    from openmm_fibre.engines.reference.engine import reference_forces

                    zi = zeta[atype - 1][:, None]
                    ei = decay[atype - 1][:, None]
                    w = v0 + reference_forces(layout)(x) / zi
                    v0 = w + 2.0 * ei / (1.0 + ei) * (v0 - w)
                self._set_per_atom("v", v0)
        c("run 0")

    # -- access by atom ID ----------------------------------------------------
    def _order(self):
        ids = self.lmp.numpy.extract_atom("id")
        return np.asarray(ids[: self.n]) - 1

    def _get(self, name):
        a = np.asarray(self.lmp.numpy.extract_atom(name)[: self.n], float)
        out = np.empty((self.n, 3))
        out[self._order()] = a
        return out

    def _set_per_atom(self, name, values):
        a = self.lmp.numpy.extract_atom(name)
        a[: self.n] = np.asarray(values, float)[self._order()]

    def positions(self):
        return self._get("x")

    def forces(self):
        """The forces of the last evaluation, unscaled to the package's conservative forces (no
        integration fix: scheme None)."""
        return self._get("f") / self.force_scale

    def set_positions(self, x):
        self._set_per_atom("x", x)
        self.lmp.command("run 0")

    def energy(self):
        """Bond + angle energy of the last evaluation (unscaled)."""
        return float(self.lmp.numpy.extract_compute("pe_fibre", 0, 0)) / self.force_scale

    # -- stepping ---------------------------------------------------------------
    def step(self, n=1):
        """n more steps (a new ``run``: see the module docstring on the exponential mapping).
        ``pre no`` skips the set-up: right only because no command changes the system between runs
        (a fix added or replaced without a set-up keeps stale constants: fix brownian then does not
        move the atoms)."""
        self.lmp.command(f"run {int(n)} pre no post no")
        self.steps += int(n)

    @property
    def strain(self):
        return self.steps * self.strain_step

    def trajectory(self, n_steps, every):
        """Positions every ``every`` steps over ``n_steps`` more steps, from one ``run`` with a
        dump (frames, N, 3), the start included. Call it first (from step 0) for the exponential
        mapping's exactness."""
        path = self.workdir / "traj.txt"
        c = self.lmp.command
        c(f"dump fibre_traj all custom {int(every)} {path} id x y z")
        c("dump_modify fibre_traj sort id format float %.17g")
        # A new dump needs a full set-up ("pre yes"), which recomputes the forces with the
        # velocities held now: exact for the exponential mapping only from step 0, where they are
        # the start velocities (see the module docstring).
        c(f"run {int(n_steps)} post no")
        c("undump fibre_traj")
        self.steps += int(n_steps)
        frames = []
        with open(path) as fh:
            lines = fh.read().split("\n")
        i = 0
        while i < len(lines):
            if lines[i].startswith("ITEM: NUMBER OF ATOMS"):
                na = int(lines[i + 1])
                j = lines.index("ITEM: ATOMS id x y z", i)
                block = np.array([ln.split() for ln in lines[j + 1:j + 1 + na]], float)
                frames.append(block[np.argsort(block[:, 0]), 1:])
                i = j + 1 + na
            else:
                i += 1
        return np.array(frames)

    def close(self):
        self.lmp.close()
        if self._tmp is not None:
            self._tmp.cleanup()
