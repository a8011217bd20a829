"""A moving overhead camera: the camera at time ``t`` as a pure function of ``t`` (docs/math.md §8).

The scenario's ``[camera]`` is the *reference* camera, the camera at ``t = 0``: the waypoints, the
reference curve, the obstacles, the field of view and the error all live in its image. With
``[camera.motion] kind = "sway"`` the camera turns about its own optical centre (a camera hanging
from a cable, or a hovering drone) and, optionally, the centre drifts slowly sideways:

=========================  =======================================================================
``sway_amplitude_deg``     ``A``: pitch about the camera's x axis (image right) ``A sin(w t)`` — the
                           view swings up and down the image — and side sway about the camera's
                           y axis (image down) ``A sin(2 w t / 3)`` — left and right. Together a
                           Lissajous figure that visits every direction within ``A``.
``roll_amplitude_deg``     ``R``: roll about the optical axis ``R sin(w t / 2)``.
``period_s``               ``T``, with ``w = 2 pi / T``: the period of the pitch sway.
``drift_mps``              the optical centre moves horizontally at this constant speed ...
``drift_heading_deg``      ... in this ground-frame direction (0 = +x, 90 = +y).
=========================  =======================================================================

Every term vanishes at ``t = 0``, so the camera at ``t = 0`` is exactly the reference camera.

A pure rotation about the optical centre maps every plane by the same homography
``K R_0^T R_t K^-1``, so stabilising on floor landmarks is exact for the raised marker plane too.
A drift ``d`` adds parallax between the floor (landmarks) and the marker plane at ``h`` above it of
about ``d h / (Z - h)`` on the ground (``Z`` the camera height): 1 mm for 6 cm of drift under a 3 m
camera with 5 cm markers (see :mod:`pixelpath.vision.stabilize`).

The ground frame is the reference camera's (:mod:`pixelpath.geometry.camera`): metres,
right-handed, z up, the origin where the reference optical axis meets the floor.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Protocol

import numpy as np

from pixelpath._types import FloatArray
from pixelpath.errors import ConfigError
from pixelpath.geometry.camera import PinholeCamera
from pixelpath.geometry.homography import Homography

__all__ = ["CameraMotion", "CameraMotionParameters", "camera_world_to_image"]


#: Frequencies of the side sway and the roll relative to the pitch sway.
SIDE_RATIO = 2.0 / 3.0
ROLL_RATIO = 0.5


def _rot_x(a: float) -> FloatArray:
    c, s = math.cos(a), math.sin(a)
    return np.array([[1.0, 0.0, 0.0], [0.0, c, -s], [0.0, s, c]])


def _rot_y(a: float) -> FloatArray:
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])


def _rot_z(a: float) -> FloatArray:
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


class CameraMotionParameters(Protocol):
    """What :meth:`CameraMotion.from_config` reads: a scenario's ``[camera.motion]`` table
    (:class:`pixelpath.scenario.CameraMotionConfig`) or anything with these attributes."""

    @property
    def sway_amplitude_deg(self) -> float: ...
    @property
    def roll_amplitude_deg(self) -> float: ...
    @property
    def period_s(self) -> float: ...
    @property
    def drift_mps(self) -> float: ...
    @property
    def drift_heading_deg(self) -> float: ...


@dataclass(frozen=True, slots=True)
class CameraMotion:
    """The sway (and drift) of a camera about its reference pose; see the module docstring.

    Attributes
    ----------
    reference : PinholeCamera
        The camera at ``t = 0``.
    sway_amplitude_deg, roll_amplitude_deg : float
        Amplitudes of the pitch and side sway, and of the roll [deg], each >= 0.
    period_s : float
        Period of the pitch sway [s], > 0.
    drift_mps : float
        Horizontal drift speed of the optical centre [m/s], >= 0.
    drift_heading_deg : float
        Ground-frame direction of the drift [deg].
    """

    reference: PinholeCamera
    sway_amplitude_deg: float = 0.0
    roll_amplitude_deg: float = 0.0
    period_s: float = 8.0
    drift_mps: float = 0.0
    drift_heading_deg: float = 0.0

    def __post_init__(self) -> None:
        for name in ("sway_amplitude_deg", "roll_amplitude_deg", "drift_mps"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v >= 0):
                raise ConfigError(f"camera.motion.{name}: must be >= 0, got {v}")
        if not (math.isfinite(self.period_s) and self.period_s > 0):
            raise ConfigError(f"camera.motion.period_s: must be > 0, got {self.period_s}")
        if not math.isfinite(self.drift_heading_deg):
            raise ConfigError(
                f"camera.motion.drift_heading_deg: must be finite, got {self.drift_heading_deg}"
            )

    @classmethod
    def from_config(cls, reference: PinholeCamera, config: CameraMotionParameters) -> CameraMotion:
        """The motion described by a scenario's ``[camera.motion]`` table."""
        return cls(
            reference,
            sway_amplitude_deg=config.sway_amplitude_deg,
            roll_amplitude_deg=config.roll_amplitude_deg,
            period_s=config.period_s,
            drift_mps=config.drift_mps,
            drift_heading_deg=config.drift_heading_deg,
        )

    def angles_rad(self, t_s: float) -> tuple[float, float, float]:
        """``(pitch, side, roll)`` at ``t_s`` [rad], in the camera's own axes."""
        w = 2.0 * math.pi / self.period_s
        a = math.radians(self.sway_amplitude_deg)
        r = math.radians(self.roll_amplitude_deg)
        return (
            a * math.sin(w * t_s),
            a * math.sin(SIDE_RATIO * w * t_s),
            r * math.sin(ROLL_RATIO * w * t_s),
        )

    def center_m(self, t_s: float) -> FloatArray:
        """The optical centre at ``t_s`` in the ground frame [m], shape (3,)."""
        c = np.array(self.reference.center_m, dtype=np.float64)
        if self.drift_mps > 0.0:
            psi = math.radians(self.drift_heading_deg)
            c[:2] += self.drift_mps * t_s * np.array([math.cos(psi), math.sin(psi)])
        return c

    def world_to_image(self, t_s: float) -> FloatArray:
        """The 3x4 projection ``K [R_t^T | -R_t^T C_t]`` at ``t_s`` (metres to pixels).

        ``R_t = R_0 Rx(pitch) Ry(side) Rz(roll)``: the reference camera-to-world rotation followed
        by the sway in the camera's own axes.
        """
        if not math.isfinite(t_s):
            raise ConfigError(f"camera motion: t_s must be finite, got {t_s}")
        pitch, side, roll = self.angles_rad(t_s)
        r_cw = (
            self.reference.camera_to_world_rotation() @ _rot_x(pitch) @ _rot_y(side) @ _rot_z(roll)
        )
        r_wc = r_cw.T
        t = -r_wc @ self.center_m(t_s)
        p: FloatArray = self.reference.intrinsics @ np.concatenate([r_wc, t[:, None]], axis=1)
        return p

    def plane_to_image(self, t_s: float, height_m: float = 0.0) -> Homography:
        """Homography from the plane ``z = height_m`` (x, y in metres) to the image at ``t_s``."""
        p = self.world_to_image(t_s)
        return Homography(np.stack([p[:, 0], p[:, 1], p[:, 2] * height_m + p[:, 3]], axis=1))

    def reference_to_frame(self, t_s: float, height_m: float = 0.0) -> Homography:
        """The true map from the reference image to the frame at ``t_s``, for the plane ``z = h``."""
        ref = self.reference.plane_to_image(height_m)
        return self.plane_to_image(t_s, height_m) @ ref.inverse


def camera_world_to_image(
    reference: PinholeCamera, motion: CameraMotion | None, t_s: float
) -> FloatArray:
    """The camera at ``t_s``: the reference camera's projection when it does not move."""
    if motion is None:
        out: FloatArray = np.array(reference.world_to_image, dtype=np.float64)
        return out
    return motion.world_to_image(t_s)
