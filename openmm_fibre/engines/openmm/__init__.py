"""The OpenMM engine: particles as an OpenMM System (:mod:`.system`, :mod:`.forces`) moved by the
Stokes CustomIntegrators (:mod:`.integrators`)."""
