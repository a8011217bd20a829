"""The small immutable records that flow around the control loop, defined once.

Each field broadcasts over leading axes (robots), so the same record carries one robot or a thousand.
The flat state, reference and command sit on the hot path, so their arrays are not copied: treat them
as read-only values. A :class:`Measurement` (one robot's detection) is copied and made read-only.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TYPE_CHECKING, Literal

import numpy as np
from numpy.typing import NDArray

from pixelpath._types import FloatArray
from pixelpath.errors import ConfigError

if TYPE_CHECKING:
    from pixelpath.runtime.tasks import Task

__all__ = [
    "EVENT_KINDS",
    "Command",
    "EventKind",
    "FlatReference",
    "FlatState",
    "LoopOutput",
    "Measurement",
    "MeasurementBatch",
    "OperatorCall",
    "OperatorKind",
    "RobotId",
    "RobotState",
    "SupervisorEvent",
]


RobotId = int | str


@dataclass(frozen=True, slots=True)
class Measurement:
    """One robot's marker seen in one frame (what the tracker hands the observer).

    Attributes
    ----------
    t_s : float
        Time of the frame [s].
    robot : int or str
        The robot the marker belongs to.
    position_px : ndarray, shape (2,)
        Image of the marker centre [px] (in the reference image when stabilised); read-only copy.
    heading_img_rad : float
        ``atan2(dv, du)`` of the robot's forward axis at that point in the image [rad]; NaN when
        the sensor does not measure it (the analytic camera).
    camera : str or None
        The camera of a network whose image ``position_px`` is in (``docs/math.md`` §9); None: the
        loop's only camera (or, in a network, the camera currently controlling the robot).

    A measurement is what a sensor claims it saw: the loop's supervisor, not this record, decides
    what a non-finite value means (a broken sensor: that robot is stopped and faulted).

    Examples
    --------
    >>> m = Measurement(1.5, "ada", [640.0, 360.0])
    >>> m.position_px.tolist(), m.position_px.flags.writeable
    ([640.0, 360.0], False)
    """

    t_s: float
    robot: RobotId
    position_px: FloatArray
    heading_img_rad: float = math.nan
    camera: str | None = None

    def __post_init__(self) -> None:
        p = np.array(self.position_px, dtype=np.float64, copy=True)
        if p.shape != (2,):
            raise ConfigError(f"measurement.position_px must have shape (2,), got {p.shape}")
        p.flags.writeable = False
        object.__setattr__(self, "position_px", p)
        object.__setattr__(self, "t_s", float(self.t_s))
        object.__setattr__(self, "heading_img_rad", float(self.heading_img_rad))


@dataclass(frozen=True, slots=True)
class MeasurementBatch:
    """Many robots' measurements of one frame at once (a simulator or a tracker of many robots).

    Attributes
    ----------
    t_s : float
        Capture time of the frame [s].
    robots : tuple
        The robot of each row.
    position_px : ndarray, shape (M, 2)
        Image positions [px]; a row with NaN is a broken measurement (the supervisor faults that
        robot), not a missing one: leave missing robots out.
    """

    t_s: float
    robots: tuple[RobotId, ...]
    position_px: FloatArray

    def __post_init__(self) -> None:
        p = np.asarray(self.position_px, dtype=np.float64)
        if p.shape != (len(self.robots), 2):
            raise ConfigError(
                f"measurements.position_px: must have shape ({len(self.robots)}, 2), got {p.shape}"
            )
        object.__setattr__(self, "position_px", p)


@dataclass(frozen=True, slots=True)
class FlatState:
    """The estimated flat state: image position and velocity of each robot's axle centre.

    position_px : (..., 2); velocity_px_s : (..., 2)
    """

    position_px: FloatArray
    velocity_px_s: FloatArray


@dataclass(frozen=True, slots=True)
class FlatReference:
    """The desired image point and its first two time derivatives at one instant.

    position_px, velocity_px_s, accel_px_s2 : (..., 2)
    """

    position_px: FloatArray
    velocity_px_s: FloatArray
    accel_px_s2: FloatArray


@dataclass(frozen=True, slots=True)
class Command:
    """Forward speed and turn rate to hold until the next update.

    speed_mps, turn_radps : (...)
    """

    speed_mps: FloatArray
    turn_radps: FloatArray

    @classmethod
    def zeros(cls, shape: tuple[int, ...] = ()) -> Command:
        return cls(np.zeros(shape), np.zeros(shape))


EventKind = Literal[
    "task",
    "started",
    "paused",
    "arrived",
    "lost",
    "reacquired",
    "stalled",
    "frame_overdue",
    "resumed",
    "nonfinite_measurement",
    "nonfinite_state",
    "nonfinite_command",
    "emergency_stop",
    "stopped",
    "reset",
    "link_failed",
    "safety_infeasible",
    "handoff",
]
#: Every :data:`EventKind`, in the order of the literal.
EVENT_KINDS: tuple[str, ...] = EventKind.__args__  # type: ignore[attr-defined]


@dataclass(frozen=True, slots=True)
class SupervisorEvent:
    """Something the loop's supervisor did or saw, for the trace, the metrics, the console and
    recordings.

    Attributes
    ----------
    t_s : float
        Loop time of the step in which it happened [s].
    robot : int or str or None
        The robot concerned; None for an event about every robot (an emergency stop, a stall).
    kind : EventKind
        What happened (``docs/runtime.md`` lists them and what each does to the commands).
    reason : str
        One line for a person.
    """

    t_s: float
    robot: RobotId | None
    kind: EventKind
    reason: str = ""


OperatorKind = Literal[
    "set_task", "go", "pause", "stop", "emergency_stop", "reset", "link_failed"
]  # fmt: skip


@dataclass(frozen=True, slots=True)
class OperatorCall:
    """One call of the loop's operator interface, as the loop applied it (recordings keep it).

    The loop's operator methods (:meth:`pixelpath.runtime.Loop.set_task`, ``go``, ``pause``,
    ``stop``, ``emergency_stop``, ``reset``, and ``link_failed`` from the driver) queue the call;
    the next step applies the queue in order and lists what it applied in
    :attr:`~pixelpath.runtime.Loop.operator_calls`, so a replay that makes the same calls before
    the same step reproduces the run.

    Attributes
    ----------
    kind : OperatorKind
        The method.
    robot : int or str or None
        Its robot argument (None: every robot; always None for ``emergency_stop``).
    task : CurveTask or PathTask or None
        ``set_task``'s task (None: hold still).
    start : bool
        ``set_task``'s ``start``.
    reason : str
        ``stop``'s, ``emergency_stop``'s and ``link_failed``'s reason.
    """

    kind: OperatorKind
    robot: RobotId | None = None
    task: Task | None = None
    start: bool = True
    reason: str = ""


RobotState = Literal[
    "idle",
    "ready",
    "running",
    "braking",
    "arrived",
    "paused",
    "lost",
    "stalled",
    "fault",
    "stopped",
]
"""A robot's state in the loop (``docs/runtime.md``): only ``running`` and ``braking`` move it."""


