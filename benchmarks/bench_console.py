"""The console's frame latency and its cost to the loop, on the demo world in real time.

    python benchmarks/bench_console.py [--seconds 8] [--json out.json]

Three runs of ``pixelpath demo --console``'s world (1280x720 rendered frames, 30 Hz, real time),
each with the robot driving the demo's path, each ``--seconds`` long:

* **none**: no browser (the hub makes no frames: nobody watches);
* **browser**: headless Chromium (Debian's, through Playwright) shows the page; the page records,
  for every frame it draws, ``Date.now()`` after ``drawImage`` minus the frame's capture wall time
  (the step's, stamped in the frame header): the latency capture → canvas (target median <= 60 ms),
  and its breakdown from the wall times the frame header and the page stamp: **queue** (capture →
  the hub's thread takes the step), **encode** (→ JPEG done; the demo's rendering included),
  **to socket** (→ the connection hands it to the WebSocket), **transit** (→ the page's
  ``onmessage``), **decode** (→ ``createImageBitmap`` resolved), **draw** (→ image and overlays
  drawn);
* **stalled**: a WebSocket client that connects and then never reads (a frozen tab): the server
  must drop everything for it, and the loop must not notice.

For each: the loop's per-step time on its thread (source read, loop step, actuator, the hub's
``on_step``; target: <= 10 % growth with a browser), the clock's lateness (how late each tick ran;
control timing), and the hub's time per frame on its own thread (render + JPEG). The
machine is shared by several engineers: quote medians, and the load.
"""

from __future__ import annotations

import argparse
import asyncio
import json
import os
import shutil
import statistics
import threading
import time
from typing import Any

import numpy as np

ARGS = [
    "--headless",
    "--no-sandbox",
    "--disable-gpu",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
    "--no-first-run",
    "--disable-quic",
]


#: The latency's parts, between the seven wall times of each frame (see the module's description).
STAGES = ("queue", "encode", "to socket", "transit", "decode", "draw")


def _pct(values: list[float], q: float) -> float:
    return float(np.percentile(np.asarray(values, dtype=float), q)) if values else float("nan")


def _run(mode: str, seconds: float) -> dict[str, Any]:
    import tomllib

    from pixelpath.console.messages import parse_command
    from pixelpath.console.sim import SimConsole
    from pixelpath.scenario import example_text, load_example

    waypoints = tomllib.loads(example_text("demo"))["reference"]["waypoints_px"]
    con = SimConsole(load_example("demo"), port=0, speed=1.0)
    con.start()
    thread = threading.Thread(target=con.run, daemon=True)
    thread.start()
    out: dict[str, Any] = {"mode": mode}
    try:
        while not con.hub.trace:
            time.sleep(0.01)
        cmd = {"type": "set_path", "robot": "robot", "waypoints_px": waypoints, "start": True}
        con.hub.command(parse_command(json.dumps(cmd)))
        if mode == "browser":
            out.update(_with_browser(con, seconds))
        elif mode == "stalled":
            out.update(asyncio.run(_stalled(con, seconds)))
        else:
            time.sleep(0.5)
            _reset(con)
            time.sleep(seconds)
        out.update(_loop_stats(con))
        state = con.hub.trace[-1].state[0]
        out["robot_state_at_end"] = state
    finally:
        con.close()
        thread.join(10.0)
    return out


def _reset(con: Any) -> None:
    con.step_s.clear()
    con.clock.lateness_s.clear()
    con.clock.late_ticks = 0
    con.hub.encode_s.clear()
    con.hub.frame_s.clear()
    con._steps0 = con.steps
    con._frames0 = con.hub.frames_encoded
    con._t0 = time.monotonic()


def _loop_stats(con: Any) -> dict[str, Any]:
    step_ms = [1e3 * s for s in con.step_s]
    late_ms = [1e3 * s for s in con.clock.lateness_s]
    enc_ms = [1e3 * s for s in con.hub.frame_s]
    wall = time.monotonic() - con._t0
    return {
        "steps": con.steps - con._steps0,
        "step_ms_median": statistics.median(step_ms),
        "step_ms_p90": _pct(step_ms, 90),
        "lateness_ms_median": statistics.median(late_ms),
        "lateness_ms_p99": _pct(late_ms, 99),
        "late_ticks": con.clock.late_ticks,
        "frame_ms_median": statistics.median(enc_ms) if enc_ms else float("nan"),
        "frames_encoded_per_s": (con.hub.frames_encoded - con._frames0) / wall,
    }


