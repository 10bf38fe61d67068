"""``python -m raess_sim.ur5``."""

import sys

from raess_sim.ur5.cli import main

sys.exit(main())
