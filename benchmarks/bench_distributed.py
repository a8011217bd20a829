"""Detections to command, across processes (3 camera nodes -> controller over Zenoh) vs in one.

    python benchmarks/bench_distributed.py [--duration 15] [--rate 20] [--rounds 3] [--json out.json]

The loop is the controller's of ``examples/lab/lab_network.toml`` (three cameras, the robot in the
overlap of ``left`` and ``middle``, so two cameras measure it every frame), its commands go to a
``LinkActuator`` with a ``none`` link. Measured per step, on :func:`time.monotonic` (one machine:
one clock for every process):

* **one process**: the three cameras' measurements are handed to the loop in-process (the source
  builds them when it is read) — from then to ``LinkActuator.send`` returned: the loop's step and
  the send, the floor of any design;
* **three processes**: three publisher processes send one sample per frame each, frames
  synchronised (``rate`` Hz, the same instants, like the lab's cameras), as the camera nodes do
  after detection; the controller (this process: ``NetworkFeed``, ``NetworkClock``,
  ``NetworkSource``, the same loop and actuator through ``runtime.run``) — from each sample's
  ``t_sent_s`` (the node's detection done, the sample published) to ``send`` returned, for the last
  sample of the step (transport, decoding, the merge, the step, the send) and the first one (the
  same plus the wait for the other cameras' samples). Also the transport alone (arrival -
  ``t_sent_s``).

Detection itself (~2-3 ms per 640x360 frame in the lab) happens before ``t_sent_s`` in both designs
and is not part of either number. The two cases alternate in ``--rounds`` rounds (the machine's
load drifts). Medians and 99th percentiles; the machine's load is printed.
"""

from __future__ import annotations

import argparse
import json
import os
import socket
import subprocess
import sys
import threading
import time
from pathlib import Path
from typing import Any

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
EXAMPLE = ROOT / "examples" / "lab" / "lab_network.toml"
CAMERAS = ("left", "middle", "right")


def _setup() -> tuple[Any, Any, dict[str, tuple[float, float] | None]]:
    from pixelpath.io.live_config import load_live_config
    from pixelpath.live.network import load_network

    setup = load_live_config(EXAMPLE)
    net = load_network(setup)
    # a floor point in the overlap of left and middle: where each of the three sees it
    p_left = np.array([560.0, 180.0])
    seen: dict[str, tuple[float, float] | None] = {}
    for c in CAMERAS:
        q = net.network.transfer("left", c).position(p_left)
        inside = float(net.network.view(c).margin_px(q)) > 20
        seen[c] = (float(q[0]), float(q[1])) if inside else None
    return setup, net, seen


def _marks(p: tuple[float, float] | None) -> tuple[Any, ...]:
    from pixelpath.links.camera_bus import MeasuredMarker

    return () if p is None else (MeasuredMarker("ada", p[0], p[1]),)


def publisher(args: argparse.Namespace) -> None:
    """One camera node's publishing, synthetic: a sample per frame at the common instants."""
    from pixelpath.links.camera_bus import FramePublisher

    _, _, seen = _setup()
    pub = FramePublisher(args.endpoint, "bench", args.publisher)
    try:
        while not pub.matched():
            time.sleep(0.01)
        print("ready", flush=True)
        start = float(sys.stdin.readline())  # the common start, once every publisher is ready
        marks = _marks(seen[args.publisher])
        period = 1.0 / args.rate
        k = 0
        end = start + args.duration
        while True:
            t = start + k * period
            if t > end:
                break
            time.sleep(max(0.0, t - time.monotonic()))
            pub.publish(t, (640, 360), marks)
            k += 1
    finally:
        pub.close()


class _Timed:
    """The actuator port around a ``LinkActuator``: when each ``send`` returned."""

    def __init__(self, inner: Any) -> None:
        self.inner = inner
        self.sent_s: list[float] = []

    def send(self, out: Any) -> None:
        self.inner.send(out)
        self.sent_s.append(time.monotonic())

    def stop_all(self) -> None:
        self.inner.stop_all()

    def failures(self) -> Any:
        return self.inner.failures()


