"""The scenario file's schema: strict pydantic models, one per TOML table (``docs/scenario.md``).

Unknown keys are errors, NaN and infinity are errors, and scalars are strict (no silent conversion).
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Annotated, Literal

import numpy as np
from pydantic import (
    BaseModel,
    ConfigDict,
    Field,
    Strict,
    field_validator,
    model_validator,
)

if TYPE_CHECKING:
    from pixelpath.control.safety import SafetyConfig as FilterSettings

__all__ = [
    "ACTUATOR_PRESETS",
    "ARUCO_DICTIONARIES",
    "CONTROLLER_KINDS",
    "MIN_MARKER_PX",
    "CalibrationConfig",
    "CameraConfig",
    "CameraMotionConfig",
    "CircleConfig",
    "ControllerConfig",
    "EllipseConfig",
    "Figure8Config",
    "HandoffConfig",
    "LandmarkConfig",
    "MarkersConfig",
    "NetworkCameraConfig",
    "ObserverConfig",
    "ObstacleConfig",
    "ReferenceConfig",
    "RobotConfig",
    "RunConfig",
    "SafetyFilterConfig",
    "ScenarioConfig",
    "SensingConfig",
    "WaypointsConfig",
]

# Scalars are strict: TOML's types are already right, so a string, a boolean where a number belongs,
# or a float where an integer belongs is the user's mistake, not something to convert silently.
SFloat = Annotated[float, Strict()]
SInt = Annotated[int, Strict()]
SBool = Annotated[bool, Strict()]
SStr = Annotated[str, Strict()]


class _Strict(BaseModel):
    model_config = ConfigDict(extra="forbid", allow_inf_nan=False, frozen=True)


Pair = tuple[SFloat, SFloat]

# Physical bounds (issue 9): generous, but a value such as 1e308 or 1e-300 is refused with the field
# named instead of driving a command non-finite later. docs/scenario.md lists them.
MAX_PX = 1e6  # |image coordinate| and image lengths [px]
MAX_M = 1e4  # |ground coordinate| [m]
MAX_DEG = 3600.0  # |angle| [deg]
PxCoord = Annotated[SFloat, Field(ge=-MAX_PX, le=MAX_PX)]
PxPair = tuple[PxCoord, PxCoord]
MCoord = Annotated[SFloat, Field(ge=-MAX_M, le=MAX_M)]
MPair = tuple[MCoord, MCoord]
Angle = Annotated[SFloat, Field(ge=-MAX_DEG, le=MAX_DEG)]
PxLength = Annotated[SFloat, Field(gt=0, le=MAX_PX)]


class CameraMotionConfig(_Strict):
    """``[camera.motion]``: the camera sways about its optical centre (see ``docs/vision.md``)."""

    kind: Literal["sway"] = "sway"
    sway_amplitude_deg: SFloat = Field(2.0, ge=0, le=20)
    roll_amplitude_deg: SFloat = Field(0.0, ge=0, le=20)
    period_s: SFloat = Field(8.0, ge=0.1, le=3600)
    drift_mps: SFloat = Field(0.0, ge=0, le=1)
    drift_heading_deg: Angle = 0.0


class CameraConfig(_Strict):
    width_px: SInt = Field(1280, gt=0, le=16384)
    height_px: SInt = Field(720, gt=0, le=16384)
    focal_px: SFloat = Field(1000.0, ge=1, le=1e6)
    height_m: SFloat = Field(3.0, ge=1e-3, le=MAX_M)
    tilt_deg: SFloat = Field(20.0, gt=-89, lt=89)
    yaw_deg: Angle = 0.0
    roll_deg: Angle = 0.0
    ground_to_image: list[list[Annotated[SFloat, Field(ge=-1e12, le=1e12)]]] | None = None
    motion: CameraMotionConfig | None = None

    @model_validator(mode="after")
    def _one_camera(self) -> CameraConfig:
        physical = {
            "focal_px",
            "height_m",
            "tilt_deg",
            "yaw_deg",
            "roll_deg",
        } & self.model_fields_set
        if self.ground_to_image is not None:
            if physical:
                raise ValueError(
                    "give either ground_to_image or the physical camera "
                    f"({', '.join(sorted(physical))}), not both"
                )
            g = self.ground_to_image
            if len(g) != 3 or any(len(row) != 3 for row in g):
                raise ValueError("ground_to_image: must be a 3x3 matrix [[..], [..], [..]]")
        return self


# --- the camera network ([[cameras]], [handoff]; docs/scenario.md, docs/math.md §9)
CameraName = Annotated[SStr, Field(min_length=1, max_length=64)]


class NetworkCameraConfig(CameraConfig):
    """``[[cameras]]``: one camera of a network, with the ``[camera]`` keys, a name and a pose."""

    name: CameraName
    origin_m: MPair = (0.0, 0.0)


class HandoffConfig(_Strict):
    """``[handoff]``: when a robot moves to another camera (``HandoffRule``, docs/math.md §9)."""

    handoff_margin_px: SFloat = Field(120.0, gt=0, le=MAX_PX)
    hysteresis_px: SFloat = Field(60.0, gt=0, le=MAX_PX)
    max_error_px: SFloat = Field(5.0, gt=0, le=MAX_PX)


#: The simulated actuator presets (``[robot] actuator``; docs/scenario.md): speed-scale error,
#: turn bias [rad/s], per-frame speed noise (fraction), per-frame turn noise [rad/s], lag [s].
ACTUATOR_PRESETS: dict[str, tuple[float, float, float, float, float]] = {
    "ideal": (0.0, 0.0, 0.0, 0.0, 0.0),
    "realistic": (0.03, 0.03, 0.02, 0.05, 0.05),
}


class RobotConfig(_Strict):
    camera: CameraName | None = None  # with [[cameras]]: the image of start_px, the home camera
    start_px: PxPair | None = None
    start_m: MPair | None = None
    heading_deg: Angle = 90.0
    max_speed_mps: SFloat = Field(0.5, ge=1e-3, le=20)
    max_turn_radps: SFloat = Field(2.0, ge=1e-3, le=100)
    max_accel_mps2: SFloat = Field(1.0, ge=1e-3, le=100)
    # the simulated actuator (docs/scenario.md): a preset, each value overridable
    actuator: Literal["ideal", "realistic"] = "ideal"
    speed_scale_error: SFloat | None = Field(None, ge=-0.5, le=0.5)
    turn_bias_radps: SFloat | None = Field(None, ge=-1, le=1)
    speed_noise: SFloat | None = Field(None, ge=0, le=0.5)
    turn_noise_radps: SFloat | None = Field(None, ge=0, le=10)
    lag_s: SFloat | None = Field(None, ge=0, le=10)

    def actuator_values(self) -> tuple[float, float, float, float, float]:
        """``(speed_scale_error, turn_bias_radps, speed_noise, turn_noise_radps, lag_s)``."""
        preset = ACTUATOR_PRESETS[self.actuator]
        given = (
            self.speed_scale_error,
            self.turn_bias_radps,
            self.speed_noise,
            self.turn_noise_radps,
            self.lag_s,
        )
        return tuple(p if g is None else g for p, g in zip(preset, given, strict=True))  # type: ignore[return-value]

    @model_validator(mode="after")
    def _one_start(self) -> RobotConfig:
        if self.start_px is not None and self.start_m is not None:
            raise ValueError("give exactly one of start_px and start_m, not both")
        return self


class _ReferenceBase(_Strict):
    center_px: PxPair | None = None
    rotation_deg: Angle = 0.0
    phase_deg: Angle = 0.0
    period_s: SFloat = Field(30.0, ge=0.1, le=86400)
    clockwise: SBool = False


class CircleConfig(_ReferenceBase):
    kind: Literal["circle"]
    radius_px: PxLength = 150.0


class EllipseConfig(_ReferenceBase):
    kind: Literal["ellipse"]
    semi_axes_px: tuple[PxLength, PxLength] = (
        200.0,
        120.0,
    )


class Figure8Config(_ReferenceBase):
    kind: Literal["figure8"]
    size_px: tuple[PxLength, PxLength] = (400.0, 200.0)


class WaypointsConfig(_Strict):
    kind: Literal["waypoints"]
    waypoints_px: list[PxPair] = Field(min_length=2, max_length=10_000)
    # the desired cruise; the speed drops below it where the limits need (docs/paths.md), and
    # "max" runs as fast as they allow
    speed_px_s: float | Literal["max"] = 30.0
    end: Literal["midpoint", "linear", "tangent", "min_energy"] = "midpoint"
    timing: Literal["arc_length", "parameter"] = "arc_length"
    arrive_px: SFloat = Field(3.0, gt=0, le=1e4)
    decel_px_s2: SFloat = Field(20.0, ge=0.01, le=1e7)
    # with [[cameras]]: the camera whose image the waypoints are in (one, or one per waypoint)
    camera: CameraName | list[CameraName] | None = None

    @field_validator("speed_px_s", mode="before")
    @classmethod
    def _speed(cls, value: object) -> object:
        if value == "max":
            return value
        if isinstance(value, bool) or not isinstance(value, int | float):
            raise ValueError(f'must be a number or "max", got {value!r:.40}')
        if not value >= 0.01:
            raise ValueError(f"must be >= 0.01, got {value!r}")
        if not value <= 1e5:
            raise ValueError(f"must be <= 1e+05, got {value!r}")
        return float(value)

    @model_validator(mode="after")
    def _max_needs_arc_length(self) -> WaypointsConfig:
        if self.speed_px_s == "max" and self.timing != "arc_length":
            raise ValueError('speed_px_s = "max" needs timing = "arc_length"')
        return self


ReferenceConfig = Annotated[
    CircleConfig | EllipseConfig | Figure8Config | WaypointsConfig, Field(discriminator="kind")
]


class ObstacleConfig(_Strict):
    name: SStr | None = Field(None, max_length=64)
    rect_px: tuple[PxCoord, PxCoord, PxCoord, PxCoord] | None = None
    polygon_px: list[PxPair] | None = Field(None, min_length=3, max_length=1000)

    @model_validator(mode="after")
    def _one_shape(self) -> ObstacleConfig:
        if (self.rect_px is None) == (self.polygon_px is None):
            raise ValueError("give exactly one of rect_px = [u0, v0, u1, v1] and polygon_px")
        if self.rect_px is not None:
            u0, v0, u1, v1 = self.rect_px
            if not (u1 > u0 and v1 > v0):
                raise ValueError(f"rect_px: need u1 > u0 and v1 > v0, got {list(self.rect_px)}")
        return self

    def polygon(self) -> np.ndarray:
        if self.rect_px is not None:
            u0, v0, u1, v1 = self.rect_px
            return np.array([[u0, v0], [u1, v0], [u1, v1], [u0, v1]], dtype=np.float64)
        return np.array(self.polygon_px, dtype=np.float64)


CONTROLLER_KINDS = ("flatness", "pure_pursuit", "stanley", "rear_wheel", "lqr")


class ControllerConfig(_Strict):
    kind: Literal["flatness", "pure_pursuit", "stanley", "rear_wheel", "lqr"] = "flatness"
    natural_freq_radps: SFloat = Field(1.5, gt=0, le=100)
    damping: SFloat = Field(1.0, gt=0, le=10)
    min_speed_mps: SFloat = Field(0.02, ge=1e-4, le=20)
    probe_speed_mps: SFloat = Field(0.1, gt=0, le=20)
    probe_duration_s: SFloat = Field(1.0, ge=0, le=60)
    # baselines (see docs/baselines.md)
    lookahead_px: SFloat = Field(15.0, gt=0, le=1e4)
    cross_track_gain: SFloat = Field(4.0, gt=0, le=1e3)
    heading_gain_radps: SFloat = Field(16.0, gt=0, le=1e3)
    softening_px_s: SFloat = Field(5.0, gt=0, le=1e5)
    rear_heading_gain_per_px: SFloat = Field(0.07, gt=0, le=1e3)
    rear_cross_gain_per_px2: SFloat = Field(1e-3, gt=0, le=1e3)
    lqr_cross_weight_per_px2: SFloat = Field(1e-3, gt=0, le=1e6)
    lqr_heading_weight: SFloat = Field(0.1, gt=0, le=1e6)
    # flatness: how the limits act (docs/math.md §12)
    saturation: Literal["project", "curvature"] = "curvature"
    design: Literal["sampled", "continuous"] = "continuous"


class ObserverConfig(_Strict):
    """``[observer]``: which observer, and its noise model (``docs/scenario.md``)."""

    kind: Literal["kalman", "ekf"] = "ekf"
    accel_noise_px_s2: SFloat = Field(10.0, gt=0, le=1e8)
    min_noise_px: SFloat = Field(0.1, gt=0, le=100)
    # the EKF's (pixelpath.estimation.ekf.EkfParams); None: from the robots' actuator keys
    heading_noise_rad: SFloat = Field(0.05, gt=0, le=10)
    speed_noise: SFloat | None = Field(None, ge=0, le=1)
    turn_noise_radps: SFloat | None = Field(None, ge=0, le=100)
    position_noise_px: SFloat = Field(0.01, ge=0, le=1e4)
    scale_walk_per_sqrt_s: SFloat = Field(0.0002, ge=0, le=10)
    bias_walk_radps_per_sqrt_s: SFloat = Field(0.0002, ge=0, le=10)
    scale_sigma: SFloat = Field(0.1, gt=0, le=1)
    bias_sigma_radps: SFloat = Field(0.1, gt=0, le=10)
    lag_s: SFloat | None = Field(None, ge=0, le=10)  # None: the robots' own actuator lag
    gate_chi2: SFloat = Field(25.0, ge=1, le=1e6)
    align_px: SFloat = Field(8.0, gt=0, le=1e4)
    lead_periods: SFloat = Field(0.5, ge=0, le=2)


class SensingConfig(_Strict):
    rate_hz: SFloat = Field(30.0, ge=1, le=1000)
    noise_px: SFloat = Field(0.5, ge=0, le=100)
    latency_s: SFloat = Field(0.0, ge=0, lt=1.0)
    dropout: SFloat = Field(0.0, ge=0, le=1)
    lost_after_s: SFloat = Field(0.2, gt=0, le=3600)
    # vision in the loop (docs/vision.md)
    mode: Literal["analytic", "rendered"] = "analytic"
    stabilize: SBool | None = None  # None: on exactly when the camera moves
    blur_px: SFloat = Field(0.6, ge=0, le=10)
    image_noise_grey: SFloat = Field(2.0, ge=0, le=50)
    jpeg_quality: SInt = Field(90, ge=1, le=100)


#: OpenCV's predefined ArUco dictionaries: name -> (number of ids, bits per side).
ARUCO_DICTIONARIES: dict[str, tuple[int, int]] = {
    **{f"DICT_{b}X{b}_{n}": (n, b) for b in (4, 5, 6, 7) for n in (50, 100, 250, 1000)},
    "DICT_ARUCO_ORIGINAL": (1024, 5),
    "DICT_APRILTAG_16h5": (30, 4),
    "DICT_APRILTAG_25h9": (35, 5),
    "DICT_APRILTAG_36h10": (2320, 6),
    "DICT_APRILTAG_36h11": (587, 6),
    "DICT_ARUCO_MIP_36h12": (250, 6),
}

#: Smallest side a marker may have in the image for the detector to find it reliably [px].
MIN_MARKER_PX = 12.0


class MarkersConfig(_Strict):
    """``[markers]``: the robot's ArUco marker, on a top plate ``height_m`` above the floor."""

    id: SInt = Field(0, ge=0, le=100_000)
    size_m: SFloat = Field(0.08, gt=0, le=10)
    height_m: SFloat = Field(0.05, ge=0, le=10)
    body_radius_m: SFloat = Field(0.1, gt=0, le=10)
    dictionary: SStr = "DICT_5X5_50"  # pixelpath.vision.detect.DEFAULT_DICTIONARY

    @field_validator("dictionary")
    @classmethod
    def _known_dictionary(cls, value: str) -> str:
        if value not in ARUCO_DICTIONARIES:
            raise ValueError(f"must be one of {', '.join(ARUCO_DICTIONARIES)}, got {value!r}")
        return value


