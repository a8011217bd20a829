"""Videos that browsers play: H.264 (libx264, yuv420p) in MP4 with faststart, written with PyAV.

OpenCV's pip wheels only write ``mp4v`` (MPEG-4 Part 2), which browsers do not play. PyAV (the
``av`` package, with FFmpeg and libx264 bundled in its wheels) is part of the ``vision`` extra;
without it :class:`H264Writer` raises :class:`~pixelpath.vision._cv.MissingDependencyError` with the
``pip install`` to run.

Frames carry their own time: each frame's presentation timestamp is its ``t_s`` (relative to the
first frame) on a 1/90000 s clock, so a video with uneven frame times plays at the source's timing,
not at a constant rate. ``t_s`` that do not increase are nudged forward by one tick (MP4 needs
strictly increasing timestamps). Frames of odd width or height are padded by one pixel (replicating
the edge) to the even size yuv420p needs. The ``moov`` atom is moved to the front (``faststart``) so
a browser can start playing before the whole file has loaded.
"""

from __future__ import annotations

import importlib
from fractions import Fraction
from pathlib import Path
from types import TracebackType
from typing import Any

import numpy as np
from numpy.typing import NDArray

from pixelpath.errors import ConfigError, VisionError
from pixelpath.vision._cv import MissingDependencyError

__all__ = ["TIME_BASE", "H264Writer", "require_av"]

TIME_BASE = Fraction(1, 90000)
AV_HINT = 'PyAV is required to write videos: pip install "pixelpath[vision]" (or pip install av)'


def require_av() -> Any:
    """Import and return PyAV (``av``); :class:`MissingDependencyError` with the hint if missing."""
    try:
        return importlib.import_module("av")
    except ImportError as exc:
        raise MissingDependencyError(AV_HINT) from exc


class H264Writer:
    """Writes BGR (or grayscale) frames with their times to an H.264 MP4; a context manager.

    Parameters
    ----------
    path : Path
        The ``.mp4`` file (its folder must exist).
    fps : float
        Nominal frame rate (the stream's declared average rate, and the time step used by
        :meth:`write` when no ``t_s`` is given).
    crf : int
        libx264 quality (0-51, lower is better; 20 is visually clean for annotated frames).
    preset : str
        libx264 speed preset.

    Raises
    ------
    VisionError
        The file cannot be created or the encoder fails.
    """

    def __init__(self, path: Path, *, fps: float, crf: int = 20, preset: str = "veryfast") -> None:
        if not (np.isfinite(fps) and fps > 0):
            raise ConfigError(f"video fps must be > 0, got {fps}")
        self._av = require_av()
        self.path = Path(path)
        self._fps = float(fps)
        self._crf = int(crf)
        self._preset = preset
        self._container: Any = None
        self._stream: Any = None
        self._size: tuple[int, int] | None = None
        self._t0: float | None = None
        self._last_pts = -1
        self.frames = 0
        if not self.path.parent.is_dir():
            raise VisionError(
                f"{self.path}: cannot create the video (no folder {self.path.parent})"
            )
        try:
            self._container = self._av.open(
                str(self.path), mode="w", format="mp4", options={"movflags": "+faststart"}
            )
        except (OSError, self._av.FFmpegError) as exc:
            raise VisionError(f"{self.path}: cannot create the video ({exc})") from exc

    def __enter__(self) -> H264Writer:
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self.close()

    def _open_stream(self, width: int, height: int) -> None:
        rate = Fraction(self._fps).limit_denominator(1001)
        stream = self._container.add_stream("libx264", rate=rate)
        stream.width = width
        stream.height = height
        stream.pix_fmt = "yuv420p"
        stream.time_base = TIME_BASE
        stream.codec_context.time_base = TIME_BASE
        stream.options = {"crf": str(self._crf), "preset": self._preset}
        self._stream = stream

    def write(self, image: NDArray[np.uint8], t_s: float | None = None, *, where: str = "") -> None:
        """Append one frame shown from time ``t_s`` [s] (default: the previous one + 1 / fps).

        Parameters
        ----------
        image : ndarray, shape (H, W, 3) BGR or (H, W), uint8
        t_s : float, optional
            The frame's time [s]; only differences matter (the first frame is at 0).
        where : str
            Names the frame in error messages.
        """
        img = np.asarray(image)
        if img.dtype != np.uint8 or img.ndim not in (2, 3):
            raise ConfigError(f"video frame must be uint8 (H, W) or (H, W, 3), got {img.shape}")
        if img.ndim == 2:
            img = np.repeat(img[..., None], 3, axis=2)
        h, w = img.shape[:2]
        size = (w + w % 2, h + h % 2)
        if self._stream is None:
            self._open_stream(*size)
            self._size = size
        elif size != self._size:
            assert self._size is not None
            raise VisionError(
                f"{where or self.path}: frame size {w}x{h} differs from the first frame's; "
                "the video needs one size"
            )
        if (w, h) != size:
            img = np.pad(img, ((0, size[1] - h), (0, size[0] - w), (0, 0)), mode="edge")
        if t_s is None:
            t_s = (self._t0 or 0.0) + self.frames / self._fps if self._t0 is not None else 0.0
        if not np.isfinite(t_s):
            raise ConfigError(f"{where or self.path}: frame time must be finite, got {t_s}")
        if self._t0 is None:
            self._t0 = float(t_s)
        pts = round((float(t_s) - self._t0) / TIME_BASE)
        pts = max(pts, self._last_pts + 1)
        self._last_pts = pts
        frame = self._av.VideoFrame.from_ndarray(np.ascontiguousarray(img), format="bgr24")
        frame = frame.reformat(format="yuv420p")
        frame.pts = pts
        frame.time_base = TIME_BASE
        try:
            for packet in self._stream.encode(frame):
                self._container.mux(packet)
        except self._av.FFmpegError as exc:
            raise VisionError(f"{self.path}: encoding failed ({exc})") from exc
        self.frames += 1

    def close(self) -> None:
        """Flush the encoder and close the file (idempotent)."""
        if self._container is None:
            return
        try:
            if self._stream is not None:
                for packet in self._stream.encode(None):
                    self._container.mux(packet)
        finally:
            self._container.close()
            self._container = None
