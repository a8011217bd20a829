"""``pixelpath run LIVE.toml``: camera → markers → the loop → robot links, until stopped.

The command only assembles the ports — :class:`~pixelpath.live.camera.CameraStream` behind a
:class:`~pixelpath.runtime.clocks.FrameClock`, :class:`~pixelpath.live.sensing.LiveSource`, the
links' :class:`~pixelpath.links.LinkActuator`, the :class:`~pixelpath.record.mcap.Recorder` — and
hands them to :func:`pixelpath.runtime.run`; it has no loop of its own. Every way out (the end,
Ctrl-C, SIGTERM, an error) goes through the driver's ``stop_all``: every robot is sent zero,
repeatedly for its link's ``stop_repeat_s``, before the links close.

Exit codes (``docs/live.md``): 0 a clean stop (``--duration``, ``--until-arrived``, a video file
or folder that ended), 2 bad input (config, calibration, a camera or link that cannot be opened:
one line, nothing sent), 130 Ctrl-C (SIGINT), 143 SIGTERM, 1 an internal error.
"""

from __future__ import annotations

import argparse
import math
import os
import sys
import time
from collections import deque
from pathlib import Path
from typing import Any

import numpy as np

from pixelpath.cli._console import EXIT_OK, fmt, positive_float
from pixelpath.errors import ConfigError, VisionError

__all__ = ["add_run_parser", "camera_source", "open_camera"]


def add_run_parser(sub: Any) -> None:
    p = sub.add_parser(
        "run",
        help="drive robots from a camera (a live config file)",
        description="Drive the robots of LIVE.toml from its camera until Ctrl-C (docs/live.md); "
        "with [[cameras]], from the measurements its camera nodes publish ('pixelpath "
        "camera-node'). "
        "Exit codes: 0 clean stop, 2 bad input, 130 SIGINT, 143 SIGTERM, 1 internal error.",
    )
    p.add_argument("config", metavar="LIVE.toml", help="the live config file")
    p.add_argument("--duration", type=positive_float, metavar="S", help="stop after S seconds")
    p.add_argument(
        "--until-arrived",
        action="store_true",
        help="stop once every robot with a task has arrived",
    )
    p.add_argument("--record", metavar="PATH", help="write the recording here ([recording] path)")
    p.add_argument("--no-record", action="store_true", help="write no recording")
    p.add_argument(
        "--foxglove",
        action="store_true",
        help="serve the live channels to the Foxglove app on ws://127.0.0.1:8765",
    )
    p.add_argument(
        "--status-every", type=positive_float, default=1.0, metavar="S", help="status line period"
    )
    p.add_argument("--quiet", action="store_true", help="no status lines")
    from pixelpath.cli.console import add_console_options

    add_console_options(p, kind="run")
    p.set_defaults(func=_cmd_run)


def camera_source(config: Any, base_dir: Path) -> str | int:
    """``[camera] source`` with a relative file path resolved against the config's folder."""
    src = config.camera.source
    if isinstance(src, int) or src.isdigit() or "://" in src:
        return src  # type: ignore[no-any-return]
    p = Path(src).expanduser()
    return str(p if p.is_absolute() else base_dir / p)


def open_camera(config: Any, base_dir: Path) -> Any:
    """The config's camera, opened (first frame read); :class:`VisionError` in one line if not."""
    os.environ.setdefault("OPENCV_FFMPEG_LOGLEVEL", "-8")  # FFmpeg's own chatter: one line only
    from pixelpath.live.camera import CameraStream

    cam_cfg = config.camera
    size = None if cam_cfg.width_px is None else (cam_cfg.width_px, cam_cfg.height_px)
    return CameraStream(camera_source(config, base_dir), size_px=size, rate_hz=cam_cfg.fps).start()


