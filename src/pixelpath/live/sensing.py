"""The live measurement source: camera frame → (undistort) → markers → per-robot measurements.

:class:`LiveSource` is the :class:`~pixelpath.runtime.MeasurementSource` of ``pixelpath run``. Per
tick of its :class:`~pixelpath.runtime.clocks.FrameClock` it takes the tick's frame (None on a
frame-less tick: no frame, the source reports None and the supervisor's watchdog acts), detects the
markers with the same detector the rendered simulator uses
(:func:`pixelpath.sim.vision_sensing.detector_from_options`: ``[detector]``, windowed by default),
undistorts the corners when the calibration has a lens
(:class:`~pixelpath.vision.lens.UndistortingDetector`), and turns them into one
:class:`~pixelpath.records.Measurement` per robot with the same
:class:`~pixelpath.vision.track.MarkerTracker` (marker id → robot name, border test, gating
against the loop's predictions, duplicates rejected). The measurement time is the frame's capture
time on the loop's clock.
"""

from __future__ import annotations

import time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

import numpy as np

from pixelpath._types import FloatArray
from pixelpath.records import Measurement, RobotId

if TYPE_CHECKING:
    from pixelpath.runtime.clocks import FrameClock
    from pixelpath.vision.detect import Detections
    from pixelpath.vision.track import MarkerTracker

__all__ = ["GATE_PX", "LiveSource", "LiveStats"]

#: Gate radius around the loop's prediction [px] (as in the simulator's rendered sensing).
GATE_PX = 50.0


@dataclass(slots=True)
class LiveStats:
    """Frames processed, robots measured, and the processing time of each frame."""

    frames: int = 0
    empty_ticks: int = 0
    measured: int = 0
    processing_s: list[float] = field(default_factory=list)


class LiveSource:
    """Markers in the newest camera frame, as measurements keyed by robot.

    Parameters
    ----------
    clock : FrameClock
        Its :attr:`~FrameClock.frame` is the frame of the current tick.
    detector : object with ``detect(image) -> Detections``
        Already undistorting when the lens asks for it.
    tracker : MarkerTracker
        Marker id → robot name.
    robots : sequence of robot ids
        The loop's robot order (the order of ``predicted_px``).
    gate_px : float or None
        Gate radius around each prediction [px].
    keep_timing : int
        How many recent processing times to keep in :attr:`stats` (for the status line).
    """

    def __init__(
        self,
        clock: FrameClock,
        detector: Any,
        tracker: MarkerTracker,
        robots: Sequence[RobotId],
        *,
        gate_px: float | None = GATE_PX,
        keep_timing: int = 300,
    ) -> None:
        self.clock = clock
        self.detector = detector
        self.tracker = tracker
        self.robots = tuple(robots)
        self.gate_px = gate_px
        self.keep_timing = int(keep_timing)
        self.stats = LiveStats()
        self.last_frame: Any = None
        self.last_detections: Detections | None = None
        self.last_measurements: tuple[Measurement, ...] = ()

    @classmethod
    def build(
        cls,
        clock: FrameClock,
        *,
        marker_ids: Mapping[RobotId, int],
        detector_options: Any,
        dictionary: str,
        image_size_px: tuple[int, int],
        lens: Any = None,
        ignore_ids: Sequence[int] = (),
        gate_px: float | None = GATE_PX,
    ) -> LiveSource:
        """The source of a live config: the ``[detector]`` options, each robot's marker id, the
        calibration's lens (a :class:`~pixelpath.vision.lens.LensModel`, or None)."""
        from pixelpath.sim.vision_sensing import BORDER_PX, detector_from_options
        from pixelpath.vision.lens import UndistortingDetector
        from pixelpath.vision.track import MarkerTracker

        ids = [int(m) for m in marker_ids.values()]
        detector: Any = detector_from_options(
            detector_options, dictionary, ids + [int(i) for i in ignore_ids], windowed_default=True
        )
        if lens is not None and not lens.is_identity:
            detector = UndistortingDetector(detector, lens)
        tracker = MarkerTracker(
            {int(m): r for r, m in marker_ids.items()},
            image_size_px=image_size_px,
            border_margin_px=BORDER_PX,
            gate_px=gate_px,
            ignore_ids=list(ignore_ids),
        )
        return cls(clock, detector, tracker, list(marker_ids), gate_px=gate_px)

    def read(self, t_s: float, predicted_px: FloatArray) -> list[Measurement] | None:
        """This tick's measurements; None on a frame-less tick."""
        frame = self.clock.frame
        if frame is None:
            self.stats.empty_ticks += 1
            self.last_frame = None
            return None
        started = time.perf_counter()
        t_frame = float(frame.t_capture_s) - self.clock.t0_s
        det = self.detector.detect(frame.image)
        pred = {
            r: row
            for r, row in zip(self.robots, np.asarray(predicted_px).tolist(), strict=True)
            if row[0] == row[0] and row[1] == row[1]  # not NaN
        }
        update = self.tracker.update(det, t_frame, predicted_px=pred or None, gate_px=self.gate_px)
        st = self.stats
        st.frames += 1
        st.measured += len(update.measurements)
        st.processing_s.append(time.perf_counter() - started)
        if len(st.processing_s) > 2 * self.keep_timing:
            del st.processing_s[: -self.keep_timing]
        self.last_frame = frame
        self.last_detections = det
        self.last_measurements = update.measurements
        return list(update.measurements)
