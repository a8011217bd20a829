"""The loop's actuator port over robot links: keep-alive, staleness, a repeated stop, failures.

:class:`LinkActuator` implements :class:`pixelpath.runtime.Actuator`. The loop hands it every step's
commands (:meth:`~LinkActuator.send`); a sender thread owns the timing:

* **keep-alive** — each robot's latest command is sent at once when it arrives and re-sent at the
  link's ``rate_hz`` even when unchanged, so a robot-side timeout (diff_drive_controller's 0.5 s, the
  Arduino sketch's) never fires while the loop runs;
* **never stale** — a command the loop has not refreshed for ``stale_after_s`` (the loop stalled,
  the camera stopped) is replaced by zero;
* **a stop that arrives** — :meth:`~LinkActuator.stop_all` sends zero to every robot at once and
  then again at the rate for ``stop_repeat_s``, blocking the caller, so one lost datagram does not
  leave a robot moving;
* **failures** — a link whose ``send`` raises or whose ``healthy()`` turns false is reported by
  :meth:`~LinkActuator.failures` once (the loop latches ``link_failed`` and stops that robot); the
  actuator itself sends that robot only zero from then on.
"""

from __future__ import annotations

import contextlib
import math
import threading
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field

from pixelpath.errors import ConfigError
from pixelpath.links.base import Link, RobotStatus, scalar_command
from pixelpath.records import LoopOutput, RobotId

__all__ = ["LinkActuator", "LinkStats", "LinkTiming"]


@dataclass(frozen=True, slots=True)
class LinkTiming:
    """How often and how long a robot's link is driven.

    Attributes
    ----------
    rate_hz : float
        Keep-alive rate [Hz] (default 20: ten sends per 0.5 s robot-side timeout).
    stale_after_s : float
        A command older than this is replaced by zero [s].
    stop_repeat_s : float
        Zero is repeated at ``rate_hz`` for this long on a stop [s].
    """

    rate_hz: float = 20.0
    stale_after_s: float = 0.25
    stop_repeat_s: float = 0.5

    def __post_init__(self) -> None:
        if not (math.isfinite(self.rate_hz) and 0.1 <= self.rate_hz <= 1000.0):
            raise ConfigError(f"link.rate_hz: must be in [0.1, 1000] Hz, got {self.rate_hz!r}")
        if not (math.isfinite(self.stale_after_s) and self.stale_after_s > 0.0):
            raise ConfigError(f"link.stale_after_s: must be > 0 s, got {self.stale_after_s!r}")
        if not (math.isfinite(self.stop_repeat_s) and self.stop_repeat_s >= 0.0):
            raise ConfigError(f"link.stop_repeat_s: must be >= 0 s, got {self.stop_repeat_s!r}")


@dataclass(slots=True)
class LinkStats:
    """Counters of one robot's link (read with :meth:`LinkActuator.stats`).

    sent : commands sent; errors : sends that raised; last_sent_s : monotonic time of the last
    send (NaN before the first); last_command : the values last sent; failed : the failure reason.
    """

    sent: int = 0
    errors: int = 0
    last_sent_s: float = math.nan
    last_command: tuple[float, float] = (0.0, 0.0)
    failed: str | None = None


@dataclass(slots=True)
class _Channel:
    link: Link
    timing: LinkTiming
    command: tuple[float, float] = (0.0, 0.0)
    set_s: float = -math.inf  # when the loop last gave a command
    next_s: float = 0.0  # when the next keep-alive is due
    dirty: bool = False  # a new command not yet sent
    lock: threading.Lock = field(default_factory=threading.Lock)
    stats: LinkStats = field(default_factory=LinkStats)
    reported: bool = False
    status: RobotStatus | None = None  # the latest state, published by the sender thread


