"""``python -m pixelpath``: the same as the ``pixelpath`` command."""

import sys

from pixelpath.cli import main

sys.exit(main())
