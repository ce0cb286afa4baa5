"""``python -m ros2_bridge``: same as ``era-ros2``."""

import sys

from ros2_bridge.cli import main

sys.exit(main())
