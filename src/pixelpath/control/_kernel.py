"""The flatness control update, fused into one arithmetic kernel.

The same code runs on Python floats (one robot: no numpy call overhead, ~10x faster on tiny inputs)
and on numpy arrays (many robots, vectorised): the few non-arithmetic operations go through an ``ops``
namespace, :data:`SCALAR` or :data:`ARRAY`. :func:`flatness_update1` is the ``SCALAR`` form with the
ops written inline (half the time on one robot); a test checks that it gives the same floats. It composes exactly the published maps —
:func:`pixelpath.control.flatness.flat_pd`, :func:`pixelpath.flatness.flat_input_to_controls`,
:func:`pixelpath.control.saturate` and :func:`pixelpath.flatness.controls_to_flat_input` — and a test
checks it against them.

Safety by construction (issue 9): the clamps are NaN-safe in both namespaces (``minimum``/``maximum``
ignore a NaN argument like :func:`numpy.fmin`, ``clip`` maps NaN to the clipped zero), inputs outside
:data:`MAX_POSITION_PX`, :data:`MAX_VELOCITY_PX_S`, :data:`MAX_ACCEL_PX_S2` (or NaN/inf) and estimates
beyond the horizon make the robot *invalid*: it brakes straight ahead at the acceleration limit and
its probe is re-armed. Whatever the floats, the command is finite with ``0 <= speed <= max_speed``,
``|turn| <= max_turn`` and ``|speed - prev| <= max_accel dt``.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from numpy.typing import NDArray

__all__ = [
    "ARRAY",
    "MAX_ACCEL_PX_S2",
    "MAX_POSITION_PX",
    "MAX_VELOCITY_PX_S",
    "SATURATIONS",
    "SCALAR",
    "flatness_update",
    "flatness_update1",
    "projected_update",
    "projected_update1",
]

#: The flatness controller's saturation laws (docs/math.md §4 and §12): ``"project"``
#: (:func:`projected_update`) and ``"curvature"`` (:func:`flatness_update`, the default).
SATURATIONS = ("project", "curvature")

#: Bounds on the sum of the absolute values of one robot's inputs: the estimated and desired
#: positions (4 numbers, px), velocities (4 numbers, px/s) and the desired acceleration (2, px/s²).
#: Beyond them (or NaN/inf) the robot's input is invalid.
MAX_POSITION_PX = 1e6
MAX_VELOCITY_PX_S = 1e6
MAX_ACCEL_PX_S2 = 1e8


class _ScalarOps:
    """Python-float versions; ``maximum``/``minimum`` ignore NaN, ``clip`` maps NaN to clip(0)."""

    @staticmethod
    def maximum(a: float, b: float) -> float:
        return a if a > b else (b if b == b else a)

    @staticmethod
    def minimum(a: float, b: float) -> float:
        return a if a < b else (b if b == b else a)

    @staticmethod
    def clip(x: float, lo: float, hi: float) -> float:
        if x != x:
            x = 0.0
        return lo if x < lo else (hi if x > hi else x)

    isfinite = staticmethod(math.isfinite)

    @staticmethod
    def where(cond: bool, a: float, b: float) -> float:
        return a if cond else b

    abs = staticmethod(abs)  # the builtin: a C call, NaN stays NaN as with np.abs

    @staticmethod
    def logical_or(a: bool, b: bool) -> bool:
        return a or b

    @staticmethod
    def logical_and(a: bool, b: bool) -> bool:
        return a and b

    @staticmethod
    def logical_not(a: bool) -> bool:
        return not a

    any = staticmethod(bool)
    all = staticmethod(bool)


def _clip(x: NDArray[np.float64], lo: Any, hi: Any) -> NDArray[np.float64]:
    # np.clip is minimum(maximum(x, lo), hi); the ufuncs directly skip its Python wrapper
    return np.asarray(np.minimum(np.maximum(np.where(np.isnan(x), 0.0, x), lo), hi))


def _any(x: Any) -> bool:
    return bool(np.count_nonzero(x))


def _all(x: Any) -> bool:
    return bool(np.asarray(x).all())


class _ArrayOps:
    """numpy versions with the same NaN semantics as :class:`_ScalarOps`."""

    maximum = staticmethod(np.fmax)
    minimum = staticmethod(np.fmin)
    clip = staticmethod(_clip)
    isfinite = staticmethod(np.isfinite)
    where = staticmethod(np.where)
    abs = staticmethod(np.abs)
    logical_or = staticmethod(np.logical_or)
    logical_and = staticmethod(np.logical_and)
    logical_not = staticmethod(np.logical_not)
    any = staticmethod(_any)
    all = staticmethod(_all)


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
) -> tuple[Any, Any, Any, Any, Any, Any]:
    """One update for one robot (floats) or many (arrays of equal shape).

    Array callers run it under ``np.errstate(all="ignore")``: invalid robots compute NaNs that are
    then discarded.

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
    speed_mps, turn_radps, flat_accel_u, flat_accel_v, saturated, invalid
    """
    l11, l12, l22, p1, p2, cu, cv, s = theta
    k0, k1 = gains
    vmax, wmax, amax, vmin, vprobe = limits
    u, v, du, dv = state
    ru, rv, rdu, rdv, rau, rav = ref
    prev = ops.clip(prev, 0.0, vmax)
    # the input is usable: finite and of a sane size (one comparison per group; NaN compares False)
    pos_sum = ops.abs(u) + ops.abs(v) + ops.abs(ru) + ops.abs(rv)
    vel_sum = ops.abs(du) + ops.abs(dv) + ops.abs(rdu) + ops.abs(rdv)
    usable = ops.logical_and(
        ops.logical_and(pos_sum <= MAX_POSITION_PX, vel_sum <= MAX_VELOCITY_PX_S),
        ops.abs(rau) + ops.abs(rav) <= MAX_ACCEL_PX_S2,
    )

    # flat-space PD with feedforward
    fu = rau + k1 * (rdu - du) + k0 * (ru - u)
    fv = rav + k1 * (rdv - dv) + k0 * (rv - v)

    # image model at c: Q applied to c_dot and to the flat input
    un = (u - cu) / s
    vn = (v - cv) / s
    d0 = 1.0 + p1 * un + p2 * vn
    sees = d0 > 0.0  # below the horizon (False for NaN)
    usable = ops.logical_and(usable, sees)
    d = ops.where(sees, d0, 1.0)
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

    # probe: straight ahead towards the probe speed (the selections are skipped where no robot
    # needs them: a where() whose condition is everywhere False gives its second operand)
    if ops.any(probing):
        accel = ops.where(probing, (vprobe - prev) / dt, accel)
        turn = ops.where(probing, 0.0, turn)
        lo = ops.where(probing, 0.0, vmin)
    else:
        lo = vmin
    live = ops.logical_and(ops.logical_and(tracked, usable), ops.isfinite(accel + turn))
    invalid = ops.logical_and(tracked, ops.logical_not(live))

    # integrate nu and saturate, keeping the curvature where the limits allow
    da = amax * dt
    step = accel * dt
    step_c = ops.clip(step, -da, da)
    sdes = prev + step_c
    lo = ops.minimum(lo, prev + da)  # below the floor, rise to it within the acceleration limit
    speed = ops.clip(sdes, lo, vmax)
    over = ops.abs(turn) > wmax
    kappa = turn / ops.maximum(speed, 1e-300)  # speed > 0 unless max_accel dt underflows
    if ops.any(over):
        floor = ops.maximum(ops.minimum(prev - da, speed), lo)
        speed_turn = ops.maximum(wmax / ops.maximum(ops.abs(kappa), 1e-12), floor)
        speed = ops.where(over, ops.minimum(speed, speed_turn), speed)
    turn = ops.clip(kappa * speed, -wmax, wmax)
    sat = ops.logical_or(ops.logical_or(step != step_c, sdes != speed), over)
    sat = ops.logical_and(sat, ops.logical_and(live, ops.logical_not(probing)))
    # invalid input: brake straight ahead at the acceleration limit; untracked: zero
    if not ops.all(live):
        speed = ops.where(live, speed, ops.where(invalid, ops.maximum(prev - da, 0.0), 0.0))
        turn = ops.where(live, turn, 0.0)

    # the image acceleration the applied command implies (for the observer): T u + alpha
    a_app = (speed - prev) / dt
    vs = ops.maximum(speed, vmin)
    z1 = xi0 / l22  # J applied to R90 xi = (-xi1, xi0)
    z0 = (-xi1 - l12 * z1) / l11
    pz = p1 * z0 + p2 * z1
    rot_u = d * (z0 + un * pz) * s
    rot_v = d * (z1 + vn * pz) * s
    gain = a_app / vs + 2.0 * r
    au = gain * du + turn * rot_u
    av = gain * dv + turn * rot_v
    live_a = ops.logical_and(live, ops.isfinite(au + av))
    if not ops.all(live_a):
        au = ops.where(live_a, au, 0.0)
        av = ops.where(live_a, av, 0.0)
    return speed, turn, au, av, sat, invalid


def flatness_update1(
    theta: tuple[float, float, float, float, float, float, float, float],
    gains: tuple[float, float],
    limits: tuple[float, float, float, float, float],
    dt: float,
    state: tuple[float, float, float, float],
    ref: tuple[float, ...],
    prev: float,
    probing: bool,
    tracked: bool,
) -> tuple[float, float, float, float, bool, bool]:
    """:func:`flatness_update` with ``ops=SCALAR`` and the ops written inline (one robot, floats).

    The same operations in the same order, so the same floats bit for bit (a test checks it on
    arbitrary floats, NaN and inf included); it only saves the ~40 Python calls of the ``ops``
    namespace, which cost about half of the update on one robot. ``ref`` may be longer than six
    (a path follower's frame tuple): only its first six fields are read.
    """
    l11, l12, l22, p1, p2, cu, cv, s = theta
    k0, k1 = gains
    vmax, wmax, amax, vmin, vprobe = limits
    u, v, du, dv = state
    ru, rv, rdu, rdv, rau, rav = ref[0], ref[1], ref[2], ref[3], ref[4], ref[5]
    if prev != prev:  # clip(prev, 0, vmax)
        prev = 0.0
    prev = 0.0 if prev < 0.0 else (vmax if prev > vmax else prev)
    usable = (
        abs(u) + abs(v) + abs(ru) + abs(rv) <= MAX_POSITION_PX
        and abs(du) + abs(dv) + abs(rdu) + abs(rdv) <= MAX_VELOCITY_PX_S
        and abs(rau) + abs(rav) <= MAX_ACCEL_PX_S2
    )

    fu = rau + k1 * (rdu - du) + k0 * (ru - u)
    fv = rav + k1 * (rdv - dv) + k0 * (rv - v)

    un = (u - cu) / s
    vn = (v - cv) / s
    d0 = 1.0 + p1 * un + p2 * vn
    sees = d0 > 0.0
    usable = usable and sees
    d = d0 if sees else 1.0
    dun, dvn = du / s, dv / s
    kk = (p1 * dun + p2 * dvn) / d
    y0, y1 = (dun - un * kk) / d, (dvn - vn * kk) / d
    xi0, xi1 = l11 * y0 + l12 * y1, l22 * y1
    fun, fvn = fu / s, fv / s
    kf = (p1 * fun + p2 * fvn) / d
    g0, g1 = (fun - un * kf) / d, (fvn - vn * kf) / d
    q0, q1 = l11 * g0 + l12 * g1, l22 * g1
    r = kk

    vf = prev if prev > vmin else (vmin if vmin == vmin else prev)
    accel = (xi0 * q0 + xi1 * q1) / vf - 2.0 * r * vf
    det_q = l11 * l22 / (d * d * d * s * s)
    turn = det_q * (du * fv - dv * fu) / (vf * vf)

    if probing:
        accel = (vprobe - prev) / dt
        turn = 0.0
        lo = 0.0
    else:
        lo = vmin
    live = tracked and usable and math.isfinite(accel + turn)
    invalid = tracked and not live

    da = amax * dt
    step = accel * dt
    x = step if step == step else 0.0  # clip(step, -da, da)
    step_c = -da if x < -da else (da if x > da else x)
    sdes = prev + step_c
    x = prev + da  # minimum(lo, prev + da)
    lo = lo if lo < x else (x if x == x else lo)
    x = sdes if sdes == sdes else 0.0  # clip(sdes, lo, vmax)
    speed = lo if x < lo else (vmax if x > vmax else x)
    over = abs(turn) > wmax
    kappa = turn / (speed if speed > 1e-300 else 1e-300)
    if over:
        x = prev - da  # floor = maximum(minimum(prev - da, speed), lo)
        x = x if x < speed else (speed if speed == speed else x)
        floor = x if x > lo else (lo if lo == lo else x)
        x = abs(kappa)
        x = wmax / (x if x > 1e-12 else 1e-12)
        speed_turn = x if x > floor else (floor if floor == floor else x)
        speed = speed if speed < speed_turn else (speed_turn if speed_turn == speed_turn else speed)
    x = kappa * speed
    x = x if x == x else 0.0  # clip(kappa * speed, -wmax, wmax)
    turn = -wmax if x < -wmax else (wmax if x > wmax else x)
    sat = step != step_c or sdes != speed or over
    sat = sat and (live and not probing)
    if not live:
        x = prev - da
        speed = (x if x > 0.0 else 0.0) if invalid else 0.0
        turn = 0.0

    a_app = (speed - prev) / dt
    vs = speed if speed > vmin else (vmin if vmin == vmin else speed)
    z1 = xi0 / l22
    z0 = (-xi1 - l12 * z1) / l11
    pz = p1 * z0 + p2 * z1
    rot_u = d * (z0 + un * pz) * s
    rot_v = d * (z1 + vn * pz) * s
    gain = a_app / vs + 2.0 * r
    au = gain * du + turn * rot_u
    av = gain * dv + turn * rot_v
    if not (live and math.isfinite(au + av)):
        au = av = 0.0
    return speed, turn, au, av, sat, invalid


def projected_update(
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
) -> tuple[Any, Any, Any, Any, Any, Any]:
    """:func:`flatness_update` with the limits applied as a projection (docs/math.md §12).

    The same flat law and map; only the saturation differs. :func:`flatness_update` keeps the
    curvature and lowers the speed when the turn rate is over its limit; this one clips the
    forward acceleration and the turn rate *independently*, which gives the admissible command
    whose ground-frame acceleration ``nu_dot e + nu omega e_perp`` is closest to the one the flat
    law asked for. The speed is never lowered to make room for a turn (no slow-down spiral at
    the speed limit); the time scaling of the reference (:mod:`pixelpath.path.timing`) is what
    slows the robot for a tight curve. Where no limit acts both give the same command (to rounding:
    the curvature form computes ``(turn / speed) * speed``).

    Array callers run it under ``np.errstate(all="ignore")``: invalid robots compute NaNs that are
    then discarded.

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
    speed_mps, turn_radps, flat_accel_u, flat_accel_v, saturated, invalid
    """
    l11, l12, l22, p1, p2, cu, cv, s = theta
    k0, k1 = gains
    vmax, wmax, amax, vmin, vprobe = limits
    u, v, du, dv = state
    ru, rv, rdu, rdv, rau, rav = ref
    prev = ops.clip(prev, 0.0, vmax)
    # the input is usable: finite and of a sane size (one comparison per group; NaN compares False)
    pos_sum = ops.abs(u) + ops.abs(v) + ops.abs(ru) + ops.abs(rv)
    vel_sum = ops.abs(du) + ops.abs(dv) + ops.abs(rdu) + ops.abs(rdv)
    usable = ops.logical_and(
        ops.logical_and(pos_sum <= MAX_POSITION_PX, vel_sum <= MAX_VELOCITY_PX_S),
        ops.abs(rau) + ops.abs(rav) <= MAX_ACCEL_PX_S2,
    )

    # flat-space PD with feedforward
    fu = rau + k1 * (rdu - du) + k0 * (ru - u)
    fv = rav + k1 * (rdv - dv) + k0 * (rv - v)

    # image model at c: Q applied to c_dot and to the flat input
    un = (u - cu) / s
    vn = (v - cv) / s
    d0 = 1.0 + p1 * un + p2 * vn
    sees = d0 > 0.0  # below the horizon (False for NaN)
    usable = ops.logical_and(usable, sees)
    d = ops.where(sees, d0, 1.0)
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

    # probe: straight ahead towards the probe speed (the selections are skipped where no robot
    # needs them: a where() whose condition is everywhere False gives its second operand)
    if ops.any(probing):
        accel = ops.where(probing, (vprobe - prev) / dt, accel)
        turn = ops.where(probing, 0.0, turn)
        lo = ops.where(probing, 0.0, vmin)
    else:
        lo = vmin
    live = ops.logical_and(ops.logical_and(tracked, usable), ops.isfinite(accel + turn))
    invalid = ops.logical_and(tracked, ops.logical_not(live))

    # integrate nu and saturate: the acceleration and the turn rate clipped independently
    da = amax * dt
    step = accel * dt
    step_c = ops.clip(step, -da, da)
    sdes = prev + step_c
    lo = ops.minimum(lo, prev + da)  # below the floor, rise to it within the acceleration limit
    speed = ops.clip(sdes, lo, vmax)
    over = ops.abs(turn) > wmax
    # the projection: the turn rate is clipped on its own (the speed is left alone)
    turn = ops.clip(turn, -wmax, wmax)
    sat = ops.logical_or(ops.logical_or(step != step_c, sdes != speed), over)
    sat = ops.logical_and(sat, ops.logical_and(live, ops.logical_not(probing)))
    # invalid input: brake straight ahead at the acceleration limit; untracked: zero
    if not ops.all(live):
        speed = ops.where(live, speed, ops.where(invalid, ops.maximum(prev - da, 0.0), 0.0))
        turn = ops.where(live, turn, 0.0)

    # the image acceleration the applied command implies (for the observer): T u + alpha
    a_app = (speed - prev) / dt
    vs = ops.maximum(speed, vmin)
    z1 = xi0 / l22  # J applied to R90 xi = (-xi1, xi0)
    z0 = (-xi1 - l12 * z1) / l11
    pz = p1 * z0 + p2 * z1
    rot_u = d * (z0 + un * pz) * s
    rot_v = d * (z1 + vn * pz) * s
    gain = a_app / vs + 2.0 * r
    au = gain * du + turn * rot_u
    av = gain * dv + turn * rot_v
    live_a = ops.logical_and(live, ops.isfinite(au + av))
    if not ops.all(live_a):
        au = ops.where(live_a, au, 0.0)
        av = ops.where(live_a, av, 0.0)
    return speed, turn, au, av, sat, invalid


def projected_update1(
    theta: tuple[float, float, float, float, float, float, float, float],
    gains: tuple[float, float],
    limits: tuple[float, float, float, float, float],
    dt: float,
    state: tuple[float, float, float, float],
    ref: tuple[float, ...],
    prev: float,
    probing: bool,
    tracked: bool,
) -> tuple[float, float, float, float, bool, bool]:
    """:func:`projected_update` with ``ops=SCALAR`` and the ops written inline (one robot, floats).

    The same operations in the same order, so the same floats bit for bit (a test checks it on
    arbitrary floats, NaN and inf included); it only saves the ~40 Python calls of the ``ops``
    namespace, which cost about half of the update on one robot. ``ref`` may be longer than six
    (a path follower's frame tuple): only its first six fields are read.
    """
    l11, l12, l22, p1, p2, cu, cv, s = theta
    k0, k1 = gains
    vmax, wmax, amax, vmin, vprobe = limits
    u, v, du, dv = state
    ru, rv, rdu, rdv, rau, rav = ref[0], ref[1], ref[2], ref[3], ref[4], ref[5]
    if prev != prev:  # clip(prev, 0, vmax)
        prev = 0.0
    prev = 0.0 if prev < 0.0 else (vmax if prev > vmax else prev)
    usable = (
        abs(u) + abs(v) + abs(ru) + abs(rv) <= MAX_POSITION_PX
        and abs(du) + abs(dv) + abs(rdu) + abs(rdv) <= MAX_VELOCITY_PX_S
        and abs(rau) + abs(rav) <= MAX_ACCEL_PX_S2
    )

    fu = rau + k1 * (rdu - du) + k0 * (ru - u)
    fv = rav + k1 * (rdv - dv) + k0 * (rv - v)

    un = (u - cu) / s
    vn = (v - cv) / s
    d0 = 1.0 + p1 * un + p2 * vn
    sees = d0 > 0.0
    usable = usable and sees
    d = d0 if sees else 1.0
    dun, dvn = du / s, dv / s
    kk = (p1 * dun + p2 * dvn) / d
    y0, y1 = (dun - un * kk) / d, (dvn - vn * kk) / d
    xi0, xi1 = l11 * y0 + l12 * y1, l22 * y1
    fun, fvn = fu / s, fv / s
    kf = (p1 * fun + p2 * fvn) / d
    g0, g1 = (fun - un * kf) / d, (fvn - vn * kf) / d
    q0, q1 = l11 * g0 + l12 * g1, l22 * g1
    r = kk

    vf = prev if prev > vmin else (vmin if vmin == vmin else prev)
    accel = (xi0 * q0 + xi1 * q1) / vf - 2.0 * r * vf
    det_q = l11 * l22 / (d * d * d * s * s)
    turn = det_q * (du * fv - dv * fu) / (vf * vf)

    if probing:
        accel = (vprobe - prev) / dt
        turn = 0.0
        lo = 0.0
    else:
        lo = vmin
    live = tracked and usable and math.isfinite(accel + turn)
    invalid = tracked and not live

    da = amax * dt
    step = accel * dt
    x = step if step == step else 0.0  # clip(step, -da, da)
    step_c = -da if x < -da else (da if x > da else x)
    sdes = prev + step_c
    x = prev + da  # minimum(lo, prev + da)
    lo = lo if lo < x else (x if x == x else lo)
    x = sdes if sdes == sdes else 0.0  # clip(sdes, lo, vmax)
    speed = lo if x < lo else (vmax if x > vmax else x)
    over = abs(turn) > wmax
    x = turn if turn == turn else 0.0  # clip(turn, -wmax, wmax): the projection
    turn = -wmax if x < -wmax else (wmax if x > wmax else x)
    sat = step != step_c or sdes != speed or over
    sat = sat and (live and not probing)
    if not live:
        x = prev - da
        speed = (x if x > 0.0 else 0.0) if invalid else 0.0
        turn = 0.0

    a_app = (speed - prev) / dt
    vs = speed if speed > vmin else (vmin if vmin == vmin else speed)
    z1 = xi0 / l22
    z0 = (-xi1 - l12 * z1) / l11
    pz = p1 * z0 + p2 * z1
    rot_u = d * (z0 + un * pz) * s
    rot_v = d * (z1 + vn * pz) * s
    gain = a_app / vs + 2.0 * r
    au = gain * du + turn * rot_u
    av = gain * dv + turn * rot_v
    if not (live and math.isfinite(au + av)):
        au = av = 0.0
    return speed, turn, au, av, sat, invalid
