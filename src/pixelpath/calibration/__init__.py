"""Calibration of the limited parameters: from the robot's own motion, or from ground points.

* :func:`calibrate_motion` -- robust nonlinear least squares on pairwise odometry distances
  (MATH.md §7), from a :class:`MotionTrack` recorded while driving an :func:`excitation_manoeuvre`;
* :func:`calibrate_points` -- Hartley-normalised DLT from image/ground point pairs (optional RANSAC);
* :func:`read_calibration` / :func:`write_calibration` -- the calibration.json file;
* :func:`read_motion_track`, :func:`write_motion_track`, :func:`read_point_pairs`,
  :func:`write_point_pairs` -- the CSV inputs;
* :func:`speed_map_error` / :func:`predicted_speed_map_error` -- the accuracy measure.

The method, the choices and measured accuracy are in docs/calibration.md.
"""

from pixelpath.calibration.excitation import Manoeuvre, excitation_manoeuvre, free_radius_m
from pixelpath.calibration.io import (
    FORMAT_VERSION,
    calibration_from_dict,
    calibration_to_dict,
    read_calibration,
    read_motion_track,
    read_point_pairs,
    write_calibration,
    write_motion_track,
    write_point_pairs,
)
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
    "FORMAT_VERSION",
    "WORK_AREA_FRACTION",
    "Calibration",
    "Manoeuvre",
    "MotionTrack",
    "SpeedMapError",
    "calibrate_motion",
    "calibrate_points",
    "calibration_from_dict",
    "calibration_to_dict",
    "dead_reckon",
    "dlt_homography",
    "excitation_manoeuvre",
    "free_radius_m",
    "predicted_speed_map_error",
    "read_calibration",
    "read_motion_track",
    "read_point_pairs",
    "speed_map_error",
    "speed_map_grid",
    "write_calibration",
    "write_motion_track",
    "write_point_pairs",
]
