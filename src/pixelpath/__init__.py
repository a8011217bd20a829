"""pixelpath: plan and control ground robots in the image of an overhead camera.

The core (``geometry``, ``flatness``, ``path``, ``control``, ``estimation``, ``calibration``) is pure,
vectorised numpy with no I/O; simulation, vision, reporting and the CLI sit at the edges.
"""

from __future__ import annotations

__version__ = "0.1.0"

__all__ = ["__version__"]
