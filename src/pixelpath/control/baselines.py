"""The usual path-following controllers, in the image, for comparison.

Pure pursuit, Stanley, rear-wheel feedback and a unicycle LQR (the last three with curvature
feedforward; ``docs/baselines.md`` credits the original formulations).

Both get exactly what the flatness controller gets — the observer's image position and velocity, the
path and the same progress (closest point and speed profile), the same image model and the same limits
— and both command the *same speed profile*: the ground speed that moves the robot at the reference's
image speed (``|Q(c) c_dot_d|``), reached within the acceleration limit. They differ only in steering:

* **pure pursuit**: aim at the path point ``lookahead_px`` of arc length ahead of the closest point;
  image curvature ``2 sin(alpha) / L`` with ``alpha`` the angle from the image heading to that point;
* **Stanley** (unicycle form of Hoffmann et al. 2007, as in PythonRobotics): the path's yaw rate
  as feedforward plus ``heading_gain * delta``, ``delta = psi_path - psi + atan2(-k e, k_soft + V)``;
* **rear-wheel feedback** (PythonRobotics' ``rear_wheel_feedback_control``):
  ``psi_dot = V kappa cos(th) / (1 - kappa e) - k_th V th - k_e V e sin(th) / th``;
* **LQR**: the discrete LQR of the linearised error dynamics ``e' = V th``, ``th' = u`` (zero-order
  hold over one period) with ``psi_dot = V kappa cos(th) / (1 - kappa e) + u``, ``u = -K(V) [e, th]``;
  ``K(V)`` from the discrete Riccati equation on a table of speeds, solved once at construction.

Here ``e`` is the signed cross-track error (px, positive on the +90° side of the tangent in the
(u, v) plane), ``th = psi - psi_path`` the image-heading error, ``kappa`` the path's image curvature
at the reference point (1/px) and ``V`` the image speed of the commanded forward speed along the
estimated heading (px/s). All laws work in the image; the image heading rate becomes a ground turn
rate exactly through the image model: ``omega = det Q psi_dot / |Q h|^2`` (``h`` the unit image
heading; docs/math.md §2, ``omega = det Q (c_dot x c_ddot) / |xi|^2``).

Like the flatness controller, a robot whose estimate or reference is unusable (NaN, inf, absurd,
beyond the horizon) brakes at the acceleration limit and is flagged ``invalid``; the command is
finite and within the limits whatever the inputs.

Image headings are ``atan2(v_dot, u_dot)`` (v down); the sign of ``det Q`` is the camera's handedness.
Tuning: see ``docs/baselines.md``.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np
from numpy.typing import ArrayLike, NDArray

from pixelpath._types import FloatArray
from pixelpath.control._kernel import MAX_POSITION_PX, MAX_VELOCITY_PX_S
from pixelpath.control.base import ControllerBase, ControlOutput, ProbeConfig
from pixelpath.control.gains import RobotLimits
from pixelpath.control.saturation import saturate
from pixelpath.errors import ConfigError
from pixelpath.flatness.maps import controls_to_flat_input
from pixelpath.geometry.image_model import ImageModel
from pixelpath.path.follow import PathFrame
from pixelpath.path.quadratic import QuadraticPath
from pixelpath.records import Command, FlatReference, FlatState

__all__ = [
    "LqrController",
    "PurePursuitController",
    "RearWheelController",
    "StanleyController",
]


def _wrap(angle: FloatArray) -> FloatArray:
    return np.asarray((angle + np.pi) % (2.0 * np.pi) - np.pi)


@dataclass(frozen=True, slots=True)
class PathErrors:
    """The robot's errors about its reference point, for the steering laws (all shape (...)).

    cross_track_px: signed cross-track error ``e`` (+90° side of the tangent in (u, v));
    heading_error_rad: ``psi - psi_path`` wrapped to [-pi, pi); curvature_per_px: the path's image
    curvature ``kappa`` there; speed_px_s: image speed ``V`` of the commanded forward speed along
    the estimated heading; feedforward_radps: the image heading rate that keeps the robot's
    distance to the path, ``V kappa cos(th) / (1 - kappa e)`` (0 where ``1 - kappa e <= 0.1``).
    """

    cross_track_px: FloatArray
    heading_error_rad: FloatArray
    curvature_per_px: FloatArray
    speed_px_s: FloatArray
    feedforward_radps: FloatArray


def _curvature(path: QuadraticPath, s_px: FloatArray) -> FloatArray:
    """Image curvature (1/px, positive towards +90° in (u, v)) at path parameters ``s_px``."""
    s = np.clip(np.where(np.isfinite(s_px), s_px, 0.0), 0.0, path.s_max)
    d1, d2 = path.tangent(s), path.second_derivative(s)
    norm = np.linalg.norm(d1, axis=-1)
    with np.errstate(all="ignore"):
        k = (d1[..., 0] * d2[..., 1] - d1[..., 1] * d2[..., 0]) / norm**3
    return np.asarray(np.where(np.isfinite(k), k, 0.0))


class _ImageSteering(ControllerBase):
    """Shared parts: speed tracking, probe, limits and the observer's flat input."""

    def __init__(
        self,
        model: ImageModel,
        limits: RobotLimits,
        dt_s: float,
        path: QuadraticPath,
        *,
        n_robots: int = 1,
        probe: ProbeConfig | None = None,
    ) -> None:
        super().__init__(model, limits, dt_s, n_robots=n_robots, probe=probe)
        self.path = path

    def _image_turn_rate(self, estimate: FlatState, reference: PathFrame) -> FloatArray:
        raise NotImplementedError

    def _errors(self, estimate: FlatState, reference: PathFrame) -> PathErrors:
        """``e``, ``th``, ``kappa``, ``V`` and the curvature feedforward (see :class:`PathErrors`)."""
        c, cd = estimate.position_px, estimate.velocity_px_s
        tan = reference.tangent
        normal = np.stack([-tan[..., 1], tan[..., 0]], axis=-1)  # +90° in the (u, v) plane
        e = np.sum((c - reference.position_px) * normal, axis=-1)
        psi = np.arctan2(cd[..., 1], cd[..., 0])
        th = _wrap(psi - np.arctan2(tan[..., 1], tan[..., 0]))
        kappa = _curvature(self.path, np.asarray(reference.s_px, dtype=np.float64))
        heading = np.stack([np.cos(psi), np.sin(psi)], axis=-1)
        m_per_px = np.linalg.norm(self.model.ground_velocity(c, heading), axis=-1)
        prev = np.clip(np.nan_to_num(self.speed_mps, nan=0.0), 0.0, self.limits.max_speed_mps)
        speed = np.maximum(prev, self.limits.min_speed_mps) / m_per_px
        shrink = 1.0 - kappa * e
        ff = np.where(shrink > 0.1, speed * kappa * np.cos(th) / np.maximum(shrink, 0.1), 0.0)
        return PathErrors(e, th, kappa, speed, np.asarray(ff))

    def _ground_turn_rate(self, estimate: FlatState, psi_dot: FloatArray) -> FloatArray:
        """Ground turn rate of an image heading rate: ``omega = det Q psi_dot / |Q h|^2``."""
        c, cd = estimate.position_px, estimate.velocity_px_s
        psi = np.arctan2(cd[..., 1], cd[..., 0])
        heading = np.stack([np.cos(psi), np.sin(psi)], axis=-1)
        xi = self.model.ground_velocity(c, heading)
        return np.asarray(self.model.det_q(c) * psi_dot / np.sum(xi * xi, axis=-1))

    def step(
        self,
        t_s: float,
        estimate: FlatState,
        reference: FlatReference,
        *,
        tracked: ArrayLike | None = None,
    ) -> ControlOutput:
        del t_s
        if not isinstance(reference, PathFrame):
            raise ConfigError(
                f"{type(self).__name__} follows paths: it needs a PathFrame reference"
            )
        n = self.n_robots
        ok = np.ones(n, dtype=bool) if tracked is None else np.asarray(tracked, dtype=bool)
        estimate, reference, usable = self._sanitize(estimate, reference)
        live = ok & usable
        probing = self._start_probes(live)
        c, cd = estimate.position_px, estimate.velocity_px_s
        lim, dt = self.limits, self.dt_s
        prev = np.clip(np.nan_to_num(self.speed_mps, nan=0.0), 0.0, lim.max_speed_mps)
        with np.errstate(all="ignore"):
            target = np.linalg.norm(self.model.ground_velocity(c, reference.velocity_px_s), axis=-1)
            target = np.where(probing, self.probe_speed_mps, target)
            accel = (target - prev) / dt
            psi_dot = self._image_turn_rate(estimate, reference)
            turn = np.where(probing, 0.0, self._ground_turn_rate(estimate, psi_dot))
            live = live & np.isfinite(accel) & np.isfinite(turn)
            speed, turn, saturated = saturate(
                lim, prev, accel, turn, dt, min_speed_mps=np.where(probing, 0.0, lim.min_speed_mps)
            )
        invalid = ok & ~live
        # reaching the target speed is not "saturation"; only the turn and speed caps are
        saturated = saturated & (np.abs(turn) >= lim.max_turn_radps - 1e-12) & live & ~probing
        # invalid input: brake straight ahead at the acceleration limit; untracked: zero
        brake = np.maximum(prev - lim.max_accel_mps2 * dt, 0.0)
        speed = np.where(live, speed, np.where(invalid, brake, 0.0))
        turn = np.where(live, turn, 0.0)
        with np.errstate(all="ignore"):
            flat_accel = controls_to_flat_input(
                self.model, c, cd, np.maximum(speed, lim.min_speed_mps), (speed - prev) / dt, turn
            )
        good = live & np.all(np.isfinite(flat_accel), axis=-1)
        flat_accel = np.where(good[..., None], flat_accel, 0.0)
        self.speed_mps = speed
        self._tick_probes(ok)
        if invalid.any():
            probing = self._rearm(invalid, probing)
        return ControlOutput(Command(speed, turn), flat_accel, saturated, probing, invalid)

    def _sanitize(
        self, estimate: FlatState, reference: PathFrame
    ) -> tuple[FlatState, PathFrame, NDArray[np.bool_]]:
        """Which robots have usable inputs; the others' inputs replaced by harmless values."""
        c = np.asarray(estimate.position_px, dtype=np.float64)
        cd = np.asarray(estimate.velocity_px_s, dtype=np.float64)
        shape = c.shape
        rp = np.broadcast_to(np.asarray(reference.position_px, dtype=np.float64), shape)
        rv = np.broadcast_to(np.asarray(reference.velocity_px_s, dtype=np.float64), shape)
        tan = np.broadcast_to(np.asarray(reference.tangent, dtype=np.float64), shape)
        arc = np.broadcast_to(np.asarray(reference.arc_px, dtype=np.float64), shape[:-1])
        par = np.broadcast_to(np.asarray(reference.s_px, dtype=np.float64), shape[:-1])
        with np.errstate(all="ignore"):
            pos = np.sum(np.abs(c) + np.abs(rp), axis=-1)
            vel = np.sum(np.abs(cd) + np.abs(rv), axis=-1)
            usable = (
                (pos <= MAX_POSITION_PX)
                & (vel <= MAX_VELOCITY_PX_S)
                & (np.abs(arc) <= MAX_POSITION_PX)
                & (np.abs(par) <= MAX_POSITION_PX)
                & (np.sum(np.abs(tan), axis=-1) <= 2.0)
                & self.model.sees_ground(np.where(np.isfinite(c), c, 0.0))
            )
        if usable.all():
            return estimate, reference, usable
        keep = usable[..., None]
        centre = self.model.center_px
        estimate = FlatState(np.where(keep, c, centre), np.where(keep, cd, 0.0))
        reference = replace(
            reference,
            position_px=np.where(keep, rp, centre),
            velocity_px_s=np.where(keep, rv, 0.0),
            tangent=np.where(keep, tan, [1.0, 0.0]),
            arc_px=np.where(usable, arc, 0.0),
            s_px=np.where(usable, par, 0.0),
        )
        return estimate, reference, usable


