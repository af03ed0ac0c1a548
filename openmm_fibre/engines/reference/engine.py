"""The reference engine: the same equations as the OpenMM engine, written independently in NumPy.

It shares no force or integrator code with :mod:`openmm_fibre.engines.openmm.forces` and
:mod:`openmm_fibre.engines.openmm.integrators` (only the particle data, the flow definition and the rule that
says which joints count as straight are common). The two engines therefore check each other
(tests require agreement to 1e-8 relative), and this one is the baseline of every performance
figure.

Bending here is differentiated through the dot-product form cos theta = b1.b2 / (|b1| |b2|)
(and theta = atan2(|b1 x b2|, b1.b2) for bent joints); the OpenMM forces use the law of cosines on
three distances and OpenMM's own angle(). Both give the same potentials.
"""

from __future__ import annotations

import io

import numpy as np
import scipy.sparse as sp
from scipy.sparse.linalg import spsolve

from openmm_fibre.capabilities import check, combination_of
from openmm_fibre.engines.fluid import fluid_forces
from openmm_fibre.errors import ParameterError
from openmm_fibre.engines.openmm.forces import is_straight
from openmm_fibre.interactions.pairs import cutoff_crossing_time, cutoff_substep, lubrication_matrix, oseen_velocity

__all__ = ["ReferenceEngine", "reference_forces"]


class _ForceField:
    """Vectorised bonded forces of the global subunit arrays (see :func:`species.combine`)."""

    def __init__(self, n, bonds, rest_lengths, k_bond, angles, rest_angles, k_angle):
        keep = np.asarray(k_bond) > 0
        self.n = n
        self.bi, self.bj = (np.asarray(bonds)[keep].T if np.any(keep) else (np.zeros(0, int),) * 2)
        self.r0 = np.asarray(rest_lengths, float)[keep]
        self.kb = np.asarray(k_bond, float)[keep]
        nb = len(self.bi)
        # Incidence matrix: column b has +1 at i and -1 at j, so forces = B @ (per-bond vectors).
        self.B = sp.csr_matrix(
            (np.r_[np.ones(nb), -np.ones(nb)], (np.r_[self.bi, self.bj], np.r_[np.arange(nb), np.arange(nb)])),
            shape=(n, nb),
        )
        keep = np.asarray(k_angle) > 0
        ang = np.asarray(angles).reshape(-1, 3)[keep]
        self.a1, self.a2, self.a3 = ang.T if len(ang) else (np.zeros(0, int),) * 3
        self.ka = np.asarray(k_angle, float)[keep]
        self.theta0 = np.asarray(rest_angles, float)[keep]
        self.straight = is_straight(self.theta0)
        na = len(self.a1)
        rows = np.r_[self.a1, self.a2, self.a3]
        cols = np.r_[np.arange(na), np.arange(na) + na, np.arange(na) + 2 * na]
        # Scatter of the three per-triplet force vectors [F1; F2; F3].
        self.A = sp.csr_matrix((np.ones(3 * na), (rows, cols)), shape=(n, 3 * na))

    def forces(self, x):
        F = np.zeros((self.n, 3))
        if len(self.bi):
            d = x[self.bj] - x[self.bi]
            r = np.sqrt(np.einsum("ij,ij->i", d, d))
            # Force on i pulls it towards j when the bond is stretched: k (r - r0) d / r.
            fb = (self.kb * (r - self.r0) / r)[:, None] * d
            F += self.B @ fb
        if len(self.a1):
            b1 = x[self.a1] - x[self.a2]
            b2 = x[self.a3] - x[self.a2]
            l1 = np.sqrt(np.einsum("ij,ij->i", b1, b1))
            l2 = np.sqrt(np.einsum("ij,ij->i", b2, b2))
            dot = np.einsum("ij,ij->i", b1, b2)
            c = dot / (l1 * l2)
            # dU/dc: k_b for U = k_b (1 + c); for U = k_b (theta - theta0)^2 / 2 it is
            # -k_b (theta - theta0) / sin(theta), sin(theta) from the cross product for accuracy.
            sin = np.linalg.norm(np.cross(b1, b2), axis=1) / (l1 * l2)
            theta = np.arctan2(sin, c)
            with np.errstate(divide="ignore", invalid="ignore"):
                bent = -self.ka * (theta - self.theta0) / sin
            dUdc = np.where(self.straight, self.ka, bent)
            g1 = b2 / (l1 * l2)[:, None] - (c / l1**2)[:, None] * b1
            g3 = b1 / (l1 * l2)[:, None] - (c / l2**2)[:, None] * b2
            F1 = -dUdc[:, None] * g1
            F3 = -dUdc[:, None] * g3
            F += self.A @ np.concatenate([F1, -(F1 + F3), F3])
        return F

    def energy(self, x):
        e = 0.0
        if len(self.bi):
            r = np.linalg.norm(x[self.bj] - x[self.bi], axis=1)
            e += 0.5 * np.sum(self.kb * (r - self.r0) ** 2)
        if len(self.a1):
            b1 = x[self.a1] - x[self.a2]
            b2 = x[self.a3] - x[self.a2]
            l12 = np.linalg.norm(b1, axis=1) * np.linalg.norm(b2, axis=1)
            c = np.einsum("ij,ij->i", b1, b2) / l12
            theta = np.arctan2(np.linalg.norm(np.cross(b1, b2), axis=1) / l12, c)
            e += np.sum(np.where(self.straight, self.ka * (1 + c), 0.5 * self.ka * (theta - self.theta0) ** 2))
        return e


