"""End to end, two processes, real middleware on loopback: ``pixelpath lab`` (or the lab in this
process where the test must reach inside it) and ``pixelpath run``.

Per link kind (DDS, Zenoh, serial pty) a waypoint task: the robot arrives, and its RMS cross-track
error judged by the lab's ground truth is within 2x of the same scenario in the simulator with
rendered sensing. Kill tests: SIGINT, SIGTERM, the camera stream stopping and the link dropping
leave no robot moving, within the bounds asserted (and printed) below.
"""

from __future__ import annotations

import csv
import os
import random
import signal
import socket
import subprocess
import sys
import time
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

import numpy as np
import pytest

pytest.importorskip("cv2")
pytest.importorskip("cyclonedds")
pytest.importorskip("foxglove")

SRC = str(Path(__file__).resolve().parents[2] / "src")
FPS = 30.0
WAYPOINTS = [[160.0, 240.0], [320.0, 200.0], [480.0, 240.0]]
SPEED_PX_S = 120.0
CAMERA = "width_px = 640\nheight_px = 480\nfocal_px = 600.0\nheight_m = 2.0\ntilt_deg = 0.0\n"


def _env() -> dict[str, str]:
    return {**os.environ, "PYTHONPATH": SRC + os.pathsep + os.environ.get("PYTHONPATH", "")}


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def _link(kind: str, tmp: Path) -> str:
    if kind == "dds":
        return f'{{ kind = "dds", namespace = "ada", domain_id = {random.randint(1, 200)} }}'
    if kind == "zenoh":
        port = _free_port()
        return f'{{ kind = "zenoh", namespace = "ada", connect = ["tcp/127.0.0.1:{port}"] }}'
    return f'{{ kind = "serial", port = "{tmp / "ada.tty"}" }}'


def _config(tmp: Path, kind: str, *, port: int, task: bool = True) -> Path:
    task_line = (
        f'task = {{ kind = "waypoints", waypoints_px = {WAYPOINTS}, speed_px_s = {SPEED_PX_S} }}\n'
        if task
        else ""
    )
    text = (
        f'[camera]\nsource = "http://127.0.0.1:{port}/stream.mjpg"\nfps = {FPS}\n'
        '[calibration]\nsource = "lab"\n'
        "[markers]\nsize_m = 0.12\nbody_radius_m = 0.12\n"
        "[supervisor]\nframe_timeout_s = 0.2\n"
        '[recording]\npath = "run.mcap"\nframe_every = 10\n'
        '[[robots]]\nname = "ada"\nmarker_id = 1\n'
        f"link = {_link(kind, tmp)}\n{task_line}"
        f"[lab]\nfps = {FPS}\n[lab.camera]\n{CAMERA}"
        '[[lab.robots]]\nname = "ada"\nstart_px = [150.0, 240.0]\nheading_deg = 0.0\n'
    )
    path = tmp / "lab.toml"
    path.write_text(text)
    return path


def _stop(proc: subprocess.Popen[str]) -> None:
    if proc.poll() is None:
        proc.terminate()
    try:
        proc.communicate(timeout=10)
    except subprocess.TimeoutExpired:
        proc.kill()
        proc.communicate()
    except ValueError:  # already communicated (pipes closed)
        pass


def _zero_heard(truth: dict[str, np.ndarray], after_s: float = -np.inf) -> bool:
    """After its last motion (following ``after_s``), the robot heard zero for a while (>= 5 lab
    frames) before its own timeout could fire: it was stopped by the run, not by silence."""
    speed, out = truth["speed_mps"], truth["timed_out"]
    moving = np.flatnonzero((speed > 0) & (truth["t_s"] >= after_s))
    if moving.size == 0:
        return False
    rest = np.arange(moving[-1] + 1, len(speed))
    timeout = rest[out[rest] == 1]
    end = timeout[0] if timeout.size else len(speed)
    quiet = np.arange(moving[-1] + 1, end)
    return bool(quiet.size >= 5 and np.all(speed[quiet] == 0.0))


@contextmanager
def _lab(config: Path, port: int) -> Iterator[Path]:
    """``pixelpath lab`` in its own process; yields the truth CSV's path."""
    tmp = config.parent
    ready = tmp / "ready.json"
    proc = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "pixelpath.cli",
            "lab",
            str(config),
            "--port",
            str(port),
            "--ready-file",
            str(ready),
            "--truth",
            str(tmp / "truth.csv"),
        ],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE,
        text=True,
        env=_env(),
    )
    try:
        deadline = time.monotonic() + 30
        while not ready.exists() and proc.poll() is None and time.monotonic() < deadline:
            time.sleep(0.05)
        assert ready.exists(), proc.stderr.read() if proc.stderr else ""
        yield tmp / "truth.csv"
    finally:
        _stop(proc)


