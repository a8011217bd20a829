"""Controllers: the image-space flatness controller and the baselines it is compared with."""

from pixelpath.control.base import ControllerBase, ControlOutput, ProbeConfig
from pixelpath.control.baselines import PurePursuitController, StanleyController
from pixelpath.control.flatness import FlatnessController, flat_pd
from pixelpath.control.gains import Gains, RobotLimits
from pixelpath.control.saturation import saturate

__all__ = [
    "ControlOutput",
    "ControllerBase",
    "FlatnessController",
    "Gains",
    "ProbeConfig",
    "PurePursuitController",
    "RobotLimits",
    "StanleyController",
    "flat_pd",
    "saturate",
]