class LinkActuator:
    """The loop's actuator over one :class:`~pixelpath.links.base.Link` per robot.

    Parameters
    ----------
    links : mapping of RobotId to Link
        The robots' links. A robot of the loop without a link is ignored (tracked only).
    timing : LinkTiming or mapping of RobotId to LinkTiming
        One timing for every link, or one per robot (missing robots get the default).
    clock : callable
        Monotonic time [s] (tests may pass their own).
    start : bool
        Start the sender thread now (else on the first :meth:`send`).

    Examples
    --------
    >>> from pixelpath.links.base import FakeLink
    >>> link = FakeLink()
    >>> act = LinkActuator({"ada": link}, LinkTiming(rate_hz=50.0, stop_repeat_s=0.1))
    >>> act.stop_all()  # zero, repeated for 0.1 s at 50 Hz
    >>> len(link.sent) >= 5, {c.speed_mps for c in link.sent}
    (True, {0.0})
    >>> act.close()
    """

    def __init__(
        self,
        links: Mapping[RobotId, Link],
        timing: LinkTiming | Mapping[RobotId, LinkTiming] = LinkTiming(),
        *,
        clock: Callable[[], float] = time.monotonic,
        start: bool = True,
    ) -> None:
        self._clock = clock
        per: Mapping[RobotId, LinkTiming] = (
            {r: timing for r in links} if isinstance(timing, LinkTiming) else timing
        )
        self._channels: dict[RobotId, _Channel] = {
            r: _Channel(link, per.get(r, LinkTiming())) for r, link in links.items()
        }
        self._wake = threading.Condition()
        self._closing = False
        self._failed: list[tuple[RobotId, str]] = []
        self._thread: threading.Thread | None = None
        if start:
            self._start()

    # ------------------------------------------------------------------ the actuator port
    def send(self, output: LoopOutput) -> None:
        """Take this step's commands (and publish each robot's state where its link can)."""
        now = self._clock()
        values = output.values
        for i, robot in enumerate(output.robots):
            ch = self._channels.get(robot)
            if ch is None:
                continue
            v, w = float(values[i, 0]), float(values[i, 1])
            if not (math.isfinite(v) and math.isfinite(w)) or ch.stats.failed is not None:
                v, w = 0.0, 0.0
            status = _status(output, i)
            with self._wake:
                if (v, w) != ch.command:
                    ch.dirty = True
                ch.command = (v, w)
                ch.set_s = now
                ch.status = status
        if self._thread is None:
            self._start()
        with self._wake:
            self._wake.notify()

    def stop_all(self) -> None:
        """Send zero to every robot now, then at each link's rate for its ``stop_repeat_s``.

        Blocks for the longest ``stop_repeat_s``; the links stay open (zero keeps being re-sent
        at the keep-alive rate until :meth:`close`).
        """
        with self._wake:
            for ch in self._channels.values():
                ch.command = (0.0, 0.0)
                ch.set_s = self._clock()
                ch.dirty = False
        start = self._clock()
        deadline = {r: start + ch.timing.stop_repeat_s for r, ch in self._channels.items()}
        due = dict.fromkeys(self._channels, start)
        while due:
            now = self._clock()
            for robot in list(due):
                ch = self._channels[robot]
                if now >= due[robot]:
                    self._transmit(robot, ch, (0.0, 0.0), now)
                    due[robot] = now + 1.0 / ch.timing.rate_hz
                    if due[robot] > deadline[robot]:
                        del due[robot]
            if due:
                time.sleep(max(0.0, min(due.values()) - self._clock()))

    def failures(self) -> Sequence[tuple[RobotId, str]]:
        """Robots whose link failed since the last call (each robot at most once)."""
        self._check_health()
        with self._wake:
            out, self._failed = self._failed, []
        return out

    # ------------------------------------------------------------------ extras
    def stats(self, robot: RobotId) -> LinkStats:
        """A copy of a robot's link counters."""
        s = self._channels[robot].stats
        return LinkStats(s.sent, s.errors, s.last_sent_s, s.last_command, s.failed)

    @property
    def robots(self) -> tuple[RobotId, ...]:
        return tuple(self._channels)

    def close(self) -> None:
        """Stop the sender thread and close every link (call :meth:`stop_all` first)."""
        with self._wake:
            self._closing = True
            self._wake.notify()
        if self._thread is not None:
            self._thread.join(timeout=2.0)
        for ch in self._channels.values():
            with contextlib.suppress(Exception):  # closing must reach every link
                ch.link.close()

    def __enter__(self) -> LinkActuator:
        return self

    def __exit__(self, *exc: object) -> None:
        try:
            self.stop_all()
        finally:
            self.close()

    # ------------------------------------------------------------------ internals
    def _start(self) -> None:
        self._thread = threading.Thread(target=self._sender, name="pixelpath-links", daemon=True)
        self._thread.start()

    def _publish(self, ch: _Channel) -> None:
        with self._wake:
            status, ch.status = ch.status, None
        if status is not None:
            with ch.lock, contextlib.suppress(Exception):  # informative only
                ch.link.publish_state(status)

    def _transmit(
        self, robot: RobotId, ch: _Channel, value: tuple[float, float], now: float
    ) -> None:
        if ch.stats.failed is not None:
            value = (0.0, 0.0)
        with ch.lock:
            try:
                ch.link.send(scalar_command(*value))
            except Exception as exc:  # any failure of a link is that link's failure
                ch.stats.errors += 1
                failure = f"send failed: {type(exc).__name__}: {exc}"[:200]
            else:
                ch.stats.sent += 1
                ch.stats.last_sent_s = self._clock()
                ch.stats.last_command = value
                return
        self._fail(robot, ch, failure)

    def _fail(self, robot: RobotId, ch: _Channel, reason: str) -> None:
        with self._wake:
            if ch.stats.failed is None:
                ch.stats.failed = reason
            if not ch.reported:
                ch.reported = True
                self._failed.append((robot, ch.stats.failed))

    def _check_health(self) -> None:
        for robot, ch in self._channels.items():
            if ch.stats.failed is not None:
                continue
            try:
                ok, reason = ch.link.healthy()
            except Exception as exc:
                ok, reason = False, f"health check failed: {type(exc).__name__}: {exc}"
            if not ok:
                self._fail(robot, ch, reason or "unhealthy")

    def _sender(self) -> None:
        next_health = 0.0
        while True:
            with self._wake:
                if self._closing:
                    return
                now = self._clock()
                todo: list[tuple[RobotId, _Channel, tuple[float, float]]] = []
                for robot, ch in self._channels.items():
                    if ch.dirty or now >= ch.next_s:
                        fresh = now - ch.set_s <= ch.timing.stale_after_s
                        todo.append((robot, ch, ch.command if fresh else (0.0, 0.0)))
                        ch.dirty = False
                        ch.next_s = now + 1.0 / ch.timing.rate_hz
            for robot, ch, value in todo:
                self._transmit(robot, ch, value, now)
            for ch in self._channels.values():  # state after commands: commands go first
                self._publish(ch)
            if now >= next_health:
                self._check_health()
                next_health = now + 0.05
            with self._wake:
                if self._closing:
                    return
                if not any(ch.dirty or ch.status is not None for ch in self._channels.values()):
                    nxt = min((ch.next_s for ch in self._channels.values()), default=now + 0.05)
                    self._wake.wait(timeout=max(0.0, min(nxt, next_health) - self._clock()))


def _status(output: LoopOutput, i: int) -> RobotStatus:
    vals = output.values[i]
    du, dv = float(vals[4]), float(vals[5])
    heading = math.atan2(dv, du) if math.hypot(du, dv) > 1e-6 else math.nan
    return RobotStatus(
        t_s=output.t_s,
        position_px=(float(vals[2]), float(vals[3])),
        heading_img_rad=heading,
        state=output.state[i],
        speed_mps=float(vals[0]),
        turn_radps=float(vals[1]),
    )
