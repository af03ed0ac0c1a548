"""The chain method on OpenMM: :class:`CompiledChainEngine`, the beads as OpenMM particles and the
fibre-level step in the compiled plugin (``FibreChainIntegrator``, Reference and CPU platforms).

The step is a port of :class:`~openmm_fibre.chain.engine.ChainEngine` to C++ (thesis section 3.3:
affine translation plus the interaction drift, Jeffery's rotation plus the deviational rotation,
the beads laid on the new frames, velocities by finite differences, then lubrication and the Oseen
wake at the new positions, the Lees-Edwards re-entry). The NumPy engine stays the readable
reference; this one is the fast path, and the two agree to round-off (tests/test_chain_compiled.py).
A per-degree-of-freedom CustomIntegrator cannot express it: the rates are rigid-body rates, sums
over a fibre's beads.

Rigid fibres, straight or curved, and elastic ones (``ChainMethod(E=..., G=...)``, straight at
rest) in both joint modes: the joint solves of :mod:`openmm_fibre.chain.joints` and the rebuild of
:mod:`openmm_fibre.chain.shape` are ported too (``plugin/reference/ChainJoints.cpp``).

The NumPy engine is built first, for the settings' validation and the fibres' starting frames,
and then let go.
"""

from __future__ import annotations

import numpy as np

from openmm_fibre.chain.engine import ChainEngine, LatticeViews
from openmm_fibre.errors import ParameterError

__all__ = ["CompiledChainEngine", "PLATFORMS"]

#: The platforms with a kernel for the chain step.
PLATFORMS = ("Reference", "CPU")

_TOTAL, _INTERACTION, _BARE, _WAKE = range(4)