def _run(config: Path, *args: str) -> subprocess.Popen[str]:
    return subprocess.Popen(
        [sys.executable, "-m", "pixelpath.cli", "run", str(config), *args],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        env=_env(),
    )


def _truth(path: Path) -> dict[str, np.ndarray]:
    with path.open() as f:
        rows = [r for r in csv.DictReader(f) if r.get("received") not in (None, "")]
    keys = ("t_s", "u_px", "v_px", "speed_mps", "turn_radps", "timed_out", "received")
    return {k: np.array([float(r[k]) for r in rows]) for k in keys}


def _commands(path: Path) -> dict[str, np.ndarray]:
    """The lab's command log: arrival time and values of every command the robot received."""
    with path.open() as f:
        rows = list(csv.DictReader(f))
    return {k: np.array([float(r[k]) for r in rows]) for k in ("t_s", "speed_mps", "turn_radps")}


def _live_path() -> Any:
    from pixelpath.live.config import task_from_config
    from pixelpath.scenario.schema import WaypointsConfig

    cfg = WaypointsConfig(kind="waypoints", waypoints_px=WAYPOINTS, speed_px_s=SPEED_PX_S)
    return task_from_config(cfg, image_size_px=(640, 480)).path  # type: ignore[union-attr]


def _moving_rms_px(path: Any, uv: np.ndarray, speed: np.ndarray) -> float:
    moving = np.flatnonzero(speed > 0)
    d = np.asarray(path.closest(uv[moving[0] : moving[-1] + 1]).distance_px)
    return float(np.sqrt(np.mean(d**2)))


@pytest.fixture(scope="module")
def sim_rms_px(tmp_path_factory: pytest.TempPathFactory) -> float:
    """The same scenario in the simulator with rendered sensing: RMS cross-track while moving."""
    from pixelpath.scenario import load_scenario
    from pixelpath.sim.world import simulate

    tmp = tmp_path_factory.mktemp("sim")
    (tmp / "sim.toml").write_text(
        f"[camera]\n{CAMERA}[markers]\nid = 1\nsize_m = 0.12\nbody_radius_m = 0.12\n"
        "[robot]\nstart_px = [150.0, 240.0]\nheading_deg = 0.0\n"
        f'[reference]\nkind = "waypoints"\nwaypoints_px = {WAYPOINTS}\nspeed_px_s = {SPEED_PX_S}\n'
        f'[sensing]\nmode = "rendered"\nrate_hz = {FPS}\nblur_px = 0.6\nimage_noise_grey = 2.0\n'
        "jpeg_quality = 90\n[run]\nduration_s = 10.0\n"
    )
    result = simulate(load_scenario(tmp / "sim.toml"))
    assert result.status == "arrived"
    tr = result.trace
    uv = np.stack([tr["u_px"], tr["v_px"]], axis=-1)
    return _moving_rms_px(result.scenario.robots[0].path, uv, tr["speed_mps"])


@pytest.mark.slow
@pytest.mark.parametrize("kind", ["dds", "zenoh", "serial"])
def test_the_robot_arrives_over_each_link_as_accurately_as_in_simulation(
    tmp_path: Path, kind: str, sim_rms_px: float
) -> None:
    pytest.importorskip({"dds": "cyclonedds", "zenoh": "zenoh", "serial": "serial"}[kind])
    port = _free_port()
    config = _config(tmp_path, kind, port=port)
    with _lab(config, port) as truth_path:
        run = _run(config, "--until-arrived", "--duration", "20", "--status-every", "5")
        try:
            _, err = run.communicate(timeout=40)
        finally:
            _stop(run)
        time.sleep(0.2)  # the lab logs a few frames at rest
    assert run.returncode == 0, err
    truth = _truth(truth_path)
    uv = np.stack([truth["u_px"], truth["v_px"]], axis=-1)
    goal = np.array(WAYPOINTS[-1])
    final = np.hypot(*(uv[-1] - goal))
    rms = _moving_rms_px(_live_path(), uv, truth["speed_mps"])
    print(
        f"{kind}: final distance to goal {final:.2f} px, RMS cross-track {rms:.2f} px "
        f"(simulated, rendered: {sim_rms_px:.2f} px); {err.strip().splitlines()[-1]}"
    )
    assert _zero_heard(truth)  # stopped by the zero it heard, not by its own timeout
    assert final < 3.0
    assert rms <= 2.0 * sim_rms_px
    if kind == "dds":
        rep = subprocess.run(
            [sys.executable, "-m", "pixelpath.cli", "replay", str(tmp_path / "run.mcap")],
            capture_output=True,
            text=True,
            env=_env(),
            timeout=60,
        )
        assert rep.returncode == 0 and "every command identical" in rep.stdout, rep.stderr


