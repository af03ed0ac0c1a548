"""The fibre-level step of the chain-of-spheres method (thesis section 3.3, the iteration of
L910-955 as PART2_SPEC section 1.20 orders it), on NumPy: :class:`ChainEngine`.

Each step, every fibre n

1. translates: r_c' = exp(K dt) r_c + dt sum_nu F_int / (NE zeta) (affine, plus the force-free drift
   of its interaction forces; eq. 3.27 read as A16);
2. rotates by w = w_J + w_Delta (3.28): Jeffery's rate (3.29) for its stated aspect ratio and the
   deviational rate (3.30-3.31) from the moment of the interaction forces, after the contact rule
   (section 3.3.2) has removed rotation towards a touching fibre. ``rotation = "midpoint"``
   evaluates w_J at the half-step orientation (second order on the rotation group);
   ``"euler"`` at the start (the thesis's explicit scheme, A29);
3. lays its beads on the new frame: the body-fixed shape (rigid fibres, straight or curved), or the
   shape its joints take under the bead loads (:mod:`openmm_fibre.chain.joints`, elastic fibres);
4. takes bead velocities as finite differences of the unwrapped positions (3.32);
5. feels new bead forces: Stokes drag relative to the flow (3.4-3.6), lubrication between beads of
   different fibres (3.10), and the Oseen wake of the other fibres and every periodic image from the
   previous step's bare forces (single reflection, A4; :mod:`openmm_fibre.chain.hydro`);
6. re-enters the cell whole when its centre of mass has left it (Lees-Edwards under shear).

The *interaction* forces F_int = F_lub + zeta V' drive the deviational motion (A5): a lone fibre
feels none and follows Jeffery's equation exactly (``deviation = "total"`` uses every bead force,
as eq. 3.23 literally reads, and breaks that: A5).
"""

from __future__ import annotations

import io
from dataclasses import dataclass

import numpy as np
from scipy.linalg import expm

from openmm_fibre.capabilities import flow_kind
from openmm_fibre.chain.geometry import ChainFibre, frames_on_axes
from openmm_fibre.chain.kinematics import (DEVIATION_SOLVES, cross, deviational_angular_velocity,
                                           jeffery_angular_velocity, rotation_matrices)
from openmm_fibre.chain.resistance import HARD_CORE_SOLVES, hard_core, implicit_deviation
from openmm_fibre.errors import CellError, ParameterError
from openmm_fibre.flows.cell import MAX_REACH_FRACTION
from openmm_fibre.particles.layout import stokes_drag

__all__ = ["ChainEngine", "ChainLattice", "LatticeViews", "ChainMethod", "MODES", "ROTATIONS", "DEVIATIONS", "WAKE_SOURCES"]

MODES = ("consistent", "thesis")
LUBRICATION_SOLVES = ("implicit", "lagged")
ROTATIONS = ("midpoint", "euler")
DEVIATIONS = ("interaction", "total")
WAKE_SOURCES = ("drag", "drag+lubrication")


