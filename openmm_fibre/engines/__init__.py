"""How subunits move: the engines that integrate the equations of motion.

:mod:`.simulation` (``FibreSimulation``) drives one engine: the OpenMM engine (:mod:`.openmm`:
System, forces, CustomIntegrators) or the NumPy reference engine (:mod:`.reference`), which share
no force or integrator code. :mod:`.stability` gives the largest stable time step."""
