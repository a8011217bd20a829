"""``python -m pixelpath.cli``."""

import sys

from pixelpath.cli import main

sys.exit(main())
