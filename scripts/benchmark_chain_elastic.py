"""Cost per step of the chain method's elastic fibres (ChainEngine, no interactions), in ms.

Usage: python3 scripts/benchmark_chain_elastic.py [NF ...]
Prints one line per (NF, mode) and one for rigid fibres: E = 1e9, G = 3.7e8, NE = 16, simple
shear, dt = 0.01, random centres and orientations (seeded). Run it from another checkout (PYTHONPATH)
to time an older version of the engine on the same machine."""

import sys
import time

import numpy as np

from openmm_fibre.chain.engine import ChainEngine, ChainMethod
from openmm_fibre.chain.geometry import ChainFibre
from openmm_fibre.flows.linear import SimpleShear
import openmm_fibre


def engine(nf, mode, elastic=True, seed=0):
    rng = np.random.default_rng(seed)
    P = rng.normal(size=(nf, 3))
    fibre = ChainFibre(E=1e9, G=3.7e8) if elastic else ChainFibre()
    return ChainEngine(fibre, rng.uniform(0, 33.8, size=(nf, 3)), P, SimpleShear(), 1.0, 0.01,
                       ChainMethod(mode=mode))


def ms_per_step(e, budget=2.0, min_steps=3):
    e.step(2)                                    # warm up (caches, first loads)
    n, t0 = 0, time.perf_counter()
    while n < min_steps or time.perf_counter() - t0 < budget:
        e.step()
        n += 1
    return 1e3 * (time.perf_counter() - t0) / n, n


def main(nfs):
    print(f"# {openmm_fibre.__file__}", flush=True)
    for nf in nfs:
        for mode in ("consistent", "thesis"):
            ms, n = ms_per_step(engine(nf, mode))
            print(f"elastic NF={nf:3d} mode={mode:10s} {ms:9.3f} ms/step ({n} steps)", flush=True)
    ms, n = ms_per_step(engine(max(nfs), "consistent", elastic=False))
    print(f"rigid   NF={max(nfs):3d} {'':16s} {ms:9.3f} ms/step ({n} steps)", flush=True)


if __name__ == "__main__":
    main([int(a) for a in sys.argv[1:]] or [1, 16, 46])
