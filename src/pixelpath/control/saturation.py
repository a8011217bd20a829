"""Limits on speed, acceleration and turn rate, applied so that the path's curvature is kept."""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

from pixelpath.control.gains import RobotLimits

__all__ = ["saturate"]

FloatArray = NDArray[np.float64]


def saturate(
    limits: RobotLimits,
    prev_speed_mps: ArrayLike,
    accel_mps2: ArrayLike,
    turn_radps: ArrayLike,
    dt_s: float,
    *,
    min_speed_mps: ArrayLike | None = None,
) -> tuple[FloatArray, FloatArray, NDArray[np.bool_]]:
    """Integrate the forward acceleration and limit the command.

    1. ``accel`` is clipped to ``±max_accel``, then ``nu = prev + accel dt`` is clipped to
       ``[min_speed, max_speed]`` (a speed below the floor rises to it within the acceleration limit).
    2. If ``|omega| > max_turn``, the speed is lowered so that the curvature ``omega / nu`` is kept
       with ``|omega| = max_turn`` — as far as the deceleration limit and the speed floor allow; past
       that the curvature is reduced instead.

    Returns
    -------
    speed_mps, turn_radps : ndarray, shape (...)
        The command to apply (and the new integrator state).
    saturated : ndarray of bool, shape (...)
        Whether any limit was active.
    """
    lo = limits.min_speed_mps if min_speed_mps is None else min_speed_mps
    prev = np.asarray(prev_speed_mps, dtype=np.float64)
    a = np.asarray(accel_mps2, dtype=np.float64)
    w = np.asarray(turn_radps, dtype=np.float64)
    da = limits.max_accel_mps2 * dt_s
    step = np.clip(a * dt_s, -da, da)
    speed_des = prev + step
    # below the floor (e.g. from rest) rise towards it no faster than the acceleration limit
    lo = np.minimum(lo, prev + da)
    speed = np.clip(speed_des, lo, limits.max_speed_mps)
    wmax = limits.max_turn_radps
    over = np.abs(w) > wmax
    # curvature-preserving speed, bounded below by what the deceleration limit and the floor allow
    kappa = w / speed
    floor = np.maximum(np.minimum(prev - da, speed), lo)
    speed_turn = np.where(over, np.maximum(wmax / np.maximum(np.abs(kappa), 1e-12), floor), speed)
    speed = np.minimum(speed, speed_turn)
    turn = np.clip(kappa * speed, -wmax, wmax)
    saturated = (
        (np.abs(a * dt_s) > da) | (speed_des != np.clip(speed_des, lo, limits.max_speed_mps)) | over
    )
    return speed, turn, saturated
