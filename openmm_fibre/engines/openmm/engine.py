"""The OpenMM engine: a Context with a Stokes CustomIntegrator on a chosen platform.

It implements :class:`openmm_fibre.engines.base.Engine`. The System comes from
:func:`openmm_fibre.engines.openmm.system.build_system` (plus the plugin's lubrication and wake
forces); the integrators are :mod:`openmm_fibre.engines.openmm.integrators`.
"""

from __future__ import annotations

import logging

import numpy as np
import openmm as mm

from openmm_fibre.capabilities import GPU, check, combination_of
from openmm_fibre.engines.fluid import fluid_forces
from openmm_fibre.engines.openmm.compiled import choose_integrator, compiled_integrator, single_relaxation_time
from openmm_fibre.engines.openmm.integrators import InertialStokesIntegrator, OverdampedStokesIntegrator
from openmm_fibre.errors import ParameterError
from openmm_fibre.flows.cell import bond_tree
from openmm_fibre.interactions.pairs import plugin

__all__ = ["OpenMMEngine", "choose_platform", "lubrication_solver", "PLATFORMS", "SINGLE_TOLERANCE"]

log = logging.getLogger(__name__)

PLATFORMS = ("auto", "Reference", "CPU", "OpenCL", "CUDA")
# The loosest relative residual of the lubrication velocity solve on single/mixed precision platforms.
SINGLE_TOLERANCE = 1e-5


# Below this many subunits the compiled integrator keeps to one thread (its default threshold,
# FibreStokesIntegrator::setThreadingThreshold; docs/PERFORMANCE.md measures where threads pay).
COMPILED_THREADING_THRESHOLD = 20000
PLATFORM_REASONS = {
    "custom": "only bonded and plugin forces: Reference is the fastest for a CustomIntegrator, docs/PERFORMANCE.md",
    "compiled": "the compiled integrator: CPU threads it from the threading threshold up, Reference below",
}


def choose_platform(system, integrator="custom") -> str:
    """The platform "auto" stands for.

    With the compiled integrator: CPU (threaded) from :data:`COMPILED_THREADING_THRESHOLD`
    subunits up, Reference below (the same single-threaded kernel, with less set-up).

    With a CustomIntegrator: Reference while the System has only bonded forces and this package's
    plugin forces. On the CPU platform a CustomIntegrator and bonded forces run the same
    single-threaded Reference code with more overhead (docs/PERFORMANCE.md measures it 1.5-2.5x
    slower below ~3,000 subunits); its own speed is in OpenMM's nonbonded (pair) forces.
    """
    if integrator == "compiled":
        return "CPU" if system.getNumParticles() >= COMPILED_THREADING_THRESHOLD else "Reference"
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
    if name in GPU:
        # Mixed precision keeps positions and the per-DOF updates in double: a small strain
        # step added to a position of order 100 is lost in single precision.
        props["Precision"] = precision or "mixed"
    elif precision not in (None, "double"):
        raise ParameterError(f"platform {name} computes in double precision; precision {precision!r} is not offered")
    return platform, props


def lubrication_solver(interactions, engine, platform, scheme, layout, viscosity):
    """("force" or "integrator", the relaxation time for the exponential scheme or None): where
    the OpenMM engine solves the lubrication-coupled velocities (see :class:`Interactions`);
    solver "auto" takes the force's own solve where it is offered."""
    if interactions is None or not interactions.lubrication or engine != "openmm":
        return "integrator", None
    choice = interactions.solver
    tau = None
    reasons = []
    if platform in GPU:
        reasons.append(f"the {platform} platform has no solve mode")
    if scheme == "exponential":
        tau = single_relaxation_time(layout, viscosity)
        if tau is None:
            reasons.append("the exponential scheme's relaxation time m / zeta differs between subunits")
    if choice == "integrator" or (choice == "auto" and reasons):
        if choice == "auto":
            log.info("lubrication solver: integrator (conjugate gradients in the CustomIntegrator): %s",
                     "; ".join(reasons))
        return "integrator", None
    if reasons:
        raise ParameterError("[interactions] solver: 'force' is not available here: " + "; ".join(reasons))
    if choice == "auto":
        log.info("lubrication solver: force (the plugin force solves the coupled velocities)")
    return "force", tau


