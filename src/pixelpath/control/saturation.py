"""Limits on speed, acceleration and turn rate, applied so that the path's curvature is kept."""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

from pixelpath._types import FloatArray
from pixelpath.control.gains import RobotLimits

__all__ = ["saturate"]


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

    NaN-safe (issue 9): a non-finite or negative ``prev_speed_mps`` is read as 0 (at rest), a NaN
    acceleration or turn rate as 0, ``±inf`` as the limit. The result is always finite, within
    ``[0, max_speed]``, ``|turn| <= max_turn`` and ``|speed - prev| <= max_accel dt`` (for a
    ``prev`` within the limits).

    Returns
    -------
    speed_mps, turn_radps : ndarray, shape (...)
        The command to apply (and the new integrator state).
    saturated : ndarray of bool, shape (...)
        Whether any limit was active.
    """
    vmax = limits.max_speed_mps
    lo_in = limits.min_speed_mps if min_speed_mps is None else min_speed_mps
    prev = _clip(np.asarray(prev_speed_mps, dtype=np.float64), 0.0, vmax)
    a = np.asarray(accel_mps2, dtype=np.float64)
    w = np.asarray(turn_radps, dtype=np.float64)
    with np.errstate(all="ignore"):
        da = limits.max_accel_mps2 * dt_s
        lo = _clip(np.asarray(lo_in, dtype=np.float64), 0.0, vmax)
        step = _clip(a * dt_s, -da, da)
        speed_des = prev + step
        # below the floor (e.g. from rest) rise towards it no faster than the acceleration limit
        lo = np.fmin(lo, prev + da)
        speed = _clip(speed_des, lo, vmax)
        wmax = limits.max_turn_radps
        over = np.abs(w) > wmax
        # curvature-preserving speed, bounded below by what the deceleration limit and the floor allow
        kappa = w / speed
        floor = np.fmax(np.fmin(prev - da, speed), lo)
        speed_turn = np.where(over, np.fmax(wmax / np.fmax(np.abs(kappa), 1e-12), floor), speed)
        speed = np.fmin(speed, speed_turn)
        turn = _clip(kappa * speed, -wmax, wmax)
        saturated = (np.abs(a * dt_s) > da) | (speed_des != _clip(speed_des, lo, vmax)) | over
    return speed, turn, saturated


def _clip(x: FloatArray, lo: ArrayLike, hi: ArrayLike) -> FloatArray:
    """``np.clip`` with NaN mapped to the clipped zero (so a NaN never passes a limit)."""
    return np.asarray(np.clip(np.where(np.isnan(x), 0.0, x), lo, hi))
