"""Scenarios with a network of cameras (``[[cameras]]`` and ``[handoff]``; ``docs/scenario.md``).

Each camera has its own pose in one world frame (``origin_m`` and the ``[camera]`` keys); the floor
homography between two images is ``G_B G_A^-1``, and two cameras are linked when their images share
floor. Every robot has a *home* camera (``camera = "..."`` in its table; default the first): its
start and its task live in that image (``docs/math.md`` §9). Waypoints may be given in other
cameras' images (``reference.camera``, one name or one per waypoint): they are transferred into the
home image, and one past the home camera's horizon is refused. The path must stay inside the union
of the views.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np

from pixelpath.errors import ConfigError, PathError
from pixelpath.geometry.camera import PinholeCamera, in_image
from pixelpath.geometry.homography import Homography
from pixelpath.geometry.image_model import ImageModel
from pixelpath.geometry.network import CameraNetwork, CameraView, HandoffRule
from pixelpath.geometry.transfer import ImageTransfer
from pixelpath.path.quadratic import QuadraticPath
from pixelpath.path.references import TimedReference
from pixelpath.scenario.schema import (
    MIN_MARKER_PX,
    NetworkCameraConfig,
    ReferenceConfig,
    RobotConfig,
    ScenarioConfig,
    WaypointsConfig,
)

__all__ = ["CameraSetup", "NetworkSetup"]


@dataclass(frozen=True, slots=True)
class CameraSetup:
    """One resolved camera of a network: its name, image size and floor-to-image homography."""

    name: str
    width_px: int
    height_px: int
    ground_to_image: Homography  # the world floor (x, y in metres) -> this image
    camera: PinholeCamera | None

    @property
    def center_px(self) -> tuple[float, float]:
        return ((self.width_px - 1) / 2.0, (self.height_px - 1) / 2.0)

    @property
    def model(self) -> ImageModel:
        """The exact limited parameters of this camera."""
        return ImageModel.from_ground_to_image(self.ground_to_image, self.center_px)

    def sees(self, points_m: np.ndarray, *, margin_px: float = 0.0) -> np.ndarray:
        """Whether floor points ``(..., 2)`` are inside this image (and below its horizon)."""
        g = self.ground_to_image.matrix
        w = points_m[..., 0] * g[2, 0] + points_m[..., 1] * g[2, 1] + g[2, 2]
        with np.errstate(all="ignore"):
            px = self.ground_to_image.apply(points_m)
        front = w * np.linalg.det(g) > 0 if self.camera is None else self._in_front(points_m)
        return np.asarray(in_image(px, self.width_px, self.height_px, margin_px=margin_px) & front)

    def _in_front(self, points_m: np.ndarray) -> np.ndarray:
        assert self.camera is not None
        p = self.camera.world_to_image
        depth = p[2, 0] * points_m[..., 0] + p[2, 1] * points_m[..., 1] + p[2, 3]
        return np.asarray(depth > 0)


@dataclass(frozen=True, slots=True)
class NetworkSetup:
    """The cameras of a scenario, the hand-off rule and each robot's home camera."""

    cameras: tuple[CameraSetup, ...]
    rule: HandoffRule
    home: dict[str, str]

    @property
    def names(self) -> tuple[str, ...]:
        return tuple(c.name for c in self.cameras)

    def camera(self, name: str) -> CameraSetup:
        return self.cameras[self.names.index(name)]

    def transfer(self, a: str, b: str) -> ImageTransfer:
        """Image a -> image b on the floor: ``G_b G_a^-1`` (exact)."""
        ga, gb = self.camera(a).ground_to_image, self.camera(b).ground_to_image
        m = gb.matrix @ ga.inverse.matrix
        return ImageTransfer(Homography(m / np.cbrt(np.linalg.det(m))))

    def sees_any(self, points_m: np.ndarray) -> np.ndarray:
        """Whether each floor point ``(..., 2)`` is inside at least one camera's image."""
        seen = np.zeros(points_m.shape[:-1], dtype=bool)
        for c in self.cameras:
            seen |= c.sees(points_m)
        return seen

    def network(self) -> CameraNetwork:
        """The loop's camera graph: a link for every pair of cameras whose images share floor."""
        views = tuple(CameraView(c.name, c.width_px, c.height_px, c.model) for c in self.cameras)
        links: dict[tuple[str, str], ImageTransfer] = {}
        for i, a in enumerate(self.cameras):
            grid = _image_grid(a)
            floor = a.ground_to_image.inverse.apply(grid)
            for b in self.cameras[i + 1 :]:
                if b.sees(floor).any():
                    links[(a.name, b.name)] = self.transfer(a.name, b.name)
        return CameraNetwork(views, links)