def _actuator(cfg: Any) -> Any:
    """The config's actuator with every link of kind ``none`` (commands go nowhere)."""
    from pixelpath.links import actuator_from_config
    from pixelpath.live.config import NoLinkConfig

    robots = [r.model_copy(update={"link": NoLinkConfig(kind="none")}) for r in cfg.robots]
    return actuator_from_config(cfg.model_copy(update={"robots": robots}))


def one_process(duration_s: float, rate_hz: float) -> dict[str, Any]:
    from pixelpath.links.camera_bus import CameraFrameMessage
    from pixelpath.live.distributed import NetworkClock, NetworkFeed, NetworkSource, PendingFrame
    from pixelpath.live.network import network_loop
    from pixelpath.runtime import run

    setup, net, seen = _setup()
    loop = network_loop(setup.config, net)
    feed = NetworkFeed(net.names, camera_timeout_s=1.0, log=None)
    clock = NetworkClock(feed, deadline_s=1.0, gather_s=0.01, instant_s=0.5 / rate_hz)
    source = NetworkSource(clock, loop.robots)
    ready: list[float] = []

    class Paced:
        """Ticks at ``rate_hz`` with the three cameras' frames made in-process at each tick."""

        def ticks(self) -> Any:
            period = 1.0 / rate_hz
            clock.t0_s = t0 = time.monotonic()
            k = 0
            while k * period < duration_s:
                t = t0 + k * period
                time.sleep(max(0.0, t - time.monotonic()))
                now = time.monotonic()
                clock.frames = [
                    PendingFrame(
                        CameraFrameMessage(c, "x", k, now, now, (640, 360), _marks(seen[c])),
                        now,
                        now,
                        now,
                    )
                    for c in CAMERAS
                ]
                ready.append(time.monotonic())  # the measurements are there: the loop reads them
                yield now - t0
                k += 1

    actuator = _Timed(_actuator(setup.config))
    try:
        run(loop, source, actuator, Paced())
    finally:
        actuator.inner.close()
    lat = 1e3 * (np.array(actuator.sent_s) - np.array(ready[: len(actuator.sent_s)]))
    return {
        "steps": len(lat),
        "last_ms": lat.tolist(),
        "first_ms": lat.tolist(),
        "transport_ms": [],
    }


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def three_processes(duration_s: float, rate_hz: float) -> dict[str, Any]:
    from pixelpath.links.camera_bus import FrameSubscriber
    from pixelpath.live.distributed import NetworkClock, NetworkFeed, NetworkSource
    from pixelpath.live.network import network_loop
    from pixelpath.runtime import run

    setup, net, _ = _setup()
    loop = network_loop(setup.config, net)
    period = loop.dt_s if rate_hz <= 0 else 1.0 / rate_hz
    feed = NetworkFeed(net.names, camera_timeout_s=0.25, log=None)
    clock = NetworkClock(
        feed, deadline_s=1.5 * period, gather_s=0.5 * period, instant_s=0.5 * period
    )
    source = NetworkSource(clock, loop.robots)
    endpoint = f"tcp/127.0.0.1:{_free_port()}"
    sub = FrameSubscriber(endpoint, "bench", net.names, feed.on_frame)
    procs = [
        subprocess.Popen(
            [
                sys.executable,
                __file__,
                "--publisher",
                c,
                "--endpoint",
                endpoint,
                "--duration",
                repr(duration_s),
                "--rate",
                repr(rate_hz),
            ],
            env={**os.environ, "PYTHONPATH": str(ROOT / "src")},
            stdin=subprocess.PIPE,
            stdout=subprocess.PIPE,
            text=True,
        )
        for c in CAMERAS
    ]
    for p in procs:  # every publisher matched the controller
        assert p.stdout is not None and p.stdout.readline().strip() == "ready"
    start = time.monotonic() + 0.5
    for p in procs:
        assert p.stdin is not None
        p.stdin.write(f"{start!r}\n")
        p.stdin.flush()
    actuator = _Timed(_actuator(setup.config))
    last: list[float] = []
    first: list[float] = []
    transport: list[float] = []

    def on_step(out: Any) -> None:
        frames = clock.frames
        if not frames:
            return
        t = actuator.sent_s[-1]
        last.append(1e3 * (t - max(p.message.t_sent_s for p in frames)))
        first.append(1e3 * (t - min(p.message.t_sent_s for p in frames)))
        transport.extend(1e3 * (p.arrival_s - p.message.t_sent_s) for p in frames)

    def stop_later() -> None:
        time.sleep(max(0.0, start + duration_s + 0.5 - time.monotonic()))
        clock.stop.set()
        feed.wake()

    stopper = threading.Thread(target=stop_later, daemon=True)
    stopper.start()
    try:
        run(loop, source, actuator, clock, on_step=on_step)
    finally:
        actuator.inner.close()
        sub.close()
        for p in procs:
            try:
                p.wait(timeout=10)
            except subprocess.TimeoutExpired:
                p.kill()
                p.wait()
    if sub.rejected:
        raise SystemExit(f"rejected samples: {sub.rejected} ({sub.last_error})")
    return {"steps": len(last), "last_ms": last, "first_ms": first, "transport_ms": transport}


