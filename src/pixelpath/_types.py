"""The array type aliases used across pixelpath, defined once.

Arrays are float64 with the coordinate on the last axis (points ``(..., 2)``, poses ``(..., 3)``);
these aliases only say the dtype, the docstrings say the shape.
"""

from __future__ import annotations

from typing import TypeAlias

import numpy as np
from numpy.typing import NDArray

__all__ = ["BoolArray", "FloatArray", "ImageArray", "IntArray"]

FloatArray: TypeAlias = NDArray[np.float64]
BoolArray: TypeAlias = NDArray[np.bool_]
IntArray: TypeAlias = NDArray[np.intp]
ImageArray: TypeAlias = NDArray[np.uint8]