@dataclass(frozen=True)
class ChainMethod:
    """Settings of the chain-of-spheres method (PART2_SPEC section 1.19).

    Parameters
    ----------
    mode : {"consistent", "thesis"}
        How elastic joints respond. "thesis": each step the joints take the static response to
        the current loads by the lesser-moment rule (3.21) and P becomes the bent chain's
        end-to-end vector (the carry-forward of L947, A14). "consistent": torque-free loads, an
        implicit joint step converged in dt, and P moved only by the fibre's angular velocity
        (spec section 6). Rigid fibres move alike in both modes.
    rotation : {"midpoint", "euler"}
        Time integration of the rotation (A29); default midpoint (second order); "euler" is
        the thesis's explicit first-order scheme.
    deviation : {"interaction", "total"}
        Which bead forces drive the deviational rotation and translation (A5).
    deviation_solve : {"scalar", "tensor"}
        Eq. 3.31's closed form, or the full resistance-tensor solve.
    translate_deviation : bool
        Add the interaction forces' drift sum F_int / (NE zeta) to the affine translation (A16).
    lubrication_coefficient : float
        c in F = -c eta a^2 / (h - 2a) V_sqz (3.10): the thesis's 3 pi, or 1.5 pi, the exact
        leading term for equal spheres (A17).
    contact_rule : bool
        Remove rotation and translation towards a touching fibre (section 3.3.2, A18); with the
        lagged lubrication only (the implicit solve resists contacts itself).
    lubrication_solve : {"implicit", "lagged"}
        "implicit" (default): the deviational motion of every fibre solved with the lubrication
        it meets in the same step (:mod:`openmm_fibre.chain.resistance`). "lagged": eq. 3.10 from
        the previous step's bead velocities, as the thesis iterates, which oscillates below gaps of
        ~0.03 a and lets fibres interpenetrate.
    hard_core : bool
        Move overlapping fibres apart after each step (A18's safety net), counted.
    hard_core_solve : {"contacts", "push"}
        "contacts" (default): every overlap at once, each fibre translated and turned whole, the
        displacements of least drag leaving no pair within reach overlapping
        (:func:`~openmm_fibre.chain.resistance.contact_displacements`). "push": each fibre
        translated by half its deepest overlap, up to three passes; it holds fibres apart up to
        NF 46 in the thesis's cell and not from NF 64 (docs/validation/chain_hard_core.md).
    wake_sources : {"drag", "drag+lubrication"}
        The Stokeslets of the wake (single reflection, A4). "drag" (default): the drag of each
        bead's undisturbed motion, -zeta (V - V_inf - V_dev). "drag+lubrication": plus the
        lubrication forces, the spec's bare forces as A4 writes them. Those feed the wake back
        on itself through every touching pair: the implicit lubrication cancels the relative
        velocity the wake imposes, and that force is the next step's source, with a gain of
        zeta Omega between touching chains (about 3, docs/validation/chain_wake.md). Measured:
        NF 16 in the thesis's cell (lubrication 0.2 a, window l) blows up within 2 strain for
        each of 5 seeds (forces 1e4-1e6, 1e4 hard-core moves) with it, and stays bounded
        (forces ~1e2) without it (docs/validation/chain_wake_sources.md). A lubrication force is an
        equal and opposite pair at 2a: its Oseen field near the pair is the near field eq. 3.10
        already represents, and far away it cancels to a force dipole.
    aspect_ratio, E, G : float
        The material of fibres laid from bead chains (:func:`FibreSimulation` with this method,
        scenarios): a_r of Jeffery's equation and TIF-PTG (thesis 16.9), and the joint moduli
        (None: rigid; see :class:`~openmm_fibre.chain.geometry.ChainFibre`).
    """

    mode: str = "consistent"
    rotation: str = "midpoint"
    deviation: str = "interaction"
    deviation_solve: str = "scalar"
    translate_deviation: bool = True
    lubrication_coefficient: float = 3.0 * np.pi
    contact_rule: bool = True
    lubrication_solve: str = "implicit"
    hard_core: bool = True
    hard_core_solve: str = "contacts"
    wake_sources: str = "drag"
    aspect_ratio: float = 16.9
    E: float | None = None
    G: float | None = None

    def __post_init__(self):
        for key, allowed in (("mode", MODES), ("rotation", ROTATIONS), ("deviation", DEVIATIONS),
                             ("deviation_solve", DEVIATION_SOLVES), ("lubrication_solve", LUBRICATION_SOLVES),
                             ("wake_sources", WAKE_SOURCES), ("hard_core_solve", HARD_CORE_SOLVES)):
            if getattr(self, key) not in allowed:
                raise ParameterError(f"method {key} must be one of {allowed}, got {getattr(self, key)!r}")
        if not (np.isfinite(self.lubrication_coefficient) and self.lubrication_coefficient > 0):
            raise ParameterError(f"method lubrication_coefficient must be > 0, got {self.lubrication_coefficient!r}")
        ChainFibre(aspect_ratio=self.aspect_ratio, E=self.E, G=self.G)   # refuses a bad material by name



def _rotation_between(a, b) -> np.ndarray:
    """The smallest rotation taking unit vector a to unit vector b."""
    return _rotations_between(np.asarray(a, float)[None], np.asarray(b, float)[None])[0]


def _rotations_between(a, b) -> np.ndarray:
    """(NF, 3, 3) the smallest rotations taking the unit vectors a[n] to b[n] ((NF, 3) each)."""
    axis = np.cross(a, b)
    s = np.linalg.norm(axis, axis=-1)
    c = np.einsum("fi,fi->f", a, b)
    aligned = s < 1e-15
    vec = axis / np.where(aligned, 1.0, s)[:, None] * np.arctan2(s, c)[:, None]
    out = rotation_matrices(vec)
    out[aligned] = np.eye(3)
    return out


