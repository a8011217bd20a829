"""The live config file's schema (``pixelpath run``, ``pixelpath lab``, ``pixelpath calibrate drive``).

One TOML file describes a camera, its calibration, the robots with their links and tasks, the
supervisor's timeouts, the recording and, for ``pixelpath lab``, the virtual world that stands in for
the real one. The models follow :mod:`pixelpath.scenario.schema`: unknown keys, NaN and infinity are
errors, scalars are strict, and every table the scenario already has (``[markers]``, ``[detector]``,
``[controller]``, ``[observer]``, a robot's task) is the scenario's own model. ``docs/live.md``
documents every key.

This module only validates; :mod:`pixelpath.io.live_config` reads the file (and the calibration it
names), and :func:`parse_live_config` turns a parsed TOML document into a :class:`LiveConfig`.

Examples
--------
>>> cfg = parse_live_config({
...     "camera": {"source": 0},
...     "calibration": {"path": "calibration.json"},
...     "robots": [{"name": "ada", "marker_id": 3, "link": {"kind": "dds", "namespace": "ada"}}],
... })
>>> cfg.robots[0].link.kind, cfg.robots[0].link.rate_hz, dds_topic(cfg.robots[0].link)
('dds', 20.0, 'rt/ada/cmd_vel')
"""

from __future__ import annotations

import re
from typing import Annotated, Any, Literal

import numpy as np
from pydantic import BaseModel, ConfigDict, Field, ValidationError, model_validator

from pixelpath.errors import ConfigError
from pixelpath.geometry.camera import PinholeCamera
from pixelpath.geometry.image_model import ImageModel
from pixelpath.runtime.tasks import CurveTask, PathTask, Task
from pixelpath.scenario.messages import describe as _describe
from pixelpath.scenario.messages import short as _short
from pixelpath.scenario.schema import (
    ARUCO_DICTIONARIES,
    CameraConfig,
    ControllerConfig,
    DetectorOptionsConfig,
    HandoffConfig,
    MarkersConfig,
    MCoord,
    NetworkCameraConfig,
    ObserverConfig,
    PxCoord,
    ReferenceConfig,
    RobotConfig,
    SafetyFilterConfig,
    SBool,
    SFloat,
    SInt,
    SStr,
    WaypointsConfig,
)

__all__ = [
    "LINK_KINDS",
    "CameraBusConfig",
    "DdsLinkConfig",
    "LabConfig",
    "LabRobotConfig",
    "LinkConfig",
    "LiveCalibrationConfig",
    "LiveCameraConfig",
    "LiveConfig",
    "LiveNetworkCameraConfig",
    "LiveRobotConfig",
    "LogLinkConfig",
    "NoLinkConfig",
    "RecordingConfig",
    "SerialLinkConfig",
    "SupervisorTimeouts",
    "ZenohLinkConfig",
    "dds_topic",
    "lab_camera",
    "lab_image_model",
    "parse_live_config",
    "ros_name",
    "task_from_config",
]


class _Strict(BaseModel):
    model_config = ConfigDict(extra="forbid", allow_inf_nan=False, frozen=True)


Name = Annotated[SStr, Field(min_length=1, max_length=64, pattern=r"^[A-Za-z][A-Za-z0-9_]*$")]
#: A ROS 2 namespace: ``""`` or segments of ``[A-Za-z_][A-Za-z0-9_]*`` joined by ``/``.
_ROS_NAME = re.compile(r"^(/?[A-Za-z_][A-Za-z0-9_]*)*/?$")
Endpoint = Annotated[SStr, Field(min_length=3, max_length=256)]


def ros_name(namespace: str, name: str) -> str:
    """The ROS 2 name ``<namespace>/<name>`` without leading or doubled slashes.

    >>> ros_name("", "cmd_vel"), ros_name("/tb3_0/", "cmd_vel")
    ('cmd_vel', 'tb3_0/cmd_vel')
    """
    parts = [p for p in f"{namespace}/{name}".split("/") if p]
    return "/".join(parts)


