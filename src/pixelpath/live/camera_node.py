"""A camera node: one camera of a network, read, its markers detected and tracked, the measurements
published on the camera bus (``pixelpath camera-node LIVE.toml --camera NAME``).

The node is the sensing half of ``pixelpath run`` moved into its own process: the same
:class:`~pixelpath.live.camera.CameraStream` (newest frame only, capture time on
:func:`time.monotonic`), the same :class:`~pixelpath.runtime.clocks.FrameClock` and the same
:class:`~pixelpath.live.sensing.LiveSource` (the ``[detector]``, the camera's lens, the marker
tracker). It has no loop and commands nothing: the loop's predictions live in the controller, so
the node's tracker does not gate on them (each robot has its own marker id; the windowed detector
predicts from its own detections). Per frame it publishes one sample
(:class:`~pixelpath.links.camera_bus.FramePublisher`), also when it saw no marker: the samples are
the camera's heartbeat, and a node that stops (killed, its camera stalled) is a lost camera for the
controller.
"""

from __future__ import annotations

import math
import statistics
import threading
import time
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

import numpy as np

from pixelpath.errors import ConfigError

if TYPE_CHECKING:
    from pixelpath.io.live_config import LiveSetup
    from pixelpath.live.config import LiveNetworkCameraConfig

__all__ = ["CameraNode", "NodeStats"]


@dataclass(slots=True)
class NodeStats:
    """What a node did: frames published, frame-less ticks, robots measured, processing times."""

    published: int = 0
    empty_ticks: int = 0
    measured: int = 0
    processing_s: list[float] = field(default_factory=list)

    def median_ms(self) -> float:
        return 1e3 * statistics.median(self.processing_s) if self.processing_s else math.nan


class CameraNode:
    """Camera ``name`` of a live config with ``[[cameras]]`` and ``[network]``.

    Parameters
    ----------
    setup : LiveSetup
        The loaded config (every node and the controller read the same file).
    name : str
        The ``[[cameras]]`` entry this node reads.
    stop : threading.Event, optional
        Set it to end :meth:`run`.
    """

    def __init__(self, setup: LiveSetup, name: str, *, stop: threading.Event | None = None) -> None:
        cfg = setup.config
        if not cfg.cameras or cfg.network is None:
            raise ConfigError(f"{setup.source}: cameras: the config has no camera network")
        entry = next((c for c in cfg.cameras if c.name == name), None)
        if entry is None:
            raise ConfigError(
                f"--camera: must be one of {', '.join(c.name for c in cfg.cameras)}, got {name!r}"
            )
        self.setup = setup
        self.name = name
        self.entry: LiveNetworkCameraConfig = entry
        self.stop = stop if stop is not None else threading.Event()
        self.stats = NodeStats()
        self.camera: Any = None
        self.publisher: Any = None
        self.clock: Any = None

    def _lens(self) -> Any:
        if self.entry.lens_path is None:
            return None
        from pixelpath.io.calibration_json import read_lens

        try:
            lens = read_lens(self.setup.resolve(self.entry.lens_path))
        except ConfigError as exc:
            raise ConfigError(
                f"{self.setup.source}: cameras.{self.name}.lens_path: {exc}"
            ) from None
        if lens is None:
            raise ConfigError(f"{self.setup.source}: cameras.{self.name}.lens_path: no lens in it")
        return lens

    def open(self) -> CameraNode:
        """Open the camera (first frame read) and the publisher; :class:`VisionError` or
        :class:`TransportError` in one line if either cannot be."""
        from pixelpath.links.camera_bus import FramePublisher
        from pixelpath.live.camera import CameraStream

        cfg = self.setup.config
        assert cfg.network is not None
        lens = self._lens()
        e = self.entry
        size = None if e.width_px is None or e.height_px is None else (e.width_px, e.height_px)
        src = e.source
        if not (isinstance(src, int) or src.isdigit() or "://" in src):
            src = str(self.setup.resolve(src))  # a file or folder, relative to the config
        self.camera = CameraStream(src, size_px=size, rate_hz=e.fps).start()
        self._lens_model = lens
        try:
            self.publisher = FramePublisher(cfg.network.endpoint, cfg.network.key_prefix, self.name)
        except BaseException:
            self.camera.close()
            raise
        return self

    def run(self, duration_s: float | None = None) -> None:
        """Publish every frame's measurements until :attr:`stop` (or ``duration_s``)."""
        from pixelpath.links.camera_bus import MeasuredMarker
        from pixelpath.live.build import live_rate_hz
        from pixelpath.live.sensing import LiveSource
        from pixelpath.runtime.clocks import FrameClock

        if self.camera is None:
            self.open()
        cfg = self.setup.config
        h, w = self.camera.first_shape[:2]
        size = (int(w), int(h))
        rate = float(self.entry.fps) if self.entry.fps is not None else live_rate_hz(cfg)
        self.clock = clock = FrameClock(self.camera, deadline_s=1.5 / rate, stop=self.stop)
        source = LiveSource.build(
            clock,
            marker_ids={r.name: r.marker_id for r in cfg.robots},
            detector_options=cfg.detector,
            dictionary=cfg.markers.dictionary,
            image_size_px=size,
            lens=self._lens_model,
            gate_px=None,
        )
        nan = np.full((len(cfg.robots), 2), np.nan)
        end = math.inf if duration_s is None else time.monotonic() + duration_s
        st = self.stats
        for t in clock.ticks():
            if time.monotonic() >= end:
                break
            started = time.perf_counter()
            meas = source.read(t, nan)
            if meas is None:
                st.empty_ticks += 1
                if self.camera.ended:
                    break
                continue
            marks = tuple(
                MeasuredMarker(
                    str(m.robot),
                    float(m.position_px[0]),
                    float(m.position_px[1]),
                    m.heading_img_rad,
                )
                for m in meas
            )
            frame = source.last_frame
            took = time.perf_counter() - started
            self.publisher.publish(frame.t_capture_s, size, marks, processing_s=took)
            st.published += 1
            st.measured += len(marks)
            st.processing_s.append(took)
            if len(st.processing_s) > 20_000:
                del st.processing_s[:10_000]

    def close(self) -> None:
        self.stop.set()
        if self.publisher is not None:
            self.publisher.close()
            self.publisher = None
        if self.camera is not None:
            self.camera.close()
            self.camera = None
