"""Record a run without touching its loop: wrap its source and actuator, write on every step.

:class:`RecordingPorts` puts itself between :func:`pixelpath.runtime.run` and the real ports: the
source's reading and the actuator's failures of each step are kept as they pass, and
:meth:`RecordingPorts.on_step` writes them with the step's output (``/pixelpath/tick``,
``/pixelpath/output``, ``/pixelpath/event``, and the ``loop``'s ``/pixelpath/operator``), and
the frame the step used (``/camera/image``, ``/camera/annotations``, ``/pixelpath/detections``)
when ``frame_of`` gives one.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import Any

from pixelpath._types import FloatArray
from pixelpath.record.mcap import Recorder
from pixelpath.records import LoopOutput, Measurement, RobotId
from pixelpath.runtime.driver import Actuator, MeasurementSource
from pixelpath.runtime.loop import Loop

__all__ = ["RecordingPorts"]


class _Source:
    def __init__(self, owner: RecordingPorts, inner: MeasurementSource) -> None:
        self._owner = owner
        self._inner = inner

    def read(self, t_s: float, predicted_px: FloatArray) -> Sequence[Measurement] | None:
        reading = self._inner.read(t_s, predicted_px)
        self._owner.reading = None if reading is None else list(reading)
        return reading


class _Actuator:
    def __init__(self, owner: RecordingPorts, inner: Actuator) -> None:
        self._owner = owner
        self._inner = inner

    def send(self, output: LoopOutput) -> None:
        self._inner.send(output)

    def stop_all(self) -> None:
        self._inner.stop_all()

    def failures(self) -> Sequence[tuple[RobotId, str]]:
        failed = list(self._inner.failures())
        self._owner.failed = failed
        return failed


class RecordingPorts:
    """``source`` and ``actuator`` to pass to :func:`~pixelpath.runtime.run`, and its ``on_step``.

    Parameters
    ----------
    recorder : Recorder
    source : MeasurementSource
    actuator : Actuator
    frame_of : callable, optional
        ``frame_of() -> (t_s, image, detections) or None``: the frame of the step just read (the
        live source's); None for sources without images.
    then : callable, optional
        Called with each output after it is recorded (the status line, a stop condition's state).
    loop : Loop
        The loop being driven: the operator calls each step applied
        (:attr:`~pixelpath.runtime.Loop.operator_calls`) go to ``/pixelpath/operator``, so the
        recording replays with them (a replay takes the link failures from there too).
    """

    def __init__(
        self,
        recorder: Recorder,
        source: MeasurementSource,
        actuator: Actuator,
        *,
        frame_of: Callable[[], tuple[float, Any, Any] | None] | None = None,
        loop: Loop,
        then: Callable[[LoopOutput], None] | None = None,
    ) -> None:
        self.recorder = recorder
        self.loop = loop
        self.source = _Source(self, source)
        self.actuator = _Actuator(self, actuator)
        self.frame_of = frame_of
        self.then = then
        self.reading: list[Measurement] | None = None
        self.failed: list[tuple[RobotId, str]] = []

    def on_step(self, output: LoopOutput) -> None:
        """Write the step (its inputs as read, its output); then ``then(output)``."""
        calls = self.loop.operator_calls
        self.recorder.tick(output.t_s, self.reading, self.failed, output, calls)
        self.failed = []
        if self.frame_of is not None and self.reading is not None:
            frame = self.frame_of()
            if frame is not None:
                self.recorder.frame(frame[0], frame[1], frame[2], output)
        if self.then is not None:
            self.then(output)
