"""A wall-paced clock: the loop's time keeps pace with the wall clock (the console, the live system).

:class:`RealtimeClock` yields the loop times ``k * dt_s`` and sleeps until each is due on the wall
clock (``speed`` times faster, for tests and demos); it never skips a tick: a step that overruns
makes the next ones run at once until the clock has caught up, and the lateness of every tick is
kept, so the cost of whatever rides beside the loop (the console) is measured where it matters.
"""

from __future__ import annotations

import math
import threading
import time
from collections import deque
from collections.abc import Callable, Iterator

from pixelpath.errors import ConfigError

__all__ = ["RealtimeClock"]


class RealtimeClock:
    """Loop times ``k * dt_s``, each yielded when it is due on the wall clock.

    Parameters
    ----------
    dt_s : float
        The camera period [s] (loop time between ticks).
    speed : float
        Loop seconds per wall second (1: real time; 4: four times faster).
    n_steps : int, optional
        Stop after this many ticks; None: run until :meth:`close` (or Ctrl-C).
    now, sleep : callable
        The wall clock [s] and how to wait (injected in tests).
    keep_s : float
        How much lateness history to keep [wall s] (:attr:`lateness_s`).

    Attributes
    ----------
    lateness_s : deque of float
        For recent ticks, how late each was yielded [wall s] (0 when on time).
    late_ticks : int
        Ticks yielded more than one period (of wall time) late.
    tick_wall_s : float
        When the newest tick was yielded (``now()``) [s]: the step's work is measured from it.

    Examples
    --------
    >>> clock = RealtimeClock(0.01, speed=10.0, n_steps=3)
    >>> [round(t, 3) for t in clock.ticks()]
    [0.0, 0.01, 0.02]
    """

    def __init__(
        self,
        dt_s: float,
        *,
        speed: float = 1.0,
        n_steps: int | None = None,
        now: Callable[[], float] = time.monotonic,
        sleep: Callable[[float], None] = time.sleep,
        keep_s: float = 60.0,
    ) -> None:
        if not (math.isfinite(dt_s) and dt_s > 0.0):
            raise ConfigError(f"clock: dt_s must be a finite number > 0, got {dt_s!r}")
        if not (math.isfinite(speed) and 0.0 < speed <= 1000.0):
            raise ConfigError(f"clock: speed must be in (0, 1000], got {speed!r}")
        if n_steps is not None and n_steps < 1:
            raise ConfigError(f"clock: n_steps must be >= 1 or None, got {n_steps!r}")
        self.dt_s = float(dt_s)
        self.speed = float(speed)
        self.n_steps = n_steps
        self._now = now
        self._sleep = sleep
        self._closed = threading.Event()
        wall_dt = self.dt_s / self.speed
        self.lateness_s: deque[float] = deque(maxlen=max(16, math.ceil(keep_s / wall_dt)))
        self.late_ticks = 0
        self.tick_wall_s = math.nan

    @property
    def period_wall_s(self) -> float:
        """Wall time between ticks [s]."""
        return self.dt_s / self.speed

    def close(self) -> None:
        """End :meth:`ticks` before its next tick (thread-safe)."""
        self._closed.set()

    def ticks(self) -> Iterator[float]:
        dt, wall_dt = self.dt_s, self.period_wall_s
        start = self._now()
        k = 0
        while not self._closed.is_set() and (self.n_steps is None or k < self.n_steps):
            due = start + k * wall_dt
            wait = due - self._now()
            if wait > 0.0:
                self._sleep(wait)
            now = self._now()
            late = max(0.0, now - due)
            self.lateness_s.append(late)
            if late > wall_dt:
                self.late_ticks += 1
            if self._closed.is_set():
                return
            self.tick_wall_s = now
            yield k * dt
            k += 1
