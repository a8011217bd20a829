"""What a robot is asked to do: follow a timed image curve, or drive a waypoint path and stop.

A task is a small immutable value; the loop turns it into a reference generator when the robot
starts it (:func:`make_reference`). Tasks are given at construction (scenarios, live configs) or sent
while the loop runs (the operator console) through :meth:`pixelpath.runtime.Loop.set_task`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Literal

import numpy as np

from pixelpath.control.gains import RobotLimits
from pixelpath.errors import ConfigError
from pixelpath.geometry.image_model import ImageModel
from pixelpath.path.follow import PathFollower, Timing
from pixelpath.path.quadratic import QuadraticPath
from pixelpath.path.references import TimedReference
from pixelpath.path.timing import SpeedProfile

__all__ = ["CurveTask", "PathTask", "Task", "make_follower", "speed_profile"]


@dataclass(frozen=True, slots=True)
class CurveTask:
    """Track a time-parameterised image curve forever (until the task is replaced or stopped).

    The curve's time starts at 0 when the robot starts the task (at ``t = 0`` in a scenario).
    """

    reference: TimedReference


@dataclass(frozen=True, slots=True)
class PathTask:
    """Drive along ``path`` at image speed ``speed_px_s`` and stop at its end.

    Attributes
    ----------
    path : QuadraticPath
    speed_px_s : float or "max"
        Cruise image speed along the path [px/s] (the parameter rate with ``timing="parameter"``);
        with arc-length timing the speed drops below it wherever the robot's limits need
        (:mod:`pixelpath.path.timing`), and ``"max"`` drives as fast as the limits allow.
    timing : {"arc_length", "parameter"}
    decel_px_s2 : float
        Image deceleration of the stopping ramp before the goal [px/s²].
    """

    path: QuadraticPath
    speed_px_s: float | Literal["max"] = 30.0
    timing: Timing = "arc_length"
    decel_px_s2: float = 20.0

    def __post_init__(self) -> None:
        if self.speed_px_s == "max":
            if self.timing != "arc_length":
                raise ConfigError("task.speed_px_s: 'max' needs timing = 'arc_length'")
        elif isinstance(self.speed_px_s, str) or not (
            math.isfinite(self.speed_px_s) and self.speed_px_s > 0
        ):
            raise ConfigError(
                f"task.speed_px_s: must be a finite number > 0 or 'max', got {self.speed_px_s!r}"
            )
        if not (math.isfinite(self.decel_px_s2) and self.decel_px_s2 > 0):
            raise ConfigError(
                f"task.decel_px_s2: must be a finite number > 0, got {self.decel_px_s2!r}"
            )

    @property
    def goal_px(self) -> tuple[float, float]:
        """The last waypoint [px]."""
        u, v = self.path.waypoints_px[-1]
        return float(u), float(v)


Task = CurveTask | PathTask


def speed_profile(task: PathTask, model: ImageModel, limits: RobotLimits) -> SpeedProfile | None:
    """The time scaling of ``task`` under ``limits`` (None for parameter timing)."""
    if task.timing != "arc_length":
        return None
    cruise = None if task.speed_px_s == "max" else float(task.speed_px_s)
    return SpeedProfile.from_limits(task.path, model, limits, cruise_px_s=cruise)


def make_follower(
    task: PathTask, model: ImageModel, limits: RobotLimits, dt_s: float
) -> PathFollower:
    """The path follower of ``task``, with its window and end speed from the model and the limits.

    The progress window covers, with a margin of 3x, the farthest the robot can move along the path
    in one period at its top speed where the image scale is smallest; the image speed at the goal is
    twice the controller's speed floor (in px/s there), where the stopping law takes over. With
    arc-length timing the speed follows :func:`speed_profile` (slower wherever the limits need it).
    """
    path = task.path
    profile = speed_profile(task, model, limits)
    cruise = float(task.speed_px_s) if profile is None else profile.cruise_px_s
    grid = path.point(np.linspace(0.0, path.s_max, 401))
    m_per_px = model.speed_scale(grid)
    window = 3.0 * limits.max_speed_mps / float(m_per_px.min()) * dt_s + 2.0
    end_speed = 2.0 * limits.min_speed_mps / float(m_per_px[-1])
    return PathFollower(
        path,
        speed_px_s=cruise,
        dt_s=dt_s,
        window_forward_px=window,
        timing=task.timing,
        decel_px_s2=task.decel_px_s2,
        end_speed_px_s=min(end_speed, cruise),
        profile=profile,
    )
