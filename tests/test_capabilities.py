"""The capability table is the one place that refuses combinations: a walk over every
combination of its axes checks that each refused one is refused by FibreSimulation with the
table's own message, and that each offered one builds and steps (on the platforms this machine
has: the NumPy engine, Reference and CPU in the fast suite; OpenCL, whose every combination
compiles its own kernels, in the slow one). The README shows the same table."""

import itertools
from pathlib import Path

import numpy as np
import openmm as mm
import pytest

from openmm_fibre import capabilities
from openmm_fibre.capabilities import AXES, Combination, check, combination_of, markdown_table, refusals
from openmm_fibre.engines.simulation import FibreSimulation
from openmm_fibre.errors import CapabilityError, InputError
from openmm_fibre.flows.cell import PeriodicCell
from openmm_fibre.flows.field import FlowField
from openmm_fibre.flows.fieldflow import FieldFlow
from openmm_fibre.flows.linear import PlanarExtension, SimpleShear
from openmm_fibre.interactions.pairs import Interactions
from openmm_fibre.particles.builders import BUILDERS

AVAILABLE = {mm.Platform.getPlatform(i).getName() for i in range(mm.Platform.getNumPlatforms())}


def _shear_field():
    """Simple shear v = (y, 0) on a square of +-1 (linear elements represent it exactly)."""
    import skfem

    m = skfem.MeshTri.init_tensor(np.linspace(-1, 1, 5), np.linspace(-1, 1, 5))
    return FlowField(m.p.T, m.t.T, np.column_stack([m.p[1], 0 * m.p[0]]), name="shear")


_FIELD = []


def _field_flow():
    if not _FIELD:  # tabulating the field takes a few seconds: once
        _FIELD.append(FieldFlow(_shear_field(), scale=40.0))
    return _FIELD[0]


FLOWS = {"shear": lambda: SimpleShear(1.0), "linear": lambda: PlanarExtension(1.0), "field": _field_flow}


def _rods():
    # Chains with subunits 3a apart: the wake is stable for them (touching subunits are not).
    rod = BUILDERS["chain"](n=3, spacing=3.0, E=50.0, mass=0.05)
    return [rod.centred_at([0.0, -4.0, 0.0]), rod.centred_at([0.0, 4.0, 0.0])]


def _walk():
    """Every meaningful combination: split steps and a solver choice only with lubrication."""
    names = list(AXES)
    for values in itertools.product(*AXES.values()):
        c = Combination(**dict(zip(names, values)))
        if (c.resolve_cutoff or c.solver != "auto") and not c.lubrication:
            continue
        if c.engine == "reference" and c.platform != "Reference":
            continue  # the NumPy engine has no platforms: walk it once
        if c.integrator == "compiled" and (c.engine != "openmm" or c.platform == "CPU"):
            continue  # no integrator choice on the NumPy engines; CPU runs the Reference kernel (threaded)
        yield c


def _build(c: Combination):
    interactions = None
    if c.lubrication or c.wake:
        interactions = Interactions(lubrication=c.lubrication, wake=c.wake, cutoff=1.0,
                                    resolve_cutoff=c.resolve_cutoff, solver=c.solver)
    cell = PeriodicCell((30.0, 30.0, 30.0)) if c.cell else None
    from openmm_fibre.chain.engine import ChainMethod

    return FibreSimulation(_rods(), FLOWS[c.flow](), 1.0, 1e-4, {"euler": "overdamped"}.get(c.scheme, c.scheme),
                           engine=c.engine, platform=c.platform if c.engine == "openmm" else "auto",
                           interactions=interactions, cell=cell, check_stability=False,
                           method=ChainMethod() if c.method == "chain" else None,
                           integrator=c.integrator if c.engine == "openmm" else "auto")


COMBINATIONS = list(_walk())


def test_the_walk_covers_every_rule_and_offered_combinations():
    assert {r.name for c in REFUSED for r in refusals(c)} == {r.name for r in capabilities.RULES}
    assert len(REFUSED) < len(COMBINATIONS)


