"""The controller's side of a camera network, in one process: frames merged into steps, the
liveness watchdog per camera, and the loop driven through ``runtime.run`` losing and resuming a
robot that only a stopped camera sees."""

from __future__ import annotations

import math
import threading
import time
from typing import Any

import numpy as np
import pytest

from pixelpath.links.camera_bus import CameraFrameMessage, MeasuredMarker
from pixelpath.live.distributed import NetworkClock, NetworkFeed, NetworkSource


def _msg(camera: str, seq: int, t_s: float, robots: dict[str, tuple[float, float]]) -> Any:
    marks = tuple(MeasuredMarker(r, u, v) for r, (u, v) in robots.items())
    return CameraFrameMessage(camera, f"node-{camera}", seq, t_s, t_s + 0.002, (640, 360), marks)


def _put(feed: NetworkFeed, msg: Any) -> None:
    """The sample arrives 1 ms after it was sent (consistent clocks: offset 1 ms)."""
    feed.on_frame(msg, msg.t_sent_s + 0.001)


def _feed(**kw: Any) -> tuple[NetworkFeed, list[str]]:
    lines: list[str] = []
    feed = NetworkFeed(["a", "b"], camera_timeout_s=kw.pop("timeout", 0.15), log=lines.append)
    return feed, lines


def _later(delay_s: float, fn: Any, *args: Any) -> threading.Timer:
    t = threading.Timer(delay_s, fn, args)
    t.start()
    return t


def test_a_step_gathers_every_live_cameras_frame() -> None:
    feed, lines = _feed()
    now = time.monotonic()
    _put(feed, _msg("a", 0, now, {"ada": (1.0, 2.0)}))
    _put(feed, _msg("b", 0, now, {}))
    assert lines == ["pixelpath run: camera a joined", "pixelpath run: camera b joined"]
    assert feed.take(0.1, 0.05, 0.025) is not None  # both fresh: at once
    t1 = now + 0.05  # the next instant
    _put(feed, _msg("a", 1, t1, {"ada": (1.5, 2.0)}))
    timer = _later(0.02, _put, feed, _msg("b", 1, t1 + 0.001, {}))
    frames = feed.take(0.5, 0.2, 0.025)
    timer.join()
    assert frames is not None and [p.message.camera for p in frames] == ["a", "b"]
    assert time.monotonic() - now < 0.15  # it did not wait the whole gather time


def test_a_lost_camera_no_longer_delays_the_steps_and_is_back_with_its_next_frame() -> None:
    feed, lines = _feed(timeout=0.1)
    now = time.monotonic()
    _put(feed, _msg("a", 0, now, {}))
    _put(feed, _msg("b", 0, now, {}))
    feed.take(0.1, 0.05, 0.025)
    time.sleep(0.12)  # b falls silent
    t = time.monotonic()
    _put(feed, _msg("a", 1, t, {}))
    frames = feed.take(0.5, 0.3, 0.025)  # b is lost by now: no wait for it
    assert frames is not None and [p.message.camera for p in frames] == ["a"]
    assert time.monotonic() - t < 0.1
    assert feed.alive() == ("a",) and feed.cameras["b"].lost == 1
    assert lines[-1] == "pixelpath run: camera b lost (no frame for 0.1 s)"
    t = time.monotonic()
    _put(feed, _msg("b", 1, t, {}))
    assert lines[-1] == "pixelpath run: camera b back" and feed.alive() == ("a", "b")


def test_no_frame_within_the_deadline_is_a_frame_less_tick() -> None:
    feed, _ = _feed()
    started = time.monotonic()
    assert feed.take(0.05, 0.02, 0.025) is None
    assert 0.04 < time.monotonic() - started < 0.5


def test_the_two_newest_unused_frames_wait_and_a_new_node_is_a_rejoin() -> None:
    feed, _ = _feed()
    now = time.monotonic()
    _put(feed, _msg("a", 0, now, {}))
    _put(feed, _msg("a", 1, now + 0.05, {}))
    restarted = CameraFrameMessage("a", "other-node", 0, now + 0.1, now + 0.1, (640, 360), ())
    feed.on_frame(restarted, now + 0.101)
    _put(feed, _msg("zz", 0, now, {}))
    a = feed.cameras["a"]
    assert (a.frames, a.dropped, a.rejoined, feed.ignored) == (3, 1, 1, 1)
    first = feed.take(0.1, 0.01, 0.025)  # one instant per step: the older frame first
    second = feed.take(0.1, 0.01, 0.025)
    assert first is not None and second is not None
    assert [p.message.node for p in first + second] == ["node-a", "other-node"]


def test_a_frame_of_an_instant_already_stepped_is_late_and_never_used() -> None:
    feed, _ = _feed(timeout=1.0)
    now = time.monotonic()
    for cam in ("a", "b"):
        _put(feed, _msg(cam, 0, now, {}))
    feed.take(0.1, 0.01, 0.025)
    t1 = now + 0.05
    _put(feed, _msg("a", 1, t1, {"ada": (1.0, 1.0)}))
    step = feed.take(0.1, 0.01, 0.025)  # b's frame of t1 is more than gather_s late
    assert step is not None and [p.message.camera for p in step] == ["a"]
    _put(feed, _msg("b", 1, t1 + 0.001, {"ada": (2.0, 2.0)}))  # too late
    t2 = t1 + 0.05
    _put(feed, _msg("a", 2, t2, {}))
    _put(feed, _msg("b", 2, t2, {}))
    step = feed.take(0.1, 0.01, 0.025)
    assert step is not None and [(p.message.camera, p.message.seq) for p in step] == [
        ("a", 2),
        ("b", 2),
    ]
    assert feed.cameras["b"].late == 1 and feed.cameras["a"].late == 0


