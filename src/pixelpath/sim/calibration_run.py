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
    Manoeuvre,
    MotionTrack,
    SpeedMapError,
    calibrate_motion,
    excitation_manoeuvre,
    free_radius_m,
    speed_map_error,
)
from pixelpath.control import RobotLimits
from pixelpath.errors import CalibrationError
from pixelpath.geometry.camera import in_image
from pixelpath.geometry.image_model import ImageModel
from pixelpath.path.references import CircleReference
from pixelpath.records import LoopOutput, Measurement, RobotId
from pixelpath.runtime import ControllerSpec, CurveTask, Loop, RobotSpec, SupervisorConfig, run
from pixelpath.runtime.clocks import ReplayClock
from pixelpath.runtime.tasks import CommandSchedule, TickTimes
from pixelpath.scenario import Scenario
from pixelpath.sim.dynamics import step_unicycle

if TYPE_CHECKING:
    from pixelpath.sim.vision_sensing import Sensor

__all__ = ["ExcitationRun", "calibrate_in_sim", "calibration_metrics", "excitation_loop"]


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
    noise = 1.0 + cal_cfg.speed_noise * np.asarray(rng.standard_normal(n), dtype=np.float64)
    world = _ExcitationWorld(sensor, to_image, size, pose, dt, noise, rng)
    loop = excitation_loop(man, exact, rob, dt, start_px)
    assert loop.safety is not None  # the schedule
    times = TickTimes(ReplayClock(man.t_s.tolist()))
    loop.safety.now = times  # type: ignore[attr-defined]  # the schedule reads the tick time
    run(loop, world, world, times)
    poses = np.array(world.poses)
    measured = np.array(world.measured)
    speeds = np.array(world.speeds)
    turns = np.array(world.turns)
    track = MotionTrack(man.t_s, measured, speeds, turns)
    cal = calibrate_motion(track, center_px=scenario.image_center_px, image_size_px=size)
    return ExcitationRun(track, poses, cal)


def excitation_loop(
    man: Manoeuvre,
    model: ImageModel,
    rob: Any,
    dt_s: float,
    start_px: FloatArray,
    *,
    name: RobotId = "robot",
    lost_after_s: float = 60.0,
    frame_timeout_s: float = 60.0,
) -> Loop:
    """The loop that drives the excitation manoeuvre: one robot ``"robot"`` with a placeholder
    task (it only makes the robot ``running``) whose commands the manoeuvre's
    :class:`~pixelpath.runtime.tasks.CommandSchedule` replaces; the supervisor's limits still act.
    Its watchdogs are relaxed by default (the simulator's dropouts do not stop a calibration
    drive); a live drive passes the config's. ``rob`` has ``max_speed_mps``, ``max_turn_radps``
    and ``max_accel_mps2``; set ``loop.safety.now`` to the tick time before running it."""
    limits = RobotLimits(rob.max_speed_mps, rob.max_turn_radps, rob.max_accel_mps2)
    hold = CurveTask(CircleReference((float(start_px[0]), float(start_px[1])), 60.0, radius_px=1.0))
    schedule = CommandSchedule(0, man.t_s, man.speed_mps, man.turn_radps, now=lambda: math.nan)
    return Loop(
        [RobotSpec(name, limits, ControllerSpec(), hold)],
        model,
        dt_s=dt_s,
        supervisor=SupervisorConfig(lost_after_s=lost_after_s, frame_timeout_s=frame_timeout_s),
        safety=schedule,
        batched=True,
    )


class _ExcitationWorld:
    """The simulated robot and camera of a calibration drive (the loop's source and actuator):
    measured as the camera sees it, moved by each command with the odometry's relative noise."""

    def __init__(
        self,
        sensor: Sensor,
        to_image: Any,
        size: tuple[int, int],
        pose: FloatArray,
        dt_s: float,
        noise: FloatArray,
        rng: np.random.Generator,
    ) -> None:
        self.sensor = sensor
        self.to_image = to_image
        self.size = size
        self.pose = pose
        self.dt_s = dt_s
        self.noise = noise
        self.rng = rng
        self.poses: list[FloatArray] = []
        self.measured: list[FloatArray] = []
        self.speeds: list[float] = []
        self.turns: list[float] = []

    def read(self, t_s: float, predicted_px: FloatArray) -> list[Measurement]:
        pose = self.pose
        self.poses.append(pose)
        if not bool(in_image(self.to_image.apply(pose[:2]), *self.size)):
            raise CalibrationError(
                f"calibration: the excitation manoeuvre left the image at t = {t_s:.1f} s; "
                "set calibration.free_radius_m smaller"
            )
        m = np.asarray(self.sensor.measure(t_s, pose, self.rng), dtype=np.float64)
        self.measured.append(m)
        return [Measurement(t_s, "robot", m)] if bool(np.all(np.isfinite(m))) else []

    def send(self, output: LoopOutput) -> None:
        k = len(self.speeds)
        speed, turn = float(output.values[0, 0]), float(output.values[0, 1])
        self.speeds.append(speed)
        self.turns.append(turn)
        self.pose = step_unicycle(self.pose, speed * float(self.noise[k]), turn, self.dt_s)

    def stop_all(self) -> None:
        """A simulated robot stops when the drive stops."""

    def failures(self) -> list[tuple[RobotId, str]]:
        return []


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
