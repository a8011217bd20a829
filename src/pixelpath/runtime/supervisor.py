"""The supervisor: the last line of defence between the controllers and any actuator.

It sees every robot's final command, estimated state and measurement time, and guarantees, whatever
the controllers (or the safety filter) did:

* **finite commands** — a NaN or infinite value in a command, a state or a measurement gives that
  robot a zero command and a *latched* fault with its reason, cleared only by :meth:`reset`;
* **limits** — speed in ``[0, max_speed]``, ``|turn| <= max_turn`` and ``|speed change| <=
  max_accel * dt`` on the final command (a clamp, counted per robot). Zero is always allowed: a stop
  is never delayed by the acceleration limit;
* **watchdogs** — no measurement of a robot for longer than ``lost_after_s`` gives that robot zero in
  the same step (within one camera period); no frame at all for longer than ``frame_timeout_s``
  gives every robot zero. Both clear by themselves when measurements (frames) come back; the robot
  then restarts from rest;
* **frame overdue** — with ``frame_overdue_s`` set (the live system: one camera period plus a
  jitter margin), a step that finds no frame for that long (the clock's frame-less tick when the
  next frame is overdue) gives every robot zero in that step, not latched: the first frame that
  comes back clears it;
* **emergency stop** — latched, every robot zero at once, cleared only by :meth:`reset`.

Each change of condition is a :class:`~pixelpath.records.SupervisorEvent`. The supervisor is plain
arithmetic on arrays: the same code runs in the simulator, on a recording and live.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from pixelpath._kernels import ckernel
from pixelpath._types import BoolArray, FloatArray
from pixelpath.control.gains import RobotLimits
from pixelpath.errors import ConfigError
from pixelpath.records import EventKind, RobotId, SupervisorEvent

__all__ = ["Supervisor", "SupervisorConfig", "SupervisorVerdict"]


@dataclass(frozen=True, slots=True)
class SupervisorConfig:
    """Watchdog timeouts.

    Attributes
    ----------
    lost_after_s : float
        A robot with no measurement for longer than this is stopped [s] (default 0.2).
    frame_timeout_s : float
        With no frame at all for longer than this, every robot is stopped [s] (default 0.5).
    frame_overdue_s : float or None
        A step with no frame for this long (to 1 µs: the clock's rounding) holds every robot at
        zero until the next frame, without latching [s]; None (the default, the simulator's)
        leaves frame-less steps to ``frame_timeout_s``. The live system sets one camera period
        plus ``[supervisor] overdue_margin_s`` and its clock ticks frame-less at that moment.
    """

    lost_after_s: float = 0.2
    frame_timeout_s: float = 0.5
    frame_overdue_s: float | None = None

    def __post_init__(self) -> None:
        for name in ("lost_after_s", "frame_timeout_s", "frame_overdue_s"):
            value = getattr(self, name)
            if value is None and name == "frame_overdue_s":
                continue
            if not (isinstance(value, int | float) and 0.0 < value <= 60.0):
                raise ConfigError(f"supervisor.{name}: must be in (0, 60] s, got {value!r}")


@dataclass(frozen=True, slots=True)
class SupervisorVerdict:
    """What :meth:`Supervisor.check` decided for one step (arrays of shape (R,)).

    speed_mps, turn_radps : the commands to send; clamped : a limit changed the command;
    halted : the robot was given zero by the supervisor (fault, watchdog or emergency stop).
    """

    speed_mps: FloatArray
    turn_radps: FloatArray
    clamped: BoolArray
    halted: BoolArray


#: A frame-less step this much before ``frame_overdue_s`` counts as overdue: the clock ticks at the
#: deadline and the loop's times are differences of monotonic readings (rounding, not jitter) [s].
_OVERDUE_TOL_S = 1e-6


def _limit_arrays(limits: list[RobotLimits]) -> tuple[FloatArray, FloatArray, FloatArray]:
    return (
        np.array([lim.max_speed_mps for lim in limits], dtype=np.float64),
        np.array([lim.max_turn_radps for lim in limits], dtype=np.float64),
        np.array([lim.max_accel_mps2 for lim in limits], dtype=np.float64),
    )


class Supervisor:
    """Per-robot latched faults, watchdogs, an emergency stop and the final clamp.

    Parameters
    ----------
    robots : sequence of RobotId
        The robots, in the loop's order.
    limits : sequence of RobotLimits
        Each robot's actuator limits.
    config : SupervisorConfig
    dt_s : float
        The control period [s] (for the acceleration limit).

    Examples
    --------
    >>> import numpy as np
    >>> from pixelpath.control import RobotLimits
    >>> sup = Supervisor(["ada"], [RobotLimits(max_speed_mps=0.5)], SupervisorConfig(), 1 / 30)
    >>> v = sup.check(0.0, np.array([float("nan")]), np.array([0.0]))  # garbage in
    >>> v.speed_mps.tolist(), v.halted.tolist(), sup.fault[0]
    ([0.0], [True], 'command (nan, 0.0) m/s, rad/s')
    >>> sup.check(0.1, np.array([0.03]), np.array([0.0])).speed_mps.tolist()  # latched
    [0.0]
    >>> sup.reset(0.2)
    >>> sup.check(0.2, np.array([5.0]), np.array([0.0])).speed_mps.round(4).tolist()  # clamped
    [0.0333]
    """

    def __init__(
        self,
        robots: list[RobotId],
        limits: list[RobotLimits],
        config: SupervisorConfig,
        dt_s: float,
    ) -> None:
        if len(robots) != len(limits):
            raise ConfigError(f"supervisor: {len(robots)} robots but {len(limits)} limit sets")
        if not (math.isfinite(dt_s) and dt_s > 0.0):
            raise ConfigError(f"supervisor: dt_s must be a finite number > 0, got {dt_s!r}")
        self.robots = list(robots)
        self.config = config
        self.dt_s = float(dt_s)
        self.max_speed_mps, self.max_turn_radps, self.max_accel_mps2 = _limit_arrays(list(limits))
        n = len(self.robots)
        self.fault: list[str | None] = [None] * n  # latched reason per robot
        self._faulted = np.zeros(n, dtype=bool)  # fault[i] is not None, as an array
        self.emergency = False
        self.lost = np.zeros(n, dtype=bool)
        self.stalled = False
        self.overdue = False  # the next frame is overdue (frame_overdue_s): every robot zero
        self._overdue_at_s = config.frame_overdue_s
        if self._overdue_at_s is not None:
            self._overdue_at_s -= _OVERDUE_TOL_S
        self.applied_speed_mps: FloatArray = np.zeros(n)
        self.clamp_count = np.zeros(n, dtype=np.int64)
        for limit in (self.max_speed_mps, self.max_turn_radps, self.max_accel_mps2):
            limit.setflags(write=False)  # fixed: the bounds below are derived from them once
        self._accel_step = self.max_accel_mps2 * self.dt_s  # the largest speed change a step
        self._min_turn = -self.max_turn_radps
        # the first robot's limits as floats, for the one-robot methods
        self._one = (
            float(self.max_accel_mps2[0]) * self.dt_s,
            float(self.max_speed_mps[0]),
            float(self.max_turn_radps[0]),
        )
        self.halt_count = np.zeros(n, dtype=np.int64)
        self.events: list[SupervisorEvent] = []
        self._ck = ckernel()  # the compiled clamp (pixelpath._kernels), or None

    # ------------------------------------------------------------------ latched conditions
    def record(self, t_s: float, robot: RobotId | None, kind: EventKind, reason: str) -> None:
        """Add an event (the loop records task changes and arrivals through here too)."""
        self.events.append(SupervisorEvent(float(t_s), robot, kind, reason))

    def latch(self, t_s: float, index: int, kind: EventKind, reason: str) -> None:
        """Fault robot ``index`` (kept until :meth:`reset`); the first reason is kept."""
        if self.fault[index] is None:
            self.fault[index] = reason
            self._faulted[index] = True
            self.record(t_s, self.robots[index], kind, reason)

    def emergency_stop(self, t_s: float, reason: str = "emergency stop") -> None:
        """Every robot zero, now and until :meth:`reset`."""
        if not self.emergency:
            self.emergency = True
            self.record(t_s, None, "emergency_stop", reason)

    def reset(self, t_s: float, index: int | None = None) -> None:
        """Clear the latched fault of one robot, or of every robot and the emergency stop."""
        if index is None:
            cleared = self.emergency or any(f is not None for f in self.fault)
            self.emergency = False
            self.fault = [None] * len(self.robots)
            self._faulted[:] = False
            if cleared:
                self.record(t_s, None, "reset", "faults and emergency stop cleared")
        elif self.fault[index] is not None:
            self.fault[index] = None
            self._faulted[index] = False
            self.record(t_s, self.robots[index], "reset", "fault cleared")

    def blocked(self) -> BoolArray:
        """Robots that must be at zero now: faulted, lost, stalled, frame overdue, emergency."""
        if self.stalled or self.emergency or self.overdue:
            return np.ones(len(self.robots), dtype=bool)
        return self._faulted | self.lost

    # ------------------------------------------------------------------ watchdogs
    def watch(
        self,
        t_s: float,
        since_measurement_s: FloatArray,
        since_frame_s: float,
        expected: BoolArray,
    ) -> None:
        """Update the watchdogs at loop time ``t_s``.

        ``since_measurement_s`` (R,) is the time since each robot's last measurement (inf if never);
        ``expected`` (R,) says which robots should be seen (a robot that has never been seen and has
        no task is not lost); ``since_frame_s`` is the time since the last frame.
        """
        cfg = self.config
        self._watch_frames(t_s, since_frame_s)
        lost = expected & ~(since_measurement_s <= cfg.lost_after_s)
        for i in np.flatnonzero(lost & ~self.lost):
            gap = since_measurement_s[i]
            what = "never seen" if not math.isfinite(gap) else f"not seen for {gap:.2f} s"
            self.record(t_s, self.robots[i], "lost", what)
        for i in np.flatnonzero(~lost & self.lost):
            self.record(t_s, self.robots[i], "reacquired", "seen again")
        self.lost = lost

    def _watch_frames(self, t_s: float, since_frame_s: float) -> None:
        """The frame watchdogs: overdue (not latched) and stalled; one ``resumed`` ends both."""
        stalled = not (since_frame_s <= self.config.frame_timeout_s)
        od = self._overdue_at_s
        overdue = od is not None and not (since_frame_s < od)  # NaN/inf: overdue
        if overdue and not self.overdue:
            due = (od or 0.0) + _OVERDUE_TOL_S
            self.record(
                t_s,
                None,
                "frame_overdue",
                f"no camera frame for {since_frame_s * 1e3:.0f} ms "
                f"(due within {due * 1e3:.0f} ms): every robot held at zero",
            )
        if stalled and not self.stalled:
            self.record(t_s, None, "stalled", f"no camera frame for {since_frame_s:.2f} s")
        elif (self.stalled and not stalled) or (self.overdue and not overdue and not stalled):
            self.record(t_s, None, "resumed", "camera frames are back")
        self.stalled = stalled
        self.overdue = overdue

    # ------------------------------------------------------------------ the final check
    def check(self, t_s: float, speed_mps: FloatArray, turn_radps: FloatArray) -> SupervisorVerdict:
        """Limit, and where needed zero, the final commands ``(R,)`` of this step.

        A non-finite command latches a fault. The result is finite and inside every limit by
        construction: NaN never survives a comparison here because every test is written so that
        NaN fails it.
        """
        speed = np.asarray(speed_mps, dtype=np.float64)
        turn = np.asarray(turn_radps, dtype=np.float64)
        n = len(self.robots)
        ck = self._ck
        if ck is not None and speed.shape == (n,) and turn.shape == (n,):
            return self._check_c(ck, t_s, speed, turn)
        bad = ~(np.isfinite(speed) & np.isfinite(turn))
        if bad.any():
            for i in np.flatnonzero(bad):
                self.latch(
                    t_s,
                    int(i),
                    "nonfinite_command",
                    f"command ({float(speed[i])!r:.24}, {float(turn[i])!r:.24}) m/s, rad/s",
                )
        halted = self.blocked() | bad
        prev = self.applied_speed_mps
        step = self._accel_step
        lo = np.maximum(prev - step, 0.0)
        hi = np.minimum(prev + step, self.max_speed_mps)
        # NaN-proof clamps: where() picks the bound whenever the comparison is not True
        s = np.where(speed >= lo, speed, lo)
        s = np.where(s <= hi, s, hi)
        w = np.where(turn >= self._min_turn, turn, self._min_turn)
        w = np.where(w <= self.max_turn_radps, w, self.max_turn_radps)
        stop = (speed == 0.0) & (turn == 0.0)  # a stop is always allowed at once
        s = np.where(stop, 0.0, s)
        clamped = ~halted & ~stop & ((s != speed) | (w != turn))
        if halted.any():
            s = np.where(halted, 0.0, s)
            w = np.where(halted, 0.0, w)
        self.clamp_count += clamped
        self.halt_count += halted
        self.applied_speed_mps = s
        return SupervisorVerdict(s, w, clamped, halted)

    def _check_c(
        self, ck: Any, t_s: float, speed: FloatArray, turn: FloatArray
    ) -> SupervisorVerdict:
        """:meth:`check` by the compiled kernel: the same comparisons, robot by robot."""
        n = len(self.robots)
        speed, turn = np.ascontiguousarray(speed), np.ascontiguousarray(turn)
        if not (self.clamp_count.flags.c_contiguous and self.halt_count.flags.c_contiguous):
            self.clamp_count = np.ascontiguousarray(self.clamp_count)
            self.halt_count = np.ascontiguousarray(self.halt_count)
        s, w = np.empty(n), np.empty(n)
        clamped, halted = np.empty(n, dtype=bool), np.empty(n, dtype=bool)
        blocked = np.ascontiguousarray(self.blocked(), dtype=bool)  # before the latches below
        n_bad = ck.sup_check(speed, turn, np.ascontiguousarray(self.applied_speed_mps, dtype=np.float64),
                             self._accel_step, self.max_speed_mps, self.max_turn_radps, blocked, s,
                             w, clamped, halted, self.clamp_count, self.halt_count)  # fmt: skip
        if n_bad:
            for i in np.flatnonzero(~(np.isfinite(speed) & np.isfinite(turn))):
                self.latch(
                    t_s,
                    int(i),
                    "nonfinite_command",
                    f"command ({float(speed[i])!r:.24}, {float(turn[i])!r:.24}) m/s, rad/s",
                )
        self.applied_speed_mps = s
        return SupervisorVerdict(s, w, clamped, halted)

    # ------------------------------------------------------------------ one robot, on floats
    def watch1(
        self, t_s: float, since_measurement_s: float, since_frame_s: float, expected: bool
    ) -> bool:
        """:meth:`watch` for a supervisor of one robot, on floats; returns :meth:`blocked`'s value."""
        cfg = self.config
        stalled = not (since_frame_s <= cfg.frame_timeout_s)
        od = self._overdue_at_s
        if stalled != self.stalled or (od is not None and (not since_frame_s < od) != self.overdue):
            self._watch_frames(t_s, since_frame_s)
        lost = expected and not (since_measurement_s <= cfg.lost_after_s)
        if lost != self.lost.item(0):
            if lost:
                gap = since_measurement_s
                what = "never seen" if not math.isfinite(gap) else f"not seen for {gap:.2f} s"
                self.record(t_s, self.robots[0], "lost", what)
            else:
                self.record(t_s, self.robots[0], "reacquired", "seen again")
            self.lost[0] = lost
        return self.fault[0] is not None or lost or self.stalled or self.overdue or self.emergency

    def check1(
        self, t_s: float, speed_mps: float, turn_radps: float
    ) -> tuple[float, float, bool, bool]:
        """:meth:`check` for a supervisor of one robot, on floats: ``(speed, turn, clamped,
        halted)``, the same decisions by the same comparisons."""
        bad = not (math.isfinite(speed_mps) and math.isfinite(turn_radps))
        if bad:
            self.latch(
                t_s,
                0,
                "nonfinite_command",
                f"command ({float(speed_mps)!r:.24}, {float(turn_radps)!r:.24}) m/s, rad/s",
            )
        halted = bad or self.fault[0] is not None or self.lost.item(0) or self.stalled
        halted = halted or self.emergency or self.overdue
        prev = self.applied_speed_mps.item(0)
        step, vmax, wmax = self._one
        lo = prev - step
        lo = lo if lo > 0.0 else 0.0
        hi = prev + step
        hi = hi if hi < vmax else vmax
        sp = speed_mps if speed_mps >= lo else lo
        sp = sp if sp <= hi else hi
        w = turn_radps if turn_radps >= -wmax else -wmax
        w = w if w <= wmax else wmax
        stop = speed_mps == 0.0 and turn_radps == 0.0
        if stop:
            sp = 0.0
        clamped = not halted and not stop and (sp != speed_mps or w != turn_radps)
        if halted:
            sp = w = 0.0
            self.halt_count[0] += 1
        elif clamped:
            self.clamp_count[0] += 1
        self.applied_speed_mps[0] = sp
        return sp, w, clamped, halted

    def take_events(self) -> list[SupervisorEvent]:
        """The events since the last call (and forget them)."""
        out, self.events = self.events, []
        return out
