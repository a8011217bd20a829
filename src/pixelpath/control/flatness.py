"""The image-space flatness controller (MATH.md §4).

Per camera frame, from the observer's flat state ``(c, c_dot)`` and the reference ``(c_d, c_dot_d,
c_ddot_d)``:

1. flat-space PD with feedforward: ``v = c_ddot_d + k1 (c_dot_d - c_dot) + k0 (c_d - c)``;
2. the nonlinear map ``(nu_dot, omega) = P (v - alpha)`` (image-measurable form, low-speed floor);
3. ``nu`` integrated (dynamic extension), then speed, acceleration and turn-rate limits that keep the
   curvature (:func:`pixelpath.control.saturation.saturate`).

A robot starts from rest with a short *probe*: it accelerates straight ahead to ``probe.speed_mps``
for ``probe.duration_s`` so that the observer sees an image velocity (which gives the heading) before
the flat map, singular at ``nu = 0``, is used. The controller sees only image quantities and the
:class:`~pixelpath.geometry.ImageModel`; never ground truth.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from pixelpath.control.gains import Gains, RobotLimits
from pixelpath.control.saturation import saturate
from pixelpath.errors import ConfigError
from pixelpath.flatness.maps import controls_to_flat_input, flat_input_to_controls
from pixelpath.geometry.image_model import ImageModel
from pixelpath.records import Command, FlatReference, FlatState

__all__ = ["ControlOutput", "FlatnessController", "ProbeConfig", "flat_pd"]

FloatArray = NDArray[np.float64]
BoolArray = NDArray[np.bool_]


@dataclass(frozen=True, slots=True)
class ProbeConfig:
    """Start-up from rest: drive straight at ``speed_mps`` for ``duration_s`` before tracking."""

    speed_mps: float = 0.1
    duration_s: float = 1.0

    def __post_init__(self) -> None:
        if not self.speed_mps > 0:
            raise ConfigError(f"controller.probe_speed_mps: must be > 0, got {self.speed_mps}")
        if not self.duration_s >= 0:
            raise ConfigError(f"controller.probe_duration_s: must be >= 0, got {self.duration_s}")


@dataclass(frozen=True, slots=True)
class ControlOutput:
    """What one update produced, for logging and for the observer's prediction.

    command : the held command; flat_accel_px_s2 (..., 2): the image acceleration the applied command
    implies (fed to the observer); saturated (...): a limit was active; probing (...): in the probe.
    """

    command: Command
    flat_accel_px_s2: FloatArray
    saturated: BoolArray
    probing: BoolArray


def flat_pd(gains: Gains, estimate: FlatState, reference: FlatReference) -> FloatArray:
    """The flat input ``v = c_ddot_d + k1 (c_dot_d - c_dot) + k0 (c_d - c)`` (px/s²), ``(..., 2)``."""
    return np.asarray(
        reference.accel_px_s2
        + gains.k1 * (reference.velocity_px_s - estimate.velocity_px_s)
        + gains.k0 * (reference.position_px - estimate.position_px)
    )


class FlatnessController:
    """Flatness-based tracking in the image for ``n_robots`` robots at once.

    Parameters
    ----------
    model : ImageModel
        The limited-parameter camera model (exact, or estimated by calibration).
    gains : Gains
    limits : RobotLimits
    dt_s : float
        Control period (the camera period).
    n_robots : int
    probe : ProbeConfig
    """

    def __init__(
        self,
        model: ImageModel,
        gains: Gains,
        limits: RobotLimits,
        dt_s: float,
        *,
        n_robots: int = 1,
        probe: ProbeConfig | None = None,
    ) -> None:
        if not dt_s > 0:
            raise ConfigError(f"controller: dt_s must be > 0, got {dt_s}")
        self.model = model
        self.gains = gains
        self.limits = limits
        self.dt_s = float(dt_s)
        self.probe = probe if probe is not None else ProbeConfig()
        self.probe_speed_mps = min(self.probe.speed_mps, limits.max_speed_mps)
        self.n_robots = int(n_robots)
        self.speed_mps: FloatArray = np.zeros(self.n_robots)
        self.probe_left_s: FloatArray = np.full(self.n_robots, np.nan)

    def reset(self) -> None:
        """Back to rest: zero speed, probe not started."""
        self.speed_mps = np.zeros(self.n_robots)
        self.probe_left_s = np.full(self.n_robots, np.nan)

    def stop(self, which: ArrayLike | None = None) -> None:
        """Command zero to the selected robots (all by default) and re-arm their probe."""
        sel = slice(None) if which is None else np.asarray(which)
        self.speed_mps[sel] = 0.0
        self.probe_left_s[sel] = np.nan

    def step(
        self,
        t_s: float,
        estimate: FlatState,
        reference: FlatReference,
        *,
        tracked: ArrayLike | None = None,
    ) -> ControlOutput:
        """One control update (``controller.step(t, estimate, reference)``).

        ``tracked`` (bool, per robot) says which robots the observer has a state for; the others are
        commanded to zero. Returns the applied command with what the observer needs.
        """
        del t_s  # the law is time-invariant; the reference carries the time
        n = self.n_robots
        ok = np.ones(n, dtype=bool) if tracked is None else np.asarray(tracked, dtype=bool)
        lim = self.limits
        dt = self.dt_s
        prev = self.speed_mps
        c = estimate.position_px
        cd = estimate.velocity_px_s

        # start the probe of newly tracked robots
        new = ok & np.isnan(self.probe_left_s)
        self.probe_left_s = np.where(new, self.probe.duration_s, self.probe_left_s)
        probing = ok & (self.probe_left_s > 0)

        vflat = flat_pd(self.gains, estimate, reference)
        accel, turn = flat_input_to_controls(
            self.model, c, cd, prev, vflat, min_speed_mps=lim.min_speed_mps
        )
        # the probe: straight ahead, ramping to the probe speed within the acceleration limit
        probe_accel = (self.probe_speed_mps - prev) / dt
        accel = np.where(probing, probe_accel, accel)
        turn = np.where(probing, 0.0, turn)
        speed, turn, saturated = saturate(
            lim, prev, accel, turn, dt, min_speed_mps=np.where(probing, 0.0, lim.min_speed_mps)
        )
        speed = np.where(ok, speed, 0.0)
        turn = np.where(ok, turn, 0.0)
        saturated = saturated & ok & ~probing
        applied_accel = (speed - prev) / dt
        flat_accel = controls_to_flat_input(
            self.model, c, cd, np.maximum(speed, lim.min_speed_mps), applied_accel, turn
        )
        flat_accel = np.where(ok[..., None], flat_accel, 0.0)
        self.speed_mps = speed
        self.probe_left_s = np.where(ok, self.probe_left_s - dt, self.probe_left_s)
        return ControlOutput(Command(speed, turn), flat_accel, saturated, probing)
