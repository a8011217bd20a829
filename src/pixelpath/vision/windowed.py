"""Detection where the robots are: ArUco detection in windows around each marker's predicted position.

Most of a frame holds no marker, yet a full-frame ``detectMarkers`` thresholds, traces and filters
all of it. :class:`WindowedDetector` wraps a :class:`~pixelpath.vision.detect.MarkerDetector` and,
once it has seen the markers, detects only in a window around each marker's predicted position,
with a full-frame pass

* every ``full_every`` frames (new markers appear only then, at the latest),
* whenever a tracked marker is not found in its window (lost: moved faster than predicted, occluded,
  left the image), in the same frame,
* whenever fewer markers are tracked than ``expected`` (a new one may appear), and on the first frame.

**Why the windows give the same detections as the full frame.** Every step of OpenCV's detector that
decides whether and where a marker is depends only on a neighbourhood of the marker, except two
parameters that are relative to the image size: the perimeter bounds ``min/maxMarkerPerimeterRate``
(fractions of the image's larger side). Each window therefore gets a detector whose rates are
rescaled so that the absolute bounds in pixels are the full frame's (detectors are cached per window
size, which is rounded up to a multiple of 16 px). The neighbourhoods are:
the adaptive threshold (a window of up to ``adaptive_window_max_px``, so a pixel's binary value
depends on pixels up to half of that away), the corner refinement (``cornerSubPix`` in a window of
``refine_window_px``), and the bits sampled inside the marker. A window is the marker's predicted
bounding box, grown by the prediction uncertainty and by a margin of
``adaptive_window_max_px // 2 + refine_window_px + 4`` px, so every pixel those steps read is the
same as in the full frame; a detection is accepted only when its corners lie at least that margin
inside the window (others would have been computed from a cut neighbourhood) and windows that
overlap are merged. One more thing differs with the window's position: ``cornerSubPix`` iterates in
float32 on absolute coordinates, so where it stops depends on rounding unless it converges; the
detector's default stopping rule (0.001 px, :class:`~pixelpath.vision.detect.DetectorConfig`) makes
it converge. The tests check on rendered sequences that the corners equal the full frame's within
0.01 px (0.0007 px measured; 0.024 px with OpenCV's default 0.1 px stopping rule).

Prediction: constant velocity in the image from the marker's last two detections (per frame);
uncertainty ``base_uncertainty_px + speed_factor * |velocity|``.
"""

from __future__ import annotations

from collections.abc import Collection
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from pixelpath._types import FloatArray
from pixelpath.errors import ConfigError
from pixelpath.vision.detect import (
    Detections,
    DetectorConfig,
    MarkerDetector,
    detections_from_opencv,
)

__all__ = ["WindowStats", "WindowedDetector"]


_QUANTUM_PX = 16


@dataclass(frozen=True, slots=True)
class WindowStats:
    """How a :class:`WindowedDetector` ran so far: frames with a full pass / windows only."""

    full_frames: int = 0
    windowed_frames: int = 0
    windows: int = 0