def _with_browser(con: Any, seconds: float) -> dict[str, Any]:
    from playwright.sync_api import sync_playwright

    chromium = shutil.which("chromium")
    if chromium is None:
        raise SystemExit("bench_console: Debian's chromium is not installed")
    with sync_playwright() as p:
        browser = p.chromium.launch(executable_path=chromium, args=ARGS)
        page = browser.new_page(viewport={"width": 1700, "height": 950})
        page.goto(con.url)
        page.wait_for_function("window.ppStats && window.ppStats.frames > 10", timeout=30_000)
        time.sleep(0.5)
        page.evaluate("window.ppStats.latencies.length = 0; window.ppStats.frames = 0")
        _reset(con)
        time.sleep(seconds)
        lat = [float(x) for x in page.evaluate("window.ppStats.latencies")]
        stages = np.asarray(page.evaluate("window.ppStats.stages"), dtype=float)
        frames = int(page.evaluate("window.ppStats.frames"))
        errors = page.evaluate("window.ppStats.errors")
        browser.close()
    steps = np.diff(stages, axis=1) if stages.size else np.zeros((0, len(STAGES)))
    return {
        "latency_ms_median": statistics.median(lat),
        "latency_ms_p90": _pct(lat, 90),
        "stages_ms_median": {k: float(np.median(steps[:, i])) for i, k in enumerate(STAGES)},
        "page_fps": frames / seconds,
        "page_errors": len(errors),
    }


async def _stalled(con: Any, seconds: float) -> dict[str, Any]:
    from websockets.asyncio.client import connect

    url = f"ws://127.0.0.1:{con.server.port}/ws"
    async with connect(url, max_queue=1) as ws:
        await ws.recv()  # hello, then never read again (and never acknowledge)
        # the client's socket buffer fills; the reader stops pulling from the kernel
        ws.transport.pause_reading()
        await asyncio.sleep(0.5)
        _reset(con)
        await asyncio.sleep(seconds)
    return {}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--seconds", type=float, default=8.0)
    parser.add_argument("--json", help="also write the results here")
    parser.add_argument(
        "--in-flight",
        type=int,
        default=None,
        metavar="N",
        help="frames a browser may have unacknowledged (default: the server's IN_FLIGHT, 2)",
    )
    parser.add_argument("--modes", default="none,browser,stalled", help="which runs, in order")
    parser.add_argument(
        "--hub-nice", type=int, default=None, metavar="N", help="the hub thread's niceness"
    )
    args = parser.parse_args()
    if args.hub_nice is not None:
        import pixelpath.console.hub as hub

        hub.HUB_NICE = args.hub_nice
    if args.in_flight is not None:
        import pixelpath.console.server as server

        server.IN_FLIGHT = args.in_flight
    results = [_run(mode, args.seconds) for mode in args.modes.split(",")]
    base = next((r["step_ms_median"] for r in results if r["mode"] == "none"), float("nan"))
    print(
        f"console on the demo world, 1280x720 at 30 Hz, {args.seconds:g} s each "
        f"(load average {os.getloadavg()[0]:.1f} on {os.cpu_count()} cores; frames in flight "
        f"{__import__('pixelpath.console.server').console.server.IN_FLIGHT})"
    )
    head = f"{'run':<9}{'step ms':>9}{'vs none':>9}{'p90':>7}{'late ms':>9}{'p99':>7}{'late':>6}"
    head += f"{'frame ms':>9}{'enc/s':>7}{'latency ms':>12}{'p90':>7}{'page fps':>10}"
    print(head)
    for r in results:
        lat = f"{r.get('latency_ms_median', float('nan')):>12.1f}{r.get('latency_ms_p90', float('nan')):>7.1f}"
        fps = f"{r.get('page_fps', float('nan')):>10.1f}"
        print(
            f"{r['mode']:<9}{r['step_ms_median']:>9.3f}{r['step_ms_median'] / base - 1:>+9.1%}"
            f"{r['step_ms_p90']:>7.3f}{r['lateness_ms_median']:>9.3f}{r['lateness_ms_p99']:>7.2f}"
            f"{r['late_ticks']:>6d}{r['frame_ms_median']:>9.1f}{r['frames_encoded_per_s']:>7.1f}"
            f"{lat}{fps}"
        )
    for r in results:
        if "stages_ms_median" in r:
            parts = "  ".join(f"{k} {v:.1f}" for k, v in r["stages_ms_median"].items())
            print(f"latency breakdown, medians [ms] ({r['mode']}): {parts}")
    if args.json:
        with open(args.json, "w") as fh:
            json.dump(results, fh, indent=2)


if __name__ == "__main__":
    main()
