"""The calibration result and the speed-map error measures shared by both calibration methods.

The *speed map* of an image model is ``c, u -> ||Q(c) u||``: the ground speed [m/s] of an image motion of
unit speed in direction ``u`` at pixel ``c``. It is gauge invariant (it does not depend on the ground
frame) and it is exactly what image-space control needs of the camera, so it is the accuracy measure of a
calibration (docs/math.md §7). Two versions are computed on the same grid:

* :func:`speed_map_error` compares an estimate with a reference model (the *true* error; tests and
  benchmarks use it with the simulated camera as the reference);
* :func:`predicted_speed_map_error` propagates a parameter covariance to the relative 1-sigma error of
  the speed map (the *predicted* error; a calibration reports it).

Both are the maximum over a grid of ``n_points x n_points`` pixels and ``n_directions`` image
directions, over the *work area* (the central ``work_fraction`` of the image along each axis; 0.6 by
default, i.e. the central 60 % of the width and of the height) and over the full image.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

import numpy as np
from numpy.typing import ArrayLike, NDArray

from pixelpath._types import FloatArray
from pixelpath.errors import ConfigError
from pixelpath.geometry.image_model import ImageModel

#: Bounds on the arguments every calibration shares (issue 9): image sides, |centre| and scale [px].
MAX_IMAGE_SIDE_PX = 100_000
MAX_COORD_PX = 1e6
SCALE_RANGE_PX = (1.0, 1e6)


def check_common_arguments(
    name: str,
    center_px: object,
    scale_px: object,
    image_size_px: object,
    work_fraction: object,
    max_predicted_error: object,
) -> tuple[NDArray[np.float64], float, tuple[int, int] | None]:
    """Validate the arguments of :func:`calibrate_points` / :func:`calibrate_motion` (ConfigError
    naming the argument): ``center_px`` 2 finite numbers within ±1e6 px, ``scale_px`` in [1, 1e6],
    ``image_size_px`` two integers in [1, 100000] (or None), ``work_fraction`` in (0, 1],
    ``max_predicted_error`` > 0."""
    try:
        center = np.asarray(center_px, dtype=np.float64)
    except (TypeError, ValueError):
        center = np.full(1, np.nan)
    if center.shape != (2,) or not np.all(np.abs(center) <= MAX_COORD_PX):
        raise ConfigError(
            f"{name}: center_px must be 2 finite numbers within ±{MAX_COORD_PX:g} px, got "
            f"{center_px!r:.60}"
        )
    lo, hi = SCALE_RANGE_PX
    if not (isinstance(scale_px, int | float | np.floating) and lo <= scale_px <= hi):
        raise ConfigError(f"{name}: scale_px must be in [{lo:g}, {hi:g}] px, got {scale_px!r:.40}")
    size: tuple[int, int] | None = None
    if image_size_px is not None:
        try:
            w, h = image_size_px  # type: ignore[misc]
        except (TypeError, ValueError):
            w = h = None
        if not all(isinstance(x, int | np.integer) and 1 <= x <= MAX_IMAGE_SIDE_PX for x in (w, h)):
            raise ConfigError(
                f"{name}: image_size_px must be two integers in [1, {MAX_IMAGE_SIDE_PX}], got "
                f"{image_size_px!r:.60}"
            )
        size = (int(w), int(h))  # type: ignore[call-overload]
    if not (isinstance(work_fraction, int | float) and 0 < work_fraction <= 1):
        raise ConfigError(f"{name}: work_fraction must be in (0, 1], got {work_fraction!r:.40}")
    if not (isinstance(max_predicted_error, int | float) and max_predicted_error > 0):
        raise ConfigError(
            f"{name}: max_predicted_error must be > 0 (inf: no limit), got "
            f"{max_predicted_error!r:.40}"
        )
    return center, float(scale_px), size


__all__ = [
    "WORK_AREA_FRACTION",
    "Calibration",
    "SpeedMapError",
    "predicted_speed_map_error",
    "speed_map_error",
    "speed_map_grid",
    "speed_map_log_gradient",
]


#: Fraction of the image width and height (centred) that makes up the *work area*.
WORK_AREA_FRACTION = 0.6

Method = Literal["motion", "points"]
MirrorSource = Literal["turns", "convention", "points"]


def _readonly(a: ArrayLike, shape: tuple[int, ...], name: str) -> FloatArray:
    out = np.array(a, dtype=np.float64, copy=True)
    if out.shape != shape:
        raise ConfigError(f"calibration.{name}: must have shape {shape}, got {out.shape}")
    if not np.all(np.isfinite(out)):
        raise ConfigError(f"calibration.{name}: must be finite")
    out.flags.writeable = False
    return out


@dataclass(frozen=True, slots=True)
class SpeedMapError:
    """Maximum relative error of the speed map ``||Q(c) u||`` (dimensionless, 0.01 = 1 %).

    Attributes
    ----------
    work_area : float
        Over the central work area (:data:`WORK_AREA_FRACTION` of the width and height).
    full_image : float
        Over the whole image.
    """

    work_area: float
    full_image: float


@dataclass(frozen=True, slots=True, eq=False)
class Calibration:
    """A calibrated image model with its uncertainty and provenance (the content of calibration.json).

    Attributes
    ----------
    model : ImageModel
        The limited parameters ``theta = (l11, l12, l22, p1, p2)`` with their normalisation
        (``model.center_px``, ``model.scale_px``).
    image_to_ground : ndarray, shape (3, 3)
        Pixels -> metres. For ``method == "motion"`` it is the representative ``N S^-1`` of the
        virtual ground frame (docs/math.md §1; the true ground frame is not observable from motion). For
        ``method == "points"`` it is the full homography into the user's (metric) ground frame.
    covariance : ndarray, shape (5, 5)
        Covariance of ``theta`` (normalised coordinates, metres).
    residual_rms : float
        RMS of the inlier residuals [m] (pairwise distance residuals for motion, ground transfer
        residuals for points).
    speed_map_error : SpeedMapError
        *Predicted* relative 1-sigma error of the speed map, propagated from ``covariance``.
    samples : int
        Rows of the motion track, or point pairs given.
    valid_samples : int
        Rows with a detection (motion), or RANSAC inliers (points).
    duration_s : float or None
        Time span of the motion track; ``None`` for points.
    method : {"motion", "points"}
    image_size_px : tuple of int
        ``(width, height)`` of the image the speed-map errors refer to.
    mirror_source : {"turns", "convention", "points"}
        Where the handedness ``sign(l22)`` came from: the commanded turn direction, the camera
        convention (downward camera, v down: ``l22 < 0``) or the point correspondences.
    """

    model: ImageModel
    image_to_ground: FloatArray
    covariance: FloatArray
    residual_rms: float
    speed_map_error: SpeedMapError
    samples: int
    valid_samples: int
    duration_s: float | None
    method: Method
    image_size_px: tuple[int, int]
    mirror_source: MirrorSource

    def __post_init__(self) -> None:
        object.__setattr__(
            self, "image_to_ground", _readonly(self.image_to_ground, (3, 3), "image_to_ground")
        )
        cov = _readonly(self.covariance, (5, 5), "covariance")
        object.__setattr__(self, "covariance", cov)
        w, h = self.image_size_px
        object.__setattr__(self, "image_size_px", (int(w), int(h)))

    @property
    def theta(self) -> FloatArray:
        """The limited parameters ``(l11, l12, l22, p1, p2)``, shape (5,)."""
        return self.model.theta

    @property
    def center_px(self) -> FloatArray:
        """Normalisation centre [px], shape (2,)."""
        return self.model.center_px

    @property
    def scale_px(self) -> float:
        """Normalisation scale [px]."""
        return self.model.scale_px

    @property
    def theta_std(self) -> FloatArray:
        """1-sigma uncertainty of each limited parameter, shape (5,)."""
        return np.sqrt(np.clip(np.diag(self.covariance), 0.0, None))


def speed_map_grid(
    image_size_px: tuple[int, int],
    *,
    fraction: float = 1.0,
    n_points: int = 11,
    n_directions: int = 12,
) -> tuple[FloatArray, FloatArray]:
    """The evaluation grid of the speed-map error.

    Parameters
    ----------
    image_size_px : (int, int)
        ``(width, height)``.
    fraction : float
        Fraction of the width and height covered, centred (1.0 = whole image, pixel edges included).
    n_points : int
        Grid points per axis.
    n_directions : int
        Unit image directions, evenly spaced over [0, pi) (the speed map is even in the direction).

    Returns
    -------
    points_px : ndarray, shape (n_points**2, 2)
    directions : ndarray, shape (n_directions, 2)
    """
    if not 0.0 < fraction <= 1.0:
        raise ConfigError(f"speed map grid: fraction must be in (0, 1], got {fraction}")
    w, h = image_size_px
    cu, cv = (w - 1) / 2.0, (h - 1) / 2.0
    us = cu + np.linspace(-0.5, 0.5, n_points) * fraction * w
    vs = cv + np.linspace(-0.5, 0.5, n_points) * fraction * h
    uu, vv = np.meshgrid(us, vs)
    points = np.stack([uu.ravel(), vv.ravel()], axis=-1)
    ang = np.arange(n_directions) * np.pi / n_directions
    return points, np.stack([np.cos(ang), np.sin(ang)], axis=-1)


def _speeds(model: ImageModel, points: FloatArray, dirs: FloatArray) -> FloatArray:
    """``||Q(c) u||`` for every point and direction, shape (P, D)."""
    c = np.broadcast_to(points[:, None, :], (points.shape[0], dirs.shape[0], 2))
    u = np.broadcast_to(dirs[None, :, :], c.shape)
    return np.asarray(np.linalg.norm(model.ground_velocity(c, u), axis=-1))


def speed_map_error(
    estimate: ImageModel,
    reference: ImageModel,
    image_size_px: tuple[int, int],
    *,
    work_fraction: float = WORK_AREA_FRACTION,
) -> SpeedMapError:
    """True maximum relative error ``| ||Q_est u|| / ||Q_ref u|| - 1 |`` of the speed map.

    The two models may use different normalisations and ground frames (the speed map is gauge
    invariant). Points where the reference does not see the ground are skipped.

    Parameters
    ----------
    estimate, reference : ImageModel
    image_size_px : (int, int)
        ``(width, height)``.
    work_fraction : float
        Size of the work area as a fraction of the width and height.

    Returns
    -------
    SpeedMapError
    """
    out = []
    for frac in (work_fraction, 1.0):
        pts, dirs = speed_map_grid(image_size_px, fraction=frac)
        ok = reference.sees_ground(pts) & estimate.sees_ground(pts)
        if not np.any(ok):
            out.append(float("inf"))
            continue
        ratio = _speeds(estimate, pts[ok], dirs) / _speeds(reference, pts[ok], dirs)
        out.append(float(np.max(np.abs(ratio - 1.0))))
    return SpeedMapError(work_area=out[0], full_image=out[1])


def speed_map_log_gradient(
    theta: ArrayLike, points_n: ArrayLike, dirs_n: ArrayLike
) -> tuple[FloatArray, FloatArray]:
    """``log ||Q_N(c) u||`` and its gradient with respect to theta (docs/math.md §1, normalised units).

    ``Q_N u = L y`` with ``d = 1 + p.c``, ``k = p.u / d`` and ``y = (u - c k) / d``.

    Parameters
    ----------
    theta : array_like, shape (5,)
    points_n, dirs_n : array_like, shape (..., 2)
        Normalised image points and image directions (broadcast together).

    Returns
    -------
    log_speed : ndarray, shape (...)
    gradient : ndarray, shape (..., 5)
    """
    l11, l12, l22, p1, p2 = np.asarray(theta, dtype=np.float64)
    c = np.asarray(points_n, dtype=np.float64)
    u = np.asarray(dirs_n, dtype=np.float64)
    c, u = np.broadcast_arrays(c, u)
    cu, cv = c[..., 0], c[..., 1]
    d = 1.0 + p1 * cu + p2 * cv
    pu = p1 * u[..., 0] + p2 * u[..., 1]
    k = pu / d
    y0 = (u[..., 0] - cu * k) / d
    y1 = (u[..., 1] - cv * k) / d
    xi0 = l11 * y0 + l12 * y1
    xi1 = l22 * y1
    n2 = xi0**2 + xi1**2
    grads = [xi0 * y0, xi0 * y1, xi1 * y1]
    for cm, um in ((cu, u[..., 0]), (cv, u[..., 1])):
        dk = um / d - pu * cm / d**2
        dy0 = -cu * dk / d - y0 * cm / d
        dy1 = -cv * dk / d - y1 * cm / d
        grads.append(xi0 * (l11 * dy0 + l12 * dy1) + xi1 * (l22 * dy1))
    grad = np.stack(grads, axis=-1) / n2[..., None]
    return 0.5 * np.log(n2), grad


def predicted_speed_map_error(
    model: ImageModel,
    covariance: ArrayLike,
    image_size_px: tuple[int, int],
    *,
    work_fraction: float = WORK_AREA_FRACTION,
) -> SpeedMapError:
    """Relative 1-sigma error of the speed map predicted from a parameter covariance.

    First-order propagation: ``sigma(c, u) = sqrt(g^T C g)`` with ``g = d log||Q_N(c) u|| / d theta``,
    maximised over the grid of :func:`speed_map_grid` (work area and full image).

    Parameters
    ----------
    model : ImageModel
    covariance : array_like, shape (5, 5)
        Covariance of ``model.theta``.
    image_size_px : (int, int)
    work_fraction : float

    Returns
    -------
    SpeedMapError
    """
    cov = np.asarray(covariance, dtype=np.float64)
    out = []
    for frac in (work_fraction, 1.0):
        pts, dirs = speed_map_grid(image_size_px, fraction=frac)
        pts = pts[model.sees_ground(pts)]
        if pts.shape[0] == 0:
            out.append(float("inf"))
            continue
        cn = model.normalize(pts)[:, None, :]
        _, g = speed_map_log_gradient(model.theta, cn, dirs[None, :, :])
        var = np.einsum("...i,ij,...j->...", g, cov, g)
        out.append(float(np.sqrt(max(float(np.max(var)), 0.0))))
    return SpeedMapError(work_area=out[0], full_image=out[1])
