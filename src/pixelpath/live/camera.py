"""The live camera: a reader thread that always holds the newest frame, and nothing older.

:class:`CameraStream` opens ``[camera] source``:

* an integer, or an all-digit string: a camera device (``cv2.VideoCapture(index)``), asked for the
  requested size and rate;
* a URL (``scheme://...``: RTSP, HTTP MJPEG, ...): opened with OpenCV's FFmpeg backend, with open
  and read timeouts so a stalled stream is noticed;
* a video file or a folder of images (:func:`pixelpath.vision.sources.open_source`): played at the
  requested rate (or the file's), in real time, once.

A reader thread reads frames as fast as the source delivers them and keeps only the newest, with
its **capture time**: :func:`time.monotonic` when the frame was handed over by the driver (the
sources' own timestamps are on other clocks — a stream's presentation time, a device's — and are not
used). The loop takes frames with :meth:`CameraStream.wait_newer`; a frame replaced before the loop
took it is counted in :attr:`CameraStats.dropped`. There is no queue, so the loop never sees a stale
frame.

A device or URL that stops delivering (a read fails or times out) is released and reopened every
``reconnect_after_s`` until it delivers again (:attr:`CameraStats.reconnects`); meanwhile the loop
gets no frames, and the supervisor's ``frame_timeout_s`` stops every robot. A file or folder that
ends stays ended (:attr:`CameraStream.ended`); a reader that fails (an exception) ends too, with
:attr:`CameraStream.error` saying why.

Opening fails with one line (:class:`~pixelpath.errors.VisionError`) when the source cannot be
opened or delivers no first frame, or delivers another size than asked for: the run stops before
anything is sent.
"""

from __future__ import annotations

import contextlib
import threading
import time
from collections.abc import Iterator
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from pixelpath.errors import ConfigError, VisionError
from pixelpath.vision._cv import require_cv2

__all__ = ["CameraFrame", "CameraStats", "CameraStream"]


@dataclass(frozen=True, slots=True)
class CameraFrame:
    """One frame: its sequence number (from 0, over reconnects), capture time and image.

    Attributes
    ----------
    seq : int
    t_capture_s : float
        :func:`time.monotonic` when the frame was read [s].
    image : ndarray, shape (H, W, 3), uint8
        BGR.
    """

    seq: int
    t_capture_s: float
    image: NDArray[np.uint8]


@dataclass(slots=True)
class CameraStats:
    """Counts of the reader thread: frames read, frames replaced unread, reconnections."""

    frames: int = 0
    dropped: int = 0
    reconnects: int = 0
    read_failures: int = 0


def _kind(source: str | int) -> str:
    if isinstance(source, int) or (source.isascii() and source.isdigit()):
        return "device"
    if "://" in source:
        return "url"
    return "file"


