"""The NumPy reference engine, written independently of the OpenMM one (:mod:`.engine`)."""
