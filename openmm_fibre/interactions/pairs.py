"""How particles interact with each other: squeeze-film lubrication between subunits (thesis
eqs. 3.10, 5.13-5.14) and the Oseen wake (eqs. 3.7-3.8, 5.6-5.8).

For two subunits i, j of *different* particles at centre distance h with gap
g = h - a_i - a_j <= L_lub (the cutoff, ``cutoff``), the force on i is

    F_i = -c(g) n (n . (v_i - v_j)),   n = (r_i - r_j) / h,   c(g) = 3 pi eta a^2 / max(g, g_floor)

(a = 2 a_i a_j / (a_i + a_j), which is a for equal subunits; g_floor is ``contact_floor``). There is
no force beyond the cutoff, nor between subunits of one particle. The force depends on the
velocities, so it is the compiled plugin force ``openmm_fibre_plugin.FibreLubricationForce``
(OpenMM's custom forces depend on positions only).

**Contact.** A pair closer than eps_gap (``contact_gap``) is a *contact event*, counted in every
frame (``contacts``) with the smallest gap reached (``min_gap``). The thesis restricts eq. 3.10 to
gaps above eps_gap and stops the approach of touching fibres. Here the 1/g resistance continues
below eps_gap down to the floor g_floor (``contact_floor``, default 1e-6 a) and is held there:
two subunits pressed together by a force F then close their gap as g' = -F g / (3 pi eta a^2), an
exponential approach that a step of dt follows without crossing zero while F dt < 3 pi eta a^2,
so subunits do not overlap (``contact_floor = contact_gap`` holds the resistance at eps_gap
instead, as the thesis's restriction reads, and lets pressed pairs overlap slowly). A gap below
``-overlap_tolerance`` stops the run with a message (nothing written is lost).

**Overdamped dynamics with lubrication** couple the velocities of all subunits in contact
networks: zeta (v - v_inf) = f + F_lub(v) is the linear system (Z + L) v = Z v_free, with
Z = diag(zeta), v_free = v_inf + f / zeta and L the symmetric positive semi-definite lubrication
resistance (F_lub = -L v). The OpenMM integrators solve it every step to a relative residual
``tolerance`` by conjugate gradients, with the plugin force as the matrix-vector product (the
integrator sets the velocities to the CG direction and reads the force); the NumPy reference
engine solves the same system by a sparse direct factorisation. The inertial "exponential" scheme
treats lubrication implicitly in the same way (its drag relaxation weights replace Z).

**The cutoff jump.** With the thesis form the resistance jumps from 0 to 3 pi eta a^2 / L_lub
when a gap crosses L_lub, and a fixed step across a jump is first-order accurate whatever the
scheme. ``resolve_cutoff`` splits the overdamped schemes' steps there: :func:`cutoff_crossing_time`
(the plugin force's crossing mode on the OpenMM engine) gives the first crossing along the step's
first velocity, and :func:`cutoff_substep` the sub-step.

**The Oseen wake** adds V'_n = sum_m Omega(r_n - r_m) . q_m to the imposed flow at each subunit,
from the previous step's point forces q (see :class:`Interactions`, ``wake_sign``): the plugin
force ``FibreWakeForce`` on the OpenMM engine, :func:`oseen_velocity` on the NumPy engine. The
physical sign gives every mode of a particle the mobility (1 + g) / zeta, g an eigenvalue of its
zeta Omega (:func:`openmm_fibre.engines.stability.oseen_coupling_range`); the thesis's sign gives
(1 - g) / zeta, negative for g > 1, and such modes grow.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from openmm_fibre.errors import ParameterError, PluginMissingError
from openmm_fibre.flows.cell import MAX_REACH_FRACTION

__all__ = ["Interactions", "wake_force", "oseen_velocity", "image_separations", "WAKE_GROUP", "WAKE_PASS", "lubrication_force", "LUBRICATION_RATE", "LUBRICATION_PASS", "LUBRICATION_WEIGHT", "LUBRICATION_CROSSING", "LUBRICATION_ELAPSED",
           "CROSSING_MARGIN", "cutoff_crossing_time", "cutoff_substep", "lubrication_pairs", "pairs_between", "lubrication_matrix",
           "contact_statistics", "plugin", "PluginMissingError", "LUBRICATION_GROUP"]

# Force group of the lubrication force: the integrators read conservative forces from group 0
# and the lubrication force from this group separately.
LUBRICATION_GROUP = 1
# Context parameter of the plugin force multiplying its unit flow gradient (the integrators keep
# it equal to their flow rate).
LUBRICATION_RATE = "lubrication_flow_rate"
# Context parameter of the plugin force that it does not read; flipping it makes OpenMM recompute
# forces at unchanged positions (after the integrator changed the velocities).
LUBRICATION_PASS = "lubrication_solve_pass"
# The force's solve-mode weight alpha (W = alpha / zeta; 1 overdamped, 1 - exp(-dt/tau) inertial).
LUBRICATION_WEIGHT = "lubrication_weight"
# Context parameter of the plugin force's crossing mode: a time H > 0 makes its energy the
# earliest time within H at which a pair's gap reaches the cutoff (``resolve_cutoff``).
LUBRICATION_CROSSING = "lubrication_crossing_horizon"
# Context parameter of the plugin force: the time elapsed in a step since the periodic box was
# set (the integrators move a Lees-Edwards box once a step; the force carries its images with the
# flow over that time, for Heun's predictor and the sub-steps).
LUBRICATION_ELAPSED = "lubrication_elapsed"
# With ``resolve_cutoff`` a step ends this fraction of a step before the first crossing, and the
# step across it is the crossing plus this fraction (see :class:`Interactions`).
CROSSING_MARGIN = 1e-3
# Force group and recompute trigger of the wake force (it reads point-force strengths from the
# velocity array, loaded there by the integrator).
WAKE_GROUP = 2
WAKE_PASS = "wake_solve_pass"


FORMS = ("thesis", "shifted")
WAKE_SIGNS = ("physical", "thesis")
SOLVERS = ("auto", "force", "integrator")


def plugin():
    """The compiled plugin module, or a clear error if this installation lacks it."""
    try:
        import openmm_fibre_plugin
    except ImportError as error:
        raise PluginMissingError(
            "the compiled openmm-fibre plugin (openmm_fibre_plugin) is not installed; reinstall the package "
            f"with 'python3 -m pip install .' on a machine with a C++ compiler ({error})") from error
    return openmm_fibre_plugin


@dataclass(frozen=True)
class Interactions:
    """Inter-particle interaction settings (lengths in subunit radii a).

    Parameters
    ----------
    lubrication : bool
        Squeeze-film lubrication between subunits of different particles.
    cutoff : float
        L_lub, the gap h - 2a below which lubrication acts. The thesis uses 0.2 a in part II and
        (text, Table 5.1) 2 a in part III; default 0.2.
    contact_gap : float
        eps_gap: a pair closer than this is a contact event (counted).
    contact_floor : float
        The resistance follows 1/g down to this gap and is held below it (0 < floor <= eps_gap).
    overlap_tolerance : float
        A gap below -overlap_tolerance (subunits overlapping by more) stops a run.
    form : {"thesis", "shifted"}
        "thesis": c = 3 pi eta a^2 / max(g, g_floor) up to the cutoff and zero beyond, so the
        resistance jumps at the cutoff. "shifted": c = 3 pi eta a^2 (1 / max(g, g_floor) - 1 / L_lub),
        continuous (zero) at the cutoff, the same leading 1/g singularity. The jump makes every
        explicit step across the cutoff first-order accurate, which breaks time reversal by
        O(dt) per crossing (docs/VALIDATION.md); the shifted form keeps second order.
    resolve_cutoff : bool
        Split the overdamped schemes' steps where a pair's gap crosses the cutoff (default
        False, the thesis's fixed steps). The first crossing time s along the step's first
        velocity is found exactly for straight-line motion; the sub-step is cut to end m dt
        before it (m = :data:`CROSSING_MARGIN`), the next one, which starts within 2 m dt of the
        crossing, goes m dt past it, and the step goes on to its end (crossing again if needed). The
        jump of the thesis form is then stepped across with an error of order m dt instead of
        dt, and every other sub-step keeps the scheme's order. Reference and CPU platforms
        (the plugin force's crossing mode) and the NumPy engine; euler and heun only.
    wake : bool
        The Oseen wake (eqs. 5.6-5.8): the imposed flow at each subunit gains
        V'_n = sum_m Omega(r_n - r_m) . q_m, Omega = (I + r r / r^2) / (8 pi eta r), from the
        point forces q_m of the previous step, as the thesis does.
    wake_sign : {"physical", "thesis"}
        "physical": q is the force a subunit exerts on the fluid, zeta (v - v_inf), the strength
        of a Stokeslet. "thesis": q is the drag force on the subunit, -zeta (v - v_inf), as eqs.
        3.8 and 5.8 write it (the opposite sign).
    wake_layers : int
        In a periodic cell, each subunit sees (2L + 1)^3 copies of every subunit around the copy
        nearest to it (the thesis: one layer, a 3 x 3 x 3 lattice, section 3.3.5).
    wake_same_particle : bool
        Include the wake of the subunits of a subunit's own particle (the thesis sums over all
        other spheres, eq. 3.8: included by default).
    wake_window : float
        The window of influence (thesis section 3.3.5, Fig. 3.12), in subunit radii: only copies
        whose centre lies within this distance of a subunit add to its wake (a sphere around it;
        in free space too). Default inf: every copy of the image lattice. A window can only
        narrow the lattice of ``wake_layers``, not extend it.
    tolerance : float
        Relative residual of the velocity solve (overdamped and exponential schemes).
    max_iterations : int
        Conjugate-gradient iterations allowed per solve.
    solver : {"auto", "force", "integrator"}
        Where the OpenMM engine solves the lubrication-coupled velocities. "force": inside the
        plugin force (its solve mode: conjugate gradients in C++, one force evaluation per solve;
        Reference and CPU only). "integrator": unpreconditioned
        conjugate gradients written in the CustomIntegrator, one force evaluation per iteration
        (every platform). "auto" (default): "force" on Reference and CPU where it applies (the
        exponential scheme needs one relaxation time m / zeta for all subunits), else "integrator".
    """

    lubrication: bool = False
    cutoff: float = 0.2
    contact_gap: float = 1e-3
    contact_floor: float = 1e-6
    overlap_tolerance: float = 0.05
    form: str = "thesis"
    wake: bool = False
    wake_sign: str = "physical"
    wake_layers: int = 1
    wake_same_particle: bool = True
    wake_window: float = float("inf")
    tolerance: float = 1e-10
    max_iterations: int = 1000
    solver: str = "auto"
    resolve_cutoff: bool = False

    def __post_init__(self):
        if self.solver not in SOLVERS:
            raise ParameterError(f"interactions solver must be one of {SOLVERS}, got {self.solver!r}")
        for name in ("cutoff", "contact_gap", "contact_floor", "overlap_tolerance", "tolerance"):
            value = getattr(self, name)
            if not (np.isfinite(value) and value > 0):
                raise ParameterError(f"interactions {name} must be a positive number, got {value!r}")
        if self.contact_floor > self.contact_gap:
            raise ParameterError(f"interactions contact_floor ({self.contact_floor}) must not exceed contact_gap "
                             f"({self.contact_gap})")
        if self.contact_gap >= self.cutoff:
            raise ParameterError(f"interactions contact_gap ({self.contact_gap}) must be smaller than the lubrication "
                             f"cutoff ({self.cutoff})")
        if self.form not in FORMS:
            raise ParameterError(f"interactions form must be one of {FORMS}, got {self.form!r}")
        if self.wake_sign not in WAKE_SIGNS:
            raise ParameterError(f"interactions wake_sign must be one of {WAKE_SIGNS}, got {self.wake_sign!r}")
        if int(self.wake_layers) != self.wake_layers or not 0 <= self.wake_layers <= 10:
            raise ParameterError(f"interactions wake_layers must be an integer in 0..10, got {self.wake_layers!r}")
        if not (isinstance(self.wake_window, (int, float)) and not isinstance(self.wake_window, bool)
                and self.wake_window > 0):
            raise ParameterError(f"interactions wake_window must be a distance > 0 (inf: no window), got {self.wake_window!r}")
        if self.tolerance >= 1e-2:
            raise ParameterError(f"interactions tolerance must be below 1e-2, got {self.tolerance}")
        if not isinstance(self.resolve_cutoff, (bool, np.bool_)):
            raise ParameterError(f"interactions resolve_cutoff must be true or false, got {self.resolve_cutoff!r}")
        object.__setattr__(self, "resolve_cutoff", bool(self.resolve_cutoff))
        if self.resolve_cutoff and not self.lubrication:
            raise ParameterError("interactions resolve_cutoff needs lubrication on")
        if int(self.max_iterations) != self.max_iterations or self.max_iterations < 1:
            raise ParameterError(f"interactions max_iterations must be a positive integer, got {self.max_iterations!r}")

    @property
    def active(self) -> bool:
        return self.lubrication or self.wake


def lubrication_force(layout, interactions: Interactions, viscosity: float, *, flow=None, periodic: bool = False,
                      solve: bool = False):
    """The plugin force for the global subunit arrays of :func:`openmm_fibre.particles.species.combine`,
    in force group :data:`LUBRICATION_GROUP`. For a linear ``flow`` it reads velocities relative
    to that flow (its unit gradient, times the Context parameter :data:`LUBRICATION_RATE`).
    ``solve``: the force's solve mode (Reference and CPU), to the interactions' tolerance and
    iteration limit."""
    P = plugin()
    # The plugin's "contact gap" is the gap below which its resistance is held: our floor.
    f = P.FibreLubricationForce(float(viscosity), float(interactions.cutoff), float(interactions.contact_floor))
    if flow is not None and hasattr(flow, "unit_gradient"):
        f.setFlowGradient(*[float(g) for g in np.asarray(flow.unit_gradient).ravel()])
    for body, a in zip(layout.particle_of, layout.radius):
        f.addParticle(int(body), float(a))
    f.setUsesPeriodicBoundaryConditions(bool(periodic))
    f.setShifted(interactions.form == "shifted")
    f.setSolve(bool(solve))
    f.setSolverTolerance(float(interactions.tolerance))
    f.setSolverMaxIterations(int(interactions.max_iterations))
    f.setForceGroup(LUBRICATION_GROUP)
    f.setName("Lubrication")
    return f


def wake_force(layout, interactions: Interactions, viscosity: float, *, periodic: bool = False):
    """The plugin's Oseen wake force (drag of the wake velocity, zeta V') for the global subunit
    arrays, in force group :data:`WAKE_GROUP`."""
    P = plugin()
    f = P.FibreWakeForce(float(viscosity))
    for body, a in zip(layout.particle_of, layout.radius):
        f.addParticle(int(body), float(a))
    f.setLayers(int(interactions.wake_layers))
    f.setExcludeSameBody(not interactions.wake_same_particle)
    f.setWindow(float(interactions.wake_window) if np.isfinite(interactions.wake_window) else 0.0)
    f.setUsesPeriodicBoundaryConditions(bool(periodic))
    f.setForceGroup(WAKE_GROUP)
    f.setName("OseenWake")
    return f


def image_separations(x, cell=None, shear=0.0, layers=0):
    """(d0, shifts): the separations x_i - x_j (N, N, 3), nearest image in a Lees-Edwards
    ``cell`` at signed ``shear``, and the lattice shifts of the (2 layers + 1)^3 copies of the
    cell around it (``[0]`` in free space), as the wake sums over them."""
    d0 = x[:, None, :] - x[None, :, :]
    if cell is None:
        return d0, [np.zeros(3)]
    d0 = cell.minimum_image(d0, shear)
    box = cell.box_vectors(shear)
    L = int(layers)
    return d0, [a * box[0] + b * box[1] + c * box[2]
                for a in range(-L, L + 1) for b in range(-L, L + 1) for c in range(-L, L + 1)]


def oseen_velocity(x, q, viscosity, bodies, interactions: Interactions, cell=None, shear=0.0):
    """V'_n = sum over m and images of Omega(r_n - r_m') . q_m (see :class:`Interactions`),
    written independently of the plugin for the reference engine and the tests."""
    x = np.asarray(x, float)
    q = np.asarray(q, float)
    n = len(x)
    d0, shifts = image_separations(x, cell, shear, interactions.wake_layers)
    primary_skip = np.eye(n, dtype=bool)
    if not interactions.wake_same_particle:
        bodies = np.asarray(bodies)
        primary_skip |= bodies[:, None] == bodies[None, :]
    window2 = float(interactions.wake_window) ** 2
    v = np.zeros((n, 3))
    for s in shifts:
        d = d0 + s
        r2 = np.einsum("ijk,ijk->ij", d, d)
        skip = (primary_skip if not np.any(s) else (r2 == 0)) | (r2 > window2)
        r2 = np.where(skip, 1.0, r2)
        w = np.where(skip, 0.0, 1.0 / (8 * np.pi * viscosity * np.sqrt(r2)))
        dq = np.einsum("ijk,jk->ij", d, q) / r2
        v += np.einsum("ij,jk->ik", w, q) + np.einsum("ij,ijk->ik", w * dq, d)
    return v


def pairs_between(x, bodies, reach, cell=None, shear=0.0):
    """(i, j, d) for the pairs of subunits of different particles whose nearest-image centre
    distance is at most ``reach`` (d = x_i - x_j'; j' the nearest image of j in a
    :class:`openmm_fibre.flows.cell.PeriodicCell` after signed shear ``shear``, j itself in free space)."""
    x = np.asarray(x, float)
    if cell is None:
        from scipy.spatial import cKDTree

        pairs = cKDTree(x).query_pairs(reach, output_type="ndarray")
        i, j = (pairs[:, 0], pairs[:, 1]) if len(pairs) else (np.zeros(0, int), np.zeros(0, int))
        d = x[i] - x[j]
    else:
        i, j, d = cell.pairs_within(x, reach, shear)
    keep = np.asarray(bodies)[i] != np.asarray(bodies)[j]
    return i[keep], j[keep], d[keep]


def lubrication_pairs(x, bodies, radii, cutoff, cell=None, shear=0.0):
    """Subunit pairs of different particles with gap <= cutoff: (i, j, d, gap), d = r_i - r_j'
    (:func:`pairs_between`)."""
    radii = np.asarray(radii, float)
    i, j, d = pairs_between(x, bodies, 2 * radii.max() + cutoff, cell, shear)
    gap = np.linalg.norm(d, axis=1) - radii[i] - radii[j]
    keep = gap <= cutoff
    return i[keep], j[keep], d[keep], gap[keep]


def cutoff_crossing_time(x, v, bodies, radii, cutoff, horizon, cell=None, shear=0.0, gradient=None):
    """The earliest time s in (0, horizon] at which the gap of a pair of different particles
    reaches ``cutoff`` (entering or leaving) when the subunits move on straight lines at the
    velocities v (absolute; the image j' of j in a sheared cell moves at v_j + G (r_j' - r_j)),
    or ``horizon`` if none does. Written independently of the plugin's crossing mode."""
    x, v, radii = np.asarray(x, float), np.asarray(v, float), np.asarray(radii, float)
    G = np.zeros((3, 3)) if gradient is None else np.asarray(gradient, float)
    # Pairs that can reach the cutoff within the horizon H: |d'| <= 2 max|v - G x| + |G| |d|, so
    # |d| (1 - H |G|) <= 2 a_max + cutoff + 2 H max|v - G x|.
    g = np.linalg.norm(G)
    if horizon * g >= 0.5:
        raise ParameterError(f"crossing horizon {horizon} is over half a strain unit")
    wmax = np.linalg.norm(v - x @ G.T, axis=1).max()
    base = 2 * radii.max() + cutoff
    reach = (base + 2 * horizon * wmax) / (1 - horizon * g)
    if cell is not None and reach > MAX_REACH_FRACTION * min(cell.size):
        # Beyond this fraction of the smallest edge the nearest image is not unique: look only as
        # far ahead as pairs within that distance can reach the cutoff.
        reach = MAX_REACH_FRACTION * min(cell.size)
        horizon = max(0.0, (reach - base) / (2 * wmax + g * reach))
    i, j, d, gap = lubrication_pairs(x, bodies, radii, reach - base + cutoff, cell, shear)
    if not len(i):
        return float(horizon)
    rate = v[i] - v[j] - ((x[i] - x[j]) - d) @ G.T        # d(r_i - r_j')/dt
    R = radii[i] + radii[j] + cutoff
    # |d + s rate| = R: A s^2 + 2 B s + C = 0. Outside (C > 0) the first root ahead is the
    # entry, inside the second one is the exit.
    A = np.einsum("pk,pk->p", rate, rate)
    B = np.einsum("pk,pk->p", d, rate)
    C = np.einsum("pk,pk->p", d, d) - R * R
    disc = B * B - A * C
    real = (A > 0) & (disc >= 0)
    A, B, C, root = A[real], B[real], C[real], np.sqrt(disc[real])
    with np.errstate(divide="ignore", invalid="ignore"):
        # the roots (-B -+ root) / A, each in the form without cancellation
        first = np.where(B < 0, C / (root - B), (-B - root) / A)
        second = np.where(B > 0, -C / (B + root), (root - B) / A)
    s = np.where(C > 0, np.where((first > 0) & (B < 0), first, np.inf), np.where(second > 0, second, np.inf))
    out = s.min() if len(s) else np.inf
    return float(min(out, horizon))


