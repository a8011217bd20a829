"""The virtual lab: robots integrate what they hear on real links, stop on silence, and the camera
stream shows their markers where they are."""

from __future__ import annotations

import json
import math
import os
import random
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from pixelpath.lab.app import Lab
from pixelpath.links import LinkActuator, LinkTiming, make_link, scalar_command
from pixelpath.live.config import parse_live_config

cv2 = pytest.importorskip("cv2")
pytest.importorskip("cyclonedds")

SRC = Path(__file__).resolve().parents[2] / "src"


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def lab_config(links: list[dict[str, Any]], **lab: Any) -> dict[str, Any]:
    robots = [{"name": f"r{i}", "marker_id": i + 1, "link": link} for i, link in enumerate(links)]
    return {
        "camera": {"source": "http://127.0.0.1:1/stream.mjpg"},
        "calibration": {"source": "lab"},
        "markers": {"size_m": 0.1, "body_radius_m": 0.12},
        "robots": robots,
        "lab": {
            "camera": {"width_px": 640, "height_px": 480, "focal_px": 500.0, "tilt_deg": 0.0},
            "robots": [
                {"name": f"r{i}", "start_px": [200.0 + 200.0 * i, 240.0], "heading_deg": 0.0}
                for i in range(len(links))
            ],
            "fps": 20.0,
            **lab,
        },
    }


def dds(domain: int, ns: str = "r0") -> dict[str, Any]:
    return {"kind": "dds", "namespace": ns, "domain_id": domain}


def drive(link: Any, speed: float, duration_s: float, rate_hz: float = 20.0) -> float:
    """Send ``speed`` at ``rate_hz`` for ``duration_s``; returns the time of the last send."""
    end = time.monotonic() + duration_s
    last = time.monotonic()
    while time.monotonic() < end:
        link.send(scalar_command(speed, 0.0))
        last = time.monotonic()
        time.sleep(1.0 / rate_hz)
    return last


def wait_for(predicate: Any, timeout_s: float = 5.0) -> None:
    deadline = time.monotonic() + timeout_s
    while not predicate() and time.monotonic() < deadline:
        time.sleep(0.01)
    assert predicate()


def test_lab_robot_integrates_dds_commands_and_times_out() -> None:
    d = random.randint(1, 200)
    cfg = parse_live_config(lab_config([dds(d)]))
    with Lab(cfg) as lab:
        link = make_link("r0", cfg.robots[0].link)
        try:
            x0 = lab.world.state("r0").pose[0]
            wait_for(lambda: link.matched_subscribers() > 0)  # type: ignore[attr-defined]
            t_first = time.monotonic()
            t_last = drive(link, 0.2, 1.0)
            moved = lab.world.state("r0").pose[0] - x0
            assert moved == pytest.approx(0.2 * (time.monotonic() - t_first), abs=0.03)
            time.sleep(1.0)  # silence: the robot's own 0.5 s timeout stops it
            state = lab.world.state("r0")
        finally:
            link.close()
    assert state.timed_out and state.speed_mps == 0.0
    travelled = state.pose[0] - x0
    expected = 0.2 * (t_last - t_first + 0.5)  # it kept the last command for 0.5 s, no longer
    assert travelled == pytest.approx(expected, abs=0.03)
    assert lab.world.timeouts == 1
    assert abs(state.pose[1] - lab.world.state("r0").pose[1]) < 1e-12


def test_stream_opens_and_shows_the_marker_where_the_robot_is() -> None:
    d = random.randint(1, 200)
    cfg = parse_live_config(lab_config([dds(d, "r0"), dds(d, "r1")]))
    with Lab(cfg, port=free_port()) as lab:
        assert lab.ready is not None
        cap = cv2.VideoCapture(lab.ready.stream_url, cv2.CAP_FFMPEG)
        try:
            assert cap.isOpened()
            ok, frame = cap.read()
        finally:
            cap.release()
        states = lab.world.states()
    assert ok and frame.shape[:2] == (480, 640)
    detector = cv2.aruco.ArucoDetector(
        cv2.aruco.getPredefinedDictionary(cv2.aruco.DICT_5X5_50), cv2.aruco.DetectorParameters()
    )
    corners, ids, _ = detector.detectMarkers(cv2.cvtColor(frame, cv2.COLOR_BGR2GRAY))
    assert ids is not None and sorted(ids.ravel().tolist()) == [1, 2]
    truth = lab.marker_plane.apply(np.array([s.pose[:2] for s in states]))
    for c, marker in zip(corners, ids.ravel(), strict=True):
        centre = c.reshape(4, 2).mean(axis=0)
        assert np.linalg.norm(centre - truth[int(marker) - 1]) < 1.5  # px; nadir view, still robots


