"""How subunits move: Stokes-drag dynamics in an imposed flow, as OpenMM CustomIntegrators.

Every subunit i feels the Stokes drag -zeta_i (v_i - v_inf(r_i)), zeta_i = 6 pi eta a_i (thesis
eq. 5.4), besides the conservative forces f_i of its bonds. The rotational drag (5.5) is dropped,
as in the thesis (section 5.2.5). Two equations of motion:

* overdamped (inertialess):  dr/dt = v_inf(r) + f / zeta
* inertial (eq. 5.15):        m dv/dt = -zeta (v - v_inf(r)) + f

Time in the integrators is physical time; with ``rate`` the flow rate, one step of ``dt`` time
covers ``|rate| dt`` strain. Each integrator keeps the strain reached in the global variable
``strain``, so it survives checkpoints and XML serialisation. The flow's unit-rate velocity is
written into the step expressions (a linear flow's tensor K_hat, or a 2D field's tabulated
spline, :mod:`openmm_fibre.flows.fieldflow`); its rate is the global ``rate`` (reverse the flow with
``set_rate(-1)``).

Schemes (each step evaluates forces once):

* :class:`OverdampedStokesIntegrator` - forward Euler on dr/dt (or ``scheme="heun"``, its
  second-order explicit-trapezoidal variant). Stable for dt < 2 zeta / lambda_max (lambda_max the
  largest stiffness eigenvalue).
* :class:`InertialStokesIntegrator`, ``scheme="exponential"`` (default) - the drag relaxation is
  integrated exactly over the step with the force and flow velocity frozen,
  v' = w + (v - w) exp(-dt zeta / m), w = v_inf + f / zeta, then r' = r + dt v'. It tends to the
  overdamped scheme as m -> 0, so it stays stable and accurate for the small subunit masses where
  explicit schemes need dt << m / zeta.
* ``scheme="trapezoidal"`` - the thesis's update (eq. 5.16):
  V_{n+1} = V_n + dt/2 (a_{n-1} + a_n),  x_{n+1} = x_n + dt/2 (V_{n-1} + V_n). Stable only for
  dt below about 2 m / zeta as well as the stiffness limit.

:func:`openmm_fibre.engines.stability.stable_time_step` gives the limit for a given set of particles.

Interactions (:mod:`openmm_fibre.interactions.pairs`): with lubrication every velocity evaluation of
the overdamped schemes (and the exponential scheme's update) becomes a linear solve, done by
conjugate gradients over the plugin force (:meth:`_StokesIntegrator._add_velocity_solve`); with
the Oseen wake the flow at each subunit gains the wake of the previous step's point forces
(overdamped schemes only). With ``Interactions.resolve_cutoff`` the overdamped schemes split each
step where a pair's gap crosses the lubrication cutoff (:meth:`OverdampedStokesIntegrator._add_split_step`).
"""

from __future__ import annotations

import numpy as np
import openmm as mm

from openmm_fibre.errors import ParameterError
from openmm_fibre.interactions.pairs import (CROSSING_MARGIN, LUBRICATION_CROSSING, LUBRICATION_ELAPSED, LUBRICATION_GROUP,
                           LUBRICATION_PASS, LUBRICATION_RATE, LUBRICATION_WEIGHT, WAKE_GROUP, WAKE_PASS)
from openmm_fibre.capabilities import check, combination_of
from openmm_fibre.particles.layout import stokes_drag


__all__ = ["OverdampedStokesIntegrator", "InertialStokesIntegrator", "SCHEMES", "restore_integrator"]

SCHEMES = ("overdamped", "heun", "exponential", "trapezoidal")
# A global naming the scheme (1 + its index in SCHEMES), hence the class: it survives XML and
# Context.getIntegrator(), where the Python subclass is lost (restore_integrator brings it back).
SCHEME_VARIABLE = "stokes_scheme"


def _check_flow(flow):
    needed = ("rate", "velocity", "velocity_expression", "tabulated_functions")
    if not all(hasattr(flow, n) for n in needed):
        raise TypeError("flow must be a LinearFlow (openmm_fibre.flows.linear) or a FieldFlow (openmm_fibre.flows.fieldflow)")