def cutoff_substep(crossing, remaining, dt):
    """The length of the next sub-step with ``resolve_cutoff`` (see :class:`Interactions`):
    the rest of the step if no crossing comes first, else up to ``CROSSING_MARGIN`` dt before the
    crossing, or (within 2 margins of it) that margin past it."""
    margin = CROSSING_MARGIN * dt
    if crossing >= remaining:
        return remaining
    if crossing > 2 * margin:
        return crossing - margin
    return min(remaining, crossing + margin)


def lubrication_matrix(x, bodies, radii, viscosity, interactions: Interactions, cell=None, shear=0.0, gradient=None):
    """(L, g): the 3N x 3N sparse resistance and the 3N vector with F_lub = -L v + g (v flattened
    row-major), written independently of the plugin for the reference engine and the tests.

    g is the squeeze force of the imposed flow across periodic images: the image j' of j moves
    at v_j + G (r_j' - r_j), G the velocity ``gradient``; g = 0 in free space."""
    import scipy.sparse as sp

    x = np.asarray(x, float)
    n = len(x)
    i, j, d, gap = lubrication_pairs(x, bodies, radii, interactions.cutoff, cell, shear)
    g = np.zeros(3 * n)
    if not len(i):
        return sp.csr_matrix((3 * n, 3 * n)), g
    a = 2 * radii[i] * radii[j] / (radii[i] + radii[j])
    shift = 1.0 / interactions.cutoff if interactions.form == "shifted" else 0.0
    c = 3 * np.pi * viscosity * a**2 * (1.0 / np.maximum(gap, interactions.contact_floor) - shift)
    nn = d / np.linalg.norm(d, axis=1)[:, None]
    block = c[:, None, None] * nn[:, :, None] * nn[:, None, :]        # c n n^T per pair
    rows, cols, vals = [], [], []
    k = np.arange(3)
    for p, q, sign in ((i, i, 1.0), (j, j, 1.0), (i, j, -1.0), (j, i, -1.0)):
        rows.append((3 * p[:, None, None] + k[None, :, None]).repeat(3, axis=2).ravel())
        cols.append((3 * q[:, None, None] + k[None, None, :]).repeat(3, axis=1).ravel())
        vals.append(sign * block.ravel())
    L = sp.csr_matrix((np.concatenate(vals), (np.concatenate(rows), np.concatenate(cols))), shape=(3 * n, 3 * n))
    if gradient is not None and cell is not None:
        shift = (x[i] - x[j]) - d                                      # r_j' - r_j
        jump = shift @ np.asarray(gradient, float).T                   # v_j' - v_j
        fi = np.einsum("pab,pb->pa", block, jump)                      # on i: +c n n . jump
        np.add.at(g.reshape(n, 3), i, fi)
        np.add.at(g.reshape(n, 3), j, -fi)
    return L, g


def contact_statistics(x, bodies, radii, interactions: Interactions, cell=None, shear=0.0):
    """(number of pairs of different particles with gap < contact_gap, smallest gap within the
    cutoff or +inf) for the positions x."""
    i, j, d, gap = lubrication_pairs(x, bodies, radii, interactions.cutoff, cell, shear)
    if not len(gap):
        return 0, np.inf
    return int(np.count_nonzero(gap < interactions.contact_gap)), float(gap.min())
