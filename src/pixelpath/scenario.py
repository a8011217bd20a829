"""Scenario files: TOML, validated strictly, every error naming its field.

A scenario describes one closed-loop run: the camera, the robot, the reference, the controller, the
sensing and the run itself. See ``docs/scenario.md`` for the format. Unknown keys are errors, NaN and
infinity are errors, and every message is one line that names the field (``reference.radius_px: must
be > 0, got -3``).
"""

from __future__ import annotations

import math
import re
import tomllib
from dataclasses import dataclass, replace
from importlib import resources
from pathlib import Path
from typing import Annotated, Any, Literal

import numpy as np
from pydantic import (
    BaseModel,
    ConfigDict,
    Field,
    Strict,
    ValidationError,
    field_validator,
    model_validator,
)

from pixelpath.errors import ConfigError, PathError
from pixelpath.geometry.camera import PinholeCamera, in_image, sees_ground_everywhere
from pixelpath.geometry.homography import Homography
from pixelpath.geometry.image_model import ImageModel
from pixelpath.geometry.polygons import polygon_contains
from pixelpath.path.quadratic import QuadraticPath
from pixelpath.path.references import (
    CircleReference,
    EllipseReference,
    Figure8Reference,
    TimedReference,
)

__all__ = [
    "EXAMPLES",
    "Scenario",
    "ScenarioConfig",
    "load_example",
    "load_scenario",
    "parse_scenario",
]

EXAMPLES = ("circle", "ellipse", "figure8", "waypoints", "demo")


# Scalars are strict: TOML's types are already right, so a string, a boolean where a number belongs,
# or a float where an integer belongs is the user's mistake, not something to convert silently.
SFloat = Annotated[float, Strict()]
SInt = Annotated[int, Strict()]
SBool = Annotated[bool, Strict()]
SStr = Annotated[str, Strict()]


class _Strict(BaseModel):
    model_config = ConfigDict(extra="forbid", allow_inf_nan=False, frozen=True)


Pair = tuple[SFloat, SFloat]


class CameraMotionConfig(_Strict):
    """``[camera.motion]``: the camera sways about its optical centre (see ``docs/vision.md``)."""

    kind: Literal["sway"] = "sway"
    sway_amplitude_deg: SFloat = Field(2.0, ge=0, le=20)
    roll_amplitude_deg: SFloat = Field(0.0, ge=0, le=20)
    period_s: SFloat = Field(8.0, gt=0)
    drift_mps: SFloat = Field(0.0, ge=0, le=1)
    drift_heading_deg: SFloat = 0.0


class CameraConfig(_Strict):
    width_px: SInt = Field(1280, gt=0, le=16384)
    height_px: SInt = Field(720, gt=0, le=16384)
    focal_px: SFloat = Field(1000.0, gt=0)
    height_m: SFloat = Field(3.0, gt=0)
    tilt_deg: SFloat = Field(20.0, gt=-89, lt=89)
    yaw_deg: SFloat = 0.0
    roll_deg: SFloat = 0.0
    ground_to_image: list[list[SFloat]] | None = None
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


class RobotConfig(_Strict):
    start_px: Pair | None = None
    start_m: Pair | None = None
    heading_deg: SFloat = 90.0
    max_speed_mps: SFloat = Field(0.5, gt=0)
    max_turn_radps: SFloat = Field(2.0, gt=0)
    max_accel_mps2: SFloat = Field(1.0, gt=0)

    @model_validator(mode="after")
    def _one_start(self) -> RobotConfig:
        if self.start_px is not None and self.start_m is not None:
            raise ValueError("give exactly one of start_px and start_m, not both")
        return self


class _ReferenceBase(_Strict):
    center_px: Pair | None = None
    rotation_deg: SFloat = 0.0
    phase_deg: SFloat = 0.0
    period_s: SFloat = Field(30.0, gt=0)
    clockwise: SBool = False


class CircleConfig(_ReferenceBase):
    kind: Literal["circle"]
    radius_px: SFloat = Field(150.0, gt=0)


class EllipseConfig(_ReferenceBase):
    kind: Literal["ellipse"]
    semi_axes_px: tuple[Annotated[SFloat, Field(gt=0)], Annotated[SFloat, Field(gt=0)]] = (
        200.0,
        120.0,
    )


