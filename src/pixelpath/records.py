"""The small immutable records that flow around the control loop, defined once.

Each field broadcasts over leading axes (robots), so the same record carries one robot or a thousand.
These sit on the hot path, so their arrays are not copied: treat them as read-only values.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

__all__ = ["Command", "FlatReference", "FlatState", "Measurement"]

FloatArray = NDArray[np.float64]


@dataclass(frozen=True, slots=True)
class Measurement:
    """Image positions of robots captured at ``t_s`` (NaN rows: no detection).

    position_px : (..., 2)
    """

    t_s: float
    position_px: FloatArray


@dataclass(frozen=True, slots=True)
class FlatState:
    """The estimated flat state: image position and velocity of each robot's axle centre.

    position_px : (..., 2); velocity_px_s : (..., 2)
    """

    position_px: FloatArray
    velocity_px_s: FloatArray


@dataclass(frozen=True, slots=True)
class FlatReference:
    """The desired image point and its first two time derivatives at one instant.

    position_px, velocity_px_s, accel_px_s2 : (..., 2)
    """

    position_px: FloatArray
    velocity_px_s: FloatArray
    accel_px_s2: FloatArray


@dataclass(frozen=True, slots=True)
class Command:
    """Forward speed and turn rate to hold until the next update.

    speed_mps, turn_radps : (...)
    """

    speed_mps: FloatArray
    turn_radps: FloatArray

    @classmethod
    def zeros(cls, shape: tuple[int, ...] = ()) -> Command:
        return cls(np.zeros(shape), np.zeros(shape))