def marker_plane(net: NetworkSetup, height_m: float, source: str) -> NetworkSetup:
    """The network seen on the plane of the robots' markers (rendered sensing measures there)."""
    cams = []
    for c in net.cameras:
        if c.camera is None:
            raise ConfigError(
                f'{source}: sensing.mode: "rendered" needs physical cameras (focal_px, height_m, '
                f"tilt_deg, ...), not ground_to_image (camera {c.name!r})"
            )
        if height_m >= 0.5 * c.camera.height_m:
            raise ConfigError(
                f"{source}: markers.height_m: must be < half the height of camera {c.name!r} "
                f"({0.5 * c.camera.height_m:g} m), got {height_m:g}"
            )
        cams.append(replace(c, ground_to_image=c.camera.plane_to_image(height_m)))
    return replace(net, cameras=tuple(cams))


def check_marker_size(
    net: NetworkSetup,
    home: CameraSetup,
    pts_px: np.ndarray,
    size_m: float,
    ref_name: str,
    source: str,
) -> None:
    """The robot's marker is big enough for the detector in every camera that sees it."""
    floor = home.ground_to_image.inverse.apply(pts_px)
    for c in net.cameras:
        seen = floor[c.sees(floor)]
        if len(seen) == 0:
            continue
        side = _min_side_px(c.ground_to_image, seen, size_m)
        if side < MIN_MARKER_PX:
            raise ConfigError(
                f"{source}: markers.size_m: the robot's marker is only {side:.1f} px wide in "
                f"camera {c.name!r}'s image on parts of the {ref_name}; the detector needs >= "
                f"{MIN_MARKER_PX:g} px, so use at least {size_m * MIN_MARKER_PX / side:.3f} m"
            )


def _min_side_px(plane_to_image: Homography, points_m: np.ndarray, side_m: float) -> float:
    """Smallest image side of a ``side_m`` square at ``points_m`` (N, 2), any orientation [px]:
    ``side_m`` times the smallest singular value of the map's Jacobian there."""
    h = plane_to_image.matrix
    q = np.concatenate([points_m, np.ones((len(points_m), 1))], axis=1) @ h.T
    w = q[:, 2:3, None]
    jac = (h[None, :2, :2] * w - q[:, :2, None] * h[None, 2:3, :2]) / w**2
    return float(np.linalg.svd(jac, compute_uv=False)[:, -1].min() * side_m)


def _image_grid(c: CameraSetup, n: int = 25) -> np.ndarray:
    u, v = np.meshgrid(np.linspace(0, c.width_px - 1, n), np.linspace(0, c.height_px - 1, n))
    return np.stack([u.ravel(), v.ravel()], axis=-1)


def resolve_cameras(config: ScenarioConfig, source: str) -> NetworkSetup:
    """The ``[[cameras]]`` of ``config`` (checked) and ``[handoff]``; homes filled in later."""
    cams: list[CameraSetup] = []
    seen: dict[str, int] = {}
    for i, c in enumerate(config.cameras):
        where = f"{source}: cameras[{i}]"
        if c.name in seen:
            raise ConfigError(f"{where}.name: {c.name!r} is already cameras[{seen[c.name]}]'s")
        seen[c.name] = i
        cams.append(_camera(c, where))
    h = config.handoff
    rule = HandoffRule() if h is None else HandoffRule(**h.model_dump())
    net = NetworkSetup(tuple(cams), rule, {})
    try:
        net.network()
    except ConfigError as exc:
        raise ConfigError(f"{source}: {exc}") from None
    return net