class _StokesIntegrator(mm.CustomIntegrator):
    """Common set-up: validated arguments, flow globals, per-DOF mobility 1/zeta, and the
    lubrication velocity solve."""

    def __init__(self, dt, flow, viscosity, radii, interactions=None, lubrication_solver="integrator",
                 relax_tau=None):
        _check_flow(flow)
        lubricated = interactions is not None and interactions.lubrication
        if lubrication_solver not in ("integrator", "force"):
            raise ParameterError(f"lubrication_solver must be 'integrator' or 'force', got {lubrication_solver!r}")
        if not (np.isfinite(dt) and dt > 0):
            raise ParameterError(f"dt must be a positive strain increment, got {dt}")
        if not (np.isfinite(viscosity) and viscosity > 0):
            raise ParameterError(f"viscosity must be > 0, got {viscosity}")
        radii = np.asarray(radii, float).reshape(-1)
        if radii.size == 0 or np.any(radii <= 0):
            raise ParameterError("every subunit needs a radius > 0")
        # dt is given in strain; the step size is time = strain / |rate|.
        super().__init__(float(dt) / abs(flow.rate))
        self.addGlobalVariable("rate", flow.rate)
        self.addGlobalVariable("strain", 0.0)
        self.addGlobalVariable("shear", 0.0)
        self.addGlobalVariable("strain_step", float(dt))
        self.addGlobalVariable("viscosity", float(viscosity))
        self.addPerDofVariable("mobility", 0.0)
        mob = 1.0 / stokes_drag(viscosity, radii)
        self.setPerDofVariableByName("mobility", [mm.Vec3(m, m, m) for m in mob])
        for name, function in flow.tabulated_functions().items():
            self.addTabulatedFunction(name, function)
        self._flow_expr = f"rate*{flow.velocity_expression()}"
        # A linear flow's velocity, which the lubrication force subtracts (velocities relative to
        # the flow); None for 2D fields (lubrication then reads plain velocities).
        self._affine_expr = self._flow_expr if hasattr(flow, "unit_gradient") else None
        self.waked = interactions is not None and interactions.wake
        self.lubricated = lubricated
        # "force": the plugin force solves the coupled velocities itself (its solve mode, Reference
        # and CPU); "integrator": conjugate gradients here over its matrix-vector product.
        self.lubrication_solver = lubrication_solver if lubricated else None
        # Steps split where a pair's gap crosses the lubrication cutoff (overdamped schemes).
        self.resolve_cutoff = lubricated and interactions.resolve_cutoff
        self._relax_tau = relax_tau
        # With interactions the conservative forces are group 0, the lubrication force group
        # LUBRICATION_GROUP and the wake WAKE_GROUP, each read separately.
        self._f = "f_conservative" if (lubricated or self.waked) else "f"
        if lubricated or self.waked:
            self.addPerDofVariable("f_conservative", 0.0)
        if lubricated:
            self._add_solver_variables(interactions)
        # The velocity of the fluid at each subunit: the imposed flow, plus the wake.
        self._inflow = f"({self._flow_expr} + wake_velocity)" if self.waked else self._flow_expr
        if self.waked:
            for name in ("wake_q", "wake_velocity", "v_keep"):
                self.addPerDofVariable(name, 0.0)
            self.addGlobalVariable("wake_sign", 1.0 if interactions.wake_sign == "physical" else -1.0)

    def _add_conservative_forces(self):
        # Copied into a variable first: OpenMM 8.6 leaves fN unbound inside expressions that
        # also use vector functions ("No value specified for variable f0").
        if self.lubricated or self.waked:
            self.addComputePerDof("f_conservative", "f0")

    def _add_wake_velocity(self):
        """wake_velocity := the Oseen wake of the previous step's point forces wake_q (the wake
        force reads them from the velocity array; the velocities are restored after)."""
        if not self.waked:
            return
        self.addComputePerDof("v_keep", "v")
        self.addComputePerDof("v", "wake_q")
        self.addComputeGlobal(WAKE_PASS, f"1 - {WAKE_PASS}")
        self.addComputePerDof("wake_velocity", f"f{WAKE_GROUP}*mobility")
        self.addComputePerDof("v", "v_keep")

    def _add_wake_strength(self, velocity):
        """wake_q := the point force each subunit exerts on the fluid at the start of this step,
        zeta (velocity - v_inf) (times -1 for the thesis's sign), the next step's wake source."""
        if self.waked:
            self.addComputePerDof("wake_q", f"wake_sign*({velocity} - {self._inflow})/mobility")

    def _add_solver_variables(self, interactions):
        self.addPerDofVariable("cg_x", 0.0)
        if self.lubrication_solver == "force":
            # The force solves; the integrator keeps the free velocity (cg_x) and the relaxation time.
            if self._relax_tau is not None:
                self.addGlobalVariable("lub_relax_tau", float(self._relax_tau))
            return
        for name in ("cg_rr", "cg_bb", "cg_pap", "cg_alpha", "cg_rr_new", "cg_go", "cg_iterations"):
            self.addGlobalVariable(name, 0.0)
        self.addGlobalVariable("cg_tolerance2", float(interactions.tolerance) ** 2)
        self.addGlobalVariable("cg_max_iterations", float(interactions.max_iterations))
        # Diagnostics: the most iterations any solve took, and how many solves hit the limit.
        self.addGlobalVariable("lub_iterations_max", 0.0)
        self.addGlobalVariable("lub_unconverged", 0.0)
        for name in ("cg_b", "cg_r", "cg_ap", "cg_f_affine"):
            self.addPerDofVariable(name, 0.0)

    def _add_velocity_solve(self, rhs, weight):
        """Per-DOF ``v`` := the solution of (W^-1 + L) v = W^-1 rhs, with W the per-DOF
        ``weight`` expression (a mobility) and L the lubrication resistance (F_lub = -L v).

        For a linear flow the unknown is the velocity relative to the flow, w = v - G x (the
        lubrication force reads the velocities that way, so that pairs across a Lees-Edwards
        boundary see their sheared image's velocity): W^-1 w - F_lin(w) = W^-1 (rhs - G x) + F(0),
        F_lin(w) = F(w) - F(0), F(0) the squeeze force of the affine flow alone.

        Conjugate gradients on this symmetric positive definite system. The matrix-vector
        product keeps the CG direction in the velocities and re-reads the lubrication force after
        flipping the force's unused Context parameter :data:`LUBRICATION_PASS`, because OpenMM
        recomputes forces only after a position or parameter change, not after a velocity change.
        """
        lub = f"f{LUBRICATION_GROUP}"
        affine = self._affine_expr
        refresh = f"1 - {LUBRICATION_PASS}"   # flipping it makes OpenMM recompute the force
        if self.lubrication_solver == "force":
            # The force's solve mode: it reads the free velocity (relative to a linear flow) and
            # returns the lubrication force at the coupled solution, F = W^-1 (w - b).
            self.addComputePerDof("cg_x", rhs)
            if affine is not None:
                self.addComputeGlobal(LUBRICATION_RATE, "rate")
                self.addComputePerDof("v", f"cg_x - {affine}")
            else:
                self.addComputePerDof("v", "cg_x")
            if weight != "mobility":
                if self._relax_tau is None:
                    raise ParameterError("the force's solve mode with relaxation weights needs one relaxation time")
                self.addComputeGlobal(LUBRICATION_WEIGHT, "1 - exp(-dt/lub_relax_tau)")
            self.addComputeGlobal(LUBRICATION_PASS, refresh)
            self.addComputePerDof("v", f"cg_x + ({weight})*{lub}")
            return
        if affine is not None:
            self.addComputeGlobal(LUBRICATION_RATE, "rate")
            self.addComputePerDof("cg_b", f"{rhs} - {affine}")
            self.addComputePerDof("v", "0")
            self.addComputeGlobal(LUBRICATION_PASS, refresh)
            self.addComputePerDof("cg_f_affine", lub)
        else:
            self.addComputePerDof("cg_b", rhs)
            self.addComputePerDof("cg_f_affine", "0")
        self.addComputePerDof("cg_x", "cg_b")
        self.addComputePerDof("v", "cg_x")
        self.addComputeGlobal(LUBRICATION_PASS, refresh)
        # r = b - A x = F(x) for the starting guess x = b (the free-draining velocity). The
        # velocities v hold the CG search direction from here on (the force reads them).
        self.addComputePerDof("cg_r", lub)
        self.addComputePerDof("v", "cg_r")
        self.addComputeSum("cg_rr", "cg_r*cg_r")
        self.addComputeSum("cg_bb", f"(cg_b/({weight}) + cg_f_affine)^2")
        self.addComputeGlobal("cg_iterations", "0")
        self.addComputeGlobal("cg_go", "step(cg_rr - cg_tolerance2*cg_bb - 1e-300)")
        self.beginWhileBlock("cg_go > 0.5")
        self.addComputeGlobal(LUBRICATION_PASS, refresh)
        self.addComputePerDof("cg_ap", f"v/({weight}) - ({lub} - cg_f_affine)")
        self.addComputeSum("cg_pap", "v*cg_ap")
        self.addComputeGlobal("cg_alpha", "cg_rr/cg_pap")
        self.addComputePerDof("cg_x", "cg_x + cg_alpha*v")
        self.addComputePerDof("cg_r", "cg_r - cg_alpha*cg_ap")
        self.addComputeSum("cg_rr_new", "cg_r*cg_r")
        self.addComputePerDof("v", "cg_r + (cg_rr_new/cg_rr)*v")
        self.addComputeGlobal("cg_rr", "cg_rr_new")
        self.addComputeGlobal("cg_iterations", "cg_iterations + 1")
        self.addComputeGlobal("cg_go", "step(cg_rr - cg_tolerance2*cg_bb - 1e-300)*step(cg_max_iterations - cg_iterations - 0.5)")
        self.endBlock()
        self.addComputeGlobal("lub_iterations_max", "max(lub_iterations_max, cg_iterations)")
        self.addComputeGlobal("lub_unconverged", "lub_unconverged + step(cg_rr - cg_tolerance2*cg_bb - 1e-300)")
        self.addComputePerDof("v", "cg_x" if affine is None else f"cg_x + {affine}")

    def add_relative_velocity(self):
        """Keep ``v_relative`` = v - (flow velocity at the stored x) after each step. In a periodic
        cell it is the velocity relative to the local flow whatever image OpenCL/CUDA store a
        subunit in; adding the flow at unwrapped positions gives continuous velocities."""
        if self._affine_expr is None:
            raise ParameterError("relative velocities need a linear flow")
        self.addPerDofVariable("v_relative", 0.0)
        self.addComputePerDof("v_relative", f"v - {self._affine_expr}")

    def _add_strain_step(self):
        self.addComputeGlobal("strain", "strain + dt*abs(rate)")
        # Signed: a periodic cell's box follows it (it goes back when the flow reverses).
        self.addComputeGlobal("shear", "shear + dt*rate")

    # Python-side conveniences; the state itself lives in globals (survives checkpoints/XML).
    def set_rate(self, rate: float):
        """Change the flow rate (and sign); the strain step stays the same, so dt in time changes."""
        if not np.isfinite(rate) or rate == 0:
            raise ParameterError(f"flow rate must be finite and non-zero, got {rate}")
        self.setGlobalVariableByName("rate", float(rate))
        self.sync_step_size()

    def sync_step_size(self):
        """Set the time step to strain_step / |rate| (the step size is not part of a checkpoint)."""
        self.setStepSize(self.getGlobalVariableByName("strain_step") / abs(self.getGlobalVariableByName("rate")))

    @property
    def strain(self) -> float:
        return self.getGlobalVariableByName("strain")


