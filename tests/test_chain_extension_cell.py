"""The chain method in extension in a periodic cell that deforms with the flow (spec A21).

Checks against results that do not come from the engine: a Bravais lattice carried by a linear
flow looks the same from every origin (shift invariance, which fails if the images' velocity
jump K s or the re-entry velocity were wrong); a fibre whose beads all move with the fluid feels
no drag (an exact limit); the strain at which the cell gets too thin, in closed form; the
capability table and the scenario's refusals."""

import numpy as np
import pytest

from openmm_fibre.chain.engine import ChainEngine, ChainMethod
from openmm_fibre.chain.geometry import ChainFibre, fibres_from_species
from openmm_fibre.errors import CellError, ScenarioError
from openmm_fibre.flows.cell import PeriodicCell
from openmm_fibre.flows.linear import PlanarExtension, SimpleShear, UniaxialExtension, flow_from_gradient
from openmm_fibre.interactions.pairs import Interactions
from openmm_fibre.particles.builders import BUILDERS
from openmm_fibre.particles.suspension import random_suspension
from openmm_fibre.scenario import parse_scenario

SIDE = 33.8
CELL = PeriodicCell((SIDE,) * 3)


def _suspension(nf, seed):
    ps = random_suspension(BUILDERS["chain"](n=16), (SIDE,) * 3, count=nf, seed=seed, margin=0.1)
    return fibres_from_species(ps, 16.9, None, None)


@pytest.mark.parametrize("flow", [UniaxialExtension(1.0), PlanarExtension(1.0)], ids=["uniaxial", "planar"])
def test_deforming_cell_suspension_is_invariant_under_a_shift(flow):
    """Symmetry: a lattice carried by a linear flow has no special origin, so moving every fibre
    by c (wrapped) changes where pairs cross the boundaries and nothing else. NF 16, lubrication,
    the hard core and the wake, 150 steps (strain 1.5, the cell 16 a across in uniaxial): the
    orientations agree to round-off. Measured: 1.8e-13 (uniaxial), 1.3e-13 (planar); with the
    Lees-Edwards jump in place of the images' K s the runs parted by 1.2 (250 steps), without the
    affine correction of the flow over the step (a drag K^3 dt^2 x / 12 growing with x) by 3e-6
    within 25 steps."""
    fibres, com, frames = _suspension(16, 2)
    runs = []
    for c in ([0.0, 0.0, 0.0], [SIDE / 3, SIDE / 2, SIDE / 5]):
        e = ChainEngine(fibres, (com + c) % SIDE, frames, flow, 1.0, 0.01, ChainMethod(),
                        Interactions(lubrication=True, wake=True), CELL)
        e.step(150)
        runs.append((e.orientations, e.lubrication_statistics()))
    assert runs[0][1]["contact_events"] > 20 and runs[0][1]["hard_core_moves"] > 0
    assert np.abs(runs[1][0] - runs[0][0]).max() < 1e-10
    assert runs[1][1] == runs[0][1]


def _compiled(*args):
    pytest.importorskip("openmm_fibre_plugin")
    from openmm_fibre.chain.compiled import CompiledChainEngine

    return CompiledChainEngine(*args)


@pytest.mark.parametrize("flow, wake, window", [(UniaxialExtension(1.0), True, np.inf),
                                                (PlanarExtension(-1.0), False, np.inf),
                                                (UniaxialExtension(1.0), True, 20.0)],
                         ids=["uniaxial-wake", "planar-compression", "uniaxial-fixed-window"])
def test_engines_agree_in_the_deforming_cell(flow, wake, window):
    """A second engine: the compiled step (a port) against the NumPy engine, NF 16 with
    lubrication, the hard core and (where asked) the wake, whose default window follows the
    cell's edges; 150 steps, with re-entries through every face. Measured: positions 2e-12 (3e-14
    without the wake), the fluid's forces 4e-10."""
    fibres, com, frames = _suspension(16, 3)
    args = (fibres, com, frames, flow, 1.0, 0.01, ChainMethod(),
            Interactions(lubrication=True, wake=wake, wake_window=window), CELL)
    a, b = ChainEngine(*args), _compiled(*args)
    for _ in range(3):
        a.step(50)
        b.step(50)
        xa, xb = a.state()[0], b.state()[0]
        assert np.abs(xa - xb).max() < 1e-10 * np.abs(xa).max()
    assert a.lubrication_statistics()["contact_events"] == b.lubrication_statistics()["contact_events"] > 0
    assert np.allclose(a.lattice()[0].size, b.lattice()[0].size, rtol=1e-14)
    assert np.abs(a.fluid_forces() - b.fluid_forces()).max() < 1e-8 * np.abs(a.fluid_forces()).max()