class PurePursuitController(_ImageSteering):
    """Pure pursuit in the image with a fixed look-ahead arc length ``lookahead_px``."""

    def __init__(self, *args: object, lookahead_px: float = 15.0, **kwargs: object) -> None:
        super().__init__(*args, **kwargs)  # type: ignore[arg-type]
        if not lookahead_px > 0:
            raise ConfigError(f"controller.lookahead_px: must be > 0, got {lookahead_px}")
        self.lookahead_px = float(lookahead_px)

    def _image_turn_rate(self, estimate: FlatState, reference: PathFrame) -> FloatArray:
        path = self.path
        c, cd = estimate.position_px, estimate.velocity_px_s
        s_ahead = path.s_at_arc_length(reference.arc_px + self.lookahead_px)
        ahead = path.point(s_ahead)
        past_end = reference.arc_px + self.lookahead_px > path.length_px
        # beyond the goal, extend the path straight along its final tangent
        extra = (reference.arc_px + self.lookahead_px - path.length_px)[..., None]
        ahead = np.where(past_end[..., None], ahead + extra * path.unit_tangent(path.s_max), ahead)
        to = ahead - c
        psi = np.arctan2(cd[..., 1], cd[..., 0])
        alpha = _wrap(np.arctan2(to[..., 1], to[..., 0]) - psi)
        dist = np.maximum(np.linalg.norm(to, axis=-1), 1e-9)
        speed_img = np.linalg.norm(cd, axis=-1)
        return np.asarray(2.0 * np.sin(alpha) / dist * speed_img)


