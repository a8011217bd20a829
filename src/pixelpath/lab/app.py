"""``pixelpath lab``: a virtual world that ``pixelpath run`` drives as it would drive the real one.

The lab reads the same config file as ``run``. For each ``[[robots]]`` entry it starts a simulated
unicycle (:class:`~pixelpath.lab.world.LabWorld`) that listens on that robot's link — a DDS
subscriber on ``rt/<namespace>/cmd_vel``, a Zenoh subscriber on the link's key expression, or the
far end of a pseudo-terminal whose device the lab links at the serial ``port`` path — and applies the
robot-side timeout itself. A virtual overhead camera (``[lab.camera]``, drawn by
:class:`pixelpath.sim.render.Renderer` with each robot's marker) is served as an MJPEG stream on
``[lab] host:port``. When everything listens, the lab writes its *ready file* (JSON: the stream URL,
the pty devices, the truth file) and prints the stream URL; the ground truth (time, each robot's
true pose, its marker in the image and the command it applies) goes to ``[lab] truth_path``.

With a camera network (``[[cameras]]`` and ``[[lab.cameras]]``) every camera is rendered from its
own pose at the same instant and served as its own stream, ``/<name>/stream.mjpg`` (the ready file's
``streams``); the truth's image position is then in each robot's home camera's image.

Threads: a physics thread steps the world at ``physics_hz``, a render thread draws and publishes
frames at ``fps``; the listeners run in their middleware's threads. :meth:`Lab.close` stops them all.
"""

from __future__ import annotations

import contextlib
import json
import math
import os
import sys
import threading
import time
from dataclasses import dataclass, field
from functools import partial
from pathlib import Path
from typing import Any, TextIO

import numpy as np

from pixelpath._types import FloatArray
from pixelpath.errors import ConfigError
from pixelpath.geometry.camera import PinholeCamera
from pixelpath.lab.stream import MjpegServer
from pixelpath.lab.world import LabWorld
from pixelpath.live.config import (
    DdsLinkConfig,
    LabConfig,
    LiveConfig,
    SerialLinkConfig,
    ZenohLinkConfig,
    dds_topic,
    lab_camera,
)

__all__ = [
    "COMMAND_COLUMNS",
    "TRUTH_COLUMNS",
    "Lab",
    "LabReady",
    "lab_start_poses",
    "read_ready_file",
]

#: Columns of the truth CSV.
TRUTH_COLUMNS = (
    "t_s",
    "frame",
    "robot",
    "x_m",
    "y_m",
    "heading_rad",
    "u_px",
    "v_px",
    "speed_mps",
    "turn_radps",
    "timed_out",
    "received",
)


#: Columns of the command log (one row per command received, at its arrival).
COMMAND_COLUMNS = ("t_s", "robot", "speed_mps", "turn_radps")


@dataclass(frozen=True, slots=True)
class LabReady:
    """What the ready file says (``docs/live.md``)."""

    stream_url: str
    frame_url: str
    pid: int
    robots: dict[str, dict[str, Any]]
    truth_path: str | None
    started_s: float
    commands_path: str | None = None
    #: With a camera network: each camera's stream URL, by name.
    streams: dict[str, str] = field(default_factory=dict)

    def to_json(self) -> str:
        return json.dumps(
            {
                "stream_url": self.stream_url,
                "frame_url": self.frame_url,
                "pid": self.pid,
                "robots": self.robots,
                "truth_path": self.truth_path,
                "commands_path": self.commands_path,
                "started_s": self.started_s,
                "streams": self.streams,
            },
            indent=2,
        )


#: Pre-drawn sensor-noise fields, and the margin by which each frame's window is shifted [px].
NOISE_FIELDS, NOISE_MARGIN = 8, 32


