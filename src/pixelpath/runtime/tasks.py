"""What a robot is asked to do: follow a timed image curve, or drive a waypoint path and stop.

A task is a small immutable value; the loop turns it into a reference generator when the robot
starts it (:func:`make_reference`). Tasks are given at construction (scenarios, live configs) or sent
while the loop runs (the operator console) through :meth:`pixelpath.runtime.Loop.set_task`.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from typing import Any, Literal

import numpy as np
from numpy.typing import ArrayLike, NDArray

from pixelpath._types import FloatArray
from pixelpath.control.gains import RobotLimits
from pixelpath.errors import ConfigError
from pixelpath.geometry.image_model import ImageModel
from pixelpath.path.follow import PathFollower, Timing
from pixelpath.path.quadratic import QuadraticPath
from pixelpath.path.references import TimedReference
from pixelpath.path.timing import SpeedProfile
from pixelpath.records import Command

__all__ = [
    "CommandSchedule",
    "CurveTask",
    "PathTask",
    "Task",
    "TickTimes",
    "make_follower",
    "speed_profile",
]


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
    arrive_px : float, optional
        With a safety filter in the loop: a robot that comes to rest farther than this from the
        goal (the filter pushed it aside) drives a new straight path from where it is to the goal,
        at most :data:`REAPPROACHES` times (docs/safety.md §6). None: it stops where it is.
    """

    path: QuadraticPath
    speed_px_s: float | Literal["max"] = 30.0
    timing: Timing = "arc_length"
    decel_px_s2: float = 20.0
    arrive_px: float | None = None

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
        if self.arrive_px is not None and not (
            isinstance(self.arrive_px, (int, float))
            and math.isfinite(self.arrive_px)
            and self.arrive_px > 0
        ):
            raise ConfigError(
                f"task.arrive_px: must be a finite number > 0 or None, got {self.arrive_px!r}"
            )

    def reapproach(self, position_px: tuple[float, float]) -> PathTask | None:
        """The straight path from ``position_px`` to the goal, with this task's settings; None
        when the robot is within ``arrive_px`` of the goal, or ``arrive_px`` is None."""
        goal = self.path.waypoints_px[-1]
        gap = math.hypot(position_px[0] - goal[0], position_px[1] - goal[1])
        if self.arrive_px is None or not gap > self.arrive_px:
            return None
        path = QuadraticPath.from_waypoints([position_px, (float(goal[0]), float(goal[1]))])
        return PathTask(path, self.speed_px_s, self.timing, self.decel_px_s2, self.arrive_px)

    @property
    def goal_px(self) -> tuple[float, float]:
        """The last waypoint [px]."""
        u, v = self.path.waypoints_px[-1]
        return float(u), float(v)


Task = CurveTask | PathTask

#: How many times a robot pushed off its goal drives a new path to it (:attr:`PathTask.arrive_px`).
REAPPROACHES = 5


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
        # a profile that never drops below the cruise changes no frame: leave it out (exactly the
        # same frames, without its lookup per step)
        profile=None if profile is None or profile.min_speed_px_s >= cruise else profile,
    )


@dataclass(frozen=True, slots=True)
class _Scheduled:
    command: Command
    intervened: NDArray[np.bool_]
    infeasible: NDArray[np.bool_]


class CommandSchedule:
    """Open-loop commands for one robot of a loop: the calibration's excitation manoeuvre.

    A :class:`~pixelpath.runtime.CommandFilter` (the loop's filter slot, between the controllers
    and the supervisor): while the robot is moving it replaces that robot's controller command by
    the scheduled one, chosen by the loop time since the schedule's first step (so a dropped frame
    does not stretch the manoeuvre). The supervisor still acts after it: the limits, the watchdogs,
    the stops and the link failures hold as for any task. Give the robot a task (any: it only puts
    the robot in ``running``) and drive the loop with :func:`pixelpath.runtime.run`, stopping when
    :meth:`done`.

    Parameters
    ----------
    robot_index : int
        The robot's row in the loop.
    t_s, speed_mps, turn_radps : array_like, shape (K,)
        Row times from 0 [s] and the commands held from row k to row k + 1 (a
        :class:`~pixelpath.calibration.Manoeuvre`'s).
    now : callable
        The loop time of the step being computed (e.g. a :class:`TickTimes` wrapped around the
        clock).

    Examples
    --------
    >>> sched = CommandSchedule(0, [0.0, 0.1, 0.2], [0.1, 0.2, 0.0], [0.0, 0.5, 0.0], now=lambda: 5.0)
    >>> out = sched.filter(None, None, None, Command(np.zeros(1), np.zeros(1)), active=np.ones(1, bool))
    >>> out.command.speed_mps.tolist(), sched.t0_s, sched.row(5.15), sched.done()
    ([0.1], 5.0, 1, False)
    """

    def __init__(
        self,
        robot_index: int,
        t_s: ArrayLike,
        speed_mps: ArrayLike,
        turn_radps: ArrayLike,
        *,
        now: Callable[[], float],
    ) -> None:
        self.robot_index = int(robot_index)
        self.t_s = np.asarray(t_s, dtype=np.float64)
        self.speed_mps = np.asarray(speed_mps, dtype=np.float64)
        self.turn_radps = np.asarray(turn_radps, dtype=np.float64)
        if not (self.t_s.ndim == 1 and self.t_s.shape == self.speed_mps.shape):
            raise ConfigError("schedule: t_s, speed_mps and turn_radps must have one shape (K,)")
        if self.t_s.size == 0 or not np.all(np.diff(self.t_s) > 0):
            raise ConfigError("schedule: t_s must be non-empty and strictly increasing")
        self.now = now
        self.t0_s: float | None = None
        self.last_row = -1

    def row(self, t_s: float) -> int:
        """The schedule row in force at loop time ``t_s`` (K when the schedule is over)."""
        if self.t0_s is None:
            return 0
        k = int(np.searchsorted(self.t_s, t_s - self.t0_s + 1e-9, side="right")) - 1
        if t_s - self.t0_s > self.t_s[-1]:
            return int(self.t_s.size)
        return max(k, 0)

    def done(self, *_: object) -> bool:
        """The whole schedule has been commanded (its last row is the stop)."""
        return self.last_row >= self.t_s.size - 1

    def filter(
        self,
        position_px: FloatArray,
        velocity_px_s: FloatArray,
        prev_speed_mps: FloatArray,
        nominal: Command,
        *,
        active: NDArray[np.bool_],
    ) -> _Scheduled:
        i = self.robot_index
        speed = np.array(nominal.speed_mps, dtype=np.float64, copy=True)
        turn = np.array(nominal.turn_radps, dtype=np.float64, copy=True)
        if bool(active[i]):
            t = float(self.now())
            if self.t0_s is None:
                self.t0_s = t
            k = self.row(t)
            if k >= self.t_s.size - 1:
                speed[i], turn[i] = 0.0, 0.0
                self.last_row = self.t_s.size - 1
            else:
                speed[i], turn[i] = self.speed_mps[k], self.turn_radps[k]
                self.last_row = k
        changed = np.zeros(speed.shape, dtype=bool)
        changed[i] = True
        return _Scheduled(Command(speed, turn), changed, np.zeros(speed.shape, dtype=bool))


class TickTimes:
    """A clock that remembers the time it yielded last (for :class:`CommandSchedule`'s ``now``)."""

    def __init__(self, clock: Any) -> None:
        self.clock = clock
        self.t_s = math.nan

    def ticks(self) -> Iterator[float]:
        for t in self.clock.ticks():
            self.t_s = t
            yield t

    def __call__(self) -> float:
        return self.t_s
