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

import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Literal

import numpy as np
from numpy.typing import ArrayLike, NDArray

from pixelpath._types import FloatArray
from pixelpath.errors import ConfigError
from pixelpath.vision._cv import aruco_dictionary, require_cv2

__all__ = [
    "DEFAULT_DICTIONARY",
    "Detections",
    "DetectorConfig",
    "MarkerDetector",
    "RefineMethod",
    "load_dictionary_file",
]

DEFAULT_DICTIONARY = "DICT_5X5_50"
"""The tracker's default dictionary (the evidence is in docs/vision.md, "Choosing a dictionary")."""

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
    not_allowed : int
        Markers found whose id is not in the detector's ``allowed_ids`` (dropped, only counted).
    """

    ids: IntArray
    corners_px: FloatArray
    not_allowed: int = 0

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


def _dictionary_name(name: str) -> str:
    """Canonical (OpenCV) spelling of a predefined dictionary name, matched case-insensitively."""
    cv2 = require_cv2()
    names = {n.upper(): n for n in dir(cv2.aruco) if n.startswith("DICT_")}
    if not isinstance(name, str):
        raise ConfigError(f"dictionary must be a string, got {type(name).__name__}")
    key = name.strip().upper()
    if not key.startswith("DICT_"):
        key = "DICT_" + key
    if key not in names:
        raise ConfigError(
            f"dictionary must be one of {', '.join(sorted(names.values()))}; got {name!r}"
        )
    return names[key]


def load_dictionary_file(path: str | Path) -> Any:
    """A custom ArUco dictionary from a file in OpenCV's dictionary format (``.yml/.yaml/.json``).

    The format is what ``cv2.aruco.Dictionary.writeDictionary`` writes and ``readDictionary``
    reads: ``nmarkers`` (int), ``markersize`` (bits a side, without the border), ``maxCorrectionBits``
    (int), and ``marker_0 .. marker_{nmarkers-1}``, each a string of ``markersize**2`` characters
    ``0``/``1`` read row by row (1 = white), e.g. in JSON::

        {"nmarkers": 2, "markersize": 4, "maxCorrectionBits": 1,
         "marker_0": "1011010100110010", "marker_1": "0000111110011010"}

    Marker ids are the indices ``0 .. nmarkers - 1``.

    Raises
    ------
    ConfigError
        One line naming the file and the field.
    """
    cv2 = require_cv2()
    path = Path(path)
    if path.suffix.lower() not in (".yml", ".yaml", ".json"):
        raise ConfigError(
            f"--dictionary-file {path}: must be .yml, .yaml or .json, got {path.suffix!r}"
        )
    if not path.is_file():
        raise ConfigError(f"--dictionary-file {path}: no such file")
    try:
        fs = cv2.FileStorage(str(path), cv2.FILE_STORAGE_READ)
    except cv2.error as exc:
        raise ConfigError(f"{path}: not a readable OpenCV YAML/JSON file ({exc.err})") from exc
    try:
        if not fs.isOpened():
            raise ConfigError(f"{path}: not a readable OpenCV YAML/JSON file")
        root = fs.root()

        def integer(key: str, low: int, high: int) -> int:
            node = fs.getNode(key)
            if node.empty() or not node.isInt():
                raise ConfigError(f"{path}: {key}: must be an integer in [{low}, {high}]")
            v = int(node.real())
            if not low <= v <= high:
                raise ConfigError(f"{path}: {key}: must be an integer in [{low}, {high}], got {v}")
            return v

        n = integer("nmarkers", 1, 100000)
        size = integer("markersize", 2, 16)
        integer("maxCorrectionBits", 0, size * size)
        allowed = {"nmarkers", "markersize", "maxCorrectionBits"} | {
            f"marker_{i}" for i in range(n)
        }
        unknown = sorted(set(root.keys()) - allowed)
        if unknown:
            raise ConfigError(f"{path}: unknown key(s) {', '.join(unknown[:5])}")
        for i in range(n):
            node = fs.getNode(f"marker_{i}")
            text = node.string() if not node.empty() and node.isString() else None
            if text is None or len(text) != size * size or set(text) - {"0", "1"}:
                raise ConfigError(
                    f"{path}: marker_{i}: must be a string of {size * size} characters 0/1"
                )
        dictionary = cv2.aruco.Dictionary()
        if not dictionary.readDictionary(root):
            raise ConfigError(f"{path}: OpenCV could not read this dictionary")
    finally:
        fs.release()
    return dictionary


_POSITIVE = (
    "refine_window_cells",
    "refine_accuracy_px",
    "min_marker_perimeter_rate",
    "max_marker_perimeter_rate",
)


@dataclass(frozen=True, slots=True)
class DetectorConfig:
    """Everything that configures :class:`MarkerDetector` (validated; names as on the CLI).

    Attributes
    ----------
    dictionary : str
        OpenCV predefined dictionary name, case-insensitive (``"dict_4x4_50"``, ``"4x4_50"`` and
        ``"DICT_4X4_50"`` are the same); stored in OpenCV's spelling. Ignored when
        ``dictionary_file`` is given.
    dictionary_file : Path or None
        A custom dictionary in OpenCV's format (:func:`load_dictionary_file`).
    allowed_ids : frozenset of int or None
        Only these ids are reported; others are dropped and counted (``Detections.not_allowed``).
        None: every id of the dictionary.
    marker_size_m : float or None
        Side of the markers' black square [m] (for consumers that need the metric size; detection
        itself does not use it).
    refine : {"subpix", "none", "contour", "apriltag"}
        Corner refinement method.
    refine_window_px : int
        Largest half-size of the refinement window [px] (``cornerRefinementWinSize``).
    refine_window_cells : float
        Half-size of the window in marker cells (``relativeCornerRefinmentWinSize``), in (0, 2].
    refine_accuracy_px, refine_iterations : float, int
        Stop the refinement when a step is below ``refine_accuracy_px`` or after
        ``refine_iterations`` steps (``cornerRefinementMinAccuracy``, ``...MaxIterations``).
        pixelpath's 0.001 px / 100 (OpenCV's are 0.1 px / 30) runs ``cornerSubPix`` to convergence:
        with OpenCV's, where the iteration stops depends on float32 rounding of the absolute
        coordinates, and the same marker cropped out of the frame came out up to 0.024 px
        different; converged, 0.0007 px (the windowed detector relies on it), at no measurable cost.
    adaptive_window_min_px, adaptive_window_max_px, adaptive_window_step_px : int
        Range and step of the adaptive-threshold window sizes (``adaptiveThreshWinSize*``), odd
        sizes >= 3 (OpenCV's defaults 3, 23, 10).
    min_marker_perimeter_rate, max_marker_perimeter_rate : float
        Marker perimeter bounds as a fraction of the image's larger side (OpenCV's 0.03 and 4.0).
    error_correction_rate : float
        Fraction of the dictionary's correctable bits that may be corrected, in [0, 1] (OpenCV's
        0.6). Lower is fewer false ids and fewer recovered damaged markers.
    detect_inverted : bool
        Also accept white-on-black markers.
    """

    dictionary: str = DEFAULT_DICTIONARY
    dictionary_file: Path | None = None
    allowed_ids: frozenset[int] | None = None
    marker_size_m: float | None = None
    refine: RefineMethod = "subpix"
    refine_window_px: int = 5
    refine_window_cells: float = 0.5
    refine_accuracy_px: float = 0.001
    refine_iterations: int = 100
    adaptive_window_min_px: int = 3
    adaptive_window_max_px: int = 23
    adaptive_window_step_px: int = 10
    min_marker_perimeter_rate: float = 0.03
    max_marker_perimeter_rate: float = 4.0
    error_correction_rate: float = 0.6
    detect_inverted: bool = False

    def __post_init__(self) -> None:
        object.__setattr__(self, "dictionary", _dictionary_name(self.dictionary))
        if self.dictionary_file is not None:
            object.__setattr__(self, "dictionary_file", Path(self.dictionary_file))
        if self.allowed_ids is not None:
            ids = []
            for i in self.allowed_ids:
                if isinstance(i, bool) or int(i) != i or i < 0:
                    raise ConfigError(f"allowed_ids: must be integers >= 0, got {i!r}")
                ids.append(int(i))
            if not ids:
                raise ConfigError("allowed_ids: must list at least one id (or be None for all)")
            object.__setattr__(self, "allowed_ids", frozenset(ids))
        if self.marker_size_m is not None and not (
            math.isfinite(self.marker_size_m) and self.marker_size_m > 0
        ):
            raise ConfigError(f"marker_size_m must be > 0, got {self.marker_size_m}")
        if self.refine not in _REFINE:
            raise ConfigError(f"refine must be one of {', '.join(_REFINE)}; got {self.refine!r}")
        w = self.refine_window_px
        if isinstance(w, bool) or int(w) != w or w < 1:
            raise ConfigError(f"refine_window_px must be an integer >= 1, got {w}")
        if not 0 < self.refine_window_cells <= 2:
            raise ConfigError(
                f"refine_window_cells must be in (0, 2], got {self.refine_window_cells}"
            )
        lo, hi, step = (
            self.adaptive_window_min_px,
            self.adaptive_window_max_px,
            self.adaptive_window_step_px,
        )
        for name, v in (("adaptive_window_min_px", lo), ("adaptive_window_max_px", hi)):
            if isinstance(v, bool) or int(v) != v or v < 3 or v % 2 == 0:
                raise ConfigError(f"{name} must be an odd integer >= 3, got {v}")
        if hi < lo:
            raise ConfigError(
                f"adaptive_window_max_px must be >= adaptive_window_min_px ({lo}), got {hi}"
            )
        it = self.refine_iterations
        if isinstance(it, bool) or int(it) != it or it < 1:
            raise ConfigError(f"refine_iterations must be an integer >= 1, got {it}")
        if isinstance(step, bool) or int(step) != step or step < 1:
            raise ConfigError(f"adaptive_window_step_px must be an integer >= 1, got {step}")
        for name in _POSITIVE:
            v = getattr(self, name)
            if not (math.isfinite(v) and v > 0):
                raise ConfigError(f"{name} must be > 0, got {v}")
        if self.max_marker_perimeter_rate <= self.min_marker_perimeter_rate:
            raise ConfigError(
                "max_marker_perimeter_rate must be > min_marker_perimeter_rate "
                f"({self.min_marker_perimeter_rate}), got {self.max_marker_perimeter_rate}"
            )
        if not (math.isfinite(self.error_correction_rate) and 0 <= self.error_correction_rate <= 1):
            raise ConfigError(
                f"error_correction_rate must be in [0, 1], got {self.error_correction_rate}"
            )

    @property
    def largest_adaptive_window_px(self) -> int:
        """The largest adaptive-threshold window OpenCV uses (for the windowed detector's margin)."""
        lo, hi, step = (
            self.adaptive_window_min_px,
            self.adaptive_window_max_px,
            self.adaptive_window_step_px,
        )
        n = (hi - lo) // step
        return int(lo + n * step) | 1


class MarkerDetector:
    """Detects ArUco markers, with sub-pixel corner refinement.

    Parameters
    ----------
    dictionary : str
        OpenCV predefined dictionary name (case-insensitive), e.g. ``"DICT_4X4_50"``.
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

    :meth:`from_config` takes a full :class:`DetectorConfig` (allowed ids, a dictionary file,
    thresholds).

    Raises
    ------
    ConfigError
        For an unknown dictionary or refinement method.
    """

    def __init__(
        self,
        dictionary: str = DEFAULT_DICTIONARY,
        *,
        refine: RefineMethod = "subpix",
        subpix_window_px: int = 5,
        subpix_window_cells: float = 0.5,
        detect_inverted: bool = False,
    ) -> None:
        if refine not in _REFINE:
            raise ConfigError(f"refine must be one of {', '.join(_REFINE)}; got {refine!r}")
        if int(subpix_window_px) != subpix_window_px or subpix_window_px < 1:
            raise ConfigError(f"subpix_window_px must be an integer >= 1, got {subpix_window_px}")
        if not 0 < subpix_window_cells <= 2:
            raise ConfigError(f"subpix_window_cells must be in (0, 2], got {subpix_window_cells}")
        self._setup(
            DetectorConfig(
                dictionary=dictionary,
                refine=refine,
                refine_window_px=int(subpix_window_px),
                refine_window_cells=float(subpix_window_cells),
                detect_inverted=detect_inverted,
            )
        )

    @classmethod
    def from_config(cls, config: DetectorConfig) -> MarkerDetector:
        """A detector for a validated configuration."""
        self = cls.__new__(cls)
        self._setup(config)
        return self

    def _setup(self, cfg: DetectorConfig) -> None:
        cv2 = require_cv2()
        self._cv2 = cv2
        self.config = cfg
        if cfg.dictionary_file is not None:
            self._dictionary = load_dictionary_file(cfg.dictionary_file)
            self.dictionary_name = str(cfg.dictionary_file)
        else:
            self._dictionary = aruco_dictionary(cfg.dictionary)
            self.dictionary_name = cfg.dictionary
        self.refine: RefineMethod = cfg.refine
        size = self.dictionary_size
        if cfg.allowed_ids is not None and max(cfg.allowed_ids) >= size:
            bad = sorted(i for i in cfg.allowed_ids if i >= size)
            raise ConfigError(
                f"allowed_ids: ids {bad} are not in {self.dictionary_name} (ids 0..{size - 1})"
            )
        params = cv2.aruco.DetectorParameters()
        params.cornerRefinementMethod = getattr(cv2.aruco, _REFINE[cfg.refine])
        params.cornerRefinementWinSize = int(cfg.refine_window_px)
        params.relativeCornerRefinmentWinSize = float(cfg.refine_window_cells)
        params.cornerRefinementMinAccuracy = float(cfg.refine_accuracy_px)
        params.cornerRefinementMaxIterations = int(cfg.refine_iterations)
        params.detectInvertedMarker = bool(cfg.detect_inverted)
        params.adaptiveThreshWinSizeMin = int(cfg.adaptive_window_min_px)
        params.adaptiveThreshWinSizeMax = int(cfg.adaptive_window_max_px)
        params.adaptiveThreshWinSizeStep = int(cfg.adaptive_window_step_px)
        params.minMarkerPerimeterRate = float(cfg.min_marker_perimeter_rate)
        params.maxMarkerPerimeterRate = float(cfg.max_marker_perimeter_rate)
        params.errorCorrectionRate = float(cfg.error_correction_rate)
        self._params = params
        self._allowed = (
            None if cfg.allowed_ids is None else np.array(sorted(cfg.allowed_ids), dtype=np.int64)
        )
        self._detector = cv2.aruco.ArucoDetector(self._dictionary, params)

    @property
    def dictionary_size(self) -> int:
        """Number of ids in the dictionary (valid ids are ``0 .. size - 1``)."""
        return int(self._dictionary.bytesList.shape[0])

    @property
    def opencv_detector(self) -> Any:
        """The underlying ``cv2.aruco.ArucoDetector`` (for benchmarks and drawing)."""
        return self._detector

    def _gray(self, image: ArrayLike) -> NDArray[np.uint8]:
        img = np.asarray(image)
        if img.dtype != np.uint8:
            raise ConfigError(f"image must be uint8, got {img.dtype}")
        if img.ndim == 3 and img.shape[2] == 3:
            img = self._cv2.cvtColor(img, self._cv2.COLOR_BGR2GRAY)
        elif img.ndim == 3 and img.shape[2] == 1:
            img = img[..., 0]
        elif img.ndim != 2:
            raise ConfigError(f"image must have shape (H, W) or (H, W, 3), got {img.shape}")
        out: NDArray[np.uint8] = img
        return out

    def detect(self, image: ArrayLike) -> Detections:
        """Detect markers in one image.

        Parameters
        ----------
        image : array_like, shape (H, W) or (H, W, 3), uint8
            Grayscale or BGR frame (BGR is converted to gray here).

        Returns
        -------
        Detections
            Only allowed ids (if the configuration restricts them); the others are counted in
            ``not_allowed``.
        """
        corners, ids, _rejected = self._detector.detectMarkers(self._gray(image))
        return self._filter(detections_from_opencv(corners, ids))

    def _filter(self, det: Detections) -> Detections:
        if self._allowed is None or len(det) == 0:
            return det
        keep = np.isin(det.ids, self._allowed)
        if keep.all():
            return det
        return Detections(det.ids[keep], det.corners_px[keep], int(np.count_nonzero(~keep)))


def detections_from_opencv(corners: Any, ids: Any) -> Detections:
    """Convert ``detectMarkers``' output (tuple of ``(1, 4, 2)`` float32, ``(N, 1)`` int) once."""
    if ids is None or len(corners) == 0:
        return Detections.empty()
    c = np.asarray(corners, dtype=np.float64).reshape(-1, 4, 2)
    return Detections(np.asarray(ids, dtype=np.int64).reshape(-1), c)
