"""The small immutable records that flow around the control loop, defined once.

Each field broadcasts over leading axes (robots), so the same record carries one robot or a thousand.
The flat state, reference and command sit on the hot path, so their arrays are not copied: treat them
as read-only values. A :class:`Measurement` (one robot's detection) is copied and made read-only.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from pixelpath.errors import ConfigError

__all__ = ["Command", "FlatReference", "FlatState", "Measurement", "RobotId"]

FloatArray = NDArray[np.float64]


RobotId = int | str


@dataclass(frozen=True, slots=True)
class Measurement:
    """One robot's marker seen in one frame (what the tracker hands the observer).

    Attributes
    ----------
    t_s : float
        Time of the frame [s].
    robot : int or str
        The robot the marker belongs to.
    position_px : ndarray, shape (2,)
        Image of the marker centre [px] (in the reference image when stabilised); read-only copy.
    heading_img_rad : float
        ``atan2(dv, du)`` of the robot's forward axis at that point in the image [rad].
    """

    t_s: float
    robot: RobotId
    position_px: FloatArray
    heading_img_rad: float

    def __post_init__(self) -> None:
        p = np.array(self.position_px, dtype=np.float64, copy=True)
        if p.shape != (2,):
            raise ConfigError(f"measurement.position_px must have shape (2,), got {p.shape}")
        p.flags.writeable = False
        object.__setattr__(self, "position_px", p)
        object.__setattr__(self, "t_s", float(self.t_s))
        object.__setattr__(self, "heading_img_rad", float(self.heading_img_rad))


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