class CompiledChainEngine(LatticeViews):
    """OpenMM engine of the chain-of-spheres method; an :class:`~openmm_fibre.engines.base.Engine`.

    Parameters are those of :class:`~openmm_fibre.chain.engine.ChainEngine`, plus

    platform : {"Reference", "CPU", "auto"}
        The OpenMM platform ("auto": CPU). The same kernel on both; on CPU the wake's sum runs
        over the platform's threads (its ``Threads`` property), with the same result.
    """

    name = "openmm"

    def __init__(self, fibres, centres, frames, flow, viscosity, dt, method=None, interactions=None, cell=None,
                 positions=None, platform="auto"):
        import openmm as mm

        try:
            import openmm_fibre_plugin as plugin
        except ImportError as error:
            raise ParameterError(f"the chain method's OpenMM engine needs the compiled plugin ({error}); "
                                 "use [engine] name = \"reference\"") from None
        platform = "CPU" if platform == "auto" else platform
        if platform not in PLATFORMS:
            raise ParameterError(f"the chain method's compiled step runs on {PLATFORMS}, not {platform!r}")
        ref = ChainEngine(fibres, centres, frames, flow, viscosity, dt, method, interactions, cell, positions)
        self.method = m = ref.method
        self.interactions, self.cell = ref.interactions, cell
        self.n_beads, self.n_fibres = ref.n_beads, len(ref.com)
        self.platform = platform
        inter = self.interactions
        if inter is not None and inter.lubrication and cell is not None:
            cell.check_reach(2 * ref.radius + inter.cutoff, "chain lubrication")
        g = plugin.FibreChainIntegrator(ref.strain_step, ref.rate, ref.viscosity, ref.radius, ref.n_beads)
        for n in range(self.n_fibres):
            g.addFibre(float(ref.aspect[n]), ref.body[n].ravel().tolist(), ref.com[n].tolist(),
                       ref.frame[n].ravel().tolist())
        for n in np.flatnonzero(ref.elastic):
            k_b, k_t = ref.stiffness[n]
            g.setElasticFibre(int(n), float(k_b), float(k_t), float(ref.fibres[n].spacing), ref.rho[n].ravel().tolist())
        g.setJointMode(1 if m.mode == "thesis" else 0)
        g.setFlowGradient(np.asarray(flow.unit_gradient, float).ravel().tolist())
        g.setRotation(0 if m.rotation == "midpoint" else 1)
        g.setDeviationFromTotal(m.deviation == "total")
        g.setTensorDeviation(m.deviation_solve == "tensor")
        g.setTranslateDeviation(bool(m.translate_deviation))
        if inter is not None and inter.lubrication:
            g.setLubrication(float(inter.cutoff), float(inter.contact_gap), float(m.lubrication_coefficient),
                             inter.form == "shifted", m.lubrication_solve == "implicit", bool(m.contact_rule),
                             bool(m.hard_core))
            g.setHardCoreSolve(0 if m.hard_core_solve == "contacts" else 1)
        if inter is not None and inter.wake:
            if np.isfinite(inter.wake_window):
                window = [float(inter.wake_window)] * 3
            else:
                window = [float(s) for s in cell.size] if cell is not None else [np.inf] * 3
            g.setWake(1.0 if inter.wake_sign == "physical" else -1.0, int(inter.wake_layers), *window)
            g.setWakeSourcesIncludeLubrication(m.wake_sources == "drag+lubrication")
        self._lattice = ref._lattice
        if cell is not None and ref.deforming:
            g.setDeformingCell(*(float(s) for s in cell.size),
                               inter is not None and inter.wake and not np.isfinite(inter.wake_window))
        elif cell is not None:
            g.setLeesEdwardsCell(*(float(s) for s in cell.size))
        system = mm.System()
        for _ in range(self.n_fibres * self.n_beads):
            system.addParticle(1.0)
        self.integrator = g
        self.context = mm.Context(system, g, mm.Platform.getPlatformByName(platform))
        x, v = ref.state()
        self.context.setPositions(x)
        self.context.setVelocities(v)

    # -- the engine protocol ---------------------------------------------------
    @property
    def strain(self) -> float:
        return self.integrator.getStrain()

    @property
    def rate(self) -> float:
        return self.integrator.getRate()

    @property
    def shear(self) -> float:
        return self.integrator.getShear()

    def step(self, n=1):
        n = int(n)
        room = n
        limit = self._lattice.limit(self.rate)
        if np.isfinite(limit):
            # the steps the deforming cell has room for; the one after them is refused before it moves
            room = max(0, min(n, int(np.floor((limit - abs(self.shear)) / self.integrator.getStrainStep() * (1 + 1e-12)))))
        try:
            if room:
                self.integrator.step(room)
        except Exception as error:   # an OpenMMException from the kernel (coincident beads, a singular solve)
            raise ParameterError(f"the chain step failed at strain {self.strain:.6g}: {error}") from None
        if room < n:
            self._lattice.check(self.shear + np.sign(self.rate) * self.integrator.getStrainStep(), self.rate)

    def state(self):
        """(positions, velocities) of every bead, (NF * NE, 3), fibres whole."""
        s = self.context.getState(getPositions=True, getVelocities=True)
        return (np.array(s.getPositions(asNumpy=True)._value, float),
                np.array(s.getVelocities(asNumpy=True)._value, float))

    @property
    def orientations(self) -> np.ndarray:
        """(NF, 3) P of every fibre: the unit chord, first bead to last, as ChainEngine's."""
        x = self.state()[0].reshape(self.n_fibres, self.n_beads, 3)
        d = x[:, -1] - x[:, 0]
        return d / np.linalg.norm(d, axis=1, keepdims=True)

    def set_rate(self, rate):
        if not np.isfinite(rate) or rate == 0:
            raise ParameterError(f"flow rate must be finite and non-zero, got {rate}")
        self.integrator.setRate(float(rate))

    def _beads(self, kind) -> np.ndarray:
        return np.array(self.integrator.getBeadVectors(kind), float).reshape(-1, 3)

    def fluid_forces(self):
        """(NF * NE, 3) force of the fluid on each bead after the last step (eq. 3.9 with 3.10)."""
        return self._beads(_TOTAL)

    def conservative_forces(self):
        """(NF * NE, 3) minus the fluid's: an inertialess fibre's beads are in balance."""
        return -self.fluid_forces()

    def interaction_forces(self):
        """(NF * NE, 3) lubrication plus zeta V' on each bead after the last step."""
        return self._beads(_INTERACTION)

    def wake_velocities(self):
        """(NF * NE, 3) the wake velocity V' at each bead after the last step."""
        return self._beads(_WAKE)

    def fibre_states(self):
        """(centres (NF, 3), frames (NF, 3, 3)) of every fibre."""
        s = np.array([self.integrator.getFibreState(n) for n in range(self.n_fibres)], float)
        return s[:, :3], s[:, 3:].reshape(-1, 3, 3)

    def lubrication_statistics(self):
        if self.interactions is None or not self.interactions.lubrication:
            return None
        g = self.integrator
        return {"solver": self.method.lubrication_solve, "contact_events": int(g.getStatistic(0)),
                "contact_removals": int(g.getStatistic(1)), "hard_core_moves": int(g.getStatistic(2))}

    @property
    def rho(self) -> np.ndarray:
        """(NF, NE-2, 3) every fibre's joint rotations (lab frame) after the last step; zero for rigid
        fibres, as ChainEngine.rho."""
        g = self.integrator
        return np.array([g.getJointRotations(n) for n in range(self.n_fibres)], float).reshape(
            self.n_fibres, max(self.n_beads - 2, 0), 3)

    @property
    def floor_hits(self) -> int:
        return int(self.integrator.getStatistic(3))

    def checkpoint(self) -> bytes:
        """The Context's checkpoint: bead positions and velocities, and the integrator's fibre
        frames, centres, joint rotations, forces, wake, counters, strain, shear and rate."""
        return self.context.createCheckpoint()

    def restore(self, data: bytes):
        self.context.loadCheckpoint(data)
