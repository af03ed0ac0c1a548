"""One simulation of particles in an imposed flow, on either engine.

:class:`FibreSimulation` owns the particles, the flow and an engine: the OpenMM engine
(:mod:`openmm_fibre.engines.openmm.engine`: System, CustomIntegrator and Context on a chosen
platform) or the NumPy reference engine (:mod:`openmm_fibre.engines.reference.engine`). Both
implement :class:`openmm_fibre.engines.base.Engine` (``step``, ``state``, ``strain``,
``set_rate``, ``checkpoint``, ``restore``, ``fluid_forces``), so scenarios, writers and tests
run unchanged on either. What may run with what is checked once, by
:func:`openmm_fibre.capabilities.check`, before anything is built.
"""

from __future__ import annotations

import numpy as np
import openmm as mm

from openmm_fibre.capabilities import GPU, check_openmm_choice, combination_of
from openmm_fibre.engines.openmm.compiled import choose_integrator
from openmm_fibre.engines.openmm.engine import PLATFORMS, OpenMMEngine, lubrication_solver
from openmm_fibre.engines.openmm.system import build_system
from openmm_fibre.engines.reference.engine import ReferenceEngine
from openmm_fibre.engines.stability import TimeStepError, stable_time_step
from openmm_fibre.errors import ParameterError
from openmm_fibre.interactions.pairs import contact_statistics, lubrication_force, wake_force
from openmm_fibre.particles.layout import stokes_drag

__all__ = ["FibreSimulation", "OpenMMEngine", "ReferenceEngine", "ENGINES", "PLATFORMS", "SCHEMES"]

ENGINES = ("openmm", "reference")
SCHEMES = ("overdamped", "heun", "exponential", "trapezoidal")