class OverdampedStokesIntegrator(_StokesIntegrator):
    """Inertialess Stokes dynamics dr/dt = v_inf(r) + f / (6 pi eta a).

    ``scheme="euler"`` (default) is forward Euler, as the thesis steps. ``scheme="heun"`` is the
    explicit trapezoidal rule (two force evaluations per step, second order): its stability
    limit on the stiffness is Euler's, but it does not spiral outwards on curved streamlines
    (Euler's radius grows by a relative (omega dt)^2 / 2 per step at angular velocity omega).

    Parameters
    ----------
    dt : float
        Step in strain units (strain = |rate| * time).
    flow : LinearFlow or FieldFlow
        Imposed flow.
    viscosity : float
        Non-dimensional solvent viscosity eta.
    radii : (N,) array
        Subunit radii a_i.

    The OpenMM velocities hold dr/dt of the last step (used for Reynolds numbers).
    """

    def __init__(self, dt, flow, viscosity, radii, scheme="euler", interactions=None, lubrication_solver="integrator"):
        if scheme not in ("euler", "heun"):
            raise ParameterError(f"overdamped scheme must be 'euler' or 'heun', got {scheme!r}")
        check(combination_of(engine="openmm", scheme=scheme, flow=flow, interactions=interactions))
        super().__init__(dt, flow, viscosity, radii, interactions, lubrication_solver)
        self.scheme = "overdamped" if scheme == "euler" else "heun"
        self.addGlobalVariable(SCHEME_VARIABLE, SCHEMES.index(self.scheme) + 1)
        self._add_wake_velocity()
        if self.resolve_cutoff:
            self._add_split_step(heun=(scheme == "heun"))
        elif scheme == "euler":
            self._add_velocity(f"{self._inflow} + {self._f}*mobility")
            self._add_wake_strength("v")
            self.addComputePerDof("x", "x + dt*v")
        else:
            self._add_heun_step()
        self._add_strain_step()

    def _add_velocity(self, free_velocity):
        """v := the free-draining velocity, or with lubrication the coupled solution."""
        self._add_conservative_forces()
        if self.lubricated:
            self._add_velocity_solve(free_velocity, "mobility")
        else:
            self.addComputePerDof("v", free_velocity)

    def _add_heun_step(self):
        # Explicit trapezoidal rule (Heun, second order): predictor with the velocity at x, then
        # the mean of the velocities at x and at the predicted point (forces recomputed there).
        self.addPerDofVariable("x_start", 0.0)
        self.addPerDofVariable("k1", 0.0)
        self.addComputePerDof("x_start", "x")
        self._add_velocity(f"{self._inflow} + {self._f}*mobility")
        self.addComputePerDof("k1", "v")
        self._add_wake_strength("k1")
        self._add_heun_corrector("dt", "dt")
        self._set_elapsed("0")

    def _add_heun_corrector(self, h, elapsed):
        """From x_start and k1: the predictor x_start + h k1, the velocity there, and the step
        x_start + h (k1 + k2) / 2. The wake velocity stays the one of the step's start (it is lagged
        by a step anyway); the lubrication force sees a Lees-Edwards box carried on by ``elapsed``,
        the time of the predicted point since the box was set."""
        self.addComputePerDof("x", f"x_start + {h}*k1")
        self._set_elapsed(elapsed)
        self._add_velocity(f"{self._inflow} + {self._f}*mobility")
        self.addComputePerDof("v", "0.5*(k1 + v)")
        self.addComputePerDof("x", f"x_start + {h}*v")

    def _set_elapsed(self, expression):
        """Tell the lubrication force how long since the box was set (it moves once a step)."""
        if self.lubricated:
            self.addComputeGlobal(LUBRICATION_ELAPSED, expression)

    def _add_split_step(self, heun):
        """The step in sub-steps that end where a pair's gap crosses the lubrication cutoff
        (``Interactions.resolve_cutoff``): each sub-step solves its first velocity k1, asks the
        plugin force's crossing mode for the first crossing time along k1 within the rest of
        the step, and goes to :func:`openmm_fibre.interactions.pairs.cutoff_substep` of it (an Euler
        or Heun step of that length). The wake's source is the first sub-step's."""
        for name in ("lub_remaining", "lub_h", "lub_cross", "lub_first", "lub_substeps"):
            self.addGlobalVariable(name, 0.0)
        self.addPerDofVariable("x_start", 0.0)
        self.addPerDofVariable("k1", 0.0)
        free = f"{self._inflow} + {self._f}*mobility"
        margin = f"{CROSSING_MARGIN!r}*dt"
        self.addComputeGlobal("lub_remaining", "dt")
        self.addComputeGlobal("lub_first", "1")
        self.beginWhileBlock("lub_remaining > 1e-9*dt")
        self.addComputePerDof("x_start", "x")
        self._set_elapsed("dt - lub_remaining")
        self._add_velocity(free)
        self.addComputePerDof("k1", "v")
        if self.waked:
            self.beginIfBlock("lub_first > 0.5")
            self._add_wake_strength("k1")
            self.endBlock()
        self.addComputeGlobal("lub_first", "0")
        # The crossing mode reads the velocities as the force does (relative to a linear flow).
        self.addComputePerDof("v", "k1" if self._affine_expr is None else f"k1 - {self._affine_expr}")
        self.addComputeGlobal(LUBRICATION_CROSSING, "lub_remaining")
        self.addComputeGlobal("lub_cross", f"energy{LUBRICATION_GROUP}")
        self.addComputeGlobal(LUBRICATION_CROSSING, "0")
        self.addComputeGlobal("lub_h", f"select(step(lub_cross - lub_remaining), lub_remaining, "
                                       f"select(step(lub_cross - 2*{margin}), lub_cross - {margin}, "
                                       f"min(lub_remaining, lub_cross + {margin})))")
        if heun:
            self._add_heun_corrector("lub_h", "dt - lub_remaining + lub_h")
        else:
            self.addComputePerDof("v", "k1")
            self.addComputePerDof("x", "x_start + lub_h*v")
        self.addComputeGlobal("lub_remaining", "lub_remaining - lub_h")
        self.addComputeGlobal("lub_substeps", "lub_substeps + 1")
        self.endBlock()
        self._set_elapsed("0")


