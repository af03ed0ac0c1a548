"""``python3 -m openmm_fibre ...`` is the ``openmm-fibre`` command (works where the entry point is
not on PATH, e.g. under pyenv shims before a rehash)."""

import sys

from openmm_fibre.cli import main

sys.exit(main())