class ChainLattice:
    """The periodic lattice of a chain run, shared by both engines.

    Simple shear: the Lees-Edwards cell at its signed shear. A diagonal (extensional) gradient:
    the cell deforms with the fluid (A21), edges L_i exp(K_ii gamma) with gamma the signed shear
    (the integral of rate dt), unsheared, its images moving at K s; it holds while lubrication's
    reach 2a + cutoff stays within MAX_REACH_FRACTION of every edge (the nearest image unique).
    """

    def __init__(self, cell, flow, interactions, radius):
        self.cell = cell
        self.deforming = cell is not None and flow_kind(flow) != "shear"
        self.stretch = None
        self.reach = 0.0
        if self.deforming:
            k_hat = np.asarray(flow.unit_gradient, float)
            if np.any(k_hat != np.diag(np.diagonal(k_hat))):
                raise ParameterError("a chain method cell needs simple shear (a Lees-Edwards cell) or a diagonal "
                                     f"extension (a cell deforming with the flow), got the gradient {k_hat.tolist()}")
            self.stretch = np.diagonal(k_hat).copy()
            if interactions is not None and interactions.lubrication:
                self.reach = 2 * radius + interactions.cutoff

    def at(self, shear):
        """(cell, shear) of the lattice at signed shear ``shear``: the Lees-Edwards cell and the
        shear, or the deformed cell and 0."""
        if not self.deforming:
            return self.cell, shear
        return self.cell.stretched(self.stretch, shear), 0.0

    def limit(self, rate) -> float:
        """The |gamma| at which the deforming cell's thinnest edge reaches reach /
        MAX_REACH_FRACTION at the sign of ``rate`` (inf: Lees-Edwards, no lubrication, or no edge
        shrinking)."""
        if not self.deforming:
            return np.inf
        return self.cell.stretch_limit(np.sign(rate) * self.stretch, self.reach)

    def check(self, shear, rate):
        """Refuse a step that would end at ``shear`` in a cell too thin for the reach."""
        if not self.deforming or self.reach == 0:
            return
        cell = self.cell.stretched(self.stretch, shear)
        if self.reach > MAX_REACH_FRACTION * min(cell.size):
            raise CellError(f"the cell deforming with the extension would be {min(cell.size):.4g} across at strain "
                            f"{abs(shear):.4g}, too thin for lubrication's reach {self.reach:.4g} (at most "
                            f"{MAX_REACH_FRACTION} of an edge): this cell runs to strain {self.limit(rate):.4g}; "
                            "use a larger cell or a shorter run (A21)")


class LatticeViews:
    """The periodic lattice as both chain engines show it (their ``_lattice``, a
    :class:`ChainLattice`, with their ``shear``, ``rate`` and ``cell``)."""

    @property
    def deforming(self) -> bool:
        """True in a cell that deforms with an extension."""
        return self._lattice.deforming

    def lattice(self):
        """(cell, shear) of the periodic lattice now (:meth:`ChainLattice.at`)."""
        return self._lattice.at(self.shear)

    @property
    def strain_limit(self) -> float:
        """The strain |gamma| a deforming cell allows (:meth:`ChainLattice.limit`)."""
        return self._lattice.limit(self.rate)

    def box_vectors(self):
        """The periodic lattice's box vectors now (None without a cell)."""
        if self.cell is None:
            return None
        cell, shear = self.lattice()
        return cell.box_vectors(shear)


