"""One simulation of non-interacting particles in an imposed flow, on either engine.

:class:`FibreSimulation` owns the particles, the flow and an engine: the OpenMM engine (System,
CustomIntegrator and Context on a chosen platform) or the NumPy reference engine. Both expose
the same small interface (``step``, ``state``, ``strain``, ``set_rate``, ``checkpoint``,
``restore``), so scenarios, reporters and tests run unchanged on either.
"""

from __future__ import annotations

import numpy as np
import openmm as mm

from openmm_fibre.errors import ParameterError
from openmm_fibre.flows.linear import LinearFlow
from openmm_fibre.engines.openmm.integrators import InertialStokesIntegrator, OverdampedStokesIntegrator
from openmm_fibre.flows.cell import CellError, bond_tree
from openmm_fibre.interactions.pairs import contact_statistics, lubrication_force, plugin, wake_force
from openmm_fibre.engines.reference.engine import ReferenceEngine
from openmm_fibre.engines.stability import TimeStepError, stable_time_step
from openmm_fibre.engines.openmm.system import build_system
from openmm_fibre.particles.layout import stokes_drag

__all__ = ["FibreSimulation", "OpenMMEngine", "ENGINES", "PLATFORMS"]

ENGINES = ("openmm", "reference")
# The loosest relative residual of the lubrication velocity solve on single/mixed precision platforms.
SINGLE_TOLERANCE = 1e-5
PLATFORMS = ("auto", "Reference", "CPU", "OpenCL", "CUDA")


def choose_platform(system) -> str:
    """The platform "auto" stands for: Reference while the System has only bonded forces and
    this package's plugin forces.

    On the CPU platform a CustomIntegrator and bonded forces run the same single-threaded
    Reference code with more overhead (docs/PERFORMANCE.md measures it 1.5-2.5x slower below
    ~3,000 subunits); its own speed is in OpenMM's nonbonded (pair) forces. The plugin's
    lubrication and wake forces run the same kernels on both (docs/PERFORMANCE.md, suspension).
    """
    bonded = (mm.HarmonicBondForce, mm.CustomCompoundBondForce, mm.HarmonicAngleForce, mm.CustomBondForce,
              mm.CustomExternalForce)
    forces = [system.getForce(i) for i in range(system.getNumForces())]
    return "Reference" if all(isinstance(f, bonded) or _is_plugin_force(f) for f in forces) else "CPU"


def _is_plugin_force(force) -> bool:
    try:
        import openmm_fibre_plugin as P
    except ImportError:
        return False
    return bool(P.FibreLubricationForce.isinstance(force) or P.FibreWakeForce.isinstance(force))


def _platform(name, precision):
    names = [mm.Platform.getPlatform(i).getName() for i in range(mm.Platform.getNumPlatforms())]
    if name not in names:
        raise ParameterError(f"OpenMM platform {name!r} is not available here (available: {', '.join(names)})")
    platform = mm.Platform.getPlatformByName(name)
    props = {}
    if name in ("OpenCL", "CUDA"):
        # Mixed precision keeps positions and the per-DOF updates in double: a small strain
        # step added to a position of order 100 is lost in single precision.
        props["Precision"] = precision or "mixed"
    elif precision not in (None, "double"):
        raise ParameterError(f"platform {name} computes in double precision; precision {precision!r} is not offered")
    return platform, props


def _lubrication_solver(interactions, engine, platform, scheme, layout, viscosity):
    """("force" or "integrator", the relaxation time for the exponential scheme or None): where
    the OpenMM engine solves the lubrication-coupled velocities (see :class:`Interactions`)."""
    if interactions is None or not interactions.lubrication or engine != "openmm":
        return "integrator", None
    choice = interactions.solver
    tau = None
    reasons = []
    if platform in ("OpenCL", "CUDA"):
        reasons.append(f"the {platform} platform has no solve mode")
    if scheme == "exponential":
        taus = layout.relaxation_time(viscosity)
        if np.ptp(taus) > 1e-12 * taus.max():
            reasons.append("the exponential scheme's relaxation time m / zeta differs between subunits")
        tau = float(taus[0])
    if choice == "integrator" or (choice == "auto" and reasons):
        return "integrator", None
    if reasons:
        raise ParameterError("interactions solver 'force' is not available here: " + "; ".join(reasons))
    return "force", tau


