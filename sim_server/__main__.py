"""``python -m sim_server``: same as ``era-sim``."""

import sys

from sim_server.cli import main

sys.exit(main())
