"""Controllers: the image-space flatness controller and the baselines it is compared with."""

from pixelpath.control.base import ControllerBase, ControlOutput, ProbeConfig
from pixelpath.control.baselines import (
    LqrController,
    PurePursuitController,
    RearWheelController,
    StanleyController,
)
from pixelpath.control.flatness import FlatnessController, flat_pd
from pixelpath.control.gains import Gains, RobotLimits
from pixelpath.control.safety import SafetyConfig, SafetyFilter, SafetyResult
from pixelpath.control.saturation import saturate

__all__ = [
    "ControlOutput",
    "ControllerBase",
    "FlatnessController",
    "Gains",
    "LqrController",
    "ProbeConfig",
    "PurePursuitController",
    "RearWheelController",
    "RobotLimits",
    "SafetyConfig",
    "SafetyFilter",
    "SafetyResult",
    "StanleyController",
    "flat_pd",
    "saturate",
]