class OpenMMEngine:
    """The OpenMM engine: a Context with a Stokes CustomIntegrator."""

    name = "openmm"

    def __init__(self, psys, flow, viscosity, dt, scheme, platform="auto", precision=None, interactions=None,
                 cell=None, lubrication_solver="integrator", relax_tau=None):
        radii = psys.layout.radius
        if scheme in ("overdamped", "heun"):
            self.integrator = OverdampedStokesIntegrator(dt, flow, viscosity, radii,
                                                         scheme="euler" if scheme == "overdamped" else "heun",
                                                         interactions=interactions,
                                                         lubrication_solver=lubrication_solver)
        else:
            self.integrator = InertialStokesIntegrator(dt, flow, viscosity, radii, scheme=scheme,
                                                       interactions=interactions,
                                                       lubrication_solver=lubrication_solver, relax_tau=relax_tau)
        if cell is not None:
            self.integrator.add_relative_velocity()
        if platform == "auto":
            platform = choose_platform(psys.system)
        plat, props = _platform(platform, precision)
        if interactions is not None and props.get("Precision", "double") != "double":
            # Single and mixed precision compute the lubrication force in float: its residual
            # cannot fall below about 1e-7 relative, so the solve stops at SINGLE_TOLERANCE.
            tol = max(interactions.tolerance, SINGLE_TOLERANCE)
            self.integrator.setGlobalVariableByName("cg_tolerance2", tol * tol)
        self.context = mm.Context(psys.system, self.integrator, plat, props)
        self.platform = plat.getName()
        self.cell = cell
        self._tree = bond_tree(psys.layout) if cell is not None else None
        self._unit_gradient = getattr(flow, "unit_gradient", None)
        margin = plugin().FibreLubricationForce.MovingImageMargin() if self.integrator.lubricated else np.inf
        if cell is not None and self.platform in ("OpenCL", "CUDA") and dt > margin:
            raise ParameterError(f"lubrication in a periodic cell on {self.platform} needs a strain step of at most "
                             f"{margin} (its neighbour list allows the sheared images to move that much "
                             f"of the cell height within a step), got dt = {dt}")
        if self.integrator.resolve_cutoff and self.platform not in ("Reference", "CPU"):
            raise ParameterError(f"interactions resolve_cutoff runs on the Reference and CPU platforms (the plugin "
                             f"force's crossing mode), not on {self.platform}")
        if cell is not None and scheme in ("exponential", "trapezoidal") and self.platform in ("OpenCL", "CUDA"):
            raise CellError(f"inertial schemes in a periodic cell run on Reference or CPU only: {self.platform} wraps "
                            "positions without the Lees-Edwards velocity jump; use scheme overdamped or heun there")
        x = psys.layout.positions
        self.context.setPositions(x)
        self.context.setVelocities(flow.velocity(x))

    def step(self, n=1):
        if self.cell is None:
            self.integrator.step(int(n))
            return
        # Lees-Edwards: the box follows the flow every step (a Python loop of single steps
        # costs about the same as step(n); the update is a few microseconds).
        shear = self.integrator.getGlobalVariableByName("shear")
        increment = self.integrator.getGlobalVariableByName("strain_step") * np.sign(self.rate)
        for _ in range(int(n)):
            self.integrator.step(1)
            shear += increment
            self._set_box(shear)

    def _set_box(self, shear):
        a, b, c = self.cell.box_vectors(shear)
        b[0] = b[0] or 1e-9 * a[0]
        self.context.setPeriodicBoxVectors(mm.Vec3(*a), mm.Vec3(*b), mm.Vec3(*c))

    @property
    def shear(self):
        return self.integrator.getGlobalVariableByName("shear")

    def state(self):
        s = self.context.getState(getPositions=True, getVelocities=True)
        x = s.getPositions(asNumpy=True).value_in_unit(mm.unit.nanometer)
        v = s.getVelocities(asNumpy=True).value_in_unit(mm.unit.nanometer / mm.unit.picosecond)
        if self.cell is not None:
            # Whole particles, and velocities of those positions: relative velocity + local flow.
            x = self.cell.whole(x, self._tree, self.shear)
            w = np.array([[u.x, u.y, u.z] for u in self.integrator.getPerDofVariableByName("v_relative")])
            if self.strain > 0:
                v = w + self.rate * x @ self._unit_gradient.T
        return x, v

    def lubrication_statistics(self):
        """Velocity-solve diagnostics: ``iterations_max`` (the most CG iterations one solve took),
        ``unconverged`` (solves stopped at the iteration limit) and, with the force's solver,
        ``solves`` and ``iterations_mean``; None without lubrication."""
        if self.integrator.lubrication_solver is None:
            return None
        if self.integrator.lubrication_solver == "integrator":
            return self._with_substeps({"solver": "integrator",
                                        "iterations_max": self.integrator.getGlobalVariableByName("lub_iterations_max"),
                                        "unconverged": self.integrator.getGlobalVariableByName("lub_unconverged")})
        from openmm_fibre.interactions.pairs import plugin

        system = self.context.getSystem()
        force = next(plugin().FibreLubricationForce.cast(system.getForce(k)) for k in range(system.getNumForces())
                     if plugin().FibreLubricationForce.isinstance(system.getForce(k)))
        stat = [force.getSolverStatistic(self.context, k) for k in range(5)]
        out = {"solver": "force", "solves": stat[0], "iterations_mean": stat[1] / stat[0] if stat[0] else 0.0,
               "iterations_max": stat[2], "unconverged": stat[3], "residual_max": stat[4]}
        return self._with_substeps(out)

    def _with_substeps(self, stats):
        if self.integrator.resolve_cutoff:
            stats["substeps"] = self.integrator.getGlobalVariableByName("lub_substeps")
        return stats

    def forces(self):
        s = self.context.getState(getForces=True)
        return s.getForces(asNumpy=True).value_in_unit(mm.unit.kilojoule_per_mole / mm.unit.nanometer)

    @property
    def strain(self):
        return self.integrator.getGlobalVariableByName("strain")

    @property
    def rate(self):
        return self.integrator.getGlobalVariableByName("rate")

    def set_rate(self, rate):
        self.integrator.set_rate(rate)

    def checkpoint(self) -> bytes:
        return self.context.createCheckpoint()

    def restore(self, data: bytes):
        self.context.loadCheckpoint(data)
        self.integrator.sync_step_size()
        if self.cell is not None:
            self._set_box(self.shear)


