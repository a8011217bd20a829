"""Calibration from ground-point correspondences: Hartley-normalised DLT (docs/math.md §7).

``w ~ H c`` (image pixels -> ground metres). Both point sets are normalised (centroid at the origin,
mean distance sqrt(2)), each correspondence gives two rows ``[0, -W c^T, Y c^T; W c^T, 0, -X c^T]`` of
``A h = 0``, ``h`` is the right singular vector of the smallest singular value, and the result is
denormalised. The limited parameters follow by canonicalisation (docs/math.md §1); the full ``H`` is kept
too (metric, in the user's ground frame).

The covariance is a first-order propagation of isotropic image noise through the whole pipeline
(DLT + canonicalisation): ``C = sigma^2 G G^T`` with ``G = d theta / d c``, the DLT part by
first-order perturbation of its null vector through the other singular vectors (one SVD for all
points, linear in N: 1,000 points take milliseconds where 4N SVDs took minutes), the
canonicalisation by central differences on the nine entries of ``H``. A test checks it against a
Monte Carlo estimate.
Errors in the ground coordinates are not modelled separately: the noise level estimated from the
reprojection residuals contains both, seen in the image.
"""

from __future__ import annotations

from itertools import combinations
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from pixelpath._types import FloatArray
from pixelpath.calibration.result import (
    WORK_AREA_FRACTION,
    Calibration,
    check_common_arguments,
    predicted_speed_map_error,
)
from pixelpath.errors import CalibrationError, ConfigError
from pixelpath.geometry.homography import (
    Homography,
    _dlt_source_jacobian,
    apply_homography,
    dlt_homography,
)
from pixelpath.geometry.image_model import ImageModel, canonicalize

__all__ = ["calibrate_points", "dlt_homography"]


#: Most point pairs accepted (the solve is linear in N: about a second for this many).
MAX_POINTS = 100_000
#: A triple of points counts as collinear when its height is below this fraction of its longest side.
COLLINEAR_TOL = 0.02
_ADD = "mark points spread over the floor, e.g. the four corners of the work area"


def _collinearity(a: FloatArray, b: FloatArray, c: FloatArray) -> float:
    """Height of the triangle over its longest side (0 = collinear, ~0.87 = equilateral)."""
    cross = abs((b[0] - a[0]) * (c[1] - a[1]) - (b[1] - a[1]) * (c[0] - a[0]))
    longest = max(np.sum((b - a) ** 2), np.sum((c - a) ** 2), np.sum((c - b) ** 2))
    return float(cross / longest) if longest > 0 else 0.0


def _triple_measure(sets: tuple[FloatArray, ...], i: int, j: int, k: int) -> float:
    return min(_collinearity(s[i], s[j], s[k]) for s in sets)


def _triple_many(sets: tuple[FloatArray, ...], i: int, j: int, ks: NDArray[np.intp]) -> FloatArray:
    """:func:`_triple_measure` of ``(i, j, k)`` for every ``k`` in ``ks`` at once, shape (len(ks),)."""
    out = np.full(len(ks), np.inf)
    for s in sets:
        a, b, c = s[i], s[j], s[ks]
        cross = np.abs((b[0] - a[0]) * (c[:, 1] - a[1]) - (b[1] - a[1]) * (c[:, 0] - a[0]))
        longest = np.maximum(
            np.maximum(np.sum((b - a) ** 2), np.sum((c - a) ** 2, axis=1)),
            np.sum((c - b) ** 2, axis=1),
        )
        with np.errstate(divide="ignore", invalid="ignore"):
            measure = np.where(longest > 0, cross / longest, 0.0)
        out = np.minimum(out, measure)
    return out


def _check_geometry(image: FloatArray, ground: FloatArray) -> None:
    """Refuse point sets without four points in general position (no three collinear)."""
    n = image.shape[0]
    sets = (image, ground)
    if n == 4:
        for i, j, k in combinations(range(4), 3):
            if _triple_measure(sets, i, j, k) < COLLINEAR_TOL:
                raise CalibrationError(
                    f"points {i}, {j} and {k} of the 4 are (nearly) collinear; with 4 points no "
                    f"three may lie on a line: move one or add more points ({_ADD})"
                )
        return
    for s in sets:
        centred = s - s.mean(axis=0)
        sv = np.linalg.svd(centred, compute_uv=False)
        if sv[1] < COLLINEAR_TOL * sv[0]:
            raise CalibrationError(f"all {n} points lie (nearly) on one line; {_ADD}")
    # greedy search for four points in general position: the farthest pair, the point farthest
    # from their line, then the point that makes the best worst triple
    d0 = np.linalg.norm(image - image.mean(axis=0), axis=1)
    a = int(np.argmax(d0))
    b = int(np.argmax(np.linalg.norm(image - image[a], axis=1)))
    others = np.array([k for k in range(n) if k not in (a, b)])
    c = int(others[np.argmax(_triple_many(sets, a, b, others))])
    rest = others[others != c]
    d = int(
        rest[
            np.argmax(
                np.minimum(
                    np.minimum(_triple_many(sets, a, b, rest), _triple_many(sets, a, c, rest)),
                    _triple_many(sets, b, c, rest),
                )
            )
        ]
    )
    worst = min(
        _triple_measure(sets, a, b, c),
        _triple_measure(sets, a, b, d),
        _triple_measure(sets, a, c, d),
        _triple_measure(sets, b, c, d),
    )
    if worst < COLLINEAR_TOL:
        raise CalibrationError(
            f"no four of the {n} points are in general position (the points lie on one or two "
            f"lines); {_ADD}"
        )


