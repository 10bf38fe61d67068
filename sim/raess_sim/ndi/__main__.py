"""``python -m raess_sim.ndi``."""

import sys

from raess_sim.ndi.cli import main

sys.exit(main())