def _wait_moving(lab: Any, timeout_s: float = 20.0) -> None:
    """Wait until the lab robot drives at 0.2 m/s or more (past the start-up probe)."""
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if lab.world.state("ada").speed_mps >= 0.2:
            return
        time.sleep(0.01)
    raise AssertionError("the run never drove the robot")


def _first_zero_after(truth: dict[str, np.ndarray], t0: float) -> float:
    after = np.flatnonzero((truth["t_s"] >= t0) & (truth["speed_mps"] == 0.0))
    assert after.size, "the robot never stopped"
    return float(truth["t_s"][after[0]])


@contextmanager
def _lab_here(config: Path, port: int, *, commands_path: Path | None = None) -> Iterator[Any]:
    """The lab in this process, to stop its stream or its link from the test."""
    from pixelpath.io.live_config import read_live_config
    from pixelpath.lab.app import Lab

    lab = Lab(
        read_live_config(config),
        base_dir=config.parent,
        port=port,
        truth_path=str(config.parent / "truth.csv"),
        commands_path=None if commands_path is None else str(commands_path),
    )
    try:
        lab.start()
        yield lab
    finally:
        lab.close()


@pytest.mark.slow
@pytest.mark.parametrize(("sig", "code"), [(signal.SIGINT, 130), (signal.SIGTERM, 143)])
def test_a_signal_to_run_stops_the_lab_robot_within_a_camera_period(
    tmp_path: Path, sig: signal.Signals, code: int
) -> None:
    port = _free_port()
    config = _config(tmp_path, "dds", port=port)
    log = tmp_path / "commands.csv"
    with _lab_here(config, port, commands_path=log) as lab:
        run = _run(config, "--quiet", "--no-record")
        try:
            _wait_moving(lab)
            t_sig = time.monotonic()
            run.send_signal(sig)
            _, err = run.communicate(timeout=20)
        finally:
            _stop(run)
        time.sleep(0.1)
    assert run.returncode == code, err
    truth = _truth(tmp_path / "truth.csv")
    assert truth["speed_mps"][truth["t_s"] < t_sig][-1] > 0.05  # it was driving
    applied = _first_zero_after(truth, t_sig) - t_sig
    cmd = _commands(log)
    zero = np.flatnonzero((cmd["t_s"] > t_sig) & (cmd["speed_mps"] == 0.0))
    assert zero.size and cmd["speed_mps"][cmd["t_s"] <= t_sig][-1] > 0.05
    heard = float(cmd["t_s"][zero[0]] - t_sig)
    print(
        f"{sig.name}: the lab robot heard zero {1000 * heard:.1f} ms after the signal "
        f"(applied by the next lab frame, {1000 * applied:.0f} ms)"
    )
    # within one camera period plus the link's latency (the signal needs no frame to act on)
    assert heard <= 1.0 / FPS + 0.01
    assert applied <= 2.0 / FPS + 0.05  # and the truth, logged per lab frame, shows it
    assert _zero_heard(truth)


#: What the camera-stop bound allows beyond one camera period, the default ``overdue_margin_s``
#: (30 ms, the webcam jitter allowance) and the link's latency: the last frame's way from the
#: lab's stream to the run's reader thread (HTTP + JPEG decoding, ~2 ms), the frame-less step and
#: the sender thread's wake-up (~1 ms), and the scheduling of four busy processes on a shared
#: 2-core machine (the rest). Measured total beyond period + margin: see the printed numbers.
STOP_TOLERANCE_S = 0.025
MARGIN_S = 0.03  # [supervisor] overdue_margin_s's default


