"""The resolved scenario: the validated configuration with its derived objects, and the checks that
need them (the image, the reference's feasibility, the markers and landmarks)."""

from __future__ import annotations

import math
import re
from dataclasses import dataclass, replace
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from pixelpath.control.gains import RobotLimits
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
from pixelpath.path.timing import SpeedProfile
from pixelpath.scenario.schema import (
    ARUCO_DICTIONARIES,
    MIN_MARKER_PX,
    ReferenceConfig,
    RobotConfig,
    ScenarioConfig,
    WaypointsConfig,
)

if TYPE_CHECKING:
    from pixelpath.calibration import Calibration
    from pixelpath.control.safety import SafetyConfig
    from pixelpath.scenario.cameras import NetworkSetup

__all__ = ["LandmarkSpec", "RobotSetup", "Scenario", "resolve_robot"]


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
class RobotSetup:
    """One resolved robot: its name, marker, start, limits and task.

    Attributes
    ----------
    name : str
        ``robots[i].name`` (default ``robot{i+1}``); ``"robot"`` for a scenario with ``[robot]``.
    marker_id : int
        Its ArUco marker (``robots[i].marker_id``, default ``markers.id + i``).
    start_pose : (x_m, y_m, heading_rad)
        In the true ground frame.
    config : RobotConfig
        Its limits and start as given.
    task : ReferenceConfig
        The ``reference`` table as given (speed, timing, arrival radius...).
    reference, path : the timed curve, or the waypoint path (exactly one is set).
    where : str
        How errors name it (``robot`` or ``robots[2]``).
    """

    name: str
    marker_id: int
    start_pose: tuple[float, float, float]
    config: RobotConfig
    task: ReferenceConfig
    reference: TimedReference | None
    path: QuadraticPath | None
    where: str = "robot"
    camera: str | None = None  # with [[cameras]]: the home camera (its image holds the task)

    @property
    def arrive_px(self) -> float:
        return self.task.arrive_px if isinstance(self.task, WaypointsConfig) else 0.0

    @property
    def goal_px(self) -> np.ndarray | None:
        return None if self.path is None else self.path.waypoints_px[-1]


