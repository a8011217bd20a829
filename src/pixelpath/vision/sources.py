"""Frame sources: a video file, a camera, a folder of images, or one image.

:func:`open_source` takes what a user types after ``pixelpath track``:

* an all-digit string such as ``"0"``: a camera index (``cv2.VideoCapture(0)``);
* a folder: its images (``.png .jpg .jpeg .bmp .tif .tiff``, case-insensitive) in sorted file-name
  order (names are compared as strings, so number frames with leading zeros);
* an image file: a single frame;
* any other file: a video, read with ``cv2.VideoCapture``.

Iterating yields :class:`Frame` ``(frame_index, t_s, image)`` with a 0-based index and the time of
the frame [s]: the video's own timestamps (``CAP_PROP_POS_MSEC``) while they are trustworthy, else
``index / fps`` with the declared rate; ``index / fps`` for folders (``fps`` defaults to 30); time
since the first frame for cameras. Passing ``fps`` forces ``t_s = index / fps`` for every kind.

A video's timestamps are trusted while they are finite, start at or after 0, strictly increase, and
each step is within ``[1/4, 4]`` times the declared frame interval (when the file declares a rate);
uneven steps inside that band are real variable-rate timing and kept. From the first frame that
breaks this, the rest of the video steps by ``1 / declared rate`` from the last trusted time. :attr:`FrameSource.time_source`
says which clock the frame just yielded used: ``"timestamps"``, ``"frame_rate"`` (index / declared
or default rate), ``"forced_fps"`` (the ``fps`` argument) or ``"clock"`` (a live camera). Images are BGR uint8
``(H, W, 3)`` (folders are read in colour too, so every source looks the same to the caller).

Errors are :class:`~pixelpath.errors.VisionError` with one line naming the path: a missing path, an
empty folder, a file OpenCV cannot read as a video or image, a camera that does not open. The
first frame is read when the source opens, so an unreadable file fails at ``open_source``, before
any output is written.
"""

from __future__ import annotations

import stat
import time
from collections.abc import Iterator
from pathlib import Path
from types import TracebackType
from typing import Any, NamedTuple

import numpy as np
from numpy.typing import NDArray

from pixelpath.errors import ConfigError, VisionError
from pixelpath.vision._cv import require_cv2

__all__ = ["IMAGE_SUFFIXES", "Frame", "FrameSource", "open_source"]

IMAGE_SUFFIXES = frozenset({".png", ".jpg", ".jpeg", ".bmp", ".tif", ".tiff"})
DEFAULT_FPS = 30.0


class Frame(NamedTuple):
    """One frame: 0-based ``frame_index``, time ``t_s`` [s], BGR ``image`` (H, W, 3) uint8."""

    frame_index: int
    t_s: float
    image: NDArray[np.uint8]


class FrameSource:
    """An opened source of frames; iterate it once, and close it (or use ``with``).

    Attributes
    ----------
    description : str
        What was opened (the path or ``"camera N"``), for messages.
    nominal_fps : float or None
        The source's frame rate if known.
    frame_count : int or None
        Number of frames if known in advance (folders and most video files).
    time_source : str
        Which clock gave the ``t_s`` of the frame just yielded (see the module docstring).
    """

    description: str
    nominal_fps: float | None
    frame_count: int | None
    time_source: str = "frame_rate"

    def __iter__(self) -> Iterator[Frame]:  # pragma: no cover - overridden
        raise NotImplementedError

    def close(self) -> None:
        """Release the underlying capture device or file (idempotent)."""

    def __enter__(self) -> FrameSource:
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self.close()


#: Largest image accepted [pixels] (8K video is 33 megapixels); checked on the header, before decoding.
MAX_IMAGE_PIXELS = 64_000_000


def _check_image_header(path: Path) -> None:
    """Refuse an image whose header claims more than :data:`MAX_IMAGE_PIXELS` (a 2.7 MB PNG can
    claim 30000 x 30000 and take 6.5 GB to decode). Uses Pillow (a matplotlib dependency) to read
    the header only; without it the check is skipped."""
    try:
        from PIL import Image
    except ImportError:  # pragma: no cover - Pillow comes with matplotlib
        return
    try:
        with Image.open(path) as im:
            width, height = im.size
    except Image.DecompressionBombError:
        raise VisionError(
            f"{path}: image too large (more than {MAX_IMAGE_PIXELS} pixels)"
        ) from None
    except Exception:  # not an image Pillow knows: OpenCV decides below
        return
    if width * height > MAX_IMAGE_PIXELS:
        raise VisionError(
            f"{path}: image too large: {width}x{height} = {width * height} pixels (at most "
            f"{MAX_IMAGE_PIXELS})"
        )


class _ImageFiles(FrameSource):
    def __init__(self, files: list[Path], description: str, fps: float | None) -> None:
        self._cv2 = require_cv2()
        self._files = files
        self.description = description
        self.nominal_fps = fps if fps is not None else DEFAULT_FPS
        self.frame_count = len(files)
        self.time_source = "frame_rate" if fps is None else "forced_fps"
        self._first = self._read(files[0])

    def _read(self, path: Path) -> NDArray[np.uint8]:
        _check_image_header(path)
        image = self._cv2.imread(str(path), self._cv2.IMREAD_COLOR)
        if image is None:
            raise VisionError(f"{path}: cannot read this file as an image")
        out: NDArray[np.uint8] = image
        return out

    def __iter__(self) -> Iterator[Frame]:
        fps = self.nominal_fps or DEFAULT_FPS
        for index, path in enumerate(self._files):
            image = self._first if index == 0 else self._read(path)
            yield Frame(index, index / fps, image)


