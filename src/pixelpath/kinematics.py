"""Exact unicycle kinematics under commands held constant over a step (zero-order hold).

Poses are ``(..., 3)`` arrays ``[x_m, y_m, heading_rad]``; speeds and turn rates broadcast over the
leading axes, so one call steps any number of robots. Pure numpy: the simulator (``sim.dynamics``)
and the calibration (dead reckoning from commands) share it.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike

from pixelpath._types import FloatArray

__all__ = ["integrate_commands", "step_unicycle"]


def step_unicycle(
    pose: ArrayLike, speed_mps: ArrayLike, turn_radps: ArrayLike, dt_s: ArrayLike
) -> FloatArray:
    """Pose after ``dt_s`` seconds of constant ``(speed_mps, turn_radps)``, integrated exactly.

    The robot moves along the chord of its arc, ``v dt sinc(w dt / 2)`` long, at the mid-heading
    ``phi + w dt / 2``; ``sinc`` makes the straight-line limit ``w dt -> 0`` exact, with no division.

    Parameters
    ----------
    pose : array_like, shape (..., 3)
    speed_mps, turn_radps, dt_s : array_like, broadcastable to shape (...)

    Returns
    -------
    ndarray, shape (..., 3)

    Examples
    --------
    >>> step_unicycle([0.0, 0.0, 0.0], 0.5, 0.0, 2.0).tolist()  # straight ahead
    [1.0, 0.0, 0.0]
    >>> import math
    >>> x, y, heading = step_unicycle([0.0, 0.0, 0.0], 1.0, math.pi, 1.0)  # a half circle
    >>> round(float(x), 12), round(float(y), 6), round(float(heading), 6)
    (0.0, 0.63662, 3.141593)
    """
    p = np.asarray(pose, dtype=np.float64)
    v = np.asarray(speed_mps, dtype=np.float64)
    w = np.asarray(turn_radps, dtype=np.float64)
    dt = np.asarray(dt_s, dtype=np.float64)
    half = 0.5 * w * dt
    chord = v * dt * np.sinc(half / np.pi)
    mid = p[..., 2] + half
    x = p[..., 0] + chord * np.cos(mid)
    y = p[..., 1] + chord * np.sin(mid)
    heading = p[..., 2] + w * dt
    return np.stack(np.broadcast_arrays(x, y, heading), axis=-1)


def integrate_commands(
    pose0: ArrayLike, speed_mps: ArrayLike, turn_radps: ArrayLike, dt_s: ArrayLike
) -> FloatArray:
    """Poses after each of a sequence of held commands (vectorised: cumulative sums).

    Parameters
    ----------
    pose0 : array_like, shape (3,)
    speed_mps, turn_radps, dt_s : array_like, shape (K,) (``dt_s`` may be a scalar)
        Command k is applied for ``dt_s[k]`` seconds.

    Returns
    -------
    ndarray, shape (K + 1, 3)
        ``poses[0] = pose0`` and ``poses[k + 1]`` after command k.
    """
    p0 = np.asarray(pose0, dtype=np.float64)
    v = np.asarray(speed_mps, dtype=np.float64)
    w = np.asarray(turn_radps, dtype=np.float64)
    dt = np.broadcast_to(np.asarray(dt_s, dtype=np.float64), v.shape)
    half = 0.5 * w * dt
    heading = p0[2] + np.concatenate([[0.0], np.cumsum(w * dt)])
    chord = v * dt * np.sinc(half / np.pi)
    mid = heading[:-1] + half
    x = p0[0] + np.concatenate([[0.0], np.cumsum(chord * np.cos(mid))])
    y = p0[1] + np.concatenate([[0.0], np.cumsum(chord * np.sin(mid))])
    return np.stack([x, y, heading], axis=-1)
