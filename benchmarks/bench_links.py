"""Benchmark: one-way latency of each robot link on loopback, and the lab's camera at 30 Hz.

Links: a command sent with the link's ``send`` (DDS, Zenoh, serial over a pty) is timed until the
robot's side (the lab's listener) has decoded it, in one process, on loopback, at 100 commands a
second. Lab: ``pixelpath lab``'s render thread at 1280x720 and 30 fps with two robots, frames drawn
and late (behind by more than one period), and the time to render and encode one frame.

Usage::

    python benchmarks/bench_links.py [--commands 500] [--lab-seconds 10] [--json results.json]

The baselines are budgets, not other programs: a command must arrive well inside one camera period
(33 ms at 30 Hz) and a keep-alive period (50 ms at 20 Hz); the lab must draw every frame at 30 Hz.
"""

from __future__ import annotations

import argparse
import json
import random
import socket
import sys
import tempfile
import threading
import time
from pathlib import Path
from typing import Any

import numpy as np

from pixelpath.links import scalar_command


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def _measure(send: Any, arrivals: list[float], n: int, rate_hz: float) -> np.ndarray:
    """Send ``n`` commands (distinct speeds) and pair each with its arrival time."""
    sent: list[float] = []
    for k in range(n):
        before = len(arrivals)
        t0 = time.monotonic()
        send(scalar_command(1e-3 * (k + 1), 0.0))
        sent.append(t0)
        deadline = t0 + 1.0
        while len(arrivals) == before and time.monotonic() < deadline:
            time.sleep(0.00005)
        time.sleep(max(0.0, 1.0 / rate_hz - (time.monotonic() - t0)))
    got = min(len(sent), len(arrivals))
    return 1e3 * (np.array(arrivals[:got]) - np.array(sent[:got]))


def bench_dds(n: int) -> np.ndarray:
    from pixelpath.links.dds import DdsCommandListener, DdsLink, dds_config_xml

    d = random.randint(1, 200)
    arrivals: list[float] = []
    lock = threading.Lock()

    def on(v: float, w: float) -> None:
        with lock:
            arrivals.append(time.monotonic())

    cfg = dds_config_xml("127.0.0.1")
    listener = DdsCommandListener("rt/bench/cmd_vel", on, domain_id=d, config=cfg)
    link = DdsLink("rt/bench/cmd_vel", domain_id=d, config=cfg)
    try:
        deadline = time.monotonic() + 5.0
        while link.matched_subscribers() < 1 and time.monotonic() < deadline:
            time.sleep(0.01)
        return _measure(link.send, arrivals, n, 100.0)
    finally:
        link.close()
        listener.close()


def bench_zenoh(n: int) -> np.ndarray:
    from pixelpath.links.zenoh import ZenohCommandListener, ZenohLink
    from pixelpath.live.config import ZenohLinkConfig

    cfg = ZenohLinkConfig.model_validate(
        {"kind": "zenoh", "namespace": "bench", "connect": [f"tcp/127.0.0.1:{_free_port()}"]}
    )
    arrivals: list[float] = []
    listener = ZenohCommandListener(cfg, lambda v, w: arrivals.append(time.monotonic()))
    link = ZenohLink(cfg)
    try:
        deadline = time.monotonic() + 5.0
        while not link.matched() and time.monotonic() < deadline:
            time.sleep(0.01)
        return _measure(link.send, arrivals, n, 100.0)
    finally:
        link.close()
        listener.close()


def bench_serial(n: int) -> np.ndarray:
    from pixelpath.lab.serial_robot import PtyRobot
    from pixelpath.links.serial import SerialLink

    arrivals: list[float] = []
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "bench.tty"
        robot = PtyRobot(path, lambda v, w: arrivals.append(time.monotonic()))
        link = SerialLink(str(path))
        try:
            return _measure(link.send, arrivals, n, 100.0)
        finally:
            link.close()
            robot.close()


def bench_lab(seconds: float) -> dict[str, Any]:
    from pixelpath.lab.app import Lab
    from pixelpath.live.config import parse_live_config

    cfg = parse_live_config(
        {
            "camera": {"source": 0},
            "calibration": {"source": "lab"},
            "robots": [
                {"name": "a", "marker_id": 1, "link": {"kind": "none"}},
                {"name": "b", "marker_id": 2, "link": {"kind": "none"}},
            ],
            "lab": {"fps": 30.0, "camera": {"tilt_deg": 10.0}},
        }
    )
    lab = Lab(cfg)
    lab.start()
    try:
        t0 = time.monotonic()
        time.sleep(seconds)
        elapsed = time.monotonic() - t0
        frames, late = lab.frames_rendered, lab.frames_late
    finally:
        lab.close()
    one = Lab(cfg)
    one.start()
    one.stop()  # its threads idle: time the frame alone
    for t in one._threads:
        t.join()
    try:
        costs = []
        for _ in range(20):
            t = time.perf_counter()
            one._render_once(time.monotonic())
            costs.append(1e3 * (time.perf_counter() - t))
    finally:
        one.close()
    return {
        "seconds": elapsed,
        "frames": frames,
        "expected_frames": 30.0 * elapsed,
        "late": late,
        "render_encode_ms_median": float(np.median(costs)),
    }


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--commands", type=int, default=500)
    parser.add_argument("--lab-seconds", type=float, default=10.0)
    parser.add_argument("--json", type=Path)
    args = parser.parse_args(argv)
    results: dict[str, Any] = {"links": {}}
    print(f"{'link':<8} {'n':>5} {'median ms':>10} {'p99 ms':>8} {'max ms':>8}   budget")
    for name, fn in (("dds", bench_dds), ("zenoh", bench_zenoh), ("serial", bench_serial)):
        lat = fn(args.commands)
        row = {
            "n": int(lat.size),
            "median_ms": float(np.median(lat)),
            "p99_ms": float(np.percentile(lat, 99)),
            "max_ms": float(lat.max()),
        }
        results["links"][name] = row
        print(
            f"{name:<8} {row['n']:>5} {row['median_ms']:>10.3f} {row['p99_ms']:>8.3f} "
            f"{row['max_ms']:>8.3f}   < 33 ms (one camera period at 30 Hz)"
        )
    lab = bench_lab(args.lab_seconds)
    results["lab"] = lab
    print(
        f"lab 1280x720 @ 30 Hz, 2 robots: {lab['frames']} frames in {lab['seconds']:.1f} s "
        f"(expected {lab['expected_frames']:.0f}), {lab['late']} late; render + JPEG "
        f"{lab['render_encode_ms_median']:.1f} ms median (budget 33 ms)"
    )
    if args.json is not None:
        args.json.write_text(json.dumps(results, indent=2) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