def _pct(xs: list[float]) -> tuple[float, float]:
    if not xs:
        return float("nan"), float("nan")
    a = np.asarray(xs)
    return float(np.median(a)), float(np.percentile(a, 99))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--duration", type=float, default=15.0)
    ap.add_argument("--rate", type=float, default=20.0)
    ap.add_argument(
        "--rounds",
        type=int,
        default=3,
        help="alternate the two cases this many times (load drifts)",
    )
    ap.add_argument("--json", metavar="PATH")
    ap.add_argument("--publisher", help=argparse.SUPPRESS)
    ap.add_argument("--endpoint", help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.publisher:
        publisher(args)
        return
    load = os.getloadavg()[0]
    keys = ("last_ms", "first_ms", "transport_ms")
    one: dict[str, Any] = {"steps": 0, **{k: [] for k in keys}}
    three: dict[str, Any] = {"steps": 0, **{k: [] for k in keys}}
    part = args.duration / args.rounds
    for _ in range(args.rounds):
        for into, case in ((one, one_process), (three, three_processes)):
            r = case(part, args.rate)
            into["steps"] += r["steps"]
            for k in keys:
                into[k] += r[k]
    load = max(load, os.getloadavg()[0])
    print(
        f"detections to command sent, {args.rate:g} Hz, {args.duration:g} s per case in "
        f"{args.rounds} alternating rounds, loop of examples/lab/lab_network.toml "
        "(medians and p99 [ms])"
    )
    print(f"{'':<44} {'steps':>6} {'median':>8} {'p99':>8}")
    rows = [
        ("one process (in-process measurements)", one, "last_ms"),
        ("3 camera processes -> controller, last", three, "last_ms"),
        ("3 camera processes -> controller, first", three, "first_ms"),
        ("  of which Zenoh transport (per sample)", three, "transport_ms"),
    ]
    for name, r, key in rows:
        med, p99 = _pct(r[key])
        n = r["steps"] if key != "transport_ms" else len(r[key])
        print(f"{name:<44} {n:>6d} {med:>8.3f} {p99:>8.3f}")
    print(f"machine load (1 min average, the higher of before and after): {load:.2f}")
    if args.json:
        summary = {
            name: dict(zip(("median_ms", "p99_ms"), _pct(r[key]), strict=True))
            for name, r, key in rows
        }
        Path(args.json).write_text(json.dumps({"rows": summary, "load": load}, indent=2))


if __name__ == "__main__":
    main()
