"""``pixelpath calibrate drive``: drive the excitation manoeuvre on a real (or lab) robot, record
what the camera saw joined with what was commanded, and calibrate from it.

The manoeuvre (:func:`pixelpath.calibration.excitation_manoeuvre`, sized by ``free_radius_m``
around wherever the robot stands) is a :class:`~pixelpath.runtime.tasks.CommandSchedule` in the
loop of :func:`pixelpath.sim.calibration_run.excitation_loop` — the same loop the simulator's
calibration drive uses — driven by :func:`pixelpath.runtime.run` with the live ports: the camera
and the tracker (:class:`~pixelpath.live.sensing.LiveSource`) and the robot's link. The
supervisor acts as in any run (limits, lost robot, stalled camera, link failure: zero), and every
way out sends zero. Each step's measurement (NaN when the marker was not seen) and the command sent
are the rows of a :class:`~pixelpath.calibration.MotionTrack` (written as ``track.csv`` too, the
format of ``pixelpath calibrate motion``), and :func:`~pixelpath.calibration.calibrate_motion`
estimates the image model from it.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from pixelpath._types import FloatArray
from pixelpath.calibration import Calibration, MotionTrack, calibrate_motion, excitation_manoeuvre
from pixelpath.errors import CalibrationError
from pixelpath.geometry.homography import Homography
from pixelpath.geometry.image_model import ImageModel

__all__ = ["DriveResult", "drive_excitation", "nominal_model"]


@dataclass(frozen=True, slots=True)
class DriveResult:
    """The recorded drive and the calibration computed from it."""

    track: MotionTrack
    calibration: Calibration
    steps: int
    frames: int


def nominal_model(image_size_px: tuple[int, int], px_per_m: float) -> ImageModel:
    """A rough image model (a nadir camera of ``px_per_m``) for the loop's observer while the
    real one is being measured; only the tracker's gating uses the observer during the drive."""
    w, h = image_size_px
    cu, cv = (w - 1) / 2.0, (h - 1) / 2.0
    g = Homography(np.array([[px_per_m, 0.0, cu], [0.0, -px_per_m, cv], [0.0, 0.0, 1.0]]))
    return ImageModel.from_ground_to_image(g, (cu, cv))


def drive_excitation(
    *,
    robot: Any,
    camera: Any,
    source_factory: Any,
    actuator: Any,
    model: ImageModel,
    image_size_px: tuple[int, int],
    rate_hz: float,
    free_radius_m: float,
    duration_s: float,
    supervisor: Any,
    on_step: Any = None,
) -> DriveResult:
    """Drive ``robot`` (a ``[[robots]]`` entry) through the excitation manoeuvre and calibrate.

    ``source_factory(clock)`` builds the measurement source on the drive's frame clock.

    Raises
    ------
    CalibrationError
        The robot was never seen, or the track does not determine the parameters.
    """
    from pixelpath.runtime import run
    from pixelpath.runtime.clocks import FrameClock
    from pixelpath.runtime.tasks import TickTimes
    from pixelpath.sim.calibration_run import excitation_loop

    man = excitation_manoeuvre(
        free_radius_m=free_radius_m,
        max_speed_mps=robot.max_speed_mps,
        max_turn_radps=robot.max_turn_radps,
        max_accel_mps2=robot.max_accel_mps2,
        duration_s=duration_s,
        rate_hz=rate_hz,
    )
    w, h = image_size_px
    centre = np.array([(w - 1) / 2.0, (h - 1) / 2.0])
    loop = excitation_loop(
        man,
        model,
        robot,
        1.0 / rate_hz,
        centre,
        name=robot.name,
        lost_after_s=supervisor.lost_after_s,
        frame_timeout_s=supervisor.frame_timeout_s,
    )
    clock = FrameClock(camera, deadline_s=1.5 / rate_hz)
    times = TickTimes(clock)
    schedule = loop.safety
    assert schedule is not None
    schedule.now = times  # type: ignore[attr-defined]
    source = source_factory(clock)
    t: list[float] = []
    pos: list[FloatArray] = []
    cmd: list[FloatArray] = []

    def collect(out: Any) -> None:
        if clock.frame is not None:
            t.append(out.t_s)
            pos.append(out.measured_px[0].copy())
            cmd.append(out.values[0, :2].copy())
        if on_step is not None:
            on_step(out)

    run(loop, source, actuator, times, until=lambda _: schedule.done(), on_step=collect)  # type: ignore[attr-defined]
    if not t:
        raise CalibrationError("calibrate drive: no camera frame arrived during the drive")
    c = np.array(cmd)
    track = MotionTrack(np.array(t), np.array(pos), c[:, 0], c[:, 1])
    if not np.isfinite(track.position_px[:, 0]).any():
        raise CalibrationError(
            f"calibrate drive: marker {robot.marker_id} of {robot.name} was never seen"
        )
    cal = calibrate_motion(track, center_px=centre, image_size_px=image_size_px)
    return DriveResult(track, cal, len(t), clock.frame_ticks)
