"""The live system's own processing per frame, and the frames it drops in the lab.

    python benchmarks/bench_live.py [--frames 300] [--lab-seconds 60] [--lab-size 1280x720]
                                    [--capture | --no-capture] [--json out.json]

1. **Capture to command sent** at 1280x720, 1 and 20 robots: pre-rendered camera frames (the
   simulator's renderer, robots moving along their waypoint tasks) are handed to
   :func:`pixelpath.runtime.run` exactly as the camera's reader thread hands them
   (:class:`~pixelpath.runtime.clocks.FrameClock` over an in-memory feed), through
   :class:`~pixelpath.live.sensing.LiveSource` (windowed detection + tracker), the loop, and
   :class:`~pixelpath.links.LinkActuator` over null links. The time of a frame is from the moment
   the feed hands it over to the moment ``actuator.send`` returned (the sender thread transmits
   from there). Decoding the camera's JPEG happens in the reader thread before that and is not
   counted (it overlaps the previous frame's processing); it is measured separately. Targets:
   median <= 8 ms (1 robot), <= 15 ms (20 robots).
2. **Frames dropped in the lab**: ``pixelpath lab`` serving 30 Hz MJPEG at 1280x720 and
   ``pixelpath run`` on it (DDS link, one robot holding still) for ``--lab-seconds``; the count is
   the run's own (frames replaced before the loop took them, while running). With them, the
   frames that were *overdue* (no frame one period + ``overdue_margin_s``, 63 ms, after the last:
   each one stops every robot for a moment, a false stop when the stream is merely jittery), the
   longest gap, and the frames the lab itself rendered late (its own jitter, on a loaded machine
   the main cause of the others). ``--lab-size 640x480`` renders less per frame.

The machine is shared (2 cores, other work running): quote medians and say so.
"""

from __future__ import annotations

import argparse
import json
import os
import random
import re
import socket
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np

SRC = str(Path(__file__).resolve().parents[1] / "src")


