"""A live camera network: ``[[cameras]]``, ``[network]`` and ``[handoff]`` of a live config.

Several overhead cameras, each read by its own process (``pixelpath camera-node LIVE.toml --camera
NAME``), and one controller (``pixelpath run LIVE.toml``) whose loop runs every robot in one
camera's image at a time and hands it between cameras (:mod:`pixelpath.runtime.views`,
``docs/math.md`` §9). This module turns the config into what both sides need:

* the camera graph (:class:`~pixelpath.geometry.network.CameraNetwork`): each camera's image model
  and size, and the floor homographies between overlapping images. With ``[calibration] source =
  "lab"`` they are the exact ones of the ``[[lab.cameras]]`` poses, for the markers' plane (what
  the detector measures); with calibration files, each ``[[cameras]] calibration`` and the
  ``[network] homographies`` of ``pixelpath calibrate network``;
* each robot's home camera (``[[robots]] camera``, default the first) and its task, in that
  camera's image: waypoints given in other cameras' images (``task.camera``, one name or one per
  waypoint) are carried into it point-wise (exactly: a homography per point);
* the loop (:func:`network_loop`), built by the simulator's builder with a
  :class:`~pixelpath.runtime.views.ViewsSpec`.

``docs/live.md`` ("Several cameras, several processes") documents the keys.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np

from pixelpath.errors import ConfigError, PathError
from pixelpath.geometry.network import CameraNetwork, CameraView, HandoffRule

if TYPE_CHECKING:
    from pixelpath.io.live_config import LiveSetup
    from pixelpath.live.config import LiveConfig
    from pixelpath.runtime import Loop, Task
    from pixelpath.scenario.cameras import NetworkSetup

__all__ = [
    "LiveNetwork",
    "lab_network",
    "load_network",
    "network_loop",
    "network_tasks",
]


@dataclass(frozen=True, slots=True)
class LiveNetwork:
    """The resolved camera network of a live config.

    Attributes
    ----------
    network : CameraNetwork
        Cameras (in ``[[cameras]]`` order: names, image sizes, image models of the markers'
        plane) and the floor homographies between overlapping images.
    rule : HandoffRule
        ``[handoff]``.
    home : dict of robot name to camera name
        Each robot's home camera.
    """

    network: CameraNetwork
    rule: HandoffRule
    home: dict[str, str]

    @property
    def names(self) -> tuple[str, ...]:
        return self.network.names


def lab_network(config: LiveConfig, *, marker_plane: bool = True) -> NetworkSetup:
    """The ``[[lab.cameras]]`` as a scenario network (``[[cameras]]`` order), on the floor or (by
    default) on the markers' plane. :class:`ConfigError` (one line) for a camera that does not see
    the floor, or cameras that share no floor."""
    from pixelpath.scenario import cameras as nc

    if config.lab is None or not config.lab.cameras:
        raise ConfigError("lab.cameras: a camera network's lab needs [[lab.cameras]]")
    by_name = {c.name: (j, c) for j, c in enumerate(config.lab.cameras)}
    setups = []
    for c in config.cameras:
        j, lc = by_name[c.name]
        setups.append(nc._camera(lc, f"lab.cameras[{j}]"))
    rule = _rule(config)
    net = nc.NetworkSetup(tuple(setups), rule, {})
    if marker_plane:
        net = nc.marker_plane(net, config.markers.height_m, "lab")
    try:
        net.network()
    except ConfigError as exc:
        raise ConfigError(f"lab: {exc}") from None
    return net


def _rule(config: LiveConfig) -> HandoffRule:
    h = config.handoff
    return HandoffRule() if h is None else HandoffRule(**h.model_dump())


def _home(config: LiveConfig) -> dict[str, str]:
    first = config.cameras[0].name
    return {r.name: (r.camera if r.camera is not None else first) for r in config.robots}


def load_network(setup: LiveSetup) -> LiveNetwork:
    """The camera network of a loaded live config (the lab's exact cameras, or the files)."""
    config = setup.config
    if not config.cameras:
        raise ConfigError(f"{setup.source}: cameras: the config has no camera network")
    rule, home = _rule(config), _home(config)
    if config.calibration.source == "lab":
        try:
            net = lab_network(config).network()
        except ConfigError as exc:
            raise ConfigError(f"{setup.source}: {exc}") from None
        return LiveNetwork(net, rule, home)
    from pixelpath.io.calibration_json import read_calibration
    from pixelpath.io.network_json import read_network

    views = []
    for i, c in enumerate(config.cameras):
        assert c.calibration is not None  # the schema requires it
        try:
            cal = read_calibration(setup.resolve(c.calibration))
        except ConfigError as exc:
            raise ConfigError(f"{setup.source}: cameras[{i}].calibration: {exc}") from None
        if c.width_px is not None and c.height_px is not None:
            w, h = c.width_px, c.height_px
        elif cal.image_size_px is not None:
            w, h = cal.image_size_px
        else:
            raise ConfigError(
                f"{setup.source}: cameras[{i}]: give width_px and height_px (its calibration "
                "does not say the image size)"
            )
        views.append(CameraView(c.name, int(w), int(h), cal.model))
    links = {}
    if config.network is not None and config.network.homographies is not None:
        try:
            links = read_network(setup.resolve(config.network.homographies))
        except ConfigError as exc:
            raise ConfigError(f"{setup.source}: network.homographies: {exc}") from None
    try:
        net = CameraNetwork(tuple(views), links)
    except ConfigError as exc:
        raise ConfigError(f"{setup.source}: {exc}") from None
    return LiveNetwork(net, rule, home)


def network_tasks(config: LiveConfig, net: LiveNetwork) -> dict[str, Task | None]:
    """Each robot's task in its home camera's image (None: it holds still until one arrives).

    Waypoints are checked inside the image they are given in (``task.camera``: one camera, or one
    per waypoint; default the home camera) and carried into the home image.
    """
    from pixelpath.live.config import task_from_config
    from pixelpath.path.quadratic import QuadraticPath
    from pixelpath.runtime import PathTask
    from pixelpath.scenario.schema import WaypointsConfig

    out: dict[str, Task | None] = {}
    network = net.network
    for i, r in enumerate(config.robots):
        where = f"robots[{i}].task"
        home = net.home[r.name]
        hv = network.view(home)
        if r.task is None:
            out[r.name] = None
            continue
        if not isinstance(r.task, WaypointsConfig):
            out[r.name] = task_from_config(r.task, image_size_px=(hv.width_px, hv.height_px))
            continue
        cfg = r.task
        n = len(cfg.waypoints_px)
        cams = cfg.camera if isinstance(cfg.camera, list) else [cfg.camera or home] * n
        if len(cams) != n:
            raise ConfigError(
                f"{where}.camera: give one camera, or one per waypoint ({n}), got {len(cams)}"
            )
        pts = []
        for k, (cam, p) in enumerate(zip(cams, cfg.waypoints_px, strict=True)):
            if cam not in network.names:
                raise ConfigError(
                    f"{where}.camera: no camera named {cam!r}; the cameras are "
                    f"{', '.join(network.names)}"
                )
            v = network.view(cam)
            q = np.array(p, dtype=np.float64)
            if not (0.0 <= q[0] <= v.width_px - 1 and 0.0 <= q[1] <= v.height_px - 1):
                raise ConfigError(
                    f"{where}.waypoints_px[{k}]: [{q[0]:g}, {q[1]:g}] is outside the "
                    f"{v.width_px}x{v.height_px} image of camera {cam!r}"
                )
            h = network.transfer(cam, home).position(q)
            if cam != home and not bool(hv.model.sees_ground(h)):
                raise ConfigError(
                    f"{where}.waypoints_px[{k}]: seen by {cam!r} but past the horizon of the "
                    f"robot's home camera {home!r}"
                )
            pts.append(h)
        tangent = (0.0, 1.0) if cfg.end == "tangent" else None
        try:
            path = QuadraticPath.from_waypoints(np.array(pts), end=cfg.end, initial_tangent=tangent)
        except PathError as exc:
            raise ConfigError(
                f"{where}.{str(exc).replace('points_px', 'waypoints_px', 1)}"
            ) from None
        out[r.name] = PathTask(path, cfg.speed_px_s, cfg.timing, cfg.decel_px_s2)
    return out


def network_loop(config: LiveConfig, net: LiveNetwork, *, latency_s: float = 0.0) -> Loop:
    """The controller's loop: every robot in its home camera's image, hand-offs by ``[handoff]``.

    Built by the simulator's builder like any live loop (limits, ``[controller]``, ``[observer]``
    — the linear observer unless asked otherwise, as in scenarios with ``[[cameras]]`` —,
    ``[supervisor]``, the camera rate); no safety filter (not supported with a network yet).
    """
    from pixelpath.control import RobotLimits
    from pixelpath.live.build import live_rate_hz
    from pixelpath.runtime import SupervisorConfig
    from pixelpath.runtime.views import ViewsSpec
    from pixelpath.sim.world import build_loop, controller_spec

    tasks = network_tasks(config, net)
    robots = []
    for r in config.robots:
        c = r.controller if r.controller is not None else config.controller
        limits = RobotLimits(r.max_speed_mps, r.max_turn_radps, r.max_accel_mps2, c.min_speed_mps)
        robots.append((r.name, limits, controller_spec(c), tasks[r.name]))
    observer = config.observer
    if "kind" not in observer.model_fields_set:
        observer = observer.model_copy(update={"kind": "kalman"})
    sup = config.supervisor
    first = net.network.views[0].model
    home: dict[Any, str] = dict(net.home)
    return build_loop(
        robots,
        first,
        rate_hz=live_rate_hz(config),
        observer=observer,
        noise_px=0.0,
        latency_s=latency_s,
        supervisor=SupervisorConfig(
            lost_after_s=sup.lost_after_s, frame_timeout_s=sup.frame_timeout_s
        ),
        views=ViewsSpec(net.network, net.rule, home),
    )
