"""Exact unicycle kinematics under commands held constant over a step (zero-order hold).

Poses are ``(..., 3)`` arrays ``[x_m, y_m, heading_rad]`` in the ground frame; speeds and turn rates
broadcast over the leading axes, so one call steps any number of robots.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

__all__ = ["step_unicycle", "integrate_commands"]

FloatArray = NDArray[np.float64]


def step_unicycle(
    pose: ArrayLike, speed_mps: ArrayLike, turn_radps: ArrayLike, dt_s: ArrayLike
) -> FloatArray:
    """Pose after ``dt_s`` seconds of constant ``(speed_mps, turn_radps)``, integrated exactly.

    ``x' = x + v (sin(phi + w dt) - sin phi) / w`` and likewise for y, with the straight-line limit
    ``w dt -> 0`` evaluated through ``sinc`` so there is no division by zero and no loss of accuracy.

    Parameters
    ----------
    pose : array_like, shape (..., 3)
    speed_mps, turn_radps, dt_s : array_like, broadcastable to shape (...)

    Returns
    -------
    ndarray, shape (..., 3)
    """
    p = np.asarray(pose, dtype=np.float64)
    v = np.asarray(speed_mps, dtype=np.float64)
    w = np.asarray(turn_radps, dtype=np.float64)
    dt = np.asarray(dt_s, dtype=np.float64)
    half = 0.5 * w * dt
    # chord length of the arc and its direction (mid-heading): exact for constant (v, w)
    chord = v * dt * np.sinc(half / np.pi)
    mid = p[..., 2] + half
    x = p[..., 0] + chord * np.cos(mid)
    y = p[..., 1] + chord * np.sin(mid)
    heading = p[..., 2] + w * dt
    return np.stack(np.broadcast_arrays(x, y, heading), axis=-1)


def integrate_commands(
    pose0: ArrayLike, speed_mps: ArrayLike, turn_radps: ArrayLike, dt_s: ArrayLike
) -> FloatArray:
    """Poses after each of a sequence of held commands.

    Parameters
    ----------
    pose0 : array_like, shape (3,)
    speed_mps, turn_radps, dt_s : array_like, shape (K,)
        Command k is applied for ``dt_s[k]`` seconds.

    Returns
    -------
    ndarray, shape (K + 1, 3)
        ``poses[0] = pose0`` and ``poses[k + 1]`` after command k.
    """
    v = np.asarray(speed_mps, dtype=np.float64)
    w = np.asarray(turn_radps, dtype=np.float64)
    dt = np.broadcast_to(np.asarray(dt_s, dtype=np.float64), v.shape)
    out = np.empty((v.shape[0] + 1, 3))
    out[0] = pose0
    for k in range(v.shape[0]):
        out[k + 1] = step_unicycle(out[k], v[k], w[k], dt[k])
    return out