def _camera(c: NetworkCameraConfig, where: str) -> CameraSetup:
    if c.motion is not None:
        raise ConfigError(f"{where}.motion: a camera of a network cannot move (yet)")
    if c.ground_to_image is not None:
        try:
            g = Homography(np.array(c.ground_to_image))
        except ConfigError as exc:
            msg = str(exc).replace("homography: ", "")
            raise ConfigError(f"{where}.ground_to_image: {msg}") from None
        return CameraSetup(c.name, c.width_px, c.height_px, g, None)
    try:
        cam = PinholeCamera(
            c.width_px,
            c.height_px,
            c.focal_px,
            c.height_m,
            c.tilt_deg,
            c.yaw_deg,
            c.roll_deg,
            origin_m=(float(c.origin_m[0]), float(c.origin_m[1])),
        )
    except ConfigError as exc:
        raise ConfigError(f"{where}: {str(exc).removeprefix('camera.')}") from None
    if not cam.sees_ground_everywhere():
        raise ConfigError(
            f"{where}.tilt_deg: the camera does not see the ground in the whole image "
            f"(the top rows look above the horizon at tilt {c.tilt_deg:g}°); reduce the tilt"
        )
    return CameraSetup(c.name, c.width_px, c.height_px, cam.ground_to_image, cam)


def home_camera(net: NetworkSetup, rob: RobotConfig, where: str, source: str) -> CameraSetup:
    """The robot's home camera (``camera``, default the first)."""
    if rob.camera is None:
        return net.cameras[0]
    if rob.camera not in net.names:
        raise ConfigError(
            f"{source}: {where}.camera: no camera named {rob.camera!r}; the cameras are "
            f"{', '.join(net.names)}"
        )
    return net.camera(rob.camera)


def waypoints_in_home(
    net: NetworkSetup, cfg: WaypointsConfig, home: CameraSetup, ref_name: str, source: str
) -> WaypointsConfig:
    """The waypoints carried into the home image (each from the camera it was given in)."""
    n = len(cfg.waypoints_px)
    names = cfg.camera if isinstance(cfg.camera, list) else [cfg.camera or home.name] * n
    if len(names) != n:
        raise ConfigError(
            f"{source}: {ref_name}.camera: give one camera, or one per waypoint ({n}), "
            f"got {len(names)}"
        )
    out: list[tuple[float, float]] = []
    for k, (name, p) in enumerate(zip(names, cfg.waypoints_px, strict=True)):
        if name not in net.names:
            raise ConfigError(
                f"{source}: {ref_name}.camera: no camera named {name!r}; the cameras are "
                f"{', '.join(net.names)}"
            )
        cam = net.camera(name)
        q = np.array(p, dtype=np.float64)
        if not in_image(q, cam.width_px, cam.height_px):
            raise ConfigError(
                f"{source}: {ref_name}.waypoints_px[{k}]: [{q[0]:g}, {q[1]:g}] is outside camera "
                f"{name!r}'s {cam.width_px}x{cam.height_px} image"
            )
        floor = cam.ground_to_image.inverse.apply(q)
        if home.camera is not None and not bool(home._in_front(floor)):
            raise ConfigError(
                f"{source}: {ref_name}.waypoints_px[{k}]: seen by {name!r} but past the horizon "
                f"of the robot's home camera {home.name!r}; give the robot a home camera that "
                "looks towards it"
            )
        h = home.ground_to_image.apply(floor)
        out.append((float(h[0]), float(h[1])))
    return cfg.model_copy(update={"waypoints_px": out, "camera": None})


