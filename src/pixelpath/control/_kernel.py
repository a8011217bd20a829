"""The flatness control update, fused into one arithmetic kernel.

The same code runs on Python floats (one robot: no numpy call overhead, ~10x faster on tiny inputs)
and on numpy arrays (many robots, vectorised): the few non-arithmetic operations go through an ``ops``
namespace, :data:`SCALAR` or :data:`ARRAY`. It composes exactly the published maps —
:func:`pixelpath.control.flatness.flat_pd`, :func:`pixelpath.flatness.flat_input_to_controls`,
:func:`pixelpath.control.saturate` and :func:`pixelpath.flatness.controls_to_flat_input` — and a test
checks it against them.
"""

from __future__ import annotations

from typing import Any

import numpy as np

__all__ = ["ARRAY", "SCALAR", "flatness_update"]


class _ScalarOps:
    @staticmethod
    def maximum(a: float, b: float) -> float:
        return a if a > b else b

    @staticmethod
    def minimum(a: float, b: float) -> float:
        return a if a < b else b

    @staticmethod
    def clip(x: float, lo: float, hi: float) -> float:
        return lo if x < lo else (hi if x > hi else x)

    @staticmethod
    def where(cond: bool, a: float, b: float) -> float:
        return a if cond else b

    @staticmethod
    def abs(x: float) -> float:
        return x if x >= 0 else -x

    @staticmethod
    def logical_or(a: bool, b: bool) -> bool:
        return a or b

    @staticmethod
    def logical_and(a: bool, b: bool) -> bool:
        return a and b

    @staticmethod
    def logical_not(a: bool) -> bool:
        return not a


class _ArrayOps:
    maximum = staticmethod(np.maximum)
    minimum = staticmethod(np.minimum)
    clip = staticmethod(np.clip)
    where = staticmethod(np.where)
    abs = staticmethod(np.abs)
    logical_or = staticmethod(np.logical_or)
    logical_and = staticmethod(np.logical_and)
    logical_not = staticmethod(np.logical_not)


SCALAR: Any = _ScalarOps()
ARRAY: Any = _ArrayOps()


def flatness_update(
    ops: Any,
    theta: tuple[float, float, float, float, float, float, float, float],
    gains: tuple[float, float],
    limits: tuple[float, float, float, float, float],
    dt: float,
    state: tuple[Any, Any, Any, Any],
    ref: tuple[Any, Any, Any, Any, Any, Any],
    prev: Any,
    probing: Any,
    tracked: Any,
) -> tuple[Any, Any, Any, Any, Any]:
    """One update for one robot (floats) or many (arrays of equal shape).

    Parameters
    ----------
    theta : (l11, l12, l22, p1, p2, center_u, center_v, scale) of the image model
    gains : (k0, k1)
    limits : (max_speed, max_turn, max_accel, min_speed, probe_speed)
    state : (u, v, du, dv) estimated image position (px) and velocity (px/s)
    ref : (u_d, v_d, du_d, dv_d, ddu_d, ddv_d) reference position, velocity, acceleration
    prev : previous (applied) speed, m/s
    probing, tracked : bool (arrays)

    Returns
    -------
    speed_mps, turn_radps, flat_accel_u, flat_accel_v, saturated
    """
    l11, l12, l22, p1, p2, cu, cv, s = theta
    k0, k1 = gains
    vmax, wmax, amax, vmin, vprobe = limits
    u, v, du, dv = state
    ru, rv, rdu, rdv, rau, rav = ref

    # flat-space PD with feedforward
    fu = rau + k1 * (rdu - du) + k0 * (ru - u)
    fv = rav + k1 * (rdv - dv) + k0 * (rv - v)

    # image model at c: Q applied to c_dot and to the flat input
    un = (u - cu) / s
    vn = (v - cv) / s
    d = 1.0 + p1 * un + p2 * vn
    dun, dvn = du / s, dv / s
    kk = (p1 * dun + p2 * dvn) / d
    y0, y1 = (dun - un * kk) / d, (dvn - vn * kk) / d
    xi0, xi1 = l11 * y0 + l12 * y1, l22 * y1
    fun, fvn = fu / s, fv / s
    kf = (p1 * fun + p2 * fvn) / d
    g0, g1 = (fun - un * kf) / d, (fvn - vn * kf) / d
    q0, q1 = l11 * g0 + l12 * g1, l22 * g1
    r = kk  # drift rate p . c_dot_n / d

    # P = T^-1 (image-measurable form) with the low-speed floor
    vf = ops.maximum(prev, vmin)
    accel = (xi0 * q0 + xi1 * q1) / vf - 2.0 * r * vf
    det_q = l11 * l22 / (d * d * d * s * s)
    turn = det_q * (du * fv - dv * fu) / (vf * vf)

    # probe: straight ahead towards the probe speed
    accel = ops.where(probing, (vprobe - prev) / dt, accel)
    turn = ops.where(probing, 0.0, turn)
    lo = ops.where(probing, 0.0, vmin)

    # integrate nu and saturate, keeping the curvature where the limits allow
    da = amax * dt
    step = accel * dt
    step_c = ops.clip(step, -da, da)
    sdes = prev + step_c
    lo = ops.minimum(lo, prev + da)  # below the floor, rise to it within the acceleration limit
    speed = ops.clip(sdes, lo, vmax)
    over = ops.abs(turn) > wmax
    kappa = turn / speed
    floor = ops.maximum(ops.minimum(prev - da, speed), lo)
    speed_turn = ops.maximum(wmax / ops.maximum(ops.abs(kappa), 1e-12), floor)
    speed = ops.where(over, ops.minimum(speed, speed_turn), speed)
    turn = ops.clip(kappa * speed, -wmax, wmax)
    sat = ops.logical_or(ops.logical_or(step != step_c, sdes != speed), over)
    sat = ops.logical_and(sat, ops.logical_and(tracked, ops.logical_not(probing)))
    speed = ops.where(tracked, speed, 0.0)
    turn = ops.where(tracked, turn, 0.0)

    # the image acceleration the applied command implies (for the observer): T u + alpha
    a_app = (speed - prev) / dt
    vs = ops.maximum(speed, vmin)
    z1 = xi0 / l22  # J applied to R90 xi = (-xi1, xi0)
    z0 = (-xi1 - l12 * z1) / l11
    pz = p1 * z0 + p2 * z1
    rot_u = d * (z0 + un * pz) * s
    rot_v = d * (z1 + vn * pz) * s
    gain = a_app / vs + 2.0 * r
    au = ops.where(tracked, gain * du + turn * rot_u, 0.0)
    av = ops.where(tracked, gain * dv + turn * rot_v, 0.0)
    return speed, turn, au, av, sat