class _Capture(FrameSource):
    def __init__(self, target: str | int, description: str, fps: float | None, live: bool) -> None:
        cv2 = require_cv2()
        self._cv2 = cv2
        self.description = description
        self._live = live
        self._forced_fps = fps
        cap = cv2.VideoCapture(target)
        if not cap.isOpened():
            cap.release()
            what = "cannot open this camera" if live else "cannot open this file as a video"
            raise VisionError(f"{description}: {what}")
        self._cap: Any = cap
        reported = float(cap.get(cv2.CAP_PROP_FPS) or 0.0)
        self.nominal_fps = fps if fps is not None else (reported if reported > 0 else None)
        count = int(cap.get(cv2.CAP_PROP_FRAME_COUNT) or 0)
        self.frame_count = count if count > 0 and not live else None
        ok, image = cap.read()
        if not ok or image is None:
            self.close()
            what = (
                "the camera delivered no frame" if live else "no frame could be read (not a video?)"
            )
            raise VisionError(f"{description}: {what}")
        self._t0 = time.monotonic()
        self._first: NDArray[np.uint8] | None = image
        self._first_msec = float(cap.get(cv2.CAP_PROP_POS_MSEC))

    def close(self) -> None:
        cap = getattr(self, "_cap", None)
        if cap is not None:
            cap.release()
            self._cap = None

    def _time(self, index: int, msec: float, previous: float | None) -> tuple[float, bool]:
        """``(t_s, timestamps_still_trusted)`` for frame ``index``."""
        if self._forced_fps is not None:
            self.time_source = "forced_fps"
            return index / self._forced_fps, False
        if self._live:
            self.time_source = "clock"
            return time.monotonic() - self._t0, True
        t = msec / 1000.0
        ok = np.isfinite(t) and t >= 0 and (previous is None or t > previous)
        if ok and previous is not None and self.nominal_fps:
            step = (t - previous) * self.nominal_fps
            ok = 0.25 <= step <= 4.0
        if ok:
            self.time_source = "timestamps"
            return t, True
        self.time_source = "frame_rate"
        rate = self.nominal_fps or DEFAULT_FPS
        # continue from the last trusted time, so that t_s never steps back
        return (index / rate if previous is None else previous + 1.0 / rate), False

    def __iter__(self) -> Iterator[Frame]:
        cv2 = self._cv2
        if self._first is None:
            raise VisionError(f"{self.description}: this source was already read")
        image: NDArray[np.uint8] | None = self._first
        self._first = None
        msec = self._first_msec
        trusted = True
        previous: float | None = None
        index = 0
        while image is not None:
            if trusted:
                t, trusted = self._time(index, msec, previous)
            elif self._forced_fps is not None:
                t = index / self._forced_fps
            else:  # once a timestamp was not trustworthy, use the frame rate for the rest
                t = (previous or 0.0) + 1.0 / (self.nominal_fps or DEFAULT_FPS)
            previous = t
            yield Frame(index, t, image)
            index += 1
            if self._cap is None:
                return
            ok, nxt = self._cap.read()
            if not ok or nxt is None:
                return
            image = nxt
            msec = float(self._cap.get(cv2.CAP_PROP_POS_MSEC))


def open_source(source: str | Path, *, fps: float | None = None) -> FrameSource:
    """Open a video file, a camera index, a folder of images or one image.

    Parameters
    ----------
    source : str or Path
        An all-digit string (camera index), a folder, an image file or a video file.
    fps : float, optional
        Frame rate for timestamps; when given, ``t_s = index / fps`` for every source.

    Returns
    -------
    FrameSource
        Iterable of :class:`Frame`; close it or use it as a context manager.

    Raises
    ------
    VisionError
        The path does not exist, the folder holds no images, or the file/camera cannot be read.
    ConfigError
        ``fps`` is not a positive number.
    """
    if fps is not None and not (np.isfinite(fps) and fps > 0):
        raise ConfigError(f"fps must be > 0, got {fps}")
    text = str(source)
    if isinstance(source, str) and text.isdigit():
        if not (text.isascii() and len(text) <= 3):
            raise VisionError(
                f"camera index: must be an integer 0..999, got {text[:24]!r}"
                + ("..." if len(text) > 24 else "")
            )
        return _Capture(int(text), f"camera {int(text)}", fps, live=True)
    path = Path(source)
    if not path.exists():
        raise VisionError(f"{path}: no such file or folder")
    mode = path.stat().st_mode
    if stat.S_ISFIFO(mode) or stat.S_ISSOCK(mode):
        raise VisionError(f"{path}: a FIFO or socket, not a video, image or folder")
    if path.is_dir():
        files = sorted(
            (p for p in path.iterdir() if p.is_file() and p.suffix.lower() in IMAGE_SUFFIXES),
            key=lambda p: p.name,
        )
        if not files:
            kinds = " ".join(sorted(IMAGE_SUFFIXES))
            raise VisionError(f"{path}: folder has no images ({kinds})")
        return _ImageFiles(files, str(path), fps)
    if path.suffix.lower() in IMAGE_SUFFIXES:
        return _ImageFiles([path], str(path), fps)
    return _Capture(str(path), str(path), fps, live=False)