def _check_namespace(value: str, field: str) -> str:
    if not _ROS_NAME.match(value):
        raise ValueError(
            f"{field}: must be a ROS 2 name (letters, digits, _ and /, not starting with a digit), "
            f"got {_short(value)}"
        )
    return value


class _LinkBase(_Strict):
    """What every link kind shares: the keep-alive rate and the staleness bounds."""

    #: Commands are (re)sent at this rate even when unchanged [Hz].
    rate_hz: SFloat = Field(20.0, ge=1.0, le=1000.0)
    #: The robot's own timeout (diff_drive_controller's ``cmd_vel_timeout`` is 0.5 s) [s].
    robot_timeout_s: SFloat = Field(0.5, gt=0.0, le=60.0)
    #: A command the loop has not refreshed for this long is replaced by zero [s].
    stale_after_s: SFloat = Field(0.25, gt=0.0, le=60.0)
    #: On a stop, zero is sent at ``rate_hz`` for this long [s].
    stop_repeat_s: SFloat = Field(0.5, ge=0.0, le=10.0)

    @model_validator(mode="after")
    def _keep_alive(self) -> _LinkBase:
        if self.rate_hz * self.robot_timeout_s < 2.0:
            raise ValueError(
                f"rate_hz: must be >= 2 / robot_timeout_s = {2.0 / self.robot_timeout_s:g} Hz "
                f"(two keep-alives per robot-side timeout), got {self.rate_hz:g}"
            )
        return self


class DdsLinkConfig(_LinkBase):
    """``kind = "dds"``: ROS 2 ``geometry_msgs/msg/Twist`` over Cyclone DDS (``docs/live.md``)."""

    kind: Literal["dds"]
    namespace: SStr = Field("", max_length=200)
    #: The ROS 2 topic name under the namespace (DDS topic ``rt/<namespace>/<topic>``).
    topic: SStr = Field("cmd_vel", min_length=1, max_length=200)
    domain_id: SInt = Field(0, ge=0, le=232)
    twist_stamped: SBool = False
    frame_id: SStr = Field("", max_length=200)
    #: Publish the robot's state on ``rt/<namespace>/pixelpath/state``.
    publish_state: SBool = True
    #: Fail the link when, after a subscriber matched, none has for ``robot_timeout_s``.
    require_subscriber: SBool = False
    #: Address of the network interface Cyclone DDS uses (unicast; loopback by default).
    interface: SStr = Field("127.0.0.1", min_length=1, max_length=200)
    #: Unicast discovery peers (default: the interface itself).
    peers: list[SStr] = Field(default_factory=list, max_length=100)
    #: A Cyclone DDS XML configuration (or ``file://`` URI) used instead of interface/peers.
    config: SStr | None = Field(None, max_length=100_000)

    @model_validator(mode="after")
    def _names(self) -> DdsLinkConfig:
        _check_namespace(self.namespace, "namespace")
        _check_namespace(self.topic, "topic")
        if self.config is not None and ({"interface", "peers"} & self.model_fields_set):
            raise ValueError("give either config or interface/peers, not both")
        return self