class OpenMMEngine:
    """The OpenMM engine: a Context with a Stokes CustomIntegrator (:class:`~openmm_fibre.engines.base.Engine`).

    Parameters
    ----------
    psys : ParticleSystem
        From :func:`~openmm_fibre.engines.openmm.system.build_system`, with any plugin forces added.
    flow, viscosity, dt, scheme
        As :class:`~openmm_fibre.engines.simulation.FibreSimulation`.
    platform : str
        OpenMM platform name, or "auto" (:func:`choose_platform`, logged).
    precision : str, optional
        OpenCL/CUDA precision ("mixed" by default).
    interactions, cell
        Lubrication/wake settings and the Lees-Edwards cell, or None.
    lubrication_solver : {"integrator", "force"}
        From :func:`lubrication_solver`; ``relax_tau`` its relaxation time for the exponential scheme.
    """

    name = "openmm"

    def __init__(self, psys, flow, viscosity, dt, scheme, platform="auto", precision=None, interactions=None,
                 cell=None, lubrication_solver="integrator", relax_tau=None, integrator="auto"):
        radii = psys.layout.radius
        self.kind = choose_integrator(integrator, scheme, platform, interactions, psys.layout, viscosity, flow, cell)
        self.lubricated = interactions is not None and interactions.lubrication
        if self.kind == "compiled":
            self.integrator = compiled_integrator(dt, flow, viscosity, radii, scheme, interactions, cell)
            # the plugin force's own solve (Reference and CPU), or the step's conjugate gradients (OpenCL, CUDA)
            self.lubrication_solver = ("compiled" if platform in GPU else "force") if self.lubricated else None
            self.resolve_cutoff = False
        else:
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
            self.lubrication_solver = self.integrator.lubrication_solver
            self.resolve_cutoff = self.integrator.resolve_cutoff
        if platform == "auto":
            platform = choose_platform(psys.system, self.kind)
            log.info("platform auto: %s (%s)", platform, PLATFORM_REASONS[self.kind])
        check(combination_of(engine="openmm", scheme=scheme, flow=flow, interactions=interactions, cell=cell,
                             platform=platform, integrator=self.kind))
        plat, props = _platform(platform, precision)
        if self.lubricated and props.get("Precision", "double") != "double":
            # Single and mixed precision compute the lubrication force in float: its residual
            # cannot fall below about 1e-7 relative, so the solve stops at SINGLE_TOLERANCE.
            tol = max(interactions.tolerance, SINGLE_TOLERANCE)
            if self.kind == "custom":
                self.integrator.setGlobalVariableByName("cg_tolerance2", tol * tol)
            else:   # the compiled step reads the force's tolerance
                self._lubrication_force(psys.system).setSolverTolerance(tol)
        self.context = mm.Context(psys.system, self.integrator, plat, props)
        self.platform = plat.getName()
        self.cell = cell
        self._tree = bond_tree(psys.layout) if cell is not None else None
        self._unit_gradient = getattr(flow, "unit_gradient", None)
        margin = plugin().FibreLubricationForce.MovingImageMargin() if self.lubricated else np.inf
        if cell is not None and self.platform in GPU and dt > margin:
            raise ParameterError(f"lubrication in a periodic cell on {self.platform} needs a strain step of at most "
                             f"{margin} (its neighbour list allows the sheared images to move that much "
                             f"of the cell height within a step), got dt = {dt}")
        self.layout, self.flow, self.viscosity, self.scheme = psys.layout, flow, float(viscosity), scheme
        self.interactions = interactions
        x = psys.layout.positions
        self.context.setPositions(x)
        self.context.setVelocities(flow.velocity(x))

    def step(self, n=1):
        if self.cell is None or self.kind == "compiled":
            # (the compiled integrator moves a Lees-Edwards box inside each step)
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
        if self.kind == "compiled":
            return self.integrator.getShear()
        return self.integrator.getGlobalVariableByName("shear")

    def state(self):
        s = self.context.getState(getPositions=True, getVelocities=True)
        x = s.getPositions(asNumpy=True).value_in_unit(mm.unit.nanometer)
        v = s.getVelocities(asNumpy=True).value_in_unit(mm.unit.nanometer / mm.unit.picosecond)
        if self.cell is not None:
            # Whole particles, and velocities of those positions: relative velocity + local flow.
            stored = x
            x = self.cell.whole(x, self._tree, self.shear)
            if self.kind == "compiled":
                # Reference and CPU keep positions unwrapped: only the images moved by whole() change velocity
                w = v - self.rate * stored @ self._unit_gradient.T
            else:
                w = np.array([[u.x, u.y, u.z] for u in self.integrator.getPerDofVariableByName("v_relative")])
            if self.strain > 0:
                v = w + self.rate * x @ self._unit_gradient.T
        return x, v

    def lubrication_statistics(self):
        """Velocity-solve diagnostics: ``iterations_max`` (the most CG iterations one solve took),
        ``unconverged`` (solves stopped at the iteration limit) and, with the force's solver,
        ``solves`` and ``iterations_mean``; None without lubrication."""
        if self.lubrication_solver is None:
            return None
        if self.lubrication_solver == "integrator":
            return self._with_substeps({"solver": "integrator",
                                        "iterations_max": self.integrator.getGlobalVariableByName("lub_iterations_max"),
                                        "unconverged": self.integrator.getGlobalVariableByName("lub_unconverged")})
        if self.lubrication_solver == "compiled":
            stat = [self.integrator.getSolverStatistic(k) for k in range(5)]
        else:
            force = self._lubrication_force(self.context.getSystem())
            stat = [force.getSolverStatistic(self.context, k) for k in range(5)]
        out = {"solver": self.lubrication_solver, "solves": stat[0],
               "iterations_mean": stat[1] / stat[0] if stat[0] else 0.0,
               "iterations_max": stat[2], "unconverged": stat[3], "residual_max": stat[4]}
        return self._with_substeps(out)

    @staticmethod
    def _lubrication_force(system):
        from openmm_fibre.interactions.pairs import plugin

        P = plugin()
        return next(P.FibreLubricationForce.cast(system.getForce(k)) for k in range(system.getNumForces())
                    if P.FibreLubricationForce.isinstance(system.getForce(k)))

    def _with_substeps(self, stats):
        if self.resolve_cutoff:
            stats["substeps"] = self.integrator.getGlobalVariableByName("lub_substeps")
        return stats

    def forces(self):
        s = self.context.getState(getForces=True)
        return s.getForces(asNumpy=True).value_in_unit(mm.unit.kilojoule_per_mole / mm.unit.nanometer)

    def conservative_forces(self):
        """(N, 3) bond and bending forces (force group 0; the plugin forces have groups of their own)."""
        s = self.context.getState(getForces=True, groups={0})
        return s.getForces(asNumpy=True).value_in_unit(mm.unit.kilojoule_per_mole / mm.unit.nanometer)

    def fluid_forces(self):
        """(N, 3) force of the fluid on each subunit now (:func:`openmm_fibre.engines.fluid.fluid_forces`)."""
        x, v = self.state()
        return fluid_forces(self.scheme, x, v, self.conservative_forces(), self.layout, self.viscosity, self.flow,
                            rate=self.rate, interactions=self.interactions, cell=self.cell, shear=self.shear)

    @property
    def strain(self):
        if self.kind == "compiled":
            return self.integrator.getStrain()
        return self.integrator.getGlobalVariableByName("strain")

    @property
    def rate(self):
        if self.kind == "compiled":
            return self.integrator.getRate()
        return self.integrator.getGlobalVariableByName("rate")

    def set_rate(self, rate):
        if self.kind == "compiled":
            if not np.isfinite(rate) or rate == 0:
                raise ParameterError(f"flow rate must be finite and non-zero, got {rate}")
            self.integrator.setRate(float(rate))
        else:
            self.integrator.set_rate(rate)

    def checkpoint(self) -> bytes:
        return self.context.createCheckpoint()

    def restore(self, data: bytes):
        self.context.loadCheckpoint(data)
        if self.kind == "compiled":
            return   # the integrator's own checkpoint holds its rate (hence step size) and state
        self.integrator.sync_step_size()
        if self.cell is not None:
            self._set_box(self.shear)
