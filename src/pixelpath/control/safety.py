"""A multi-robot safety filter in the image: braking control barrier functions, batched, closed form.

Between the controllers and the supervisor, each period, the filter changes the nominal commands as
little as possible so that no two robots come closer than ``radius_m`` on the floor, no robot comes
within ``obstacle_margin_m`` of an obstacle (an image polygon: its floor footprint) and every robot's
image point stays ``border_margin_px`` inside the image. docs/safety.md has the derivation; in short:

* Positions are compared on the model's virtual ground, ``w = to_ground(c)``, which differs from the
  floor by a rigid motion, so distances there are physical. Velocities are ``xi = Q(c) c_dot``.
* The inputs are those of the dynamically extended unicycle, ``u = (nu_dot, omega)`` with
  ``nu_dot = (nu_k - nu_prev) / dt`` (``c_ddot = T u + alpha``, :mod:`pixelpath.flatness.maps`).
* Each barrier is a distance minus the robots' *stopping distances*
  ``s(nu) = nu tau + nu^2 / (2 a_max)`` (``tau = reaction_s``): for two robots
  ``h = |w_i - w_j| - radius - s_i - s_j``. Braking at the deceleration limit never decreases ``h``
  (``d/dt |w_i - w_j| >= -(nu_i + nu_j)`` while ``s_i + s_j`` falls at least that fast), so the CBF
  condition ``h_dot + gamma h >= 0`` is feasible by braking wherever ``h >= 0`` -- the safe set is
  control invariant under the robots' real input bounds, forward-only motion included.
* ``h_dot`` is affine in ``nu_dot`` alone: ``sigma_i nu_dot_i + sigma_j nu_dot_j <= d_dot + gamma h``
  with ``sigma = tau + nu / a_max > 0``; the turn rate is free. A pair's row is split between its two
  robots so that each carries half of the pair's deficit at the nominal inputs (a pair whose nominal
  satisfies it is untouched); a robot that is not a decision variable (inactive, or fallen back to
  braking) has its part fixed and the other carries the rest. Each robot's problem is then
  ``min |u - u_nom|^2`` subject to upper bounds on ``nu_dot``, solved exactly in closed form.
* Deadlock: while a robot is in an active pair conflict and heads at the other robot (within
  ``deadlock_angle_deg``), its nominal turn rate is made at least ``deadlock_turn_radps`` clockwise
  (a right-hand rule). It changes only the objective, never a constraint, so the guarantee stands.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from pixelpath.control.gains import RobotLimits
from pixelpath.errors import ConfigError
from pixelpath.geometry.image_model import ImageModel
from pixelpath.records import Command

__all__ = ["SafetyConfig", "SafetyFilter", "SafetyResult"]

FloatArray = NDArray[np.float64]
BoolArray = NDArray[np.bool_]

_HEADING_MIN_MPS = 0.03  # below this ground speed the observer's velocity gives no heading
_MAX_PASSES = 4
_TOL = 1e-9  # feasibility slack on nu_dot [m/s^2]


@dataclass(frozen=True, slots=True)
class SafetyConfig:
    """Parameters of the safety filter (physical units; docs/safety.md).

    Attributes
    ----------
    radius_m : float
        Minimum centre-to-centre separation of two robots on the floor [m] (two body radii plus a
        margin; the default fits the simulator's 0.1 m robots with 5 cm to spare).
    range_m : float
        Pairs of robots farther apart than this are ignored, and obstacles farther than this [m].
        Must exceed ``radius_m`` plus both robots' stopping distances at full speed (checked).
    barrier_gain_per_s : float
        ``gamma`` of the CBF condition ``h_dot >= -gamma h`` [1/s]: how fast a robot may use up its
        margin; lower approaches more cautiously.
    reaction_s : float
        ``tau``, the reaction time counted in each stopping distance ``nu tau + nu^2 / (2 a_max)`` [s]:
        at least one control period (checked), more to absorb latency and estimation error.
    border_margin_px : float
        Keep each robot's image point this far inside the image border [px].
    obstacle_margin_m : float
        Keep each robot's centre this far from every obstacle polygon on the floor [m].
    deadlock_turn_radps : float
        Right-hand rule: a robot in an active pair conflict that heads at the other robot turns at
        least this fast clockwise (seen from above) [rad/s]; 0 disables it.
    deadlock_angle_deg : float
        Half-angle of the cone, about the line to the other robot, that counts as "heading at it".
    enabled : bool
        False passes the nominal commands through unchanged.
    """

    radius_m: float = 0.25
    range_m: float = 1.0
    barrier_gain_per_s: float = 2.0
    reaction_s: float = 0.1
    border_margin_px: float = 20.0
    obstacle_margin_m: float = 0.15
    deadlock_turn_radps: float = 0.8
    deadlock_angle_deg: float = 30.0
    enabled: bool = True

    def __post_init__(self) -> None:
        for name in ("radius_m", "range_m", "barrier_gain_per_s", "reaction_s"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0):
                raise ConfigError(f"safety.{name}: must be a finite number > 0, got {value}")
        for name in ("border_margin_px", "obstacle_margin_m", "deadlock_turn_radps"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value >= 0):
                raise ConfigError(f"safety.{name}: must be a finite number >= 0, got {value}")
        if not 0 <= self.deadlock_angle_deg < 90:
            raise ConfigError(
                f"safety.deadlock_angle_deg: must be in [0, 90), got {self.deadlock_angle_deg}"
            )
        if not self.range_m > self.radius_m:
            raise ConfigError(
                f"safety.range_m: must be > safety.radius_m ({self.radius_m}), got {self.range_m}"
            )

    def stopping_distance_m(self, speed_mps: ArrayLike, max_accel_mps2: ArrayLike) -> FloatArray:
        """``s = nu tau + nu^2 / (2 a_max)`` [m]: reaction plus braking at the limit."""
        v = np.asarray(speed_mps, dtype=np.float64)
        return np.asarray(v * self.reaction_s + v * v / (2.0 * np.asarray(max_accel_mps2)))


@dataclass(frozen=True, slots=True)
class SafetyResult:
    """What one filter step produced.

    Attributes
    ----------
    command : Command
        The safe command, ``(R,)`` arrays, within each active robot's limits (speed in
        ``[0, max_speed]`` and within ``max_accel dt`` of the previous speed, ``|turn| <= max_turn``);
        inactive robots get their nominal command back.
    intervened : ndarray of bool, shape (R,)
        The filter changed this robot's command.
    infeasible : ndarray of bool, shape (R,)
        No input satisfied this robot's constraints (or its state was not finite): it got the fallback,
        braking at the deceleration limit with zero turn rate.
    correction : ndarray, shape (R,)
        ``hypot(d_nu_dot / max_accel, d_omega / max_turn)``, the change of the inputs in the problem's
        scaled units; 0 where not intervened.
    """

    command: Command
    intervened: BoolArray
    infeasible: BoolArray
    correction: FloatArray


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


def _speed_interval(
    beta: FloatArray, rho: FloatArray, amax: FloatArray
) -> tuple[FloatArray, FloatArray]:
    """The speeds ``nu >= 0`` with ``beta nu - nu^2 / (2 a) >= rho`` for every row, per robot.

    Each row holds on the interval between the roots of ``nu^2 / (2 a) - beta nu + rho``
    (empty when they are complex); rows with ``rho = -inf`` are absent. Returns ``(lo, hi)`` of the
    intersection, shape (R,) (``lo > hi`` when empty).
    """
    a = amax[:, None]
    present = np.isfinite(rho)
    r = np.where(present, rho, 0.0)
    disc = beta * beta - 2.0 * r / a
    real = disc >= 0
    root = np.sqrt(np.where(real, disc, 0.0))
    q = a * (beta + np.where(beta >= 0, root, -root))  # the root of larger magnitude, no cancellation
    other = np.where(q != 0, 2.0 * a * r / np.where(q == 0, 1.0, q), 0.0)
    lo_k = np.minimum(q, other)
    hi_k = np.maximum(q, other)
    lo_k = np.where(present, np.where(real, lo_k, np.inf), -np.inf)
    hi_k = np.where(present, np.where(real, hi_k, -np.inf), np.inf)
    return np.max(lo_k, axis=1, initial=-np.inf), np.min(hi_k, axis=1, initial=np.inf)


def _polygon_distance(poly_m: FloatArray, points_m: FloatArray) -> tuple[FloatArray, FloatArray]:
    """Signed distance of points to a polygon (positive outside) and its unit gradient.

    Parameters
    ----------
    poly_m : ndarray, shape (K, 2)
    points_m : ndarray, shape (R, 2)

    Returns
    -------
    distance : ndarray, shape (R,)
    gradient : ndarray, shape (R, 2)
        Unit vector along which the distance grows fastest (away from the closest boundary point).
    """
    a, b = poly_m, np.roll(poly_m, -1, axis=0)
    ab = b - a
    ap = points_m[:, None, :] - a
    t = np.clip(np.sum(ap * ab, axis=-1) / np.maximum(np.sum(ab * ab, axis=-1), 1e-300), 0.0, 1.0)
    diff = ap - t[..., None] * ab
    dist = np.hypot(diff[..., 0], diff[..., 1])
    k = np.argmin(dist, axis=1)
    rows = np.arange(points_m.shape[0])
    d, dv = dist[rows, k], diff[rows, k]
    x, y = points_m[:, 0, None], points_m[:, 1, None]
    crosses = (a[:, 1] > y) != (b[:, 1] > y)
    with np.errstate(divide="ignore", invalid="ignore"):
        x_at = a[:, 0] + (y - a[:, 1]) * (b[:, 0] - a[:, 0]) / (b[:, 1] - a[:, 1])
    inside = np.count_nonzero(crosses & (x < x_at), axis=1) % 2 == 1
    sign = np.where(inside, -1.0, 1.0)
    grad = sign[:, None] * dv / np.maximum(d, 1e-12)[:, None]
    return sign * d, grad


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
        Obstacle polygons in the image [px] (floor footprints), mapped to the floor once.

    Notes
    -----
    The filter remembers each robot's last reliable heading (from its image velocity, turned by the
    commands the filter returned) for the right-hand rule; nothing else carries over between calls.
    """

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
        if config.reaction_s < dt_s:
            raise ConfigError(
                f"safety.reaction_s: must be >= the control period ({dt_s:g} s), got {config.reaction_s}"
            )
        size = tuple(image_size_px)
        if len(size) != 2 or not all(int(s) > 0 for s in size):
            raise ConfigError(f"safety: image_size_px must be (width, height) > 0, got {image_size_px}")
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
        worst = max(
            float(config.stopping_distance_m(lim.max_speed_mps, lim.max_accel_mps2)) for lim in lim_list
        ) if lim_list else 0.0
        if config.range_m < config.radius_m + 2.0 * worst:
            raise ConfigError(
                f"safety.range_m: must be >= radius_m + 2 x the stopping distance at full speed "
                f"({config.radius_m + 2.0 * worst:.3f} m), got {config.range_m}"
            )
        # the image border, inset by the margin, is a convex quadrilateral on the floor
        w, h = self.image_size_px
        m = config.border_margin_px
        inset = np.array([[-0.5 + m, -0.5 + m], [w - 0.5 - m, -0.5 + m], [w - 0.5 - m, h - 0.5 - m], [-0.5 + m, h - 0.5 - m]])
        if not (inset[1, 0] > inset[0, 0] and inset[2, 1] > inset[1, 1]):
            raise ConfigError(f"safety.border_margin_px: leaves no image inside, got {m}")
        if not np.all(model.sees_ground(inset)):
            raise ConfigError(
                "safety: the image border (inset by border_margin_px) must see the floor everywhere; "
                "the camera sees the horizon"
            )
        quad = model.to_ground(inset)
        edges = np.roll(quad, -1, axis=0) - quad
        normals = np.stack([-edges[:, 1], edges[:, 0]], axis=-1)
        normals /= np.hypot(normals[:, 0], normals[:, 1])[:, None]
        centre = quad.mean(axis=0)
        flip = np.sum(normals * (centre - quad), axis=-1) < 0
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

    def reset(self) -> None:
        """Forget the remembered headings."""
        self._heading = None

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
            The markers' image headings [rad], used by the right-hand rule instead of the heading
            inferred from the image velocity.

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
            raise ConfigError(f"safety.filter: velocity_px_s must have shape ({n}, 2), got {cd.shape}")
        if self._n_fixed is not None and n != self._n_fixed:
            raise ConfigError(f"safety.filter: expected {self._n_fixed} robots, got {n}")
        prev = np.broadcast_to(np.asarray(prev_speed_mps, dtype=np.float64), (n,))
        nom_speed = np.broadcast_to(np.asarray(nominal.speed_mps, dtype=np.float64), (n,))
        nom_turn = np.broadcast_to(np.asarray(nominal.turn_radps, dtype=np.float64), (n,))
        act = np.broadcast_to(np.asarray(active, dtype=bool), (n,))
        heading = None
        if heading_img_rad is not None:
            heading = np.broadcast_to(np.asarray(heading_img_rad, dtype=np.float64), (n,))
        if not self.config.enabled or n == 0:
            none = np.zeros(n, dtype=bool)
            return SafetyResult(Command(nom_speed, nom_turn), none, none.copy(), np.zeros(n))
        vmax, wmax, amax = _limits_arrays(self._limits, n)
        with np.errstate(all="ignore"):
            return self._filter(c, cd, prev, nom_speed, nom_turn, act, heading, vmax, wmax, amax)

    def _headings(
        self, c: FloatArray, xi: FloatArray, heading_img: FloatArray | None, usable: BoolArray
    ) -> tuple[FloatArray, BoolArray]:
        """Unit headings on the virtual ground and whether each is known, (R, 2) and (R,)."""
        n = c.shape[0]
        if heading_img is not None:
            d_img = np.stack([np.cos(heading_img), np.sin(heading_img)], axis=-1)
            raw = self.model.ground_velocity(np.where(usable[:, None], c, 0.0), d_img)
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
        e = np.where(fresh[:, None], e_new, mem)
        known = np.all(np.isfinite(e), axis=1)
        return e, known

    def _filter(
        self,
        c: FloatArray,
        cd: FloatArray,
        prev_in: FloatArray,
        nom_speed: FloatArray,
        nom_turn: FloatArray,
        act: BoolArray,
        heading_img: FloatArray | None,
        vmax: FloatArray,
        wmax: FloatArray,
        amax: FloatArray,
    ) -> SafetyResult:
        cfg = self.config
        model = self.model
        n = c.shape[0]
        dt = self.dt_s
        gain_dt = cfg.barrier_gain_per_s * dt
        usable = np.all(np.isfinite(c), axis=1) & np.all(np.isfinite(cd), axis=1)
        usable &= model.sees_ground(np.where(usable[:, None], c, 0.0))
        usable &= np.isfinite(prev_in) | ~act
        c = np.where(usable[:, None], c, 0.0)
        cd = np.where(usable[:, None], cd, 0.0)
        w = model.to_ground(c)
        xi = model.ground_velocity(c, cd)
        decision = act & usable
        # speed state: the applied speed for active robots; the measured one for the others
        prev = np.where(
            act, np.clip(np.where(np.isfinite(prev_in), prev_in, 0.0), 0.0, None), np.hypot(xi[:, 0], xi[:, 1])
        )
        # the speed box: reachable within one period, within [0, max_speed]
        s_hi = np.minimum(prev + amax * dt, vmax)
        s_lo = np.minimum(np.maximum(prev - amax * dt, 0.0), s_hi)
        nominal_ok = np.isfinite(nom_speed) & np.isfinite(nom_turn)
        v_nom = np.where(nominal_ok, nom_speed, s_lo)
        w_nom = np.where(nominal_ok, nom_turn, 0.0)
        e, known = self._headings(c, xi, heading_img, usable)
        e0 = np.where(known[:, None], e, 0.0)

        # ---- pairs within range (dense R x R), at least one of the two a decision variable
        dw = w[:, None, :] - w[None, :, :]  # w_i - w_j
        dist = np.hypot(dw[..., 0], dw[..., 1])
        pair = (dist < cfg.range_m) & usable[:, None] & usable[None, :]
        np.fill_diagonal(pair, False)
        pair &= decision[:, None] | decision[None, :]
        nrm = dw / np.where(pair, dist, 1.0)[..., None]  # from j to i

        # ---- right-hand rule (objective only): in a pair conflict at the nominal, with the other
        # robot ahead (bearing in [-10 deg, deadlock_angle] to the left), turn at least this much right
        stop_prev = prev * prev / (2.0 * amax)
        # h_next >= h - gamma dt max(h, 0): decay towards the boundary inside the safe set, and
        # "no worse" outside it (where noise puts a robot that stopped on the boundary)
        h_pair = dist - cfg.radius_m - stop_prev[:, None] - stop_prev[None, :]
        r_pair = h_pair - gain_dt * np.maximum(h_pair, 0.0) - (dist - cfg.radius_m)
        w_obj = w_nom
        if cfg.deadlock_turn_radps > 0 and pair.any():
            to_other = -nrm
            cos_b = np.sum(e0[:, None, :] * to_other, axis=-1)
            sin_b = e0[:, None, 0] * to_other[..., 1] - e0[:, None, 1] * to_other[..., 0]
            bearing = np.arctan2(sin_b, cos_b)
            ahead = known[:, None] & (bearing >= -math.radians(10.0))
            ahead &= bearing <= math.radians(cfg.deadlock_angle_deg)
            beta_nom = self._beta(nrm, e0, known, np.where(decision, w_nom, 0.0), dt)
            v_guess = np.where(decision, v_nom, s_lo)  # the others brake
            l_nom = beta_nom * v_guess[:, None] - (v_guess * v_guess / (2.0 * amax))[:, None]
            deficit = r_pair - l_nom - l_nom.T
            conflict = np.any(pair & ahead & (deficit > 0), axis=1) & decision
            bias = np.minimum(cfg.deadlock_turn_radps, wmax)
            w_obj = np.where(conflict, np.minimum(w_nom, -bias), w_nom)
        w_obj = np.clip(w_obj, -wmax, wmax)
        # the turn rate during the period: chosen (objective), or zero for a braking robot that moves
        w_free = np.where(decision, w_obj, 0.0)
        w_brake = np.where(s_lo > 0, 0.0, w_free)
        beta_free = self._beta(nrm, e0, known, w_free, dt)  # (R, R): owner i, about partner j
        beta_brake = self._beta(nrm, e0, known, w_brake, dt)

        # ---- per-robot rows: border half-planes and obstacles, as (beta, rho) columns
        single_n: list[FloatArray] = [self._border_normal[None, :, :].repeat(n, axis=0)]
        single_d: list[FloatArray] = [
            np.sum((w[:, None, :] - self._border_point_m[None]) * self._border_normal[None], axis=-1)
        ]
        for poly in self._obstacles_m:
            sd, grad = _polygon_distance(poly, w)
            sd = np.where(sd < cfg.range_m, sd - cfg.obstacle_margin_m, np.inf)
            single_n.append(grad[:, None, :])
            single_d.append(sd[:, None])
        sn = np.concatenate(single_n, axis=1)  # (R, S, 2) directions in which the distance grows
        sdist = np.concatenate(single_d, axis=1)  # (R, S) distances to the limits
        h_single = sdist - stop_prev[:, None]
        rho_single = h_single - gain_dt * np.maximum(h_single, 0.0) - sdist
        rho_single = np.where(np.isfinite(sdist), rho_single, -np.inf)

        def l_of(beta: FloatArray, v: FloatArray) -> FloatArray:
            return np.asarray(beta * v[:, None] - (v * v / (2.0 * amax))[:, None])

        # ---- solve: each robot's speed interval from its rows; passes until no new fallback
        fallback = act & ~usable
        v_out = v_nom.copy()
        beta_s_free = self._beta_single(sn, e0, known, w_free, dt)
        for _ in range(_MAX_PASSES):
            free = decision & ~fallback
            # what a robot that is not free does: brakes (fallen back, or not a decision variable)
            l_fixed = l_of(beta_brake, s_lo)
            l_free_nom = l_of(beta_free, v_nom)
            l_free_brake = l_of(beta_free, s_lo)
            # a pair of free robots splits its row in two halves, one per robot, that sum to it
            # (docs/safety.md, "Splitting a pair"): if possible so that the nominal and braking (and,
            # L being concave, every speed between) satisfy each half; else, if the nominal satisfies
            # the pair, half of its slack each; else half of the slack at braking each -- and always
            # so that braking satisfies both halves (it satisfies every pair row)
            low = np.minimum(l_free_nom, l_free_brake)
            spare = low + low.T - r_pair
            deficit = r_pair - l_free_nom - l_free_nom.T
            candidate = np.where(
                spare >= 0,
                low - 0.5 * spare,
                np.where(
                    deficit <= 0,
                    l_free_nom + 0.5 * deficit,
                    0.5 * (r_pair + l_free_brake - l_free_brake.T),
                ),
            )
            rho_both = np.clip(candidate, r_pair - l_free_brake.T, l_free_brake)
            both = free[:, None] & free[None, :]
            rho = np.where(both, rho_both, r_pair - l_fixed.T)
            rho = np.where(pair & free[:, None], rho, -np.inf)
            beta_all = np.concatenate([beta_free, beta_s_free], axis=1)
            rho_all = np.concatenate([rho, np.where(free[:, None], rho_single, -np.inf)], axis=1)
            lo, hi = _speed_interval(beta_all, rho_all, amax)
            lo = np.maximum(lo, s_lo)
            hi = np.minimum(hi, s_hi)
            ok = lo <= hi + _TOL
            v_out = np.where(free, np.clip(v_nom, lo, np.maximum(lo, hi)), v_out)
            newly = free & ~ok
            if not newly.any():
                break
            fallback |= newly
        else:
            # out of passes: whoever violates a row with the inputs as they stand brakes too
            v_try = np.where(fallback | ~decision, s_lo, v_out)
            use_free = decision & ~fallback
            beta_use = np.where(use_free[:, None], beta_free, beta_brake)
            l_use = l_of(beta_use, v_try)
            pair_bad = pair & (l_use + l_use.T < r_pair - _TOL)
            beta_s_use = np.where(use_free[:, None], beta_s_free, self._beta_single(sn, e0, known, w_brake, dt))
            single_bad = l_of(beta_s_use, v_try) < rho_single - _TOL
            fallback |= decision & (np.any(pair_bad, axis=1) | np.any(single_bad, axis=1))
        v_fin = np.where(fallback, s_lo, v_out)
        w_fin = np.where(fallback, w_brake, w_obj)
        changed = (decision & ((v_fin != v_nom) | (w_fin != w_nom))) | fallback | (act & ~nominal_ok)
        speed = np.where(changed, np.clip(v_fin, s_lo, s_hi), nom_speed)
        turn = np.where(changed, w_fin, nom_turn)
        corr = np.hypot((v_fin - v_nom) / (amax * dt), (w_fin - w_nom) / wmax)
        corr = np.where(changed & np.isfinite(corr), corr, 0.0)
        # remember the headings, turned by the returned command
        ang = np.where(act, turn, 0.0) * dt
        cs, sn_ = np.cos(ang), np.sin(ang)
        turned = np.stack([cs * e[:, 0] - sn_ * e[:, 1], sn_ * e[:, 0] + cs * e[:, 1]], axis=-1)
        self._heading = np.where(known[:, None], turned, np.nan)
        return SafetyResult(Command(speed, turn), changed, fallback.copy(), corr)

    @staticmethod
    def _beta(nrm: FloatArray, e0: FloatArray, known: BoolArray, turn: FloatArray, dt: float) -> FloatArray:
        """``beta_ij``: growth of ``|w_i - w_j|`` per unit of robot i's speed over one period [s].

        The robot moves along the chord of its arc, ``nu dt sinc(omega dt / 2)`` long, at the
        mid-period heading; with the heading unknown, straight at the other robot (``-dt``).
        """
        half = 0.5 * turn * dt
        cs, sn = np.cos(half), np.sin(half)
        mid = np.stack([cs * e0[:, 0] - sn * e0[:, 1], sn * e0[:, 0] + cs * e0[:, 1]], axis=-1)
        chord = dt * np.sinc(half / np.pi)
        b = chord[:, None] * np.sum(nrm * mid[:, None, :], axis=-1)
        return np.asarray(np.where(known[:, None], b, -dt))

    @staticmethod
    def _beta_single(
        normals: FloatArray, e0: FloatArray, known: BoolArray, turn: FloatArray, dt: float
    ) -> FloatArray:
        """As :meth:`_beta` for per-robot limits with directions ``normals`` (R, S, 2)."""
        half = 0.5 * turn * dt
        cs, sn = np.cos(half), np.sin(half)
        mid = np.stack([cs * e0[:, 0] - sn * e0[:, 1], sn * e0[:, 0] + cs * e0[:, 1]], axis=-1)
        chord = dt * np.sinc(half / np.pi)
        b = chord[:, None] * np.sum(normals * mid[:, None, :], axis=-1)
        return np.asarray(np.where(known[:, None], b, -dt))