class StanleyController(_ImageSteering):
    """Stanley steering in the image, for a unicycle (a first-order heading loop)."""

    def __init__(
        self,
        *args: object,
        cross_track_gain: float = 4.0,
        heading_gain_radps: float = 16.0,
        softening_px_s: float = 5.0,
        **kwargs: object,
    ) -> None:
        super().__init__(*args, **kwargs)  # type: ignore[arg-type]
        for name, value in (
            ("cross_track_gain", cross_track_gain),
            ("heading_gain_radps", heading_gain_radps),
            ("softening_px_s", softening_px_s),
        ):
            if not value > 0:
                raise ConfigError(f"controller.{name}: must be > 0, got {value}")
        self.cross_track_gain = float(cross_track_gain)
        self.heading_gain_radps = float(heading_gain_radps)
        self.softening_px_s = float(softening_px_s)

    def _image_turn_rate(self, estimate: FlatState, reference: PathFrame) -> FloatArray:
        err = self._errors(estimate, reference)
        delta = -err.heading_error_rad + np.arctan2(
            -self.cross_track_gain * err.cross_track_px, self.softening_px_s + err.speed_px_s
        )
        return np.asarray(err.feedforward_radps + self.heading_gain_radps * delta)


class RearWheelController(_ImageSteering):
    """Rear-wheel feedback with curvature feedforward, in the image (PythonRobotics' law).

    ``psi_dot = V kappa cos(th) / (1 - kappa e) - k_th |V| th - k_e V e sin(th) / th`` with
    ``k_th = heading_gain_per_px`` [1/px] and ``k_e = cross_track_gain_per_px2`` [1/px²]; on the
    path the linearised error obeys ``e'' + k_th V e' + k_e V² e = 0`` (natural frequency
    ``V sqrt(k_e)``, damping ``k_th / (2 sqrt(k_e))``).
    """

    def __init__(
        self,
        *args: object,
        heading_gain_per_px: float = 0.07,
        cross_track_gain_per_px2: float = 1e-3,
        **kwargs: object,
    ) -> None:
        super().__init__(*args, **kwargs)  # type: ignore[arg-type]
        for name, value in (
            ("rear_heading_gain_per_px", heading_gain_per_px),
            ("rear_cross_gain_per_px2", cross_track_gain_per_px2),
        ):
            if not (value > 0 and np.isfinite(value)):
                raise ConfigError(f"controller.{name}: must be a finite number > 0, got {value}")
        self.heading_gain_per_px = float(heading_gain_per_px)
        self.cross_track_gain_per_px2 = float(cross_track_gain_per_px2)

    def _image_turn_rate(self, estimate: FlatState, reference: PathFrame) -> FloatArray:
        err = self._errors(estimate, reference)
        th, v = err.heading_error_rad, err.speed_px_s
        sinc = np.sinc(th / np.pi)  # sin(th) / th, 1 at th = 0
        return np.asarray(
            err.feedforward_radps
            - self.heading_gain_per_px * np.abs(v) * th
            - self.cross_track_gain_per_px2 * v * err.cross_track_px * sinc
        )


