"""``python -m console``: same as ``era-console``."""

import sys

from console.cli import main

sys.exit(main())
