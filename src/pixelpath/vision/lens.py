"""Lens calibration (OpenCV ChArUco + ``cv2.calibrateCamera``) and the lens model it produces.

A real camera's lens bends straight lines: a point that an ideal pinhole camera with matrix ``K``
would image at ``p`` is seen at ``distort(p)``. pixelpath uses OpenCV's radial/tangential model with
five coefficients ``(k1, k2, p1, p2, k3)``: with ``(x, y) = K^-1 p`` (normalised coordinates) and
``r^2 = x^2 + y^2``,

    x_d = x (1 + k1 r^2 + k2 r^4 + k3 r^6) + 2 p1 x y + p2 (r^2 + 2 x^2)
    y_d = y (1 + k1 r^2 + k2 r^4 + k3 r^6) + p1 (r^2 + 2 y^2) + 2 p2 x y

and ``distort(p) = K [x_d, y_d, 1]``. :meth:`LensModel.undistort_points` is the inverse
(``cv2.undistortPoints(..., P=K)``, iterated to 1e-9 px): it maps observed pixels back to the pixel
coordinates of the *ideal* camera with the same ``K``. With a lens model, pixelpath undistorts every
measurement (points, never whole images) before anything else sees it, so the paths, waypoints and
homographies all live in the ideal (undistorted) image; see docs/vision.md.

:func:`calibrate_lens` finds ChArUco corners in a set of views of a flat board, checks that the views
cover the problem (enough views, enough of the image, enough tilt variety) and solves for ``K`` and
the coefficients. A set that does not cover it raises :class:`~pixelpath.errors.CalibrationError`
whose message says what to add.

:func:`lens_to_dict` / :func:`lens_from_dict` are the ``lens`` object of calibration.json; they and
:meth:`LensModel.distort_points` are numpy only (OpenCV is imported by the functions that need it).
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from pixelpath._types import FloatArray
from pixelpath.errors import CalibrationError, ConfigError

if TYPE_CHECKING:
    from pixelpath.vision.detect import Detections, MarkerDetector

__all__ = [
    "BoardSpec",
    "CharucoView",
    "LensCalibration",
    "LensModel",
    "UndistortingDetector",
    "calibrate_lens",
    "detect_charuco",
    "lens_from_dict",
    "lens_to_dict",
    "undistort_detections",
]


DIST_NAMES = ("k1", "k2", "p1", "p2", "k3")
_LENS_KEYS = ("camera_matrix", "distortion", "image_size_px", "rms_px", "views")


def _ro(a: ArrayLike) -> FloatArray:
    out = np.array(a, dtype=np.float64, copy=True)
    out.flags.writeable = False
    return out


@dataclass(frozen=True, slots=True)
class LensModel:
    """Intrinsics and distortion of one camera at one image size (arrays read-only).

    Attributes
    ----------
    camera_matrix : ndarray, shape (3, 3)
        ``K = [[fx, s, cx], [0, fy, cy], [0, 0, 1]]`` [px] (pixel origin at the top-left pixel's
        centre, as OpenCV's).
    dist_coeffs : ndarray, shape (5,)
        ``(k1, k2, p1, p2, k3)``, OpenCV's order.
    image_size_px : (int, int)
        ``(width, height)`` the model was calibrated for.
    rms_px : float or None
        RMS reprojection error of the calibration [px] (None for a model given by hand).
    views : int
        Number of views used (0 for a model given by hand).
    """

    camera_matrix: FloatArray
    dist_coeffs: FloatArray
    image_size_px: tuple[int, int]
    rms_px: float | None = None
    views: int = 0

    def __post_init__(self) -> None:
        k = np.array(self.camera_matrix, dtype=np.float64)
        if k.shape != (3, 3) or not np.all(np.isfinite(k)):
            raise ConfigError(
                f"lens.camera_matrix must be a finite 3x3 matrix, got shape {k.shape}"
            )
        if not (k[0, 0] > 0 and k[1, 1] > 0) or k[1, 0] != 0 or k[2, 0] != 0 or k[2, 1] != 0:
            raise ConfigError(
                "lens.camera_matrix must be [[fx, s, cx], [0, fy, cy], [0, 0, 1]] with fx, fy > 0"
            )
        if k[2, 2] != 1:
            raise ConfigError(f"lens.camera_matrix[2][2] must be 1, got {k[2, 2]}")
        d = np.array(self.dist_coeffs, dtype=np.float64).reshape(-1)
        if d.shape != (5,) or not np.all(np.isfinite(d)):
            raise ConfigError(
                f"lens.dist_coeffs must be 5 finite numbers (k1, k2, p1, p2, k3), got {d.shape[0]}"
            )
        w, h = self.image_size_px
        if int(w) != w or int(h) != h or w <= 0 or h <= 0:
            raise ConfigError(f"lens.image_size_px must be 2 positive integers, got {(w, h)}")
        if self.rms_px is not None and not (math.isfinite(self.rms_px) and self.rms_px >= 0):
            raise ConfigError(f"lens.rms_px must be >= 0, got {self.rms_px}")
        if int(self.views) != self.views or self.views < 0:
            raise ConfigError(f"lens.views must be an integer >= 0, got {self.views}")
        object.__setattr__(self, "camera_matrix", _ro(k))
        object.__setattr__(self, "dist_coeffs", _ro(d))
        object.__setattr__(self, "image_size_px", (int(w), int(h)))
        object.__setattr__(self, "views", int(self.views))

    @classmethod
    def from_parameters(
        cls,
        *,
        fx_px: float,
        fy_px: float,
        cx_px: float,
        cy_px: float,
        image_size_px: tuple[int, int],
        k1: float = 0.0,
        k2: float = 0.0,
        p1: float = 0.0,
        p2: float = 0.0,
        k3: float = 0.0,
    ) -> LensModel:
        """A lens given by its focal lengths, principal point and coefficients (no skew)."""
        k = np.array([[fx_px, 0.0, cx_px], [0.0, fy_px, cy_px], [0.0, 0.0, 1.0]])
        return cls(k, np.array([k1, k2, p1, p2, k3]), image_size_px)

    @property
    def is_identity(self) -> bool:
        """All distortion coefficients are zero (undistortion changes nothing)."""
        return not np.any(self.dist_coeffs)

    def distort_points(self, points_px: ArrayLike) -> FloatArray:
        """Where the real camera sees points that the ideal camera sees at ``points_px``.

        Parameters
        ----------
        points_px : array_like, shape (..., 2)
            Ideal (undistorted) pixel coordinates [px].

        Returns
        -------
        ndarray, shape (..., 2)
            Observed (distorted) pixel coordinates [px] (the model of the module docstring).
        """
        p = np.asarray(points_px, dtype=np.float64)
        if p.shape[-1:] != (2,):
            raise ConfigError(f"points_px must have shape (..., 2), got {p.shape}")
        k = self.camera_matrix
        k1, k2, p1, p2, k3 = (float(v) for v in self.dist_coeffs)
        y = (p[..., 1] - k[1, 2]) / k[1, 1]
        x = (p[..., 0] - k[0, 2] - k[0, 1] * y) / k[0, 0]
        r2 = x * x + y * y
        radial = 1.0 + r2 * (k1 + r2 * (k2 + r2 * k3))
        xd = x * radial + 2.0 * p1 * x * y + p2 * (r2 + 2.0 * x * x)
        yd = y * radial + p1 * (r2 + 2.0 * y * y) + 2.0 * p2 * x * y
        out: FloatArray = np.stack(
            [k[0, 0] * xd + k[0, 1] * yd + k[0, 2], k[1, 1] * yd + k[1, 2]], axis=-1
        )
        return out

    def undistort_points(self, points_px: ArrayLike) -> FloatArray:
        """Pixel coordinates in the ideal camera (same ``K``) of observed points.

        ``cv2.undistortPoints(points, K, D, P=K)`` with its fixed-point iteration run to 1e-9 px
        (OpenCV's default of 5 iterations leaves tenths of a pixel near the corners of a wide-angle
        image). Non-finite points stay NaN.

        Parameters
        ----------
        points_px : array_like, shape (..., 2)
            Observed (distorted) pixel coordinates [px].

        Returns
        -------
        ndarray, shape (..., 2)
            Ideal pixel coordinates [px].
        """
        p = np.asarray(points_px, dtype=np.float64)
        if p.shape[-1:] != (2,):
            raise ConfigError(f"points_px must have shape (..., 2), got {p.shape}")
        if self.is_identity or p.size == 0:
            return p.copy()
        from pixelpath.vision._cv import require_cv2

        cv2 = require_cv2()
        flat = p.reshape(-1, 1, 2)
        ok = np.all(np.isfinite(flat), axis=-1).reshape(-1)
        out = np.full(flat.shape, np.nan)
        if np.any(ok):
            criteria = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 200, 1e-9)
            und = cv2.undistortPoints(
                np.ascontiguousarray(flat[ok]),
                self.camera_matrix,
                self.dist_coeffs,
                P=self.camera_matrix,
                criteria=criteria,
            )
            out[ok] = np.asarray(und, dtype=np.float64).reshape(-1, 1, 2)
        res: FloatArray = out.reshape(p.shape)
        return res


def undistort_detections(detections: Detections, lens: LensModel) -> Detections:
    """The same detections with every corner undistorted into the ideal camera's image.

    The centre and heading computed from the result (:mod:`pixelpath.vision.markers`) are then
    those of the ideal camera: undistort the points first, then do the geometry.
    """
    from pixelpath.vision.detect import Detections

    if len(detections) == 0 or lens.is_identity:
        return detections
    return Detections(
        detections.ids, lens.undistort_points(detections.corners_px), detections.not_allowed
    )


class UndistortingDetector:
    """A :class:`~pixelpath.vision.detect.MarkerDetector` whose detections are undistorted.

    ``detect(image)`` detects in the camera's (distorted) image and returns the corners in the
    ideal image (:func:`undistort_detections`), so a tracker, stabiliser or closed loop behind it
    works in the undistorted image. The image must have the lens's size.
    """

    def __init__(self, detector: MarkerDetector, lens: LensModel) -> None:
        self.detector = detector
        self.lens = lens

    def detect(self, image: ArrayLike) -> Detections:
        """Detect, then undistort (see the class docstring)."""
        shape = np.shape(image)
        if len(shape) < 2 or (int(shape[1]), int(shape[0])) != self.lens.image_size_px:
            w, h = self.lens.image_size_px
            raise ConfigError(f"image must be {w}x{h} for this lens, got shape {shape}")
        return undistort_detections(self.detector.detect(image), self.lens)

    def __getattr__(self, name: str) -> Any:  # dictionary_size, opencv_detector, ...
        return getattr(self.detector, name)


# --------------------------------------------------------------------------- serialisation
def lens_to_dict(lens: LensModel) -> dict[str, Any]:
    """The ``lens`` object of calibration.json (plain Python types)."""
    return {
        "camera_matrix": lens.camera_matrix.tolist(),
        "distortion": {k: float(v) for k, v in zip(DIST_NAMES, lens.dist_coeffs, strict=True)},
        "image_size_px": [lens.image_size_px[0], lens.image_size_px[1]],
        "rms_px": None if lens.rms_px is None else float(lens.rms_px),
        "views": lens.views,
    }


def _num(value: Any, field: str, source: str) -> float:
    if isinstance(value, bool) or not isinstance(value, int | float) or not math.isfinite(value):
        raise ConfigError(f"{source}: {field}: must be a finite number, got {value!r}")
    return float(value)


def lens_from_dict(doc: Any, *, source: str = "calibration.json", field: str = "lens") -> LensModel:
    """Validate a ``lens`` object (see :func:`lens_to_dict`) and build the :class:`LensModel`.

    Raises
    ------
    ConfigError
        One line naming the field, e.g. ``calibration.json: lens.distortion.k1: must be a finite
        number, got 'x'``.
    """

    def fail(name: str, message: str) -> ConfigError:
        return ConfigError(
            f"{source}: {field}.{name}: {message}" if name else f"{source}: {field}: {message}"
        )

    if not isinstance(doc, Mapping):
        raise fail("", f"must be an object, got {type(doc).__name__}")
    missing = [k for k in _LENS_KEYS if k not in doc]
    unknown = sorted(str(k) for k in doc if k not in _LENS_KEYS)
    if missing:
        raise fail("", f"missing key(s) {', '.join(missing)}")
    if unknown:
        raise fail("", f"unknown key(s) {', '.join(unknown)}; expected {', '.join(_LENS_KEYS)}")
    km = doc["camera_matrix"]
    if (
        not isinstance(km, list)
        or len(km) != 3
        or any(not isinstance(r, list) or len(r) != 3 for r in km)
    ):
        raise fail("camera_matrix", "must be a 3x3 list of numbers")
    k = np.array(
        [
            [_num(v, f"{field}.camera_matrix[{i}][{j}]", source) for j, v in enumerate(r)]
            for i, r in enumerate(km)
        ]
    )
    dist = doc["distortion"]
    if not isinstance(dist, Mapping) or sorted(dist) != sorted(DIST_NAMES):
        got = sorted(dist) if isinstance(dist, Mapping) else type(dist).__name__
        raise fail("distortion", f"must be an object with keys {', '.join(DIST_NAMES)}, got {got}")
    d = np.array([_num(dist[n], f"{field}.distortion.{n}", source) for n in DIST_NAMES])
    size = doc["image_size_px"]
    if (
        not isinstance(size, list)
        or len(size) != 2
        or any(isinstance(v, bool) or not isinstance(v, int) or v <= 0 for v in size)
    ):
        raise fail("image_size_px", f"must be [width, height], 2 positive integers, got {size!r}")
    rms = doc["rms_px"]
    rms_v = None if rms is None else _num(rms, f"{field}.rms_px", source)
    if rms_v is not None and rms_v < 0:
        raise fail("rms_px", f"must be >= 0 or null, got {rms}")
    views = doc["views"]
    if isinstance(views, bool) or not isinstance(views, int) or views < 0:
        raise fail("views", f"must be an integer >= 0, got {views!r}")
    try:
        return LensModel(k, d, (size[0], size[1]), rms_v, views)
    except ConfigError as exc:
        raise fail("camera_matrix", str(exc).split(": ", 1)[-1]) from exc


# --------------------------------------------------------------------------- the board
@dataclass(frozen=True, slots=True)
class BoardSpec:
    """A ChArUco board: ``cols x rows`` squares of ``square_m``, markers of ``marker_m``.

    Parsed from the CLI form ``charuco:COLSxROWS:SQUARE_M:MARKER_M`` by :meth:`parse`; the markers
    come from ``dictionary`` (OpenCV's name, case-insensitive).
    """

    cols: int
    rows: int
    square_m: float
    marker_m: float
    dictionary: str = "DICT_5X5_100"

    def __post_init__(self) -> None:
        for name in ("cols", "rows"):
            v = getattr(self, name)
            if isinstance(v, bool) or int(v) != v or v < 3:
                raise ConfigError(f"board.{name} must be an integer >= 3, got {v}")
        if not (math.isfinite(self.square_m) and self.square_m > 0):
            raise ConfigError(f"board.square_m must be > 0, got {self.square_m}")
        if not (math.isfinite(self.marker_m) and 0 < self.marker_m < self.square_m):
            raise ConfigError(
                f"board.marker_m must be in (0, square_m={self.square_m}), got {self.marker_m}"
            )

    @classmethod
    def parse(cls, text: str, *, dictionary: str = "DICT_5X5_100") -> BoardSpec:
        """``"charuco:7x5:0.04:0.03"`` -> ``BoardSpec(7, 5, 0.04, 0.03)``."""
        expected = "charuco:COLSxROWS:SQUARE_M:MARKER_M (e.g. charuco:7x5:0.04:0.03)"
        parts = str(text).split(":")
        if len(parts) != 4 or parts[0].lower() != "charuco":
            raise ConfigError(f"--board must be {expected}, got {text!r}")
        try:
            cols_s, rows_s = parts[1].lower().split("x")
            cols, rows = int(cols_s), int(rows_s)
            square, marker = float(parts[2]), float(parts[3])
        except ValueError as exc:
            raise ConfigError(f"--board must be {expected}, got {text!r}") from exc
        return cls(cols, rows, square, marker, dictionary)

    @property
    def n_corners(self) -> int:
        """Number of inner chessboard corners, ``(cols - 1) (rows - 1)``."""
        return (self.cols - 1) * (self.rows - 1)

    def opencv_board(self) -> Any:
        """The ``cv2.aruco.CharucoBoard``."""
        from pixelpath.vision._cv import aruco_dictionary, require_cv2

        cv2 = require_cv2()
        dictionary = aruco_dictionary(self.dictionary)
        return cv2.aruco.CharucoBoard(
            (self.cols, self.rows), float(self.square_m), float(self.marker_m), dictionary
        )

    def corners_m(self) -> FloatArray:
        """Inner corners on the board plane, shape (n_corners, 2) [m], by ChArUco id.

        Board frame: origin at the board's top-left outer corner, x along the columns, y along the
        rows (OpenCV's ``getChessboardCorners``, z = 0).
        """
        c = np.asarray(self.opencv_board().getChessboardCorners(), dtype=np.float64)
        out: FloatArray = c.reshape(-1, 3)[:, :2]
        return out


@dataclass(frozen=True, slots=True)
class CharucoView:
    """The ChArUco corners found in one image: ``ids`` (K,), ``corners_px`` (K, 2), ``name``."""

    name: str
    ids: NDArray[np.int64]
    corners_px: FloatArray


def detect_charuco(image: ArrayLike, board: BoardSpec, *, name: str = "") -> CharucoView:
    """ChArUco corners in one image (``cv2.aruco.CharucoDetector.detectBoard``).

    Parameters
    ----------
    image : array_like, shape (H, W) or (H, W, 3), uint8
    board : BoardSpec
    name : str
        Label of the view, for messages.

    Returns
    -------
    CharucoView
        Possibly with no corners.
    """
    from pixelpath.vision._cv import require_cv2

    cv2 = require_cv2()
    img = np.asarray(image)
    if img.dtype != np.uint8 or img.ndim not in (2, 3):
        raise ConfigError(
            f"image must be a uint8 (H, W) or (H, W, 3) array, got {img.dtype} {img.shape}"
        )
    if img.ndim == 3:
        img = cv2.cvtColor(img, cv2.COLOR_BGR2GRAY)
    detector = cv2.aruco.CharucoDetector(board.opencv_board())
    corners, ids, _mc, _mi = detector.detectBoard(img)
    if ids is None or len(ids) == 0:
        return CharucoView(name, np.zeros(0, dtype=np.int64), np.zeros((0, 2)))
    return CharucoView(
        name,
        np.asarray(ids, dtype=np.int64).reshape(-1),
        np.asarray(corners, dtype=np.float64).reshape(-1, 2),
    )


@dataclass(frozen=True, slots=True)
class LensCalibration:
    """The result of :func:`calibrate_lens`.

    Attributes
    ----------
    lens : LensModel
    per_view_rms_px : tuple of float
        RMS reprojection error of each used view [px].
    used_views : tuple of str
        Names of the views used.
    skipped_views : tuple of str
        Views with too few corners.
    coverage : float
        Fraction of the image's coverage cells that hold a corner.
    tilts_deg : tuple of float
        Angle between the board normal and the optical axis, per used view [deg].
    """

    lens: LensModel
    per_view_rms_px: tuple[float, ...]
    used_views: tuple[str, ...]
    skipped_views: tuple[str, ...]
    coverage: float
    tilts_deg: tuple[float, ...]


def _cell_names(missing: Iterable[tuple[int, int]], grid: int) -> str:
    rows = ["top", "middle", "bottom"] if grid == 3 else [f"row {i + 1}" for i in range(grid)]
    cols = ["left", "centre", "right"] if grid == 3 else [f"column {j + 1}" for j in range(grid)]
    return ", ".join(f"{rows[i]}-{cols[j]}" for i, j in missing)


def calibrate_lens(
    views: Sequence[CharucoView],
    board: BoardSpec,
    image_size_px: tuple[int, int],
    *,
    min_views: int = 8,
    min_corners_per_view: int = 8,
    coverage_grid: int = 3,
    min_coverage: float = 1.0,
    min_tilt_deg: float = 15.0,
    min_tilted_views: int = 3,
    min_tilt_spread_deg: float = 30.0,
) -> LensCalibration:
    """Intrinsics and distortion from ChArUco views of one flat board (``cv2.calibrateCamera``).

    Coverage checks, each refusing with a :class:`CalibrationError` that says what to add:

    * at least ``min_views`` views with ``min_corners_per_view`` corners or more;
    * the corners of all views together reach ``min_coverage`` of the cells of a
      ``coverage_grid x coverage_grid`` grid over the image (distortion is largest at the edges and
      only constrained where there are points);
    * at least ``min_tilted_views`` views with the board tilted by ``min_tilt_deg`` or more against
      the image plane, about axes at least ``min_tilt_spread_deg`` apart (fronto-parallel views do not
      determine the focal length; tilts about one axis only leave it coupled to that axis).

    Parameters
    ----------
    views : sequence of CharucoView
    board : BoardSpec
    image_size_px : (int, int)
        ``(width, height)`` of every view.

    Returns
    -------
    LensCalibration

    Raises
    ------
    CalibrationError
        A coverage check failed (the message says what to add) or the solver failed.
    """
    from pixelpath.vision._cv import require_cv2

    cv2 = require_cv2()
    width, height = (int(v) for v in image_size_px)
    if width <= 0 or height <= 0:
        raise ConfigError(f"image_size_px must be positive, got {image_size_px}")
    board_xy = board.corners_m()
    used = [v for v in views if len(v.ids) >= min_corners_per_view]
    skipped = tuple(v.name for v in views if len(v.ids) < min_corners_per_view)
    if len(used) < min_views:
        raise CalibrationError(
            f"lens calibration: {len(used)} usable view(s) (a view needs >= {min_corners_per_view} "
            f"ChArUco corners; {len(skipped)} had fewer), need >= {min_views}: add "
            f"{min_views - len(used)} more view(s) of the whole board"
        )
    pts = np.concatenate([v.corners_px for v in used])
    cell_u = np.clip((pts[:, 0] + 0.5) * coverage_grid // width, 0, coverage_grid - 1)
    cell_v = np.clip((pts[:, 1] + 0.5) * coverage_grid // height, 0, coverage_grid - 1)
    covered = {(int(i), int(j)) for i, j in zip(cell_v, cell_u, strict=True)}
    cells = [(i, j) for i in range(coverage_grid) for j in range(coverage_grid)]
    coverage = len(covered) / len(cells)
    if coverage < min_coverage - 1e-12:
        missing = [c for c in cells if c not in covered]
        raise CalibrationError(
            f"lens calibration: the corners cover {len(covered)} of {len(cells)} image regions, "
            f"need {math.ceil(min_coverage * len(cells))}: add views with the board in the "
            f"{_cell_names(missing, coverage_grid)} of the image"
        )
    obj = [
        np.column_stack([board_xy[v.ids], np.zeros(len(v.ids))]).astype(np.float32) for v in used
    ]
    img = [v.corners_px.astype(np.float32).reshape(-1, 1, 2) for v in used]
    try:
        rms, k, d, rvecs, tvecs = cv2.calibrateCamera(obj, img, (width, height), None, None)
    except cv2.error as exc:
        raise CalibrationError(f"lens calibration: OpenCV's solver failed: {exc.err}") from exc
    tilts: list[float] = []
    axes: list[float] = []
    per_view: list[float] = []
    for o, i, r, t in zip(obj, img, rvecs, tvecs, strict=True):
        rot, _ = cv2.Rodrigues(r)
        normal = rot[:, 2]  # board z axis in the camera frame
        tilt = math.degrees(math.acos(min(1.0, abs(float(normal[2])))))
        tilts.append(tilt)
        axes.append(math.degrees(math.atan2(float(normal[1]), float(normal[0]))) % 180.0)
        proj, _ = cv2.projectPoints(o, r, t, k, d)
        per_view.append(float(np.sqrt(np.mean(np.sum((proj - i).reshape(-1, 2) ** 2, axis=1)))))
    tilted = [a for t, a in zip(tilts, axes, strict=True) if t >= min_tilt_deg]
    spread = 0.0
    for a in tilted:
        for b in tilted:
            diff = abs(a - b) % 180.0
            spread = max(spread, min(diff, 180.0 - diff))
    if len(tilted) < min_tilted_views or spread < min_tilt_spread_deg:
        raise CalibrationError(
            f"lens calibration: {len(tilted)} view(s) with the board tilted by >= {min_tilt_deg:g}° "
            f"(tilt directions {spread:.0f}° apart), need >= {min_tilted_views} tilted about "
            f"directions >= {min_tilt_spread_deg:g}° apart: add views with the board tilted "
            "toward and away from the camera and to its sides"
        )
    lens = LensModel(
        np.asarray(k), np.asarray(d).reshape(-1)[:5], (width, height), float(rms), len(used)
    )
    return LensCalibration(
        lens=lens,
        per_view_rms_px=tuple(per_view),
        used_views=tuple(v.name for v in used),
        skipped_views=skipped,
        coverage=coverage,
        tilts_deg=tuple(tilts),
    )
