"""Controllers: the image-space flatness controller and the baselines it is compared with."""

from pixelpath.control.flatness import ControlOutput, FlatnessController, ProbeConfig, flat_pd
from pixelpath.control.gains import Gains, RobotLimits
from pixelpath.control.saturation import saturate

__all__ = [
    "ControlOutput",
    "FlatnessController",
    "Gains",
    "ProbeConfig",
    "RobotLimits",
    "flat_pd",
    "saturate",
]
