"""Geometry: homographies, the pinhole camera over the floor, and the limited-parameter image model."""

from pixelpath.geometry.camera import (
    PinholeCamera,
    image_corners_px,
    in_image,
    sees_ground_everywhere,
)
from pixelpath.geometry.homography import (
    Homography,
    apply_homography,
    dehomogenize,
    dlt_homography,
    homogenize,
)
from pixelpath.geometry.image_model import (
    ImageModel,
    canonicalize,
    ground_velocity_jacobian,
    image_velocity_jacobian,
)

__all__ = [
    "Homography",
    "ImageModel",
    "PinholeCamera",
    "apply_homography",
    "canonicalize",
    "dehomogenize",
    "dlt_homography",
    "ground_velocity_jacobian",
    "homogenize",
    "image_corners_px",
    "image_velocity_jacobian",
    "in_image",
    "sees_ground_everywhere",
]