class Figure8Config(_ReferenceBase):
    kind: Literal["figure8"]
    size_px: tuple[Annotated[SFloat, Field(gt=0)], Annotated[SFloat, Field(gt=0)]] = (400.0, 200.0)


class WaypointsConfig(_Strict):
    kind: Literal["waypoints"]
    waypoints_px: list[Pair] = Field(min_length=2)
    speed_px_s: SFloat = Field(30.0, gt=0)
    end: Literal["midpoint", "linear", "tangent", "min_energy"] = "midpoint"
    timing: Literal["arc_length", "parameter"] = "arc_length"
    arrive_px: SFloat = Field(3.0, gt=0)
    decel_px_s2: SFloat = Field(20.0, gt=0)


ReferenceConfig = Annotated[
    CircleConfig | EllipseConfig | Figure8Config | WaypointsConfig, Field(discriminator="kind")
]


class ObstacleConfig(_Strict):
    name: SStr | None = None
    rect_px: tuple[SFloat, SFloat, SFloat, SFloat] | None = None
    polygon_px: list[Pair] | None = Field(None, min_length=3)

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


CONTROLLER_KINDS = ("flatness", "pure_pursuit", "stanley")


class ControllerConfig(_Strict):
    kind: Literal["flatness", "pure_pursuit", "stanley"] = "flatness"
    natural_freq_radps: SFloat = Field(1.5, gt=0)
    damping: SFloat = Field(1.0, gt=0)
    min_speed_mps: SFloat = Field(0.02, gt=0)
    probe_speed_mps: SFloat = Field(0.1, gt=0)
    probe_duration_s: SFloat = Field(1.0, ge=0)
    # baselines (see docs/baselines.md)
    lookahead_px: SFloat = Field(15.0, gt=0)
    cross_track_gain: SFloat = Field(4.0, gt=0)
    heading_gain_radps: SFloat = Field(16.0, gt=0)
    softening_px_s: SFloat = Field(5.0, gt=0)


class ObserverConfig(_Strict):
    accel_noise_px_s2: SFloat = Field(10.0, gt=0)
    min_noise_px: SFloat = Field(0.1, gt=0)


class SensingConfig(_Strict):
    rate_hz: SFloat = Field(30.0, gt=0, le=1000)
    noise_px: SFloat = Field(0.5, ge=0)
    latency_s: SFloat = Field(0.0, ge=0, lt=1.0)
    dropout: SFloat = Field(0.0, ge=0, le=1)
    lost_after_s: SFloat = Field(0.2, gt=0)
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

    id: SInt = Field(0, ge=0)
    size_m: SFloat = Field(0.08, gt=0)
    height_m: SFloat = Field(0.05, ge=0)
    body_radius_m: SFloat = Field(0.1, gt=0)
    dictionary: SStr = "DICT_4X4_50"

    @field_validator("dictionary")
    @classmethod
    def _known_dictionary(cls, value: str) -> str:
        if value not in ARUCO_DICTIONARIES:
            raise ValueError(f"must be one of {', '.join(ARUCO_DICTIONARIES)}, got {value!r}")
        return value


class LandmarkConfig(_Strict):
    """``[[landmarks]]``: a fixed ArUco marker lying on the floor, for stabilisation."""

    id: SInt = Field(ge=0)
    center_m: Pair | None = None
    center_px: Pair | None = None
    size_m: SFloat = Field(0.12, gt=0)
    yaw_deg: SFloat = 0.0

    @model_validator(mode="after")
    def _one_center(self) -> LandmarkConfig:
        if (self.center_m is None) == (self.center_px is None):
            raise ValueError("give exactly one of center_m and center_px")
        return self


class RunConfig(_Strict):
    duration_s: SFloat = Field(60.0, gt=0, le=3600)
    seed: SInt = Field(0, ge=0)


class CalibrationConfig(_Strict):
    source: Literal["exact", "motion", "file"] = "exact"
    path: SStr | None = None
    duration_s: SFloat = Field(30.0, gt=0, le=600)
    speed_noise: SFloat = Field(0.01, ge=0, lt=0.5)
    free_radius_m: SFloat | None = Field(None, gt=0)
    start_px: Pair | None = None

    @model_validator(mode="after")
    def _path_for_file(self) -> CalibrationConfig:
        if self.source == "file" and self.path is None:
            raise ValueError('source = "file" needs path = "calibration.json"')
        if self.source != "file" and self.path is not None:
            raise ValueError(f'path is only used with source = "file", not {self.source!r}')
        return self