def _grid(n: int) -> list[tuple[float, float]]:
    """Start points of n robots on a grid in a 1280x720 image [px]."""
    cols = 5 if n > 1 else 1
    rows = -(-n // cols)
    us = np.linspace(200, 1080, cols) if cols > 1 else np.array([640.0])
    vs = np.linspace(160, 560, rows) if rows > 1 else np.array([360.0])
    return [(float(us[i % cols]), float(vs[i // cols])) for i in range(n)]


class _Feed:
    """The camera's side of FrameClock: hands over one pre-rendered frame per call."""

    def __init__(self, images: list[Any]) -> None:
        self.images = images
        self.k = 0
        self.handed: list[float] = []

    def wait_newer(self, seq: int, timeout_s: float) -> Any:
        from pixelpath.live.camera import CameraFrame

        if self.k >= len(self.images):
            return None
        img = self.images[self.k]
        self.k += 1
        t = time.monotonic()
        self.handed.append(time.perf_counter())
        return CameraFrame(self.k, t, img)


def capture_to_command(n_robots: int, frames: int) -> dict[str, float]:
    from pixelpath.geometry import ImageModel, PinholeCamera
    from pixelpath.links import LinkActuator, LinkTiming, NullLink
    from pixelpath.live.sensing import LiveSource
    from pixelpath.path.quadratic import QuadraticPath
    from pixelpath.runtime import Loop, PathTask, RobotSpec, run
    from pixelpath.runtime.clocks import FrameClock
    from pixelpath.scenario.schema import DetectorOptionsConfig
    from pixelpath.sim.render import Renderer

    cam = PinholeCamera(1280, 720, focal_px=1000, height_m=3.0, tilt_deg=0.0)
    marker_h = 0.05
    plane = cam.plane_to_image(marker_h)
    model = ImageModel.from_ground_to_image(plane, (639.5, 359.5))
    renderer = Renderer(
        1280, 720, marker_dictionary="DICT_5X5_50", marker_size_m=0.15, body_radius_m=0.16
    )
    starts = _grid(n_robots)
    ids = list(range(1, n_robots + 1))
    specs = []
    poses = []
    for i, (u, v) in enumerate(starts):
        path = QuadraticPath.from_waypoints([[u, v], [u + 60.0, v - 20.0], [u + 120.0, v]])
        specs.append(RobotSpec(f"r{i}", task=PathTask(path, speed_px_s=40.0)))
        xy = plane.inverse.apply(np.array([u, v]))
        poses.append([xy[0], xy[1], 0.0])
    pose = np.array(poses)
    rng = np.random.default_rng(0)
    images = []
    for k in range(frames):  # the robots sway +-0.12 m along x, 40 px/s at most (in view)
        p = pose.copy()
        p[:, 0] += 0.12 * np.sin(k / 30.0 * 0.4 / 0.12 / 1.2)
        images.append(renderer.render(cam.world_to_image, p, ids, rng).image)
    from pixelpath.vision._cv import require_cv2

    cv2 = require_cv2()
    jpeg = cv2.imencode(".jpg", images[0], [cv2.IMWRITE_JPEG_QUALITY, 90])[1]
    decode = []
    for _ in range(30):
        t0 = time.perf_counter()
        cv2.imdecode(jpeg, cv2.IMREAD_COLOR)
        decode.append(time.perf_counter() - t0)

    loop = Loop(specs, model, dt_s=1 / 30)
    feed = _Feed(images)
    clock = FrameClock(feed, deadline_s=0.05)
    source = LiveSource.build(
        clock,
        marker_ids={f"r{i}": ids[i] for i in range(n_robots)},
        detector_options=DetectorOptionsConfig(),
        dictionary="DICT_5X5_50",
        image_size_px=(1280, 720),
    )
    links = {f"r{i}": NullLink() for i in range(n_robots)}
    act = LinkActuator(links, LinkTiming(rate_hz=20.0, stop_repeat_s=0.0))
    sent: list[float] = []
    measured: list[int] = []

    class _Timed:
        def send(self, output: Any) -> None:
            act.send(output)
            sent.append(time.perf_counter())

        def stop_all(self) -> None:
            act.stop_all()

        def failures(self) -> Any:
            return act.failures()

    def on_step(out: Any) -> None:
        measured.append(int(np.isfinite(out.measured_px[:, 0]).sum()))

    try:
        run(loop, source, _Timed(), clock, until=lambda _: feed.k >= frames, on_step=on_step)
    finally:
        act.close()
    lat = (np.array(sent[: len(feed.handed)]) - np.array(feed.handed[: len(sent)]))[5:] * 1e3
    return {
        "robots": n_robots,
        "frames": len(lat),
        "median_ms": float(np.median(lat)),
        "p99_ms": float(np.percentile(lat, 99)),
        "detection_median_ms": float(np.median(source.stats.processing_s[5:]) * 1e3),
        "jpeg_decode_median_ms": float(np.median(decode) * 1e3),
        "seen_fraction": float(np.mean(measured[5:]) / n_robots),
    }


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


#: The overdue margins the lab run's frame gaps are counted against [s] (0.03: the default).
MARGINS_S = (0.01, 0.02, 0.03, 0.05, 0.1)


def _frame_gaps_s(path: Path) -> Any:
    """The capture-time gaps between the frames a recorded run ticked on [s]."""
    from pixelpath.record.mcap import jnum
    from pixelpath.record.replay import read_recording

    t = np.array([jnum(d["t_s"]) for d in read_recording(path).ticks if d["frame"]])
    return np.diff(t)


def lab_drops(seconds: float, size: tuple[int, int] = (1280, 720)) -> dict[str, Any]:
    env = {**os.environ, "PYTHONPATH": SRC}
    with tempfile.TemporaryDirectory() as tmp_name:
        tmp = Path(tmp_name)
        port = _free_port()
        (tmp / "lab.toml").write_text(
            f'[camera]\nsource = "http://127.0.0.1:{port}/stream.mjpg"\nfps = 30.0\n'
            '[calibration]\nsource = "lab"\n[markers]\nsize_m = 0.15\nbody_radius_m = 0.16\n'
            '[recording]\npath = "run.mcap"\nframe_every = 10000\n'
            '[[robots]]\nname = "ada"\nmarker_id = 1\n'
            f'link = {{ kind = "dds", namespace = "ada", domain_id = {random.randint(1, 200)} }}\n'
            f"[lab]\nfps = 30.0\n[lab.camera]\nwidth_px = {size[0]}\nheight_px = {size[1]}\n"
        )
        lab = subprocess.Popen(
            [sys.executable, "-m", "pixelpath.cli", "lab", str(tmp / "lab.toml"), "--port",
             str(port), "--ready-file", str(tmp / "ready.json")],
            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env,
        )  # fmt: skip
        try:
            deadline = time.monotonic() + 30
            while not (tmp / "ready.json").exists() and time.monotonic() < deadline:
                time.sleep(0.05)
            run = subprocess.run(
                [sys.executable, "-m", "pixelpath.cli", "run", str(tmp / "lab.toml"),
                 "--duration", str(seconds), "--status-every", "100000"],
                capture_output=True, text=True, env=env, timeout=seconds + 60,
            )  # fmt: skip
        finally:
            lab.terminate()
            lab_out, _ = lab.communicate(timeout=20)
        summary = run.stderr.strip().splitlines()[-1] if run.stderr.strip() else ""
        gaps = _frame_gaps_s(tmp / "run.mcap") if (tmp / "run.mcap").exists() else np.zeros(0)
        m = re.search(r"frames (\d+), frame-less ticks (\d+), dropped (\d+)", summary)
        od = re.search(r"overdue (\d+)(?: \(longest frame gap (\d+) ms\))?", summary)
        late = re.search(r"(\d+) frames \((\d+) late\)", lab_out)
        return {
            "seconds": seconds,
            "size": f"{size[0]}x{size[1]}",
            "exit_code": run.returncode,
            "frames": int(m.group(1)) if m else None,
            "frameless_ticks": int(m.group(2)) if m else None,
            "dropped": int(m.group(3)) if m else None,
            "overdue": int(od.group(1)) if od else None,
            "longest_gap_ms": int(od.group(2)) if od and od.group(2) else None,
            "lab_frames": int(late.group(1)) if late else None,
            "lab_late": int(late.group(2)) if late else None,
            "summary": summary,
            "gap_ms": {
                q: float(np.percentile(gaps, p) * 1e3) if gaps.size else None
                for q, p in (("median", 50), ("p99", 99), ("p99.9", 99.9), ("max", 100))
            },
            # frames that would have been overdue with each margin (each one: a stop)
            "overdue_by_margin": {
                f"{m * 1e3:.0f} ms": int(np.sum(gaps >= 1 / 30 + m)) for m in MARGINS_S
            },
        }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--frames", type=int, default=300)
    parser.add_argument("--lab-seconds", type=float, default=60.0)
    parser.add_argument("--lab-size", default="1280x720", metavar="WxH")
    parser.add_argument(
        "--capture", action=argparse.BooleanOptionalAction, default=True, help="part 1"
    )
    parser.add_argument("--json", type=Path)
    args = parser.parse_args()
    sys.path.insert(0, SRC)
    rows = [capture_to_command(n, args.frames) for n in (1, 20)] if args.capture else []
    if rows:
        print("capture to command sent, 1280x720 (own processing; loaded shared machine)")
        print(
            f"{'robots':>6} {'median':>9} {'p99':>9} {'target':>8} {'detect':>9} {'decode':>9} seen"
        )
    for r, target in zip(rows, (8.0, 15.0), strict=False):
        print(
            f"{r['robots']:>6} {r['median_ms']:>7.2f}ms {r['p99_ms']:>7.2f}ms {target:>6.0f}ms "
            f"{r['detection_median_ms']:>7.2f}ms {r['jpeg_decode_median_ms']:>7.2f}ms "
            f"{r['seen_fraction']:.2f}"
        )
    w, h = (int(x) for x in args.lab_size.lower().split("x"))
    lab = lab_drops(args.lab_seconds, (w, h)) if args.lab_seconds > 0 else None
    if lab is not None:
        print(
            f"lab at 30 Hz, {lab['size']}, {lab['seconds']:g} s: run took {lab['frames']} frames, "
            f"dropped {lab['dropped']}, frame-less ticks {lab['frameless_ticks']}, overdue "
            f"{lab['overdue']} (longest gap {lab['longest_gap_ms']} ms); the lab "
            f"rendered {lab['lab_frames']} ({lab['lab_late']} late)"
        )
        g = lab["gap_ms"]
        if g["median"] is not None:
            print(
                f"  frame gaps: median {g['median']:.1f} ms, p99 {g['p99']:.1f} ms, "
                f"p99.9 {g['p99.9']:.1f} ms, max {g['max']:.1f} ms; overdue with a margin of "
                + ", ".join(f"{k}: {v}" for k, v in lab["overdue_by_margin"].items())
            )
    if args.json is not None:
        args.json.write_text(json.dumps({"capture_to_command": rows, "lab": lab}, indent=2))


if __name__ == "__main__":
    main()