class ChainEngine(LatticeViews):
    """NumPy engine of the chain-of-spheres method; an :class:`~openmm_fibre.engines.base.Engine`.

    Parameters
    ----------
    fibres : ChainFibre or list of ChainFibre
        One species for every fibre, or one per fibre (all with the same NE).
    centres : (NF, 3) array
        Centres of mass.
    frames : (NF, 3, 3) or (NF, 3) array
        Body frames (columns: the chord direction P, then the curvature plane's in-plane normal,
        then its binormal), or just P for straight fibres.
    flow : LinearFlow
    viscosity : float
        eta_s (bead drag zeta = 6 pi eta a).
    dt : float
        Step in strain units (the thesis's d_gamma = 0.01).
    method : ChainMethod, optional
    interactions : Interactions, optional
        Lubrication (``cutoff``, ``contact_gap``) and the wake (``wake_sign``, ``wake_layers``,
        ``wake_window`` as the half-width of a cubic window); between beads of different fibres
        and every periodic image (the fibre's own images included).
    cell : PeriodicCell, optional
        The periodic cell: Lees-Edwards under simple shear; under a diagonal (extensional) flow a
        cell that deforms with the fluid, edges L_i exp(K_ii gamma) (A21), until it is too thin for
        the interactions' reach (uniaxial extension in the thesis's cell with lubrication at
        0.2 a: strain 2 ln(0.4 L / 2.2 a) = 3.6).
    positions : (NF, NE, 3) array, optional
        Start elastic fibres from these bead positions (equal spacing b, e.g. the S-shaped Hinch
        thread) instead of their rest shape; their joint rotations are read from them.
    """

    name = "reference"
    platform = "numpy"

    def __init__(self, fibres, centres, frames, flow, viscosity, dt, method=None, interactions=None, cell=None,
                 positions=None):
        centres = np.array(centres, float).reshape(-1, 3)
        nf = len(centres)
        if nf == 0:
            raise ParameterError("a chain simulation needs at least one fibre")
        self.fibres = [fibres] * nf if isinstance(fibres, ChainFibre) else list(fibres)
        if len(self.fibres) != nf:
            raise ParameterError(f"{len(self.fibres)} fibre species for {nf} centres")
        ne = {f.n_beads for f in self.fibres}
        if len(ne) != 1:
            raise ParameterError(f"every fibre must have the same number of beads, got {sorted(ne)}")
        radii = {f.radius for f in self.fibres}
        if len(radii) != 1:
            raise ParameterError("every fibre must have the same bead radius")
        self.n_beads = ne.pop()
        self.radius = radii.pop()
        if not (np.isfinite(viscosity) and viscosity > 0):
            raise ParameterError(f"viscosity must be > 0, got {viscosity!r}")
        if not (np.isfinite(dt) and dt > 0):
            raise ParameterError(f"dt must be > 0, got {dt!r}")
        self.method = method or ChainMethod()
        self.viscosity = float(viscosity)
        self.drag = float(stokes_drag(viscosity, self.radius))
        self.flow = flow
        self.rate = float(flow.rate)
        self.strain_step = float(dt)
        self.interactions = interactions if interactions is not None and interactions.active else None
        if (self.interactions is not None and self.interactions.lubrication and self.interactions.form != "thesis"
                and not self._implicit):
            raise ParameterError('the chain method\'s lagged lubrication has the thesis form only; lubrication_form = '
                                 '"shifted" needs [method] lubrication_solve = "implicit"')
        if self._implicit and self.method.deviation == "total":
            raise ParameterError('method deviation = "total" with lubrication needs lubrication_solve = "lagged" (the '
                                 'implicit solve balances the interaction forces only)')
        self.cell = cell
        self.shear = 0.0
        # Extension in a cell: the cell deforms with the flow (A21).
        self._lattice = ChainLattice(cell, flow, self.interactions, self.radius)
        self.aspect = np.array([f.aspect_ratio for f in self.fibres])
        self.body = np.stack([f.body_offsets() for f in self.fibres])        # (NF, NE, 3)
        frames = np.array(frames, float)
        self.frame = frames_on_axes(frames) if frames.shape == (nf, 3) else frames.reshape(nf, 3, 3).copy()
        self.com = centres
        self.strain = 0.0
        self.contact_events = 0       # bead pairs found closer than eps_gap, summed over steps
        self.contact_removals = 0     # rotation and translation components the contact rule removed
        self.hard_core_moves = 0      # overlapping bead pairs separated by the hard core
        self.wake_v = None            # the wake velocity V' at every bead after the last step
        self.floor_hits = 0
        self.elastic = [not f.rigid for f in self.fibres]
        for f in self.fibres:
            if not f.rigid and f.curvature > 0:
                raise ParameterError("curved fibres are rigid here (ch. 4 freezes their joints); elastic joints are "
                                     "offered for straight fibres only (curvature = 0)")
            if not f.rigid and self.method.mode == "thesis" and (f.E == 0 or f.G == 0):
                raise ParameterError("the thesis mode's quasi-static joints need E > 0 and G > 0 (eq. 3.13 with k = 0 "
                                     "gives infinite angles, A28); use mode = \"consistent\" for E = 0 or G = 0")
        from openmm_fibre.chain.joints import joint_stiffness

        self.stiffness = [joint_stiffness(f.E, f.G, f.radius) if not f.rigid else None for f in self.fibres]
        # The elastic fibres' indices, joint stiffness and connector lengths, for the batched joint step.
        self._elastic_index = np.flatnonzero(self.elastic)
        self._k_b = np.array([self.stiffness[n][0] for n in self._elastic_index], float)
        self._k_t = np.array([self.stiffness[n][1] for n in self._elastic_index], float)
        self._spacing = np.array([self.fibres[n].spacing for n in self._elastic_index], float)
        # Joint rotations of the elastic fibres (lab frame), zero for straight ones at rest.
        self.rho = np.zeros((nf, max(self.n_beads - 2, 0), 3))
        self.x = self._overlay()
        if positions is not None:
            self._start_from(np.asarray(positions, float))
        self.v = self.x @ self._gradient().T
        zero = np.zeros_like(self.x)
        self.f_bare, self.f_int, self.f_total = zero.copy(), zero.copy(), zero.copy()
        self._contacts = None

    def _start_from(self, positions):
        from openmm_fibre.chain.shape import joint_rotations

        if positions.shape != self.x.shape:
            raise ParameterError(f"positions must have shape {self.x.shape}, got {positions.shape}")
        for n, f in enumerate(self.fibres):
            x = positions[n]
            gaps = np.linalg.norm(np.diff(x, axis=0), axis=1)
            if np.abs(gaps - f.spacing).max() > 1e-9 * f.spacing:
                raise ParameterError(f"fibre {n}: start positions must be {f.spacing:g} apart (inextensible connectors)")
            if f.rigid:
                if np.abs(x - self.x[n]).max() > 1e-6 * f.radius:
                    raise ParameterError(f"fibre {n} is rigid: start positions must be its rest shape")
                continue
            self.rho[n] = joint_rotations(x)
            self.x[n] = x
            self.com[n] = x.mean(axis=0)
            chord = (x[-1] - x[0]) / np.linalg.norm(x[-1] - x[0])
            self.frame[n] = _rotation_between(self.frame[n, :, 0], chord) @ self.frame[n]

    # -- geometry -------------------------------------------------------------
    def _image_gradient(self):
        """K for the images' velocity jump in a deforming cell (None: Lees-Edwards)."""
        return self._gradient() if self.deforming else None

    def _gradient(self) -> np.ndarray:
        return self.flow.unit_gradient * self.rate

    @property
    def orientations(self) -> np.ndarray:
        """(NF, 3) P of every fibre: the unit chord, first bead to last (the end-to-end vector,
        L910), of the beads as laid."""
        d = self.x[:, -1] - self.x[:, 0]
        return d / np.linalg.norm(d, axis=1, keepdims=True)

    def _overlay(self) -> np.ndarray:
        return self.com[:, None, :] + np.einsum("fij,fnj->fni", self.frame, self.body)

    # -- the engine protocol ---------------------------------------------------
    def state(self):
        """(positions, velocities) of every bead, (NF * NE, 3), fibres whole."""
        return self.x.reshape(-1, 3).copy(), self.v.reshape(-1, 3).copy()

    def set_rate(self, rate):
        if not np.isfinite(rate) or rate == 0:
            raise ParameterError(f"flow rate must be finite and non-zero, got {rate}")
        self.rate = float(rate)

    def fluid_forces(self):
        """(NF * NE, 3) force of the fluid on each bead after the last step: drag relative to
        the flow and the wake, plus lubrication (eq. 3.9 with 3.10)."""
        return self.f_total.reshape(-1, 3).copy()

    def conservative_forces(self):
        """(NF * NE, 3) the fibres' internal forces on each bead (connector tensions, joint and
        rigidity reactions): an inertialess fibre's beads are in balance, so minus the fluid's."""
        return -self.fluid_forces()

    def lubrication_statistics(self):
        if self.interactions is None or not self.interactions.lubrication:
            return None
        return {"solver": self.method.lubrication_solve, "contact_events": self.contact_events,
                "contact_removals": self.contact_removals, "hard_core_moves": self.hard_core_moves}

    def checkpoint(self) -> bytes:
        buf = io.BytesIO()
        np.savez(buf, com=self.com, frame=self.frame, rho=self.rho, x=self.x, v=self.v, f_bare=self.f_bare, f_int=self.f_int,
                 f_total=self.f_total, strain=self.strain, rate=self.rate, shear=self.shear,
                 contact_events=self.contact_events, contact_removals=self.contact_removals, floor_hits=self.floor_hits,
                 hard_core_moves=self.hard_core_moves, wake_v=np.zeros_like(self.x) if self.wake_v is None else self.wake_v)
        return buf.getvalue()

    def restore(self, data: bytes):
        z = np.load(io.BytesIO(data))
        for key in ("com", "frame", "rho", "x", "v", "f_bare", "f_int", "f_total"):
            setattr(self, key, z[key].copy())
        self.strain, self.rate, self.shear = float(z["strain"]), float(z["rate"]), float(z["shear"])
        self.contact_events, self.floor_hits = int(z["contact_events"]), int(z["floor_hits"])
        self.contact_removals = int(z["contact_removals"])
        self.hard_core_moves = int(z["hard_core_moves"])
        self.wake_v = z["wake_v"].copy()
        self._contacts = None

    # -- dynamics --------------------------------------------------------------
    def _propagator(self, K, dt):
        """exp(K dt), the exact affine map of a linear flow over one step (cached per rate)."""
        key = (self.rate, dt)
        if getattr(self, "_prop_key", None) != key:
            self._prop_key, self._prop = key, expm(K * dt)
            # The flow "where the beads were over the step" (K at the midpoint or the end) misses the
            # mean flow (P - I) x_old / dt along a fluid path by O(K^3 dt^2) x: a bead carried by the
            # flow would feel a drag growing with its distance from the origin (in extension 0.1 per
            # bead at x = 680, the deforming cell's length at strain 3), and a suspension would not
            # look the same from every origin. The correction C x_old makes affine motion drag-free;
            # it vanishes where K^2 = 0 (simple shear: the midpoint rule is exact there).
            M = self._prop if self.method.rotation == "euler" else 0.5 * (np.eye(3) + self._prop)
            self._affine_fix = None if not np.any(K @ K) else (self._prop - np.eye(3)) / dt - K @ M
        return self._prop

    def step(self, n=1):
        for _ in range(int(n)):
            self._step()

    def _deviation_forces(self):
        return self.f_total if self.method.deviation == "total" else self.f_int

    def _step(self):
        dt = self.strain_step / abs(self.rate)
        self._lattice.check(self.shear + self.rate * dt, self.rate)   # before anything moves
        self._f_lub_solved = None
        K = self._gradient()
        x_old = self.x
        F = self._deviation_forces()
        R = x_old - self.com[:, None, :]
        # 1. translation: exact affine motion of the centre, plus the interaction drift.
        drift = F.sum(axis=1) / (self.n_beads * self.drag) if self.method.translate_deviation else 0.0
        com_new = self.com @ self._propagator(K, dt).T
        # 2. rotation: Jeffery plus the deviational rate of the interaction moments.
        if self.interactions is None and self.method.deviation == "interaction":
            w_dev = 0.0   # a fibre alone feels no interaction forces
        elif self._implicit:
            drift, w_dev = self._solve_deviation(x_old, R, K)
        else:
            w_dev, hits = deviational_angular_velocity(R, cross(R, F).sum(axis=1), self.drag,
                                                       self.method.deviation_solve)
            self.floor_hits += hits
        if self._contacts is not None and self.method.contact_rule and not self._implicit:
            w_dev, drift = self._apply_contact_rule(w_dev, drift, R)
        com_new = com_new + dt * drift
        # Jeffery's rate at the fibre's orientation P, the chord of its beads (the frame's first
        # axis for rigid fibres; for elastic ones the chord of the shape they have now).
        P = self.orientations
        w = jeffery_angular_velocity(P, K, self.aspect[:, None]) + w_dev
        if self.method.rotation == "midpoint":
            P_half = np.einsum("fij,fj->fi", rotation_matrices(0.5 * dt * w), P)
            w = jeffery_angular_velocity(P_half, K, self.aspect[:, None]) + w_dev
        turn = rotation_matrices(dt * w)
        self.frame = turn @ self.frame
        self.com = com_new
        # 3. overlay the beads on the new frame (elastic fibres: in the shape their joints take).
        x_new = self._overlay()
        if any(self.elastic):
            x_new = self._deform(x_old, x_new, turn, K, dt)
        # The lattice of the step's end: the hard core, lubrication and the wake below act between the
        # new positions (before, they met the images of the step's start, displaced by rate dt L_y
        # along x across the Lees-Edwards boundary: 0.34 a at the thesis's step, beyond the 0.2 a
        # lubrication range, so pairs across it were missed or met phantom overlaps).
        self.shear += self.rate * dt
        if self.method.hard_core and self.interactions is not None and self.interactions.lubrication:
            x_new, self.com, moves, turn = hard_core(x_new, self.com, self.radius, *self.lattice(),
                                                     solve=self.method.hard_core_solve,
                                                     reach=self.interactions.cutoff)
            self.hard_core_moves += moves
            if moves:
                # the fibres turned whole: their frames and (lab-frame) joint rotations with them
                self.frame = turn @ self.frame
                self.rho = np.einsum("fij,fkj->fki", turn, self.rho)
        # 4. velocities (3.32), and the flow where the beads were over the step.
        v = (x_new - x_old) / dt
        at = x_new if self.method.rotation == "euler" else 0.5 * (x_old + x_new)
        v_flow = at @ K.T
        if self._affine_fix is not None:
            v_flow = v_flow + x_old @ self._affine_fix.T
        # 5. forces. The wake's sources are the bare forces of the fibres' undisturbed motion (affine
        # translation, Jeffery rotation, deformation): a single reflection. With the deviational
        # velocities in them, the wake a fibre answers feeds back into the wake it sends (gain
        # ~ zeta Omega summed over the lattice, > 1: it diverges within tens of steps at NF = 16).
        self.x, self.v = x_new, v
        R_new = x_new - self.com[:, None, :]
        per_fibre = np.zeros((len(R_new), 1, 3))   # drift and w_dev are 0.0 or (NF, 3)
        v_dev = per_fibre + np.reshape(drift, (-1, 1, 3) if np.ndim(drift) else ()) + cross(
            per_fibre + np.reshape(w_dev, (-1, 1, 3) if np.ndim(w_dev) else ()), R_new)
        self._forces(v_flow + v_dev, v_dev)
        self.strain += self.strain_step
        # 6. re-entry.
        if self.cell is not None:
            self._reenter()

    @property
    def _implicit(self) -> bool:
        return (self.interactions is not None and self.interactions.lubrication
                and self.method.lubrication_solve == "implicit")

    def _solve_deviation(self, x, R, K):
        """(drift, w_dev) solved with this step's lubrication (chain.resistance)."""
        P = self.orientations
        wJ = jeffery_angular_velocity(P, K, self.aspect[:, None])
        v0 = (self.com @ K.T)[:, None, :] + cross(np.broadcast_to(wJ[:, None, :], R.shape), R)
        wake = np.zeros_like(x) if self.wake_v is None else self.drag * self.wake_v
        inter = self.interactions
        cell, shear = self.lattice()
        U, W, self._f_lub_solved = implicit_deviation(
            x, self.com, v0, wake, self.drag, radius=self.radius, viscosity=self.viscosity, cutoff=inter.cutoff,
            eps_gap=inter.contact_gap, coefficient=self.method.lubrication_coefficient, cell=cell,
            shear=shear, rate=self.rate, translate=self.method.translate_deviation, form=inter.form,
            gradient=self._image_gradient())
        return (U if self.method.translate_deviation else 0.0), W

    def _deform(self, x_old, x_new, turn, K, dt):
        """Bead positions of the elastic fibres after the step (joints of eqs. 3.12-3.22).

        "thesis": the static response of the straight chain on the new P to the previous
        iteration's total bead forces, by the lesser-moment rule, rebuilt from the middle
        connector with the centre kept; P then becomes the bent chain's chord (A14).
        "consistent": the previous shape turned with the fibre, then one implicit joint step
        (spec section 6) under the torque-free part of the loads it meets moving rigidly over
        the step (drag relative to the flow plus the interaction forces); the frame keeps P.
        Every elastic fibre at once (:func:`~openmm_fibre.chain.joints.implicit_joint_step_batch`,
        :func:`~openmm_fibre.chain.joints.quasi_static_rotations_batch`)."""
        from openmm_fibre.chain.joints import implicit_joint_step_batch, quasi_static_rotations_batch
        from openmm_fibre.chain.shape import chain_from_rotations_batch, middle_connector

        m = middle_connector(self.n_beads)
        out = x_new.copy()
        e = self._elastic_index
        b, k_b, k_t, com = self._spacing, self._k_b, self._k_t, self.com[e]
        if self.method.mode == "thesis":
            xe = x_new[e]
            rho = quasi_static_rotations_batch(xe, self.f_total[e], k_b, k_t, rule="thesis")
            bent = chain_from_rotations_batch(xe[:, m + 1] - xe[:, m], rho, b, com)
            chord = bent[:, -1] - bent[:, 0]
            chord /= np.linalg.norm(chord, axis=1, keepdims=True)
            frame = self.frame[e]
            self.frame[e] = _rotations_between(frame[:, :, 0], chord) @ frame
        else:
            turn_e, xo = turn[e], x_old[e]
            rho = self.rho[e] @ turn_e.swapaxes(1, 2)
            d_mid = (turn_e @ (xo[:, m + 1] - xo[:, m])[:, :, None])[..., 0]
            pre = chain_from_rotations_batch(d_mid, rho, b, com)
            loads = -self.drag * ((pre - xo) / dt - 0.5 * (xo + pre) @ K.T) + self.f_int[e]
            rho = implicit_joint_step_batch(pre, rho, loads, k_b, k_t, self.drag, dt)
            bent = chain_from_rotations_batch(d_mid, rho, b, com)
        out[e] = bent
        self.rho[e] = rho
        return out

    def _forces(self, v_undisturbed, v_dev):
        """Bead forces at the new positions: the bare forces -zeta (V - V_dev - V_inf), plus F_lub
        with ``wake_sources = "drag+lubrication"`` (the wake's sources), the interaction forces
        F_lub + zeta V' and the total force of the fluid -zeta (V - V_inf - V') + F_lub (eq. 3.9
        with 3.10); ``v_undisturbed`` = V_inf + V_dev."""
        f_lub = np.zeros_like(self.x)
        wake = np.zeros_like(self.x)
        inter = self.interactions
        self._contacts = None
        if inter is not None:
            from openmm_fibre.chain import hydro

            cell, shear = self.lattice()
            if inter.wake:
                window = None if not np.isfinite(inter.wake_window) else inter.wake_window
                wake = hydro.wake_velocity(self.x, self.f_bare, self.radius, self.viscosity, cell=cell,
                                           shear=shear, layers=inter.wake_layers, window=window,
                                           sign=inter.wake_sign)
            if inter.lubrication:
                f_lub, contacts = hydro.lubrication_forces(
                    self.x, self.v, self.radius, self.viscosity, cutoff=inter.cutoff, eps_gap=inter.contact_gap,
                    coefficient=self.method.lubrication_coefficient, cell=cell, shear=shear,
                    rate=self.rate, gradient=self._image_gradient())
                self._contacts = contacts
                self.contact_events += len(contacts)
                if self._f_lub_solved is not None:
                    f_lub = self._f_lub_solved   # the lubrication the step was solved with
        self.wake_v = wake
        drag = -self.drag * (self.v - v_undisturbed)
        self.f_bare = drag + f_lub if self.method.wake_sources == "drag+lubrication" else drag
        self.f_int = f_lub + self.drag * wake
        self.f_total = drag + f_lub - self.drag * v_dev + self.drag * wake

    def _apply_contact_rule(self, w_dev, drift, R):
        from openmm_fibre.chain import hydro

        w_dev, removed = hydro.contact_projection(w_dev, self.com, self.x, self._contacts)
        self.contact_removals += removed
        if np.ndim(drift):
            drift, removed = hydro.translation_projection(drift, self._contacts)
            self.contact_removals += removed
        return w_dev, drift

    def _reenter(self):
        """Shift fibres whose centre left the cell by a lattice vector s, whole (L955); the image
        moves at v + K s: across y of a Lees-Edwards cell -rate L_y along x, in a deforming cell
        K s along every axis."""
        cell, shear = self.lattice()
        a, b, c = cell.box_vectors(shear)
        lx, ly, lz = cell.size
        ny = np.floor(self.com[:, 1] / ly)
        shift = -ny[:, None] * b
        nz = np.floor(self.com[:, 2] / lz)
        shift -= nz[:, None] * c
        nx = np.floor((self.com[:, 0] + shift[:, 0]) / lx)
        shift -= nx[:, None] * a
        if not np.any(shift):
            return
        self.com = self.com + shift
        self.x = self.x + shift[:, None, :]
        if self.deforming:
            self.v = self.v + (shift @ self._gradient().T)[:, None, :]
        else:
            self.v[:, :, 0] -= (ny * self.rate * ly)[:, None]
