"""The compiled Stokes integrator: the plugin's ``FibreStokesIntegrator``, the same equations and
schemes as :mod:`openmm_fibre.engines.openmm.integrators` as plain compiled loops.

On the CPU platform a CustomIntegrator's per-DOF steps and the bonded forces run OpenMM's
single-threaded Reference code (docs/PERFORMANCE.md); the compiled step runs the package's bonds
and bending joints itself (fused into the step), threaded over bonds and subunits on the CPU
platform, and moves a Lees-Edwards box inside the step. The CustomIntegrators stay as the readable
reference and the cross-check (tests/test_compiled_integrator.py).

On OpenCL and CUDA (plugin/common/CommonFibreStokesKernel.cpp, one source for both through
OpenMM's common compute layer) OpenMM computes the bonded forces in its own device kernels and
the step runs as device kernels over subunits; positions stay unwrapped there (the step never lets
OpenMM reorder atoms), so inertial schemes run in Lees-Edwards cells, which the CustomIntegrator
cannot do on those platforms.

What it covers: the overdamped Euler and Heun schemes and the inertial exponential scheme; linear
flows and tabulated 2D fields; Lees-Edwards cells; the Oseen wake; lubrication, through the plugin
force's own solve on Reference and CPU (the exponential scheme with one relaxation time m / zeta for
every subunit there) and by the step's own conjugate gradients over the force on OpenCL and CUDA
(the CustomIntegrator's equations, any relaxation times). Elsewhere (the trapezoidal scheme, steps
split at the lubrication cutoff) the CustomIntegrator runs: :func:`unsupported` says why.
"""

from __future__ import annotations

import logging

import numpy as np

from openmm_fibre.capabilities import GPU, check, combination_of, refusals
from openmm_fibre.errors import ParameterError
from openmm_fibre.interactions.pairs import LUBRICATION_GROUP, WAKE_GROUP, plugin

__all__ = ["INTEGRATORS", "SCHEME_CODES", "single_relaxation_time", "unsupported", "choose_integrator", "compiled_integrator"]

log = logging.getLogger(__name__)

INTEGRATORS = ("auto", "compiled", "custom")
SCHEME_CODES = {"overdamped": 0, "heun": 1, "exponential": 2}


def single_relaxation_time(layout, viscosity):
    """The relaxation time m / zeta all subunits share (to 1e-12 relative), or None if they differ:
    a lubrication solve of the exponential scheme by the plugin force takes one weight."""
    taus = layout.relaxation_time(viscosity)
    return None if np.ptp(taus) > 1e-12 * taus.max() else float(taus[0])


def unsupported(scheme, platform, interactions, layout, viscosity, flow=None, cell=None) -> list[str]:
    """Why the compiled integrator cannot run this combination (empty: it can): the capability
    table's rules (:mod:`openmm_fibre.capabilities`), the plugin's presence, and the one limit that
    depends on numbers (one relaxation time for lubrication with the exponential scheme)."""
    try:
        plugin()
    except Exception as e:  # the plugin was not built
        return [f"the plugin is not available ({e})"]
    combination = combination_of(engine="openmm", scheme=scheme, flow=flow, interactions=interactions, cell=cell,
                                 platform=platform, integrator="compiled")
    reasons = [r.message() for r in refusals(combination) if r.name.startswith("compiled-")]
    if platform in GPU and not _has_kernels(platform):
        reasons.append(f"the plugin was built without {platform} kernels for the compiled integrator")
    if interactions is not None and interactions.lubrication and scheme == "exponential" and platform not in GPU:
        if single_relaxation_time(layout, viscosity) is None:
            reasons.append("lubrication with the exponential scheme needs one relaxation time m / zeta for every "
                           "subunit in the compiled integrator")
    return reasons


def _has_kernels(platform) -> bool:
    import openmm as mm

    try:
        return bool(mm.Platform.getPlatformByName(platform).supportsKernels(["IntegrateFibreStokesStep"]))
    except Exception:  # no such platform here: the engine names the missing platform itself
        return True


def choose_integrator(choice, scheme, platform, interactions, layout, viscosity, flow=None, cell=None) -> str:
    """"compiled" or "custom" for the engine's ``integrator`` argument ("auto": compiled wherever it
    runs, logged); a "compiled" request it cannot meet is refused naming why."""
    if choice not in INTEGRATORS:
        raise ParameterError(f"integrator must be one of {INTEGRATORS}, got {choice!r}")
    if choice == "custom":
        return "custom"
    if choice == "compiled":
        # the capability table's own message for a refused combination
        check(combination_of(engine="openmm", scheme=scheme, flow=flow, interactions=interactions, cell=cell,
                             platform=platform, integrator="compiled"))
    reasons = unsupported(scheme, platform, interactions, layout, viscosity, flow, cell)
    if choice == "compiled" and reasons:
        raise ParameterError("integrator 'compiled' is not available here: " + "; ".join(reasons))
    if reasons:
        log.info("integrator auto: custom (CustomIntegrator): %s", "; ".join(reasons))
        return "custom"
    log.info("integrator auto: compiled (the plugin's FibreStokesIntegrator)")
    return "compiled"


def compiled_integrator(dt, flow, viscosity, radii, scheme, interactions=None, cell=None, threads=0):
    """A configured ``FibreStokesIntegrator`` (before its Context).

    Parameters
    ----------
    dt : float
        Step in strain units; the step size in time is dt / |rate|.
    flow : LinearFlow or FieldFlow
    viscosity : float
        Solvent viscosity eta (drag 6 pi eta a per subunit).
    radii : (N,) array
        Subunit radii.
    scheme : {"overdamped", "heun", "exponential"}
    interactions : Interactions, optional
        Lubrication (force group LUBRICATION_GROUP) and the wake (WAKE_GROUP) forces in the System.
    cell : PeriodicCell, optional
        A Lees-Edwards cell: the box follows the shear inside each step.
    threads : int
        CPU platform threads (0: the platform's Threads property).
    """
    P = plugin()
    integ = P.FibreStokesIntegrator(float(dt), float(flow.rate), SCHEME_CODES[scheme], float(viscosity))
    for a in np.asarray(radii, float).reshape(-1):
        integ.addParticle(float(a))
    if hasattr(flow, "unit_gradient"):
        for k, g in enumerate(np.asarray(flow.unit_gradient, float).ravel()):
            integ.setFlowGradientComponent(k, float(g))
    else:
        spline = flow.spline
        periodic = flow.field.periodic_x
        x0, x1 = (0.0, 0.0) if periodic is None else (flow.scale * periodic[0], flow.scale * periodic[1])
        integ.setField(len(spline.x), len(spline.y), float(spline.x[0]), float(spline.x[-1]), float(spline.y[0]),
                       float(spline.y[-1]), float(x0), float(x1))
        # node k = i + nx j, as Continuous2DFunction orders them
        ux = spline.f[:, :, 0].ravel(order="F")
        uy = spline.f[:, :, 1].ravel(order="F")
        for k in range(ux.size):
            integ.setFieldValue(k, float(ux[k]), float(uy[k]))
    if cell is not None:
        integ.setLeesEdwardsCell(*(float(v) for v in cell.size))
    if interactions is not None and interactions.lubrication:
        integ.setLubricationGroup(LUBRICATION_GROUP)
    if interactions is not None and interactions.wake:
        integ.setWakeGroup(WAKE_GROUP, 1.0 if interactions.wake_sign == "physical" else -1.0)
    integ.setThreads(int(threads))
    return integ