class DetectorOptionsConfig(_Strict):
    """``[detector]``: the marker detector of rendered sensing (``docs/vision.md``).

    The dictionary is ``markers.dictionary``; only the robots' and the landmarks' ids are allowed
    (every other id is dropped and counted). ``windowed`` detects in windows around the tracked
    markers, with a full-frame pass every ``full_every`` frames and whenever one of them is lost;
    by default on for a fixed camera and off for a moving one (there every landmark moves in the
    frame, and full frames stabilise a little better).
    """

    refine: Literal["subpix", "none", "contour", "apriltag"] = "subpix"
    refine_window_px: SInt = Field(5, ge=1, le=64)
    adaptive_window_min_px: SInt = Field(3, ge=3, le=255)
    adaptive_window_max_px: SInt = Field(23, ge=3, le=255)
    adaptive_window_step_px: SInt = Field(10, ge=1, le=255)
    min_marker_perimeter_rate: SFloat = Field(0.03, gt=0, le=4)
    max_marker_perimeter_rate: SFloat = Field(4.0, gt=0, le=8)
    error_correction_rate: SFloat = Field(0.6, ge=0, le=1)
    windowed: SBool | None = None
    full_every: SInt = Field(10, ge=1, le=1000)


class LandmarkConfig(_Strict):
    """``[[landmarks]]``: a fixed ArUco marker lying on the floor, for stabilisation."""

    id: SInt = Field(ge=0, le=100_000)
    center_m: MPair | None = None
    center_px: PxPair | None = None
    size_m: SFloat = Field(0.12, gt=0, le=10)
    yaw_deg: Angle = 0.0

    @model_validator(mode="after")
    def _one_center(self) -> LandmarkConfig:
        if (self.center_m is None) == (self.center_px is None):
            raise ValueError("give exactly one of center_m and center_px")
        return self