class InertialStokesIntegrator(_StokesIntegrator):
    """Subunit dynamics with inertia, m dv/dt = -6 pi eta a (v - v_inf(r)) + f (thesis eq. 5.15).

    Parameters
    ----------
    dt, flow, viscosity, radii
        As for :class:`OverdampedStokesIntegrator`.
    scheme : {"exponential", "trapezoidal"}
        "exponential" (default): exact drag relaxation over the step, then r' = r + dt v'.
        "trapezoidal": the thesis's two-level update, eq. 5.16.

    Subunit masses are the System's particle masses.
    """

    def __init__(self, dt, flow, viscosity, radii, scheme="exponential", interactions=None,
                 lubrication_solver="integrator", relax_tau=None):
        if scheme not in ("exponential", "trapezoidal"):
            raise ParameterError(f"scheme must be 'exponential' or 'trapezoidal', got {scheme!r}")
        check(combination_of(engine="openmm", scheme=scheme, flow=flow, interactions=interactions))
        super().__init__(dt, flow, viscosity, radii, interactions, lubrication_solver, relax_tau)
        self.scheme = scheme
        self.addGlobalVariable(SCHEME_VARIABLE, SCHEMES.index(scheme) + 1)
        self._add_wake_velocity()
        if scheme == "exponential":
            self._add_exponential_step()
        else:
            self._add_trapezoidal_step()
        self._add_strain_step()

    def _add_exponential_step(self):
        self.addPerDofVariable("w", 0.0)
        self._add_conservative_forces()
        self.addComputePerDof("w", f"{self._inflow} + {self._f}*mobility")
        if self.lubricated:
            # v' = w + (v - w) E + (1 - E) mobility F_lub(v'), E = exp(-dt/(m mobility)): the
            # lubrication force taken at the new velocity, a linear solve with weights (1 - E) mobility.
            self.addPerDofVariable("relax_weight", 0.0)
            self.addComputePerDof("relax_weight", "(1 - exp(-dt/(m*mobility)))*mobility")
            self._add_velocity_solve("w + (v - w)*exp(-dt/(m*mobility))", "relax_weight")
        else:
            self.addComputePerDof("v", "w + (v - w)*exp(-dt/(m*mobility))")
        self._add_wake_strength("v")
        self.addComputePerDof("x", "x + dt*v")

    def _add_trapezoidal_step(self):
        for name in ("acc", "acc_prev", "v_prev", "v_next"):
            self.addPerDofVariable(name, 0.0)
        self.addGlobalVariable("started", 0.0)
        self._add_conservative_forces()
        self.addComputePerDof("acc", f"({self._f} - (v - {self._inflow})/mobility)/m")
        self._add_wake_strength("v")
        # The first step has no previous level: start from a_{-1} = a_0, V_{-1} = V_0.
        self.beginIfBlock("started = 0")
        self.addComputePerDof("acc_prev", "acc")
        self.addComputePerDof("v_prev", "v")
        self.addComputeGlobal("started", "1")
        self.endBlock()
        self.addComputePerDof("v_next", "v + 0.5*dt*(acc_prev + acc)")
        self.addComputePerDof("x", "x + 0.5*dt*(v_prev + v)")
        self.addComputePerDof("v_prev", "v")
        self.addComputePerDof("acc_prev", "acc")
        self.addComputePerDof("v", "v_next")


