"""An open-loop excitation manoeuvre for motion calibration, sized to stay in view.

The manoeuvre is a *trefoil rosette*: three straight lines through the start point, 60° apart, joined by
240° arcs at the far ends (one "petal" per line end), driven once turning left and once turning right,
and repeated to fill the requested duration::

    line a | arc (pi + delta) | line 2a | arc | line 2a | arc | line a      (delta = 60°)

The lines pass through the start point ``O``, so the robot comes back to ``O`` after every trefoil with
its initial heading, and the two trefoils are mirror images. This excites all five limited parameters:
straight motion in three directions (three vanishing points), curved motion at every heading (the arcs),
both turn directions (the mirror sign), and positions spread over a disc around ``O``.

Geometry: an arc of radius ``rho`` tangent to two lines through ``O`` with interior angle ``delta`` has
its tangent points at ``a = rho / tan(delta / 2)`` from ``O`` and its farthest point at
``rho (1 + 1 / sin(delta / 2)) = 3 rho`` from ``O``, so ``rho = free_radius / 3`` keeps the nominal path
inside the free disc. Speed: a trapezoid, accelerating at ``max_accel_mps2`` from rest on the first line,
cruising at ``v <= min(max_speed, max_turn * rho, sqrt(2 a max_accel))``, decelerating to rest on the last
line. More trefoils are added (alternating turn direction) and the speed lowered to fill the duration; if
two trefoils do not fit even at the highest feasible speed, the rosette is shrunk instead.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike

from pixelpath._types import FloatArray
from pixelpath.errors import ConfigError
from pixelpath.geometry.image_model import ImageModel
from pixelpath.kinematics import integrate_commands

__all__ = ["Manoeuvre", "excitation_manoeuvre", "free_radius_m"]


_DELTA = np.pi / 3.0  # interior angle between consecutive petal lines
_TIP = 1.0 + 1.0 / np.sin(_DELTA / 2.0)  # farthest point of a petal, in arc radii (= 3)
_MARGIN = 0.97  # of the free radius, for the sampled (zero-order-hold) commands


@dataclass(frozen=True, slots=True, eq=False)
class Manoeuvre:
    """An open-loop command sequence at the camera rate.

    Attributes
    ----------
    t_s : ndarray, shape (K,)
        Row times [s], ``t_s[k] = k / rate_hz``.
    speed_mps, turn_radps : ndarray, shape (K,)
        Command held from row k to row k + 1 (the last row is 0: the robot has stopped).
    pose_m : ndarray, shape (K, 3)
        Nominal poses ``[x_m, y_m, heading_rad]`` in the start frame (start pose ``(0, 0, 0)``),
        integrated exactly from the commands.
    arc_radius_m : float
        Radius of the arcs.
    cruise_speed_mps : float
    petals : int
        Number of petals driven (three per trefoil, trefoils alternately left and right).
    """

    t_s: FloatArray
    speed_mps: FloatArray
    turn_radps: FloatArray
    pose_m: FloatArray
    arc_radius_m: float
    cruise_speed_mps: float
    petals: int

    @property
    def duration_s(self) -> float:
        return float(self.t_s[-1] - self.t_s[0])

    @property
    def max_radius_m(self) -> float:
        """Largest distance of the nominal path from the start point [m]."""
        return float(np.max(np.linalg.norm(self.pose_m[:, :2], axis=-1)))


def _segments(rho: float, petals: int) -> tuple[FloatArray, FloatArray]:
    """Segment lengths [m] and curvatures [1/m] of a rosette of ``petals`` petals.

    ``line a | (arc, line 2a) x (petals - 1) | arc | line a``; the turn direction switches after
    every third petal (one trefoil left, one right, ...).
    """
    a = rho / np.tan(_DELTA / 2.0)
    arc = rho * (np.pi + _DELTA)
    lengths = [a]
    curv = [0.0]
    for n in range(petals):
        sign = 1.0 if (n // 3) % 2 == 0 else -1.0
        lengths += [arc, a if n == petals - 1 else 2.0 * a]
        curv += [sign / rho, 0.0]
    return np.array(lengths), np.array(curv)


def _feasible_speed(rho: float, max_speed: float, max_turn: float, max_accel: float) -> float:
    a = rho / np.tan(_DELTA / 2.0)
    return float(min(max_speed, max_turn * rho, np.sqrt(2.0 * a * max_accel)))


def _path_length(rho: float, petals: int) -> float:
    a = rho / np.tan(_DELTA / 2.0)
    return float(petals * (2.0 * a + rho * (np.pi + _DELTA)))


def excitation_manoeuvre(
    *,
    free_radius_m: float,
    max_speed_mps: float,
    max_turn_radps: float,
    max_accel_mps2: float,
    duration_s: float = 30.0,
    rate_hz: float = 30.0,
    petals: int | None = None,
) -> Manoeuvre:
    """A trefoil rosette (see the module docstring) that excites all five limited parameters.

    Parameters
    ----------
    free_radius_m : float
        Radius of free, visible floor around the start position [m] (see :func:`free_radius_m`).
    max_speed_mps, max_turn_radps, max_accel_mps2 : float
        Robot limits (all > 0). Turn-rate steps at the line/arc joins are not ramped.
    duration_s : float
        Target duration [s]. The result is within one camera period of it, unless the minimum
        number of petals cannot be driven that fast at any size within the limits (the turn-rate
        limit fixes the time of an arc, ``(pi + delta) / max_turn``); then it is at most 5 % over
        that minimum.
    rate_hz : float
        Camera (command) rate [Hz].
    petals : int, optional
        Number of petals (>= 2). By default as many as fit at the largest size, but at least six
        (two mirrored trefoils) when six fit in the duration at some size, else at least three,
        else two; the rosette is shrunk to fit that minimum.

    Returns
    -------
    Manoeuvre
    """
    for name, value in (
        ("free_radius_m", free_radius_m),
        ("max_speed_mps", max_speed_mps),
        ("max_turn_radps", max_turn_radps),
        ("max_accel_mps2", max_accel_mps2),
        ("duration_s", duration_s),
        ("rate_hz", rate_hz),
    ):
        if not (np.isfinite(value) and value > 0):
            raise ConfigError(f"excitation_manoeuvre: {name} must be > 0, got {value}")
    if petals is not None and petals < 2:
        raise ConfigError(f"excitation_manoeuvre: petals must be >= 2, got {petals}")
    rho_max = _MARGIN * free_radius_m / _TIP

    def time_needed(rho: float, n: int) -> float:
        v = _feasible_speed(rho, max_speed_mps, max_turn_radps, max_accel_mps2)
        return _path_length(rho, n) / v + v / max_accel_mps2

    if petals is None:
        n_min = 2
        for n in (6, 3):
            if time_needed(1e-6 * rho_max, n) <= duration_s:
                n_min = n
                break
    else:
        n_min = petals
    # n_min petals cannot take less than this, however small (the turn-rate limit binds)
    target = max(duration_s, 1.05 * time_needed(1e-6 * rho_max, n_min))
    rho, n_petals = rho_max, n_min
    if time_needed(rho_max, n_min) > target:
        # shrink the rosette until the petals fit (time_needed grows with rho)
        lo, hi = 1e-6 * rho_max, rho_max
        for _ in range(60):
            mid = 0.5 * (lo + hi)
            lo, hi = (mid, hi) if time_needed(mid, n_min) <= target else (lo, mid)
        rho = lo
    elif petals is None:
        while time_needed(rho, n_petals + 1) <= target:
            n_petals += 1
    length = _path_length(rho, n_petals)
    v_feas = _feasible_speed(rho, max_speed_mps, max_turn_radps, max_accel_mps2)
    # slowest speed that still fills the duration: L / v + v / A = T (smaller root)
    disc = target**2 - 4.0 * length / max_accel_mps2
    v = max_accel_mps2 * (target - np.sqrt(disc)) / 2.0 if disc >= 0 else v_feas
    v = float(min(v, v_feas))

    # arc length s(t) of the trapezoidal profile
    t_ramp = v / max_accel_mps2
    t_total = length / v + t_ramp
    dt = 1.0 / rate_hz
    n_rows = int(np.ceil(t_total / dt - 1e-9)) + 1
    t = np.arange(n_rows, dtype=np.float64) * dt
    tc = np.minimum(t, t_total)
    s = np.where(
        tc < t_ramp,
        0.5 * max_accel_mps2 * tc**2,
        np.where(
            tc <= t_total - t_ramp,
            0.5 * v * t_ramp + v * (tc - t_ramp),
            length - 0.5 * max_accel_mps2 * (t_total - tc) ** 2,
        ),
    )
    s = np.clip(s, 0.0, length)
    seg_len, seg_curv = _segments(rho, n_petals)
    bounds = np.concatenate([[0.0], np.cumsum(seg_len)])
    head_b = np.concatenate([[0.0], np.cumsum(seg_len * seg_curv)])
    i = np.clip(np.searchsorted(bounds, s, side="right") - 1, 0, seg_len.size - 1)
    heading = head_b[i] + seg_curv[i] * (s - bounds[i])
    speed = np.zeros(n_rows)
    turn = np.zeros(n_rows)
    speed[:-1] = np.diff(s) / dt
    turn[:-1] = np.diff(heading) / dt
    pose = _integrate(speed, turn, dt)
    return Manoeuvre(
        t_s=t,
        speed_mps=speed,
        turn_radps=turn,
        pose_m=pose,
        arc_radius_m=float(rho),
        cruise_speed_mps=v,
        petals=n_petals,
    )


def _integrate(speed: FloatArray, turn: FloatArray, dt: float) -> FloatArray:
    """Exact unicycle poses from (0, 0, 0) under held commands, shape (K, 3)."""
    return integrate_commands(np.zeros(3), speed[:-1], turn[:-1], dt)


def _point_segment_distance(p: FloatArray, a: FloatArray, b: FloatArray) -> float:
    ab = b - a
    denom = float(ab @ ab)
    t = 0.0 if denom == 0 else float(np.clip((p - a) @ ab / denom, 0.0, 1.0))
    return float(np.linalg.norm(p - (a + t * ab)))


def free_radius_m(
    image_size_px: tuple[int, int],
    start_px: ArrayLike,
    *,
    metres_per_px: float | None = None,
    model: ImageModel | None = None,
    margin_px: float = 30.0,
) -> float:
    """Radius of floor around ``start_px`` that stays ``margin_px`` inside the image [m].

    Give either a rough fronto-parallel scale ``metres_per_px`` (the distance in pixels to the nearest
    border times that scale; for a tilted camera use the scale of the near, bottom part of the image,
    which is the smallest) or an image model (exact for that model: the distance on the floor from
    the start point to the image border, shrunk by the margin, mapped to the floor).

    Parameters
    ----------
    image_size_px : (int, int)
        ``(width, height)``.
    start_px : array_like, shape (2,)
        Start position of the robot [px].
    metres_per_px : float, optional
    model : ImageModel, optional
    margin_px : float
        Distance to keep from the image border [px] (the robot's size plus detector margin).

    Returns
    -------
    float
        0 when the start is outside the shrunk image.
    """
    if (metres_per_px is None) == (model is None):
        raise ConfigError("free_radius_m: give exactly one of metres_per_px and model")
    w, h = image_size_px
    start = np.asarray(start_px, dtype=np.float64)
    lo = np.array([-0.5 + margin_px, -0.5 + margin_px])
    hi = np.array([w - 0.5 - margin_px, h - 0.5 - margin_px])
    if np.any(start <= lo) or np.any(start >= hi):
        return 0.0
    if metres_per_px is not None:
        if not (np.isfinite(metres_per_px) and metres_per_px > 0):
            raise ConfigError(f"free_radius_m: metres_per_px must be > 0, got {metres_per_px}")
        return float(min(np.min(start - lo), np.min(hi - start)) * metres_per_px)
    if model is None:  # unreachable (checked above); narrows the type
        raise ConfigError("free_radius_m: give exactly one of metres_per_px and model")
    corners = np.array([[lo[0], lo[1]], [hi[0], lo[1]], [hi[0], hi[1]], [lo[0], hi[1]]])
    p = model.to_ground(start)
    best = np.inf
    for k in range(4):
        a, b = corners[k], corners[(k + 1) % 4]
        da, db = float(model.depth_factor(a)), float(model.depth_factor(b))
        if da <= 0 and db <= 0:
            continue  # this edge is above the horizon: infinitely far on the floor
        if da <= 0 or db <= 0:  # clip the edge just below the horizon
            frac = (1e-3 - da) / (db - da) if da <= 0 else (1e-3 - db) / (da - db)
            if da <= 0:
                a = a + frac * (b - a)
            else:
                b = b + frac * (a - b)
        ga, gb = model.to_ground(a), model.to_ground(b)
        best = min(best, _point_segment_distance(p, ga, gb))
    return float(best)
