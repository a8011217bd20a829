"""How a loop is configured: the robots, their controllers, the observer.

Plain frozen values, built by the simulator from a scenario and by the live system from its config;
the loop never reads a file.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from typing import Literal

from pixelpath.control.base import ProbeConfig
from pixelpath.control.gains import Gains, RobotLimits
from pixelpath.errors import ConfigError
from pixelpath.estimation.ekf import EkfParams
from pixelpath.records import RobotId
from pixelpath.runtime.tasks import Task

__all__ = ["ControllerKind", "ControllerSpec", "ObserverKind", "ObserverSpec", "RobotSpec"]

ControllerKind = Literal["flatness", "pure_pursuit", "stanley", "rear_wheel", "lqr"]
CONTROLLER_KINDS: tuple[ControllerKind, ...] = (
    "flatness",
    "pure_pursuit",
    "stanley",
    "rear_wheel",
    "lqr",
)
ObserverKind = Literal["kalman", "ekf"]
OBSERVER_KINDS: tuple[ObserverKind, ...] = ("kalman", "ekf")
#: The observer a loop runs unless told otherwise (docs/scenario.md, ``[observer] kind``).
DEFAULT_OBSERVER: ObserverKind = "ekf"


@dataclass(frozen=True, slots=True)
class ControllerSpec:
    """Which controller drives a robot, and its parameters (``docs/scenario.md``, ``[controller]``).

    Robots whose specs (and limits) are equal share one batched flatness controller.
    """

    kind: ControllerKind = "flatness"
    natural_freq_radps: float = 1.5
    damping: float = 1.0
    probe: ProbeConfig = field(default_factory=ProbeConfig)
    lookahead_px: float = 15.0
    cross_track_gain: float = 4.0
    heading_gain_radps: float = 16.0
    softening_px_s: float = 5.0
    rear_heading_gain_per_px: float = 0.07
    rear_cross_gain_per_px2: float = 1e-3
    lqr_cross_weight_per_px2: float = 1e-3
    lqr_heading_weight: float = 0.1
    saturation: str = "curvature"  # flatness only: "project" | "curvature" (docs/math.md §12)
    design: str = "continuous"  # flatness only: "sampled" | "continuous" (docs/math.md §12)

    def __post_init__(self) -> None:
        if self.kind not in CONTROLLER_KINDS:
            raise ConfigError(
                f"controller.kind: must be one of {', '.join(CONTROLLER_KINDS)}, got {self.kind!r}"
            )
        if self.design not in ("sampled", "continuous"):
            raise ConfigError(
                f"controller.design: must be one of sampled, continuous, got {self.design!r:.40}"
            )
        if self.saturation not in ("project", "curvature"):
            raise ConfigError(
                "controller.saturation: must be one of project, curvature, got "
                f"{self.saturation!r:.40}"
            )

    @property
    def gains(self) -> Gains:
        return Gains.from_natural_frequency(self.natural_freq_radps, self.damping)


@dataclass(frozen=True, slots=True)
class ObserverSpec:
    """The observer: its kind, its noise model and the latency (``docs/scenario.md``, ``[observer]``).

    Attributes
    ----------
    accel_noise_px_s2 : float
        ``kalman``: process noise of the double integrator per image axis [px/s²].
    meas_noise_px : float
        Detection noise [px] (standard deviation per axis).
    latency_s : float
        Time from capture to arrival of a measurement [s].
    kind : {"kalman", "ekf"}
        ``kalman``: the linear observer of the flat state (:class:`ImageObserver`, docs/math.md §4);
        ``ekf``: the extended Kalman filter of the unicycle with the actuator's speed scale and turn
        bias (:class:`EkfObserver`, §11), which also corrects the commands.
    ekf : EkfParams
        The EKF's noise model (its ``meas_noise_px`` is replaced by ``meas_noise_px`` above).
    """

    accel_noise_px_s2: float = 10.0
    meas_noise_px: float = 0.5
    latency_s: float = 0.0
    kind: ObserverKind = DEFAULT_OBSERVER
    ekf: EkfParams = field(default_factory=EkfParams)

    def __post_init__(self) -> None:
        if not (math.isfinite(self.latency_s) and 0.0 <= self.latency_s < 1.0):
            raise ConfigError(f"observer: latency_s must be in [0, 1) s, got {self.latency_s!r}")
        if self.kind not in OBSERVER_KINDS:
            raise ConfigError(
                f"observer.kind: must be one of {', '.join(OBSERVER_KINDS)}, got {self.kind!r}"
            )

    def ekf_params(self) -> EkfParams:
        """The EKF's noise model with this spec's measurement noise."""
        return replace(self.ekf, meas_noise_px=self.meas_noise_px)


@dataclass(frozen=True, slots=True)
class RobotSpec:
    """One robot of the loop.

    Attributes
    ----------
    name : int or str
        Its identity in measurements, commands and events (the sim and live configs use the
        robot's name; the tracker maps marker ids to it).
    limits : RobotLimits
    controller : ControllerSpec
    task : Task or None
        What it does from the start; None: hold still until a task arrives.
    """

    name: RobotId
    limits: RobotLimits = field(default_factory=RobotLimits)
    controller: ControllerSpec = field(default_factory=ControllerSpec)
    task: Task | None = None