class ZenohLinkConfig(_LinkBase):
    """``kind = "zenoh"``: the same CDR Twist on a Zenoh key expression (``docs/live.md``)."""

    kind: Literal["zenoh"]
    namespace: SStr = Field("", max_length=200)
    topic: SStr = Field("cmd_vel", min_length=1, max_length=200)
    #: ``bridge``: zenoh-bridge-ros2dds keys (``<namespace>/cmd_vel``); ``rmw_zenoh``: the
    #: ``<domain>/<namespace>/cmd_vel/<type>/<hash>`` keys of ROS 2's rmw_zenoh.
    key_format: Literal["bridge", "rmw_zenoh"] = "bridge"
    #: A key prefix (the bridge's ``namespace`` option), prepended in the ``bridge`` format.
    key_prefix: SStr = Field("", max_length=200)
    domain_id: SInt = Field(0, ge=0, le=232)
    twist_stamped: SBool = False
    frame_id: SStr = Field("", max_length=200)
    publish_state: SBool = True
    require_subscriber: SBool = False
    mode: Literal["peer", "client"] = "peer"
    connect: list[Endpoint] = Field(default_factory=list, max_length=100)
    listen: list[Endpoint] = Field(default_factory=list, max_length=100)
    #: Multicast and gossip scouting (off: only ``connect``/``listen`` endpoints are used).
    scouting: SBool = False

    @model_validator(mode="after")
    def _names(self) -> ZenohLinkConfig:
        _check_namespace(self.namespace, "namespace")
        _check_namespace(self.topic, "topic")
        if self.key_prefix:
            _check_namespace(self.key_prefix, "key_prefix")
        if self.mode == "client" and not self.connect:
            raise ValueError('connect: mode = "client" needs at least one endpoint (a router)')
        if not (self.connect or self.listen or self.scouting):
            raise ValueError(
                'connect: give connect or listen endpoints (e.g. ["tcp/127.0.0.1:7447"]), '
                "or turn scouting on"
            )
        return self


class SerialLinkConfig(_LinkBase):
    """``kind = "serial"``: the line protocol of ``docs/live.md`` over a serial port."""

    kind: Literal["serial"]
    port: SStr = Field(min_length=1, max_length=4096)
    baud: SInt = Field(115200, ge=300, le=4_000_000)
    #: ``velocity``: ``V <seq> <speed_mps> <turn_radps>``; ``wheels``: ``W <seq> <left> <right>``
    #: wheel speeds [rad/s] from ``wheel_base_m`` and ``wheel_radius_m``.
    mode: Literal["velocity", "wheels"] = "velocity"
    wheel_base_m: SFloat | None = Field(None, gt=0.0, le=100.0)
    wheel_radius_m: SFloat | None = Field(None, gt=0.0, le=100.0)
    #: The robot must answer each command with ``A <seq>``; no answer for ``ack_timeout_s`` fails it.
    require_ack: SBool = False
    ack_timeout_s: SFloat = Field(1.0, gt=0.0, le=60.0)

    @model_validator(mode="after")
    def _wheels(self) -> SerialLinkConfig:
        wheel = {"wheel_base_m", "wheel_radius_m"}
        if self.mode == "wheels":
            missing = sorted(k for k in wheel if getattr(self, k) is None)
            if missing:
                raise ValueError(f'{", ".join(missing)}: required with mode = "wheels"')
        elif wheel & self.model_fields_set:
            raise ValueError(
                f'{", ".join(sorted(wheel & self.model_fields_set))}: only used with mode = "wheels"'
            )
        return self


class NoLinkConfig(_LinkBase):
    """``kind = "none"``: commands go nowhere (a robot that is only tracked)."""

    kind: Literal["none"]


class LogLinkConfig(_LinkBase):
    """``kind = "log"``: every command sent is written to the log (a dry run)."""

    kind: Literal["log"]


LinkConfig = Annotated[
    DdsLinkConfig | ZenohLinkConfig | SerialLinkConfig | NoLinkConfig | LogLinkConfig,
    Field(discriminator="kind"),
]
#: Every link ``kind``.
LINK_KINDS = ("dds", "zenoh", "serial", "none", "log")


def dds_topic(link: DdsLinkConfig, name: str | None = None) -> str:
    """The DDS topic of a ROS 2 topic under the link's namespace: ``rt/<namespace>/<name>``."""
    return "rt/" + ros_name(link.namespace, link.topic if name is None else name)


class LiveCameraConfig(_Strict):
    """``[camera]``: where frames come from and what to ask of the device."""

    #: A device index (``0``), a video file, a folder of images, or a URL (``rtsp://``, ``http://``).
    source: SInt | Annotated[SStr, Field(min_length=1, max_length=4096)]
    width_px: SInt | None = Field(None, gt=0, le=16384)
    height_px: SInt | None = Field(None, gt=0, le=16384)
    fps: SFloat | None = Field(None, gt=0.0, le=1000.0)
    #: A calibration.json with a ``lens`` (``pixelpath calibrate lens``): frames are undistorted.
    lens_path: SStr | None = Field(None, min_length=1, max_length=4096)

    @model_validator(mode="after")
    def _size_pair(self) -> LiveCameraConfig:
        if (self.width_px is None) != (self.height_px is None):
            raise ValueError("give both width_px and height_px, or neither")
        if isinstance(self.source, int) and self.source < 0:
            raise ValueError(f"source: a device index must be >= 0, got {self.source}")
        return self


