"""``pixelpath run`` on a folder of frames with a log link, ``replay`` and ``export`` of its
recording, the signals and the exit codes (no middleware: tests/live/test_e2e.py has those)."""

from __future__ import annotations

import json
import os
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

cv2 = pytest.importorskip("cv2")
pytest.importorskip("foxglove")

SRC = str(Path(__file__).resolve().parents[2] / "src")


def _env() -> dict[str, str]:
    env = dict(os.environ)
    env["PYTHONPATH"] = SRC + os.pathsep + env.get("PYTHONPATH", "")
    return env


def _pixelpath(*args: str, timeout: float = 60) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-m", "pixelpath.cli", *args],
        capture_output=True,
        text=True,
        env=_env(),
        timeout=timeout,
    )


def _frames(folder: Path, n: int) -> None:
    """A marker (id 3) moving up 2 px a frame in 640x360 frames."""
    folder.mkdir()
    d = cv2.aruco.getPredefinedDictionary(cv2.aruco.DICT_4X4_50)
    m = cv2.aruco.generateImageMarker(d, 3, 60)
    for k in range(n):
        img = np.full((360, 640, 3), 255, np.uint8)
        v = 250 - (2 * k) % 200
        img[v : v + 60, 300:360] = m[:, :, None]
        cv2.imwrite(str(folder / f"f{k:03d}.png"), img)


CONFIG = """
[camera]
source = "{source}"
fps = 30.0

[calibration]
source = "lab"

[markers]
dictionary = "DICT_4X4_50"

[supervisor]
frame_timeout_s = 0.2

[recording]
path = "run.mcap"
frame_every = 5

[[robots]]
name = "ada"
marker_id = 3
link = {{ kind = "log", stop_repeat_s = 0.2 }}
task = {{ kind = "waypoints", waypoints_px = [[330.0, 280.0], [330.0, 150.0]], speed_px_s = 40.0 }}

[lab]
"""


@pytest.fixture(scope="module")
def folder_run(
    tmp_path_factory: pytest.TempPathFactory,
) -> tuple[Path, subprocess.CompletedProcess[str]]:
    tmp = tmp_path_factory.mktemp("run")
    _frames(tmp / "frames", 45)
    (tmp / "live.toml").write_text(CONFIG.format(source="frames"))
    return tmp, _pixelpath("run", str(tmp / "live.toml"), "--status-every", "0.3")


def test_a_run_on_a_folder_drives_stops_and_records(
    folder_run: tuple[Path, subprocess.CompletedProcess[str]],
) -> None:
    tmp, proc = folder_run
    assert proc.returncode == 0, proc.stderr
    assert "ada: running" in proc.stdout  # the status line
    sent = [line for line in proc.stderr.splitlines() if line.startswith("ada v=")]
    speeds = [float(line.split()[1][2:]) for line in sent]
    assert max(speeds) > 0.01  # it drove
    assert sent[-1] == "ada v=0.0000 w=0.0000"  # and the last command sent is zero
    assert "capture to command" in proc.stderr
    assert (tmp / "run.mcap").stat().st_size > 1000


def test_replay_reproduces_the_run_and_export_writes_the_files(
    folder_run: tuple[Path, subprocess.CompletedProcess[str]],
) -> None:
    tmp, _ = folder_run
    rep = _pixelpath("replay", str(tmp / "run.mcap"))
    assert rep.returncode == 0, rep.stderr
    assert "every command identical (float64 bytes)" in rep.stdout
    out = tmp / "export"
    exp = _pixelpath("export", str(tmp / "run.mcap"), "--out", str(out))
    assert exp.returncode == 0, exp.stderr
    metrics = json.loads((out / "metrics.json").read_text())
    assert metrics["steps"] >= 30 and metrics["robots"]["ada"]["frames"] == metrics["steps"]
    header = (out / "trace.csv").read_text().splitlines()[0]
    assert header.startswith("t_s,robot,x_m,y_m,heading_rad,u_px,v_px")
    assert (out / "path.png").stat().st_size > 0 and (out / "speeds.png").stat().st_size > 0


def test_replay_of_something_else_is_one_line(tmp_path: Path) -> None:
    bad = tmp_path / "x.mcap"
    bad.write_text("hello")
    proc = _pixelpath("replay", str(bad))
    assert proc.returncode == 2
    assert proc.stderr.count("\n") == 1 and "not a readable MCAP recording" in proc.stderr


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


@pytest.mark.parametrize("source", ["97", "http://127.0.0.1:{port}/stream.mjpg"])
def test_an_unreachable_camera_is_exit_2_one_line_nothing_sent(tmp_path: Path, source: str) -> None:
    (tmp_path / "live.toml").write_text(CONFIG.format(source=source.format(port=_free_port())))
    proc = _pixelpath("run", str(tmp_path / "live.toml"))
    assert proc.returncode == 2
    assert proc.stderr.count("\n") == 1, proc.stderr
    assert "cannot open the camera" in proc.stderr
    assert "ada v=" not in proc.stderr and proc.stdout == ""  # nothing sent
    assert not (tmp_path / "run.mcap").exists()


@pytest.mark.parametrize(("sig", "code"), [(signal.SIGINT, 130), (signal.SIGTERM, 143)])
def test_a_signal_stops_every_robot_and_exits_with_its_code(
    tmp_path: Path, sig: signal.Signals, code: int
) -> None:
    _frames(tmp_path / "frames", 150)  # 5 s of frames
    (tmp_path / "live.toml").write_text(CONFIG.format(source="frames"))
    proc = subprocess.Popen(
        [sys.executable, "-m", "pixelpath.cli", "run", str(tmp_path / "live.toml")],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        env=_env(),
    )
    try:
        assert proc.stderr is not None
        deadline = time.monotonic() + 30
        while time.monotonic() < deadline:  # wait until it drives
            line = proc.stderr.readline()
            if line.startswith("ada v=") and float(line.split()[1][2:]) > 0.02:
                break
        proc.send_signal(sig)
        _, err = proc.communicate(timeout=20)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    assert proc.returncode == code, err
    sent = [line for line in err.splitlines() if line.startswith("ada v=")]
    assert sent and sent[-1] == "ada v=0.0000 w=0.0000"
    assert (tmp_path / "run.mcap").exists()
