"""Calibration inside the simulator: drive the excitation manoeuvre, record the track, calibrate.

``[calibration] source = "motion"``: the robot is placed at ``calibration.start_px`` (default: the image
centre, where there is room), drives the open-loop excitation manoeuvre of
:func:`pixelpath.calibration.excitation_manoeuvre` while the simulated camera (with its noise, dropout,
motion and, in rendered mode, the whole vision stack) watches, and :func:`calibrate_motion` estimates
the limited parameters from what the camera saw and what was commanded. The robot's executed speed
differs from the commanded one by white relative noise ``calibration.speed_noise`` per frame (1 % by
default), as odometry would. The task then runs from ``robot.start`` with the estimate.

Only the *size* of the manoeuvre uses the true camera (to keep it in view, as a user would by eye);
the estimate is computed from the track alone.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np

from pixelpath._types import FloatArray
from pixelpath.calibration import (
    Calibration,
    MotionTrack,
    SpeedMapError,
    calibrate_motion,
    excitation_manoeuvre,
    free_radius_m,
    speed_map_error,
)
from pixelpath.errors import CalibrationError
from pixelpath.geometry.camera import in_image
from pixelpath.geometry.image_model import ImageModel
from pixelpath.scenario import Scenario
from pixelpath.sim.dynamics import step_unicycle

if TYPE_CHECKING:
    from pixelpath.sim.vision_sensing import Sensor

__all__ = ["ExcitationRun", "calibrate_in_sim", "calibration_metrics"]


@dataclass(frozen=True, slots=True)
class ExcitationRun:
    """The recorded excitation and the calibration computed from it."""

    track: MotionTrack
    poses: FloatArray  # (K, 3) ground truth
    calibration: Calibration


def calibrate_in_sim(scenario: Scenario, sensor: Sensor, rng: np.random.Generator) -> ExcitationRun:
    """Run the excitation manoeuvre with ``sensor`` and calibrate from it.

    Raises
    ------
    CalibrationError
        When the manoeuvre leaves the view or the data do not determine the parameters.
    """
    cfg = scenario.config
    cal_cfg = cfg.calibration
    rob = cfg.robot
    dt = 1.0 / cfg.sensing.rate_hz
    size = (scenario.width_px, scenario.height_px)
    to_image = scenario.tracked_to_image
    start_px = np.asarray(
        cal_cfg.start_px if cal_cfg.start_px is not None else scenario.image_center_px, dtype=float
    )
    exact = scenario.exact_image_model()
    radius = cal_cfg.free_radius_m
    if radius is None:
        radius = free_radius_m(size, start_px, model=exact)
    if radius <= 0.05:
        raise CalibrationError(
            f"calibration: only {radius:.2f} m of free floor around calibration.start_px "
            f"{start_px.tolist()}; move it away from the image border"
        )
    man = excitation_manoeuvre(
        free_radius_m=radius,
        max_speed_mps=rob.max_speed_mps,
        max_turn_radps=rob.max_turn_radps,
        max_accel_mps2=rob.max_accel_mps2,
        duration_s=cal_cfg.duration_s,
        rate_hz=cfg.sensing.rate_hz,
    )
    start_xy = to_image.inverse.apply(start_px)
    pose = np.array([start_xy[0], start_xy[1], math.radians(rob.heading_deg)])
    n = man.t_s.shape[0]
    poses = np.empty((n, 3))
    measured = np.full((n, 2), np.nan)
    noise = 1.0 + cal_cfg.speed_noise * np.asarray(rng.standard_normal(n), dtype=np.float64)
    for k in range(n):
        poses[k] = pose
        true_px = to_image.apply(pose[:2])
        if not bool(in_image(true_px, *size)):
            raise CalibrationError(
                f"calibration: the excitation manoeuvre left the image at t = {man.t_s[k]:.1f} s; "
                "set calibration.free_radius_m smaller"
            )
        measured[k] = sensor.measure(float(man.t_s[k]), pose, rng)
        pose = step_unicycle(pose, float(man.speed_mps[k] * noise[k]), float(man.turn_radps[k]), dt)
    track = MotionTrack(man.t_s, measured, man.speed_mps, man.turn_radps)
    cal = calibrate_motion(track, center_px=scenario.image_center_px, image_size_px=size)
    return ExcitationRun(track, poses, cal)


def calibration_metrics(
    calibration: Calibration, exact: ImageModel, size: tuple[int, int]
) -> dict[str, Any]:
    """The calibration block of metrics.json: true and predicted speed-map errors."""
    true_err: SpeedMapError = speed_map_error(calibration.model, exact, size)
    return {
        "calibration_speed_error": float(true_err.full_image),
        "calibration_speed_error_work_area": float(true_err.work_area),
        "calibration_predicted_speed_error": float(calibration.speed_map_error.full_image),
        "calibration_method": calibration.method,
    }