class LiveNetworkCameraConfig(LiveCameraConfig):
    """``[[cameras]]``: one camera of a network, read by its own ``pixelpath camera-node``
    (``docs/live.md``, "Several cameras, several processes")."""

    name: Name
    #: Its calibration.json (``pixelpath calibrate``); not given with ``[calibration] source =
    #: "lab"`` (the model of the ``[[lab.cameras]]`` entry of the same name).
    calibration: SStr | None = Field(None, min_length=1, max_length=4096)


class CameraBusConfig(_Strict):
    """``[network]``: the Zenoh session between the camera nodes and the controller."""

    #: The controller listens here, every camera node connects here (``tcp/HOST:PORT``).
    endpoint: Endpoint
    #: Keys are ``<key_prefix>/camera/<name>/frames``.
    key_prefix: SStr = Field("pixelpath", min_length=1, max_length=200)
    #: A camera whose frames stop for this long is lost (the loop's steps stop waiting for it) [s].
    camera_timeout_s: SFloat = Field(0.25, gt=0.0, le=60.0)
    #: How long a step waits, after a camera's frame, for the other live cameras' frames [s];
    #: default half a camera period.
    gather_s: SFloat | None = Field(None, gt=0.0, le=10.0)
    #: ``pixelpath calibrate network``'s network.json (the pair homographies), with calibration
    #: files; not given with ``[calibration] source = "lab"``.
    homographies: SStr | None = Field(None, min_length=1, max_length=4096)

    @model_validator(mode="after")
    def _names(self) -> CameraBusConfig:
        _check_namespace(self.key_prefix, "key_prefix")
        return self


class LiveCalibrationConfig(_Strict):
    """``[calibration]``: the image model (calibration.json of ``pixelpath calibrate``).

    ``source = "lab"`` takes the exact model of the ``[lab]`` camera instead (the virtual lab only).
    """

    source: Literal["file", "lab"] = "file"
    path: SStr | None = Field(None, min_length=1, max_length=4096)

    @model_validator(mode="after")
    def _path_for_file(self) -> LiveCalibrationConfig:
        if self.source == "file" and self.path is None:
            raise ValueError('path: required (calibration.json), or source = "lab" with a [lab]')
        if self.source == "lab" and self.path is not None:
            raise ValueError('path: only used with source = "file"')
        return self


class SupervisorTimeouts(_Strict):
    """``[supervisor]``: the watchdogs of :class:`~pixelpath.runtime.SupervisorConfig`."""

    lost_after_s: SFloat = Field(0.2, gt=0.0, le=60.0)
    frame_timeout_s: SFloat = Field(0.5, gt=0.0, le=60.0)
    #: A frame not there one camera period plus this after the previous one is overdue: every
    #: robot is held at zero until it comes [s] (the camera's jitter allowance, ``docs/live.md``).
    overdue_margin_s: SFloat = Field(0.03, ge=0.0, le=1.0)


class RecordingConfig(_Strict):
    """``[recording]``: the MCAP file a run writes (``docs/live.md``)."""

    enabled: SBool = True
    path: SStr = Field("run.mcap", min_length=1, max_length=4096)
    #: Keep one camera frame in this many (1: every frame); measurements are always kept.
    frame_every: SInt = Field(1, ge=1, le=10_000)
    jpeg_quality: SInt = Field(80, ge=1, le=100)