class _ReferenceAdapter(ReferenceEngine):
    def state(self):
        return self.x.copy(), self.v.copy()


def _check_cell(cell, flow, particles, interactions):
    K = getattr(flow, "unit_gradient", None)
    shear = np.zeros((3, 3))
    shear[0, 1] = 1.0
    if K is None or not np.array_equal(np.asarray(K), shear):
        raise CellError(f"a periodic cell needs simple shear (flow along x, gradient along y: Lees-Edwards "
                        f"boundaries); the flow {getattr(flow, 'name', type(flow).__name__)!r} in a periodic cell is not "
                        "supported")
    if interactions is not None and interactions.lubrication:
        amax = max(p.radius for p in particles)
        cell.check_reach(2 * amax + interactions.cutoff, "lubrication")


class FibreSimulation:
    """Particles in a linear flow, integrated by one engine.

    Parameters
    ----------
    particles : list of Species
        Already placed and oriented; they interact only through ``interactions``.
    flow : LinearFlow or FieldFlow
    viscosity : float
        Solvent viscosity eta (drag 6 pi eta a per subunit).
    dt : float
        Step in strain units.
    scheme : {"overdamped", "heun", "exponential", "trapezoidal"}
        "overdamped" (forward Euler) and "heun" (second order) integrate the inertialess
        equation; the other two the inertial eq. 5.15
        with subunit masses from the particles.
    engine : {"openmm", "reference"}
    platform : str
        OpenMM platform name (openmm engine only), or "auto" (:func:`choose_platform`).
    precision : str, optional
        OpenCL/CUDA precision ("mixed" by default, or "double", "single").
    check_stability : bool
        Refuse a dt above the linear stability limit (:mod:`openmm_fibre.engines.stability`), at the
        smallest |rate| among ``flow.rate`` and ``rates`` (later rates the run will use: a step
        of dt strain is dt / |rate| in time), and refuse later :meth:`set_rate` calls that would
        exceed it.
    rates : sequence of float
        Other flow rates this run will switch to.
    interactions : Interactions, optional
        Inter-particle lubrication (:mod:`openmm_fibre.interactions.pairs`); default none.
    cell : PeriodicCell, optional
        A periodic cell (:mod:`openmm_fibre.flows.cell`), sheared by Lees-Edwards boundaries; it needs
        simple shear (flow along x, gradient along y). Default: free space.
    """

    def __init__(self, particles, flow, viscosity, dt, scheme="overdamped", *,
                 engine="openmm", platform="auto", precision=None, check_stability=True, rates=(),
                 interactions=None, cell=None):
        if engine not in ENGINES:
            raise ParameterError(f"engine must be one of {ENGINES}, got {engine!r}")
        if not (np.isfinite(viscosity) and viscosity > 0):
            raise ParameterError(f"viscosity must be > 0, got {viscosity}")
        if not (np.isfinite(dt) and dt > 0):
            raise ParameterError(f"dt must be > 0, got {dt}")
        self.particles = list(particles)
        self.flow = flow
        self.viscosity = float(viscosity)
        self.dt = float(dt)
        self.scheme = scheme
        self._time_limit = np.inf
        waked = interactions is not None and interactions.wake
        if waked and scheme in ("exponential", "trapezoidal"):
            raise ParameterError(
                "the Oseen wake runs with the overdamped schemes (euler, heun) only: with inertia the point force "
                "zeta (v - v_inf) feeds the lagged wake back on itself with a gain of the summed Oseen couplings "
                "(above 1 for most spaceframes), and the iteration diverges")
        if check_stability:
            slowest = min([abs(flow.rate)] + [abs(float(r)) for r in rates])
            limit, k = stable_time_step(self.particles, viscosity, scheme, slowest)
            wake = ""
            if waked:
                # The wake lags a step behind the forces it comes from: each particle's own wake
                # and the coupling between particles (stability.check_wake) narrow the limit.
                from openmm_fibre.engines.stability import check_wake
                from openmm_fibre.particles.layout import SubunitLayout

                factor, kw = check_wake(self.particles, SubunitLayout.from_particles(self.particles), interactions,
                                        scheme, cell)
                limit *= factor
                wake = (" with the Oseen wake (stability.wake_factor)" if kw >= 0 else
                        f" with the Oseen wake's coupling between particles (factor {factor:.3g}, "
                        "stability.wake_between_factor)")
            self._time_limit = limit / slowest
            if dt > limit:
                at = "" if slowest == abs(flow.rate) else f" at the slowest flow rate {slowest:.4g}"
                raise TimeStepError(
                    f"dt = {dt:.4g} strain is above the stability limit {limit:.4g}{at} of the {scheme} scheme{wake} "
                    f"for particle {k} ({self.particles[k].name}: stiffness, drag 6*pi*eta*a = "
                    f"{float(stokes_drag(viscosity, self.particles[k].radius)):.4g}, mass {self.particles[k].mass:.4g}); "
                    f"use dt <= {limit:.4g}")
            self.stable_dt = limit
        self.interactions = interactions if interactions is not None and interactions.active else None
        if self.interactions is not None and self.interactions.lubrication and scheme == "trapezoidal":
            raise ParameterError("lubrication needs the overdamped, heun or exponential scheme: the explicit trapezoidal "
                             "scheme (eq. 5.16) is unstable for the large squeeze resistance near contact")
        self.cell = cell
        if cell is not None:
            _check_cell(cell, flow, self.particles, self.interactions)
        self.psys = build_system(self.particles, cell)
        solver, relax_tau = _lubrication_solver(self.interactions, engine, platform, scheme, self.layout, viscosity)
        if self.interactions is not None and engine == "openmm":
            system = self.psys.system
            if not any(system.getForce(k).getForceGroup() == 0 for k in range(system.getNumForces())):
                # The integrator reads conservative forces as f0, which needs a force in group 0.
                empty = mm.CustomExternalForce("0")
                empty.setName("NoBonds")
                system.addForce(empty)
            if self.interactions.lubrication:
                system.addForce(lubrication_force(self.layout, self.interactions, viscosity, flow=flow,
                                                  periodic=cell is not None, solve=solver == "force"))
            if self.interactions.wake:
                system.addForce(wake_force(self.layout, self.interactions, viscosity, periodic=cell is not None))
        if engine == "openmm":
            self.engine = OpenMMEngine(self.psys, flow, viscosity, dt, scheme, platform, precision, self.interactions,
                                       cell, lubrication_solver=solver, relax_tau=relax_tau)
        else:
            self.engine = _ReferenceAdapter(self.psys.layout, flow, viscosity, dt, scheme, self.interactions, cell)

    # delegation
    @property
    def layout(self):
        return self.psys.layout

    @property
    def topology(self):
        return self.psys.topology

    @property
    def strain(self) -> float:
        return self.engine.strain

    @property
    def engine_name(self) -> str:
        return self.engine.name

    @property
    def platform(self) -> str:
        return self.engine.platform

    def step(self, n=1):
        self.engine.step(n)

    def state(self):
        """(positions, velocities), each (N, 3), in one engine query."""
        return self.engine.state()

    def set_rate(self, rate):
        """Change the flow rate during a run (negative reverses the flow). The strain step stays
        dt, so the time step becomes dt / |rate|; a rate that makes it unstable is refused."""
        if not np.isfinite(rate) or rate == 0:
            raise ParameterError(f"flow rate must be finite and non-zero, got {rate}")
        if self.dt / abs(rate) > self._time_limit:
            raise TimeStepError(f"flow rate {rate:.4g} would make the time step dt/|rate| = {self.dt / abs(rate):.4g} "
                                f"exceed the stability limit {self._time_limit:.4g}; use |rate| >= "
                                f"{self.dt / self._time_limit:.4g} or a smaller dt")
        self.engine.set_rate(rate)

    def contacts(self, positions=None):
        """(contact events now: pairs of different particles closer than the contact gap,
        smallest inter-particle gap within the lubrication cutoff or +inf); (0, inf) without
        interactions."""
        if self.interactions is None:
            return 0, np.inf
        x = self.state()[0] if positions is None else positions
        return contact_statistics(x, self.layout.particle_of, self.layout.radius, self.interactions,
                                  self.cell, self.engine.shear)

    def run_to(self, strain):
        """Step until the given strain is reached (to the nearest step)."""
        n = int(round((strain - self.strain) / self.dt))
        if n > 0:
            self.step(n)

    def checkpoint(self) -> bytes:
        return self.engine.checkpoint()

    def restore(self, data: bytes):
        self.engine.restore(data)