@pytest.mark.slow
@pytest.mark.parametrize("kind", ["dds", "zenoh", "serial"])
def test_a_stopped_camera_stream_stops_the_robot_within_a_period_and_tracking_resumes(
    tmp_path: Path, kind: str
) -> None:
    pytest.importorskip({"dds": "cyclonedds", "zenoh": "zenoh", "serial": "serial"}[kind])
    port = _free_port()
    config = _config(tmp_path, kind, port=port)
    log = tmp_path / "commands.csv"
    with _lab_here(config, port, commands_path=log) as lab:
        server = lab._server
        publish = server.publish
        stream = {"on": True, "last_s": float("nan")}

        def gated(jpeg: bytes, t_s: float, channel: str | None = None) -> None:
            if stream["on"]:
                publish(jpeg, t_s, channel)
                stream["last_s"] = time.monotonic()  # the frame has left the camera

        server.publish = gated
        run = _run(config, "--quiet")
        try:
            _wait_moving(lab)
            stream["on"] = False  # the stream stalls: no more frames
            time.sleep(0.6)  # past frame_timeout_s (0.2 s): overdue, then stalled
            moving = lab.world.state("ada").speed_mps
            t_last = stream["last_s"]  # the last frame that left before the stall
            t_resume = time.monotonic()
            stream["on"] = True
            time.sleep(1.5)
            run.send_signal(signal.SIGINT)
            _, err = run.communicate(timeout=20)
        finally:
            _stop(run)
    assert run.returncode == 130, err
    cmd = _commands(log)
    before = cmd["speed_mps"][cmd["t_s"] <= t_last]
    assert before.size and before[-1] > 0.05  # it was driving when the last frame left
    zero = np.flatnonzero((cmd["t_s"] > t_last) & (cmd["speed_mps"] == 0.0))
    assert zero.size, "the robot never heard zero"
    delay = float(cmd["t_s"][zero[0]] - t_last)
    # after the first zero, only zero until the frames came back (the keep-alive sends zero)
    stalled = (cmd["t_s"] >= cmd["t_s"][zero[0]]) & (cmd["t_s"] < t_resume)
    assert np.all(cmd["speed_mps"][stalled] == 0.0) and stalled.sum() >= 8
    print(
        f"camera stopped ({kind}): the lab robot heard zero {1000 * delay:.1f} ms after the "
        f"last frame left the stream (period {1000 / FPS:.1f} ms + margin {1000 * MARGIN_S:.0f} ms "
        f"+ {1000 * (delay - 1 / FPS - MARGIN_S):.1f} ms)"
    )
    assert moving == 0.0
    assert delay <= 1.0 / FPS + MARGIN_S + STOP_TOLERANCE_S
    truth = _truth(tmp_path / "truth.csv")
    held = (truth["t_s"] > t_last + 0.1) & (truth["t_s"] < t_resume)
    assert np.all(truth["speed_mps"][held] == 0.0) and np.all(truth["timed_out"][held] == 0)
    assert np.any(truth["speed_mps"][truth["t_s"] > t_resume + 0.3] > 0.05)  # tracking resumed
    from pixelpath.record.replay import read_recording

    kinds = [e["kind"] for e in read_recording(tmp_path / "run.mcap").events if e["robot"] is None]
    # (a jittery frame earlier may have been overdue too: an overdue then resumed at once)
    stall = ["frame_overdue", "stalled", "resumed"]
    assert any(kinds[i : i + 3] == stall for i in range(len(kinds))), kinds


@pytest.mark.slow
def test_a_dropped_serial_link_stops_the_robot_by_its_own_timeout(tmp_path: Path) -> None:
    pytest.importorskip("serial")
    port = _free_port()
    config = _config(tmp_path, "serial", port=port)
    with _lab_here(config, port) as lab:
        run = _run(config, "--quiet", "--no-record")
        try:
            _wait_moving(lab)
            for listener in lab._listeners:  # the robot's end of the serial line goes away
                listener.close()
            t_drop = time.monotonic()
            time.sleep(1.0)
            state = lab.world.state("ada")
            run.send_signal(signal.SIGINT)
            _, err = run.communicate(timeout=20)
        finally:
            _stop(run)
    truth = _truth(tmp_path / "truth.csv")
    delay = _first_zero_after(truth, t_drop) - t_drop
    print(f"serial link dropped: the lab robot stopped {1000 * delay:.0f} ms later (its timeout)")
    assert state.speed_mps == 0.0 and state.timed_out
    assert delay <= 0.5 + 1.0 / FPS + 0.05  # the robot-side timeout
    assert run.returncode == 130, err