def test_the_clock_ticks_at_the_newest_capture_and_the_source_tags_each_measurement() -> None:
    feed, _ = _feed()
    clock = NetworkClock(feed, deadline_s=0.2, gather_s=0.05, instant_s=0.025)
    source = NetworkSource(clock, ["ada", "bob"])
    now = time.monotonic()
    for cam in ("a", "b"):  # both cameras have joined
        _put(feed, _msg(cam, 0, now, {}))
    feed.take(0.1, 0.05, 0.025)
    ticks = clock.ticks()
    _later(0.01, _put, feed, _msg("a", 1, now + 0.05, {"ada": (1.0, 2.0), "eve": (0, 0)}))
    _later(0.02, _put, feed, _msg("b", 1, now + 0.053, {"ada": (3.0, 4.0)}))
    t = next(ticks)
    meas = source.read(t, np.full((2, 2), np.nan))
    assert meas is not None
    assert [(m.robot, m.camera, m.position_px.tolist()) for m in meas] == [
        ("ada", "a", [1.0, 2.0]),
        ("ada", "b", [3.0, 4.0]),
    ]
    assert source.unknown == 1
    assert t == pytest.approx(max(m.t_s for m in meas))
    clock.stop.set()
    feed.wake()
    assert clock.frame_ticks == 1


def test_a_robot_only_a_stopped_camera_sees_is_stopped_after_lost_after_s_and_resumes() -> None:
    """The loop of the example's corridor, through runtime.run: the robot measured only by
    ``middle``; ``middle`` stops for 0.5 s while ``left`` goes on; the robot is stopped within
    lost_after_s + one period of its last measurement, and runs again when ``middle`` is back."""
    from pathlib import Path

    from pixelpath.io.live_config import load_live_config
    from pixelpath.live.network import load_network, network_loop
    from pixelpath.records import LoopOutput
    from pixelpath.runtime import run

    setup = load_live_config(Path(__file__).resolve().parents[2] / "examples/lab/lab_network.toml")
    net = load_network(setup)
    loop = network_loop(setup.config, net)
    period = loop.dt_s
    feed = NetworkFeed(net.names, camera_timeout_s=0.1, log=None)
    clock = NetworkClock(
        feed, deadline_s=1.5 * period, gather_s=0.5 * period, instant_s=0.5 * period
    )
    source = NetworkSource(clock, loop.robots)
    # the robot stands still where only the middle camera sees it; start its task at its start
    start_mid = net.network.transfer("left", "middle").position(np.array([133.7, 175.5]))
    outputs: list[LoopOutput] = []
    gap = (0.6, 1.1)  # middle silent [s after start]
    t_start = time.monotonic()

    def cameras() -> None:
        k = 0
        while not clock.stop.is_set():
            t = t_start + k * period
            time.sleep(max(0.0, t - time.monotonic()))
            now = time.monotonic()
            _put(feed, _msg("left", k, now, {}))
            _put(feed, _msg("right", k, now, {}))
            if not gap[0] <= now - t_start < gap[1]:
                _put(feed, _msg("middle", k, now, {"ada": tuple(start_mid)}))
            k += 1

    class Collect:
        def send(self, out: LoopOutput) -> None:
            outputs.append(out)

        def stop_all(self) -> None:
            pass

        def failures(self) -> list[Any]:
            return []

    thread = threading.Thread(target=cameras, daemon=True)
    thread.start()
    try:
        run(loop, source, Collect(), clock, until=lambda out: out.t_s > 1.8)
    finally:
        clock.stop.set()
        thread.join(timeout=2)
    t = np.array([o.t_s for o in outputs])
    seen = np.array([math.isfinite(o.measured_px[0, 0]) for o in outputs])
    halted = np.array([bool(o.halted[0]) for o in outputs])
    speed = np.array([o.command.speed_mps[0] for o in outputs])
    t0 = clock.t0_s - t_start  # loop time 0 after the cameras' start
    in_gap = (t + t0 >= gap[0] + 0.01) & (t + t0 < gap[1] - 0.01)
    assert not seen[in_gap].any()
    last_seen = t[np.flatnonzero(seen & (t + t0 < gap[0]))[-1]]
    lost = [e for o in outputs for e in o.events if e.kind == "lost"]
    back = [e for o in outputs for e in o.events if e.kind == "reacquired"]
    assert len(lost) == 1 and len(back) == 1
    # stopped in the step that passes lost_after_s: within one period of it (the synthetic
    # cameras' thread timing jitters the steps by a few ms: 20 ms allowed)
    assert lost[0].t_s - last_seen <= 0.2 + period + 0.02
    assert np.all(speed[(t >= lost[0].t_s) & (t < back[0].t_s)] == 0.0)
    assert np.all(halted[(t >= lost[0].t_s) & (t < back[0].t_s)])
    assert np.any(speed[t > back[0].t_s] > 0.0), "never drove again"
    assert feed.cameras["middle"].lost == 1