class ScenarioConfig(_Strict):
    camera: CameraConfig = CameraConfig()
    robot: RobotConfig = RobotConfig()
    reference: ReferenceConfig
    obstacles: list[ObstacleConfig] = []
    controller: ControllerConfig = ControllerConfig()
    observer: ObserverConfig = ObserverConfig()
    sensing: SensingConfig = SensingConfig()
    markers: MarkersConfig = MarkersConfig()
    landmarks: list[LandmarkConfig] = []
    calibration: CalibrationConfig = CalibrationConfig()
    run: RunConfig = RunConfig()


# ---------------------------------------------------------------------- error messages
_KINDS = {"circle", "ellipse", "figure8", "waypoints"}


def _field_name(loc: tuple[Any, ...]) -> str:
    parts: list[str] = []
    for i, item in enumerate(loc):
        if i == 1 and loc[0] == "reference" and isinstance(item, str) and item in _KINDS:
            continue  # the discriminated union's tag
        if isinstance(item, int):
            parts[-1:] = [f"{parts[-1]}[{item}]"] if parts else [f"[{item}]"]
        else:
            parts.append(str(item))
    return ".".join(parts) if parts else "scenario"


def _describe(err: Any) -> str:
    kind = err["type"]
    ctx = err.get("ctx", {})
    got = err.get("input")
    bounds = {
        "greater_than": ">",
        "greater_than_equal": ">=",
        "less_than": "<",
        "less_than_equal": "<=",
    }
    if kind in bounds:
        (limit,) = ctx.values()
        return f"must be {bounds[kind]} {limit:g}, got {got!r}"
    if kind == "finite_number":
        return f"must be a finite number, got {got!r}"
    if kind == "extra_forbidden":
        return "unknown key"
    if kind == "missing":
        return "required, but missing"
    if kind == "union_tag_invalid":
        return f"must be one of {ctx.get('expected_tags')}, got {ctx.get('tag')!r}"
    if kind == "union_tag_not_found":
        return "missing 'kind' (one of circle, ellipse, figure8, waypoints)"
    if kind in {"float_type", "float_parsing", "int_type", "int_parsing", "int_from_float"}:
        what = "an integer" if kind.startswith("int") else "a number"
        return f"must be {what}, got {got!r}"
    if kind in {"bool_type", "bool_parsing"}:
        return f"must be true or false, got {got!r}"
    if kind in {"string_type"}:
        return f"must be a string, got {got!r}"
    if kind == "literal_error":
        return f"must be one of {ctx.get('expected')}, got {got!r}"
    if kind in {"tuple_type", "list_type"}:
        return f"must be a list, got {got!r}"
    if kind == "too_short":
        return f"must have at least {ctx.get('min_length')} items, got {got!r}"
    if kind == "too_long":
        return f"must have at most {ctx.get('max_length')} items, got {got!r}"
    if kind in {"model_type", "dict_type", "model_attributes_type"}:
        return f"must be a table, got {got!r}"
    msg = str(err["msg"])
    return msg.removeprefix("Value error, ")


def _config_error(exc: ValidationError, source: str) -> ConfigError:
    errors = exc.errors()
    first = errors[0]
    more = f" (and {len(errors) - 1} more)" if len(errors) > 1 else ""
    return ConfigError(f"{source}: {_field_name(tuple(first['loc']))}: {_describe(first)}{more}")