def test_zenoh_and_serial_robots(tmp_path: Path) -> None:
    pytest.importorskip("zenoh")
    pytest.importorskip("serial")
    port = free_port()
    links = [
        {"kind": "zenoh", "namespace": "r0", "connect": [f"tcp/127.0.0.1:{port}"]},
        {"kind": "serial", "port": str(tmp_path / "r1.tty")},
    ]
    cfg = parse_live_config(
        lab_config(
            links,
            ready_file=str(tmp_path / "ready.json"),
            commands_path=str(tmp_path / "commands.csv"),
        )
    )
    with Lab(cfg) as lab:
        ready = json.loads((tmp_path / "ready.json").read_text())
        assert ready["robots"]["r0"] == {"kind": "zenoh", "key": "r0/cmd_vel"}
        assert ready["robots"]["r1"]["port"] == str(tmp_path / "r1.tty")
        assert ready["robots"]["r1"]["device"].startswith("/dev/pts/")
        act = LinkActuator(
            {r.name: make_link(r.name, r.link) for r in cfg.robots}, LinkTiming(rate_hz=20.0)
        )
        try:
            out = _output(("r0", "r1"), 0.1, 0.5)
            end = time.monotonic() + 1.0
            while time.monotonic() < end:
                act.send(out)
                time.sleep(0.05)
            moving = [lab.world.state(n) for n in ("r0", "r1")]
            act.stop_all()
            time.sleep(0.1)
            stopped = [lab.world.state(n) for n in ("r0", "r1")]
        finally:
            act.close()
    for s in moving:
        assert (s.speed_mps, s.turn_radps) == pytest.approx((0.1, 0.5), abs=1e-6)
        assert s.received >= 15 and s.pose[2] == pytest.approx(0.5 * 1.0, abs=0.15)
    for s in stopped:
        assert (s.speed_mps, s.turn_radps) == (0.0, 0.0) and not s.timed_out
    assert not (tmp_path / "ready.json").exists()  # removed when the lab closed
    rows = [r.split(",") for r in (tmp_path / "commands.csv").read_text().splitlines()]
    assert rows[0] == ["t_s", "robot", "speed_mps", "turn_radps"]
    for name in ("r0", "r1"):
        mine = [r for r in rows[1:] if r[1] == name]
        assert len(mine) == lab.world.state(name).received
        assert sum((float(r[2]), float(r[3])) == (0.1, 0.5) for r in mine) >= 15
        assert (float(mine[-1][2]), float(mine[-1][3])) == (0.0, 0.0)
        times = [float(r[0]) for r in mine]
        assert times == sorted(times)


