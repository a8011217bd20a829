"""Moving camera: register each frame to a reference image through fixed landmarks (docs/math.md §8).

Fixed markers (landmarks, no three collinear) are detected in every frame. Their corners in the
frame and in the reference image give a homography ``frame_to_reference`` ``S_k`` with
``c_ref ~ S_k c_k``, estimated with ``cv2.findHomography`` (RANSAC or MAGSAC, so a misdetected
corner cannot pull it). Each frame is registered to the reference *directly*, never chained frame to
frame, so errors do not accumulate. Robot positions are then mapped into the reference image
(:func:`map_points`) and the observer, the controller, the waypoints and the calibration all stay
those of the reference camera.

The homography is exact for points on the landmarks' plane. Robot markers sit at ``marker_height``
above the floor: under a camera that only rotates (sways about its optical centre) every plane maps
by the same homography and the mapping is exact; a camera that translates by ``d`` adds a parallax
error of about ``d * h / (Z - h)`` on the ground (``h`` the marker height, ``Z`` the camera height),
e.g. 1 mm (0.4 px at 400 px/m) for 5 cm of sway at 2.5 m. Landmarks mounted at the markers' height
remove it.

Velocities need the camera-motion term of docs/math.md §8; feed the mapped *positions* to the observer
instead, as recommended there.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Literal

import numpy as np
from numpy.typing import ArrayLike

from pixelpath._types import FloatArray
from pixelpath.errors import ConfigError
from pixelpath.geometry.homography import apply_homography
from pixelpath.vision._cv import require_cv2
from pixelpath.vision.detect import Detections
from pixelpath.vision.markers import marker_center_px, pushforward_heading_rad

__all__ = ["StabilizeMethod", "Stabilizer", "map_headings", "map_points"]

StabilizeMethod = Literal["ransac", "magsac", "lstsq"]

MIN_LANDMARKS = 4


def map_points(frame_to_reference: ArrayLike, points_px: ArrayLike) -> FloatArray:
    """Map image points of a frame into the reference image, ``pi(S [p; 1])``.

    Parameters
    ----------
    frame_to_reference : array_like, shape (3, 3)
        Homography ``S`` from the frame to the reference image.
    points_px : array_like, shape (..., 2)
        Points in the frame [px].

    Returns
    -------
    ndarray, shape (..., 2)
        The points in the reference image [px].
    """
    return apply_homography(frame_to_reference, points_px)


def map_headings(
    frame_to_reference: ArrayLike, points_px: ArrayLike, heading_img_rad: ArrayLike
) -> FloatArray:
    """Map image headings at given points of a frame into the reference image.

    The direction of the derivative of ``S`` at each point along ``(cos h, sin h)``.

    Parameters
    ----------
    frame_to_reference : array_like, shape (3, 3)
    points_px : array_like, shape (..., 2)
        Where the headings are measured, in the frame [px].
    heading_img_rad : array_like, shape (...)
        ``atan2(dv, du)`` in the frame [rad].

    Returns
    -------
    ndarray, shape (...)
        ``atan2(dv, du)`` in the reference image [rad].
    """
    h = np.asarray(heading_img_rad, dtype=np.float64)
    d = np.stack([np.cos(h), np.sin(h)], axis=-1)
    return pushforward_heading_rad(frame_to_reference, points_px, d)


class Stabilizer:
    """Estimates ``frame_to_reference`` homographies from landmark markers.

    Parameters
    ----------
    landmark_ids : sequence of int
        Marker ids of the fixed landmarks (distinct).
    reference_px : array_like, shape (L, 4, 2) or (L, 2)
        Each landmark's four corners (TL, TR, BR, BL) or its centre in the reference image [px], in
        the order of ``landmark_ids``. With corners every visible landmark contributes four
        correspondences; with centres one (the diagonal intersection of the detected corners).
    method : {"ransac", "magsac", "lstsq"}
        ``cv2.findHomography`` method: RANSAC, USAC_MAGSAC, or plain least squares over all points.
    reproj_px : float
        Inlier threshold of RANSAC / MAGSAC [px].

    Raises
    ------
    ConfigError
        For fewer than 4 landmarks, repeated ids, or a shape mismatch.
    """

    def __init__(
        self,
        landmark_ids: Sequence[int],
        reference_px: ArrayLike,
        *,
        method: StabilizeMethod = "ransac",
        reproj_px: float = 3.0,
    ) -> None:
        self._cv2 = require_cv2()
        ids = [int(i) for i in landmark_ids]
        if len(set(ids)) != len(ids):
            raise ConfigError(f"landmark_ids must be distinct, got {ids}")
        if len(ids) < MIN_LANDMARKS:
            raise ConfigError(
                f"stabilisation needs at least {MIN_LANDMARKS} landmarks, got {len(ids)}"
            )
        ref = np.asarray(reference_px, dtype=np.float64)
        if ref.shape not in ((len(ids), 4, 2), (len(ids), 2)):
            raise ConfigError(
                f"reference_px must have shape ({len(ids)}, 4, 2) or ({len(ids)}, 2) for "
                f"{len(ids)} landmarks, got {ref.shape}"
            )
        if not np.all(np.isfinite(ref)):
            raise ConfigError("reference_px contains NaN or infinity")
        methods = {"ransac": "RANSAC", "magsac": "USAC_MAGSAC", "lstsq": None}
        if method not in methods:
            raise ConfigError(f"method must be one of {', '.join(methods)}; got {method!r}")
        if not (np.isfinite(reproj_px) and reproj_px > 0):
            raise ConfigError(f"reproj_px must be > 0, got {reproj_px}")
        name = methods[method]
        self._flag = 0 if name is None else getattr(self._cv2, name)
        self.method: StabilizeMethod = method
        self.reproj_px = float(reproj_px)
        self._ids = tuple(ids)
        self._index = {i: k for k, i in enumerate(ids)}
        ref = ref.copy()
        ref.flags.writeable = False
        self._reference = ref
        self._use_corners = ref.ndim == 3

    @classmethod
    def from_reference_frame(
        cls,
        detections: Detections,
        landmark_ids: Sequence[int],
        *,
        method: StabilizeMethod = "ransac",
        reproj_px: float = 3.0,
    ) -> Stabilizer:
        """Take the reference image to be the frame these detections come from.

        Landmarks missing from that frame (or detected twice) are left out of the set.

        Raises
        ------
        ConfigError
            When fewer than 4 of the landmarks are detected exactly once in the reference frame.
        """
        ids = [int(i) for i in landmark_ids]
        found: list[int] = []
        corners: list[FloatArray] = []
        for i in ids:
            hits = np.flatnonzero(detections.ids == i)
            if len(hits) == 1:
                found.append(i)
                corners.append(detections.corners_px[hits[0]])
        if len(found) < MIN_LANDMARKS:
            raise ConfigError(
                f"reference frame shows {len(found)} of the landmarks {ids} exactly once "
                f"({found}); stabilisation needs at least {MIN_LANDMARKS}"
            )
        return cls(found, np.array(corners), method=method, reproj_px=reproj_px)

    @property
    def landmark_ids(self) -> tuple[int, ...]:
        return self._ids

    @property
    def reference_px(self) -> FloatArray:
        """Reference corners (L, 4, 2) or centres (L, 2) [px], read-only."""
        return self._reference

    def correspondences(self, detections: Detections) -> tuple[FloatArray, FloatArray, int]:
        """Matched ``(frame_px (M, 2), reference_px (M, 2), landmarks used)`` for one frame.

        A landmark id detected more than once in the frame is ambiguous and left out.
        """
        ids = detections.ids
        frame: list[FloatArray] = []
        ref: list[FloatArray] = []
        used = 0
        for lid, k in self._index.items():
            hits = np.flatnonzero(ids == lid)
            if len(hits) != 1:
                continue
            c = detections.corners_px[hits[0]]
            used += 1
            if self._use_corners:
                frame.append(c)
                ref.append(self._reference[k])
            else:
                frame.append(marker_center_px(c)[None])
                ref.append(self._reference[k][None])
        if not frame:
            return np.zeros((0, 2)), np.zeros((0, 2)), 0
        return np.concatenate(frame), np.concatenate(ref), used

    def estimate(self, detections: Detections) -> FloatArray | None:
        """The homography from this frame to the reference image, or None.

        Parameters
        ----------
        detections : Detections
            The frame's markers (robots' markers are ignored).

        Returns
        -------
        ndarray, shape (3, 3), or None
            ``frame_to_reference`` scaled so that its [2, 2] entry is 1; None when fewer than 4
            landmarks are visible, or when the landmarks seen do not fix a homography (OpenCV finds
            no consistent model).
        """
        frame, ref, used = self.correspondences(detections)
        if used < MIN_LANDMARKS:
            return None
        cv2 = self._cv2
        src = frame.reshape(-1, 1, 2)
        dst = ref.reshape(-1, 1, 2)
        if self._flag == 0:
            h, _mask = cv2.findHomography(src, dst, 0)
        else:
            h, _mask = cv2.findHomography(src, dst, self._flag, self.reproj_px)
        if h is None:
            return None
        m = np.asarray(h, dtype=np.float64)
        if m.shape != (3, 3) or not np.all(np.isfinite(m)) or abs(m[2, 2]) < 1e-12:
            return None
        out: FloatArray = m / m[2, 2]
        return out
