"""What every controller shares: the integrated speed state, the start-up probe, stopping and braking."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike

from pixelpath._types import BoolArray, FloatArray
from pixelpath.control.gains import MAX_SPEED_MPS, RobotLimits, check_range
from pixelpath.errors import ConfigError
from pixelpath.flatness.maps import controls_to_flat_input
from pixelpath.geometry.image_model import ImageModel
from pixelpath.records import Command, FlatReference, FlatState

__all__ = ["ControlOutput", "ControllerBase", "ProbeConfig"]


#: Longest accepted start-up probe [s].
MAX_PROBE_S = 60.0
#: Longest accepted control period [s].
MAX_DT_S = 10.0


@dataclass(frozen=True, slots=True)
class ProbeConfig:
    """Start-up from rest: drive straight at ``speed_mps`` for ``duration_s`` before tracking."""

    speed_mps: float = 0.1
    duration_s: float = 1.0

    def __post_init__(self) -> None:
        """``speed_mps`` in ``(0, 20]`` m/s, ``duration_s`` in ``[0, 60]`` s."""
        speed = check_range("controller.probe_speed_mps", self.speed_mps, MAX_SPEED_MPS)
        try:
            duration = float(self.duration_s)
        except (TypeError, ValueError):
            duration = math.nan
        if not 0.0 <= duration <= MAX_PROBE_S:
            raise ConfigError(
                f"controller.probe_duration_s: must be in [0, {MAX_PROBE_S:g}] s, got "
                f"{self.duration_s!r:.40}"
            )
        object.__setattr__(self, "speed_mps", speed)
        object.__setattr__(self, "duration_s", duration)


@dataclass(frozen=True, slots=True)
class ControlOutput:
    """What one update produced, for logging and for the observer's prediction.

    command : the held command; flat_accel_px_s2 (..., 2): the image acceleration the applied command
    implies (fed to the observer); saturated (...): a limit was active; probing (...): in the probe;
    invalid (...): the robot was tracked but its estimate or reference was unusable (NaN, inf,
    absurdly large, beyond the horizon), so it is braking and its probe is re-armed.
    """

    command: Command
    flat_accel_px_s2: FloatArray
    saturated: BoolArray
    probing: BoolArray
    invalid: BoolArray = None  # type: ignore[assignment]  # None: no robot invalid (filled in)

    def __post_init__(self) -> None:
        if self.invalid is None:
            object.__setattr__(self, "invalid", np.zeros(np.shape(self.saturated), dtype=bool))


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
        if not 0 < dt_s <= MAX_DT_S:
            raise ConfigError(f"controller: dt_s must be in (0, {MAX_DT_S:g}] s, got {dt_s}")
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

    def _rearm(self, invalid: BoolArray, probing: BoolArray) -> BoolArray:
        """Invalid robots start their probe again once their input is usable."""
        self.probe_left_s = np.where(invalid, np.nan, self.probe_left_s)
        return np.asarray(probing & ~invalid)

    def brake(self, estimate: FlatState) -> ControlOutput:
        """The stopping law: straight ahead, decelerating at the acceleration limit to zero.

        Works whatever the estimate (a NaN or infinite estimate gives a zero flat input and
        ``invalid`` set); the speed state is finite afterwards even if it was not.
        """
        lim, dt = self.limits, self.dt_s
        prev = np.clip(np.nan_to_num(self.speed_mps, nan=0.0), 0.0, lim.max_speed_mps)
        speed = np.maximum(prev - lim.max_accel_mps2 * dt, 0.0)
        turn = np.zeros_like(speed)
        with np.errstate(all="ignore"):
            flat_accel = controls_to_flat_input(
                self.model,
                estimate.position_px,
                estimate.velocity_px_s,
                np.maximum(prev, lim.min_speed_mps),
                (speed - prev) / dt,
                turn,
            )
        finite = np.all(np.isfinite(flat_accel), axis=-1)
        flat_accel = np.where(finite[..., None], flat_accel, 0.0)
        self.speed_mps = speed
        none = np.zeros(self.n_robots, dtype=bool)
        return ControlOutput(Command(speed, turn), flat_accel, none, none, np.asarray(~finite))