class _Status:
    """The live status lines: per robot its state, error, frame rate, latency and command."""

    def __init__(self, camera: Any, clock: Any, every_s: float, quiet: bool) -> None:
        self.camera = camera
        self.clock = clock
        self.every_s = every_s
        self.quiet = quiet
        self.latency_s: deque[float] = deque(maxlen=2000)
        self.all_latency_s: list[float] = []
        self.frame_times: deque[float] = deque(maxlen=300)
        self.next_s = time.monotonic() + every_s
        self.last: Any = None
        self.dropped0: int | None = None  # frames dropped before the first step (start-up)
        self.dropped = 0  # frames dropped between the first and the last step

    def on_step(self, out: Any) -> None:
        now = time.monotonic()
        if self.dropped0 is None:
            self.dropped0 = self.camera.stats.dropped
        self.dropped = self.camera.stats.dropped - self.dropped0
        frame = self.clock.frame
        if frame is not None:
            lat = now - frame.t_capture_s
            self.latency_s.append(lat)
            self.all_latency_s.append(lat)
            self.frame_times.append(frame.t_capture_s)
        self.last = out
        if self.quiet or now < self.next_s:
            return
        self.next_s = now + self.every_s
        print(self.line(out), flush=True)

    def rate_hz(self) -> float:
        t = self.frame_times
        return (len(t) - 1) / (t[-1] - t[0]) if len(t) > 2 and t[-1] > t[0] else math.nan

    def line(self, out: Any) -> str:
        lat = np.median(self.latency_s) * 1e3 if self.latency_s else math.nan
        parts = [
            f"t {out.t_s:7.2f} s  {self.rate_hz():5.1f} Hz  latency {lat:5.1f} ms  "
            f"dropped {self.dropped}"
        ]
        v = out.values
        for i, r in enumerate(out.robots):
            err = float(np.hypot(v[i, 2] - v[i, 6], v[i, 3] - v[i, 7]))
            parts.append(
                f"  {r}: {out.state[i]:<8} err {fmt(err if math.isfinite(err) else None, ' px', 2)}"
                f"  v {v[i, 0]:+.3f} m/s  w {v[i, 1]:+.3f} rad/s"
            )
        return "".join(parts)


def _cmd_run(args: argparse.Namespace) -> int:
    from pixelpath.io.live_config import load_live_config
    from pixelpath.links import actuator_from_config
    from pixelpath.live.build import live_loop, live_tasks, path_polylines
    from pixelpath.live.sensing import LiveSource
    from pixelpath.runtime.clocks import FrameClock

    setup = load_live_config(args.config)
    cfg = setup.config
    if cfg.cameras:  # a camera network: the controller of the camera nodes (cli/run_network.py)
        from pixelpath.cli.run_network import run_network

        return run_network(args, setup)
    record_path: Path | None = None
    if not args.no_record and (args.record is not None or cfg.recording.enabled):
        record_path = Path(args.record) if args.record else setup.resolve(cfg.recording.path)
        if record_path.is_dir() or not record_path.parent.is_dir():
            raise ConfigError(f"--record: {record_path}: not a file in an existing folder")
    camera = open_camera(
        cfg, setup.base_dir
    )  # before any link: an unreachable camera sends nothing
    try:
        h, w = camera.first_shape[:2]
        size = (int(w), int(h))
        loop = live_loop(cfg, setup.image_model, size)
        tasks = live_tasks(cfg, size)
        period = loop.dt_s
        # a frame not there one period + overdue_margin_s after the last one holds every robot
        overdue_s = loop.supervisor.config.frame_overdue_s
        clock = FrameClock(camera, deadline_s=overdue_s or 1.5 * period, every_s=period)
        source = LiveSource.build(
            clock,
            marker_ids={r.name: r.marker_id for r in cfg.robots},
            detector_options=cfg.detector,
            dictionary=cfg.markers.dictionary,
            image_size_px=size,
            lens=setup.lens,
        )
        status = _Status(camera, clock, args.status_every, args.quiet)
        # the console binds its port before any link opens: a port in use sends nothing
        console = _console(args, setup, loop, tasks, source, size)
        try:
            actuator = actuator_from_config(cfg)  # a link that cannot open: one line, nothing sent
        except BaseException:
            if console is not None:
                console.close()
            raise
        recorder = None
        try:
            if record_path is not None or args.foxglove:
                from pixelpath.record.mcap import Recorder

                recorder = Recorder(
                    record_path,
                    config_toml=Path(args.config).read_text(encoding="utf-8"),
                    calibration_json=_calibration_text(setup),
                    config_path=str(args.config),
                    image_every=cfg.recording.frame_every,
                    jpeg_quality=cfg.recording.jpeg_quality,
                    paths_px=path_polylines(tasks),
                    foxglove_server=args.foxglove,
                    image_size_px=size,
                )
            with_task = [i for i, r in enumerate(loop.robots) if tasks.get(str(r)) is not None]
            return _drive(
                args, loop, source, actuator, clock, camera, status, recorder, with_task, console
            )
        finally:
            try:
                actuator.close()
            finally:
                if console is not None:
                    console.close()
                if recorder is not None:
                    recorder.close()
                _summary(camera, clock, status, record_path, args.quiet)
    finally:
        camera.close()


