"""The ports of the loop and the one driver that every process uses.

A process is a choice of three ports around the same :class:`~pixelpath.runtime.Loop`:

* a **measurement source** (``read(t_s, predicted_px) -> measurements``, or None when no frame
  arrived): the simulator's analytic or rendered camera, a real camera with the marker tracker, the
  measurements of a recording;
* an **actuator** (``send(output)``, ``stop_all()``, ``failures()``): the simulated robots, a DDS,
  Zenoh or serial link, nothing at all in a replay;
* a **clock** (``ticks()`` yields the loop time of each step): stepped simulation time, or the wall
  clock with deadlines.

:func:`run` connects them: per tick, read, step, send — and, whatever happens (the end, an error,
Ctrl-C), every robot is sent zero on the way out.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Iterator, Sequence
from typing import Protocol

from pixelpath._types import FloatArray
from pixelpath.errors import ConfigError
from pixelpath.records import LoopOutput, Measurement, RobotId
from pixelpath.runtime.loop import Loop

__all__ = ["Actuator", "Clock", "MeasurementSource", "SteppedClock", "run"]


class MeasurementSource(Protocol):
    """Where measurements come from."""

    def read(self, t_s: float, predicted_px: FloatArray) -> Sequence[Measurement] | None:
        """This tick's measurements (``predicted_px`` (R, 2), in the loop's robot order, is where
        the loop expects each robot; NaN where it has no estimate); None when no frame arrived."""
        ...


class Actuator(Protocol):
    """Where commands go."""

    def send(self, output: LoopOutput) -> None:
        """Send ``output.command`` (every robot's command of this step)."""
        ...

    def stop_all(self) -> None:
        """Command zero to every robot (called on every way out of :func:`run`)."""
        ...

    def failures(self) -> Sequence[tuple[RobotId, str]]:
        """Robots whose link failed since the last call, with the reason."""
        ...


class Clock(Protocol):
    """The loop times of the steps."""

    def ticks(self) -> Iterator[float]: ...


class SteppedClock:
    """Simulation time: ``k * dt_s`` for ``k = 0 .. n_steps - 1``, as fast as the caller goes."""

    def __init__(self, dt_s: float, n_steps: int) -> None:
        if not (math.isfinite(dt_s) and dt_s > 0.0):
            raise ConfigError(f"clock: dt_s must be a finite number > 0, got {dt_s!r}")
        if n_steps < 1:
            raise ConfigError(f"clock: n_steps must be >= 1, got {n_steps!r}")
        self.dt_s = float(dt_s)
        self.n_steps = int(n_steps)

    def ticks(self) -> Iterator[float]:
        dt = self.dt_s
        return (k * dt for k in range(self.n_steps))


def run(
    loop: Loop,
    source: MeasurementSource,
    actuator: Actuator,
    clock: Clock,
    *,
    until: Callable[[LoopOutput], bool] | None = None,
    on_step: Callable[[LoopOutput], None] | None = None,
) -> LoopOutput | None:
    """Drive ``loop`` until the clock ends or ``until(output)`` is true; returns the last output.

    Per tick: link failures stop their robots (latched), the source is read with the loop's
    predictions, the loop steps, the actuator sends, ``on_step`` sees the output. On every exit —
    normal, an exception, KeyboardInterrupt — ``actuator.stop_all()`` runs before the exception
    propagates.
    """
    last: LoopOutput | None = None
    try:
        for t in clock.ticks():
            for robot, reason in actuator.failures():
                loop.link_failed(robot, reason)
            reading = source.read(t, loop.predictions())
            last = loop.step(t, () if reading is None else reading, frame=reading is not None)
            actuator.send(last)
            if on_step is not None:
                on_step(last)
            if until is not None and until(last):
                break
    finally:
        actuator.stop_all()
    return last
