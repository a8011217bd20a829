"""Clocks for processes that run in real time: a camera's frames, and a recording's steps.

:class:`~pixelpath.runtime.SteppedClock` (simulation time, as fast as the caller goes) lives in
:mod:`pixelpath.runtime.driver`. The clocks here pace :func:`~pixelpath.runtime.run` by the world:

* :class:`FrameClock` ticks when a new camera frame arrives. The tick's loop time is the frame's
  capture time (monotonic clock, seconds since the clock started) plus the observer's latency, so
  the loop's latency model holds. A frame that has not come ``deadline_s`` after the previous
  frame's *capture* (one camera period plus a jitter margin: the supervisor's ``frame_overdue_s``)
  is overdue: the clock ticks at that moment anyway, with :attr:`FrameClock.frame` set to None,
  and again every ``every_s`` while none comes; the source then reports no frame, the supervisor
  holds every robot at zero (``frame_overdue``) and, after ``frame_timeout_s``, reports the
  camera ``stalled``. It never sleeps to a schedule and never queues frames: each tick takes the
  newest frame (older unread ones count as dropped in the camera).
* :class:`ReplayClock` yields recorded loop times, as fast as the caller goes.

The frames come from a :class:`FrameFeed` (``pixelpath.live.camera.CameraStream`` is one).
"""

from __future__ import annotations

import math
import threading
import time
from collections import deque
from collections.abc import Callable, Iterator, Sequence
from typing import Any, Protocol

from pixelpath.errors import ConfigError

__all__ = ["FeedFrame", "FrameClock", "FrameFeed", "ReplayClock"]


class FeedFrame(Protocol):
    """What a clock needs of a frame: its sequence number and capture time."""

    @property
    def seq(self) -> int: ...

    @property
    def t_capture_s(self) -> float: ...


class FrameFeed(Protocol):
    """A source of frames that keeps only the newest one."""

    def wait_newer(self, seq: int, timeout_s: float) -> Any:
        """The newest frame with a sequence number above ``seq`` (a :class:`FeedFrame`), waiting
        at most ``timeout_s`` for one; None when none came."""
        ...