# ---------------------------------------------------------------------- resolved scenario
@dataclass(frozen=True, slots=True)
class LandmarkSpec:
    """A resolved landmark: marker id, centre on the floor [m], side [m], yaw [rad] (ground frame)."""

    marker_id: int
    center_m: tuple[float, float]
    size_m: float
    yaw_rad: float

    def corners_m(self) -> np.ndarray:
        """Corners TL, TR, BR, BL on the floor [m], shape (4, 2) (as the renderer draws them)."""
        fwd = np.array([math.cos(self.yaw_rad), math.sin(self.yaw_rad)])
        right = np.array([math.sin(self.yaw_rad), -math.cos(self.yaw_rad)])
        ab = np.array([[-1.0, 1.0], [1.0, 1.0], [1.0, -1.0], [-1.0, -1.0]])
        half = 0.5 * self.size_m
        c = np.asarray(self.center_m, dtype=np.float64)
        out: np.ndarray = c + half * (ab[:, 0:1] * right + ab[:, 1:2] * fwd)
        return out


@dataclass(frozen=True, slots=True)
class Scenario:
    """A validated scenario with its derived objects (camera, start pose, reference, image model)."""

    config: ScenarioConfig
    source: str
    ground_to_image: Homography
    camera: PinholeCamera | None
    start_pose: tuple[float, float, float]  # x_m, y_m, heading_rad (true ground frame)
    reference: TimedReference | None
    path: QuadraticPath | None
    obstacles: tuple[np.ndarray, ...]
    # vision in the loop (docs/vision.md)
    landmarks: tuple[LandmarkSpec, ...] = ()
    tracked_height_m: float = 0.0
    tracked_plane_to_image: Homography | None = None
    # a calibration loaded from [calibration] path (source = "file")
    calibration_file: Any = None

    @property
    def is_path(self) -> bool:
        return self.path is not None

    @property
    def tracked_to_image(self) -> Homography:
        """Homography of the plane of the tracked point (x, y in metres) to the reference image.

        The floor (``ground_to_image``) in analytic sensing, where the camera measures the axle
        centre; the marker plane ``z = markers.height_m`` in rendered sensing, where the detector
        measures the marker centre. The image model, the start position, the field of view and the
        error all use this plane.
        """
        if self.tracked_plane_to_image is None:
            return self.ground_to_image
        return self.tracked_plane_to_image

    @property
    def camera_moves(self) -> bool:
        """Whether ``[camera.motion]`` is set."""
        return self.config.camera.motion is not None

    @property
    def stabilizes(self) -> bool:
        """Whether measurements are registered to the reference image through the landmarks."""
        flag = self.config.sensing.stabilize
        return self.camera_moves if flag is None else flag

    @property
    def width_px(self) -> int:
        return self.config.camera.width_px

    @property
    def height_px(self) -> int:
        return self.config.camera.height_px

    @property
    def image_center_px(self) -> tuple[float, float]:
        return ((self.width_px - 1) / 2.0, (self.height_px - 1) / 2.0)

    def exact_image_model(self) -> ImageModel:
        """The limited parameters of the true camera (the "exact calibration").

        Those of the tracked point's plane (:attr:`tracked_to_image`): the floor in analytic
        sensing, the marker plane in rendered sensing.
        """
        return ImageModel.from_ground_to_image(self.tracked_to_image, self.image_center_px)


def _build_reference(cfg: Any, center: tuple[float, float]) -> TimedReference:
    common = {
        "center_px": cfg.center_px if cfg.center_px is not None else center,
        "period_s": cfg.period_s,
        "rotation_deg": cfg.rotation_deg,
        "phase_deg": cfg.phase_deg,
        "clockwise": cfg.clockwise,
    }
    if cfg.kind == "circle":
        return CircleReference(**common, radius_px=cfg.radius_px)
    if cfg.kind == "ellipse":
        return EllipseReference(**common, semi_axes_px=tuple(cfg.semi_axes_px))
    return Figure8Reference(**common, size_px=tuple(cfg.size_px))