class LiveRobotConfig(_Strict):
    """``[[robots]]``: one robot: its marker, limits, link and optional task."""

    name: Name
    marker_id: SInt = Field(ge=0, le=100_000)
    #: With ``[[cameras]]``: the home camera, whose image its task is in (default the first).
    camera: Name | None = None
    max_speed_mps: SFloat = Field(0.5, ge=1e-3, le=20)
    max_turn_radps: SFloat = Field(2.0, ge=1e-3, le=100)
    max_accel_mps2: SFloat = Field(1.0, ge=1e-3, le=100)
    controller: ControllerConfig | None = None
    link: LinkConfig
    task: ReferenceConfig | None = None


class LabRobotConfig(_Strict):
    """``[[lab.robots]]``: a simulated robot's start, by the name of a ``[[robots]]`` entry."""

    name: Name
    start_px: tuple[PxCoord, PxCoord] | None = None
    start_m: tuple[MCoord, MCoord] | None = None
    heading_deg: SFloat = Field(90.0, ge=-3600, le=3600)

    @model_validator(mode="after")
    def _one_start(self) -> LabRobotConfig:
        if self.start_px is not None and self.start_m is not None:
            raise ValueError("give exactly one of start_px and start_m, not both")
        return self


class LabConfig(_Strict):
    """``[lab]``: the virtual world of ``pixelpath lab`` (``docs/live.md``)."""

    camera: CameraConfig = CameraConfig()
    #: With ``[[cameras]]``: each camera's pose and optics (the scenario's ``[[cameras]]`` table),
    #: by the name of a ``[[cameras]]`` entry; the lab serves one stream per camera.
    cameras: list[NetworkCameraConfig] = Field(default_factory=list, max_length=16)
    robots: list[LabRobotConfig] = Field(default_factory=list, max_length=200)
    host: SStr = Field("127.0.0.1", min_length=1, max_length=200)
    #: TCP port of the MJPEG stream; 0 picks a free one (written to ``ready_file``).
    port: SInt = Field(0, ge=0, le=65535)
    fps: SFloat = Field(30.0, ge=1.0, le=240.0)
    #: A simulated robot that hears no command for this long stops [s].
    robot_timeout_s: SFloat = Field(0.5, gt=0.0, le=60.0)
    #: Physics steps per second (commands are integrated exactly between steps).
    physics_hz: SFloat = Field(200.0, ge=10.0, le=10_000.0)
    #: JSON written when the lab is ready (stream URL, serial pty paths, DDS/Zenoh endpoints).
    ready_file: SStr | None = Field(None, min_length=1, max_length=4096)
    #: CSV of the ground truth (time, each robot's pose and received command); None: not written.
    truth_path: SStr | None = Field(None, min_length=1, max_length=4096)
    #: CSV of every command received (arrival time, robot, values); None: not written.
    commands_path: SStr | None = Field(None, min_length=1, max_length=4096)
    #: Rendering (as the scenario's rendered sensing).
    blur_px: SFloat = Field(0.6, ge=0, le=10)
    image_noise_grey: SFloat = Field(2.0, ge=0, le=50)
    jpeg_quality: SInt = Field(90, ge=1, le=100)
    seed: SInt = Field(0, ge=0, le=2**63 - 1)

    @model_validator(mode="after")
    def _physical(self) -> LabConfig:
        if self.camera.ground_to_image is not None:
            raise ValueError(
                "camera.ground_to_image: the lab renders frames, it needs the physical camera "
                "(focal_px, height_m, tilt_deg, ...)"
            )
        if self.camera.motion is not None:
            raise ValueError("camera.motion: the lab's camera is fixed")
        for k, c in enumerate(self.cameras):
            if c.ground_to_image is not None or c.motion is not None:
                raise ValueError(
                    f"cameras[{k}]: the lab renders fixed physical cameras (focal_px, height_m, "
                    "tilt_deg, origin_m, ...): no ground_to_image, no motion"
                )
        names = [r.name for r in self.robots]
        dup = sorted({n for n in names if names.count(n) > 1})
        if dup:
            raise ValueError(f"robots: {dup[0]!r} appears more than once")
        return self