class RunConfig(_Strict):
    duration_s: SFloat = Field(60.0, gt=0, le=3600)
    seed: SInt = Field(0, ge=0, le=2**63 - 1)


class CalibrationConfig(_Strict):
    source: Literal["exact", "motion", "file"] = "exact"
    path: SStr | None = Field(None, max_length=4096)
    duration_s: SFloat = Field(30.0, gt=0, le=600)
    speed_noise: SFloat = Field(0.01, ge=0, lt=0.5)
    free_radius_m: SFloat | None = Field(None, gt=0, le=MAX_M)
    start_px: PxPair | None = None

    @model_validator(mode="after")
    def _path_for_file(self) -> CalibrationConfig:
        if self.source == "file" and self.path is None:
            raise ValueError('source = "file" needs path = "calibration.json"')
        if self.source != "file" and self.path is not None:
            raise ValueError(f'path is only used with source = "file", not {self.source!r}')
        return self


class RobotsEntryConfig(RobotConfig):
    """``[[robots]]``: one of several robots in the view, each with its own marker and task."""

    name: SStr | None = Field(None, min_length=1, max_length=64)
    marker_id: SInt | None = Field(None, ge=0, le=100_000)
    reference: ReferenceConfig


class SafetyFilterConfig(_Strict):
    """``[safety]``: the multi-robot safety filter (``docs/safety.md``; the live config reuses it).

    ``enabled`` None (the default): on with several robots, off with one. ``radius_m`` None: twice
    ``markers.body_radius_m`` plus 5 cm. ``range_m`` None: ``radius_m`` plus both robots' braking
    distance and one period at full speed, plus 0.25 m. ``estimate_margin_px`` None: derived from the
    observer's noise model and the latency (``pixelpath.control.safety.estimate_margin_px``);
    ``estimate_margin_m`` None: the start-up term (``startup_margin_m``) of the largest acceleration.
    """

    enabled: SBool | None = None
    radius_m: SFloat | None = Field(None, gt=0, le=100)
    range_m: SFloat | None = Field(None, gt=0, le=1000)
    barrier_gain_per_s: SFloat = Field(1.0, gt=0, le=1000)
    border_margin_px: SFloat = Field(20.0, ge=0, le=MAX_PX)
    obstacle_margin_m: SFloat = Field(0.15, ge=0, le=100)
    tie_break: Literal["both", "right_hand", "priority", "none"] = "both"
    deadlock_turn_radps: SFloat = Field(2.0, gt=0, le=100)
    deadlock_angle_deg: SFloat = Field(110.0, ge=0, lt=180)
    deadlock_wait_s: SFloat = Field(1.5, gt=0, le=3600)
    deadlock_yield_s: SFloat = Field(2.0, gt=0, le=3600)
    estimate_margin_px: SFloat | None = Field(None, ge=0, le=1000)
    estimate_margin_m: SFloat | None = Field(None, ge=0, le=10)
    margin_sigmas: SFloat = Field(4.0, ge=0, le=100)

    def is_on(self, n_robots: int) -> bool:
        """Whether the filter runs for ``n_robots`` robots."""
        return (n_robots > 1) if self.enabled is None else self.enabled

    def filter_config(
        self,
        *,
        body_radius_m: float,
        max_speeds_mps: list[float],
        max_accels_mps2: list[float],
        dt_s: float,
        accel_noise_px_s2: float,
        meas_noise_px: float,
        latency_s: float,
    ) -> FilterSettings:
        """The filter's ``pixelpath.control.SafetyConfig``, the defaults resolved (ConfigError if bad).

        ``max_speeds_mps``/``max_accels_mps2``: the robots' limits; the rest: the loop's period and
        the observer's noise model (for the estimate margin).
        """
        from pixelpath.control.safety import (  # here: no import cycle
            SafetyConfig,
            estimate_margin_px,
            startup_margin_m,
        )

        radius = self.radius_m if self.radius_m is not None else 2.0 * body_radius_m + 0.05
        reach = max(
            (
                v * v / (2.0 * a) + v * dt_s
                for v, a in zip(max_speeds_mps, max_accels_mps2, strict=True)
            ),
            default=0.0,
        )
        rng = self.range_m if self.range_m is not None else radius + 2.0 * reach + 0.25
        margin = self.estimate_margin_px
        if margin is None:
            margin = estimate_margin_px(
                dt_s, accel_noise_px_s2, meas_noise_px, latency_s, sigmas=self.margin_sigmas
            )
        margin_m = self.estimate_margin_m
        if margin_m is None:
            margin_m = startup_margin_m(max(max_accels_mps2, default=0.0), latency_s, dt_s)
        right = self.tie_break in ("both", "right_hand")
        prio = self.tie_break in ("both", "priority")
        return SafetyConfig(
            radius_m=radius,
            range_m=rng,
            barrier_gain_per_s=self.barrier_gain_per_s,
            border_margin_px=self.border_margin_px,
            obstacle_margin_m=self.obstacle_margin_m,
            deadlock_turn_radps=self.deadlock_turn_radps if right else 0.0,
            deadlock_angle_deg=self.deadlock_angle_deg,
            deadlock_wait_s=self.deadlock_wait_s if prio else 0.0,
            deadlock_yield_s=self.deadlock_yield_s,
            estimate_margin_px=margin,
            estimate_margin_m=margin_m,
        )


