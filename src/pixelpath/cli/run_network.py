"""``pixelpath run LIVE.toml`` with ``[[cameras]]``: the controller of a camera network.

The ports around the one loop (:func:`pixelpath.runtime.run`): the camera nodes' measurements from
the camera bus (:class:`~pixelpath.live.distributed.NetworkFeed` behind a
:class:`~pixelpath.live.distributed.NetworkClock` and a
:class:`~pixelpath.live.distributed.NetworkSource`), the robots' links
(:class:`~pixelpath.links.LinkActuator`), and the loop of the camera network
(:func:`pixelpath.live.network.network_loop`). Same options, exit codes and stop as the one-camera
``run``; no recording yet (``--record``/``--foxglove`` are refused).
"""

from __future__ import annotations

import argparse
import math
import sys
import time
from collections import deque
from typing import Any

import numpy as np

from pixelpath.cli._console import EXIT_OK, fmt
from pixelpath.errors import ConfigError

__all__ = ["run_network"]


class _NetStatus:
    """Status lines and the latencies of every step (capture and detection to command sent)."""

    def __init__(self, feed: Any, clock: Any, every_s: float, quiet: bool) -> None:
        self.feed = feed
        self.clock = clock
        self.every_s = every_s
        self.quiet = quiet
        self.capture_ms: list[float] = []
        self.detection_ms: list[float] = []
        self.tick_times: deque[float] = deque(maxlen=300)
        self.next_s = time.monotonic() + every_s

    def on_step(self, out: Any) -> None:
        now = time.monotonic()  # the command was sent (run calls on_step after actuator.send)
        frames = self.clock.frames
        if frames:
            self.capture_ms.append(1e3 * (now - max(p.t_capture_s for p in frames)))
            self.detection_ms.append(1e3 * (now - max(p.t_sent_s for p in frames)))
            self.tick_times.append(now)
        if self.quiet or now < self.next_s:
            return
        self.next_s = now + self.every_s
        print(self.line(out), flush=True)

    def line(self, out: Any) -> str:
        t = self.tick_times
        rate = (len(t) - 1) / (t[-1] - t[0]) if len(t) > 2 and t[-1] > t[0] else math.nan
        lat = np.median(self.capture_ms[-300:]) if self.capture_ms else math.nan
        cams = " ".join(f"{n}{'+' if c.alive else '-'}" for n, c in self.feed.cameras.items())
        parts = [f"t {out.t_s:7.2f} s  {rate:5.1f} Hz  latency {lat:5.1f} ms  cameras {cams}"]
        v = out.values
        for i, r in enumerate(out.robots):
            err = float(np.hypot(v[i, 2] - v[i, 6], v[i, 3] - v[i, 7]))
            cam = out.cameras[i] if out.cameras is not None else "-"
            parts.append(
                f"  {r}: {out.state[i]:<8} in {cam}  err "
                f"{fmt(err if math.isfinite(err) else None, ' px', 2)}"
                f"  v {v[i, 0]:+.3f} m/s  w {v[i, 1]:+.3f} rad/s"
            )
        return "".join(parts)

    def summary(self, source: Any, subscriber: Any) -> str:
        clock, feed = self.clock, self.feed
        text = f"frames {source.frames} from {len(feed.cameras)} cameras in {clock.frame_ticks} steps, frame-less ticks {clock.empty_ticks}"
        per = ", ".join(
            f"{n} {c.frames} (late {c.late}, dropped {c.dropped}, lost {c.lost}x)"
            for n, c in feed.cameras.items()
        )
        text += f"; {per}"
        if subscriber is not None and subscriber.rejected:
            text += f"; rejected messages {subscriber.rejected} ({subscriber.last_error})"
        for name, ms in (("capture", self.capture_ms), ("detection", self.detection_ms)):
            if ms:
                a = np.asarray(ms)
                text += (
                    f"; {name} to command: median {np.median(a):.1f} ms, "
                    f"p99 {np.percentile(a, 99):.1f} ms"
                )
        return text


def run_network(args: argparse.Namespace, setup: Any) -> int:
    """The controller of ``setup``'s camera network, until stopped (see the module docstring)."""
    from pixelpath.links import actuator_from_config
    from pixelpath.links.camera_bus import FrameSubscriber
    from pixelpath.live.distributed import NetworkClock, NetworkFeed, NetworkSource
    from pixelpath.live.network import load_network, network_loop, network_tasks
    from pixelpath.runtime import run

    cfg = setup.config
    bus = cfg.network
    assert bus is not None  # the schema requires [network] with [[cameras]]
    if args.record is not None or args.foxglove:
        raise ConfigError(
            "--record/--foxglove: recording a camera network is not supported yet (use --no-record)"
        )
    if cfg.recording.enabled and not args.no_record and not args.quiet:
        print("pixelpath run: a camera network is not recorded (yet)", file=sys.stderr, flush=True)
    net = load_network(setup)
    loop = network_loop(cfg, net)
    tasks = network_tasks(cfg, net)
    period = loop.dt_s
    feed = NetworkFeed(net.names, camera_timeout_s=bus.camera_timeout_s)
    clock = NetworkClock(
        feed,
        deadline_s=1.5 * period,
        gather_s=bus.gather_s if bus.gather_s is not None else 0.5 * period,
        instant_s=0.5 * period,
    )
    source = NetworkSource(clock, loop.robots)
    status = _NetStatus(feed, clock, args.status_every, args.quiet)
    subscriber = FrameSubscriber(bus.endpoint, bus.key_prefix, net.names, feed.on_frame)
    try:
        actuator = actuator_from_config(cfg)  # a link that cannot open: one line, nothing sent
        try:
            if not args.quiet:
                print(
                    f"pixelpath run: controller of cameras {', '.join(net.names)} listening on "
                    f"{bus.endpoint}",
                    flush=True,
                )
            with_task = [i for i, r in enumerate(loop.robots) if tasks.get(str(r)) is not None]

            def until(out: Any) -> bool:
                if args.duration is not None and out.t_s >= args.duration:
                    return True
                return bool(
                    args.until_arrived
                    and with_task
                    and all(out.state[i] == "arrived" for i in with_task)
                )

            run(loop, source, actuator, clock, until=until, on_step=status.on_step)
            return EXIT_OK
        finally:
            actuator.close()
    finally:
        subscriber.close()
        if not args.quiet:
            print(status.summary(source, subscriber), file=sys.stderr, flush=True)