def _build_path(
    cfg: WaypointsConfig, robot: RobotConfig, g: Homography, size: tuple[int, int], source: str
) -> QuadraticPath:
    tangent = None
    if cfg.end == "tangent":
        # the robot's start heading, seen in the image (start: start_px, start_m or the image centre)
        if robot.start_m is not None:
            start_m = np.array(robot.start_m, dtype=float)
        else:
            center = ((size[0] - 1) / 2.0, (size[1] - 1) / 2.0)
            start_m = g.inverse.apply(
                np.array(robot.start_px if robot.start_px is not None else center)
            )
        a = math.radians(robot.heading_deg)
        tangent = g.apply(start_m + 1e-3 * np.array([math.cos(a), math.sin(a)])) - g.apply(start_m)
    try:
        path = QuadraticPath.from_waypoints(
            cfg.waypoints_px, end=cfg.end, initial_tangent=tangent, image_size_px=size
        )
    except PathError as exc:
        msg = re.sub(r"^points_px", "waypoints_px", str(exc))
        raise ConfigError(f"{source}: reference.{msg}") from None
    # a path that doubles back has a cusp (|dc/ds| = 0): the robot would have to stop and reverse
    s_grid = np.linspace(0.0, path.s_max, 4001)
    speed = np.linalg.norm(path.tangent(s_grid), axis=-1)
    if speed.min() < 0.05:
        at = path.point(s_grid[int(np.argmin(speed))])
        raise ConfigError(
            f"{source}: reference.waypoints_px: the path doubles back on itself near "
            f"[{at[0]:.0f}, {at[1]:.0f}] px (a cusp); a unicycle cannot follow it without reversing"
        )
    return path


def _min_side_px(plane_to_image: Homography, points_m: np.ndarray, side_m: float) -> float:
    """Smallest image side of a ``side_m`` square at ``points_m`` (N, 2), any orientation [px].

    The shortest image of a small segment of length ``side_m`` is ``side_m`` times the smallest
    singular value of the map's Jacobian there.
    """
    h = plane_to_image.matrix
    q = np.concatenate([points_m, np.ones((len(points_m), 1))], axis=1) @ h.T
    w = q[:, 2:3, None]
    jac = (h[None, :2, :2] * w - q[:, :2, None] * h[None, 2:3, :2]) / w**2
    return float(np.linalg.svd(jac, compute_uv=False)[:, -1].min() * side_m)


