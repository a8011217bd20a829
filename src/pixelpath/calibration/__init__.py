"""Calibration of the limited parameters: from the robot's own motion, or from ground points.

* :func:`calibrate_motion` -- robust nonlinear least squares on pairwise odometry distances
  (docs/math.md §7), from a :class:`MotionTrack` recorded while driving an :func:`excitation_manoeuvre`;
* :func:`calibrate_points` -- Hartley-normalised DLT from image/ground point pairs (optional RANSAC);
* :func:`speed_map_error` / :func:`predicted_speed_map_error` -- the accuracy measure.

The files (calibration.json, the motion-track and point-pair CSVs) are read and written by
:mod:`pixelpath.io`; this package does no I/O. The method, the choices and measured accuracy are in docs/calibration.md.
"""

from pixelpath.calibration.excitation import Manoeuvre, excitation_manoeuvre, free_radius_m
from pixelpath.calibration.motion import MotionTrack, calibrate_motion, dead_reckon
from pixelpath.calibration.points import calibrate_points, dlt_homography
from pixelpath.calibration.result import (
    WORK_AREA_FRACTION,
    Calibration,
    SpeedMapError,
    predicted_speed_map_error,
    speed_map_error,
    speed_map_grid,
)

__all__ = [
    "WORK_AREA_FRACTION",
    "Calibration",
    "Manoeuvre",
    "MotionTrack",
    "SpeedMapError",
    "calibrate_motion",
    "calibrate_points",
    "dead_reckon",
    "dlt_homography",
    "excitation_manoeuvre",
    "free_radius_m",
    "predicted_speed_map_error",
    "speed_map_error",
    "speed_map_grid",
]
