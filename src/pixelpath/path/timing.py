"""A feasible time scaling of a path: the image speed along it under the robot's limits.

docs/paths.md ("Speed under the limits"), docs/math.md §2 and §6. Along a path of unit image tangent
``T(l)`` and image curvature ``kappa(l)`` (``l`` the image arc length), a robot moving at image speed
``V`` needs, through the image model (the limited parameters only),

* ground speed ``nu = g V`` with ``g(l) = |Q(c) T|`` [m/px];
* turn rate ``omega = det Q (c_dot x c_ddot) / |xi|^2 = k_w V`` with ``k_w(l) = det Q kappa / g^2``
  [rad/px] (the tangential acceleration does not turn the robot);
* forward acceleration ``nu_dot = g' V^2 + g V dV/dl`` (``g' = dg/dl``).

So the speed and turn-rate limits cap ``V`` pointwise, ``V <= eta_v nu_max / g`` and ``V <= eta_w
omega_max / |k_w|``, and the acceleration limit bounds the slope of ``W = V^2`` over arc length:
``|g' W + g W' / 2| <= eta_a a_max``. The classic forward–backward pass (Bobrow et al. 1985; Shin
and McKay 1985; in the arc-length form of e.g. Lipp and Boyd 2014) gives the fastest ``W`` under the
caps: forward, each knot is at most what accelerating at the limit from the previous one reaches;
backward, at most what still allows braking to the next. ``W`` is linear in ``l`` between knots (so
``V dV/dl = W' / 2`` is constant on each interval), and every cap is the smallest over sub-samples of
the two intervals beside a knot, so ``V`` stays under the caps between knots too.

The ``eta`` are the *headroom*: the fraction of each limit the reference may use; the rest is the
controller's, for corrections (by default 0.9 of the speed, 0.8 of the turn rate, 0.5 of the
acceleration).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import ArrayLike

from pixelpath._types import FloatArray, IntArray
from pixelpath.errors import ConfigError
from pixelpath.geometry.image_model import ImageModel
from pixelpath.path.quadratic import QuadraticPath

if TYPE_CHECKING:  # control imports path: no import at run time
    from pixelpath.control.gains import RobotLimits

__all__ = ["LIMIT_NAMES", "ProfileTable", "SpeedProfile", "Stretch"]

#: What holds the speed down at a knot (:attr:`SpeedProfile.limit`): an index into this tuple.
LIMIT_NAMES: tuple[str, ...] = ("cruise", "speed", "turn", "accel")
#: Default headroom: fractions of the speed, turn-rate and acceleration limits the reference uses.
HEADROOM = (0.9, 0.8, 0.5)
_SUB = 4  # sub-samples per interval for the caps


@dataclass(frozen=True, slots=True)
class Stretch:
    """The slowest stretch of a profile: where the speed is within 5 % of its minimum.

    from_arc_px, to_arc_px: its extent (image arc length from the start); speed_px_s: the minimum
    image speed; speed_mps: the ground speed there; limit: what holds it down at the slowest knot
    (one of :data:`LIMIT_NAMES`).
    """

    from_arc_px: float
    to_arc_px: float
    speed_px_s: float
    speed_mps: float
    limit: str


@dataclass(frozen=True, slots=True)
class SpeedProfile:
    """Image speed over arc length, on uniform knots ``l_i = i h`` (``h = step_px``), ``i = 0..n-1``.

    Attributes
    ----------
    step_px : float
        Knot spacing [px of image arc length] (the last knot is the path's end).
    speed_sq : ndarray, shape (n,)
        ``W = V^2`` at the knots [px²/s²]; linear in between.
    limit : ndarray of int, shape (n,)
        What binds at each knot (index into :data:`LIMIT_NAMES`).
    cruise_px_s : float
        The largest speed of the profile (the requested cruise, or what the limits allow).
    ground_speed_mps : ndarray, shape (n,)
        Ground speed at the knots.
    """

    step_px: float
    speed_sq: FloatArray
    limit: IntArray
    cruise_px_s: float
    ground_speed_mps: FloatArray

    @classmethod
    def from_limits(
        cls,
        path: QuadraticPath,
        model: ImageModel,
        limits: RobotLimits,
        *,
        cruise_px_s: float | None = None,
        headroom: tuple[float, float, float] = HEADROOM,
        step_px: float = 2.0,
    ) -> SpeedProfile:
        """The fastest profile under the limits, at most ``cruise_px_s`` (None: no cruise cap).

        >>> from pixelpath.control import RobotLimits
        >>> from pixelpath.geometry import ImageModel, PinholeCamera
        >>> cam = PinholeCamera(1280, 720, 1000.0, 3.0, tilt_deg=20.0)
        >>> model = ImageModel.from_ground_to_image(cam.ground_to_image, (639.5, 359.5))
        >>> path = QuadraticPath.from_waypoints([[200, 400], [600, 300], [640, 600]])
        >>> p = SpeedProfile.from_limits(path, model, RobotLimits(max_turn_radps=0.5), cruise_px_s=60)
        >>> p.cruise_px_s, p.slowest().limit
        (60.0, 'turn')
        """
        if cruise_px_s is not None and not (math.isfinite(cruise_px_s) and cruise_px_s > 0):
            raise ConfigError(f"reference.speed_px_s: must be > 0 or 'max', got {cruise_px_s!r}")
        eta_v, eta_w, eta_a = (float(x) for x in headroom)
        if not all(0.0 < x <= 1.0 for x in (eta_v, eta_w, eta_a)):
            raise ConfigError(f"headroom: each must be in (0, 1], got {headroom!r}")
        if not (math.isfinite(step_px) and step_px > 0):
            raise ConfigError(f"step_px: must be a finite number > 0, got {step_px!r}")
        length = float(path.length_px)
        n = max(math.ceil(length / step_px) + 1, 2)
        h = length / (n - 1)
        # fine samples: knots and _SUB - 1 points inside every interval
        arc = np.linspace(0.0, length, (n - 1) * _SUB + 1)
        g, k_w, dg = _path_rates(path, model, arc)
        with np.errstate(divide="ignore"):
            cap_v = eta_v * limits.max_speed_mps / g
            cap_w = eta_w * limits.max_turn_radps / np.abs(k_w)
        cap_v_k = _window_min(cap_v, n)
        cap_w_k = _window_min(cap_w, n)
        # the curvature peaks near each segment's parabola vertex, maybe between sub-samples:
        # sample densely around it (the perspective moves the peak of k_w a little)
        # and g' jumps with the curvature at the segments' joins, where its one-sided values
        # peak: sample both sides of every join too
        vertex = _vertex_arcs(path)
        joins = np.asarray(path.arc_length(path.s0[1:]), dtype=np.float64)
        dense: tuple[IntArray, FloatArray, FloatArray] | None = None
        if vertex.size or joins.size:
            near = vertex[:, None] + np.linspace(-3.0, 3.0, 301)[None, :]
            sides = joins[:, None] + np.array([-1e-6, 1e-6])[None, :]
            vertex = np.clip(np.concatenate([near.reshape(-1), sides.reshape(-1)]), 0.0, length)
            gv, kv, dgv = _path_rates(path, model, vertex)
            with np.errstate(divide="ignore"):
                cv = eta_w * limits.max_turn_radps / np.abs(kv)
            at = np.minimum((vertex / h).astype(np.intp), n - 2)
            np.minimum.at(cap_w_k, at, cv)
            np.minimum.at(cap_w_k, at + 1, cv)
            cs = eta_v * limits.max_speed_mps / gv
            np.minimum.at(cap_v_k, at, cs)
            np.minimum.at(cap_v_k, at + 1, cs)
            dense = (at, gv, np.abs(dgv))
        cruise = math.inf if cruise_px_s is None else float(cruise_px_s)
        caps = np.stack([np.full(n, cruise), cap_v_k, cap_w_k])
        which = np.argmin(caps, axis=0)
        w_cap = np.min(caps, axis=0) ** 2
        if not np.all(np.isfinite(w_cap)):  # "max" on a path with no binding limit: impossible
            raise ConfigError("reference.speed_px_s: 'max' needs a finite speed limit")
        # per interval: the worst g and g' at its sub-samples
        g_iv = np.max(g[:-1].reshape(n - 1, _SUB), axis=1)
        g_iv = np.maximum(g_iv, g[_SUB::_SUB])
        dg_all = np.abs(dg)
        dg_iv = np.max(dg_all[:-1].reshape(n - 1, _SUB), axis=1)
        dg_iv = np.maximum(dg_iv, dg_all[_SUB::_SUB])
        if dense is not None:  # g' peaks with the curvature, near the vertices: their samples too
            np.maximum.at(g_iv, dense[0], dense[1])
            np.maximum.at(dg_iv, dense[0], dense[2])
        a = eta_a * limits.max_accel_mps2
        # in Python floats (a few thousand knots: faster than numpy element access)
        wl: list[float] = w_cap.tolist()
        gl: list[float] = g_iv.tolist()
        dl: list[float] = dg_iv.tolist()
        # forward: dW <= 2 h (a - |g'| W_hi) / g over the interval, W_hi <= W_i + dW: solve for dW
        for i in range(n - 1):
            r = 2.0 * h / gl[i]
            lim = max((wl[i] + r * (a - dl[i] * wl[i])) / (1.0 + r * dl[i]), 0.0)
            if lim < wl[i + 1]:
                wl[i + 1] = lim
        # backward: braking into the next knot, the same bound mirrored
        for i in range(n - 2, -1, -1):
            r = 2.0 * h / gl[i]
            lim = max((wl[i + 1] + r * (a - dl[i] * wl[i + 1])) / (1.0 + r * dl[i]), 0.0)
            if lim < wl[i]:
                wl[i] = lim
        w = np.array(wl)
        # what binds: the cap where the profile is at it, else the acceleration limit
        limit = np.where(w >= w_cap * (1.0 - 1e-9), which, 3).astype(np.intp)
        speed = np.sqrt(w)
        ground = speed * g[::_SUB]
        top = float(speed.max())
        return cls(h, _frozen(w), _frozen(limit), top, _frozen(ground))

    @property
    def n_knots(self) -> int:
        """Number of knots."""
        return int(self.speed_sq.shape[0])

    @property
    def length_px(self) -> float:
        """Arc length covered [px]."""
        return self.step_px * (self.n_knots - 1)

    def at(self, arc_px: ArrayLike) -> tuple[FloatArray, FloatArray]:
        """Image speed V [px/s] and its time derivative dV/dt = W'/2 [px/s²] at arc lengths.

        Beyond the ends the end values hold (and dV/dt is 0).
        """
        x = np.asarray(arc_px, dtype=np.float64) / self.step_px
        n = self.n_knots
        x = np.clip(np.where(np.isfinite(x), x, 0.0), 0.0, n - 1.0)
        i = np.minimum(x.astype(np.intp), n - 2)
        f = x - i
        w0, w1 = self.speed_sq[i], self.speed_sq[i + 1]
        w = w0 + f * (w1 - w0)
        return np.sqrt(w), (w1 - w0) / (2.0 * self.step_px)

    @property
    def min_speed_px_s(self) -> float:
        """The slowest speed of the profile [px/s] (between knots it is never slower)."""
        return float(np.sqrt(self.speed_sq.min()))

    def at1(self, arc_px: float) -> tuple[float, float]:
        """:meth:`at` for one arc length, in Python floats."""
        x = arc_px / self.step_px
        n = self.n_knots
        x = 0.0 if not x > 0.0 else (n - 1.0 if x > n - 1.0 else x)
        i = min(int(x), n - 2)
        w0, w1 = float(self.speed_sq[i]), float(self.speed_sq[i + 1])
        return math.sqrt(w0 + (x - i) * (w1 - w0)), (w1 - w0) / (2.0 * self.step_px)

    def slowest(self) -> Stretch:
        """The slowest stretch (within 5 % of the minimum speed around it) and what binds there."""
        v = np.sqrt(self.speed_sq)
        k = int(np.argmin(v))
        slow = v <= 1.05 * v[k]
        lo = k
        while lo > 0 and slow[lo - 1]:
            lo -= 1
        hi = k
        while hi < v.shape[0] - 1 and slow[hi + 1]:
            hi += 1
        name = LIMIT_NAMES[int(self.limit[k])]
        return Stretch(
            float(lo * self.step_px),
            float(hi * self.step_px),
            float(v[k]),
            float(self.ground_speed_mps[k]),
            name,
        )


def _frozen(x: np.ndarray) -> np.ndarray:
    out = np.array(x)
    out.setflags(write=False)
    return out


def _window_min(cap: FloatArray, n: int) -> FloatArray:
    """Per knot, the smallest cap over the sub-samples of the intervals on both sides."""
    iv = np.min(cap[:-1].reshape(n - 1, _SUB), axis=1)
    iv = np.minimum(iv, cap[_SUB::_SUB])  # include each interval's right end
    out = np.empty(n)
    out[0] = iv[0]
    out[-1] = iv[-1]
    out[1:-1] = np.minimum(iv[:-1], iv[1:])
    return out


def _vertex_arcs(path: QuadraticPath) -> FloatArray:
    """Arc lengths of the segments' parabola vertices (``c' . c'' = 0``) inside their segments."""
    a1, a2 = path.a1, path.a2
    a2sq = np.sum(a2 * a2, axis=-1)
    with np.errstate(all="ignore"):
        sigma = -np.sum(a1 * a2, axis=-1) / (2.0 * a2sq)
    inside = (a2sq > 0) & (sigma > 0) & (sigma < path.h)
    if not inside.any():
        return np.empty(0)
    return np.asarray(path.arc_length(path.s0[inside] + sigma[inside]), dtype=np.float64)


def _path_rates(
    path: QuadraticPath, model: ImageModel, arc_px: FloatArray
) -> tuple[FloatArray, FloatArray, FloatArray]:
    """``g`` [m/px], ``k_w`` [rad/px] and ``dg/dl`` [m/px²] at image arc lengths ``arc_px``."""
    s = path.s_at_arc_length(arc_px)
    c = path.point(s)
    d1 = path.tangent(s)
    d2 = path.second_derivative(s)
    norm = np.linalg.norm(d1, axis=-1)
    tan = d1 / norm[..., None]
    with np.errstate(all="ignore"):
        kappa = (d1[..., 0] * d2[..., 1] - d1[..., 1] * d2[..., 0]) / norm**3
    kappa = np.where(np.isfinite(kappa), kappa, 0.0)
    xi = model.ground_velocity(c, tan)
    g2 = np.sum(xi * xi, axis=-1)
    g = np.sqrt(g2)
    k_w = model.det_q(c) * kappa / g2
    # dg/dl = (xi . d(xi)/dl) / g with d(xi)/dl = Q'(c)[T] T + Q kappa N: by central differences of
    # g along the path (exact enough: g is smooth, the step is a tenth of a pixel)
    eps = 0.05
    lo = path.s_at_arc_length(np.clip(arc_px - eps, 0.0, path.length_px))
    hi = path.s_at_arc_length(np.clip(arc_px + eps, 0.0, path.length_px))
    g_lo = np.linalg.norm(model.ground_velocity(path.point(lo), path.unit_tangent(lo)), axis=-1)
    g_hi = np.linalg.norm(model.ground_velocity(path.point(hi), path.unit_tangent(hi)), axis=-1)
    span = np.clip(arc_px + eps, 0.0, path.length_px) - np.clip(arc_px - eps, 0.0, path.length_px)
    dg = (g_hi - g_lo) / span
    return g, k_w, dg


# ----------------------------------------------------------------------------- the follower's hook
def retime(
    speed_px_s: FloatArray,
    dspeed_px_s2: FloatArray,
    velocity: FloatArray,
    accel: FloatArray,
    tangent: FloatArray,
    kernel_speed_px_s: FloatArray,
) -> tuple[FloatArray, FloatArray]:
    """A frame's velocity and acceleration at image speed ``V`` instead of the follower's ``V_k``.

    The follower's frame at arc-length timing is ``c_dot = T V_k``, ``c_ddot = kappa N V_k^2 + T
    dV_k/dt``; with ``V = min(V_p, V_k)`` the normal part scales by ``(V / V_k)^2`` and the
    tangential part becomes the profile's ``dV/dt`` where the profile is the slower (else ``V_k``'s).
    Shapes (...) and (..., 2).
    """
    slower = speed_px_s < kernel_speed_px_s
    v = np.where(slower, speed_px_s, kernel_speed_px_s)
    with np.errstate(all="ignore"):
        ratio = np.where(kernel_speed_px_s > 0, v / kernel_speed_px_s, 1.0)
    along = np.sum(accel * tangent, axis=-1)
    normal = accel - along[..., None] * tangent
    new_along = np.where(slower, dspeed_px_s2, along)
    vel = velocity * ratio[..., None]
    acc = normal * (ratio * ratio)[..., None] + tangent * new_along[..., None]
    return vel, acc


@dataclass(frozen=True, slots=True)
class ProfileTable:
    """Several robots' profiles in one padded table, for the batched follower.

    ``speed_sq`` (R, n_max), ``step_px`` (R,), ``last`` (R,) the last knot index, ``has`` (R,)
    whether the robot has a profile (the others keep the follower's speed).
    """

    speed_sq: FloatArray
    step_px: FloatArray
    last: IntArray
    has: np.ndarray

    @classmethod
    def of(cls, profiles: Sequence[SpeedProfile | None]) -> ProfileTable:
        n_max = max([p.n_knots for p in profiles if p is not None] + [2])
        table = np.zeros((len(profiles), n_max))
        step = np.ones(len(profiles))
        last = np.ones(len(profiles), dtype=np.intp)
        for r, p in enumerate(profiles):
            if p is not None:
                table[r, : p.n_knots] = p.speed_sq
                step[r], last[r] = p.step_px, p.n_knots - 1
        has = np.array([p is not None for p in profiles], dtype=bool)
        return cls(table, step, last, has)

    def at(
        self, arc_px: FloatArray, robots: IntArray | None = None
    ) -> tuple[FloatArray, FloatArray]:
        """V and dV/dt of each robot (``robots``: which rows; default all) at its arc length."""
        rows = np.arange(self.step_px.shape[0]) if robots is None else robots
        step, last = self.step_px[rows], self.last[rows]
        x = np.clip(np.where(np.isfinite(arc_px), arc_px, 0.0) / step, 0.0, last)
        i = np.minimum(x.astype(np.intp), last - 1)
        w0, w1 = self.speed_sq[rows, i], self.speed_sq[rows, i + 1]
        w = w0 + (x - i) * (w1 - w0)
        v = np.where(self.has[rows], np.sqrt(w), np.inf)
        return v, (w1 - w0) / (2.0 * step)