class LiveConfig(_Strict):
    """The whole live config file."""

    camera: LiveCameraConfig
    calibration: LiveCalibrationConfig
    markers: MarkersConfig = MarkersConfig()
    detector: DetectorOptionsConfig = DetectorOptionsConfig()
    controller: ControllerConfig = ControllerConfig()
    observer: ObserverConfig = ObserverConfig()
    supervisor: SupervisorTimeouts = SupervisorTimeouts()
    recording: RecordingConfig = RecordingConfig()
    safety: SafetyFilterConfig = SafetyFilterConfig()
    robots: list[LiveRobotConfig] = Field(min_length=1, max_length=200)
    lab: LabConfig | None = None
    #: A camera network (``docs/live.md``, "Several cameras, several processes").
    cameras: list[LiveNetworkCameraConfig] = Field(default_factory=list, max_length=16)
    network: CameraBusConfig | None = None
    handoff: HandoffConfig | None = None

    @model_validator(mode="before")
    @classmethod
    def _first_camera(cls, data: Any) -> Any:
        """With ``[[cameras]]``, ``[camera]`` and ``[calibration]`` default to the first camera's."""
        from pixelpath.live.network_schema import network_defaults

        return network_defaults(data)

    @model_validator(mode="after")
    def _network(self) -> LiveConfig:
        from pixelpath.live.network_schema import check_network_config

        check_network_config(self)
        return self

    @model_validator(mode="after")
    def _consistent(self) -> LiveConfig:
        n_ids, _ = ARUCO_DICTIONARIES[self.markers.dictionary]
        names: dict[str, int] = {}
        ids: dict[int, int] = {}
        ports: dict[str, int] = {}
        for i, r in enumerate(self.robots):
            if r.name in names:
                raise ValueError(
                    f"robots[{i}].name: {r.name!r} is already robots[{names[r.name]}]'s"
                )
            names[r.name] = i
            if r.marker_id in ids:
                raise ValueError(
                    f"robots[{i}].marker_id: {r.marker_id} is already used by robots[{ids[r.marker_id]}]"
                )
            ids[r.marker_id] = i
            if r.marker_id >= n_ids:
                raise ValueError(
                    f"robots[{i}].marker_id: must be < {n_ids} for {self.markers.dictionary}, "
                    f"got {r.marker_id}"
                )
            if isinstance(r.link, SerialLinkConfig):
                if r.link.port in ports:
                    raise ValueError(
                        f"robots[{i}].link.port: {r.link.port!r} is already robots[{ports[r.link.port]}]'s"
                    )
                ports[r.link.port] = i
        if self.calibration.source == "lab" and self.lab is None:
            raise ValueError('calibration.source: "lab" needs a [lab] table')
        if self.lab is not None:
            for j, lr in enumerate(self.lab.robots):
                if lr.name not in names:
                    raise ValueError(
                        f"lab.robots[{j}].name: {lr.name!r} is not one of the [[robots]] "
                        f"({', '.join(names)})"
                    )
        return self

    def robot(self, name: str) -> LiveRobotConfig:
        """The ``[[robots]]`` entry called ``name``; :class:`ConfigError` if there is none."""
        for r in self.robots:
            if r.name == name:
                return r
        raise ConfigError(
            f"robot: must be one of {', '.join(r.name for r in self.robots)}, got {name!r}"
        )


_TAGS = {"dds", "zenoh", "serial", "none", "log", "circle", "ellipse", "figure8", "waypoints"}


def _field(loc: tuple[Any, ...]) -> str:
    parts: list[str] = []
    for i, item in enumerate(loc):
        if i >= 1 and loc[i - 1] in {"link", "task"} and isinstance(item, str) and item in _TAGS:
            continue  # a discriminated union's tag
        if item in {"int", "str"} and i >= 1 and loc[i - 1] == "source":
            continue  # the branches of camera.source
        if isinstance(item, int):
            parts[-1:] = [f"{parts[-1]}[{item}]"] if parts else [f"[{item}]"]
        else:
            parts.append(str(item))
    return ".".join(parts)


