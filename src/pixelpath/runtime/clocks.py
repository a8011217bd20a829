"""Clocks for processes that run in real time: a camera's frames, and a recording's steps.

:class:`~pixelpath.runtime.SteppedClock` (simulation time, as fast as the caller goes) lives in
:mod:`pixelpath.runtime.driver`. The clocks here pace :func:`~pixelpath.runtime.run` by the world:

* :class:`FrameClock` ticks when a new camera frame arrives. The tick's loop time is the frame's
  capture time (monotonic clock, seconds since the clock started) plus the observer's latency, so
  the loop's latency model holds; when no frame arrives within ``deadline_s`` it ticks anyway, at
  the current time, with :attr:`FrameClock.frame` set to None: the source then reports no frame
  and the supervisor's ``frame_timeout_s`` stops every robot. It never sleeps to a schedule and
  never queues frames: each tick takes the newest frame (older unread ones count as dropped in the
  camera).
* :class:`ReplayClock` yields recorded loop times, as fast as the caller goes.

The frames come from a :class:`FrameFeed` (``pixelpath.live.camera.CameraStream`` is one).
"""

from __future__ import annotations

import math
import threading
import time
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
    """Tick on every new frame of ``feed``, or after ``deadline_s`` without one.

    Parameters
    ----------
    feed : FrameFeed
        The camera (its frames' ``t_capture_s`` are on :func:`time.monotonic`).
    deadline_s : float
        Longest wait for a frame before a frame-less tick [s] (e.g. 1.5 camera periods).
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
    """

    def __init__(
        self,
        feed: FrameFeed,
        *,
        deadline_s: float,
        latency_s: float = 0.0,
        stop: threading.Event | None = None,
        monotonic: Callable[[], float] = time.monotonic,
    ) -> None:
        if not (math.isfinite(deadline_s) and deadline_s > 0.0):
            raise ConfigError(f"clock: deadline_s must be a finite number > 0, got {deadline_s!r}")
        if not (math.isfinite(latency_s) and latency_s >= 0.0):
            raise ConfigError(f"clock: latency_s must be a finite number >= 0, got {latency_s!r}")
        self.feed = feed
        self.deadline_s = float(deadline_s)
        self.latency_s = float(latency_s)
        self.stop = stop if stop is not None else threading.Event()
        self._now = monotonic
        self.frame: Any = None
        self.t0_s = math.nan
        self.frame_ticks = 0
        self.empty_ticks = 0

    def ticks(self) -> Iterator[float]:
        """Loop times, strictly increasing, until :attr:`stop` is set."""
        self.t0_s = t0 = self._now()
        seq = -1
        last = -math.inf
        while not self.stop.is_set():
            frame = self.feed.wait_newer(seq, self.deadline_s)
            if self.stop.is_set():
                return
            if frame is None:
                t = self._now() - t0
                self.empty_ticks += 1
            else:
                seq = int(frame.seq)
                t = float(frame.t_capture_s) - t0 + self.latency_s
                self.frame_ticks += 1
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