def _resolve_vision(
    config: ScenarioConfig,
    camera: PinholeCamera | None,
    floor_to_image: Homography,
    tracked_to_image: Homography,
    track_px: np.ndarray,
    source: str,
) -> tuple[LandmarkSpec, ...]:
    """Check ``[markers]``, ``[[landmarks]]`` and the vision options; resolve the landmarks.

    ``track_px`` (N, 2) are image points the robot's marker is expected to visit (the reference
    and the start).
    """
    from pixelpath.sim.camera_motion import CameraMotion

    sens, mk, cam_cfg = config.sensing, config.markers, config.camera
    w, h = cam_cfg.width_px, cam_cfg.height_px
    rendered = sens.mode == "rendered"
    n_ids, bits = ARUCO_DICTIONARIES[mk.dictionary]
    if mk.id >= n_ids:
        raise ConfigError(
            f"{source}: markers.id: must be < {n_ids} for {mk.dictionary}, got {mk.id}"
        )
    need = (mk.size_m / math.sqrt(2.0) + mk.size_m / (bits + 2)) / 0.9
    if mk.body_radius_m <= need:
        raise ConfigError(
            f"{source}: markers.body_radius_m: must be > {need:.4f} m for a {mk.size_m:g} m "
            f"marker (a quiet zone of one cell inside the plate's rim), got {mk.body_radius_m:g}"
        )
    if camera is not None and mk.height_m >= 0.5 * camera.height_m:
        raise ConfigError(
            f"{source}: markers.height_m: must be < half the camera height "
            f"({0.5 * camera.height_m:g} m), got {mk.height_m:g}"
        )
    if rendered:
        track_m = tracked_to_image.inverse.apply(track_px)
        side = _min_side_px(tracked_to_image, track_m, mk.size_m)
        if side < MIN_MARKER_PX:
            raise ConfigError(
                f"{source}: markers.size_m: the robot's marker is only {side:.1f} px wide in the "
                f"image on parts of the reference; the detector needs >= {MIN_MARKER_PX:g} px, "
                f"so use at least {mk.size_m * MIN_MARKER_PX / side:.3f} m"
            )

    landmarks: list[LandmarkSpec] = []
    seen: dict[int, int] = {}
    for i, lm in enumerate(config.landmarks):
        where = f"{source}: landmarks[{i}]"
        if lm.id == mk.id:
            raise ConfigError(f"{where}.id: {lm.id} is the robot's marker id (markers.id)")
        if lm.id >= n_ids:
            raise ConfigError(f"{where}.id: must be < {n_ids} for {mk.dictionary}, got {lm.id}")
        if lm.id in seen:
            raise ConfigError(f"{where}.id: {lm.id} is already used by landmarks[{seen[lm.id]}]")
        seen[lm.id] = i
        if lm.center_px is not None:
            center = floor_to_image.inverse.apply(np.array(lm.center_px, dtype=np.float64))
        else:
            center = np.array(lm.center_m, dtype=np.float64)
        spec = LandmarkSpec(
            lm.id, (float(center[0]), float(center[1])), lm.size_m, math.radians(lm.yaw_deg)
        )
        corners_px = floor_to_image.apply(spec.corners_m())
        if not np.all(in_image(corners_px, w, h, margin_px=2.0)):
            at = floor_to_image.apply(center)
            raise ConfigError(
                f"{where}: not wholly inside the {w}x{h} reference image "
                f"(centre at [{at[0]:.0f}, {at[1]:.0f}] px)"
            )
        if rendered:
            side = _min_side_px(floor_to_image, center[None], lm.size_m)
            if side < MIN_MARKER_PX:
                raise ConfigError(
                    f"{where}.size_m: only {side:.1f} px wide in the image; the detector needs "
                    f">= {MIN_MARKER_PX:g} px, so use at least "
                    f"{lm.size_m * MIN_MARKER_PX / side:.3f} m"
                )
        landmarks.append(spec)

    stabilizes = sens.stabilize if sens.stabilize is not None else cam_cfg.motion is not None
    if stabilizes:
        why = "camera.motion" if sens.stabilize is None else "sensing.stabilize = true"
        if len(landmarks) < 4:
            raise ConfigError(
                f"{source}: landmarks: stabilisation ({why}) needs at least 4 landmarks, "
                f"got {len(landmarks)}"
            )
        centers_px = floor_to_image.apply(np.array([lm.center_m for lm in landmarks]))
        sv = np.linalg.svd(centers_px - centers_px.mean(axis=0), compute_uv=False)
        if sv[1] < 0.05 * sv[0]:
            raise ConfigError(
                f"{source}: landmarks: their centres lie nearly on one line; spread them around "
                "the work area (e.g. near the image corners)"
            )
    if cam_cfg.motion is not None and stabilizes:
        assert camera is not None
        motion = CameraMotion.from_config(camera, cam_cfg.motion)
        corners_m = np.array([lm.corners_m() for lm in landmarks])
        n_t = int(min(4000, max(50, 24 * config.run.duration_s / cam_cfg.motion.period_s)))
        for t in np.linspace(0.0, config.run.duration_s, n_t):
            px = motion.plane_to_image(float(t)).apply(corners_m)
            n_in = int(np.all(in_image(px, w, h, margin_px=2.0), axis=-1).sum())
            if n_in < 4:
                raise ConfigError(
                    f"{source}: landmarks: only {n_in} of the {len(landmarks)} landmarks stay "
                    f"wholly in view while the camera moves (at t = {t:.1f} s); move them "
                    "towards the image centre or reduce camera.motion"
                )
    return tuple(landmarks)


