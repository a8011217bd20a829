"""Geometry: homographies, the pinhole camera over the floor, the limited-parameter image model, and
the transfer between overlapping cameras' images."""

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
from pixelpath.geometry.network import CameraNetwork, CameraView, HandoffRule
from pixelpath.geometry.transfer import ImageTransfer, TransferFit, fit_image_transfer

__all__ = [
    "CameraNetwork",
    "CameraView",
    "HandoffRule",
    "Homography",
    "ImageModel",
    "ImageTransfer",
    "PinholeCamera",
    "TransferFit",
    "apply_homography",
    "canonicalize",
    "dehomogenize",
    "dlt_homography",
    "fit_image_transfer",
    "ground_velocity_jacobian",
    "homogenize",
    "image_corners_px",
    "image_velocity_jacobian",
    "in_image",
    "sees_ground_everywhere",
]