def reference_forces(layout):
    """A callable x -> forces (N, 3) for the global arrays of :func:`species.combine`."""
    return _ForceField(
        len(layout.positions), layout.bonds, layout.rest_lengths, layout.k_bond,
        layout.angles, layout.rest_angles, layout.k_angle,
    ).forces


class ReferenceEngine:
    """NumPy integrator of the overdamped or inertial Stokes equations (see :mod:`integrators`);
    an :class:`~openmm_fibre.engines.base.Engine`.

    Parameters
    ----------
    layout : dict
        Global arrays from :func:`openmm_fibre.particles.species.combine`.
    flow : LinearFlow or FieldFlow
    viscosity : float
    dt : float
        Step in strain units.
    scheme : {"overdamped", "heun", "exponential", "trapezoidal"}
    """

    name = "reference"
    platform = "numpy"

    def __init__(self, layout, flow, viscosity, dt, scheme="overdamped", interactions=None, cell=None):
        if scheme not in ("overdamped", "heun", "exponential", "trapezoidal"):
            raise ParameterError(f"unknown scheme {scheme!r}")
        self.lubricated = interactions is not None and interactions.lubrication
        self.waked = interactions is not None and interactions.wake
        check(combination_of(engine="reference", scheme=scheme, flow=flow, interactions=interactions, cell=cell))
        self.interactions = interactions
        self.layout = layout
        # A Lees-Edwards cell (openmm_fibre.flows.cell), and the signed shear its box has followed.
        self.cell = cell
        self.shear = 0.0
        self.viscosity = float(viscosity)
        self.bodies = np.asarray(layout.particle_of)
        self.radii = np.asarray(layout.radius, float)
        self.scheme = scheme
        self.ff = _ForceField(
            len(layout.positions), layout.bonds, layout.rest_lengths, layout.k_bond,
            layout.angles, layout.rest_angles, layout.k_angle,
        )
        self.flow = flow
        self.rate = float(flow.rate)
        self._outside_grid = getattr(flow, "outside_grid", None)
        self.strain_step = float(dt)
        self.mobility = layout.mobility(viscosity)[:, None]
        self.mass = np.asarray(layout.mass, float)[:, None]
        self.x = np.array(layout.positions, float)
        self.strain = 0.0
        self.v = self.flow_velocity(self.x)
        # The wake's point forces of the previous step (zero before the first).
        self.wake_q = np.zeros_like(self.x)
        self._acc_prev = None
        self._v_prev = None
        # Sub-steps taken with resolve_cutoff (one per step where no crossing comes).
        self.substeps = 0

    # -- state ---------------------------------------------------------------
    def flow_velocity(self, x):
        if self._outside_grid is not None:
            out = self._outside_grid(x)
            if np.any(out):
                from openmm_fibre.flows.fieldflow import FieldDomainError

                i = int(np.flatnonzero(out)[0])
                raise FieldDomainError(f"subunit {i} at ({x[i, 0]:.6g}, {x[i, 1]:.6g}) is outside the tabulated flow "
                                       f"field at strain {self.strain:.6g}")
        return self.rate * self.flow.unit_velocity(x)

    def coupled_velocity(self, x, free, weight, elapsed=0.0):
        """The velocity v solving (W^-1 + L(x)) v = W^-1 free (W the per-subunit ``weight``, a
        mobility; L the lubrication resistance, F_lub = -L v), by a sparse direct solve; without
        lubrication, ``free`` itself. ``elapsed``: the time since the step began, over which a
        Lees-Edwards cell's images have moved on with the flow."""
        if not self.lubricated:
            return free
        gradient = self.rate * self.flow.unit_gradient if hasattr(self.flow, "unit_gradient") else None
        L, g = lubrication_matrix(x, self.bodies, self.radii, self.viscosity, self.interactions, self.cell,
                                  self.shear + elapsed * self.rate, gradient)
        if L.nnz == 0:
            return free
        winv = (1.0 / np.broadcast_to(weight, free.shape)).ravel()
        W = sp.diags(winv)
        v = spsolve((W + L).tocsc(), winv * free.ravel() + g)
        return v.reshape(free.shape)

    def _overdamped_step(self, dt, f, u, wake, sign):
        """Euler or Heun over dt; with ``resolve_cutoff`` in sub-steps that end where a pair's gap
        crosses the lubrication cutoff (:func:`cutoff_substep`). The wake keeps the step's start."""
        remaining, first = dt, True
        while remaining > 1e-9 * dt:
            if not first:
                f = self.ff.forces(self.x)
                u = self.flow_velocity(self.x) + wake
            elapsed = dt - remaining
            k1 = self.coupled_velocity(self.x, u + f * self.mobility, self.mobility, elapsed)
            if first:
                self.wake_q = sign * (k1 - u) / self.mobility
            h = remaining
            if self.lubricated and self.interactions.resolve_cutoff:
                gradient = self.rate * self.flow.unit_gradient if hasattr(self.flow, "unit_gradient") else None
                crossing = cutoff_crossing_time(self.x, k1, self.bodies, self.radii, self.interactions.cutoff,
                                                remaining, self.cell, self.shear + elapsed * self.rate, gradient)
                h = cutoff_substep(crossing, remaining, dt)
                self.substeps += 1
            if self.scheme == "overdamped":
                self.v = k1
            else:
                xp = self.x + h * k1
                k2 = self.coupled_velocity(xp, self.flow_velocity(xp) + wake + self.ff.forces(xp) * self.mobility,
                                           self.mobility, elapsed + h)
                self.v = 0.5 * (k1 + k2)
            self.x = self.x + h * self.v
            remaining -= h
            first = False

    def lubrication_statistics(self):
        """``solver`` "direct" (a sparse direct solve per velocity, no iterations) and, with
        ``resolve_cutoff``, ``substeps``; None without lubrication (as the OpenMM engine's)."""
        if not self.lubricated:
            return None
        stats = {"solver": "direct"}
        if self.interactions.resolve_cutoff:
            stats["substeps"] = self.substeps
        return stats

    def set_rate(self, rate):
        if not np.isfinite(rate) or rate == 0:
            raise ParameterError(f"flow rate must be finite and non-zero, got {rate}")
        self.rate = float(rate)

    def conservative_forces(self):
        """(N, 3) bond and bending forces at the current positions."""
        return self.ff.forces(self.x)

    forces = conservative_forces  # the NumPy engine has no other forces

    def state(self):
        """(positions, velocities), copies."""
        return self.x.copy(), self.v.copy()

    def fluid_forces(self):
        """(N, 3) force of the fluid on each subunit now (:func:`openmm_fibre.engines.fluid.fluid_forces`)."""
        return fluid_forces(self.scheme, self.x, self.v, self.ff.forces(self.x), self.layout, self.viscosity,
                            self.flow, rate=self.rate, interactions=self.interactions, cell=self.cell,
                            shear=self.shear)

    def checkpoint(self) -> bytes:
        buf = io.BytesIO()
        extra = {} if self._acc_prev is None else {"acc_prev": self._acc_prev, "v_prev": self._v_prev}
        np.savez(buf, x=self.x, v=self.v, strain=self.strain, rate=self.rate, shear=self.shear, wake_q=self.wake_q,
                 substeps=self.substeps, **extra)
        return buf.getvalue()

    def restore(self, data: bytes):
        z = np.load(io.BytesIO(data))
        self.x, self.v = z["x"].copy(), z["v"].copy()
        self.strain, self.rate = float(z["strain"]), float(z["rate"])
        self.shear = float(z["shear"]) if "shear" in z else 0.0
        self.wake_q = z["wake_q"].copy() if "wake_q" in z else np.zeros_like(self.x)
        self.substeps = int(z["substeps"]) if "substeps" in z else 0
        self._acc_prev = z["acc_prev"].copy() if "acc_prev" in z else None
        self._v_prev = z["v_prev"].copy() if "v_prev" in z else None

    # -- dynamics ------------------------------------------------------------
    def step(self, n=1):
        dt = self.strain_step / abs(self.rate)
        sign = 1.0 if self.interactions is None or self.interactions.wake_sign == "physical" else -1.0
        for _ in range(int(n)):
            f = self.ff.forces(self.x)
            wake = 0.0
            if self.waked:
                wake = oseen_velocity(self.x, self.wake_q, self.viscosity, self.bodies, self.interactions, self.cell,
                                      self.shear)
            u = self.flow_velocity(self.x) + wake
            if self.scheme in ("overdamped", "heun"):
                self._overdamped_step(dt, f, u, wake, sign)
            elif self.scheme == "exponential":
                w = u + f * self.mobility
                decay = np.exp(-dt / (self.mass * self.mobility))
                self.v = self.coupled_velocity(self.x, w + (self.v - w) * decay, (1 - decay) * self.mobility)
                self.wake_q = sign * (self.v - u) / self.mobility
                self.x = self.x + dt * self.v
            else:
                acc = (f - (self.v - u) / self.mobility) / self.mass
                self.wake_q = sign * (self.v - u) / self.mobility
                if self._acc_prev is None:
                    self._acc_prev, self._v_prev = acc, self.v
                v_next = self.v + 0.5 * dt * (self._acc_prev + acc)
                self.x = self.x + 0.5 * dt * (self._v_prev + self.v)
                self._v_prev, self._acc_prev = self.v, acc
                self.v = v_next
            self.strain += dt * abs(self.rate)
            # The cell's box moves with the flow after each step; within it, each evaluation
            # takes the images where the flow has carried them (coupled_velocity's elapsed).
            self.shear += dt * self.rate