def _resolve(config: ScenarioConfig, source: str) -> Scenario:
    cam_cfg = config.camera
    w, h = cam_cfg.width_px, cam_cfg.height_px
    camera: PinholeCamera | None = None
    if cam_cfg.ground_to_image is not None:
        try:
            g = Homography(np.array(cam_cfg.ground_to_image))
        except ConfigError as exc:
            raise ConfigError(
                f"{source}: camera.ground_to_image: {exc}".replace("homography: ", "")
            ) from None
        if not sees_ground_everywhere(g, w, h):
            raise ConfigError(
                f"{source}: camera.ground_to_image: the horizon crosses the image "
                "(part of the image does not see the ground)"
            )
    else:
        camera = PinholeCamera(
            w,
            h,
            cam_cfg.focal_px,
            cam_cfg.height_m,
            cam_cfg.tilt_deg,
            cam_cfg.yaw_deg,
            cam_cfg.roll_deg,
        )
        if not camera.sees_ground_everywhere():
            raise ConfigError(
                f"{source}: camera.tilt_deg: the camera does not see the ground in the whole image "
                f"(the top rows look above the horizon at tilt {cam_cfg.tilt_deg:g}°); reduce the tilt"
            )
        g = camera.ground_to_image
    center = ((w - 1) / 2.0, (h - 1) / 2.0)
    floor_to_image = g
    if camera is None:
        if cam_cfg.motion is not None:
            raise ConfigError(
                f"{source}: camera.motion: needs the physical camera (focal_px, height_m, "
                "tilt_deg, ...), not camera.ground_to_image"
            )
        if config.sensing.mode == "rendered":
            raise ConfigError(
                f'{source}: sensing.mode: "rendered" needs the physical camera (focal_px, '
                "height_m, tilt_deg, ...) to draw frames, not camera.ground_to_image"
            )
        if config.sensing.stabilize:
            raise ConfigError(
                f"{source}: sensing.stabilize: needs the physical camera (focal_px, height_m, "
                "tilt_deg, ...), not camera.ground_to_image"
            )
    tracked_height_m = 0.0
    if config.sensing.mode == "rendered":
        assert camera is not None
        # the detector measures the marker centre: from here on g is the marker plane's homography
        tracked_height_m = config.markers.height_m
        g = camera.plane_to_image(tracked_height_m)

    rob = config.robot
    ref_cfg = config.reference
    reference: TimedReference | None = None
    path: QuadraticPath | None = None
    if isinstance(ref_cfg, WaypointsConfig):
        path = _build_path(ref_cfg, rob, g, (w, h), source)
        pts = path.point(np.linspace(0.0, path.s_max, 2001))
    else:
        reference = _build_reference(ref_cfg, center)
        pts = reference.sample()
    if not np.all(in_image(pts, w, h, margin_px=1.0)):
        bad = pts[~in_image(pts, w, h, margin_px=1.0)][0]
        raise ConfigError(
            f"{source}: reference: leaves the {w}x{h} image (e.g. at [{bad[0]:.0f}, {bad[1]:.0f}] px)"
        )
    obstacles = tuple(o.polygon() for o in config.obstacles)
    for i, poly in enumerate(obstacles):
        inside = polygon_contains(poly, pts)
        if inside.any():
            bad = pts[inside][0]
            raise ConfigError(
                f"{source}: obstacles[{i}]: the reference passes through it "
                f"(at [{bad[0]:.0f}, {bad[1]:.0f}] px); move the waypoints around it"
            )
    if config.controller.kind != "flatness" and path is None:
        raise ConfigError(
            f"{source}: controller.kind: {config.controller.kind} follows paths only; "
            'use reference.kind = "waypoints"'
        )

    if rob.start_m is not None:
        start_xy = np.array(rob.start_m, dtype=np.float64)
        start_px = g.apply(start_xy)
        field = "robot.start_m"
    else:
        start_px = np.array(rob.start_px if rob.start_px is not None else center)
        start_xy = g.inverse.apply(start_px)
        field = "robot.start_px"
    if not in_image(start_px, w, h, margin_px=1.0):
        raise ConfigError(
            f"{source}: {field}: the start is outside the {w}x{h} image "
            f"(at [{start_px[0]:.1f}, {start_px[1]:.1f}] px)"
        )
    for i, poly in enumerate(obstacles):
        if polygon_contains(poly, start_px):
            raise ConfigError(f"{source}: {field}: the start is inside obstacles[{i}]")

    ctrl = config.controller
    if ctrl.min_speed_mps >= rob.max_speed_mps:
        raise ConfigError(
            f"{source}: controller.min_speed_mps: must be < robot.max_speed_mps "
            f"({rob.max_speed_mps:g}), got {ctrl.min_speed_mps:g}"
        )
    # feasibility: the reference's ground speed must fit the robot's speed range
    model = ImageModel.from_ground_to_image(g, center)
    if reference is not None:
        ref = reference.at(np.linspace(0.0, reference.period_s, 721))
        speed = np.linalg.norm(model.ground_velocity(ref.position_px, ref.velocity_px_s), axis=-1)
        what, fix_hi, fix_lo = "reference.period_s", "lengthen the period", "shorten the period"
    else:
        assert path is not None and isinstance(ref_cfg, WaypointsConfig)
        s_grid = np.linspace(0.0, path.s_max, 2001)
        tangent = path.unit_tangent(s_grid)
        if ref_cfg.timing == "parameter":
            tangent = path.tangent(s_grid)
        vel = tangent * ref_cfg.speed_px_s
        speed = np.linalg.norm(model.ground_velocity(path.point(s_grid), vel), axis=-1)
        what, fix_hi, fix_lo = "reference.speed_px_s", "lower it", "raise it"
    if speed.max() > rob.max_speed_mps:
        raise ConfigError(
            f"{source}: {what}: the reference needs up to {speed.max():.3f} m/s on the "
            f"ground, above robot.max_speed_mps = {rob.max_speed_mps:g}; {fix_hi}"
        )
    if speed.min() < 2.0 * ctrl.min_speed_mps:
        raise ConfigError(
            f"{source}: {what}: the reference slows to {speed.min():.4f} m/s, below twice "
            f"controller.min_speed_mps = {ctrl.min_speed_mps:g}; {fix_lo} or lower the floor"
        )
    heading = math.radians(rob.heading_deg)
    landmarks = _resolve_vision(
        config, camera, floor_to_image, g, np.concatenate([pts[::10], start_px[None]]), source
    )
    return Scenario(
        config=config,
        source=source,
        ground_to_image=floor_to_image,
        camera=camera,
        start_pose=(float(start_xy[0]), float(start_xy[1]), heading),
        reference=reference,
        path=path,
        obstacles=obstacles,
        landmarks=landmarks,
        tracked_height_m=tracked_height_m,
        tracked_plane_to_image=None if tracked_height_m == 0.0 else g,
    )


