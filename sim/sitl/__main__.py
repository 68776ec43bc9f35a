"""``python -m sim.sitl``: the SITL's own command line (sim.sitl.cli)."""

import sys

from sim.sitl.cli import main

sys.exit(main())