@dataclass(frozen=True, slots=True)
class Scenario:
    """A validated scenario with its derived objects (camera, start pose, reference, image model).

    ``start_pose``, ``reference`` and ``path`` are those of the first robot (``robots[0]``), as in a
    scenario with one ``[robot]``; :attr:`robots` has every robot.
    """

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
    calibration_file: Calibration | None = None
    robots: tuple[RobotSetup, ...] = ()
    # [[cameras]]: the camera network (then ground_to_image and camera are the first camera's)
    network: NetworkSetup | None = None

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
        if self.network is not None:
            return self.network.cameras[0].width_px
        return self.config.camera.width_px

    @property
    def height_px(self) -> int:
        if self.network is not None:
            return self.network.cameras[0].height_px
        return self.config.camera.height_px

    @property
    def image_center_px(self) -> tuple[float, float]:
        return ((self.width_px - 1) / 2.0, (self.height_px - 1) / 2.0)

    @property
    def safety_on(self) -> bool:
        """Whether the safety filter runs (``[safety] enabled``; default: with several robots, and
        not with a camera network, which does not support it yet)."""
        if self.network is not None:
            return False
        return self.config.safety.is_on(len(self.robots))

    def safety_config(self) -> SafetyConfig | None:
        """The safety filter's settings with the defaults resolved, None when it is off.

        The estimate margin comes from the observer's noise model (``observer.accel_noise_px_s2``,
        the larger of ``sensing.noise_px`` and ``observer.min_noise_px``) and ``sensing.latency_s``.
        """
        cfg = self.config
        if not self.safety_on:
            return None
        sens = cfg.sensing
        return cfg.safety.filter_config(
            body_radius_m=cfg.markers.body_radius_m,
            max_speeds_mps=[r.config.max_speed_mps for r in self.robots],
            max_accels_mps2=[r.config.max_accel_mps2 for r in self.robots],
            dt_s=1.0 / sens.rate_hz,
            accel_noise_px_s2=cfg.observer.accel_noise_px_s2,
            meas_noise_px=max(sens.noise_px, cfg.observer.min_noise_px),
            latency_s=sens.latency_s,
        )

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
    cfg: WaypointsConfig,
    robot: RobotConfig,
    g: Homography,
    size: tuple[int, int],
    source: str,
    ref_name: str = "reference",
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
        raise ConfigError(f"{source}: {ref_name}.{msg}") from None
    # a path that doubles back has a cusp (|dc/ds| = 0): the robot would have to stop and reverse
    s_grid = np.linspace(0.0, path.s_max, 4001)
    speed = np.linalg.norm(path.tangent(s_grid), axis=-1)
    if speed.min() < 0.05:
        at = path.point(s_grid[int(np.argmin(speed))])
        raise ConfigError(
            f"{source}: {ref_name}.waypoints_px: the path doubles back on itself near "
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
    robot_ids: dict[int, str] | None = None,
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
        owners = robot_ids if robot_ids is not None else {mk.id: "robot"}
        if lm.id in owners:
            owner = owners[lm.id]
            what = (
                "the robot's marker id (markers.id)" if owner == "robot" else f"{owner}'s marker id"
            )
            raise ConfigError(f"{where}.id: {lm.id} is {what}")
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
    if config.cameras:  # a camera network (scenario/cameras.py)
        return _resolve_network(config, source)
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
        try:
            camera = PinholeCamera(
                w,
                h,
                cam_cfg.focal_px,
                cam_cfg.height_m,
                cam_cfg.tilt_deg,
                cam_cfg.yaw_deg,
                cam_cfg.roll_deg,
            )
        except ConfigError as exc:
            raise ConfigError(f"{source}: {exc}") from None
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

    obstacles = tuple(o.polygon() for o in config.obstacles)
    model = ImageModel.from_ground_to_image(g, center)
    entries: list[tuple[str, str, RobotConfig, ReferenceConfig, str | None, int | None]]
    if config.robots:
        entries = [
            (f"robots[{i}]", f"robots[{i}].reference", e, e.reference, e.name, e.marker_id)
            for i, e in enumerate(config.robots)
        ]
    else:
        assert config.reference is not None  # the schema requires one or the other
        entries = [("robot", "reference", config.robot, config.reference, "robot", None)]
    robots: list[RobotSetup] = []
    samples: list[np.ndarray] = []
    for i, (where, ref_name, rob, ref_cfg, name, marker_id) in enumerate(entries):
        setup, pts = _resolve_robot(
            config, i, where, ref_name, rob, ref_cfg, name, marker_id, g, model, obstacles, source
        )
        robots.append(setup)
        samples.append(pts[::10])
        samples.append(g.apply(np.array(setup.start_pose[:2]))[None])
    _check_robot_set(robots, config, source)
    landmarks = _resolve_vision(
        config,
        camera,
        floor_to_image,
        g,
        np.concatenate(samples),
        source,
        {r.marker_id: r.where for r in robots},
    )
    first = robots[0]
    scenario = Scenario(
        config=config,
        source=source,
        ground_to_image=floor_to_image,
        camera=camera,
        start_pose=first.start_pose,
        reference=first.reference,
        path=first.path,
        obstacles=obstacles,
        landmarks=landmarks,
        tracked_height_m=tracked_height_m,
        tracked_plane_to_image=None if tracked_height_m == 0.0 else g,
        robots=tuple(robots),
    )
    _check_safety(scenario, model, source)
    return scenario


def _check_safety(scenario: Scenario, model: ImageModel, source: str) -> None:
    """``[safety]``: the filter can be built for this camera and these robots (one-line errors)."""
    from pixelpath.control import RobotLimits
    from pixelpath.control.safety import SafetyFilter

    try:
        cfg = scenario.safety_config()
        if cfg is None:
            return
        limits = [
            RobotLimits(r.config.max_speed_mps, r.config.max_turn_radps, r.config.max_accel_mps2)
            for r in scenario.robots
        ]
        SafetyFilter(
            model,
            cfg,
            limits,
            1.0 / scenario.config.sensing.rate_hz,
            image_size_px=(scenario.width_px, scenario.height_px),
            obstacles_px=scenario.obstacles,
        )
    except ConfigError as exc:
        raise ConfigError(f"{source}: {exc}") from None
    if cfg.radius_m < 2.0 * scenario.config.markers.body_radius_m:
        raise ConfigError(
            f"{source}: safety.radius_m: must be >= 2 x markers.body_radius_m "
            f"({2.0 * scenario.config.markers.body_radius_m:g} m: the robots would touch), "
            f"got {cfg.radius_m:g}"
        )


def _resolve_robot(
    config: ScenarioConfig,
    index: int,
    where: str,
    ref_name: str,
    rob: RobotConfig,
    ref_cfg: ReferenceConfig,
    name: str | None,
    marker_id: int | None,
    g: Homography,
    model: ImageModel,
    obstacles: tuple[np.ndarray, ...],
    source: str,
) -> tuple[RobotSetup, np.ndarray]:
    """One robot's start, task and feasibility checks; returns it and samples of its reference."""
    w, h = config.camera.width_px, config.camera.height_px
    center = ((w - 1) / 2.0, (h - 1) / 2.0)
    reference: TimedReference | None = None
    path: QuadraticPath | None = None
    if isinstance(ref_cfg, WaypointsConfig):
        path = _build_path(ref_cfg, rob, g, (w, h), source, ref_name)
        pts = path.point(np.linspace(0.0, path.s_max, 2001))
    else:
        reference = _build_reference(ref_cfg, center)
        pts = reference.sample()
    if not np.all(in_image(pts, w, h, margin_px=1.0)):
        bad = pts[~in_image(pts, w, h, margin_px=1.0)][0]
        raise ConfigError(
            f"{source}: {ref_name}: leaves the {w}x{h} image (e.g. at [{bad[0]:.0f}, {bad[1]:.0f}] px)"
        )
    for i, poly in enumerate(obstacles):
        inside = polygon_contains(poly, pts)
        if inside.any():
            bad = pts[inside][0]
            raise ConfigError(
                f"{source}: obstacles[{i}]: the {ref_name} passes through it "
                f"(at [{bad[0]:.0f}, {bad[1]:.0f}] px); move the waypoints around it"
            )
    if config.controller.kind != "flatness" and path is None:
        raise ConfigError(
            f"{source}: controller.kind: {config.controller.kind} follows paths only; "
            f'use {ref_name}.kind = "waypoints"'
        )

    if rob.start_m is not None:
        start_xy = np.array(rob.start_m, dtype=np.float64)
        start_px = g.apply(start_xy)
        field = f"{where}.start_m"
    else:
        start_px = np.array(rob.start_px if rob.start_px is not None else center)
        start_xy = g.inverse.apply(start_px)
        field = f"{where}.start_px"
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
            f"{source}: controller.min_speed_mps: must be < {where}.max_speed_mps "
            f"({rob.max_speed_mps:g}), got {ctrl.min_speed_mps:g}"
        )
    # feasibility: the reference's ground speed must fit the robot's speed range; a path with
    # arc-length timing slows down where the limits need it (docs/paths.md), so only a stretch
    # slower than the floor allows is refused
    if reference is not None:
        ref = reference.at(np.linspace(0.0, reference.period_s, 721))
        speed = np.linalg.norm(model.ground_velocity(ref.position_px, ref.velocity_px_s), axis=-1)
        what, fix_hi, fix_lo = f"{ref_name}.period_s", "lengthen the period", "shorten the period"
    else:
        assert path is not None and isinstance(ref_cfg, WaypointsConfig)
        what, fix_hi, fix_lo = f"{ref_name}.speed_px_s", "lower it", "raise it"
        if ref_cfg.timing == "arc_length":
            limits = RobotLimits(
                rob.max_speed_mps, rob.max_turn_radps, rob.max_accel_mps2, ctrl.min_speed_mps
            )
            cruise = None if ref_cfg.speed_px_s == "max" else ref_cfg.speed_px_s
            slow = SpeedProfile.from_limits(path, model, limits, cruise_px_s=cruise).slowest()
            if slow.speed_mps < 2.0 * ctrl.min_speed_mps:
                raise ConfigError(
                    f"{source}: {what}: the reference slows to {slow.speed_mps:.4f} m/s "
                    f"({slow.limit} limit, arc {slow.from_arc_px:.0f}-{slow.to_arc_px:.0f} px), "
                    f"below twice controller.min_speed_mps = {ctrl.min_speed_mps:g}; "
                    f"{fix_lo if slow.limit == 'cruise' else 'smooth the path'} or lower the floor"
                )
            speed = np.array([slow.speed_mps])
        else:
            s_grid = np.linspace(0.0, path.s_max, 2001)
            vel = path.tangent(s_grid) * float(ref_cfg.speed_px_s)
            speed = np.linalg.norm(model.ground_velocity(path.point(s_grid), vel), axis=-1)
    if speed.max() > rob.max_speed_mps:
        raise ConfigError(
            f"{source}: {what}: the reference needs up to {speed.max():.3f} m/s on the "
            f"ground, above {where}.max_speed_mps = {rob.max_speed_mps:g}; {fix_hi}"
        )
    if speed.min() < 2.0 * ctrl.min_speed_mps:
        raise ConfigError(
            f"{source}: {what}: the reference slows to {speed.min():.4f} m/s, below twice "
            f"controller.min_speed_mps = {ctrl.min_speed_mps:g}; {fix_lo} or lower the floor"
        )
    heading = math.radians(rob.heading_deg)
    setup = RobotSetup(
        name=name if name is not None else f"robot{index + 1}",
        marker_id=marker_id if marker_id is not None else config.markers.id + index,
        start_pose=(float(start_xy[0]), float(start_xy[1]), heading),
        config=rob,
        task=ref_cfg,
        reference=reference,
        path=path,
        where=where,
    )
    return setup, pts