def _theta_of(image: FloatArray, ground: FloatArray, normalizer: FloatArray) -> FloatArray:
    h = dlt_homography(image, ground)
    theta, _, _ = canonicalize(h @ normalizer)
    return theta


def _theta_jacobian(image: FloatArray, ground: FloatArray, normalizer: FloatArray) -> FloatArray:
    """``d theta / d image``, shape (5, 2N) (columns ``2 k + axis``), to first order, in O(N).

    The DLT part is analytic (:func:`pixelpath.geometry.homography._dlt_source_jacobian`); the
    canonicalisation (9 -> 5 numbers) by central differences on the entries of ``H``.
    """
    h, dh = _dlt_source_jacobian(image, ground)
    step = 1e-6 * float(np.abs(h).max())
    jac = np.empty((5, 9))
    for i in range(9):
        e = np.zeros(9)
        e[i] = step
        plus = canonicalize((h + e.reshape(3, 3)) @ normalizer)[0]
        minus = canonicalize((h - e.reshape(3, 3)) @ normalizer)[0]
        jac[:, i] = (plus - minus) / (2.0 * step)
    return np.asarray(jac @ dh.reshape(-1, 9).T)


def _ransac_inliers(image: FloatArray, ground: FloatArray, ransac_px: float) -> NDArray[np.bool_]:
    """Inlier mask of OpenCV's RANSAC homography, fitted ground -> image so the threshold is in px."""
    try:
        import cv2
    except ImportError as exc:  # pragma: no cover - depends on the environment
        raise ConfigError(
            'calibrate_points: ransac=True needs OpenCV; install it with pip install "pixelpath[vision]"'
        ) from exc
    cv: Any = cv2
    src = np.ascontiguousarray(ground, dtype=np.float64).reshape(-1, 1, 2)
    dst = np.ascontiguousarray(image, dtype=np.float64).reshape(-1, 1, 2)
    h, mask = cv.findHomography(
        src, dst, cv.RANSAC, float(ransac_px), maxIters=5000, confidence=0.999
    )
    if h is None or mask is None:
        raise CalibrationError(
            f"RANSAC found no homography consistent within {ransac_px:g} px; check the point "
            f"pairs or raise ransac_px"
        )
    return np.asarray(mask.ravel() > 0)