REFUSED = [c for c in COMBINATIONS if refusals(c)]
# In the fast suite on OpenCL: the wake alone (it once set a lubrication-only global and failed).
FAST_OPENCL = {Combination(platform="OpenCL", wake=True)}
OFFERED = [pytest.param(c, id="-".join(str(v) for v in vars(c).values()),
                        marks=[pytest.mark.slow] if c.platform == "OpenCL" and c.engine == "openmm"
                        and c not in FAST_OPENCL else [])
           for c in COMBINATIONS if not refusals(c)]


def test_every_refused_combination_is_refused_with_the_tables_message():
    for c in REFUSED:
        with pytest.raises(CapabilityError) as e:
            _build(c)
        assert str(e.value) == refusals(c)[0].message(), c


@pytest.mark.parametrize("c", OFFERED)
def test_every_offered_combination_builds_and_steps(c):
    if c.engine == "openmm" and c.platform not in AVAILABLE:
        # Offered, but not on this machine: refused as unavailable, never by the table.
        with pytest.raises(InputError, match="not available here"):
            _build(c)
        return
    sim = _build(c)
    x0 = sim.state()[0]
    sim.step(2)
    x, _ = sim.state()
    assert np.all(np.isfinite(x)) and not np.array_equal(x, x0)
    assert sim.combination == c.replace(platform=c.platform if c.engine == "openmm" else None)


def test_refusal_names_the_key_the_rule_and_the_reason():
    c = Combination(scheme="exponential", wake=True)
    with pytest.raises(CapabilityError, match=r"^\[interactions\] wake: the Oseen wake runs with the overdamped"):
        check(c)
    assert "wake-needs-overdamped" in refusals(c)[0].message()


def test_integrators_and_the_numpy_engine_refuse_through_the_table():
    """The lower layers quote the same rule when called directly."""
    from openmm_fibre.engines.openmm.integrators import InertialStokesIntegrator
    from openmm_fibre.engines.reference.engine import ReferenceEngine
    from openmm_fibre.particles.species import combine

    inter = Interactions(lubrication=True, cutoff=1.0)
    rule = refusals(Combination(scheme="trapezoidal", lubrication=True))[0]
    with pytest.raises(CapabilityError) as e:
        InertialStokesIntegrator(1e-3, SimpleShear(), 1.0, np.ones(6), scheme="trapezoidal", interactions=inter)
    assert str(e.value) == rule.message()
    with pytest.raises(CapabilityError) as e:
        ReferenceEngine(combine(_rods()), SimpleShear(), 1.0, 1e-3, "trapezoidal", inter)
    assert str(e.value) == rule.message()


def test_combination_of_reads_the_objects():
    inter = Interactions(lubrication=True, wake=True, cutoff=1.0, resolve_cutoff=True)
    c = combination_of(engine="openmm", scheme="overdamped", flow=PlanarExtension(), interactions=inter,
                       cell=None, platform="auto")
    assert c == Combination(engine="openmm", platform=None, scheme="euler", flow="linear", lubrication=True,
                            wake=True, resolve_cutoff=True)
    assert combination_of(engine="reference", scheme="heun", flow=FLOWS["field"](), platform="CPU").flow == "field"


def test_the_readme_shows_the_table():
    readme = (Path(__file__).resolve().parents[1] / "README.md").read_text()
    assert markdown_table() in readme


def test_the_command_prints_the_table(capsys):
    from openmm_fibre.cli import main

    assert main(["capabilities"]) == 0
    assert capsys.readouterr().out.strip() == markdown_table()


def test_a_scenario_is_refused_through_the_table_with_its_file_and_key():
    from openmm_fibre.scenario import ScenarioError, parse_scenario

    text = ('[fluid]\nviscosity = 1.0\n[flow]\nkind = "shear"\nrate = 1.0\n[integrator]\nkind = "inertial"\n'
            'scheme = "trapezoidal"\nsubunit_mass = 0.1\ndt = 1e-4\nstrain = 1.0\n[output]\ninterval = 0.1\n'
            '[interactions]\nlubrication = true\n[[particles]]\nspecies = "chain"\nn = 2\n')
    rule = refusals(Combination(scheme="trapezoidal", lubrication=True))[0]
    with pytest.raises(ScenarioError) as e:
        parse_scenario(text, source="s.toml")
    assert str(e.value) == f"s.toml: {rule.message()}"
