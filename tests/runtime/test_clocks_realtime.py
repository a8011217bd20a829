"""The wall-paced clock: ticks at k * dt, due at k * dt / speed on the wall clock, never skipped."""

from __future__ import annotations

import threading
import time

import pytest

from pixelpath.errors import ConfigError
from pixelpath.runtime.clocks_realtime import RealtimeClock


class FakeWall:
    def __init__(self) -> None:
        self.t = 100.0
        self.slept: list[float] = []

    def now(self) -> float:
        return self.t

    def sleep(self, s: float) -> None:
        self.slept.append(s)
        self.t += s


def test_ticks_are_paced_by_the_wall_clock() -> None:
    wall = FakeWall()
    clock = RealtimeClock(0.1, speed=2.0, n_steps=5, now=wall.now, sleep=wall.sleep)
    seen = []
    for t in clock.ticks():
        seen.append((t, wall.t))
    assert [round(t, 9) for t, _ in seen] == [0.0, 0.1, 0.2, 0.3, 0.4]
    assert [round(w - 100.0, 9) for _, w in seen] == [0.0, 0.05, 0.1, 0.15, 0.2]
    assert clock.late_ticks == 0 and max(clock.lateness_s) == 0.0


def test_an_overrun_is_caught_up_without_skipping_ticks() -> None:
    wall = FakeWall()
    clock = RealtimeClock(0.1, n_steps=6, now=wall.now, sleep=wall.sleep)
    times = []
    for k, t in enumerate(clock.ticks()):
        times.append(t)
        if k == 1:
            wall.t += 0.35  # a step that takes 3.5 periods
    assert len(times) == 6 and times[-1] == pytest.approx(0.5)
    assert clock.late_ticks == 2  # ticks 2 and 3 came more than a period late
    assert max(clock.lateness_s) == pytest.approx(0.25)
    assert list(clock.lateness_s)[-1] == 0.0  # caught up


def test_close_ends_the_ticks_from_another_thread() -> None:
    clock = RealtimeClock(0.01)
    threading.Timer(0.1, clock.close).start()
    started = time.monotonic()
    n = sum(1 for _ in clock.ticks())
    assert time.monotonic() - started < 2.0
    assert 3 <= n <= 40


@pytest.mark.parametrize(
    ("dt", "speed", "n"),
    [(0.0, 1.0, None), (0.1, 0.0, None), (0.1, float("nan"), None), (0.1, 1.0, 0)],
)
def test_bad_arguments(dt: float, speed: float, n: int | None) -> None:
    with pytest.raises(ConfigError, match="clock"):
        RealtimeClock(dt, speed=speed, n_steps=n)