def _as_compiled(integrator):
    """The plugin's FibreStokesIntegrator behind a plain ``openmm.Integrator`` proxy (as XML gives it
    back), owning the object; None for any other integrator."""
    try:
        from openmm_fibre.interactions.pairs import plugin

        P = plugin()
    except Exception:
        return None
    if not isinstance(integrator, mm.Integrator) or not P.FibreStokesIntegrator.isinstance(integrator):
        return None
    if type(integrator).__name__ == "FibreStokesIntegrator":
        return integrator
    out = P.FibreStokesIntegrator.cast(integrator)
    integrator.thisown, out.thisown = False, True   # the cast proxy owns the object from here on
    return out


def restore_integrator(integrator):
    """A Stokes integrator as its own class again, after XML or ``Context.getIntegrator()``.

    OpenMM gives back a plain :class:`openmm.CustomIntegrator`: the step program and the globals
    (``rate``, ``strain``, ``strain_step``, ...) survive, the Python class does not. This reads
    the scheme from the global ``stokes_scheme`` and returns the same object as an
    :class:`OverdampedStokesIntegrator` or :class:`InertialStokesIntegrator`, whose
    ``set_rate``, ``strain`` and ``sync_step_size`` work (in the manner of openmmtools'
    ``RestorableOpenMMObject``).

    The compiled integrator (the plugin's ``FibreStokesIntegrator``) comes back as itself.

    Parameters
    ----------
    integrator : openmm.CustomIntegrator or str
        The integrator, or its XML (``openmm.XmlSerializer.serialize``, e.g. a run's integrator.xml).
    """
    if isinstance(integrator, str):
        integrator = mm.XmlSerializer.deserialize(integrator)
    compiled = _as_compiled(integrator)
    if compiled is not None:
        return compiled
    if not isinstance(integrator, mm.CustomIntegrator):
        raise ParameterError(f"restore_integrator needs a CustomIntegrator or its XML, got {type(integrator).__name__}")
    names = {integrator.getGlobalVariableName(i) for i in range(integrator.getNumGlobalVariables())}
    dof = {integrator.getPerDofVariableName(i) for i in range(integrator.getNumPerDofVariables())}
    code = round(integrator.getGlobalVariableByName(SCHEME_VARIABLE)) if SCHEME_VARIABLE in names else 0
    if not 1 <= code <= len(SCHEMES):
        raise ParameterError(f"this CustomIntegrator is no openmm-fibre Stokes integrator (no valid global "
                             f"{SCHEME_VARIABLE!r})")
    scheme = SCHEMES[code - 1]
    integrator.__class__ = OverdampedStokesIntegrator if scheme in ("overdamped", "heun") else InertialStokesIntegrator
    integrator.scheme = scheme
    # The Python-side flags the engine reads, recovered from the variables each feature adds.
    integrator.lubricated = "cg_x" in dof
    integrator.waked = "wake_sign" in names
    integrator.lubrication_solver = ("integrator" if "cg_rr" in names else "force") if integrator.lubricated else None
    integrator.resolve_cutoff = "lub_substeps" in names
    return integrator