class CameraStream:
    """The newest frame of a camera, a stream, a video file or a folder (see the module docstring).

    Parameters
    ----------
    source : str or int
        Device index, URL, video file or folder.
    size_px : (int, int), optional
        The frame size ``(width, height)`` the calibration is for; another size is refused.
    rate_hz : float, optional
        Requested frame rate (devices), the playback rate (files; default: the file's, or 30).
    read_timeout_s : float
        A URL that delivers nothing for this long is reconnected [s].
    reconnect_after_s : float
        Wait between reconnection attempts [s].

    Examples
    --------
    ``with CameraStream("http://127.0.0.1:8080/stream.mjpg", size_px=(1280, 720)) as cam:``
    ``frame = cam.wait_newer(-1, 1.0)``
    """

    def __init__(
        self,
        source: str | int,
        *,
        size_px: tuple[int, int] | None = None,
        rate_hz: float | None = None,
        read_timeout_s: float = 2.0,
        reconnect_after_s: float = 0.5,
    ) -> None:
        if rate_hz is not None and not (np.isfinite(rate_hz) and rate_hz > 0):
            raise ConfigError(f"camera.rate_hz: must be a number > 0, got {rate_hz!r}")
        if not (np.isfinite(read_timeout_s) and read_timeout_s > 0):
            raise ConfigError(f"camera.read_timeout_s: must be > 0, got {read_timeout_s!r}")
        self.source = source
        self.kind = _kind(source)
        self.size_px = size_px
        self.rate_hz = rate_hz
        self.read_timeout_s = float(read_timeout_s)
        self.reconnect_after_s = float(reconnect_after_s)
        self.description = f"camera {source}" if self.kind == "device" else str(source)
        self.stats = CameraStats()
        self.ended = False
        self.error: str | None = None
        self.first_shape: tuple[int, ...] = ()
        self._cond = threading.Condition()
        self._latest: CameraFrame | None = None
        self._taken = -1
        self._seq = 0
        self._closing = threading.Event()
        self._thread: threading.Thread | None = None
        self._cap: Any = None
        self._files: Iterator[Any] | None = None
        self._file_source: Any = None

    # ------------------------------------------------------------------ opening
    def _open_capture(self) -> Any:
        cv2 = require_cv2()
        # OpenCV's own warnings would add lines to the one-line error of an unreachable camera
        with contextlib.suppress(AttributeError):
            cv2.utils.logging.setLogLevel(cv2.utils.logging.LOG_LEVEL_ERROR)
        if self.kind == "device":
            cap = cv2.VideoCapture(int(self.source))
            if cap.isOpened():
                if self.size_px is not None:
                    cap.set(cv2.CAP_PROP_FRAME_WIDTH, float(self.size_px[0]))
                    cap.set(cv2.CAP_PROP_FRAME_HEIGHT, float(self.size_px[1]))
                if self.rate_hz is not None:
                    cap.set(cv2.CAP_PROP_FPS, float(self.rate_hz))
        else:
            ms = int(self.read_timeout_s * 1000)
            params = [cv2.CAP_PROP_OPEN_TIMEOUT_MSEC, ms, cv2.CAP_PROP_READ_TIMEOUT_MSEC, ms]
            cap = cv2.VideoCapture(str(self.source), cv2.CAP_FFMPEG, params)
        if not cap.isOpened():
            cap.release()
            return None
        return cap

    def _check_size(self, image: NDArray[np.uint8]) -> None:
        if self.size_px is None:
            return
        h, w = image.shape[:2]
        if (w, h) != tuple(self.size_px):
            raise VisionError(
                f"{self.description}: camera.size_px is {self.size_px[0]}x{self.size_px[1]}, "
                f"the source delivers {w}x{h}"
            )

    def start(self) -> CameraStream:
        """Open the source, read the first frame, start the reader thread.

        Raises
        ------
        VisionError
            The source cannot be opened, delivers no frame, or delivers another size.
        """
        if self._thread is not None:
            return self
        if self.kind == "file":
            from pixelpath.vision.sources import open_source

            self._file_source = open_source(str(self.source))
            self._files = iter(self._file_source)
            first = next(self._files, None)
            image = None if first is None else first.image
            if self.rate_hz is None:
                self.rate_hz = self._file_source.nominal_fps or 30.0
        else:
            self._cap = self._open_capture()
            if self._cap is None:
                raise VisionError(f"{self.description}: cannot open the camera")
            ok, image = self._cap.read()
            if not ok or image is None:
                self._release()
                raise VisionError(f"{self.description}: the camera delivered no frame")
        if image is None:
            raise VisionError(f"{self.description}: no frame could be read")
        try:
            self._check_size(image)
        except VisionError:
            self._release()
            raise
        self.first_shape = tuple(image.shape)
        self._publish(image, time.monotonic())
        self._thread = threading.Thread(target=self._run, name="pixelpath-camera", daemon=True)
        self._thread.start()
        return self

    def __enter__(self) -> CameraStream:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.close()

    # ------------------------------------------------------------------ the reader thread
    def _publish(self, image: NDArray[np.uint8], t: float) -> None:
        with self._cond:
            if self._latest is not None and self._latest.seq > self._taken:
                self.stats.dropped += 1
            self._latest = CameraFrame(self._seq, t, image)
            self._seq += 1
            self.stats.frames += 1
            self._cond.notify_all()

    def _run(self) -> None:
        try:
            if self.kind == "file":
                self._run_files()
            else:
                self._run_capture()
        except Exception as exc:  # the reader died: say why (the run stops on it)
            self.error = f"{type(exc).__name__}: {exc}"[:200]
        finally:
            with self._cond:
                self.ended = True
                self._cond.notify_all()

    def _run_files(self) -> None:
        assert self._files is not None  # set by start()
        period = 1.0 / float(self.rate_hz or 30.0)
        next_t = time.monotonic() + period
        for frame in self._files:
            delay = next_t - time.monotonic()
            if delay > 0 and self._closing.wait(delay):
                return
            if self._closing.is_set():
                return
            self._publish(frame.image, time.monotonic())
            next_t += period

    def _run_capture(self) -> None:
        while not self._closing.is_set():
            cap = self._cap
            if cap is None:
                if self._closing.wait(self.reconnect_after_s):
                    return
                cap = self._open_capture()
                if cap is None:
                    continue
                with self._cond:
                    self._cap = cap
                    self.stats.reconnects += 1
            ok, image = cap.read()
            t = time.monotonic()
            if self._closing.is_set():
                return
            if not ok or image is None:
                self.stats.read_failures += 1
                self._release()
                continue
            self._publish(image, t)

    def _release(self) -> None:
        cap, self._cap = self._cap, None
        if cap is not None:
            cap.release()

    # ------------------------------------------------------------------ the loop's side
    def wait_newer(self, seq: int, timeout_s: float) -> CameraFrame | None:
        """The newest frame with a sequence number above ``seq``, waiting up to ``timeout_s``.

        None when no newer frame came in time (or the camera was closed).
        """
        deadline = time.monotonic() + timeout_s
        with self._cond:
            while self._latest is None or self._latest.seq <= seq:
                remaining = deadline - time.monotonic()
                if remaining <= 0 or self._closing.is_set():
                    return None
                self._cond.wait(remaining)
            frame = self._latest
            self._taken = max(self._taken, frame.seq)
            return frame

    def close(self) -> None:
        """Stop the reader thread and release the source (idempotent)."""
        self._closing.set()
        with self._cond:
            self._cond.notify_all()
        thread = self._thread
        if thread is not None and thread is not threading.current_thread():
            thread.join(timeout=self.read_timeout_s + 1.0)
        self._release()
        if self._file_source is not None:
            self._file_source.close()
            self._file_source = None
