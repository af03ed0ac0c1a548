"""Fig. 3.17 in the chain method: the Hinch thread (E = G = 0) in shear, consistent joint mode.
Checks: inextensible connectors (exact by construction, to 1e-12), and the thesis's description
of the figure (R6): the S straightens and aligns with the flow by strain ~6 while it keeps turning
(finite a_r)."""

import numpy as np

from openmm_fibre.chain.engine import ChainMethod
from openmm_fibre.engines.simulation import FibreSimulation
from openmm_fibre.flows.linear import SimpleShear
from openmm_fibre.particles.builders import BUILDERS


def test_hinch_thread_straightens_and_aligns_with_the_flow():
    sp = BUILDERS["chain"](n=16, shape="sine")
    sim = FibreSimulation([sp], SimpleShear(), 1.0, 0.02, engine="reference", method=ChainMethod(E=0.0, G=0.0))
    x0 = sim.state()[0]
    chord0 = np.linalg.norm(x0[-1] - x0[0])
    sim.step(300)
    x = sim.state()[0]
    assert np.abs(np.linalg.norm(np.diff(x, axis=0), axis=1) - 2.0).max() < 1e-12
    d = x[-1] - x[0]
    assert np.linalg.norm(d) > 0.99 * 30.0 > chord0 * 1.1          # straightened (contour length 30)
    P = d / np.linalg.norm(d)
    assert abs(P[0]) > 0.97 and abs(P[1]) > 0.05                    # near the flow, still turning
    assert np.allclose(x.mean(axis=0)[1:], x0.mean(axis=0)[1:], atol=1e-9)   # the centre moves with the flow


def test_thesis_mode_refuses_zero_stiffness_by_name():
    import pytest

    from openmm_fibre.errors import ParameterError

    sp = BUILDERS["chain"](n=16, shape="sine")
    with pytest.raises(ParameterError, match="mode = \"consistent\""):
        FibreSimulation([sp], SimpleShear(), 1.0, 0.02, engine="reference",
                        method=ChainMethod(mode="thesis", E=0.0, G=0.0))