def _noise_pool(width: int, height: int, sigma: float, seed: int) -> Any:
    """``NOISE_FIELDS`` fields of Gaussian sensor noise [grey levels], shape (K, H + m, W + m).

    Drawing a fresh 1280x720 field per frame is a third of a frame's rendering; the lab adds a
    window of one of these at a random offset instead (white noise of the same level in every
    frame; the fields repeat, at offsets no tracker can predict).
    """
    if sigma <= 0.0:
        return None
    rng = np.random.default_rng([seed, 0x6E6F697365])
    shape = (NOISE_FIELDS, height + NOISE_MARGIN, width + NOISE_MARGIN)
    return sigma * rng.standard_normal(shape, dtype=np.float32)


def read_ready_file(path: str | os.PathLike[str], *, timeout_s: float = 30.0) -> LabReady:
    """Wait for a lab's ready file (written atomically once everything listens) and read it.

    Raises
    ------
    TransportError
        No ready file within ``timeout_s`` (the lab did not start), or one that is not the lab's.
    """
    from pixelpath.errors import TransportError

    p = Path(path)
    deadline = time.monotonic() + timeout_s
    while not p.exists():
        if time.monotonic() > deadline:
            raise TransportError(
                f"lab: no ready file {p} after {timeout_s:g} s (is the lab running?)"
            )
        time.sleep(0.02)
    try:
        doc = json.loads(p.read_text(encoding="utf-8"))
        return LabReady(
            stream_url=str(doc["stream_url"]),
            frame_url=str(doc["frame_url"]),
            pid=int(doc["pid"]),
            robots=dict(doc["robots"]),
            truth_path=doc["truth_path"],
            started_s=float(doc["started_s"]),
            commands_path=doc.get("commands_path"),
            streams={str(k): str(v) for k, v in dict(doc.get("streams") or {}).items()},
        )
    except (OSError, ValueError, KeyError, TypeError) as exc:
        raise TransportError(f"lab: {p}: not a lab ready file ({exc})"[:300]) from None


def lab_start_poses(
    config: LiveConfig, camera: PinholeCamera, homes: dict[str, PinholeCamera] | None = None
) -> FloatArray:
    """Each robot's start pose ``[x_m, y_m, heading_rad]`` on the floor, shape (R, 3).

    From ``[[lab.robots]]`` by name (``start_px`` is where the *marker* is seen in the image: of
    ``camera``, or of the robot's home camera in ``homes``); a robot without an entry starts at the
    image centre, the next ones 0.4 m apart along x.
    """
    lab = config.lab
    assert lab is not None
    by_name = {r.name: r for r in lab.robots}
    poses = []
    unnamed = 0
    for r in config.robots:
        if homes is not None:
            camera = homes[r.name]
        marker_plane = camera.plane_to_image(config.markers.height_m)
        w, h = camera.width_px, camera.height_px
        centre = marker_plane.inverse.apply(np.array([(w - 1) / 2.0, (h - 1) / 2.0]))
        entry = by_name.get(r.name)
        if entry is None:
            xy = centre + np.array([0.4 * unnamed, 0.0])
            unnamed += 1
            heading = math.pi / 2
        else:
            heading = math.radians(entry.heading_deg)
            if entry.start_m is not None:
                xy = np.array(entry.start_m, dtype=np.float64)
            elif entry.start_px is not None:
                xy = marker_plane.inverse.apply(np.array(entry.start_px, dtype=np.float64))
            else:
                xy = centre
        px = marker_plane.apply(xy)
        if not (0.0 <= px[0] <= w - 1 and 0.0 <= px[1] <= h - 1):
            raise ConfigError(
                f"lab.robots: {r.name} starts outside the {w}x{h} image (at "
                f"[{px[0]:.0f}, {px[1]:.0f}] px)"
            )
        poses.append([float(xy[0]), float(xy[1]), heading])
    return np.array(poses, dtype=np.float64)


@dataclass
class _Truth:
    stream: TextIO | None
    rows: int = 0
    lock: threading.Lock = field(default_factory=threading.Lock)