def _attach_calibration(scenario: Scenario, base_dir: Path | None) -> Scenario:
    """Load ``[calibration] path`` (relative to the scenario file) for ``source = "file"``."""
    cfg = scenario.config.calibration
    if cfg.source != "file":
        return scenario
    from pixelpath.calibration import read_calibration

    assert cfg.path is not None
    path = Path(cfg.path)
    if not path.is_absolute() and base_dir is not None:
        path = base_dir / path
    if not path.is_file():
        raise ConfigError(f"{scenario.source}: calibration.path: no such file {path}")
    cal = read_calibration(path)
    size = (scenario.width_px, scenario.height_px)
    if tuple(cal.image_size_px) != size:
        raise ConfigError(
            f"{scenario.source}: calibration.path: {path.name} is for a "
            f"{cal.image_size_px[0]}x{cal.image_size_px[1]} image, the camera is {size[0]}x{size[1]}"
        )
    return replace(scenario, calibration_file=cal)


def parse_scenario(
    data: dict[str, Any], source: str = "scenario", *, base_dir: Path | None = None
) -> Scenario:
    """Validate a parsed TOML document and resolve it; raises :class:`ConfigError`.

    ``base_dir`` is where relative paths in the scenario (``calibration.path``) are found; by default
    the current directory.
    """
    try:
        config = ScenarioConfig.model_validate(data)
    except ValidationError as exc:
        raise _config_error(exc, source) from None
    return _attach_calibration(_resolve(config, source), base_dir)


def _parse_toml(text: str, source: str) -> dict[str, Any]:
    try:
        return tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"{source}: invalid TOML: {exc}") from None


def load_scenario(path: str | Path) -> Scenario:
    """Read and validate a scenario TOML file."""
    p = Path(path)
    try:
        text = p.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise ConfigError(f"{p}: no such scenario file") from None
    except IsADirectoryError:
        raise ConfigError(f"{p}: is a directory, not a scenario file") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise ConfigError(f"{p}: cannot read: {exc}") from None
    return parse_scenario(_parse_toml(text, p.name), source=p.name, base_dir=p.parent)


def example_text(name: str) -> str:
    """The TOML text of a built-in example."""
    if name not in EXAMPLES:
        raise ConfigError(f"--example: must be one of {', '.join(EXAMPLES)}, got {name!r}")
    return resources.files("pixelpath.scenarios").joinpath(f"{name}.toml").read_text("utf-8")


def load_example(name: str) -> Scenario:
    """A built-in example scenario by name (``circle``, ``ellipse``, ``figure8``, ...)."""
    return parse_scenario(_parse_toml(example_text(name), name), source=f"example {name}")