def test_deforming_cell_keeps_every_fibre_inside_and_stops_at_its_strain_limit():
    """The cell's edges are L exp(K_ii gamma) (volume kept: the gradient is traceless); every
    centre stays inside after re-entry; the limit for lubrication's reach 2a + 0.2 a in uniaxial
    extension is 2 ln(0.4 L / 2.2) = 3.631 in closed form, and stepping past it is refused by
    name, with the state before the refused step kept."""
    fibres, com, frames = _suspension(5, 1)
    e = ChainEngine(fibres, com, frames, UniaxialExtension(1.0), 1.0, 0.05, ChainMethod(),
                    Interactions(lubrication=True), CELL)
    assert e.strain_limit == pytest.approx(2 * np.log(0.4 * SIDE / 2.2), rel=1e-14)
    e.step(70)   # strain 3.5
    cell, shear = e.lattice()
    assert shear == 0.0
    assert np.allclose(cell.size, SIDE * np.exp(np.array([1.0, -0.5, -0.5]) * 3.5), rtol=1e-12)
    assert np.prod(cell.size) == pytest.approx(SIDE ** 3, rel=1e-12)
    assert np.all((e.com >= 0) & (e.com < np.asarray(cell.size)))
    box = e.box_vectors()
    assert np.allclose(box, np.diag(cell.size))
    with pytest.raises(CellError, match="runs to strain 3.631"):
        e.step(5)
    # refused before the step moved anything, and so on the compiled engine
    assert e.strain == pytest.approx(3.6) and np.all(np.isfinite(e.state()[0]))
    c = _compiled(fibres, com, frames, UniaxialExtension(1.0), 1.0, 0.05, ChainMethod(), Interactions(lubrication=True),
                  CELL)
    with pytest.raises(CellError, match="runs to strain 3.631"):
        c.step(80)
    assert c.strain == pytest.approx(3.6)
    assert np.abs(c.state()[0] - e.state()[0]).max() < 1e-9 * np.abs(e.state()[0]).max()


@pytest.mark.parametrize("engine", ["numpy", "openmm"])
def test_a_fibre_carried_by_the_flow_feels_no_drag_far_from_the_origin(engine):
    """Exact limit: a straight fibre along z in planar extension diag(1, -1, 0) is not stretched
    or turned, so each bead moves with the fluid and the drag of the fluid on it is zero, at any
    distance from the origin. With the flow taken at the step's midpoint alone the beads at
    x = 300 felt 6 pi 300 dt^2 / 12 = 5e-3 (relative to zeta K x, 3e-6); now round-off."""
    fibre = ChainFibre()
    args = ([fibre], np.array([[300.0, 40.0, 5.0]]), np.array([[0.0, 0.0, 1.0]]), PlanarExtension(1.0), 1.0, 0.01)
    if engine == "openmm":
        pytest.importorskip("openmm_fibre_plugin")
        from openmm_fibre.chain.compiled import CompiledChainEngine

        e = CompiledChainEngine(*args)
    else:
        e = ChainEngine(*args)
    e.step(20)
    x, v = e.state()
    zeta = 6 * np.pi
    scale = zeta * np.abs(v).max()
    assert scale > 1e3
    assert np.abs(e.fluid_forces()).max() < 1e-11 * scale


def test_the_scenario_refuses_what_the_deforming_cell_cannot_hold():
    scenario = """
[fluid]
viscosity = 1.0
[flow]
kind = "uniaxial_extension"
[integrator]
kind = "overdamped"
dt = 0.01
strain = {strain}
[method]
kind = "chain"
[engine]
name = "{engine}"
[cell]
size = [33.8, 33.8, 33.8]
[interactions]
lubrication = true
[suspension]
species = "chain"
n = 16
count = 5
seed = 1
"""
    for engine in ("reference", "openmm"):
        assert parse_scenario(scenario.format(strain=3.5, engine=engine)).cell is not None
    with pytest.raises(ScenarioError, match=r"too thin for the lubrication reach 2\.2 at strain 3\.631"):
        parse_scenario(scenario.format(strain=4.0, engine="reference"))
    # the subunit method keeps its Lees-Edwards-only rule
    with pytest.raises(ScenarioError, match="cell-needs-shear"):
        parse_scenario(scenario.format(strain=3.5, engine="reference").replace('kind = "chain"', 'kind = "subunit"')
                       .replace('species = "chain"\nn = 16', 'species = "chain"'))
    # an off-diagonal gradient cannot deform the cell with the flow
    shear_like = flow_from_gradient([[0.0, 1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 0.0]])
    fibres, com, frames = _suspension(2, 1)
    with pytest.raises(Exception, match="diagonal"):
        ChainEngine(fibres, com, frames, shear_like, 1.0, 0.01, ChainMethod(), Interactions(lubrication=True), CELL)
    assert ChainEngine(fibres, com, frames, SimpleShear(), 1.0, 0.01, cell=CELL).strain_limit == np.inf
