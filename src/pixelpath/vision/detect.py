"""ArUco marker detection: OpenCV's ``ArucoDetector`` behind a small typed interface.

:class:`MarkerDetector` is the only place the detector is configured and called; it converts
OpenCV's per-marker ``(1, 4, 2)`` float32 corner arrays to one ``(N, 4, 2)`` float64 array, in
OpenCV's corner order TL, TR, BR, BL, in pixelpath's pixel convention (origin at the centre of the
top-left pixel, u right, v down — the same as OpenCV's, so no offset is applied).

Corner refinement defaults to ``"subpix"`` (``cv2.cornerSubPix`` on the contour corners), with the
search window set to half a marker cell (at most 5 px half-size). On rendered 1280x720 frames with
blur, noise and JPEG, markers of 30-37 px, that puts the tracked point (the diagonal intersection)
at 0.04 px mean error, 0.15 px worst of 150, and the heading at 0.14° mean, 0.4° worst. OpenCV's
default window of 0.3 cells (1-2 px on such markers) is a little worse on average and has outliers
near 1 px where a white inner cell touches a corner of the border; ``"none"`` and ``"contour"`` are
biased by about half a pixel; ``"apriltag"`` costs tens of milliseconds a frame.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Literal

import numpy as np
from numpy.typing import ArrayLike, NDArray

from pixelpath.errors import ConfigError
from pixelpath.vision._cv import aruco_dictionary, require_cv2

__all__ = ["Detections", "MarkerDetector", "RefineMethod"]

FloatArray = NDArray[np.float64]
IntArray = NDArray[np.int64]
RefineMethod = Literal["none", "subpix", "contour", "apriltag"]

_REFINE = {
    "none": "CORNER_REFINE_NONE",
    "subpix": "CORNER_REFINE_SUBPIX",
    "contour": "CORNER_REFINE_CONTOUR",
    "apriltag": "CORNER_REFINE_APRILTAG",
}


@dataclass(frozen=True, slots=True)
class Detections:
    """The markers found in one image (arrays copied and read-only).

    Attributes
    ----------
    ids : ndarray of int, shape (N,)
        Marker ids, in OpenCV's detection order (not sorted; an id may repeat).
    corners_px : ndarray, shape (N, 4, 2)
        Corners TL, TR, BR, BL of each marker's outer black square [px].
    """

    ids: IntArray
    corners_px: FloatArray

    def __post_init__(self) -> None:
        ids = np.array(self.ids, dtype=np.int64, copy=True).reshape(-1)
        corners = np.array(self.corners_px, dtype=np.float64, copy=True)
        if corners.size == 0:
            corners = corners.reshape(0, 4, 2)
        if corners.shape != (ids.shape[0], 4, 2):
            raise ConfigError(
                f"detections: corners_px must have shape ({ids.shape[0]}, 4, 2) for "
                f"{ids.shape[0]} ids, got {corners.shape}"
            )
        ids.flags.writeable = False
        corners.flags.writeable = False
        object.__setattr__(self, "ids", ids)
        object.__setattr__(self, "corners_px", corners)

    @classmethod
    def empty(cls) -> Detections:
        """No markers."""
        return cls(np.zeros(0, dtype=np.int64), np.zeros((0, 4, 2)))

    def __len__(self) -> int:
        return int(self.ids.shape[0])


class MarkerDetector:
    """Detects ArUco markers of one predefined dictionary, with sub-pixel corner refinement.

    Parameters
    ----------
    dictionary : str
        OpenCV predefined dictionary name, e.g. ``"DICT_4X4_50"``.
    refine : {"subpix", "none", "contour", "apriltag"}
        Corner refinement method (``cornerRefinementMethod``).
    subpix_window_px : int
        Largest half-size of the ``cornerSubPix`` search window [px] (``cornerRefinementWinSize``).
    subpix_window_cells : float
        Half-size of the search window in marker cells (``relativeCornerRefinmentWinSize``); the
        window used is ``clip(round(subpix_window_cells * cell_px), 1, subpix_window_px)``.
    detect_inverted : bool
        Also accept white-on-black markers (``detectInvertedMarker``); off by default since it
        doubles the chances of a false identity on textured floors.

    Raises
    ------
    ConfigError
        For an unknown dictionary or refinement method.
    """

    def __init__(
        self,
        dictionary: str = "DICT_4X4_50",
        *,
        refine: RefineMethod = "subpix",
        subpix_window_px: int = 5,
        subpix_window_cells: float = 0.5,
        detect_inverted: bool = False,
    ) -> None:
        cv2 = require_cv2()
        if refine not in _REFINE:
            raise ConfigError(f"refine must be one of {', '.join(_REFINE)}; got {refine!r}")
        if int(subpix_window_px) != subpix_window_px or subpix_window_px < 1:
            raise ConfigError(f"subpix_window_px must be an integer >= 1, got {subpix_window_px}")
        if not 0 < subpix_window_cells <= 2:
            raise ConfigError(f"subpix_window_cells must be in (0, 2], got {subpix_window_cells}")
        self._cv2 = cv2
        self.dictionary_name = dictionary
        self.refine: RefineMethod = refine
        self._dictionary = aruco_dictionary(dictionary)
        params = cv2.aruco.DetectorParameters()
        params.cornerRefinementMethod = getattr(cv2.aruco, _REFINE[refine])
        params.cornerRefinementWinSize = int(subpix_window_px)
        params.relativeCornerRefinmentWinSize = float(subpix_window_cells)
        params.detectInvertedMarker = bool(detect_inverted)
        self._params = params
        self._detector = cv2.aruco.ArucoDetector(self._dictionary, params)

    @property
    def dictionary_size(self) -> int:
        """Number of ids in the dictionary (valid ids are ``0 .. size - 1``)."""
        return int(self._dictionary.bytesList.shape[0])

    @property
    def opencv_detector(self) -> Any:
        """The underlying ``cv2.aruco.ArucoDetector`` (for benchmarks and drawing)."""
        return self._detector

    def detect(self, image: ArrayLike) -> Detections:
        """Detect markers in one image.

        Parameters
        ----------
        image : array_like, shape (H, W) or (H, W, 3), uint8
            Grayscale or BGR frame (BGR is converted to gray here).

        Returns
        -------
        Detections
        """
        img = np.asarray(image)
        if img.dtype != np.uint8:
            raise ConfigError(f"image must be uint8, got {img.dtype}")
        if img.ndim == 3 and img.shape[2] == 3:
            img = self._cv2.cvtColor(img, self._cv2.COLOR_BGR2GRAY)
        elif img.ndim == 3 and img.shape[2] == 1:
            img = img[..., 0]
        elif img.ndim != 2:
            raise ConfigError(f"image must have shape (H, W) or (H, W, 3), got {img.shape}")
        corners, ids, _rejected = self._detector.detectMarkers(img)
        return detections_from_opencv(corners, ids)


def detections_from_opencv(corners: Any, ids: Any) -> Detections:
    """Convert ``detectMarkers``' output (tuple of ``(1, 4, 2)`` float32, ``(N, 1)`` int) once."""
    if ids is None or len(corners) == 0:
        return Detections.empty()
    c = np.asarray(corners, dtype=np.float64).reshape(-1, 4, 2)
    return Detections(np.asarray(ids, dtype=np.int64).reshape(-1), c)