def _drive(
    args: argparse.Namespace,
    loop: Any,
    source: Any,
    actuator: Any,
    clock: Any,
    camera: Any,
    status: _Status,
    recorder: Any,
    with_task: list[int],
    console: Any = None,
) -> int:
    from pixelpath.runtime import run

    on_step = status.on_step
    if console is not None:

        def on_step(out: Any) -> None:  # the status line, then the console (returns at once)
            status.on_step(out)
            console.on_step(out)

    def until(out: Any) -> bool:
        if args.duration is not None and out.t_s >= args.duration:
            return True
        if args.until_arrived and with_task and all(out.state[i] == "arrived" for i in with_task):
            return True
        if camera.error is not None:
            raise VisionError(f"{camera.description}: the camera reader stopped: {camera.error}")
        return bool(camera.ended and camera.kind == "file" and clock.frame is None)

    if recorder is None:
        run(loop, source, actuator, clock, until=until, on_step=on_step)
        return EXIT_OK
    from pixelpath.record.ports import RecordingPorts

    def frame_of() -> tuple[float, Any, Any] | None:
        f = source.last_frame
        if f is None:
            return None
        return f.t_capture_s - clock.t0_s, f.image, source.last_detections

    ports = RecordingPorts(recorder, source, actuator, frame_of=frame_of, loop=loop, then=on_step)
    run(loop, ports.source, ports.actuator, clock, until=until, on_step=ports.on_step)
    return EXIT_OK


def _console(
    args: argparse.Namespace,
    setup: Any,
    loop: Any,
    tasks: Any,
    source: Any,
    size: tuple[int, int],
) -> Any:
    """``--console``: the operator console of this run, serving (None without ``--console``)."""
    if not args.console:
        return None
    from pixelpath.console.live import LiveConsole

    console = LiveConsole(
        setup.config,
        setup.image_model,
        size,
        loop,
        tasks,
        source,
        title=str(args.config),
        host=args.host,
        port=args.port,
        token=args.token,
    )
    console.start()
    print(f"pixelpath console: {console.url}  (Ctrl-C to stop)", flush=True)
    if console.server.security.token is not None and args.token is None:
        print("  the token was generated for this run; open the address above", flush=True)
    return console


def _calibration_text(setup: Any) -> str | None:
    path = setup.config.calibration.path
    if path is None:
        return None
    return setup.resolve(path).read_text(encoding="utf-8")  # type: ignore[no-any-return]


def _summary(camera: Any, clock: Any, status: _Status, record: Path | None, quiet: bool) -> None:
    if quiet:
        return
    lat = np.asarray(status.all_latency_s) * 1e3
    st = camera.stats
    text = (
        f"frames {clock.frame_ticks}, frame-less ticks {clock.empty_ticks}, "
        f"dropped {status.dropped} (while running), reconnects {st.reconnects}, "
        f"overdue {clock.overdue}"
    )
    if clock.gaps_s:
        text += f" (longest frame gap {max(clock.gaps_s) * 1e3:.0f} ms)"
    if lat.size:
        text += (
            f"; capture to command: median {np.median(lat):.1f} ms, "
            f"p99 {np.percentile(lat, 99):.1f} ms"
        )
    if record is not None:
        text += f"; recording {record}"
    print(text, file=sys.stderr, flush=True)