#: Image speeds of the LQR gain table [px/s] (log-spaced; interpolated linearly in between).
_LQR_SPEEDS_PX_S = np.geomspace(0.5, 5000.0, 49)


def lqr_gains(
    speeds_px_s: ArrayLike, dt_s: float, cross_weight_per_px2: float, heading_weight: float
) -> FloatArray:
    """Discrete LQR gains ``K = [k_e, k_th]`` of the unicycle's path-error dynamics, ``(n, 2)``.

    The error state ``x = [e, th]`` (px, rad) under a zero-order-held heading-rate correction
    ``u`` (rad/s) over one period ``dt``: ``A = [[1, V dt], [0, 1]]``, ``B = [V dt² / 2, dt]``;
    cost ``sum(q_e e² + q_th th² + u²)``; ``K = (1 + B' P B)^-1 B' P A`` with ``P`` from
    :func:`scipy.linalg.solve_discrete_are`, one speed at a time.

    >>> k = lqr_gains([30.0], 1 / 30, 1e-3, 0.1)
    >>> bool(k[0, 0] > 0 and k[0, 1] > 0)
    True
    """
    from scipy.linalg import solve_discrete_are

    speeds = np.asarray(speeds_px_s, dtype=np.float64).reshape(-1)
    q = np.diag([cross_weight_per_px2, heading_weight])
    r = np.array([[1.0]])
    out = np.empty((speeds.shape[0], 2))
    for i, v in enumerate(speeds):
        a = np.array([[1.0, v * dt_s], [0.0, 1.0]])
        b = np.array([[0.5 * v * dt_s * dt_s], [dt_s]])
        p = solve_discrete_are(a, b, q, r)
        out[i] = np.linalg.solve(r + b.T @ p @ b, b.T @ p @ a)[0]
    return out