def _check_robot_set(robots: list[RobotSetup], config: ScenarioConfig, source: str) -> None:
    """Names and marker ids unique; markers from the dictionary; starts apart."""
    seen_names: dict[str, str] = {}
    seen_ids: dict[int, str] = {}
    n_ids, _ = ARUCO_DICTIONARIES[config.markers.dictionary]
    radius = config.markers.body_radius_m
    for r in robots:
        if r.name in seen_names:
            raise ConfigError(
                f"{source}: {r.where}.name: {r.name!r} is already {seen_names[r.name]}'s"
            )
        seen_names[r.name] = r.where
        if r.marker_id in seen_ids:
            raise ConfigError(
                f"{source}: {r.where}.marker_id: {r.marker_id} is already used by "
                f"{seen_ids[r.marker_id]}"
            )
        seen_ids[r.marker_id] = r.where
        if r.marker_id >= n_ids:
            field = "markers.id" if r.where == "robot" else f"{r.where}.marker_id"
            raise ConfigError(
                f"{source}: {field}: must be < {n_ids} for {config.markers.dictionary}, "
                f"got {r.marker_id}"
            )
    for i, a in enumerate(robots):
        for b in robots[i + 1 :]:
            gap = math.hypot(a.start_pose[0] - b.start_pose[0], a.start_pose[1] - b.start_pose[1])
            if gap < 2.0 * radius:
                raise ConfigError(
                    f"{source}: {b.where}: starts {gap:.3f} m from {a.where}, closer than two body "
                    f"radii ({2 * radius:g} m, markers.body_radius_m)"
                )


