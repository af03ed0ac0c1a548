"""Compiled OpenMM plugin of openmm-fibre (built by ``pip install``): forces OpenMM's custom
forces cannot express because they depend on velocities, the compiled Stokes integrator
(``FibreStokesIntegrator``) and the chain method's fibre-level step (``FibreChainIntegrator``).

Importing it loads the kernel libraries into OpenMM: Reference and CPU always, OpenCL where
the OpenCL platform exists, CUDA where the plugin was built against OpenMM's CUDA platform. :data:`LOADED` and :data:`FAILED` say which.
"""

import os

import openmm  # noqa: F401  (OpenMM's libraries must be loaded first)

_here = os.path.dirname(os.path.abspath(__file__))
LOADED = []
FAILED = {}
for _name in ("libFibrePluginReference.so", "libFibrePluginOpenCL.so", "libFibrePluginCUDA.so"):
    _path = os.path.join(_here, _name)
    if not os.path.exists(_path):
        FAILED[_name] = "not built"
        continue
    try:
        openmm.Platform.loadPluginLibrary(_path)
        LOADED.append(_name)
    except Exception as _error:  # an OpenCL or CUDA library without its driver on this machine
        FAILED[_name] = str(_error)

from .fibre import FibreChainIntegrator, FibreLubricationForce, FibreStokesIntegrator, FibreWakeForce  # noqa: E402

__all__ = ["FibreChainIntegrator", "FibreLubricationForce", "FibreStokesIntegrator", "FibreWakeForce", "LOADED", "FAILED"]