class Lab:
    """The virtual lab of a live config (``[lab]`` required).

    Parameters
    ----------
    config : LiveConfig
    base_dir : Path
        Where relative paths of the config (``ready_file``, ``truth_path``) are.
    port, ready_file, truth_path : optional overrides of ``[lab]`` (the CLI's flags).
    """

    def __init__(
        self,
        config: LiveConfig,
        *,
        base_dir: Path = Path("."),
        port: int | None = None,
        ready_file: str | None = None,
        truth_path: str | None = None,
        commands_path: str | None = None,
    ) -> None:
        if config.lab is None:
            raise ConfigError("lab: the config has no [lab] table (the virtual world)")
        self.config = config
        self.lab: LabConfig = config.lab
        self.base_dir = base_dir
        self.port = self.lab.port if port is None else port
        self.ready_file = self._path(ready_file if ready_file is not None else self.lab.ready_file)
        self.truth_path = self._path(truth_path if truth_path is not None else self.lab.truth_path)
        self.commands_path = self._path(
            commands_path if commands_path is not None else self.lab.commands_path
        )
        self.names = [r.name for r in config.robots]
        self.marker_ids = [r.marker_id for r in config.robots]
        #: The rendered cameras: ``(name, camera)``; one unnamed camera without a network.
        self.cameras: list[tuple[str | None, PinholeCamera]]
        homes: dict[str, PinholeCamera] | None = None
        if config.cameras:
            from pixelpath.live.network import lab_network

            net = lab_network(config, marker_plane=False)
            self.cameras = [(c.name, c.camera) for c in net.cameras if c.camera is not None]
            by_name = dict(self.cameras)
            first = config.cameras[0].name
            homes = {r.name: by_name[r.camera or first] for r in config.robots}
        else:
            self.cameras = [(None, lab_camera(self.lab))]
        self.camera = self.cameras[0][1]
        self.marker_plane = self.camera.plane_to_image(config.markers.height_m)
        # the truth's image position: in each robot's home camera (the one camera without a network)
        self._truth_planes = [
            (
                self.marker_plane
                if homes is None
                else homes[n].plane_to_image(config.markers.height_m)
            )
            for n in self.names
        ]
        self.world = LabWorld(
            self.names,
            lab_start_poses(config, self.camera, homes),
            timeout_s=self.lab.robot_timeout_s,
            on_command=self._log_command,
        )
        self._commands = _Truth(None)
        self._stop = threading.Event()
        self._threads: list[threading.Thread] = []
        self._listeners: list[Any] = []
        self._server: MjpegServer | None = None
        self._truth = _Truth(None)
        self.frames_rendered = 0
        self.frames_late = 0
        self.render_errors = 0
        self.endpoints: dict[str, dict[str, Any]] = {}
        self.ready: LabReady | None = None

    def _path(self, p: str | None) -> Path | None:
        if p is None:
            return None
        q = Path(p).expanduser()
        return q if q.is_absolute() else self.base_dir / q

    # ------------------------------------------------------------------ life cycle
    def start(self) -> LabReady:
        """Open the stream, the listeners and the truth file, start the threads, write the ready
        file; on any failure everything opened so far is closed again."""
        try:
            return self._start()
        except BaseException:
            self.close()
            raise

    def _start(self) -> LabReady:
        from pixelpath.sim.render import Renderer

        mk = self.config.markers
        self._renderers = [
            Renderer(
                cam.width_px,
                cam.height_px,
                marker_dictionary=mk.dictionary,
                marker_size_m=mk.size_m,
                marker_height_m=mk.height_m,
                body_radius_m=mk.body_radius_m,
                blur_px=self.lab.blur_px,
                noise_sigma=0.0,  # added from the pool below
                jpeg_quality=100,  # the stream's own JPEG is the only compression
            )
            for _, cam in self.cameras
        ]
        w_max = max(cam.width_px for _, cam in self.cameras)
        h_max = max(cam.height_px for _, cam in self.cameras)
        self._noise = _noise_pool(w_max, h_max, self.lab.image_noise_grey, self.lab.seed)
        for r in self.config.robots:
            self._listen(r.name, r.link)
        if self.truth_path is not None:
            self.truth_path.parent.mkdir(parents=True, exist_ok=True)
            stream = self.truth_path.open("w", encoding="utf-8", newline="")
            stream.write(",".join(TRUTH_COLUMNS) + "\n")
            self._truth = _Truth(stream)
        if self.commands_path is not None:
            self.commands_path.parent.mkdir(parents=True, exist_ok=True)
            stream = self.commands_path.open("w", encoding="utf-8", newline="")
            stream.write(",".join(COMMAND_COLUMNS) + "\n")
            self._commands = _Truth(stream)
        channels = [n for n, _ in self.cameras if n is not None]
        self._server = MjpegServer(self.lab.host, self.port, channels=channels)
        self._render_once(time.monotonic())  # a frame is there before anyone is told to look
        for target, name in ((self._physics, "lab-physics"), (self._render_loop, "lab-render")):
            t = threading.Thread(target=target, name=name, daemon=True)
            t.start()
            self._threads.append(t)
        ready = LabReady(
            stream_url=self._server.url,
            frame_url=self._server.frame_url,
            pid=os.getpid(),
            robots=self.endpoints,
            truth_path=None if self.truth_path is None else str(self.truth_path),
            commands_path=None if self.commands_path is None else str(self.commands_path),
            started_s=time.monotonic(),
            streams={n: self._server.channel_url(n) for n in channels},
        )
        if self.ready_file is not None:
            from pixelpath.io.atomic import atomic_write_text

            self.ready_file.parent.mkdir(parents=True, exist_ok=True)
            atomic_write_text(self.ready_file, ready.to_json() + "\n")
        self.ready = ready
        return ready

    def _listen(self, name: str, link: Any) -> None:
        info: dict[str, Any] = {"kind": link.kind}
        world = self.world

        def on_command(v: float, w: float, _name: str = name) -> None:
            world.command(_name, v, w)

        if isinstance(link, DdsLinkConfig):
            from pixelpath.links.dds import DdsCommandListener

            self._listeners.append(DdsCommandListener.from_config(link, on_command))
            info.update(topic=dds_topic(link), domain_id=link.domain_id)
        elif isinstance(link, ZenohLinkConfig):
            from pixelpath.links.zenoh import ZenohCommandListener, key_expression

            self._listeners.append(ZenohCommandListener.from_config(link, on_command))
            info.update(key=key_expression(link))
        elif isinstance(link, SerialLinkConfig):
            from pixelpath.lab.serial_robot import PtyRobot

            robot = PtyRobot(
                Path(link.port).expanduser(),
                on_command,
                on_heartbeat=partial(world.heartbeat, name),
                mode=link.mode,
                wheel_base_m=link.wheel_base_m,
                wheel_radius_m=link.wheel_radius_m,
            )
            self._listeners.append(robot)
            info.update(port=str(robot.link_path), device=robot.device)
        self.endpoints[name] = info

    def run(self, duration_s: float | None = None) -> None:
        """Block until :meth:`stop` (or ``duration_s``); Ctrl-C propagates (then :meth:`close`)."""
        end = math.inf if duration_s is None else time.monotonic() + duration_s
        while not self._stop.is_set():
            remaining = end - time.monotonic()
            if remaining <= 0:
                break
            self._stop.wait(min(remaining, 0.2))

    def stop(self) -> None:
        self._stop.set()

    def close(self) -> None:
        """Stop the threads, the stream and the listeners; remove the ready file (idempotent)."""
        self._stop.set()
        for t in self._threads:
            t.join(timeout=2.0)
        self._threads = []
        for listener in self._listeners:
            with contextlib.suppress(Exception):
                listener.close()
        self._listeners = []
        if self._server is not None:
            self._server.close()
            self._server = None
        for log in (self._truth, self._commands):
            with log.lock:
                if log.stream is not None:
                    log.stream.close()
                    log.stream = None
        if self.ready_file is not None and self.ready is not None:
            with contextlib.suppress(OSError):
                self.ready_file.unlink()

    def __enter__(self) -> Lab:
        self.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    # ------------------------------------------------------------------ threads
    def _physics(self) -> None:
        period = 1.0 / self.lab.physics_hz
        last = time.monotonic()
        next_t = last + period
        while not self._stop.is_set():
            delay = next_t - time.monotonic()
            if delay > 0:
                self._stop.wait(delay)
            now = time.monotonic()
            self.world.step(now - last)
            last = now
            next_t = max(next_t + period, now)

    def _render_loop(self) -> None:
        period = 1.0 / self.lab.fps
        next_t = time.monotonic() + period
        while not self._stop.is_set():
            delay = next_t - time.monotonic()
            if delay > 0:
                self._stop.wait(delay)
                if self._stop.is_set():
                    return
            now = time.monotonic()
            if now - next_t > period:
                self.frames_late += 1
            try:
                self._render_once(now)
            except Exception as exc:  # a frame that fails is skipped; the stream goes on
                self.render_errors += 1
                if self.render_errors == 1:
                    print(
                        f"pixelpath lab: a frame failed: {exc}"[:300], file=sys.stderr, flush=True
                    )
            next_t = max(next_t + period, time.monotonic() - period)

    def _render_once(self, t_s: float) -> None:
        import cv2

        states = self.world.states()
        poses = np.array([s.pose for s in states])
        rng = np.random.default_rng([self.lab.seed, self.frames_rendered])
        jpegs = []
        for (name, camera), renderer in zip(self.cameras, self._renderers, strict=True):
            frame = renderer.render(camera.world_to_image, poses, self.marker_ids, rng)
            image: Any = frame.image
            if self._noise is not None:
                h, w = image.shape
                k, dy, dx = (
                    int(x) for x in rng.integers(0, [len(self._noise), NOISE_MARGIN, NOISE_MARGIN])
                )
                image = cv2.add(image, self._noise[k, dy : dy + h, dx : dx + w], dtype=cv2.CV_8U)
            q = [cv2.IMWRITE_JPEG_QUALITY, self.lab.jpeg_quality]
            ok, buf = cv2.imencode(".jpg", image, q)
            if not ok:  # pragma: no cover - OpenCV's JPEG encoder does not fail on a grey image
                return
            jpegs.append((name, buf.tobytes()))
        n = self.frames_rendered
        self.frames_rendered += 1
        if self._server is not None:
            for name, jpeg in jpegs:
                self._server.publish(jpeg, t_s, name)
        self._log_truth(t_s, n, states)

    def _log_command(self, t_s: float, name: str, speed_mps: float, turn_radps: float) -> None:
        log = self._commands
        with log.lock:
            if log.stream is None:
                return
            log.stream.write(f"{t_s:.6f},{name},{speed_mps:.9g},{turn_radps:.9g}\n")
            log.rows += 1
            if log.rows % 20 == 0:
                log.stream.flush()

    def _log_truth(self, t_s: float, frame: int, states: list[Any]) -> None:
        with self._truth.lock:
            stream = self._truth.stream
            if stream is None:
                return
            xy = np.array([s.pose[:2] for s in states])
            px = [g.apply(p).tolist() for g, p in zip(self._truth_planes, xy, strict=True)]
            for s, (u, v) in zip(states, px, strict=True):
                x, y, th = s.pose
                stream.write(
                    f"{t_s:.6f},{frame},{s.name},{x:.6f},{y:.6f},{th:.6f},{u:.3f},{v:.3f},"
                    f"{s.speed_mps:.6f},{s.turn_radps:.6f},{int(s.timed_out)},{s.received}\n"
                )
            self._truth.rows += len(states)
            if frame % 10 == 0:
                stream.flush()