def _output(robots: tuple[str, ...], v: float, w: float) -> Any:
    from pixelpath.records import LoopOutput

    n = len(robots)
    values = np.zeros((n, 11))
    values[:, 0], values[:, 1] = v, w
    return LoopOutput(0.0, robots, ("running",) * n, values, np.zeros((n, 4), dtype=bool))


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM])
def test_cli_lab_writes_ready_file_and_stops_cleanly_on_signals(tmp_path: Path, sig: int) -> None:
    d = random.randint(1, 200)
    config = tmp_path / "lab.toml"
    config.write_text(
        '[camera]\nsource = 0\n[calibration]\nsource = "lab"\n'
        f'[[robots]]\nname = "ada"\nmarker_id = 1\nlink = {{ kind = "dds", domain_id = {d} }}\n'
        "[lab]\nfps = 10.0\n[lab.camera]\nwidth_px = 320\nheight_px = 240\nfocal_px = 250.0\n"
    )
    ready_file = tmp_path / "ready.json"
    env = {**os.environ, "PYTHONPATH": str(SRC)}
    proc = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "pixelpath.cli",
            "lab",
            str(config),
            "--ready-file",
            str(ready_file),
            "--truth",
            str(tmp_path / "truth.csv"),
        ],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        env=env,
    )
    try:
        deadline = time.monotonic() + 30.0
        while not ready_file.exists() and time.monotonic() < deadline and proc.poll() is None:
            time.sleep(0.05)
        ready = json.loads(ready_file.read_text())
        assert ready["pid"] == proc.pid and ready["stream_url"].startswith("http://127.0.0.1:")
        assert proc.stdout is not None
        first = proc.stdout.readline()  # printed once the lab runs (blocks until then)
        assert first.startswith("pixelpath lab: camera stream http://127.0.0.1:"), first
        time.sleep(0.3)
        proc.send_signal(signal.SIGUSR1)  # cut the links, and restore them
        time.sleep(0.2)
        proc.send_signal(signal.SIGUSR1)
        time.sleep(0.2)
        proc.send_signal(sig)
        out, err = proc.communicate(timeout=10)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.communicate()
    assert proc.returncode == 0, err
    assert "frames" in out
    assert "Traceback" not in err
    assert "links cut: the robots hear nothing" in err and "links restored" in err
    assert not ready_file.exists()
    rows = (tmp_path / "truth.csv").read_text().splitlines()
    assert rows[0].startswith("t_s,frame,robot,x_m") and len(rows) >= 3
    assert math.isfinite(float(rows[-1].split(",")[3]))


def test_cli_lab_bad_config_is_one_line(tmp_path: Path) -> None:
    config = tmp_path / "lab.toml"
    config.write_text(
        '[camera]\nsource = 0\n[calibration]\npath = "c.json"\n'
        '[[robots]]\nname = "ada"\nmarker_id = 1\nlink = { kind = "none" }\n'
    )
    proc = subprocess.run(
        [sys.executable, "-m", "pixelpath.cli", "lab", str(config)],
        capture_output=True,
        text=True,
        env={**os.environ, "PYTHONPATH": str(SRC)},
        timeout=30,
        check=False,
    )
    assert proc.returncode == 2
    assert (
        proc.stderr.strip()
        == "pixelpath: error: lab: the config has no [lab] table (the virtual world)"
    )


def test_read_ready_file(tmp_path: Path) -> None:
    from pixelpath.errors import TransportError
    from pixelpath.lab import read_ready_file

    d = random.randint(1, 200)
    cfg = parse_live_config(lab_config([dds(d)], ready_file=str(tmp_path / "ready.json")))
    with Lab(cfg) as lab:
        ready = read_ready_file(tmp_path / "ready.json", timeout_s=1.0)
        assert ready == lab.ready
    with pytest.raises(TransportError, match="no ready file"):
        read_ready_file(tmp_path / "ready.json", timeout_s=0.05)
    (tmp_path / "bad.json").write_text("{}")
    with pytest.raises(TransportError, match="not a lab ready file"):
        read_ready_file(tmp_path / "bad.json")


def test_a_deaf_lab_drops_commands_and_the_robot_times_out() -> None:
    d = random.randint(1, 200)
    cfg = parse_live_config(lab_config([dds(d)]))
    with Lab(cfg) as lab:
        link = make_link("r0", cfg.robots[0].link)
        try:
            wait_for(lambda: link.matched_subscribers() > 0)  # type: ignore[attr-defined]
            drive(link, 0.2, 0.3)
            assert lab.world.state("r0").speed_mps == 0.2
            lab.world.deaf = True
            drive(link, 0.2, 0.8)  # still sending, but nothing arrives
            state = lab.world.state("r0")
        finally:
            link.close()
    assert state.timed_out and state.speed_mps == 0.0 and lab.world.dropped >= 10
