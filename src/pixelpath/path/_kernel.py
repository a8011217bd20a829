"""The path reference (windowed closest point + reference frame), fused for speed.

Two forms of the arithmetic of :meth:`QuadraticPath.closest` (with a ``(0, f)`` window),
``max(s, s_prev)`` and :meth:`PathFollower.frame <pixelpath.path.follow.PathFollower.frame>`,
which stay the reference implementation:

* **one robot, Python floats** (:class:`FloatPath`, :func:`closest1`, :func:`frame1`): the few
  segments the window meets are solved one by one in plain floats (no numpy call on the way), the
  branches of the cubic taken rather than masked;
* **many robots, each on its own path, numpy** (:class:`PathSet`, :class:`Robots`,
  :func:`step_batch`, :func:`frame_batch`): the segments of every path are packed one row per
  segment; each robot gathers only the segments its window meets (padded to the largest count of
  the step) and the corrected eq. (17) cubic is solved for all (segment, robot) pairs at once,
  lane for lane with the reference's operations (:func:`_stationary_points_batch`).

The speed profile and chain rule, :func:`chain_rule`, are one source for both forms: its few
non-arithmetic operations go through an ``ops`` namespace, :data:`SCALAR` or :data:`ARRAY` (as in
:mod:`pixelpath.control._kernel`). The cubic is not: the float form branches where the array form
masks (tests/path/test_kernel.py checks both against the reference).

Every operation is in the reference's order, so the batched form reproduces the reference bit for
bit (as on every frame of the demo run), and the float form differs only where a transcendental
does: numpy may use SIMD implementations of
``arccos``, ``cbrt``, ``arcsinh`` and ``hypot`` that differ from :mod:`math`'s in the last bit (on
AVX-512 machines they do), and its 16-term Gauss-Legendre sum is added in order, numpy's by BLAS.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from pixelpath._types import FloatArray, IntArray
from pixelpath.errors import PathError
from pixelpath.path.quadratic import (
    _GL_T,
    _GL_WT,
    _HALF_SQRT3,
    _LINEAR_RTOL,
    QuadraticPath,
    _arc_gauss,
)

__all__ = [
    "ARRAY",
    "SCALAR",
    "FloatPath",
    "Options",
    "PathSet",
    "Robots",
    "chain_rule",
    "closest1",
    "frame1",
    "frame_batch",
    "step_batch",
]


_GL_NODES: tuple[tuple[float, float], ...] = tuple(
    (float(t), float(w)) for t, w in zip(_GL_T, _GL_WT, strict=True)
)
#: The compiled kernel's constants (``pixelpath._ckernel.path_step``): the 16 Gauss-Legendre nodes
#: on [0, 1], their weights, then sqrt(3) / 2.
C_CONSTANTS: bytes = np.array([*_GL_T, *_GL_WT, _HALF_SQRT3], dtype=np.float64).tobytes()


def c_options(opt: Options, n: int) -> FloatArray:
    """``opt`` as the compiled kernel reads it: ``(n, 7)`` rows of (speed, end_sq, two_decel,
    decel, window, arc_timing as 0/1, dt) per robot."""
    cols = (
        opt.speed_px_s,
        opt.end_sq,
        opt.two_decel,
        opt.decel_px_s2,
        opt.window_px,
        np.asarray(opt.arc_timing, dtype=np.float64),
        opt.dt_s,
    )
    return np.ascontiguousarray(
        np.stack([np.broadcast_to(np.asarray(c, dtype=np.float64), (n,)) for c in cols], axis=-1)
    )


# ----------------------------------------------------------------------------- ops namespaces
class _ScalarOps:
    sqrt = staticmethod(math.sqrt)

    @staticmethod
    def maximum(a: float, b: float) -> float:
        return a if a > b else b

    @staticmethod
    def where(cond: bool, a: float, b: float) -> float:
        return a if cond else b

    @staticmethod
    def logical_or(a: bool, b: bool) -> bool:
        return a or b


class _ArrayOps:
    sqrt = staticmethod(np.sqrt)
    maximum = staticmethod(np.maximum)
    where = staticmethod(np.where)
    logical_or = staticmethod(np.logical_or)


SCALAR: Any = _ScalarOps()
ARRAY: Any = _ArrayOps()


@dataclass(frozen=True, slots=True)
class Options:
    """The follower's constants, as the kernels read them: floats, or (R,) arrays per robot.

    speed_px_s : V (or kappa); end_sq : ``end_speed_px_s**2``; two_decel : ``2 decel_px_s2``;
    decel_px_s2; dt_s; window_px : forward extent of the progress window; arc_timing :
    ``timing == "arc_length"`` (a Python bool, or a bool array per robot).
    """

    speed_px_s: Any
    end_sq: Any
    two_decel: Any
    decel_px_s2: Any
    dt_s: Any
    window_px: Any
    arc_timing: Any

    def subset(self, robots: IntArray) -> Options:
        """The options of some robots (per-robot arrays indexed, shared values kept)."""
        values = [getattr(self, name) for name in _OPTION_FIELDS]
        return Options(*(v[robots] if isinstance(v, np.ndarray) else v for v in values))


_OPTION_FIELDS = (
    "speed_px_s",
    "end_sq",
    "two_decel",
    "decel_px_s2",
    "dt_s",
    "window_px",
    "arc_timing",
)


def chain_rule(
    ops: Any,
    opt: Options,
    s: Any,
    s_max: Any,
    remaining: Any,
    d1u: Any,
    d1v: Any,
    d2u: Any,
    d2v: Any,
) -> tuple[Any, Any, Any, Any, Any, Any, Any]:
    """Speed profile, velocity, acceleration, unit tangent and done flag at progress ``s``.

    Floats (``ops=SCALAR``) or arrays of one shape (``ops=ARRAY``). ``d1 = c'(s)``, ``d2 = c''(s)``,
    ``remaining`` the arc length left [px]. The order of every operation is that of
    :meth:`PathFollower.frame <pixelpath.path.follow.PathFollower.frame>` and
    :meth:`PathFollower.speed_profile <pixelpath.path.follow.PathFollower.speed_profile>`.

    Returns
    -------
    du, dv, ddu, ddv, tangent_u, tangent_v, done
        Reference velocity [px/s], acceleration [px/s²], unit tangent, and the done flag.
    """
    norm2 = d1u * d1u + d1v * d1v
    norm = ops.sqrt(norm2)
    ramp = ops.sqrt(opt.end_sq + opt.two_decel * ops.maximum(remaining, 0.0))
    braking = ramp < opt.speed_px_s
    speed = ops.where(braking, ramp, opt.speed_px_s)
    dspeed = ops.where(braking, -opt.decel_px_s2, 0.0)
    arc_timing = opt.arc_timing
    if arc_timing is True:
        s_dot = speed / norm
        s_ddot = dspeed / norm - speed * speed * (d1u * d2u + d1v * d2v) / (norm2 * norm2)
        travel = speed * opt.dt_s
    elif arc_timing is False:
        s_dot = speed
        s_ddot = dspeed * norm
        travel = speed * norm * opt.dt_s
    else:  # per robot (arrays): both, selected
        s_dot = ops.where(arc_timing, speed / norm, speed)
        s_ddot = ops.where(
            arc_timing,
            dspeed / norm - speed * speed * (d1u * d2u + d1v * d2v) / (norm2 * norm2),
            dspeed * norm,
        )
        travel = ops.where(arc_timing, speed * opt.dt_s, speed * norm * opt.dt_s)
    sd2 = s_dot * s_dot
    done = ops.logical_or(remaining <= travel, s >= s_max)
    return (
        d1u * s_dot,
        d1v * s_dot,
        d2u * sd2 + d1u * s_ddot,
        d2v * sd2 + d1v * s_ddot,
        d1u / norm,
        d1v / norm,
        done,
    )


# ----------------------------------------------------------------------------- arc constants
def _arc_constants(path: QuadraticPath) -> FloatArray:
    """Per segment ``(t0, e, e², safe_e, has_e, ½|w|, F(t0))`` of the closed-form arc, (7, n).

    With the expressions of ``quadratic._arc_closed`` (numpy, so ``F(t0)`` is bit for bit the value
    the reference computes); only ``F(t1)`` depends on the query.
    """
    a2, a1 = path.a2, path.a1
    with np.errstate(all="ignore"):  # closed-form lanes only are read; Gauss lanes may overflow
        wu, wv = 2.0 * a2[:, 0], 2.0 * a2[:, 1]
        w2 = wu * wu + wv * wv
        safe_w2 = np.where(w2 > 0.0, w2, 1.0)
        t0 = (wu * a1[:, 0] + wv * a1[:, 1]) / safe_w2
        e = np.abs(wu * a1[:, 1] - wv * a1[:, 0]) / safe_w2
        has_e = e > 1e-100
        safe_e = np.where(has_e, e, 1.0)
        log_term = np.where(has_e, e * e * np.arcsinh(t0 / safe_e), 0.0)
        f0 = t0 * np.hypot(t0, e) + log_term
        half = 0.5 * np.sqrt(w2)
        e_sq = e * e
    return np.stack([t0, e, e_sq, safe_e, has_e.astype(np.float64), half, f0])


# ----------------------------------------------------------------------------- one robot, floats
@dataclass(frozen=True, slots=True, eq=False, repr=False)
class FloatPath:
    """A :class:`QuadraticPath` unpacked into per-segment tuples of Python floats.

    ``closest_rows[j] = (s0, h, a0u, a0v, au, av, bu, bv, k3, k2, bb, ...)`` (the scaled
    closest-point coefficients of ``QuadraticPath._scaled``, then the cubic's query-independent
    intermediates of :func:`_cubic_constants`) and ``frame_rows[j] = (s0, a2u, a2v, a1u, a1v, a0u,
    a0v, arc_start, closed, t0, e, e², safe_e, has_e, ½|w|, F(t0))``; ``s0``/``s_end`` the segment
    bounds; ``s_max``, ``length_px`` and ``n`` (segments).
    """

    path: QuadraticPath
    closest_rows: tuple[tuple[float, ...], ...] = field(init=False)
    frame_rows: tuple[tuple[Any, ...], ...] = field(init=False)
    s0: tuple[float, ...] = field(init=False)
    s_end: tuple[float, ...] = field(init=False)
    s_max: float = field(init=False)
    length_px: float = field(init=False)
    n: int = field(init=False)

    def __post_init__(self) -> None:
        p = self.path
        au, av, bu, bv, k3, k2, bb, s_end = p._scaled
        closest = np.stack(
            [
                p.s0,
                p.h,
                p.a0[:, 0],
                p.a0[:, 1],
                au,
                av,
                bu,
                bv,
                k3,
                k2,
                bb,
                *_cubic_constants(k3, k2),
            ]
        )
        t0, e, e_sq, safe_e, has_e, half, f0 = _arc_constants(p)
        arc_start = p._arc_start[:-1]
        frame = []
        for j in range(p.n_segments):
            frame.append(
                (
                    float(p.s0[j]),
                    float(p.a2[j, 0]),
                    float(p.a2[j, 1]),
                    float(p.a1[j, 0]),
                    float(p.a1[j, 1]),
                    float(p.a0[j, 0]),
                    float(p.a0[j, 1]),
                    float(arc_start[j]),
                    bool(p._closed_form[j]),
                    float(t0[j]),
                    float(e[j]),
                    float(e_sq[j]),
                    float(safe_e[j]),
                    bool(has_e[j]),
                    float(half[j]),
                    float(f0[j]),
                )
            )
        setter = object.__setattr__
        setter(self, "closest_rows", tuple(tuple(float(x) for x in col) for col in closest.T))
        setter(self, "frame_rows", tuple(frame))
        setter(self, "s0", tuple(float(x) for x in p.s0))
        setter(self, "s_end", tuple(float(x) for x in s_end))
        setter(self, "s_max", p.s_max)
        setter(self, "length_px", p.length_px)
        setter(self, "n", p.n_segments)

    def first_segment(self, lo: float, start: int = 0) -> int:
        """First segment ``j >= start`` with ``s_end[j] >= lo`` (``searchsorted(..., "left")``).

        ``start`` must not exceed the answer (a cursor from a smaller ``lo``).
        """
        s_end, j, last = self.s_end, start, self.n - 1
        while j < last and s_end[j] < lo:
            j += 1
        return j if s_end[j] >= lo else self.n

    def locate(self, s: float, j: int) -> int:
        """Segment of ``s`` as ``QuadraticPath._locate`` picks it, searching from segment ``j``."""
        s0, last = self.s0, self.n - 1
        while j < last and s0[j + 1] <= s:
            j += 1
        while j > 0 and s0[j] > s:
            j -= 1
        return j


def _roots1(
    k3: float,
    k2: float,
    k1: float,
    k0: float,
    k32: float,
    inv_k3: float,
    shift: float,
    shift2: float,
    shift3: float,
    k3_3: float,
    k2_2: float,
) -> list[float]:
    """The distinct values ``_real_stationary_points`` returns for one cubic, in its slot order.

    One value where the cubic is linear or has one real root (the last two slots then hold the same
    value), three otherwise; non-finite values become 0 before the two guarded Newton steps.
    ``k32 .. k2_2`` are the segment's query-independent intermediates (:func:`_cubic_constants`).
    """
    if k32 <= _LINEAR_RTOL * (abs(k1) + abs(k0)):
        xs = [-k0 / k1 if k1 != 0.0 else 0.0]
    elif k3 == 0.0:  # only by underflow; numpy's inf/NaN lanes become 0 there
        xs = [0.0]
    else:
        c = k1 * inv_k3
        p3 = c / 3.0 - shift2
        q2 = shift3 + 0.5 * (k0 * inv_k3 - shift * c)
        disc = q2 * q2 + p3 * p3 * p3
        if disc <= 0.0:  # three real roots: t = 2 sqrt(-p/3) cos(theta - 2 pi k / 3)
            neg_p3 = -p3 if -p3 > 0.0 else 0.0
            root_p = math.sqrt(neg_p3)
            cube = neg_p3 * root_p
            cos3 = -q2 / (cube if cube > 0.0 else 1.0)
            cos3 = -1.0 if cos3 < -1.0 else (1.0 if cos3 > 1.0 else cos3)
            theta = math.acos(cos3) / 3.0
            r_cos = 2.0 * root_p * math.cos(theta)
            r_sin = 2.0 * root_p * math.sin(theta)
            half_cos, half_sin = -0.5 * r_cos, _HALF_SQRT3 * r_sin
            xs = [r_cos - shift, half_cos + half_sin - shift, half_cos - half_sin - shift]
        else:  # one real root (Cardano without cancellation) and the real part of the pair
            u = math.cbrt(-q2 - math.copysign(math.sqrt(disc), q2))
            if u == 0.0:
                xs = [0.0]
            else:
                real = u - p3 / u
                xs = [real - shift, -0.5 * real - shift]
    for i, x in enumerate(xs):
        if x - x != 0.0:  # inf or NaN
            x = 0.0
        # Newton polish, each step kept only where it reduces |g| (numpy's step is inf or NaN
        # where g' = 0, never kept). A first step not kept leaves the second the same step, not
        # kept either, so it is skipped.
        g = ((k3 * x + k2) * x + k1) * x + k0
        dg = (k3_3 * x + k2_2) * x + k1
        if dg != 0.0:
            x_new = x - g / dg
            g_new = ((k3 * x_new + k2) * x_new + k1) * x_new + k0
            if abs(g_new) < abs(g):
                x = x_new
                dg = (k3_3 * x + k2_2) * x + k1
                if dg != 0.0:
                    x_new = x - g_new / dg
                    if abs(((k3 * x_new + k2) * x_new + k1) * x_new + k0) < abs(g_new):
                        x = x_new
            xs[i] = x
        else:
            xs[i] = x
    return xs


def closest1(
    fp: FloatPath, first: int, qu: float, qv: float, lo: float, hi: float
) -> tuple[int, float]:
    """Closest point to ``(qu, qv)`` with ``s`` in ``[lo, hi]``: ``(segment, s)``.

    The segments from ``first`` (the first meeting the window) while ``s0 <= hi``; on each the
    candidates are both window ends and the cubic's stationary points clipped to the window, in the
    order of ``QuadraticPath._closest_block``; the strictly smallest squared distance wins, so ties
    go to the earlier candidate and the lower segment.
    """
    rows, s0s, n = fp.closest_rows, fp.s0, fp.n
    best = math.inf
    best_j, best_x = first, 0.0
    j = first
    while j < n and s0s[j] <= hi:
        s0, h, a0u, a0v, au, av, bu, bv, k3, k2, bb, *cubic = rows[j]
        cu = a0u - qu
        cv = a0v - qv
        x0 = (lo - s0) / h
        x0 = 0.0 if x0 < 0.0 else (1.0 if x0 > 1.0 else x0)
        x1 = (hi - s0) / h
        x1 = 0.0 if x1 < 0.0 else (1.0 if x1 > 1.0 else x1)
        du = (au * x0 + bu) * x0 + cu
        dv = (av * x0 + bv) * x0 + cv
        seg_best, seg_x = du * du + dv * dv, x0
        du = (au * x1 + bu) * x1 + cu
        dv = (av * x1 + bv) * x1 + cv
        d2 = du * du + dv * dv
        if d2 < seg_best:
            seg_best, seg_x = d2, x1
        for r in _roots1(k3, k2, bb + 2.0 * (au * cu + av * cv), bu * cu + bv * cv, *cubic):
            x = x0 if r < x0 else (x1 if r > x1 else r)
            du = (au * x + bu) * x + cu
            dv = (av * x + bv) * x + cv
            d2 = du * du + dv * dv
            if d2 < seg_best:
                seg_best, seg_x = d2, x
        if seg_best < best:
            best, best_j, best_x = seg_best, j, seg_x
        j += 1
    return best_j, s0s[best_j] + best_x * rows[best_j][1]


def frame1(
    fp: FloatPath, opt: Options, s: float, j: int
) -> tuple[float, float, float, float, float, float, float, float, float, float, float, bool]:
    """The reference frame at progress ``s`` (segment hint ``j``), in Python floats.

    Returns ``(u, v, du, dv, ddu, ddv, s, arc, remaining, tangent_u, tangent_v, done)``.
    Raises ZeroDivisionError where ``|c'(s)| = 0`` (a cusp), where the reference divides by zero.
    """
    sc = 0.0 if s < 0.0 else (fp.s_max if s > fp.s_max else s)
    j = fp.locate(sc, j)
    s0, a2u, a2v, a1u, a1v, a0u, a0v, arc0, closed, t0, e, e_sq, safe_e, has_e, half, f0 = (
        fp.frame_rows[j]
    )
    sigma = sc - s0
    d1u = 2.0 * a2u * sigma + a1u
    d1v = 2.0 * a2v * sigma + a1v
    if closed:
        t1 = sigma + t0
        f1 = t1 * math.hypot(t1, e)
        if has_e:
            f1 += e_sq * math.asinh(t1 / safe_e)
        arc = arc0 + half * (f1 - f0)
    else:
        total = 0.0
        wu, wv = 2.0 * a2u, 2.0 * a2v
        for t, w in _GL_NODES:
            node = sigma * t
            total += math.hypot(wu * node + a1u, wv * node + a1v) * w
        arc = arc0 + sigma * total
    remaining = fp.length_px - arc
    # chain_rule(SCALAR, ...) with the ops written inline (the same operations in its order)
    d2u, d2v = 2.0 * a2u, 2.0 * a2v
    norm2 = d1u * d1u + d1v * d1v
    norm = math.sqrt(norm2)
    ramp = math.sqrt(opt.end_sq + opt.two_decel * (remaining if remaining > 0.0 else 0.0))
    if ramp < opt.speed_px_s:
        speed, dspeed = ramp, -opt.decel_px_s2
    else:
        speed, dspeed = opt.speed_px_s, 0.0
    if opt.arc_timing:
        s_dot = speed / norm
        s_ddot = dspeed / norm - speed * speed * (d1u * d2u + d1v * d2v) / (norm2 * norm2)
        travel = speed * opt.dt_s
    else:
        s_dot = speed
        s_ddot = dspeed * norm
        travel = speed * norm * opt.dt_s
    sd2 = s_dot * s_dot
    return (
        (a2u * sigma + a1u) * sigma + a0u,
        (a2v * sigma + a1v) * sigma + a0v,
        d1u * s_dot,
        d1v * s_dot,
        d2u * sd2 + d1u * s_ddot,
        d2v * sd2 + d1v * s_ddot,
        s,
        arc,
        remaining,
        d1u / norm,
        d1v / norm,
        remaining <= travel or s >= fp.s_max,
    )


# ----------------------------------------------------------------------------- many robots, numpy
def _cubic_constants(k3: FloatArray, k2: FloatArray) -> list[FloatArray]:
    """The query-independent intermediates of ``_real_stationary_points``, per segment.

    Each is the very expression the reference evaluates per (query, segment) pair (``k3 >= 0``, so
    ``|k3| = k3``), so precomputing them changes no bit. ``k3 = 0`` (a straight segment, where the
    cubic is linear) gives inf/NaN, unused there, as in the reference.
    """
    with np.errstate(all="ignore"):
        inv_k3 = 1.0 / k3
        shift = k2 * inv_k3 / 3.0
        return [
            np.abs(k3) + np.abs(k2),
            inv_k3,
            shift,
            shift * shift,
            shift * shift * shift,
            3.0 * k3,
            2.0 * k2,
        ]


def _stationary_points_batch(
    k3: FloatArray,
    k2: FloatArray,
    k1: FloatArray,
    k0: FloatArray,
    cubic: Sequence[FloatArray] | FloatArray,
) -> FloatArray:
    """``quadratic._real_stationary_points`` for the batch, operation for operation per lane.

    The query-independent intermediates come precomputed (:func:`_cubic_constants`), and a branch
    (three real roots, one real root, linear) is only evaluated when some lane takes it: every lane
    gets exactly the operations the reference gives it, in the same order. Call under
    ``np.errstate(all="ignore")`` (lanes a formula does not apply to may produce inf/NaN there).
    """
    k32, inv_k3, shift, shift2, shift3, k3_3, k2_2 = cubic
    linear = k32 <= _LINEAR_RTOL * (np.abs(k1) + np.abs(k0))
    c = k1 * inv_k3
    p3 = c / 3.0 - shift2
    q2 = shift3 + 0.5 * (k0 * inv_k3 - shift * c)
    disc = q2 * q2 + p3 * p3 * p3
    three = disc <= 0.0
    n_three, size = np.count_nonzero(three), three.size
    x = np.empty((3, *three.shape))
    if n_three < size:  # one real root: u³ = −q/2 − sign(q)√disc, and u v = −p/3
        u = np.cbrt(-q2 - np.copysign(np.sqrt(np.maximum(disc, 0.0)), q2))
        real = u - p3 / u
        pair = -0.5 * real
    if n_three:  # three real roots: t = 2√(−p/3) cos(θ − 2πk/3)
        neg_p3 = np.maximum(-p3, 0.0)
        root_p = np.sqrt(neg_p3)
        cube = neg_p3 * root_p
        cos3 = np.minimum(np.maximum(-q2 / np.where(cube > 0.0, cube, 1.0), -1.0), 1.0)
        theta = np.arccos(cos3) / 3.0
        r_cos, r_sin = 2.0 * root_p * np.cos(theta), 2.0 * root_p * np.sin(theta)
        half_cos, half_sin = -0.5 * r_cos, _HALF_SQRT3 * r_sin
        if n_three == size:
            x[0], x[1], x[2] = r_cos, half_cos + half_sin, half_cos - half_sin
        else:
            x[0] = np.where(three, r_cos, real)
            x[1] = np.where(three, half_cos + half_sin, pair)
            x[2] = np.where(three, half_cos - half_sin, pair)
    else:
        x[0] = real
        x[1:] = pair
    x = np.where(linear, -k0 / k1, x - shift) if np.count_nonzero(linear) else x - shift
    x = np.where(np.isfinite(x), x, 0.0)
    g = ((k3 * x + k2) * x + k1) * x + k0
    for step in range(2):  # Newton polish, kept only where it reduces |g| (NaN never does)
        x_new = x - g / ((k3_3 * x + k2_2) * x + k1)
        g_new = ((k3 * x_new + k2) * x_new + k1) * x_new + k0
        better = np.abs(g_new) < np.abs(g)
        x = np.where(better, x_new, x)
        if step == 0:
            g = np.where(better, g_new, g)
    return x


@dataclass(frozen=True, slots=True, eq=False, repr=False)
class PathSet:
    """Several paths packed for the batched follower: their segments in flat arrays.

    Build it with :meth:`from_paths`. Path ``p``'s segments are the flat indices
    ``start[p] .. last[p]``, followed by a sentinel at ``last[p] + 1`` whose bounds are +inf, so a
    cursor walking forward stops at the end of its path without a bound check. One row per segment
    (a row gather is one copy per index): ``closest`` (N, 18) holds the closest-point channels
    ``(s0, h, a0u, a0v, au, av, bu, bv, k3, k2, bb)`` (``QuadraticPath._scaled``) and the cubic's
    query-independent intermediates (:func:`_cubic_constants`); ``frame`` (N, 18) the frame
    channels ``(s0, a2u, a2v, a1u, a1v, a0u, a0v, wu, wv, arc_start, closed, t0, e, e², safe_e,
    has_e, ½|w|, F(t0))`` (``w = 2 a2``; flags as 0/1). ``bounds`` (2, N) is ``(s_end, s0)``.
    """

    paths: tuple[QuadraticPath, ...]
    start: IntArray = field(init=False)
    last: IntArray = field(init=False)
    s_max: FloatArray = field(init=False)
    length_px: FloatArray = field(init=False)
    closest: FloatArray = field(init=False)
    frame: FloatArray = field(init=False)
    bounds: FloatArray = field(init=False)
    any_gauss: bool = field(init=False)

    def __post_init__(self) -> None:
        blocks_c, blocks_f, blocks_b, starts = [], [], [], []
        offset = 0
        for p in self.paths:
            au, av, bu, bv, k3, k2, bb, s_end = p._scaled
            c = np.stack(
                [
                    p.s0,
                    p.h,
                    p.a0[:, 0],
                    p.a0[:, 1],
                    au,
                    av,
                    bu,
                    bv,
                    k3,
                    k2,
                    bb,
                    *_cubic_constants(k3, k2),
                ]
            )
            head = [p.s0, *p.a2.T, *p.a1.T, *p.a0.T, *(2.0 * p.a2).T, p._arc_start[:-1]]
            f = np.concatenate(
                [np.stack([*head, p._closed_form.astype(np.float64)]), _arc_constants(p)]
            )
            # the sentinel repeats the last segment (harmless if gathered), with infinite bounds
            blocks_c.append(np.concatenate([c, c[:, -1:]], axis=1))
            blocks_f.append(np.concatenate([f, f[:, -1:]], axis=1))
            blocks_b.append(np.stack([np.append(s_end, np.inf), np.append(p.s0, np.inf)]))
            starts.append(offset)
            offset += p.n_segments + 1
        start = np.array(starts, dtype=np.intp)
        n_seg = np.array([p.n_segments for p in self.paths], dtype=np.intp)
        values: dict[str, Any] = {
            "start": start,
            "last": start + n_seg - 1,
            "s_max": np.array([p.s_max for p in self.paths]),
            "length_px": np.array([p.length_px for p in self.paths]),
            "closest": np.ascontiguousarray(np.concatenate(blocks_c, axis=1).T),
            "frame": np.ascontiguousarray(np.concatenate(blocks_f, axis=1).T),
            "bounds": np.concatenate(blocks_b, axis=1),
        }
        for name, value in values.items():
            value.setflags(write=False)
            object.__setattr__(self, name, value)
        object.__setattr__(
            self, "any_gauss", not all(bool(p._closed_form.all()) for p in self.paths)
        )

    @classmethod
    def from_paths(cls, paths: Sequence[QuadraticPath]) -> PathSet:
        """Pack ``paths`` (robot ``r`` of a batch follows ``paths[path_index[r]]``)."""
        paths = tuple(paths)
        if not paths or not all(isinstance(p, QuadraticPath) for p in paths):
            raise PathError(
                f"paths: must be a non-empty sequence of QuadraticPath, got {len(paths)} items"
            )
        return cls(paths)

    @property
    def n_paths(self) -> int:
        """Number of paths."""
        return len(self.paths)

    def __repr__(self) -> str:
        n_seg = int(self.bounds.shape[1]) - self.n_paths
        return f"PathSet(n_paths={self.n_paths}, n_segments={n_seg})"


@dataclass(frozen=True, slots=True, eq=False)
class Robots:
    """What a batch step gathers per robot, gathered once: (R,) arrays.

    pid : path of each robot; sent : flat index of its path's sentinel; s_max, length_px : of its
    path; rows : ``arange(R)``; ahead : ``arange(L)``, the look-ahead of the window search (L more
    than the segments one step's window can meet).
    """

    pid: IntArray
    sent: IntArray
    s_max: FloatArray
    length_px: FloatArray
    rows: IntArray
    ahead: IntArray

    @classmethod
    def of(cls, paths: PathSet, pid: IntArray, window_px: Any) -> Robots:
        window = np.broadcast_to(np.asarray(window_px, dtype=np.float64), pid.shape)
        # from the first segment j of one window, the next step's window ends before s_end[j] + 2f
        ahead = 2
        for p, f in {(int(p), float(f)) for p, f in zip(pid, window, strict=True)}:
            path = paths.paths[p]
            reach = np.searchsorted(path.s0, path._scaled[7] + 2.0 * f, side="right")
            ahead = max(ahead, int(np.max(reach - np.arange(path.n_segments))) + 1)
        return cls(
            pid,
            paths.last[pid] + 1,
            paths.s_max[pid],
            paths.length_px[pid],
            np.arange(pid.shape[0]),
            np.arange(ahead),
        )

    def subset(self, robots: IntArray) -> Robots:
        """These gathers for some robots (``rows`` renumbered)."""
        return Robots(
            self.pid[robots],
            self.sent[robots],
            self.s_max[robots],
            self.length_px[robots],
            np.arange(robots.shape[0]),
            self.ahead,
        )

    def first_segment(self, paths: PathSet, lo: FloatArray) -> IntArray:
        """Flat index of the first segment with ``s_end >= lo`` per robot (binary search)."""
        s_end = paths.bounds[0]
        a = paths.start[self.pid].copy()
        b = self.sent.copy()
        while True:
            active = a < b
            if not np.count_nonzero(active):
                return a
            mid = (a + b) // 2
            go_right = active & (s_end[mid] < lo)
            a = np.where(go_right, mid + 1, a)
            b = np.where(active & ~go_right, mid, b)


def _advance(keys: FloatArray, index: IntArray, bound: FloatArray, *, strict: bool) -> IntArray:
    """Move each cursor forward while ``keys[index] < bound`` (``<=`` unless ``strict``)."""
    while True:
        k = keys[index]
        move = (k < bound) if strict else (k <= bound)
        if not np.count_nonzero(move):
            return index
        index = index + move


def _window_segments(
    paths: PathSet, robots: Robots, first: IntArray, lo: FloatArray, hi: FloatArray
) -> tuple[IntArray, IntArray]:
    """``(first, stop)``: the segments ``first..stop-1`` meet ``[lo, hi]`` (searchsorted's answer).

    ``first`` comes in as the cursor of the previous step (at or before the answer); one gather of
    ``L`` bounds ahead of it, (2, L, R), answers both as long as fewer than ``L`` segments lie
    ahead (else the cursors walk). Robots are on the last axis, so the counts are fast reductions.
    """
    look = np.minimum(first + robots.ahead[:, None], robots.sent)
    s_end, s0 = np.take(paths.bounds, look, axis=1)
    n_in = np.add.reduce(s0 <= hi, axis=0)
    if int(n_in.max()) < robots.ahead.shape[0]:
        return first + np.add.reduce(s_end < lo, axis=0), first + n_in
    first = _advance(paths.bounds[0], first, lo, strict=True)  # a longer window than planned for
    return first, _advance(paths.bounds[1], first, hi, strict=False)


def step_batch(
    paths: PathSet,
    opt: Options,
    robots: Robots,
    first: IntArray,
    s_prev: FloatArray,
    qu: FloatArray,
    qv: FloatArray,
) -> tuple[FloatArray, IntArray, IntArray]:
    """Windowed closest point for R robots, each on its own path: ``(s, segment, first)``.

    ``first`` (R,) is each robot's cursor (flat index, at or before the first segment meeting its
    window; the returned one is exact and is the cursor for the next step). ``s`` is already
    ``max(s_closest, s_prev)``; ``segment`` (flat) is where the closest point lies.

    The (segment, robot) pairs are padded to the largest count K of this step by repeating a
    robot's last segment; candidates are laid out (K, 5, R) in the reference's order (both window
    ends, then the three stationary points), so one argmin over the flattened K x 5 picks what the
    reference's two argmins pick: the first minimum, segment-major, so ties go to the lower segment
    and repeats never win.
    """
    lo = np.minimum(np.maximum(s_prev, 0.0), robots.s_max)
    hi = np.minimum(lo + opt.window_px, robots.s_max)
    first, stop = _window_segments(paths, robots, first, lo, hi)
    k = max(int((stop - first).max()), 1)
    idx = np.minimum(first + robots.ahead[:k, None], stop - 1)  # (K, R)
    # one row gather, (K, 1, R, C), seen channel-first
    channels = np.moveaxis(paths.closest.take(idx[:, None, :], axis=0), -1, 0)
    s0, h, a0u, a0v, au, av, bu, bv, k3, k2, bb = channels[:11]
    cu = a0u - qu
    cv = a0v - qv
    k1 = bb + 2.0 * (au * cu + av * cv)
    k0 = bu * cu + bv * cv
    n = qu.shape[0]
    x = np.empty((k, 5, n))
    with np.errstate(all="ignore"):
        roots = _stationary_points_batch(k3, k2, k1, k0, channels[11:])  # (3, K, 1, R)
    x0 = np.minimum(np.maximum((lo - s0) / h, 0.0), 1.0)
    x1 = np.minimum(np.maximum((hi - s0) / h, 0.0), 1.0)
    x[:, :1] = x0
    x[:, 1:2] = x1
    x[:, 2:] = np.minimum(np.maximum(roots[:, :, 0].transpose(1, 0, 2), x0), x1)
    du = (au * x + bu) * x + cu
    dv = (av * x + bv) * x + cv
    dist2 = du * du + dv * dv
    rows = robots.rows
    best = dist2.reshape(5 * k, n).argmin(axis=0)
    seg = best // 5
    x_best = x.reshape(5 * k, n)[best, rows]
    s = np.maximum(s0[seg, 0, rows] + x_best * h[seg, 0, rows], s_prev)
    return s, idx[seg, rows], first


def frame_batch(
    paths: PathSet, opt: Options, robots: Robots, s: FloatArray, segment: IntArray
) -> tuple[FloatArray, ...]:
    """The reference frames at progress ``s`` (R,), segment hints ``segment`` (flat, at or before).

    Returns ``(u, v, du, dv, ddu, ddv, s, arc, remaining, tangent_u, tangent_v, done)``, each (R,).
    """
    sc = np.minimum(np.maximum(s, 0.0), robots.s_max)
    seg = _advance(paths.bounds[1], segment + 1, sc, strict=False) - 1
    ch = paths.frame.take(seg, axis=0).T
    s0, a2, a1, a0, w = ch[0], ch[1:3], ch[3:5], ch[5:7], ch[7:9]
    arc0, closed, t0, e, e_sq, safe_e, has_e, half, f0 = ch[9:]
    sigma = sc - s0
    d1 = w * sigma + a1
    t1 = sigma + t0
    with np.errstate(all="ignore"):  # Gauss lanes of the closed form are overwritten below
        log_term = np.where(has_e > 0.0, e_sq * np.arcsinh(t1 / safe_e), 0.0)
        arc = arc0 + half * (t1 * np.hypot(t1, e) + log_term - f0)
    if paths.any_gauss:
        gauss = closed == 0.0
        if np.count_nonzero(gauss):
            a2g = a2[:, gauss].T
            arc[gauss] = arc0[gauss] + _arc_gauss(a2g, a1[:, gauss].T, sigma[gauss])
    remaining = robots.length_px - arc
    du, dv, ddu, ddv, tu, tv, done = chain_rule(
        ARRAY, opt, s, robots.s_max, remaining, d1[0], d1[1], w[0], w[1]
    )
    point = (a2 * sigma + a1) * sigma + a0
    return point[0], point[1], du, dv, ddu, ddv, s, arc, remaining, tu, tv, done