def _attach_calibration(scenario: Scenario, base_dir: Path | None) -> Scenario:
    """Load ``[calibration] path`` (relative to the scenario file) for ``source = "file"``."""
    cfg = scenario.config.calibration
    if cfg.source != "file":
        return scenario
    from pixelpath.io.calibration_json import read_calibration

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
    # the simulator knows the true camera: a mirrored calibration would flip every turn
    true_hand = scenario.exact_image_model().handedness
    if cal.model.handedness != true_hand:
        raise ConfigError(
            f"{scenario.source}: calibration.path: {path.name} is mirrored: its handedness (sign "
            f"of l22) is {cal.model.handedness:+d}, this camera's is {true_hand:+d}; every turn "
            "would be reversed: recalibrate with the turn direction known (docs/calibration.md)"
        )
    return replace(scenario, calibration_file=cal)


def _resolve_network(config: ScenarioConfig, source: str) -> Scenario:
    """A scenario with ``[[cameras]]``: each robot's task in its home camera's image."""
    from pixelpath.scenario import cameras as nc

    unsupported = [
        (bool(config.sensing.stabilize), "sensing.stabilize", "not supported"),
        (bool(config.obstacles), "obstacles", "not supported"),
        (bool(config.landmarks), "landmarks", "not supported"),
        (config.calibration.source != "exact", "calibration.source", 'only "exact"'),
        (config.controller.kind != "flatness", "controller.kind", 'only "flatness"'),
        (config.safety.enabled is True, "safety.enabled", "the safety filter is not supported"),
        (
            "kind" in config.observer.model_fields_set and config.observer.kind == "ekf",
            "observer.kind",
            'only "kalman" (the EKF\'s hand-off is not built)',
        ),
    ]
    for bad, field, what in unsupported:
        if bad:
            raise ConfigError(f"{source}: {field}: with [[cameras]], {what} (yet)")
    net = nc.resolve_cameras(config, source)
    rendered = config.sensing.mode == "rendered"
    if rendered:  # the detector measures the marker centre: the network of the marker plane
        net = nc.marker_plane(net, config.markers.height_m, source)
    entries: list[tuple[str, str, RobotConfig, ReferenceConfig, str | None, int | None]]
    if config.robots:
        entries = [
            (f"robots[{i}]", f"robots[{i}].reference", e, e.reference, e.name, e.marker_id)
            for i, e in enumerate(config.robots)
        ]
    else:
        assert config.reference is not None
        entries = [("robot", "reference", config.robot, config.reference, "robot", None)]
    robots: list[RobotSetup] = []
    for i, (where, ref_name, rob, ref_cfg, name, marker_id) in enumerate(entries):
        home = nc.home_camera(net, rob, where, source)
        g = home.ground_to_image
        if rob.start_m is not None:
            start_xy = np.array(rob.start_m, dtype=np.float64)
            start_px = g.apply(start_xy)
            field = f"{where}.start_m"
        else:
            start_px = np.array(rob.start_px if rob.start_px is not None else home.center_px)
            start_xy = g.inverse.apply(start_px)
            field = f"{where}.start_px"
        if not net.sees_any(start_xy):
            raise ConfigError(
                f"{source}: {field}: no camera sees the start (at [{start_px[0]:.1f}, "
                f"{start_px[1]:.1f}] px in {home.name!r}'s image)"
            )
        reference: TimedReference | None = None
        path: QuadraticPath | None = None
        if isinstance(ref_cfg, WaypointsConfig):
            ref_cfg = nc.waypoints_in_home(net, ref_cfg, home, ref_name, source)
            path = nc.build_path(ref_cfg, rob, home, start_xy, ref_name, source)
            pts = path.point(np.linspace(0.0, path.s_max, 2001))
        else:
            reference = _build_reference(ref_cfg, home.center_px)
            pts = reference.sample()
        nc.check_in_views(net, home, pts, ref_name, source)
        if rendered:
            nc.check_marker_size(net, home, pts, config.markers.size_m, ref_name, source)
        if config.controller.min_speed_mps >= rob.max_speed_mps:
            raise ConfigError(
                f"{source}: controller.min_speed_mps: must be < {where}.max_speed_mps "
                f"({rob.max_speed_mps:g}), got {config.controller.min_speed_mps:g}"
            )
        nc.check_speed(
            ref_cfg,
            reference,
            path,
            home.model,
            rob,
            config.controller.min_speed_mps,
            where,
            ref_name,
            source,
        )
        setup = RobotSetup(
            name=name if name is not None else f"robot{i + 1}",
            marker_id=marker_id if marker_id is not None else config.markers.id + i,
            start_pose=(float(start_xy[0]), float(start_xy[1]), math.radians(rob.heading_deg)),
            config=rob,
            task=ref_cfg,
            reference=reference,
            path=path,
            where=where,
            camera=home.name,
        )
        robots.append(setup)
    _check_robot_set(robots, config, source)
    net = replace(net, home={r.name: str(r.camera) for r in robots})
    first = net.cameras[0]
    return Scenario(
        config=config,
        source=source,
        ground_to_image=first.ground_to_image,
        camera=first.camera,
        start_pose=robots[0].start_pose,
        reference=robots[0].reference,
        path=robots[0].path,
        obstacles=(),
        robots=tuple(robots),
        network=net,
        tracked_height_m=config.markers.height_m if rendered else 0.0,
        tracked_plane_to_image=first.ground_to_image if rendered else None,
    )


#: One robot's resolution and feasibility checks, for the console's clicked waypoints.
resolve_robot = _resolve_robot