@dataclass(frozen=True, slots=True)
class LoopOutput:
    """What one step of the loop produced, for every robot (arrays of shape (R, ...)).

    The numbers are kept packed in two arrays (one per dtype) and each field below is a view of
    them, made when it is read: a step builds two arrays, not fifteen.

    Attributes
    ----------
    t_s : float
        Loop time of the step [s].
    robots : tuple
        The robots, in the loop's order (the order of every array).
    state : tuple of RobotState
    events : tuple of SupervisorEvent
        What happened in this step.
    values : ndarray, shape (R, 11)
        Packed: speed, turn, estimate u, v, u_dot, v_dot, reference u, v, measurement u, v,
        progress (read the properties instead).
    flags : ndarray of bool, shape (R, 4)
        Packed: saturated, probing, clamped, halted.

    Properties
    ----------
    command : Command
        The commands to send now, ``(R,)``: finite and within limits.
    estimate : FlatState
        The observer's flat state at ``t_s``, ``(R, 2)``.
    reference_px : ndarray, shape (R, 2)
        The reference point; NaN for a robot without an active task.
    measured_px : ndarray, shape (R, 2)
        The measurement fused in this step; NaN where there was none.
    progress_px : ndarray, shape (R,)
        Arc length travelled along the path; NaN for curves and idle robots.
    saturated, probing, clamped, halted : ndarray of bool, shape (R,)
        A controller limit was active; in the start-up probe; the supervisor clamped the command;
        the supervisor zeroed it (fault, watchdog, stop).
    cameras : tuple of str, or None
        With a camera network: the camera controlling each robot in this step, whose image the
        estimate, reference and measurement are in (``docs/math.md`` §9); None without one.
    """

    t_s: float
    robots: tuple[RobotId, ...]
    state: tuple[RobotState, ...]
    values: FloatArray
    flags: NDArray[np.bool_]
    events: tuple[SupervisorEvent, ...] = ()
    cameras: tuple[str, ...] | None = None

    @property
    def command(self) -> Command:
        v = self.values
        return Command(v[:, 0], v[:, 1])

    @property
    def estimate(self) -> FlatState:
        v = self.values
        return FlatState(v[:, 2:4], v[:, 4:6])

    @property
    def reference_px(self) -> FloatArray:
        return self.values[:, 6:8]

    @property
    def measured_px(self) -> FloatArray:
        return self.values[:, 8:10]

    @property
    def progress_px(self) -> FloatArray:
        return self.values[:, 10]

    @property
    def saturated(self) -> NDArray[np.bool_]:
        return self.flags[:, 0]

    @property
    def probing(self) -> NDArray[np.bool_]:
        return self.flags[:, 1]

    @property
    def clamped(self) -> NDArray[np.bool_]:
        return self.flags[:, 2]

    @property
    def halted(self) -> NDArray[np.bool_]:
        return self.flags[:, 3]

    def index(self, robot: RobotId) -> int:
        """Position of ``robot`` in the arrays."""
        return self.robots.index(robot)
