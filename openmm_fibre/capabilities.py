"""What may run with what: the one capability table.

A run is a :class:`Combination` of method, engine, platform, scheme, flow kind, cell and
interactions. :data:`RULES` lists every combination that is not offered, each with the reason;
:func:`check` is the one place where they are refused (the scenario loader, ``FibreSimulation``,
the integrators and the NumPy engine all call it), so every refusal quotes the same sentence.
The README's capability table is :func:`markdown_table`.

Limits that depend on numbers rather than on the combination (a time step above the stability
limit, a cell too small for the lubrication cutoff) are checked where the numbers are known.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import Callable

from openmm_fibre.errors import CapabilityError

__all__ = ["Combination", "Rule", "RULES", "GPU", "refusals", "check", "check_openmm_choice", "combination_of", "flow_kind",
           "markdown_table", "AXES"]

INERTIAL = ("exponential", "trapezoidal")
OVERDAMPED = ("euler", "heun")
GPU = ("OpenCL", "CUDA")

#: The values each axis of a :class:`Combination` takes (the test walks their product).
AXES = {
    "method": ("subunit", "chain"),
    "engine": ("openmm", "reference"),
    "platform": ("Reference", "CPU", "OpenCL", "CUDA"),
    "scheme": OVERDAMPED + INERTIAL,
    "flow": ("shear", "linear", "field"),
    "cell": (False, True),
    "lubrication": (False, True),
    "wake": (False, True),
    "resolve_cutoff": (False, True),
    "solver": ("auto", "integrator", "force"),
    "integrator": ("custom", "compiled"),
}


@dataclass(frozen=True)
class Combination:
    """One run's choices.

    Attributes
    ----------
    method : {"subunit", "chain"}
        The simulation method: Part III spaceframes of bonded subunits, or Part II's
        chain-of-spheres fibres moved as whole bodies (:mod:`openmm_fibre.chain`).
    engine : {"openmm", "reference"}
        The OpenMM engine or the NumPy reference engine.
    platform : str or None
        OpenMM platform (openmm engine); None while not yet resolved ("auto") or for the NumPy
        engine: rules about platforms then wait for the resolved name.
    scheme : {"euler", "heun", "exponential", "trapezoidal"}
        Overdamped (euler, heun) or inertial (exponential, trapezoidal, eq. 5.16).
    flow : {"shear", "linear", "field"}
        Simple shear, another linear flow, or a 2D finite-element field.
    cell : bool
        A periodic Lees-Edwards cell.
    lubrication, wake, resolve_cutoff : bool
        Inter-particle lubrication, the Oseen wake, steps split at the lubrication cutoff.
    solver : {"auto", "integrator", "force"}
        Where the OpenMM engine solves the lubrication-coupled velocities.
    integrator : {"custom", "compiled"}
        OpenMM engine: the CustomIntegrators or the plugin's compiled FibreStokesIntegrator
        (:mod:`openmm_fibre.engines.openmm.compiled`).
    """

    method: str = "subunit"
    engine: str = "openmm"
    platform: str | None = None
    scheme: str = "euler"
    flow: str = "shear"
    cell: bool = False
    lubrication: bool = False
    wake: bool = False
    resolve_cutoff: bool = False
    solver: str = "auto"
    integrator: str = "custom"

    def replace(self, **changes) -> "Combination":
        return dataclasses.replace(self, **changes)

    @property
    def on_gpu_platform(self) -> bool:
        return self.engine == "openmm" and self.platform in GPU


@dataclass(frozen=True)
class Rule:
    """One refused kind of combination: ``applies(c)`` is true for the combinations it refuses;
    ``key`` is the scenario key a user changes to avoid it."""

    name: str
    key: str
    reason: str
    applies: Callable[[Combination], bool]
    condition: str  # the refused combination, in words (for the README table)

    def message(self) -> str:
        return f"{self.key}: {self.reason} (capability {self.name!r}, see `openmm-fibre capabilities`)"


RULES: tuple[Rule, ...] = (
    Rule("chain-reference-cpu", "[engine] platform",
         "the chain method's compiled fibre-level step (FibreChainIntegrator) runs on the Reference and CPU platforms "
         "(host code: its per-fibre solves are not ported to OpenCL or CUDA)",
         lambda c: c.method == "chain" and c.on_gpu_platform, "the chain method on OpenCL or CUDA"),
    Rule("chain-compiled-step", "[engine] integrator",
         "the chain method's OpenMM step is the compiled FibreChainIntegrator (a per-degree-of-freedom "
         "CustomIntegrator cannot express rigid-body rates): use integrator auto or compiled",
         lambda c: c.method == "chain" and c.engine == "openmm" and c.integrator == "custom",
         "the chain method with the CustomIntegrator"),
    Rule("chain-own-scheme", "[integrator] scheme",
         "the chain method is inertialess (thesis Part II) and has its own time integration, [method] rotation "
         "(\"midpoint\" or the thesis's \"euler\"): use [integrator] kind = \"overdamped\" with its default scheme",
         lambda c: c.method == "chain" and c.scheme != "euler", "the chain method with a scheme other than euler"),
    Rule("chain-linear-flows", "[flow] kind",
         "the chain method needs a linear flow: Jeffery's equation (3.29) takes one velocity gradient per fibre",
         lambda c: c.method == "chain" and c.flow == "field", "the chain method in a field flow"),
    Rule("chain-fixed-steps", "[interactions] resolve_cutoff",
         "the chain method steps at a fixed d_gamma (thesis L917); split steps belong to the subunit method",
         lambda c: c.method == "chain" and c.resolve_cutoff, "resolve_cutoff with the chain method"),
    Rule("wake-needs-overdamped", "[interactions] wake",
         "the Oseen wake runs with the overdamped schemes (euler, heun) only: with inertia the point force "
         "zeta (v - v_inf) feeds the lagged wake back on itself with a gain of the summed Oseen couplings (above 1 "
         "for most spaceframes), and the iteration diverges",
         lambda c: c.wake and c.scheme in INERTIAL, "wake with an inertial scheme"),
    Rule("lubrication-not-trapezoidal", "[integrator] scheme",
         "lubrication needs scheme exponential (inertial) or euler/heun (overdamped): the explicit trapezoidal "
         "scheme (eq. 5.16) is unstable for the large squeeze resistance near contact",
         lambda c: c.lubrication and c.scheme == "trapezoidal", "lubrication with the trapezoidal scheme"),
    Rule("split-steps-need-overdamped", "[interactions] resolve_cutoff",
         "steps split at the lubrication cutoff are built for the overdamped or heun scheme only (the inertial "
         "schemes step at a fixed dt)",
         lambda c: c.resolve_cutoff and c.scheme in INERTIAL, "resolve_cutoff with an inertial scheme"),
    Rule("split-steps-reference-cpu", "[interactions] resolve_cutoff",
         "steps split at the lubrication cutoff run on the Reference and CPU platforms (the plugin force's crossing "
         "mode is a minimum over pairs, which the OpenCL and CUDA force kernels cannot return)",
         lambda c: c.resolve_cutoff and c.on_gpu_platform, "resolve_cutoff on OpenCL or CUDA"),
    Rule("cell-needs-shear", "[cell]",
         "a periodic cell needs simple shear (flow along x, gradient along y: Lees-Edwards boundaries); the chain "
         "method also runs a diagonal extension in a cell deforming with the flow",
         lambda c: c.cell and c.flow != "shear" and not (c.method == "chain" and c.flow == "linear"),
         "a periodic cell with a flow other than simple shear (subunit method)"),
    Rule("inertial-cell-custom-gpu", "[engine] integrator",
         "inertial schemes in a periodic cell on OpenCL and CUDA need the compiled integrator (integrator auto or "
         "compiled): the CustomIntegrator there sees positions OpenMM wraps into the cell without the Lees-Edwards "
         "velocity jump (the compiled step keeps them unwrapped); or use scheme euler or heun",
         lambda c: c.cell and c.scheme in INERTIAL and c.on_gpu_platform and c.integrator == "custom",
         "an inertial scheme in a cell on OpenCL or CUDA with the CustomIntegrator"),
    Rule("plugin-forces-not-cuda", "[engine] platform",
         "the plugin's lubrication and wake kernels for CUDA (the common-compute source OpenCL runs, built where "
         "OpenMM's CUDA platform is installed) have not yet been run on a GPU: they are offered on Reference, CPU "
         "and OpenCL",
         lambda c: (c.lubrication or c.wake) and c.engine == "openmm" and c.platform == "CUDA",
         "lubrication or wake on CUDA"),
    Rule("force-solver-reference-cpu", "[interactions] solver_method",
         "the lubrication solver 'force' (the plugin force solves the coupled velocities itself) runs on the "
         "Reference and CPU platforms only; use solver auto or integrator",
         lambda c: c.lubrication and c.solver == "force" and c.on_gpu_platform, "solver force on OpenCL or CUDA"),
    Rule("compiled-schemes", "[engine] integrator",
         "the compiled integrator steps the euler, heun and exponential schemes; the trapezoidal scheme (eq. 5.16) "
         "runs in the CustomIntegrator (integrator auto or custom)",
         lambda c: c.integrator == "compiled" and c.scheme == "trapezoidal", "the compiled integrator with trapezoidal"),
    Rule("compiled-fixed-steps", "[engine] integrator",
         "steps split at the lubrication cutoff (resolve_cutoff) run in the CustomIntegrator (integrator auto or "
         "custom)", lambda c: c.integrator == "compiled" and c.resolve_cutoff, "the compiled integrator with resolve_cutoff"),
    Rule("compiled-force-solve", "[engine] integrator",
         "on the Reference and CPU platforms the compiled integrator solves lubrication through the plugin force's "
         "own solve; solver 'integrator' (the CustomIntegrator's conjugate gradients) needs integrator auto or custom "
         "there (on OpenCL and CUDA the compiled step runs its own conjugate gradients)",
         lambda c: c.integrator == "compiled" and c.lubrication and c.solver == "integrator" and not c.on_gpu_platform,
         "the compiled integrator with solver integrator on Reference or CPU"),
)


def flow_kind(flow) -> str:
    """"shear" (simple shear along x, gradient along y), "linear" (any other gradient) or "field"."""
    if getattr(flow, "kind", None) == "field" or not hasattr(flow, "unit_gradient"):
        return "field"
    K = [[float(v) for v in row] for row in flow.unit_gradient]
    shear = [[0.0, 1.0, 0.0], [0.0, 0.0, 0.0], [0.0, 0.0, 0.0]]
    return "shear" if K == shear else "linear"


def combination_of(*, engine, scheme, flow=None, interactions=None, cell=None, platform=None,
                   method="subunit", integrator="custom") -> Combination:
    """The :class:`Combination` of a run's objects. ``scheme`` "overdamped" means euler; a
    ``platform`` of "auto" is not yet resolved (None); ``flow`` None counts as simple shear."""
    lub = interactions is not None and bool(interactions.lubrication)
    return Combination(
        method=method, engine=engine, platform=None if platform in (None, "auto") or engine != "openmm" else platform,
        scheme="euler" if scheme == "overdamped" else scheme, flow="shear" if flow is None else flow_kind(flow),
        cell=cell is not None, lubrication=lub, wake=interactions is not None and bool(interactions.wake),
        resolve_cutoff=lub and bool(interactions.resolve_cutoff),
        solver=getattr(interactions, "solver", "auto") if lub else "auto",
        integrator=integrator if engine == "openmm" else "custom")


def refusals(combination: Combination) -> list[Rule]:
    """Every rule refusing ``combination`` (empty if it is offered), in table order."""
    return [r for r in RULES if r.applies(combination)]


def check(combination: Combination) -> Combination:
    """Raise :class:`~openmm_fibre.errors.CapabilityError` with the first refusing rule's
    message; return the combination if it is offered."""
    refused = refusals(combination)
    if refused:
        raise CapabilityError(refused[0].message())
    return combination


def check_openmm_choice(combination: Combination, integrator: str = "auto") -> Combination:
    """:func:`check` for a run whose OpenMM integrator is chosen later (``integrator`` "auto",
    "compiled" or "custom"): "auto" passes where either integrator offers the combination, and
    the returned combination names the one that does (the engine checks again once it has chosen)."""
    if combination.engine != "openmm":
        return check(combination)
    chosen = combination.replace(integrator="compiled" if integrator == "compiled" else "custom")
    if integrator == "auto" and refusals(chosen):
        compiled = combination.replace(integrator="compiled")
        other = refusals(compiled)
        if not other:
            return compiled
        # neither integrator offers it: quote a reason that holds for both
        common = [r for r in refusals(chosen) if r in other]
        raise CapabilityError((common or refusals(chosen))[0].message())
    return check(chosen)


def markdown_table() -> str:
    """The rules as a Markdown table (the README shows it; a test keeps the two equal)."""
    rows = ["| not offered | scenario key | why |", "|---|---|---|"]
    for r in RULES:
        rows.append(f"| {r.condition} | `{r.key}` | {r.reason} |")
    return "\n".join(rows)