class FrameClock:
    """Tick on every new frame of ``feed``, or when the next one is overdue.

    Parameters
    ----------
    feed : FrameFeed
        The camera (its frames' ``t_capture_s`` are on :func:`time.monotonic`).
    deadline_s : float
        A frame not handed over this long after the previous frame's capture time is overdue: a
        frame-less tick then [s] (one camera period plus a jitter margin; before the first frame,
        from the start).
    every_s : float, optional
        While no frame comes, the next frame-less ticks follow at this interval [s] (default
        ``deadline_s``; ``pixelpath run`` uses one camera period).
    latency_s : float
        Added to the capture time to give the loop time (the observer's latency) [s].
    stop : threading.Event, optional
        Set it to end :meth:`ticks` (e.g. from a signal handler or a ``--duration`` timer).
    monotonic : callable, optional
        The clock (tests pass a fake one); :func:`time.monotonic` by default.

    Attributes
    ----------
    frame : FeedFrame or None
        The frame of the current tick; None on a frame-less tick.
    t0_s : float
        The monotonic time that is loop time 0 (when :meth:`ticks` started).
    frame_ticks, empty_ticks : int
        Ticks with a frame and without one.
    overdue : int
        Times a frame was overdue (frame-less ticks that followed a frame: each is one
        ``frame_overdue`` of the supervisor, a stop of every robot).
    gaps_s : deque of float
        The capture-time gaps between consecutive frames the clock ticked on (the newest 100 000)
        [s]: the camera's jitter as the loop sees it.

    Examples
    --------
    A feed whose third frame comes 80 ms late (fake time: each call to ``monotonic`` is 1 ms on):

    >>> from types import SimpleNamespace as F
    >>> class Feed:
    ...     frames = [F(seq=0, t_capture_s=0.0), F(seq=1, t_capture_s=0.033), None,
    ...               F(seq=2, t_capture_s=0.146)]
    ...     def wait_newer(self, seq, timeout_s):
    ...         return self.frames.pop(0) if self.frames else None
    >>> now = iter(x / 1000 for x in range(1000))
    >>> clock = FrameClock(Feed(), deadline_s=0.05, monotonic=lambda: next(now))
    >>> ticks = clock.ticks()
    >>> [round(next(ticks), 3) for _ in range(4)], clock.overdue, clock.empty_ticks
    ([0.0, 0.033, 0.083, 0.146], 1, 1)
    """

    def __init__(
        self,
        feed: FrameFeed,
        *,
        deadline_s: float,
        every_s: float | None = None,
        latency_s: float = 0.0,
        stop: threading.Event | None = None,
        monotonic: Callable[[], float] = time.monotonic,
    ) -> None:
        if not (math.isfinite(deadline_s) and deadline_s > 0.0):
            raise ConfigError(f"clock: deadline_s must be a finite number > 0, got {deadline_s!r}")
        if every_s is not None and not (math.isfinite(every_s) and every_s > 0.0):
            raise ConfigError(f"clock: every_s must be a finite number > 0, got {every_s!r}")
        if not (math.isfinite(latency_s) and latency_s >= 0.0):
            raise ConfigError(f"clock: latency_s must be a finite number >= 0, got {latency_s!r}")
        self.feed = feed
        self.deadline_s = float(deadline_s)
        self.every_s = self.deadline_s if every_s is None else float(every_s)
        self.latency_s = float(latency_s)
        self.stop = stop if stop is not None else threading.Event()
        self._now = monotonic
        self.frame: Any = None
        self.t0_s = math.nan
        self.frame_ticks = 0
        self.empty_ticks = 0
        self.overdue = 0
        self.gaps_s: deque[float] = deque(maxlen=100_000)

    def ticks(self) -> Iterator[float]:
        """Loop times, strictly increasing, until :attr:`stop` is set."""
        self.t0_s = t0 = self._now()
        lat = self.latency_s
        seq = -1
        last = -math.inf
        due = t0 + self.deadline_s  # when the next frame is overdue (monotonic)
        captured = math.nan  # the previous frame's capture time
        had_frame = False
        while not self.stop.is_set():
            frame = self.feed.wait_newer(seq, max(0.0, due - self._now()))
            if self.stop.is_set():
                return
            if frame is None:
                now = self._now()
                # not before the deadline on the loop's clock either: the supervisor's
                # frame_overdue_s test sees the same gap the clock waited for
                t = max(now - t0, due - t0) + lat
                self.empty_ticks += 1
                if had_frame:
                    self.overdue += 1
                had_frame = False
                due = now + self.every_s
            else:
                seq = int(frame.seq)
                t_cap = float(frame.t_capture_s)
                t = t_cap - t0 + lat
                self.frame_ticks += 1
                if captured == captured:  # not NaN: there was a previous frame
                    self.gaps_s.append(t_cap - captured)
                captured = t_cap
                had_frame = True
                due = t_cap + self.deadline_s
            # a frame captured before a frame-less tick still gets a later loop time
            t = max(t, last + 1e-6)
            last = t
            self.frame = frame
            yield t


class ReplayClock:
    """The recorded loop times of a run, one per step, as fast as the caller goes.

    ``on_tick(k)`` (optional) is called with the step's index before it is yielded, so the replay's
    source and actuator know which recorded step they are in.

    >>> list(ReplayClock([0.0, 0.033, 0.07]).ticks())
    [0.0, 0.033, 0.07]
    """

    def __init__(
        self, times_s: Sequence[float], *, on_tick: Callable[[int], None] | None = None
    ) -> None:
        self.times_s = [float(t) for t in times_s]
        self.on_tick = on_tick

    def ticks(self) -> Iterator[float]:
        for k, t in enumerate(self.times_s):
            if self.on_tick is not None:
                self.on_tick(k)
            yield t
