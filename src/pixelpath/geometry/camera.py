"""A pinhole camera above the ground plane, and the ground-to-image homography it defines.

Ground frame (metres, right-handed, z up): the origin is where the optical axis meets the floor. With
``yaw_deg = 0`` the ground x axis points to the image's right and the ground y axis to the image's top,
so a heading of 90° drives "up" the image. ``tilt_deg`` tips the optical axis away from straight down
towards +y (the top of the image sees farther), ``yaw_deg`` turns the camera about the vertical, and
``roll_deg`` turns the image about the optical axis.

Pixels: origin at the centre of the top-left pixel, u right, v down. The principal point defaults to
the image centre ``((width - 1) / 2, (height - 1) / 2)``.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from numpy.typing import ArrayLike, NDArray

from pixelpath._types import FloatArray
from pixelpath.errors import ConfigError
from pixelpath.geometry.homography import Homography, homogenize

__all__ = ["PinholeCamera", "image_corners_px", "in_image", "sees_ground_everywhere"]


#: Physical bounds on a camera (generous; they refuse nonsense such as 1e-300 or 1e300 with the
#: field named, instead of a singular homography later): image sides up to 100,000 px, focal length
#: 1 px to 1e6 px (a 1e6 px focal length at 1280 px is a 0.07° field of view), height 1 mm to 10 km.
MAX_IMAGE_SIDE_PX = 100_000
FOCAL_RANGE_PX = (1.0, 1e6)
MAX_HEIGHT_M = 1e4
MIN_HEIGHT_M = 1e-3


def image_corners_px(width_px: int, height_px: int) -> FloatArray:
    """The outer corners of the image, shape (4, 2): TL, TR, BR, BL (pixel-edge positions)."""
    w, h = width_px - 0.5, height_px - 0.5
    return np.array([[-0.5, -0.5], [w, -0.5], [w, h], [-0.5, h]], dtype=np.float64)


def in_image(
    points_px: ArrayLike, width_px: int, height_px: int, *, margin_px: float = 0.0
) -> NDArray[np.bool_]:
    """Whether points lie on the image at least ``margin_px`` from its outer edge, shape (...).

    The image covers ``[-0.5, W - 0.5] x [-0.5, H - 0.5]`` (pixel centres at integers); NaN is out.
    """
    p = np.asarray(points_px, dtype=np.float64)
    u, v = p[..., 0], p[..., 1]
    lo = -0.5 + margin_px
    return np.asarray(
        (u >= lo)
        & (u <= width_px - 0.5 - margin_px)
        & (v >= lo)
        & (v <= height_px - 0.5 - margin_px)
    )


def sees_ground_everywhere(ground_to_image: Homography, width_px: int, height_px: int) -> bool:
    """True when every pixel of the image looks at the ground (no horizon inside the image).

    The horizon is the image line where the third row of ``image_to_ground`` vanishes; the image
    (a convex set) is free of it exactly when that row has one sign at all four corners. A bare
    homography cannot say whether the camera looks at the floor from above or below;
    :meth:`PinholeCamera.sees_ground_everywhere` also checks that.
    """
    h = np.linalg.inv(ground_to_image.matrix)
    c = homogenize(image_corners_px(width_px, height_px))
    s = c @ h[2]
    return bool(np.all(s > 0) or np.all(s < 0))


@dataclass(frozen=True, slots=True)
class PinholeCamera:
    """An ideal pinhole camera at ``height_m`` above the floor.

    Attributes
    ----------
    width_px, height_px : int
        Image size, each in ``[1, 100000]`` px.
    focal_px : float
        Focal length in pixels (square pixels, no skew), in ``[1, 1e6]``.
    height_m : float
        Height of the optical centre above the floor, in ``[1e-3, 1e4]`` m.
    tilt_deg, yaw_deg, roll_deg : float
        Orientation (see the module docstring); ``tilt_deg = 0`` looks straight down. ``tilt_deg`` in
        ``(-89, 89)``, the others finite within ±3600.
    principal_px : (2,) array or None
        Principal point; ``None`` means the image centre.
    origin_m : (2,) tuple
        Where the optical axis meets the floor, in a world frame shared by several cameras
        (default: the origin, which makes the ground frame the camera's own, as above).
    """

    width_px: int
    height_px: int
    focal_px: float
    height_m: float
    tilt_deg: float = 0.0
    yaw_deg: float = 0.0
    roll_deg: float = 0.0
    principal_px: tuple[float, float] | None = None
    origin_m: tuple[float, float] = (0.0, 0.0)
    world_to_image: FloatArray = field(init=False, repr=False)

    def __post_init__(self) -> None:
        for name in ("width_px", "height_px"):
            value = getattr(self, name)
            if not (isinstance(value, int | np.integer) and 1 <= value <= MAX_IMAGE_SIDE_PX):
                raise ConfigError(
                    f"camera.{name}: image size must be an integer in [1, {MAX_IMAGE_SIDE_PX}], "
                    f"got {value!r:.40}"
                )
        lo, hi = FOCAL_RANGE_PX
        if not (np.isfinite(self.focal_px) and lo <= self.focal_px <= hi):
            raise ConfigError(
                f"camera.focal_px: must be in [{lo:g}, {hi:g}] px, got {self.focal_px:.6g}"
            )
        if not (np.isfinite(self.height_m) and MIN_HEIGHT_M <= self.height_m <= MAX_HEIGHT_M):
            raise ConfigError(
                f"camera.height_m: must be in [{MIN_HEIGHT_M:g}, {MAX_HEIGHT_M:g}] m, got "
                f"{self.height_m:.6g}"
            )
        if not -89.0 < self.tilt_deg < 89.0:
            raise ConfigError(f"camera.tilt_deg: must be in (-89, 89), got {self.tilt_deg}")
        for name in ("yaw_deg", "roll_deg"):
            if not (np.isfinite(getattr(self, name)) and abs(getattr(self, name)) <= 3600.0):
                raise ConfigError(
                    f"camera.{name}: must be a finite angle within ±3600 deg, got "
                    f"{getattr(self, name):.6g}"
                )
        if self.principal_px is not None and (
            np.shape(self.principal_px) != (2,)
            or not np.all(np.isfinite(self.principal_px))
            or not np.all(np.abs(self.principal_px) <= 10 * MAX_IMAGE_SIDE_PX)
        ):
            raise ConfigError(
                f"camera.principal_px: must be 2 finite numbers, got {self.principal_px!r}"
            )
        if np.shape(self.origin_m) != (2,) or not np.all(np.isfinite(self.origin_m)):
            raise ConfigError(f"camera.origin_m: must be 2 finite numbers, got {self.origin_m!r}")
        object.__setattr__(self, "world_to_image", self._projection())
        try:
            self.plane_to_image(0.0)
        except ConfigError:
            raise ConfigError(
                f"camera: focal_px = {self.focal_px:.6g} and height_m = {self.height_m:.6g} give a "
                "degenerate view of the floor (the ground-to-image homography is singular)"
            ) from None

    @property
    def principal(self) -> FloatArray:
        if self.principal_px is None:
            return np.array([(self.width_px - 1) / 2.0, (self.height_px - 1) / 2.0])
        return np.asarray(self.principal_px, dtype=np.float64)

    @property
    def intrinsics(self) -> FloatArray:
        cu, cv = self.principal
        f = float(self.focal_px)
        return np.array([[f, 0.0, cu], [0.0, f, cv], [0.0, 0.0, 1.0]])

    def camera_to_world_rotation(self) -> FloatArray:
        """Columns are the camera's x (image right), y (image down), z (optical axis) in the ground frame."""
        t, y, r = np.deg2rad([self.tilt_deg, self.yaw_deg, self.roll_deg])
        x_c = np.array([1.0, 0.0, 0.0])
        y_c = np.array([0.0, -np.cos(t), -np.sin(t)])
        z_c = np.array([0.0, np.sin(t), -np.cos(t)])
        x_r = np.cos(r) * x_c + np.sin(r) * y_c
        y_r = -np.sin(r) * x_c + np.cos(r) * y_c
        rz = np.array([[np.cos(y), -np.sin(y), 0.0], [np.sin(y), np.cos(y), 0.0], [0.0, 0.0, 1.0]])
        return np.asarray(rz @ np.stack([x_r, y_r, z_c], axis=1), dtype=np.float64)

    @property
    def center_m(self) -> FloatArray:
        """The optical centre in the ground frame, shape (3,)."""
        t, y = np.deg2rad([self.tilt_deg, self.yaw_deg])
        c = np.array([0.0, -self.height_m * np.tan(t), self.height_m])
        rz = np.array([[np.cos(y), -np.sin(y), 0.0], [np.sin(y), np.cos(y), 0.0], [0.0, 0.0, 1.0]])
        x0, y0 = self.origin_m
        return np.asarray(rz @ c + np.array([x0, y0, 0.0]), dtype=np.float64)

    def _projection(self) -> FloatArray:
        r_wc = self.camera_to_world_rotation().T
        t = -r_wc @ self.center_m
        p = np.asarray(
            self.intrinsics @ np.concatenate([r_wc, t[:, None]], axis=1), dtype=np.float64
        )
        p.flags.writeable = False
        return p

    def sees_ground_everywhere(self) -> bool:
        """True when the rays through all four image corners go down to the floor."""
        k_inv = np.linalg.inv(self.intrinsics)
        rays = homogenize(image_corners_px(self.width_px, self.height_px)) @ k_inv.T
        down = rays @ self.camera_to_world_rotation().T
        return bool(np.all(down[:, 2] < 0))

    def plane_to_image(self, height_m: float = 0.0) -> Homography:
        """Homography from the horizontal plane ``z = height_m`` (its x, y in metres) to the image."""
        p = self.world_to_image
        return Homography(np.stack([p[:, 0], p[:, 1], p[:, 2] * height_m + p[:, 3]], axis=1))

    @property
    def ground_to_image(self) -> Homography:
        return self.plane_to_image(0.0)

    def project(self, points_m: ArrayLike) -> FloatArray:
        """Project 3-D ground-frame points ``(..., 3)`` to pixels ``(..., 2)``."""
        q = np.asarray(points_m, dtype=np.float64) @ self.world_to_image[:, :3].T
        q = q + self.world_to_image[:, 3]
        return q[..., :2] / q[..., 2:3]