def calibrate_points(
    image_px: ArrayLike,
    ground_m: ArrayLike,
    *,
    center_px: ArrayLike,
    scale_px: float = 500.0,
    ransac: bool = False,
    ransac_px: float = 3.0,
    image_size_px: tuple[int, int] | None = None,
    noise_px: float | None = None,
    work_fraction: float = WORK_AREA_FRACTION,
    max_predicted_error: float = 0.25,
) -> Calibration:
    """Calibrate from image/ground point pairs by Hartley-normalised DLT.

    Parameters
    ----------
    image_px : array_like, shape (N, 2)
        Image positions [px] of ground points, 4 <= N <= 100,000 (time and memory are linear in N).
    ground_m : array_like, shape (N, 2)
        Their positions on the floor [m], in any metric (right-handed) ground frame.
    center_px : array_like, shape (2,)
        Normalisation centre [px] of the limited parameters, normally the image centre.
    scale_px : float
        Normalisation scale [px].
    ransac : bool
        Reject outlying pairs with OpenCV's RANSAC (``cv2.findHomography``, needs the ``vision``
        extra), then refit the DLT on the inliers.
    ransac_px : float
        RANSAC inlier threshold on the image reprojection error [px].
    image_size_px : (int, int), optional
        ``(width, height)`` for the speed-map error; default ``2 * center_px + 1``.
    noise_px : float, optional
        Image noise [px] for the covariance. By default it is estimated from the reprojection
        residuals, ``sigma^2 = sum |e|^2 / (2 N - 8)``; with exactly four points there is no redundancy
        and 1 px is assumed.
    work_fraction : float
        Size of the work area for the speed-map error.
    max_predicted_error : float
        Refuse a result whose predicted relative speed-map error over the work area exceeds this
        (0.25 = 25 %): typically points clustered in a small part of the image.

    Returns
    -------
    Calibration
        ``method == "points"``; ``image_to_ground`` is the full metric homography (``det = 1``);
        ``valid_samples`` counts the pairs used (RANSAC inliers).

    Raises
    ------
    ConfigError
        Wrong shapes, NaN or infinite coordinates, more than :data:`MAX_POINTS` pairs.
    CalibrationError
        Fewer than four pairs (or inliers), three of four collinear, no four points in general
        position, a homography whose image centre does not see the floor, or a predicted
        speed-map error above ``max_predicted_error``.
    """
    try:
        image = np.array(image_px, dtype=np.float64)
        ground = np.array(ground_m, dtype=np.float64)
        center = np.asarray(center_px, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise ConfigError(f"calibrate_points: the points must be numbers ({exc})") from None
    for name, arr in (("image_px", image), ("ground_m", ground)):
        if arr.ndim != 2 or arr.shape[1] != 2:
            raise ConfigError(f"calibrate_points: {name} must have shape (N, 2), got {arr.shape}")
        bad = np.flatnonzero(~np.all(np.isfinite(arr), axis=1))
        if bad.size:
            raise ConfigError(
                f"calibrate_points: {name}[{bad[0]}] must be finite, got {arr[bad[0]].tolist()}"
            )
    if image.shape != ground.shape:
        raise ConfigError(
            f"calibrate_points: image_px and ground_m must pair up, got {image.shape[0]} and "
            f"{ground.shape[0]} points"
        )
    center, scale_px, image_size_px = check_common_arguments(
        "calibrate_points", center, scale_px, image_size_px, work_fraction, max_predicted_error
    )
    if noise_px is not None and not (isinstance(noise_px, int | float) and 0 < noise_px <= 1e4):
        raise ConfigError(
            f"calibrate_points: noise_px must be in (0, 1e4] px, got {noise_px!r:.40}"
        )
    n_total = image.shape[0]
    if n_total > MAX_POINTS:
        raise ConfigError(
            f"calibrate_points: at most {MAX_POINTS} point pairs are accepted, got {n_total}; "
            f"a few dozen well-spread points determine the camera as well as more"
        )
    if n_total < 4:
        raise CalibrationError(f"need at least 4 point pairs, got {n_total}; {_ADD}")
    if image_size_px is None:
        image_size_px = (round(2 * center[0] + 1), round(2 * center[1] + 1))

    if ransac:
        if not (isinstance(ransac_px, int | float) and 0 < ransac_px <= 1e4):
            raise ConfigError(
                f"calibrate_points: ransac_px must be in (0, 1e4] px, got {ransac_px!r:.40}"
            )
        _check_geometry(image, ground)
        keep = _ransac_inliers(image, ground, ransac_px)
        if int(keep.sum()) < 4:
            raise CalibrationError(
                f"only {int(keep.sum())} of {n_total} pairs agree within {ransac_px:g} px; need 4"
            )
        image, ground = image[keep], ground[keep]
    _check_geometry(image, ground)
    n = image.shape[0]

    normalizer = np.array([[scale_px, 0.0, center[0]], [0.0, scale_px, center[1]], [0.0, 0.0, 1.0]])
    h = dlt_homography(image, ground)
    theta = _theta_of(image, ground, normalizer)

    # residuals: on the ground [m] (reported) and in the image [px] (noise estimate)
    ground_res = apply_homography(h, image) - ground
    residual_rms = float(np.sqrt(np.mean(np.sum(ground_res**2, axis=1))))
    image_res = apply_homography(np.linalg.inv(h), ground) - image
    if noise_px is None:
        sigma = float(np.sqrt(np.sum(image_res**2) / (2 * n - 8))) if n > 4 else 1.0
    else:
        sigma = float(noise_px)

    grad = _theta_jacobian(image, ground, normalizer)
    cov = sigma**2 * grad @ grad.T

    model = ImageModel(theta, center, scale_px)
    err = predicted_speed_map_error(model, cov, image_size_px, work_fraction=work_fraction)
    if not err.work_area <= max_predicted_error:
        raise CalibrationError(
            f"the points determine the camera poorly: predicted speed-map error "
            f"{100 * err.work_area:.0f} % over the work area (limit {100 * max_predicted_error:g} %); "
            f"{_ADD}"
        )
    return Calibration(
        model=model,
        image_to_ground=Homography(h).matrix,
        covariance=0.5 * (cov + cov.T),
        residual_rms=residual_rms,
        speed_map_error=err,
        samples=n_total,
        valid_samples=n,
        duration_s=None,
        method="points",
        image_size_px=(int(image_size_px[0]), int(image_size_px[1])),
        mirror_source="points",
    )