class ScenarioConfig(_Strict):
    camera: CameraConfig = CameraConfig()
    robot: RobotConfig = RobotConfig()
    reference: ReferenceConfig | None = None
    robots: list[RobotsEntryConfig] = Field(default_factory=list, max_length=200)
    obstacles: list[ObstacleConfig] = Field(default_factory=list, max_length=1000)
    controller: ControllerConfig = ControllerConfig()
    observer: ObserverConfig = ObserverConfig()
    sensing: SensingConfig = SensingConfig()
    markers: MarkersConfig = MarkersConfig()
    detector: DetectorOptionsConfig = DetectorOptionsConfig()
    landmarks: list[LandmarkConfig] = Field(default_factory=list, max_length=1000)
    calibration: CalibrationConfig = CalibrationConfig()
    run: RunConfig = RunConfig()
    cameras: list[NetworkCameraConfig] = Field(default_factory=list, max_length=16)
    handoff: HandoffConfig | None = None
    safety: SafetyFilterConfig = SafetyFilterConfig()

    @model_validator(mode="after")
    def _one_or_many_robots(self) -> ScenarioConfig:
        if self.robots:
            extra = {"robot", "reference"} & self.model_fields_set
            if extra:
                raise ValueError(
                    f"{', '.join(sorted(extra))}: give [robot] + [reference] for one robot, or "
                    "[[robots]] tables, not both"
                )
        elif self.reference is None:
            raise ValueError(
                "reference: required, but missing (or give [[robots]] tables, each with its own)"
            )
        if self.cameras and "camera" in self.model_fields_set:
            raise ValueError(
                "camera: give [camera] for one camera, or [[cameras]] tables, not both"
            )
        if self.handoff is not None and not self.cameras:
            raise ValueError("handoff: needs a camera network ([[cameras]] tables)")
        return self
