"""What every controller shares: the integrated speed state, the start-up probe, stopping and braking."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from pixelpath.control.gains import RobotLimits
from pixelpath.errors import ConfigError
from pixelpath.flatness.maps import controls_to_flat_input
from pixelpath.geometry.image_model import ImageModel
from pixelpath.records import Command, FlatReference, FlatState

__all__ = ["ControlOutput", "ControllerBase", "ProbeConfig"]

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


class ControllerBase:
    """Speed state (the applied forward speed, integrated), probe timers, ``stop`` and ``brake``."""

    def __init__(
        self,
        model: ImageModel,
        limits: RobotLimits,
        dt_s: float,
        *,
        n_robots: int = 1,
        probe: ProbeConfig | None = None,
    ) -> None:
        if not dt_s > 0:
            raise ConfigError(f"controller: dt_s must be > 0, got {dt_s}")
        self.model = model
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
        """Command zero to the selected robots (all by default) at once and re-arm their probe."""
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
        """One control update: ``controller.step(t, estimate, reference) -> ControlOutput``."""
        raise NotImplementedError

    def _start_probes(self, ok: BoolArray) -> BoolArray:
        new = ok & np.isnan(self.probe_left_s)
        if new.any():
            self.probe_left_s = np.where(new, self.probe.duration_s, self.probe_left_s)
        # half a period of slack: duration_s / dt_s frames exactly, despite rounding
        return np.asarray(ok & (self.probe_left_s > 0.5 * self.dt_s))

    def _tick_probes(self, ok: BoolArray) -> None:
        self.probe_left_s = np.where(ok, self.probe_left_s - self.dt_s, self.probe_left_s)

    def brake(self, estimate: FlatState) -> ControlOutput:
        """The stopping law: straight ahead, decelerating at the acceleration limit to zero."""
        lim, dt = self.limits, self.dt_s
        prev = self.speed_mps
        speed = np.maximum(prev - lim.max_accel_mps2 * dt, 0.0)
        turn = np.zeros_like(speed)
        flat_accel = controls_to_flat_input(
            self.model,
            estimate.position_px,
            estimate.velocity_px_s,
            np.maximum(prev, lim.min_speed_mps),
            (speed - prev) / dt,
            turn,
        )
        self.speed_mps = speed
        none = np.zeros(self.n_robots, dtype=bool)
        return ControlOutput(Command(speed, turn), flat_accel, none, none)
