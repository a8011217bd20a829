"""The limited-parameter image model: everything image-space control needs of the camera.

docs/math.md §1. Write the image-to-ground homography in normalised image coordinates
``c_n = (c_px - center_px) / scale_px`` and factor it as ``H_n ~ E N`` with ``E`` in SE(2) (pure gauge:
the ground frame's origin and heading, which control never needs) and

    N = [[l11, l12, 0],
         [0,   l22, 0],
         [p1,  p2,  1]],   l11 > 0.

``theta = (l11, l12, l22, p1, p2)`` are the five *limited parameters*; ``p`` is the vanishing line and
``sign(l22)`` the handedness (negative for a downward camera with v pointing down). ``N`` maps the image
to a *virtual ground frame* that differs from the true one by a rigid motion, so speeds, turn rates,
distances and the image metric are the same in both. With ``d = 1 + p . c_n``:

    Q_N = L (I - c_n p^T / d) / d       (image velocity -> ground velocity, normalised units)
    J_N = d (I + c_n p^T) L^-1          (its inverse)
    det Q_N = det L / d^3

In pixels, ``Q = Q_N / scale_px`` and ``J = scale_px J_N``.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from numpy.typing import ArrayLike, NDArray

from pixelpath._types import FloatArray
from pixelpath.errors import CalibrationError, ConfigError
from pixelpath.geometry.homography import Homography, apply_homography

__all__ = ["ImageModel", "canonicalize", "ground_velocity_jacobian", "image_velocity_jacobian"]


def _normalizer(center_px: FloatArray, scale_px: float) -> FloatArray:
    """S with ``c_px = S c_n`` (homogeneous)."""
    return np.array([[scale_px, 0.0, center_px[0]], [0.0, scale_px, center_px[1]], [0.0, 0.0, 1.0]])


def _as_homography(name: str, value: object) -> Homography:
    """``value`` as a Homography (a Homography, or a 3x3 array_like), or a ConfigError naming it."""
    if isinstance(value, Homography):
        return value
    try:
        return Homography(np.asarray(value, dtype=np.float64))
    except (TypeError, ValueError) as exc:
        try:
            got: object = np.shape(value)  # type: ignore[call-overload]
        except (TypeError, ValueError):
            got = "?"
        detail = str(exc).removeprefix("homography: ")
        raise ConfigError(
            f"{name}: must be a Homography or a finite invertible 3x3 array_like ({detail}); got "
            f"{type(value).__name__} of shape {got}"
        ) from None


def _as_center(name: str, center_px: ArrayLike, scale_px: float) -> FloatArray:
    try:
        center = np.asarray(center_px, dtype=np.float64)
    except (TypeError, ValueError):
        center = np.full(1, np.nan)
    if center.shape != (2,) or not np.all(np.isfinite(center)):
        raise ConfigError(f"{name}: center_px must be 2 finite numbers, got {center_px!r:.60}")
    if not (
        isinstance(scale_px, int | float | np.floating) and np.isfinite(scale_px) and scale_px > 0
    ):
        raise ConfigError(f"{name}: scale_px must be a finite number > 0, got {scale_px!r:.40}")
    return center


def canonicalize(image_to_ground_n: ArrayLike) -> tuple[FloatArray, FloatArray, FloatArray]:
    """Factor a normalised image-to-ground homography as ``H_n ~ E N`` (docs/math.md §1).

    Parameters
    ----------
    image_to_ground_n : array_like, shape (3, 3)
        Maps normalised image coordinates to the ground (any scale, any ground frame).

    Returns
    -------
    theta : ndarray, shape (5,)
        ``(l11, l12, l22, p1, p2)``.
    rotation : ndarray, shape (2, 2)
        The SO(2) part of ``E``.
    translation : ndarray, shape (2,)
        The translation part ``b`` of ``E``.
    """
    h = np.asarray(image_to_ground_n, dtype=np.float64)
    if h.shape != (3, 3) or not np.all(np.isfinite(h)):
        raise CalibrationError(f"image_to_ground: must be a finite 3x3 matrix, got shape {h.shape}")
    if abs(h[2, 2]) < 1e-12 * np.abs(h).max():
        raise CalibrationError(
            "image_to_ground: the image centre does not see the ground (h33 = 0)"
        )
    h = h / h[2, 2]
    a, b, p = h[:2, :2], h[:2, 2], h[2, :2]
    m = a - np.outer(b, p)
    l11 = float(np.hypot(m[0, 0], m[1, 0]))
    if l11 < 1e-15:
        raise CalibrationError("image_to_ground: degenerate (rank-deficient) homography")
    cos, sin = m[0, 0] / l11, m[1, 0] / l11
    rot = np.array([[cos, -sin], [sin, cos]])
    lmat = rot.T @ m
    theta = np.array([l11, lmat[0, 1], lmat[1, 1], p[0], p[1]])
    return theta, rot, b.copy()


def image_velocity_jacobian(ground_to_image: Homography, points_px: ArrayLike) -> FloatArray:
    """J(c) = M(c) G_12 / (G_3 . w), from G alone (docs/math.md §1, eq. 3). Shape (..., 2, 2), px/m."""
    g = ground_to_image.matrix
    c = np.asarray(points_px, dtype=np.float64)
    w = apply_homography(np.linalg.inv(g), c)
    lam = g[2, 0] * w[..., 0] + g[2, 1] * w[..., 1] + g[2, 2]
    g12 = g[:, :2]
    rows0 = g12[0] - c[..., 0, None] * g12[2]
    rows1 = g12[1] - c[..., 1, None] * g12[2]
    return np.asarray(np.stack([rows0, rows1], axis=-2) / lam[..., None, None], dtype=np.float64)


def ground_velocity_jacobian(image_to_ground: Homography, points_px: ArrayLike) -> FloatArray:
    """Q(c) = M(w) H_12 / (H_3 . c), from H alone (docs/math.md §1, eq. 6). Shape (..., 2, 2), m/px."""
    h = image_to_ground.matrix
    c = np.asarray(points_px, dtype=np.float64)
    w = apply_homography(h, c)
    s = h[2, 0] * c[..., 0] + h[2, 1] * c[..., 1] + h[2, 2]
    h12 = h[:, :2]
    rows0 = h12[0] - w[..., 0, None] * h12[2]
    rows1 = h12[1] - w[..., 1, None] * h12[2]
    return np.asarray(np.stack([rows0, rows1], axis=-2) / s[..., None, None], dtype=np.float64)


@dataclass(frozen=True, slots=True)
class ImageModel:
    """The five limited parameters with their normalisation (docs/math.md §1).

    Attributes
    ----------
    theta : ndarray, shape (5,)
        ``(l11, l12, l22, p1, p2)`` in normalised image coordinates; lengths in metres.
    center_px : ndarray, shape (2,)
        Normalisation centre (usually the image centre).
    scale_px : float
        Normalisation scale ``f0`` in pixels.

    Examples
    --------
    >>> from pixelpath.geometry import PinholeCamera
    >>> cam = PinholeCamera(1280, 720, focal_px=1000, height_m=3.0, tilt_deg=20)
    >>> model = ImageModel.from_ground_to_image(cam.ground_to_image, cam.principal)
    >>> model.handedness  # a downward camera with v pointing down
    -1
    >>> xi = model.ground_velocity([[639.5, 359.5]], [[100.0, 0.0]])  # 100 px/s at the centre
    >>> round(float((xi**2).sum() ** 0.5), 4)  # m/s on the floor: 3 m away, f = 1000 px
    0.3193
    """

    theta: FloatArray
    center_px: FloatArray
    scale_px: float = 500.0
    _l11: float = field(init=False, repr=False)
    _l12: float = field(init=False, repr=False)
    _l22: float = field(init=False, repr=False)
    _p1: float = field(init=False, repr=False)
    _p2: float = field(init=False, repr=False)
    _cu: float = field(init=False, repr=False)
    _cv: float = field(init=False, repr=False)

    def __post_init__(self) -> None:
        theta = np.array(self.theta, dtype=np.float64)
        center = np.array(self.center_px, dtype=np.float64)
        if theta.shape != (5,) or not np.all(np.isfinite(theta)):
            raise ConfigError(f"image model: theta must be 5 finite numbers, got {theta!r}")
        if center.shape != (2,) or not np.all(np.isfinite(center)):
            raise ConfigError(f"image model: center_px must be 2 finite numbers, got {center!r}")
        if not (np.isfinite(self.scale_px) and self.scale_px > 0):
            raise ConfigError(f"image model: scale_px must be > 0, got {self.scale_px}")
        if not theta[0] > 0 or theta[2] == 0:
            raise ConfigError(
                f"image model: need l11 > 0 and l22 != 0, got l11={theta[0]}, l22={theta[2]}"
            )
        theta.flags.writeable = False
        center.flags.writeable = False
        object.__setattr__(self, "theta", theta)
        object.__setattr__(self, "center_px", center)
        object.__setattr__(self, "scale_px", float(self.scale_px))
        for name, value in zip(("_l11", "_l12", "_l22", "_p1", "_p2"), theta, strict=True):
            object.__setattr__(self, name, float(value))
        object.__setattr__(self, "_cu", float(center[0]))
        object.__setattr__(self, "_cv", float(center[1]))

    # ------------------------------------------------------------------ construction
    @classmethod
    def from_image_to_ground(
        cls, image_to_ground: Homography | ArrayLike, center_px: ArrayLike, scale_px: float = 500.0
    ) -> ImageModel:
        """Canonicalise a full image-to-ground homography (pixels -> metres).

        Parameters
        ----------
        image_to_ground : Homography or array_like, shape (3, 3)
        center_px : array_like, shape (2,)
            Normalisation centre [px].
        scale_px : float
            Normalisation scale [px], > 0.

        Raises
        ------
        ConfigError
            The homography is not a finite invertible 3x3 matrix (the message names the argument),
            or ``center_px``/``scale_px`` are not finite.
        CalibrationError
            The image centre does not see the ground.
        """
        h = _as_homography("ImageModel.from_image_to_ground: image_to_ground", image_to_ground)
        center = _as_center("ImageModel.from_image_to_ground", center_px, scale_px)
        h_n = h.matrix @ _normalizer(center, scale_px)
        theta, _, _ = canonicalize(h_n)
        return cls(theta, center, scale_px)

    @classmethod
    def from_ground_to_image(
        cls, ground_to_image: Homography | ArrayLike, center_px: ArrayLike, scale_px: float = 500.0
    ) -> ImageModel:
        """Canonicalise a full ground-to-image homography (metres -> pixels).

        ``ground_to_image`` is a :class:`Homography` or an array_like ``(3, 3)``; the other
        arguments and the errors are those of :meth:`from_image_to_ground`.
        """
        h = _as_homography("ImageModel.from_ground_to_image: ground_to_image", ground_to_image)
        _as_center("ImageModel.from_ground_to_image", center_px, scale_px)
        return cls.from_image_to_ground(h.inverse, center_px, scale_px)

    @property
    def coefficients(self) -> tuple[float, float, float, float, float, float, float, float]:
        """``(l11, l12, l22, p1, p2, cu, cv, scale_px)`` as Python floats (read-only), for code that
        evaluates the maps on scalars (:mod:`pixelpath.control._kernel`, :mod:`pixelpath.flatness`)."""
        return (
            self._l11,
            self._l12,
            self._l22,
            self._p1,
            self._p2,
            self._cu,
            self._cv,
            self.scale_px,
        )

    # ------------------------------------------------------------------ matrices
    @property
    def rectifier(self) -> FloatArray:
        """N (3x3): normalised image -> virtual ground (metres)."""
        l11, l12, l22, p1, p2 = self.theta
        return np.array([[l11, l12, 0.0], [0.0, l22, 0.0], [p1, p2, 1.0]])

    @property
    def image_to_ground(self) -> Homography:
        """A representative image(px) -> ground(m) homography, in the virtual ground frame."""
        s_inv = np.linalg.inv(_normalizer(self.center_px, self.scale_px))
        return Homography(self.rectifier @ s_inv)

    @property
    def ground_to_image(self) -> Homography:
        return self.image_to_ground.inverse

    @property
    def handedness(self) -> int:
        """sign(l22): -1 for a downward camera with v pointing down."""
        return 1 if self._l22 > 0 else -1

    # ------------------------------------------------------------------ pointwise maps
    def normalize(self, points_px: ArrayLike) -> FloatArray:
        c = np.asarray(points_px, dtype=np.float64)
        return (c - self.center_px) / self.scale_px

    def depth_factor(self, points_px: ArrayLike) -> FloatArray:
        """d(c) = 1 + p . c_n, shape (...). Positive wherever the image sees the ground."""
        c = np.asarray(points_px, dtype=np.float64)
        s = self.scale_px
        return 1.0 + (self._p1 * (c[..., 0] - self._cu) + self._p2 * (c[..., 1] - self._cv)) / s

    def to_ground(self, points_px: ArrayLike) -> FloatArray:
        """Image points (px) to the virtual ground frame (m), ``(..., 2)``."""
        return self.image_to_ground.apply(points_px)

    def to_image(self, points_m: ArrayLike) -> FloatArray:
        """Virtual-ground points (m) to image points (px), ``(..., 2)``."""
        return self.ground_to_image.apply(points_m)

    def ground_velocity(self, points_px: ArrayLike, velocity_px_s: ArrayLike) -> FloatArray:
        """xi = Q(c) c_dot: ground velocity (m/s, virtual frame) of an image motion, ``(..., 2)``."""
        c = np.asarray(points_px, dtype=np.float64)
        cd = np.asarray(velocity_px_s, dtype=np.float64)
        s = self.scale_px
        un = (c[..., 0] - self._cu) / s
        vn = (c[..., 1] - self._cv) / s
        d = 1.0 + self._p1 * un + self._p2 * vn
        dun, dvn = cd[..., 0] / s, cd[..., 1] / s
        k = (self._p1 * dun + self._p2 * dvn) / d
        y0 = (dun - un * k) / d
        y1 = (dvn - vn * k) / d
        return np.stack([self._l11 * y0 + self._l12 * y1, self._l22 * y1], axis=-1)

    def image_velocity(self, points_px: ArrayLike, velocity_mps: ArrayLike) -> FloatArray:
        """c_dot = J(c) xi: image velocity (px/s) of a ground velocity (virtual frame), ``(..., 2)``."""
        c = np.asarray(points_px, dtype=np.float64)
        xi = np.asarray(velocity_mps, dtype=np.float64)
        s = self.scale_px
        un = (c[..., 0] - self._cu) / s
        vn = (c[..., 1] - self._cv) / s
        d = 1.0 + self._p1 * un + self._p2 * vn
        z1 = xi[..., 1] / self._l22
        z0 = (xi[..., 0] - self._l12 * z1) / self._l11
        pz = self._p1 * z0 + self._p2 * z1
        return np.stack([d * (z0 + un * pz) * s, d * (z1 + vn * pz) * s], axis=-1)

    def det_q(self, points_px: ArrayLike) -> FloatArray:
        """det Q(c) in m^2/px^2, shape (...). Its sign is the handedness."""
        d = self.depth_factor(points_px)
        return self._l11 * self._l22 / (d**3 * self.scale_px**2)

    def drift_rate(self, points_px: ArrayLike, velocity_px_s: ArrayLike) -> FloatArray:
        """r = p . c_dot_n / d (1/s), shape (...): the image acceleration drift is 2 r c_dot."""
        c = np.asarray(points_px, dtype=np.float64)
        cd = np.asarray(velocity_px_s, dtype=np.float64)
        d = self.depth_factor(c)
        return (self._p1 * cd[..., 0] + self._p2 * cd[..., 1]) / (self.scale_px * d)

    def q_matrix(self, points_px: ArrayLike) -> FloatArray:
        """Q(c), shape (..., 2, 2), m/px."""
        c = np.asarray(points_px, dtype=np.float64)
        e0 = self.ground_velocity(c, np.broadcast_to([1.0, 0.0], c.shape))
        e1 = self.ground_velocity(c, np.broadcast_to([0.0, 1.0], c.shape))
        return np.stack([e0, e1], axis=-1)

    def j_matrix(self, points_px: ArrayLike) -> FloatArray:
        """J(c) = Q(c)^-1, shape (..., 2, 2), px/m."""
        c = np.asarray(points_px, dtype=np.float64)
        e0 = self.image_velocity(c, np.broadcast_to([1.0, 0.0], c.shape))
        e1 = self.image_velocity(c, np.broadcast_to([0.0, 1.0], c.shape))
        return np.stack([e0, e1], axis=-1)

    def speed_scale(self, points_px: ArrayLike) -> FloatArray:
        """Metres per pixel of image motion at c, averaged over directions: sqrt(|det Q|)."""
        return np.sqrt(np.abs(self.det_q(points_px)))

    def sees_ground(self, points_px: ArrayLike) -> NDArray[np.bool_]:
        """d(c) > 0: the point is below the horizon."""
        return np.asarray(self.depth_factor(points_px) > 0)