def _one_line(exc: ValidationError, source: str) -> ConfigError:
    errors = exc.errors()
    first = errors[0]
    loc = tuple(first["loc"])
    more = f" (and {len(errors) - 1} more)" if len(errors) > 1 else ""
    if first["type"] == "union_tag_not_found":
        kinds = (
            LINK_KINDS
            if loc and loc[-1] == "link"
            else ("circle", "ellipse", "figure8", "waypoints")
        )
        what = f"missing 'kind' (one of {', '.join(kinds)})"
    elif loc[-2:-1] == ("source",) and loc[-1] in {"int", "str"}:
        what = f"must be a device index or a path/URL string, got {_short(first.get('input'))}"
        more = ""
    else:
        what = _describe(first)
    name = _field(loc)
    return ConfigError(f"{source}: {name}: {what}{more}" if name else f"{source}: {what}{more}")


def parse_live_config(data: dict[str, Any], source: str = "live config") -> LiveConfig:
    """Validate a parsed live config TOML document; raises :class:`ConfigError` (one line)."""
    try:
        return LiveConfig.model_validate(data)
    except ValidationError as exc:
        raise _one_line(exc, source) from None
    except RecursionError:
        raise ConfigError(f"{source}: nested too deeply") from None


def lab_camera(lab: LabConfig) -> PinholeCamera:
    """The lab's virtual camera (``[lab.camera]``, always physical); :class:`ConfigError` if bad."""
    c = lab.camera
    try:
        camera = PinholeCamera(
            c.width_px, c.height_px, c.focal_px, c.height_m, c.tilt_deg, c.yaw_deg, c.roll_deg
        )
    except ConfigError as exc:
        raise ConfigError(f"lab.camera: {exc}") from None
    if not camera.sees_ground_everywhere():
        raise ConfigError(
            f"lab.camera.tilt_deg: the camera does not see the ground in the whole image at tilt "
            f"{c.tilt_deg:g}°; reduce the tilt"
        )
    return camera


def lab_image_model(config: LiveConfig) -> ImageModel:
    """The exact image model of the lab camera for the markers' plane (``calibration.source = "lab"``).

    The detector measures the marker centre, ``markers.height_m`` above the floor, so the model is
    that plane's (as in the scenario's rendered sensing). With a camera network: the first camera's
    (``[camera]`` is the first camera's; :mod:`pixelpath.live.network` has every camera's).
    """
    if config.lab is None:
        raise ConfigError('calibration.source: "lab" needs a [lab] table')
    camera = lab_camera(config.lab)
    if config.cameras and config.lab.cameras:
        from pixelpath.scenario.cameras import _camera

        first = config.cameras[0].name
        j, lc = next((j, c) for j, c in enumerate(config.lab.cameras) if c.name == first)
        pinhole = _camera(lc, f"lab.cameras[{j}]").camera
        assert pinhole is not None  # the lab's cameras are physical (checked by the schema)
        camera = pinhole
    g = camera.plane_to_image(config.markers.height_m)
    w, h = camera.width_px, camera.height_px
    return ImageModel.from_ground_to_image(g, ((w - 1) / 2.0, (h - 1) / 2.0))


def task_from_config(
    task: ReferenceConfig, *, image_size_px: tuple[int, int], where: str = "task"
) -> Task:
    """The runtime task of a ``task`` table: a waypoint path or a timed curve (image pixels).

    Curves without ``center_px`` are centred in the image. A waypoint path with ``end =
    "tangent"`` starts along the image's +v axis (the live robot's start heading is not known
    before the first frame). Raises :class:`ConfigError` naming ``where``.
    """
    from pixelpath.geometry.homography import Homography
    from pixelpath.scenario.resolve import _build_path, _build_reference

    w, h = image_size_px
    if isinstance(task, WaypointsConfig):
        path = _build_path(task, RobotConfig(), Homography(np.eye(3)), (w, h), "config", where)
        return PathTask(path, task.speed_px_s, task.timing, task.decel_px_s2)
    center = ((w - 1) / 2.0, (h - 1) / 2.0)
    return CurveTask(_build_reference(task, center))
