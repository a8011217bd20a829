"""The usual path-following controllers, in the image, for comparison: pure pursuit and Stanley.

Both get exactly what the flatness controller gets — the observer's image position and velocity, the
path and the same progress (closest point and speed profile), the same image model and the same limits
— and both command the *same speed profile*: the ground speed that moves the robot at the reference's
image speed (``|Q(c) c_dot_d|``), reached within the acceleration limit. They differ only in steering:

* **pure pursuit**: aim at the path point ``lookahead_px`` of arc length ahead of the closest point;
  image curvature ``2 sin(alpha) / L`` with ``alpha`` the angle from the image heading to that point;
* **Stanley** (unicycle form): desired image-heading change
  ``delta = psi_path - psi + atan2(-k e, k_soft + |c_dot|)`` with ``e`` the signed cross-track error,
  turned at the rate ``heading_gain * delta``.

Like the flatness controller, a robot whose estimate or reference is unusable (NaN, inf, absurd,
beyond the horizon) brakes at the acceleration limit and is flagged ``invalid``; the command is
finite and within the limits whatever the inputs.

Image headings are ``atan2(v_dot, u_dot)`` (v down), and an image heading rate maps to a ground turn rate
through the handedness of the camera (``sign(det Q)``). Tuning: see ``docs/baselines.md``.
"""

from __future__ import annotations

from dataclasses import replace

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

__all__ = ["PurePursuitController", "StanleyController"]


def _wrap(angle: FloatArray) -> FloatArray:
    return np.asarray((angle + np.pi) % (2.0 * np.pi) - np.pi)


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
            turn = np.where(probing, 0.0, self.model.handedness * psi_dot)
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
        with np.errstate(all="ignore"):
            pos = np.sum(np.abs(c) + np.abs(rp), axis=-1)
            vel = np.sum(np.abs(cd) + np.abs(rv), axis=-1)
            usable = (
                (pos <= MAX_POSITION_PX)
                & (vel <= MAX_VELOCITY_PX_S)
                & (np.abs(arc) <= MAX_POSITION_PX)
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
        c, cd = estimate.position_px, estimate.velocity_px_s
        tan = reference.tangent
        normal = np.stack([-tan[..., 1], tan[..., 0]], axis=-1)  # +90° in the (u, v) plane
        e = np.sum((c - reference.position_px) * normal, axis=-1)
        psi = np.arctan2(cd[..., 1], cd[..., 0])
        psi_path = np.arctan2(tan[..., 1], tan[..., 0])
        speed_img = np.linalg.norm(cd, axis=-1)
        delta = _wrap(psi_path - psi) + np.arctan2(
            -self.cross_track_gain * e, self.softening_px_s + speed_img
        )
        return np.asarray(self.heading_gain_radps * delta)
