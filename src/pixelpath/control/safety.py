"""A multi-robot safety filter in the image: braking-segment barriers, batched, exact per robot.

Between the controllers and the supervisor, each period, the filter changes the nominal commands as
little as possible so that no two robots come closer than ``radius_m`` on the floor, no robot comes
within ``obstacle_margin_m`` of an obstacle (an image polygon: its floor footprint) and every robot's
image point stays ``border_margin_px`` inside the image. docs/safety.md has the derivation; in short:

* Positions are compared on the model's virtual ground, ``w = to_ground(c)``, which differs from the
  floor by a rigid motion, so distances there are physical; ground velocities are ``xi = Q(c) c_dot``.
* A robot's *braking segment* runs from its position to where it stops if it brakes at its limit
  from now on: ``[w, w + e nu^2 / (2 a_max)]`` (``e`` the heading). Braking shrinks the segment
  (its far end stays put), so the distance between two robots' segments never decreases while both
  brake. The barrier of a pair is ``h = segdist - radius_m``; of the border and of an obstacle, the
  distance of the segment to it minus the margin. ``h >= 0`` is therefore invariant under braking,
  with the real input bounds (forward only, bounded deceleration and speed): braking is always a
  feasible input.
* The discrete-time condition ``h_next >= h - gamma dt max(h, 0)`` is imposed on a lower bound of
  ``h_next`` that is exact in the unicycle's one-period motion (the chord of its arc): the other
  segment stays behind the line through the current closest points (a separating line), so each
  robot's share of the change is the least advance of its segment's two ends along the line's
  normal. For each robot that is the minimum of a linear and a quadratic function of its own next
  speed ``nu`` (the turn rate is chosen first), so the pair rows separate.
* A pair's row is split into two halves that sum to it, one per robot, so that braking satisfies both
  halves and, where possible, the nominal does too (docs/safety.md, "Splitting a pair"); a robot that is
  not a decision variable (inactive, or fallen back to braking) has its part fixed and the other
  carries the rest. Each robot then solves ``min |nu - nu_nom|`` over the speeds that satisfy its
  rows: a union of intervals whose end points are the rows' roots, enumerated exactly.
* Deadlock (docs/safety.md §6), objective only, so the guarantee stands: given each task's desired
  direction, a robot whose rows bind steers along its close neighbours in that direction, keeping
  them on its left (the slide rule); without one, a robot in a pair conflict with the other robot
  ahead turns clockwise at ``deadlock_turn_radps`` (the right-hand rule); a robot held next to a
  held robot of higher priority (lower index) backs away for a while (the priority rule).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from pixelpath._types import BoolArray, FloatArray
from pixelpath.control.gains import RobotLimits
from pixelpath.errors import ConfigError
from pixelpath.geometry.image_model import ImageModel
from pixelpath.records import Command

__all__ = [
    "SafetyConfig",
    "SafetyFilter",
    "SafetyResult",
    "estimate_margin_px",
    "startup_margin_m",
]


_HEADING_MIN_MPS = 0.03  # below this ground speed the observer's velocity gives no heading
_HEADING_BLEND_S = 0.5  # the remembered heading follows the velocity's with this time constant
_MAX_PASSES = 10
_TOL = 1e-12  # feasibility slack of a row [m]
_BEARING_RIGHT_RAD = math.radians(10.0)
_HELD_MPS = 0.035  # held: kept below this (near the speed floor, 0.02 by default) while the nominal is faster
_YIELD_SPEED = 0.25  # the speed of a robot that backs away (deadlock), times its max speed
_SLIDE_RADII = 2.0  # the slide rule counts neighbours whose barrier is below this many radii
_SLIDE_GAIN_PER_S = 3.0  # its turn rate per rad of heading error [1/s]


@dataclass(frozen=True, slots=True)
class SafetyConfig:
    """Parameters of the safety filter (physical units; docs/safety.md).

    Attributes
    ----------
    radius_m : float
        Minimum centre-to-centre separation of two robots on the floor [m] (two body radii plus a
        margin; the default fits the simulator's 0.1 m robots with 5 cm to spare).
    range_m : float
        Pairs of robots farther apart than this, and obstacles farther than this, are ignored [m].
        Must be at least ``radius_m`` plus both robots' braking distances at full speed plus what
        they cover in one period (checked by :class:`SafetyFilter`).
    barrier_gain_per_s : float
        ``gamma`` of ``h_next >= h - gamma dt max(h, 0)`` [1/s]: the rate at which a robot may use up
        its margin (lower approaches more gently, from farther away); ``gamma dt <= 1``.
    border_margin_px : float
        Keep each robot's image point this far inside the image border [px].
    obstacle_margin_m : float
        Keep each robot's centre this far from every obstacle polygon on the floor [m].
    deadlock_turn_radps : float
        Right-hand rule: a robot in a pair conflict with the other robot ahead turns this fast
        clockwise (seen from above) [rad/s]; 0 disables it.
    deadlock_angle_deg : float
        How far to the left (deg) the other robot may be for the rule to apply (from 10 deg right).
    deadlock_wait_s : float
        Priority tie-break: a robot held at rest this long [s] next to a held robot of higher
        priority (lower index) backs away from its close neighbours; 0 disables it.
    deadlock_yield_s : float
        For how long it backs away [s].
    estimate_margin_px : float
        A bound on the image distance between a robot's estimated and true position [px] (noise
        through the observer, predicted over the latency: :func:`estimate_margin_px`). Each robot's
        position counts as uncertain by this much, mapped to the floor through the image model's
        local scale at the robot, so that the *true* separation keeps ``radius_m`` while the
        estimate keeps ``radius_m`` plus both margins (docs/math.md §10).
    estimate_margin_m : float
        A further bound on the position error on the floor [m] that does not scale with the image:
        an acceleration the observer's input model does not know (a start from rest in a direction
        its velocity does not give), over the latency (:func:`startup_margin_m`).
    enabled : bool
        False passes the nominal commands through unchanged.
    """

    radius_m: float = 0.25
    range_m: float = 1.0
    barrier_gain_per_s: float = 1.0
    border_margin_px: float = 20.0
    obstacle_margin_m: float = 0.15
    deadlock_turn_radps: float = 2.0
    deadlock_angle_deg: float = 110.0
    deadlock_wait_s: float = 1.5
    deadlock_yield_s: float = 2.0
    estimate_margin_px: float = 0.0
    estimate_margin_m: float = 0.0
    enabled: bool = True

    def __post_init__(self) -> None:
        for name in ("radius_m", "range_m", "barrier_gain_per_s"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0):
                raise ConfigError(f"safety.{name}: must be a finite number > 0, got {value}")
        for name in (
            "border_margin_px",
            "obstacle_margin_m",
            "deadlock_turn_radps",
            "estimate_margin_px",
            "estimate_margin_m",
            "deadlock_wait_s",
            "deadlock_yield_s",
        ):
            value = getattr(self, name)
            if not (math.isfinite(value) and value >= 0):
                raise ConfigError(f"safety.{name}: must be a finite number >= 0, got {value}")
        if not 0 <= self.deadlock_angle_deg < 180:
            raise ConfigError(
                f"safety.deadlock_angle_deg: must be in [0, 180), got {self.deadlock_angle_deg}"
            )
        if not self.range_m > self.radius_m:
            raise ConfigError(
                f"safety.range_m: must be > safety.radius_m ({self.radius_m}), got {self.range_m}"
            )


def estimate_margin_px(
    dt_s: float,
    accel_noise_px_s2: float,
    meas_noise_px: float,
    latency_s: float = 0.0,
    *,
    sigmas: float = 4.0,
) -> float:
    """The estimate's position uncertainty [px] that the filter should allow for (docs/math.md §10).

    The observer's steady-state Kalman filter (white-noise acceleration ``accel_noise_px_s2``,
    measurement noise ``meas_noise_px``, period ``dt_s``) has the posterior covariance per image axis
    ``P = sigma^2 (alpha, beta / dt; beta / dt, beta (alpha - beta / 2) / ((1 - alpha) dt^2))``; predicted
    over the latency ``L`` it becomes ``P11 + 2 L P12 + L^2 P22 + sigma_a^2 L^4 / 4``. The margin is
    ``sigmas`` standard deviations of that, per axis.

    Examples
    --------
    >>> round(estimate_margin_px(1 / 30, 40.0, 0.5, 2 / 30), 2)
    1.79
    >>> estimate_margin_px(1 / 30, 40.0, 0.5, sigmas=0.0)
    0.0
    """
    from pixelpath.estimation.observer import ObserverGains

    if not (math.isfinite(latency_s) and latency_s >= 0):
        raise ConfigError(f"safety: latency_s must be a finite number >= 0, got {latency_s}")
    if not (math.isfinite(sigmas) and sigmas >= 0):
        raise ConfigError(f"safety: sigmas must be a finite number >= 0, got {sigmas}")
    g = ObserverGains.steady_state_kalman(dt_s, accel_noise_px_s2, meas_noise_px)
    a, b, dt, var = g.alpha, g.beta, g.dt_s, meas_noise_px**2
    p11 = a * var
    p12 = b * var / dt
    p22 = b * (a - 0.5 * b) / ((1.0 - a) * dt * dt) * var
    lat = latency_s
    pred = p11 + 2.0 * lat * p12 + lat * lat * p22 + accel_noise_px_s2**2 * lat**4 / 4.0
    return float(sigmas * math.sqrt(pred))


def startup_margin_m(max_accel_mps2: float, latency_s: float, dt_s: float) -> float:
    """The position error of an acceleration the observer does not model, over the latency [m].

    The observer predicts over the latency ``L`` with the flat input the loop implies from the
    command; at rest that input has no direction (the flat map is singular there, docs/math.md §3),
    so a robot that starts or turns in place can be off by up to its acceleration limit for ``L``
    plus the period in which the command is held plus the one in which the observer first sees it:
    ``a_max (L + 2 dt)^2 / 2`` (docs/math.md §10).

    >>> round(startup_margin_m(1.0, 2 / 30, 1 / 30), 4)
    0.0089
    """
    for name, value in (
        ("max_accel_mps2", max_accel_mps2),
        ("latency_s", latency_s),
        ("dt_s", dt_s),
    ):
        if not (math.isfinite(value) and value >= 0):
            raise ConfigError(f"safety: {name} must be a finite number >= 0, got {value}")
    return 0.5 * max_accel_mps2 * (latency_s + 2.0 * dt_s) ** 2


@dataclass(frozen=True, slots=True)
class SafetyResult:
    """What one filter step produced.

    Attributes
    ----------
    command : Command
        The safe command, ``(R,)`` arrays. For every active robot it is within its limits: speed in
        ``[0, max_speed]`` and within ``max_accel dt`` of the previous speed, ``|turn| <= max_turn``.
        Inactive robots get their nominal command back.
    intervened : ndarray of bool, shape (R,)
        The filter changed this robot's command.
    infeasible : ndarray of bool, shape (R,)
        No speed satisfied this robot's constraints, or its state was not finite: it got the
        fallback, braking at the deceleration limit (turning only once at rest, in place).
    correction : ndarray, shape (R,)
        ``hypot(d_nu_dot / max_accel, d_omega / max_turn)``, the change of the extended unicycle's
        inputs in units of their limits; 0 where not intervened.
    """

    command: Command
    intervened: BoolArray
    infeasible: BoolArray
    correction: FloatArray


@dataclass(frozen=True, slots=True)
class _Terms:
    """A robot's part of a barrier's lower bound after one period, per row, as a function of its speed.

    ``u`` is the unit separating direction (from the other set towards the robot's segment) and
    ``frac`` the parameter of the robot's closest point ``c = p + frac (q - p)``. The other set
    stays behind the line through ``c`` normal to ``u`` (support function), so the distance after
    the period is at least the current one plus ``min(u . (p' - c), u . (q' - c))``: over one period
    the robot moves along the chord of its arc, ``p' = p + v dt sinc(omega dt / 2) e_mid``, and its
    new segment ends at ``q' = p' + e' v^2 / (2 a)``. So ``L(v) = min(L_p, L_q)`` with
    ``L_p = b v + c``, ``L_q = aq v^2 + b v + c``, ``c = u . (p - c)``. With the heading unknown the
    robot is a disc that may move anywhere: ``L = -(dt v + v^2 / (2 a)) + nu^2 / (2 a)``.
    """

    ap: FloatArray
    aq: FloatArray
    b: FloatArray
    c: FloatArray

    def at(self, v: FloatArray) -> FloatArray:
        lin = self.b * v + self.c
        return np.asarray(np.minimum(self.ap * v * v + lin, self.aq * v * v + lin))

    def where(self, mask: BoolArray, other: _Terms) -> _Terms:
        return _Terms(
            np.where(mask, self.ap, other.ap),
            np.where(mask, self.aq, other.aq),
            np.where(mask, self.b, other.b),
            np.where(mask, self.c, other.c),
        )


def _limits_arrays(
    limits: RobotLimits | Sequence[RobotLimits], n: int
) -> tuple[FloatArray, FloatArray, FloatArray]:
    if isinstance(limits, RobotLimits):
        lims: list[RobotLimits] = [limits] * n
    else:
        lims = list(limits)
        if len(lims) != n:
            raise ConfigError(f"safety: limits must be one per robot ({n}), got {len(lims)}")
        for k, lim in enumerate(lims):
            if not isinstance(lim, RobotLimits):
                raise ConfigError(f"safety: limits[{k}] must be a RobotLimits, got {lim!r}")
    return (
        np.array([lim.max_speed_mps for lim in lims], dtype=np.float64),
        np.array([lim.max_turn_radps for lim in lims], dtype=np.float64),
        np.array([lim.max_accel_mps2 for lim in lims], dtype=np.float64),
    )


def _dot(a: FloatArray, b: FloatArray) -> FloatArray:
    return np.asarray(a[..., 0] * b[..., 0] + a[..., 1] * b[..., 1])


def _rotate(v: FloatArray, angle: FloatArray) -> FloatArray:
    cs, sn = np.cos(angle), np.sin(angle)
    return np.stack([cs * v[..., 0] - sn * v[..., 1], sn * v[..., 0] + cs * v[..., 1]], axis=-1)


def _segment_closest(
    p1: FloatArray, q1: FloatArray, p2: FloatArray, q2: FloatArray
) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray]:
    """Closest points of segments ``[p1, q1]`` and ``[p2, q2]`` (batched, ``(..., 2)``).

    Returns ``s, t`` (parameters along each segment, in [0, 1]), the distance and the unit vector
    from the second closest point to the first (0 where they coincide). Exact (the clamped
    stationarity conditions of the convex quadratic), degenerate segments included.
    """
    d1, d2, r = q1 - p1, q2 - p2, p1 - p2
    a, e, f = _dot(d1, d1), _dot(d2, d2), _dot(d2, r)
    c, b = _dot(d1, r), _dot(d1, d2)
    eps = 1e-18
    a_ok, e_ok = a > eps, e > eps
    a_s, e_s = np.where(a_ok, a, 1.0), np.where(e_ok, e, 1.0)
    denom = a * e - b * b
    s = np.where(
        denom > eps * np.maximum(a * e, eps),
        np.clip((b * f - c * e) / np.where(denom > 0, denom, 1.0), 0, 1),
        0.0,
    )
    t = (b * s + f) / e_s
    s = np.where(t < 0, np.clip(-c / a_s, 0, 1), np.where(t > 1, np.clip((b - c) / a_s, 0, 1), s))
    t = np.clip(t, 0, 1)
    # degenerate segments
    s = np.where(a_ok, np.where(e_ok, s, np.clip(-c / a_s, 0, 1)), 0.0)
    t = np.where(e_ok, np.where(a_ok, t, np.clip(f / e_s, 0, 1)), 0.0)
    diff = (p1 + s[..., None] * d1) - (p2 + t[..., None] * d2)
    dist = np.hypot(diff[..., 0], diff[..., 1])
    u = diff / np.where(dist > 0, dist, 1.0)[..., None]
    return s, t, dist, u


def _solve_speeds(
    owner: NDArray[np.intp],
    qa: FloatArray,
    qb: FloatArray,
    qc: FloatArray,
    lo: FloatArray,
    hi: FloatArray,
    v_nom: FloatArray,
) -> tuple[FloatArray, BoolArray]:
    """Per robot: the speed in ``[lo, hi]`` closest to ``v_nom`` with ``qa v^2 + qb v + qc >= 0`` on
    every one of its rows.

    Rows that hold on the whole box are dropped first (most of them); robots whose clipped nominal
    meets all their rows keep it; for the others the feasible set is a union of intervals whose end
    points are the box ends and the rows' real roots, so the answer is the nominal clipped to the box
    or one of those end points: all are tried at once.

    Parameters
    ----------
    owner : ndarray of int, shape (K,)
        The robot each row belongs to.
    qa, qb, qc : ndarray, shape (K,)
    lo, hi, v_nom : ndarray, shape (R,)

    Returns
    -------
    speed : ndarray, shape (R,)
        The closest feasible speed (``lo`` where there is none).
    feasible : ndarray of bool, shape (R,)
    """
    n = lo.shape[0]
    vc = np.clip(v_nom, lo, hi)
    speed = vc.copy()
    feasible = np.ones(n, dtype=bool)
    if len(owner) == 0:
        return speed, feasible
    tol = _TOL * (1.0 + np.abs(qc))
    rlo, rhi = lo[owner], hi[owner]

    def val(v: FloatArray) -> FloatArray:
        return np.asarray((qa * v + qb) * v + qc)

    # the row's minimum over the box: at an end, or at the vertex of a convex row
    vert = np.clip(-qb / np.where(qa > 0, 2.0 * qa, 1.0), rlo, rhi)
    row_min = np.minimum(val(rlo), val(rhi))
    row_min = np.where(qa > 0, np.minimum(row_min, val(vert)), row_min)
    live = row_min < -tol
    if not live.any():
        return speed, feasible
    owner, qa, qb, qc, tol = owner[live], qa[live], qb[live], qc[live], tol[live]
    need = np.zeros(n, dtype=bool)
    need[owner[val(vc[owner]) < -tol]] = True
    keep = need[owner]
    if not keep.any():
        return speed, feasible
    owner, qa, qb, qc = owner[keep], qa[keep], qb[keep], qc[keep]
    idx = np.flatnonzero(need)
    pos = np.full(n, -1)
    pos[idx] = np.arange(len(idx))
    row_of = pos[owner]
    order = np.argsort(row_of, kind="stable")
    b_of = row_of[order]
    counts = np.bincount(b_of, minlength=len(idx))
    starts = np.concatenate([[0], np.cumsum(counts)[:-1]])
    slot = np.arange(len(b_of)) - starts[b_of]
    m = int(counts.max())
    ga = np.zeros((len(idx), m))
    gb = np.zeros((len(idx), m))
    gc = np.full((len(idx), m), 1.0)  # padding rows: 1 >= 0
    ga[b_of, slot], gb[b_of, slot], gc[b_of, slot] = qa[order], qb[order], qc[order]
    blo, bhi, bvn = lo[idx], hi[idx], v_nom[idx]
    # the rows' roots, computed without cancellation
    lin = ga == 0
    disc = gb * gb - 4.0 * ga * gc
    real = (disc >= 0) & ~lin
    root = np.sqrt(np.where(real, disc, 0.0))
    qq = -0.5 * (gb + np.where(gb >= 0, root, -root))
    r1 = np.where(real, qq / np.where(lin, 1.0, ga), np.nan)
    r2 = np.where(real & (qq != 0), gc / np.where(qq == 0, 1.0, qq), np.nan)
    r3 = np.where(lin & (gb != 0), -gc / np.where(gb == 0, 1.0, gb), np.nan)
    cand = np.concatenate([vc[idx, None], blo[:, None], bhi[:, None], r1, r2, r3], axis=1)
    inside = np.isfinite(cand) & (cand >= blo[:, None]) & (cand <= bhi[:, None])
    cand = np.where(inside, cand, blo[:, None])
    v3 = cand[:, :, None]
    vals = (ga[:, None, :] * v3 + gb[:, None, :]) * v3 + gc[:, None, :]
    ok = inside & np.all(vals >= -_TOL * (1.0 + np.abs(gc[:, None, :])), axis=-1)
    cost = np.where(ok, np.abs(cand - bvn[:, None]), np.inf)
    best = np.argmin(cost, axis=1)
    rows = np.arange(len(idx))
    found = np.isfinite(cost[rows, best])
    speed[idx] = np.where(found, cand[rows, best], blo)
    feasible[idx] = found
    return speed, feasible


def _polygon_segment(
    poly_m: FloatArray, p: FloatArray, q: FloatArray
) -> tuple[FloatArray, FloatArray, FloatArray]:
    """Distance of segments ``[p, q]`` (R, 2) to a polygon's boundary, negative when ``p`` is inside.

    Returns the signed distance (R,), the parameter of the closest point on the segment (R,) and
    the unit vector from the polygon towards the segment (R, 2).
    """
    a, b = poly_m, np.roll(poly_m, -1, axis=0)
    s, _, dist, u = _segment_closest(p[:, None, :], q[:, None, :], a[None], b[None])
    k = np.argmin(dist, axis=1)
    rows = np.arange(p.shape[0])
    d, s_k, u_k = dist[rows, k], s[rows, k], u[rows, k]
    x, y = p[:, 0, None], p[:, 1, None]
    crosses = (a[:, 1] > y) != (b[:, 1] > y)
    with np.errstate(divide="ignore", invalid="ignore"):
        x_at = a[:, 0] + (y - a[:, 1]) * (b[:, 0] - a[:, 0]) / (b[:, 1] - a[:, 1])
    inside = np.count_nonzero(crosses & (x < x_at), axis=1) % 2 == 1
    return np.where(inside, -d, d), s_k, np.where(inside[:, None], -u_k, u_k)


class SafetyFilter:
    """The batched safety filter for ``R`` robots seen by one camera.

    Parameters
    ----------
    model : ImageModel
        The limited-parameter camera model (the one the controllers use).
    config : SafetyConfig
    limits : RobotLimits or sequence of RobotLimits
        One for all robots, or one per robot (``R`` is then fixed to its length).
    dt_s : float
        Control period [s]: each command is held for ``dt_s``.
    image_size_px : (int, int)
        ``(width, height)`` of the image [px].
    obstacles_px : sequence of array_like, shape (K, 2)
        Obstacle polygons in the image [px] (floor footprints), mapped to the floor once. The
        guarantee is exact for convex polygons (split a concave one into convex parts).

    Notes
    -----
    The filter remembers each robot's last reliable heading (from its image velocity, turned by the
    commands it returned since) for the braking segments and the right-hand rule.
    """

    #: :meth:`filter` takes ``desired_velocity_px_s`` (the loop passes its tasks' directions).
    takes_desired = True

    def __init__(
        self,
        model: ImageModel,
        config: SafetyConfig,
        limits: RobotLimits | Sequence[RobotLimits],
        dt_s: float,
        *,
        image_size_px: tuple[int, int],
        obstacles_px: Sequence[ArrayLike] = (),
    ) -> None:
        if not (math.isfinite(dt_s) and dt_s > 0):
            raise ConfigError(f"safety: dt_s must be > 0, got {dt_s}")
        if config.barrier_gain_per_s * dt_s > 1.0:
            raise ConfigError(
                f"safety.barrier_gain_per_s: must be <= 1 / dt_s ({1.0 / dt_s:g}), "
                f"got {config.barrier_gain_per_s}"
            )
        size = tuple(image_size_px)
        if len(size) != 2 or not all(int(s) > 0 for s in size):
            raise ConfigError(
                f"safety: image_size_px must be (width, height) > 0, got {image_size_px}"
            )
        self.model = model
        self.config = config
        self.dt_s = float(dt_s)
        self.image_size_px = (int(size[0]), int(size[1]))
        self._limits = limits
        self._n_fixed: int | None = None
        lim_list = [limits] if isinstance(limits, RobotLimits) else list(limits)
        if not isinstance(limits, RobotLimits):
            self._n_fixed = len(lim_list)
            _limits_arrays(lim_list, self._n_fixed)
        reach = max(
            (
                lim.max_speed_mps**2 / (2.0 * lim.max_accel_mps2) + lim.max_speed_mps * dt_s
                for lim in lim_list
            ),
            default=0.0,
        )
        if config.range_m < config.radius_m + 2.0 * reach:
            raise ConfigError(
                "safety.range_m: must be >= radius_m + 2 x (braking distance + one period) at full "
                f"speed ({config.radius_m + 2.0 * reach:.3f} m), got {config.range_m}"
            )
        # the image border, inset by the margin, is a convex quadrilateral on the floor
        w, h = self.image_size_px
        m = config.border_margin_px
        inset = np.array(
            [
                [-0.5 + m, -0.5 + m],
                [w - 0.5 - m, -0.5 + m],
                [w - 0.5 - m, h - 0.5 - m],
                [-0.5 + m, h - 0.5 - m],
            ]
        )
        if not (inset[1, 0] > inset[0, 0] and inset[2, 1] > inset[1, 1]):
            raise ConfigError(f"safety.border_margin_px: leaves no image inside, got {m}")
        if not np.all(model.sees_ground(inset)):
            raise ConfigError(
                "safety: the image (inset by border_margin_px) must see the floor everywhere; "
                "this camera sees the horizon"
            )
        quad = model.to_ground(inset)
        edges = np.roll(quad, -1, axis=0) - quad
        normals = np.stack([-edges[:, 1], edges[:, 0]], axis=-1)
        normals /= np.hypot(normals[:, 0], normals[:, 1])[:, None]
        flip = _dot(normals, quad.mean(axis=0) - quad) < 0
        normals[flip] *= -1.0  # inward
        self._border_point_m = quad
        self._border_normal = normals
        polys: list[FloatArray] = []
        for k, poly in enumerate(obstacles_px):
            p = np.asarray(poly, dtype=np.float64)
            if p.ndim != 2 or p.shape[1] != 2 or p.shape[0] < 3 or not np.all(np.isfinite(p)):
                raise ConfigError(
                    f"safety: obstacles_px[{k}] must be a finite (K >= 3, 2) polygon, got shape {p.shape}"
                )
            if not np.all(model.sees_ground(p)):
                raise ConfigError(f"safety: obstacles_px[{k}] has a vertex above the horizon")
            polys.append(model.to_ground(p))
        self._obstacles_m = polys
        self._heading: FloatArray | None = None  # (R, 2) unit, virtual ground frame
        self._stuck_s: FloatArray | None = None  # (R,) how long each robot has been held at rest
        self._yield_s: FloatArray | None = None  # (R,) how long it still backs away
        self._changed: BoolArray | None = None  # (R,) the filter changed the command last period
        self._image_to_ground = model.image_to_ground  # built once (the property inverts a matrix)

    def reset(self) -> None:
        """Forget the remembered headings, the deadlock timers and the last interventions."""
        self._heading = None
        self._stuck_s = self._yield_s = None
        self._changed = None

    # ------------------------------------------------------------------ the step
    def filter(
        self,
        position_px: ArrayLike,
        velocity_px_s: ArrayLike,
        prev_speed_mps: ArrayLike,
        nominal: Command,
        *,
        active: ArrayLike,
        heading_img_rad: ArrayLike | None = None,
        desired_velocity_px_s: ArrayLike | None = None,
    ) -> SafetyResult:
        """Filter one period's nominal commands.

        Parameters
        ----------
        position_px, velocity_px_s : array_like, shape (R, 2)
            Estimated image position [px] and velocity [px/s] of every robot (the observer's state).
        prev_speed_mps : array_like, shape (R,)
            The forward speed applied over the last period [m/s] (the controller's integrated nu).
        nominal : Command
            The controllers' commands, ``(R,)`` arrays.
        active : array_like of bool, shape (R,)
            Robots whose commands may be changed. The others (stopped, faulted, not tracked) remain
            obstacles at their estimated state, assumed to be braking (the supervisor commands them
            zero); their nominal command is returned unchanged.
        heading_img_rad : array_like, shape (R,), optional
            The markers' image headings [rad] (``atan2(dv, du)``); without them the heading comes
            from the image velocity when it is fast enough, else from memory, else it is unknown (the
            robot is then treated as able to move in any direction).
        desired_velocity_px_s : array_like, shape (R, 2), optional
            The image velocity each robot's task asks for now [px/s] (NaN: none), e.g. the
            reference's velocity plus a pull towards the reference point. A robot blocked by close
            neighbours steers along them in this direction, keeping them on its left (the slide
            rule, docs/safety.md §6); without it (or where it is NaN) the right-hand rule applies.

        Returns
        -------
        SafetyResult
            Never raises for numerical reasons: an active robot with no feasible input, or with a
            non-finite state, gets the braking fallback and ``infeasible = True``.
        """
        c = np.asarray(position_px, dtype=np.float64)
        cd = np.asarray(velocity_px_s, dtype=np.float64)
        if c.ndim != 2 or c.shape[1] != 2:
            raise ConfigError(f"safety.filter: position_px must have shape (R, 2), got {c.shape}")
        n = c.shape[0]
        if cd.shape != (n, 2):
            raise ConfigError(
                f"safety.filter: velocity_px_s must have shape ({n}, 2), got {cd.shape}"
            )
        if self._n_fixed is not None and n != self._n_fixed:
            raise ConfigError(f"safety.filter: expected {self._n_fixed} robots, got {n}")
        try:
            prev = np.broadcast_to(np.asarray(prev_speed_mps, dtype=np.float64), (n,))
            nom_speed = np.broadcast_to(np.asarray(nominal.speed_mps, dtype=np.float64), (n,))
            nom_turn = np.broadcast_to(np.asarray(nominal.turn_radps, dtype=np.float64), (n,))
            act = np.broadcast_to(np.asarray(active, dtype=bool), (n,))
            heading = None
            if heading_img_rad is not None:
                heading = np.broadcast_to(np.asarray(heading_img_rad, dtype=np.float64), (n,))
            desired = None
            if desired_velocity_px_s is not None:
                desired = np.broadcast_to(
                    np.asarray(desired_velocity_px_s, dtype=np.float64), (n, 2)
                )
        except ValueError as exc:
            raise ConfigError(
                f"safety.filter: per-robot inputs must have shape ({n},): {exc}"
            ) from None
        if not self.config.enabled or n == 0:
            none = np.zeros(n, dtype=bool)
            return SafetyResult(Command(nom_speed, nom_turn), none, none.copy(), np.zeros(n))
        vmax, wmax, amax = _limits_arrays(self._limits, n)
        with np.errstate(all="ignore"):
            return self._filter(
                c, cd, prev, nom_speed, nom_turn, act, heading, desired, vmax, wmax, amax
            )

    def _headings(
        self, c: FloatArray, xi: FloatArray, heading_img: FloatArray | None, usable: BoolArray
    ) -> tuple[FloatArray, BoolArray]:
        """Unit headings on the virtual ground and whether each is known, (R, 2) and (R,)."""
        n = c.shape[0]
        if heading_img is not None:
            d_img = np.stack([np.cos(heading_img), np.sin(heading_img)], axis=-1)
            raw = self.model.ground_velocity(c, np.where(np.isfinite(d_img), d_img, 0.0))
            fresh = usable & np.isfinite(heading_img)
        else:
            raw = xi
            fresh = usable & (np.hypot(xi[:, 0], xi[:, 1]) >= _HEADING_MIN_MPS)
        norm = np.hypot(raw[:, 0], raw[:, 1])
        fresh &= norm > 0
        e_new = raw / np.where(fresh, norm, 1.0)[:, None]
        mem = self._heading
        if mem is None or mem.shape[0] != n:
            mem = np.full((n, 2), np.nan)
        if heading_img is None:
            # the velocity's direction lags the heading while the robot turns (the observer's
            # delay): where a heading is remembered (turned by the commands), only pull it towards
            # the velocity's, with time constant _HEADING_BLEND_S, so that it cannot drift
            have = np.all(np.isfinite(mem), axis=1)
            k = min(1.0, self.dt_s / _HEADING_BLEND_S)
            blend = np.where(np.isfinite(mem), mem, 0.0) + k * (
                e_new - np.where(have[:, None], mem, 0.0)
            )
            bn = np.hypot(blend[:, 0], blend[:, 1])
            good = have & (bn > 1e-9)
            e_new = np.where(good[:, None], blend / np.where(good, bn, 1.0)[:, None], e_new)
        e = np.where(fresh[:, None], e_new, mem)
        known = usable & np.all(np.isfinite(e), axis=1)
        return np.where(known[:, None], e, 0.0), known

    def _slide(
        self,
        c: FloatArray,
        w: FloatArray,
        e: FloatArray,
        able: BoolArray,
        desired_img: FloatArray,
        h_pair: FloatArray,
        cen: FloatArray,
        own: NDArray[np.intp],
        v_nom: FloatArray,
        w_obj: FloatArray,
        wmax: FloatArray,
    ) -> tuple[FloatArray, FloatArray]:
        """The slide rule's objective turn rate and speed (docs/safety.md §6).

        With ``d`` the unit desired direction on the floor and, per close neighbour ``k`` (barrier
        below two radii), ``n_k`` the unit direction towards it and ``b_k = (d . n_k)^+ (1 -
        h_k / (2 radius))`` how much it blocks: ``s = d - sum b_k n_k + sum b_k n_k^right``, ``n^right``
        ``n`` turned 90 deg clockwise. The robot turns towards ``s`` (3 rad/s per rad of heading
        error, within its turn limit) and its target speed is the nominal times the error's cosine
        (none beyond 90 deg: it turns in place). Only the objective changes, never a row.
        """
        cfg = self.config
        n = w.shape[0]
        xi_d = self.model.ground_velocity(c, np.where(np.isfinite(desired_img), desired_img, 0.0))
        dn = np.hypot(xi_d[:, 0], xi_d[:, 1])
        has_d = able & np.all(np.isfinite(desired_img), axis=1) & (dn > 1e-9)
        d = xi_d / np.where(has_d, dn, 1.0)[:, None]
        to_o = np.concatenate([-cen, cen])  # per row: from the owner towards the other robot
        h_rows = np.concatenate([h_pair, h_pair])
        along = _dot(d[own], to_o)
        act = _SLIDE_RADII * cfg.radius_m
        weight = np.clip(1.0 - h_rows / act, 0.0, 1.0) * np.maximum(along, 0.0)
        weight = np.where(has_d[own], weight, 0.0)
        right = np.stack([to_o[:, 1], -to_o[:, 0]], axis=-1)
        side = weight[:, None] * (right - to_o)
        push = np.stack(
            [
                np.bincount(own, weights=side[:, 0], minlength=n),
                np.bincount(own, weights=side[:, 1], minlength=n),
            ],
            axis=-1,
        )
        blocked = np.bincount(own, weights=weight, minlength=n) > 0
        s = d + push
        err = np.arctan2(e[:, 0] * s[:, 1] - e[:, 1] * s[:, 0], _dot(e, s))
        turn = np.clip(_SLIDE_GAIN_PER_S * err, -wmax, wmax)
        w_new = np.where(blocked, turn, w_obj)
        v_new = np.where(blocked, v_nom * np.maximum(np.cos(err), 0.0), v_nom)
        return w_new, v_new

    def _filter(
        self,
        c_in: FloatArray,
        cd_in: FloatArray,
        prev_in: FloatArray,
        nom_speed: FloatArray,
        nom_turn: FloatArray,
        act: BoolArray,
        heading_img: FloatArray | None,
        desired_img: FloatArray | None,
        vmax: FloatArray,
        wmax: FloatArray,
        amax: FloatArray,
    ) -> SafetyResult:
        cfg = self.config
        model = self.model
        n = c_in.shape[0]
        dt = self.dt_s
        gdt = cfg.barrier_gain_per_s * dt
        usable = np.all(np.isfinite(c_in), axis=1) & np.all(np.isfinite(cd_in), axis=1)
        usable &= model.sees_ground(np.where(usable[:, None], c_in, 0.0))
        usable &= np.isfinite(prev_in) | ~act
        c = np.where(usable[:, None], c_in, 0.0)
        cd = np.where(usable[:, None], cd_in, 0.0)
        w = self._image_to_ground.apply(c)
        xi = model.ground_velocity(c, cd)
        decision = act & usable
        # speed state: the applied speed for active robots; the measured one for the others
        prev = np.where(
            act,
            np.clip(np.where(np.isfinite(prev_in), prev_in, 0.0), 0.0, None),
            np.hypot(xi[:, 0], xi[:, 1]),
        )
        # the speed box: reachable within one period, within [0, max_speed]
        s_hi = np.minimum(prev + amax * dt, vmax)
        s_lo = np.minimum(np.maximum(prev - amax * dt, 0.0), s_hi)
        nominal_ok = np.isfinite(nom_speed) & np.isfinite(nom_turn)
        v_nom = np.where(nominal_ok, nom_speed, s_lo)
        w_nom = np.where(nominal_ok, nom_turn, 0.0)
        e, known = self._headings(c, xi, heading_img, usable)
        brake_len = 1.0 / (2.0 * amax)
        # current braking segments (a point where the heading is unknown)
        q_now = w + e * (prev * prev * brake_len)[:, None]
        unknown_len = np.where(
            known, 0.0, prev * prev * brake_len
        )  # grows the robot's disc instead
        if cfg.estimate_margin_px > 0:
            # the estimate's uncertainty on the floor: the margin in px times the local scale
            # (the largest singular value of Q(c), metres per pixel at the robot)
            q1 = model.ground_velocity(c, np.broadcast_to([1.0, 0.0], c.shape))
            q2 = model.ground_velocity(c, np.broadcast_to([0.0, 1.0], c.shape))
            fro = _dot(q1, q1) + _dot(q2, q2)
            det = q1[:, 0] * q2[:, 1] - q1[:, 1] * q2[:, 0]
            smax = np.sqrt(0.5 * (fro + np.sqrt(np.maximum(fro * fro - 4.0 * det * det, 0.0))))
            unknown_len = unknown_len + cfg.estimate_margin_px * np.where(usable, smax, 0.0)
        unknown_len = unknown_len + cfg.estimate_margin_m

        # ---- pairs within range (dense R x R), at least one of the two a decision variable
        dw = w[:, None, :] - w[None, :, :]
        pair = (np.hypot(dw[..., 0], dw[..., 1]) < cfg.range_m) & usable[:, None] & usable[None, :]
        np.fill_diagonal(pair, False)
        pair &= decision[:, None] | decision[None, :]
        ii, jj = np.nonzero(np.triu(pair))
        s_ij, t_ij, seg_d, u_ij = _segment_closest(w[ii], q_now[ii], w[jj], q_now[jj])
        # where the segments touch, any unit vector is a subgradient: take the line of centres
        flat = seg_d <= 1e-12
        cen = dw[ii, jj] / np.maximum(np.hypot(dw[ii, jj, 0], dw[ii, jj, 1]), 1e-300)[:, None]
        u_ij = np.where(flat[:, None], cen, u_ij)
        h_pair = seg_d - cfg.radius_m - unknown_len[ii] - unknown_len[jj]
        r_pair = -gdt * np.maximum(h_pair, 0.0)  # L_i + L_j >= r: h_next >= h - gamma dt max(h, 0)
        # both owners' gradients: (g_p, g_q) = ((1 - s) u, s u) for i and ((1 - t)(-u), t (-u)) for j
        own = np.concatenate([ii, jj])
        oth = np.concatenate([jj, ii])
        frac = np.concatenate([s_ij, t_ij])
        uu = np.concatenate([u_ij, -u_ij])
        r_rows = np.concatenate([r_pair, r_pair])
        npair = len(ii)

        k_brake = 1.0 / (2.0 * amax)
        e_u_own = _dot(uu, e[own])  # u . e per pair row

        def motion(turn: FloatArray) -> tuple[FloatArray, FloatArray, FloatArray]:
            """Per robot over the period: mid-period and final headings and the chord per unit speed."""
            half = 0.5 * turn * dt
            cs, sn = np.cos(half), np.sin(half)
            mid = np.stack([cs * e[:, 0] - sn * e[:, 1], sn * e[:, 0] + cs * e[:, 1]], axis=-1)
            c2, s2 = cs * cs - sn * sn, 2.0 * sn * cs
            end = np.stack([c2 * e[:, 0] - s2 * e[:, 1], s2 * e[:, 0] + c2 * e[:, 1]], axis=-1)
            small = np.abs(half) < 1e-4
            chord = dt * np.where(
                small, 1.0 - half * half / 6.0, np.sin(half) / np.where(small, 1.0, half)
            )
            return mid, end, chord

        def terms(
            mot: tuple[FloatArray, FloatArray, FloatArray],
            idx: NDArray[np.intp],
            fr: FloatArray,
            u: FloatArray,
            eu: FloatArray,
        ) -> _Terms:
            """Per row: the owner's part of the lower bound on the next barrier value (_Terms doc)."""
            mid, end, chord = mot
            k = k_brake[idx]
            kn = known[idx]
            aq = np.where(kn, _dot(u, end[idx]) * k, -k)
            b = np.where(kn, chord[idx] * _dot(u, mid[idx]), -dt)
            pv = prev[idx] * prev[idx] * k
            c = np.where(kn, -fr * eu * pv, pv)
            return _Terms(np.where(kn, 0.0, -k), aq, b, c)

        def pair_terms(turn: FloatArray) -> _Terms:
            return terms(motion(turn), own, frac, uu, e_u_own)

        # ---- per-robot rows: the border's four half-planes and the obstacles near each robot
        m_pts, m_nrm = self._border_point_m, self._border_normal
        dist_p = np.sum((w[:, None, :] - m_pts[None]) * m_nrm[None], axis=-1)  # (R, 4)
        dist_q = np.sum((q_now[:, None, :] - m_pts[None]) * m_nrm[None], axis=-1)
        s_own = [np.repeat(np.arange(n), 4)]
        s_frac = [(dist_q < dist_p).astype(np.float64).ravel()]  # the nearer end
        s_u = [np.tile(m_nrm, (n, 1))]
        h_half = (np.minimum(dist_p, dist_q) - unknown_len[:, None]).ravel()
        s_req = [-gdt * np.maximum(h_half, 0.0)]
        for poly in self._obstacles_m:
            sd, s_o, u_o = _polygon_segment(poly, w, q_now)
            idx = np.flatnonzero(decision & (sd < cfg.range_m))
            s_own.append(idx)
            s_frac.append(s_o[idx])
            s_u.append(u_o[idx])
            h_obs = sd[idx] - cfg.obstacle_margin_m - unknown_len[idx]
            s_req.append(-gdt * np.maximum(h_obs, 0.0))
        so = np.concatenate(s_own)
        sf = np.concatenate(s_frac)
        su = np.concatenate(s_u)
        sr = np.concatenate(s_req)  # per-robot rows: L_owner(v) >= sr
        keep = decision[so]
        so, sf, su, sr = so[keep], sf[keep], su[keep], sr[keep]

        # ---- right-hand rule (objective only)
        w_obj = np.clip(w_nom, -wmax, wmax)
        violated = np.zeros(n, dtype=bool)  # a pair row of the robot's is violated at the nominal
        if cfg.deadlock_turn_radps > 0 and npair:
            v_guess = np.where(decision, v_nom, s_lo)  # the others brake
            l_guess = pair_terms(np.where(decision, w_obj, 0.0)).at(v_guess[own])
            deficit = r_pair - l_guess[:npair] - l_guess[npair:]
            to_other = (
                -dw[own, oth]
                / np.maximum(np.hypot(dw[own, oth, 0], dw[own, oth, 1]), 1e-300)[:, None]
            )
            eo = e[own]
            bearing = np.arctan2(
                eo[:, 0] * to_other[:, 1] - eo[:, 1] * to_other[:, 0], _dot(eo, to_other)
            )
            ahead = (
                known[own]
                & (bearing >= -_BEARING_RIGHT_RAD)
                & (bearing <= math.radians(cfg.deadlock_angle_deg))
            )
            short = (np.concatenate([deficit, deficit]) > 0) & decision[own]
            hit = ahead & short
            conflict = np.zeros(n, dtype=bool)
            conflict[own[hit]] = True
            violated[own[short]] = True
            bias = np.minimum(cfg.deadlock_turn_radps, wmax)
            w_obj = np.where(conflict, -bias, w_obj)
        # ---- slide rule (objective only): a robot whose desired direction runs into close
        # neighbours steers along them instead, keeping them on its left
        v_obj = v_nom
        # engaged where the filter must intervene anyway, and while it did in the last period
        engaged = violated.copy()
        if self._changed is not None and self._changed.shape == (n,):
            engaged |= self._changed
        if desired_img is not None and cfg.deadlock_turn_radps > 0 and npair and engaged.any():
            w_obj, v_obj = self._slide(
                c,
                w,
                e,
                known & decision & engaged,
                desired_img,
                h_pair,
                cen,
                own,
                v_nom,
                w_obj,
                wmax,
            )
        # ---- deadlock by priority (objective only): a robot held at rest for deadlock_wait_s next
        # to a held robot of higher priority (lower index) backs away from its close neighbours for
        # deadlock_yield_s, so that the other can pass
        v_nom0 = v_nom
        v_nom = v_obj
        yielding = np.zeros(n, dtype=bool)
        if cfg.deadlock_wait_s > 0:
            if self._stuck_s is None or self._stuck_s.shape[0] != n:
                self._stuck_s, self._yield_s = np.zeros(n), np.zeros(n)
            assert self._yield_s is not None
            held = self._stuck_s >= cfg.deadlock_wait_s
            close = h_pair < cfg.radius_m
            gives = close & held[ii] & held[jj] & decision[jj]  # ii < jj: jj yields
            start = np.zeros(n, dtype=bool)
            start[jj[gives]] = True
            self._yield_s = np.where(
                start & (self._yield_s <= 0), cfg.deadlock_yield_s, self._yield_s
            )
            yielding = decision & known & (self._yield_s > 0)
            if yielding.any():
                away = np.zeros((n, 2))
                np.add.at(away, ii[close], cen[close])
                np.add.at(away, jj[close], -cen[close])
                err = np.arctan2(e[:, 0] * away[:, 1] - e[:, 1] * away[:, 0], _dot(e, away))
                err = np.where(np.any(away != 0, axis=1), err, 0.0)
                w_obj = np.where(yielding, np.clip(3.0 * err, -wmax, wmax), w_obj)
                v_back = np.where(np.abs(err) < 0.5, _YIELD_SPEED * vmax, 0.0)
                v_nom = np.where(yielding, v_back, v_nom)
        # the turn rate over the period: the objective's, or none for a braking robot that moves
        w_free = np.where(decision, w_obj, 0.0)
        w_brake = np.where(s_lo > 0, 0.0, w_free)
        m_free, m_brake = motion(w_free), motion(w_brake)
        e_u_s = _dot(su, e[so])
        t_free = terms(m_free, own, frac, uu, e_u_own)  # owners turning as they wish
        t_brake = terms(m_brake, own, frac, uu, e_u_own)  # owners not turning while they move
        ts_free = terms(m_free, so, sf, su, e_u_s)
        ts_brake = terms(m_brake, so, sf, su, e_u_s)
        l_fixed = t_brake.at(s_lo[own])  # what a braking robot contributes
        swap = np.concatenate(
            [np.arange(npair, 2 * npair), np.arange(npair)]
        )  # same pair, other owner
        # ---- solve: passes until no robot is newly infeasible
        fallback = act & ~usable
        strict = np.zeros(n, dtype=bool)
        # the exact nominal split only pays when the nominal satisfies every row (then nothing
        # changes); otherwise start with the brake-safe splits, which never need a second pass
        l0 = t_free.at(v_nom[own])
        brake_safe = bool(np.any((r_rows - l0 - l0[swap] > 0) & decision[own] & decision[oth]))
        brake_safe |= bool(np.any(ts_free.at(v_nom[so]) < sr))
        v_out = v_nom.copy()
        for _ in range(_MAX_PASSES):
            free = decision & ~fallback
            # a strict robot does not turn while it moves (braking straight is then always feasible)
            tp = t_brake.where(strict[own], t_free)
            l_nom = tp.at(v_nom[own])
            l_brk = tp.at(s_lo[own])
            # a pair of free robots splits its row into two halves that sum to it: if possible so
            # that both the nominal and braking satisfy each; else, if the nominal satisfies the pair,
            # half of its slack each (exact: no intervention where the pair's nominal is safe); else
            # the robots share the slack at braking
            low = np.minimum(l_nom, l_brk)
            spare = low + low[swap] - r_rows
            deficit = r_rows - l_nom - l_nom[swap]
            cand = np.where(
                spare >= 0,
                low - 0.5 * spare,
                np.where(
                    deficit <= 0,
                    l_nom + 0.5 * deficit,
                    0.5 * (r_rows + l_brk - l_brk[swap]),
                ),
            )
            # halves that braking satisfies exist iff braking satisfies the pair; use them where they
            # exist unless the nominal split is exact -- and everywhere once a robot was infeasible
            lo_h, hi_h = r_rows - l_brk[swap], l_brk
            clip = ((deficit > 0) | (spare >= 0) | brake_safe) & (lo_h <= hi_h)
            half = np.where(clip, np.clip(cand, lo_h, hi_h), cand)
            # where braking does not satisfy the pair (a partner that turns), a strict robot asks
            # only what its braking gives, and the partner carries the rest
            half = np.where(
                clip | ~(strict[own] ^ strict[oth]),
                half,
                np.where(strict[own], hi_h, r_rows - hi_h[swap]),
            )
            need = np.where(free[own] & free[oth], half, r_rows - l_fixed[swap])
            ts = ts_brake.where(strict[so], ts_free)
            rp, rs = free[own], free[so]
            # each row is two quadratics (the segment's two ends): A v^2 + B v + (C - need) >= 0
            owner = np.concatenate([own[rp], own[rp], so[rs], so[rs]])
            qa = np.concatenate([tp.ap[rp], tp.aq[rp], ts.ap[rs], ts.aq[rs]])
            qb = np.concatenate([tp.b[rp], tp.b[rp], ts.b[rs], ts.b[rs]])
            qc_p = tp.c[rp] - need[rp]
            qc_s = ts.c[rs] - sr[rs]
            qc = np.concatenate([qc_p, qc_p, qc_s, qc_s])
            v_new, ok = _solve_speeds(owner, qa, qb, qc, s_lo, s_hi, v_nom)
            v_out = np.where(free, v_new, v_out)
            newly = free & ~ok
            if not newly.any():
                break
            # escalate: first every split brake-safe, then no turning while moving, then the fallback
            if not brake_safe:
                brake_safe = True
                continue
            fallback |= newly & strict
            strict |= newly
        else:
            # out of passes: whoever violates a row with the inputs as they stand brakes too
            free = decision & ~fallback
            v_try = np.where(free, v_out, s_lo)
            turning = free & ~strict
            l_use = t_free.where(turning[own], t_brake).at(v_try[own])
            bad = (l_use + l_use[swap] < r_rows - _TOL) & free[own]
            l_s = ts_free.where(turning[so], ts_brake).at(v_try[so])
            bad_s = (l_s < sr - _TOL) & free[so]
            fallback[own[bad]] = True
            fallback[so[bad_s]] = True
        fallback &= act
        v_fin = np.where(fallback, s_lo, v_out)
        w_fin = np.where(fallback | strict, w_brake, w_obj)
        changed = (
            (decision & ((v_fin != v_nom0) | (w_fin != w_nom))) | fallback | (act & ~nominal_ok)
        )
        speed = np.where(changed, np.clip(v_fin, s_lo, s_hi), nom_speed)
        turn = np.where(changed, np.clip(w_fin, -wmax, wmax), nom_turn)
        corr = np.hypot((v_fin - v_nom0) / (amax * dt), (w_fin - w_nom) / wmax)
        corr = np.where(changed & np.isfinite(corr), corr, 0.0)
        # remember the headings, turned by the returned command
        turned = _rotate(e, np.where(act, turn, 0.0) * dt)
        self._heading = np.where(known[:, None], turned, np.nan)
        self._changed = changed & decision
        if cfg.deadlock_wait_s > 0 and self._stuck_s is not None and self._yield_s is not None:
            held_now = decision & ~yielding & (speed < _HELD_MPS) & (v_nom0 > speed + 1e-3)
            self._stuck_s = np.where(held_now, self._stuck_s + dt, 0.0)
            self._yield_s = np.maximum(self._yield_s - dt, 0.0)
        return SafetyResult(Command(speed, turn), changed, fallback.copy(), corr)