class WindowedDetector:
    """ArUco detection in windows around each tracked marker, with periodic full-frame passes.

    Parameters
    ----------
    detector : MarkerDetector
        The detector (its configuration, dictionary and allowed ids are used in every window).
    full_every : int
        A full-frame pass at least every this many frames (1: always full frame).
    expected : collection of int, optional
        The marker ids that may be in view (a robot's id set): while any of them is not tracked,
        every frame is a full pass (a new one may appear). None: only ``full_every`` looks for new
        markers.
    base_uncertainty_px : float
        Prediction uncertainty of a marker that does not move [px].
    speed_factor : float
        Extra uncertainty per pixel of motion per frame.
    """

    def __init__(
        self,
        detector: MarkerDetector,
        *,
        full_every: int = 10,
        expected: Collection[int] | None = None,
        base_uncertainty_px: float = 8.0,
        speed_factor: float = 1.0,
    ) -> None:
        if isinstance(full_every, bool) or int(full_every) != full_every or full_every < 1:
            raise ConfigError(f"full_every must be an integer >= 1, got {full_every}")
        if not (np.isfinite(base_uncertainty_px) and base_uncertainty_px >= 0):
            raise ConfigError(f"base_uncertainty_px must be >= 0, got {base_uncertainty_px}")
        if not (np.isfinite(speed_factor) and speed_factor >= 0):
            raise ConfigError(f"speed_factor must be >= 0, got {speed_factor}")
        self._detector = detector
        self._cv2 = detector._cv2
        self._full_every = int(full_every)
        self._expected = None if expected is None else frozenset(int(i) for i in expected)
        self._base = float(base_uncertainty_px)
        self._speed = float(speed_factor)
        cfg: DetectorConfig = detector.config
        self.margin_px = cfg.largest_adaptive_window_px // 2 + cfg.refine_window_px + 4
        self._cache: dict[tuple[int, int], object] = {}
        self._last: dict[int, FloatArray] = {}  # id -> corners (4, 2)
        self._velocity: dict[int, FloatArray] = {}  # id -> centre motion per frame (2,)
        self._since_full = 0
        self._full = self._windowed = self._n_windows = 0
        self._frame_size: tuple[int, int] | None = None

    @property
    def stats(self) -> WindowStats:
        """Counts of full-frame and window-only frames so far."""
        return WindowStats(self._full, self._windowed, self._n_windows)

    def reset(self) -> None:
        """Forget every track (the next frame is a full pass)."""
        self._last.clear()
        self._velocity.clear()

    # ------------------------------------------------------------------ windows
    def _window_detector(self, width: int, height: int) -> object:
        key = (width, height)
        det = self._cache.get(key)
        if det is None:
            cv2 = self._cv2
            fw, fh = self._frame_size or (width, height)
            full = self._detector._params
            params = cv2.aruco.DetectorParameters()
            for name in dir(full):
                if not name.startswith("_") and not callable(getattr(full, name)):
                    setattr(params, name, getattr(full, name))
            scale = max(fw, fh) / max(width, height)
            params.minMarkerPerimeterRate = full.minMarkerPerimeterRate * scale
            params.maxMarkerPerimeterRate = full.maxMarkerPerimeterRate * scale
            det = cv2.aruco.ArucoDetector(self._detector._dictionary, params)
            self._cache[key] = det
        return det

    def _windows(self, width: int, height: int) -> list[tuple[int, int, int, int]]:
        boxes: list[list[float]] = []
        for marker_id, corners in self._last.items():
            v = self._velocity.get(marker_id, np.zeros(2))
            pred = corners + v
            grow = self._base + self._speed * float(np.hypot(*v)) + self.margin_px
            lo = pred.min(axis=0) - grow
            hi = pred.max(axis=0) + grow
            boxes.append([lo[0], lo[1], hi[0], hi[1]])
        # merge overlapping boxes until none overlap
        merged = True
        while merged and len(boxes) > 1:
            merged = False
            for i in range(len(boxes)):
                for j in range(i + 1, len(boxes)):
                    a, b = boxes[i], boxes[j]
                    if a[0] <= b[2] and b[0] <= a[2] and a[1] <= b[3] and b[1] <= a[3]:
                        boxes[i] = [
                            min(a[0], b[0]),
                            min(a[1], b[1]),
                            max(a[2], b[2]),
                            max(a[3], b[3]),
                        ]
                        del boxes[j]
                        merged = True
                        break
                if merged:
                    break
        out = []
        for x0f, y0f, x1f, y1f in boxes:
            # round the size up to the quantum (few cached detectors), keep inside the image
            w = min(width, int(np.ceil((x1f - x0f + 1) / _QUANTUM_PX)) * _QUANTUM_PX)
            h = min(height, int(np.ceil((y1f - y0f + 1) / _QUANTUM_PX)) * _QUANTUM_PX)
            cx, cy = 0.5 * (x0f + x1f), 0.5 * (y0f + y1f)
            x0 = int(np.clip(round(cx - w / 2), 0, width - w))
            y0 = int(np.clip(round(cy - h / 2), 0, height - h))
            out.append((x0, y0, w, h))
        return out

    # ------------------------------------------------------------------ detection
    def detect(self, image: ArrayLike) -> Detections:
        """Detect markers in one frame of a sequence (windows where possible).

        Parameters
        ----------
        image : array_like, shape (H, W) or (H, W, 3), uint8

        Returns
        -------
        Detections
            The markers found; with windows only, the tracked markers found in their windows.
        """
        gray = self._detector._gray(image)
        height, width = gray.shape
        if self._frame_size != (width, height):
            self._frame_size = (width, height)
            self._cache.clear()
            self.reset()
        need_full = (
            not self._last
            or self._since_full + 1 >= self._full_every
            or (self._expected is not None and not self._expected <= set(self._last))
        )
        det = None if need_full else self._detect_windows(gray, width, height)
        if det is None:
            det = self._detector.detect(gray)
            self._since_full = 0
            self._full += 1
        else:
            self._since_full += 1
            self._windowed += 1
        self._update_tracks(det)
        return det

    def _detect_windows(
        self, gray: NDArray[np.uint8], width: int, height: int
    ) -> Detections | None:
        """Detections from the windows, or None when a tracked marker was not found (go full)."""
        windows = self._windows(width, height)
        m = self.margin_px
        ids: list[int] = []
        corners: list[FloatArray] = []
        not_allowed = 0
        for x0, y0, w, h in windows:
            crop = gray[y0 : y0 + h, x0 : x0 + w]
            c, i, _ = self._window_detector(w, h).detectMarkers(crop)  # type: ignore[attr-defined]
            found = self._detector._filter(detections_from_opencv(c, i))
            not_allowed += found.not_allowed
            for marker_id, quad in zip(found.ids.tolist(), found.corners_px, strict=True):
                lo, hi = quad.min(axis=0), quad.max(axis=0)
                # accept only markers whose neighbourhood lies inside the window (or the image)
                inner = (
                    (lo[0] >= m or x0 == 0)
                    and (lo[1] >= m or y0 == 0)
                    and (hi[0] <= w - 1 - m or x0 + w == width)
                    and (hi[1] <= h - 1 - m or y0 + h == height)
                )
                if inner:
                    ids.append(marker_id)
                    corners.append(quad + np.array([x0, y0], dtype=np.float64))
        self._n_windows += len(windows)
        if not set(self._last) <= set(ids):
            return None
        if not ids:
            return Detections.empty()
        return Detections(np.array(ids), np.stack(corners), not_allowed)

    def _update_tracks(self, det: Detections) -> None:
        seen: dict[int, list[FloatArray]] = {}
        for marker_id, quad in zip(det.ids.tolist(), det.corners_px, strict=True):
            seen.setdefault(marker_id, []).append(quad)
        new_last: dict[int, FloatArray] = {}
        for marker_id, quads in seen.items():
            if len(quads) != 1:  # a duplicate id: no single track, look again next frame
                continue
            quad = np.array(quads[0])
            old = self._last.get(marker_id)
            if old is not None:
                self._velocity[marker_id] = quad.mean(axis=0) - old.mean(axis=0)
            else:
                self._velocity.pop(marker_id, None)
            new_last[marker_id] = quad
        for marker_id in set(self._velocity) - set(new_last):
            del self._velocity[marker_id]
        self._last = new_last