class LqrController(_ImageSteering):
    """Unicycle LQR about the path with curvature feedforward, in the image.

    ``psi_dot = V kappa cos(th) / (1 - kappa e) - K(V) [e, th]``; ``K(V)`` is interpolated in a
    table of discrete-Riccati gains (:func:`lqr_gains`) over image speeds, computed once here.
    ``cross_weight_per_px2`` is ``q_e`` [1/px²], ``heading_weight`` is ``q_th`` [1/rad²], the input
    weight is 1 [s²/rad²].
    """

    def __init__(
        self,
        *args: object,
        cross_weight_per_px2: float = 1e-3,
        heading_weight: float = 0.1,
        **kwargs: object,
    ) -> None:
        super().__init__(*args, **kwargs)  # type: ignore[arg-type]
        for name, value in (
            ("lqr_cross_weight_per_px2", cross_weight_per_px2),
            ("lqr_heading_weight", heading_weight),
        ):
            if not (value > 0 and np.isfinite(value)):
                raise ConfigError(f"controller.{name}: must be a finite number > 0, got {value}")
        self.cross_weight_per_px2 = float(cross_weight_per_px2)
        self.heading_weight = float(heading_weight)
        self._gains = lqr_gains(_LQR_SPEEDS_PX_S, self.dt_s, cross_weight_per_px2, heading_weight)

    def _image_turn_rate(self, estimate: FlatState, reference: PathFrame) -> FloatArray:
        err = self._errors(estimate, reference)
        v = np.clip(err.speed_px_s, _LQR_SPEEDS_PX_S[0], _LQR_SPEEDS_PX_S[-1])
        k_e = np.interp(v, _LQR_SPEEDS_PX_S, self._gains[:, 0])
        k_th = np.interp(v, _LQR_SPEEDS_PX_S, self._gains[:, 1])
        return np.asarray(
            err.feedforward_radps - k_e * err.cross_track_px - k_th * err.heading_error_rad
        )