def build_path(
    cfg: WaypointsConfig,
    rob: RobotConfig,
    home: CameraSetup,
    start_m: np.ndarray,
    ref_name: str,
    source: str,
) -> QuadraticPath:
    """The path through the (home-image) waypoints, with the single-camera checks."""
    tangent = None
    if cfg.end == "tangent":
        g = home.ground_to_image
        a = math.radians(rob.heading_deg)
        tangent = g.apply(start_m + 1e-3 * np.array([math.cos(a), math.sin(a)])) - g.apply(start_m)
    try:
        path = QuadraticPath.from_waypoints(cfg.waypoints_px, end=cfg.end, initial_tangent=tangent)
    except PathError as exc:
        msg = str(exc).replace("points_px", "waypoints_px", 1)
        raise ConfigError(f"{source}: {ref_name}.{msg}") from None
    s_grid = np.linspace(0.0, path.s_max, 4001)
    speed = np.linalg.norm(path.tangent(s_grid), axis=-1)
    if speed.min() < 0.05:
        at = path.point(s_grid[int(np.argmin(speed))])
        raise ConfigError(
            f"{source}: {ref_name}.waypoints_px: the path doubles back on itself near "
            f"[{at[0]:.0f}, {at[1]:.0f}] px (in {home.name!r}'s image, a cusp); a unicycle "
            "cannot follow it without reversing"
        )
    return path


def check_in_views(
    net: NetworkSetup,
    home: CameraSetup,
    pts_px: np.ndarray,
    ref_name: str,
    source: str,
) -> None:
    """Every sample of a reference (home image) is in front of home and inside some view."""
    floor = home.ground_to_image.inverse.apply(pts_px)
    ok = net.sees_any(floor)
    if home.camera is not None:
        ok &= home._in_front(floor)
    if not ok.all():
        bad = pts_px[~ok][0]
        raise ConfigError(
            f"{source}: {ref_name}: leaves every camera's view (e.g. at [{bad[0]:.0f}, "
            f"{bad[1]:.0f}] px in {home.name!r}'s image)"
        )


def check_speed(
    ref_cfg: ReferenceConfig,
    reference: TimedReference | None,
    path: QuadraticPath | None,
    model: ImageModel,
    rob: RobotConfig,
    min_speed_mps: float,
    where: str,
    ref_name: str,
    source: str,
) -> None:
    """The reference's ground speed fits the robot's speed range (as for one camera)."""
    if reference is not None:
        ref = reference.at(np.linspace(0.0, reference.period_s, 721))
        speed = np.linalg.norm(model.ground_velocity(ref.position_px, ref.velocity_px_s), axis=-1)
        what, fix_hi, fix_lo = f"{ref_name}.period_s", "lengthen the period", "shorten the period"
    else:
        assert path is not None and isinstance(ref_cfg, WaypointsConfig)
        s_grid = np.linspace(0.0, path.s_max, 2001)
        tangent = path.tangent(s_grid) if ref_cfg.timing == "parameter" else None
        if tangent is None:
            tangent = path.unit_tangent(s_grid)
        vel = tangent * ref_cfg.speed_px_s
        speed = np.linalg.norm(model.ground_velocity(path.point(s_grid), vel), axis=-1)
        what, fix_hi, fix_lo = f"{ref_name}.speed_px_s", "lower it", "raise it"
    if speed.max() > rob.max_speed_mps:
        raise ConfigError(
            f"{source}: {what}: the reference needs up to {speed.max():.3f} m/s on the "
            f"ground, above {where}.max_speed_mps = {rob.max_speed_mps:g}; {fix_hi}"
        )
    if speed.min() < 2.0 * min_speed_mps:
        raise ConfigError(
            f"{source}: {what}: the reference slows to {speed.min():.4f} m/s, below twice "
            f"controller.min_speed_mps = {min_speed_mps:g}; {fix_lo} or lower the floor"
        )