def _check_reach(cell, particles, interactions):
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
    integrator : {"auto", "compiled", "custom"}
        OpenMM engine only: "compiled", the plugin's FibreStokesIntegrator
        (:mod:`openmm_fibre.engines.openmm.compiled`; every platform); "custom", the
        CustomIntegrators of :mod:`openmm_fibre.engines.openmm.integrators`; "auto" (default) the
        compiled one wherever it runs the combination, else custom (logged).
    method : ChainMethod, optional
        None (default): the subunit method (thesis Part III). A
        :class:`~openmm_fibre.chain.engine.ChainMethod`: the chain-of-spheres method of Part II,
        the particles being bead chains (``chain`` builder, straight or arc) moved as whole fibres
        by :class:`~openmm_fibre.chain.engine.ChainEngine` (NumPy engine) or, with engine
        "openmm", by the compiled :class:`~openmm_fibre.chain.compiled.CompiledChainEngine`
        (rigid fibres; Reference and CPU). No stability check: the fibres have no bonds to step.
    """

    def __init__(self, particles, flow, viscosity, dt, scheme="overdamped", *,
                 engine="openmm", platform="auto", precision=None, check_stability=True, rates=(),
                 interactions=None, cell=None, method=None, integrator="auto"):
        if engine not in ENGINES:
            raise ParameterError(f"engine must be one of {ENGINES}, got {engine!r}")
        if scheme not in SCHEMES:
            raise ParameterError(f"scheme must be one of {SCHEMES}, got {scheme!r}")
        if engine == "openmm" and platform not in PLATFORMS:
            raise ParameterError(f"platform must be one of {PLATFORMS}, got {platform!r}")
        # Every refusal of a combination comes from the one capability table, before any work.
        self.method = method
        self.combination = check_openmm_choice(
            combination_of(engine=engine, scheme=scheme, flow=flow, interactions=interactions, cell=cell,
                           platform=platform, method="subunit" if method is None else "chain"), integrator)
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
        self._rate = float(flow.rate)
        self.wake_watch = None
        waked = interactions is not None and interactions.wake
        if method is not None:
            self._chain_platform = platform
            self._chain(method, interactions, cell)
            return
        if check_stability:
            slowest = min([abs(flow.rate)] + [abs(float(r)) for r in rates])
            limit, k = stable_time_step(self.particles, viscosity, scheme, slowest)
            wake = ""
            if waked:
                # The wake lags a step behind the forces it comes from: each particle's own wake
                # and the coupling between particles (stability.check_wake) narrow the limit.
                # The start only: as particles approach, the coupling grows, so the run re-checks it
                # (stability.WakeWatch, from step()).
                from openmm_fibre.engines.stability import WakeWatch, wake_check_parts
                from openmm_fibre.particles.layout import SubunitLayout

                start = SubunitLayout.from_particles(self.particles)
                factor, kw, own, g_min = wake_check_parts(self.particles, start, interactions, scheme, cell)
                if g_min is not None:
                    self.wake_watch = WakeWatch(start, interactions, cell, dt, limit / slowest, own, g_min)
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
        self.cell = cell
        if cell is not None:
            _check_reach(cell, self.particles, self.interactions)
        self.psys = build_system(self.particles, cell)
        solver, relax_tau = lubrication_solver(self.interactions, engine, platform, scheme, self.layout, viscosity)
        kind = None
        if engine == "openmm":
            kind = choose_integrator(integrator, scheme, platform, self.interactions, self.layout, viscosity, flow, cell)
            if kind == "compiled":
                # the compiled step uses the force's own solve on Reference and CPU, and runs conjugate
                # gradients over the force (its matrix-vector product) on OpenCL and CUDA
                solver = "integrator" if platform in GPU else "force"
        elif integrator not in ("auto", "custom", "compiled"):
            raise ParameterError(f"integrator must be one of ('auto', 'compiled', 'custom'), got {integrator!r}")
        if self.interactions is not None and engine == "openmm":
            system = self.psys.system
            if kind == "custom" and not any(system.getForce(k).getForceGroup() == 0 for k in range(system.getNumForces())):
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
                                       cell, lubrication_solver=solver, relax_tau=relax_tau, integrator=kind)
            self.combination = self.combination.replace(integrator=kind)
        else:
            self.engine = ReferenceEngine(self.psys.layout, flow, viscosity, dt, scheme, self.interactions, cell)

    def _chain(self, method, interactions, cell):
        from openmm_fibre.chain.engine import ChainEngine
        from openmm_fibre.chain.geometry import fibres_from_species

        fibres, centres, frames = fibres_from_species(self.particles, method.aspect_ratio, method.E, method.G)
        self.interactions = interactions if interactions is not None and interactions.active else None
        self.cell = cell
        self.psys = build_system(self.particles, cell)
        positions = np.array([p.positions for p in self.particles])
        if self.combination.engine == "openmm":
            from openmm_fibre.chain.compiled import CompiledChainEngine

            self.engine = CompiledChainEngine(fibres, centres, frames, self.flow, self.viscosity, self.dt, method,
                                              self.interactions, cell, positions=positions,
                                              platform=self._chain_platform)
            return
        self.engine = ChainEngine(fibres, centres, frames, self.flow, self.viscosity, self.dt, method,
                                  self.interactions, cell, positions=positions)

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
    def integrator_kind(self):
        """OpenMM engine: "compiled" or "custom" (the integrator it runs); None for the NumPy engines."""
        return getattr(self.engine, "kind", None)

    @property
    def engine_name(self) -> str:
        return self.engine.name

    @property
    def platform(self) -> str:
        return self.engine.platform

    def step(self, n=1):
        """Advance n steps. With the wake's coupling between particles re-checked
        (:class:`~openmm_fibre.engines.stability.WakeWatch`) the engine steps in stretches of
        ``wake_watch.steps`` and the positions are screened between them; a step that the coupling
        of particles that came close makes unstable stops the run (StabilityStop)."""
        watch = self.wake_watch
        if watch is None:
            self.engine.step(n)
            return
        while n > 0:
            k = min(n, watch.steps)
            self.engine.step(k)
            n -= k
            watch.screen(self.engine.state()[0], self.strain, self.engine.shear, self._rate)

    def state(self):
        """(positions, velocities), each (N, 3), in one engine query."""
        return self.engine.state()

    def fluid_forces(self):
        """(N, 3) force of the fluid on each subunit now (:meth:`Engine.fluid_forces`)."""
        return self.engine.fluid_forces()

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
        self._rate = float(rate)

    def contacts(self, positions=None):
        """(contact events now: pairs of different particles closer than the contact gap,
        smallest inter-particle gap within the lubrication cutoff or +inf); (0, inf) without
        interactions."""
        if self.interactions is None:
            return 0, np.inf
        x = self.state()[0] if positions is None else positions
        return contact_statistics(x, self.layout.particle_of, self.layout.radius, self.interactions,
                                  *self.lattice())

    def lattice(self):
        """(cell, shear) of the periodic lattice now: the Lees-Edwards cell and its signed shear,
        or the chain method's cell deformed by an extension (unsheared); (None, 0) without a cell."""
        if self.cell is None:
            return None, 0.0
        own = getattr(self.engine, "lattice", None)
        return own() if own is not None else (self.cell, self.engine.shear)

    def box_vectors(self):
        """The periodic lattice's box vectors now (None without a cell)."""
        cell, shear = self.lattice()
        return None if cell is None else cell.box_vectors(shear)

    def run_to(self, strain):
        """Step until the given strain is reached (to the nearest step)."""
        n = int(round((strain - self.strain) / self.dt))
        if n > 0:
            self.step(n)

    def checkpoint(self) -> bytes:
        return self.engine.checkpoint()

    def restore(self, data: bytes):
        self.engine.restore(data)
