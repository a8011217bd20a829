"""The flat maps of the unicycle seen through a homography, in the image-measurable form.

The flat output is ``c``, the image of the axle centre (px). With ``xi = Q(c) c_dot`` (ground velocity,
m/s) and ``r = p . c_dot_n / d`` (docs/math.md §2):

* ``nu = sigma |xi|``, ``phi = atan2(sigma xi)`` (heading in the model's virtual ground frame);
* ``omega = det Q (c_dot x c_ddot) / |xi|^2``;
* ``nu_dot = xi . Q c_ddot / nu - 2 r nu``.

With the forward speed as a state (dynamic extension, §3), ``c_ddot = T (nu_dot, omega) + alpha`` with
``T = [c_dot / nu, J R90 Q c_dot]`` and ``alpha = 2 r c_dot``; ``P = T^-1`` gives the inverse map used by
the controller. Only the image model (five limited parameters), ``c``, ``c_dot`` and the commanded
``nu`` appear: the rotation part of the homography cancels everywhere.

All functions broadcast over leading axes; points and vectors are ``(..., 2)``.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike

from pixelpath._types import FloatArray
from pixelpath.geometry.image_model import ImageModel

__all__ = [
    "controls_to_flat_input",
    "decoupling_matrix",
    "drift",
    "flat_input_to_controls",
    "flat_to_controls",
    "flat_to_pose",
    "pose_to_flat",
]


def _cross(a: FloatArray, b: FloatArray) -> FloatArray:
    return np.asarray(a[..., 0] * b[..., 1] - a[..., 1] * b[..., 0])


def _dot(a: FloatArray, b: FloatArray) -> FloatArray:
    return np.asarray(a[..., 0] * b[..., 0] + a[..., 1] * b[..., 1])


def flat_to_pose(
    model: ImageModel, position_px: ArrayLike, velocity_px_s: ArrayLike, *, direction: float = 1.0
) -> FloatArray:
    """``(x_m, y_m, heading_rad)`` in the model's virtual ground frame (f1, f2, f3), ``(..., 3)``.

    ``direction`` is sigma: +1 driving forwards, -1 backwards. The heading is undefined at zero image
    velocity (atan2 then returns 0).
    """
    c = np.asarray(position_px, dtype=np.float64)
    xi = model.ground_velocity(c, velocity_px_s) * direction
    w = model.to_ground(c)
    heading = np.arctan2(xi[..., 1], xi[..., 0])
    return np.concatenate([w, heading[..., None]], axis=-1)


def flat_to_controls(
    model: ImageModel,
    position_px: ArrayLike,
    velocity_px_s: ArrayLike,
    accel_px_s2: ArrayLike,
    *,
    direction: float = 1.0,
) -> tuple[FloatArray, FloatArray, FloatArray]:
    """Speed (m/s), turn rate (rad/s) and forward acceleration (m/s²) along a flat trajectory (f4, f5)."""
    c = np.asarray(position_px, dtype=np.float64)
    cd = np.asarray(velocity_px_s, dtype=np.float64)
    cdd = np.asarray(accel_px_s2, dtype=np.float64)
    xi = model.ground_velocity(c, cd)
    speed2 = _dot(xi, xi)
    speed = direction * np.sqrt(speed2)
    turn = model.det_q(c) * _cross(cd, cdd) / speed2
    q_acc = model.ground_velocity(c, cdd)
    accel = _dot(xi, q_acc) / speed - 2.0 * model.drift_rate(c, cd) * speed
    return speed, turn, accel


def pose_to_flat(
    model: ImageModel,
    pose: ArrayLike,
    speed_mps: ArrayLike,
    turn_radps: ArrayLike,
    accel_mps2: ArrayLike,
) -> tuple[FloatArray, FloatArray, FloatArray]:
    """Image position, velocity and acceleration of a unicycle state (pose in the virtual frame)."""
    p = np.asarray(pose, dtype=np.float64)
    v = np.asarray(speed_mps, dtype=np.float64)
    heading = p[..., 2]
    c = model.to_image(p[..., :2])
    e = np.stack([np.cos(heading), np.sin(heading)], axis=-1)
    cd = model.image_velocity(c, e * v[..., None])
    cdd = controls_to_flat_input(model, c, cd, v, accel_mps2, turn_radps)
    return c, cd, cdd


def decoupling_matrix(
    model: ImageModel, position_px: ArrayLike, velocity_px_s: ArrayLike, speed_mps: ArrayLike
) -> FloatArray:
    """T = [c_dot / nu, J R90 Q c_dot], shape (..., 2, 2): (nu_dot, omega) -> image acceleration."""
    c = np.asarray(position_px, dtype=np.float64)
    cd = np.asarray(velocity_px_s, dtype=np.float64)
    v = np.asarray(speed_mps, dtype=np.float64)
    xi = model.ground_velocity(c, cd)
    col1 = model.image_velocity(c, np.stack([-xi[..., 1], xi[..., 0]], axis=-1))
    return np.stack([cd / v[..., None], col1], axis=-1)


def drift(model: ImageModel, position_px: ArrayLike, velocity_px_s: ArrayLike) -> FloatArray:
    """alpha = 2 r c_dot (px/s²), the image acceleration with zero inputs; zero for an affine camera."""
    cd = np.asarray(velocity_px_s, dtype=np.float64)
    return 2.0 * model.drift_rate(position_px, cd)[..., None] * cd


def controls_to_flat_input(
    model: ImageModel,
    position_px: ArrayLike,
    velocity_px_s: ArrayLike,
    speed_mps: ArrayLike,
    accel_mps2: ArrayLike,
    turn_radps: ArrayLike,
) -> FloatArray:
    """c_ddot = T (nu_dot, omega) + alpha (px/s²)."""
    c = np.asarray(position_px, dtype=np.float64)
    cd = np.asarray(velocity_px_s, dtype=np.float64)
    v = np.asarray(speed_mps, dtype=np.float64)
    a = np.asarray(accel_mps2, dtype=np.float64)
    w = np.asarray(turn_radps, dtype=np.float64)
    xi = model.ground_velocity(c, cd)
    rot = model.image_velocity(c, np.stack([-xi[..., 1], xi[..., 0]], axis=-1))
    r = model.drift_rate(c, cd)
    return np.asarray((a / v + 2.0 * r)[..., None] * cd + w[..., None] * rot)


def flat_input_to_controls(
    model: ImageModel,
    position_px: ArrayLike,
    velocity_px_s: ArrayLike,
    speed_mps: ArrayLike,
    flat_input_px_s2: ArrayLike,
    *,
    min_speed_mps: float = 0.0,
) -> tuple[FloatArray, FloatArray]:
    """(nu_dot, omega) = P (vflat - alpha), in the image-measurable form of docs/math.md §3.

    ``nu_dot = xi . Q vflat / nu - 2 r nu`` and ``omega = det Q (c_dot x vflat) / nu^2``, with
    ``nu`` replaced by ``max(|nu|, min_speed_mps)`` (sign kept) in the divisions (the low-speed floor).

    Returns
    -------
    accel_mps2, turn_radps : ndarray, shape (...)
    """
    c = np.asarray(position_px, dtype=np.float64)
    cd = np.asarray(velocity_px_s, dtype=np.float64)
    vf = np.asarray(flat_input_px_s2, dtype=np.float64)
    v = np.asarray(speed_mps, dtype=np.float64)
    sign = np.where(v < 0, -1.0, 1.0)
    v_f = sign * np.maximum(np.abs(v), min_speed_mps)
    l11, _, l22, p1, p2, cu, cv, s = model.coefficients
    un = (c[..., 0] - cu) / s
    vn = (c[..., 1] - cv) / s
    d = 1.0 + p1 * un + p2 * vn
    r = (p1 * cd[..., 0] + p2 * cd[..., 1]) / (s * d)
    xi = model.ground_velocity(c, cd)
    q_vf = model.ground_velocity(c, vf)
    accel = (xi[..., 0] * q_vf[..., 0] + xi[..., 1] * q_vf[..., 1]) / v_f - 2.0 * r * v_f
    det_q = l11 * l22 / (d**3 * s * s)
    turn = det_q * (cd[..., 0] * vf[..., 1] - cd[..., 1] * vf[..., 0]) / (v_f * v_f)
    return np.asarray(accel), np.asarray(turn)
