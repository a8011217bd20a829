"""``pixelpath replay REC.mcap --console``: a recording of ``pixelpath run`` in the console, in
headless Chromium (Playwright, Debian's browser), read-only, with a time slider.

The recording: ``pixelpath run`` on a folder of frames (a marker moving up; a log link), with the
camera images recorded. Seek to the middle with the slider: the page shows the recorded state of
that step (the robot's estimate, state, trail so far, events so far, the step's image); a command
is refused with the reason; Play runs to the end; the page logs no JavaScript error. The command
line prints the address and stops on SIGTERM (exit 143; Ctrl-C exits 0).
"""

from __future__ import annotations

import os
import re
import shutil
import subprocess
import sys
import threading
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np
import pytest

pytest.importorskip("cv2")
pytest.importorskip("foxglove")
pytest.importorskip("playwright")
pytest.importorskip("uvicorn")

from playwright.sync_api import Page, sync_playwright

from pixelpath.console.replay import RecordingView, ReplayConsole, load_view

CHROMIUM = shutil.which("chromium")
pytestmark = pytest.mark.skipif(CHROMIUM is None, reason="Debian's chromium is not installed")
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
SRC = str(Path(__file__).resolve().parents[2] / "src")
CONFIG = """
[camera]
source = "frames"
fps = 30.0

[calibration]
source = "lab"

[markers]
dictionary = "DICT_4X4_50"

[supervisor]
frame_timeout_s = 0.2

[recording]
path = "run.mcap"
frame_every = 3

[[robots]]
name = "ada"
marker_id = 3
link = { kind = "log", stop_repeat_s = 0.2 }
task = { kind = "waypoints", waypoints_px = [[330.0, 280.0], [330.0, 150.0]], speed_px_s = 40.0 }

[lab]
"""


def _env() -> dict[str, str]:
    return {**os.environ, "PYTHONPATH": SRC + os.pathsep + os.environ.get("PYTHONPATH", "")}


@pytest.fixture(scope="module")
def recording(tmp_path_factory: pytest.TempPathFactory) -> Path:
    import cv2

    tmp = tmp_path_factory.mktemp("replay_console")
    folder = tmp / "frames"
    folder.mkdir()
    d = cv2.aruco.getPredefinedDictionary(cv2.aruco.DICT_4X4_50)
    m = cv2.aruco.generateImageMarker(d, 3, 60)
    for k in range(60):  # a marker moving up 2 px a frame in 640x360 frames
        img = np.full((360, 640, 3), 255, np.uint8)
        v = 250 - 2 * k
        img[v : v + 60, 300:360] = m[:, :, None]
        cv2.imwrite(str(folder / f"f{k:03d}.png"), img)
    (tmp / "live.toml").write_text(CONFIG)
    proc = subprocess.run(
        [sys.executable, "-m", "pixelpath.cli", "run", str(tmp / "live.toml"), "--quiet"],
        capture_output=True,
        text=True,
        env=_env(),
        timeout=60,
    )
    assert proc.returncode == 0, proc.stderr
    return tmp / "run.mcap"


@pytest.fixture(scope="module")
def console(recording: Path) -> Iterator[ReplayConsole]:
    con = ReplayConsole(load_view(recording), port=0)
    con.start()
    thread = threading.Thread(target=con.run, daemon=True)
    thread.start()
    try:
        yield con
    finally:
        con.close()
        thread.join(10.0)
        assert not thread.is_alive()
        assert con.hub.last_error is None


@pytest.fixture(scope="module")
def page(console: ReplayConsole) -> Iterator[tuple[Page, list[str]]]:
    errors: list[str] = []
    with sync_playwright() as p:
        browser = p.chromium.launch(executable_path=CHROMIUM, args=ARGS)
        pg = browser.new_page(viewport={"width": 1500, "height": 900})
        pg.on("pageerror", lambda e: errors.append(f"pageerror: {e}"))
        pg.on("console", lambda m: errors.append(m.text) if m.type == "error" else None)
        pg.goto(console.url)
        pg.wait_for_function("window.ppStats && window.ppStats.frames >= 1", timeout=20_000)
        yield pg, errors
        browser.close()


def test_the_view_reads_the_recording(console: ReplayConsole) -> None:
    v: RecordingView = console.view
    assert v.robots == ("ada",) and v.image_size_px == (640, 360)
    # 60 frames at 30 Hz; a loaded machine drops some (the camera keeps only the newest)
    assert len(v.outputs) >= 20 and np.all(np.diff(v.times_s) > 0)
    # every 3rd processed frame was recorded, each at its step's loop time
    assert len(v.frames) >= len(v.outputs) // 3 - 1
    assert all(f[:2] == b"\xff\xd8" for f in v.frames)  # JPEG
    k = len(v.outputs) // 2
    assert v.frame_time_at(k) is not None and v.frame_time_at(k) <= v.times_s[k] + 1e-6  # type: ignore[operator]
    assert sum(len(e) for e in v.events) >= 1  # the supervisor's events (started, arrived, ...)
    assert v.tasks["ada"] is not None  # the config's path, drawn from the start


def test_seek_to_the_middle_shows_the_state_then(
    console: ReplayConsole, page: tuple[Page, list[str]]
) -> None:
    pg, errors = page
    v = console.view
    assert pg.is_visible("#replaybar") and not pg.is_visible("#go") and not pg.is_visible("#stop")
    frames_before = int(pg.evaluate("window.ppStats.frames"))
    pg.click("#seek")  # the slider's middle
    pg.wait_for_function("window.ppStats.replies.some(r => r.command === 'seek')", timeout=5000)
    t_seek = float(pg.evaluate("Number(document.getElementById('seek').value)"))
    k = v.step_at(t_seek)
    t_k = float(v.times_s[k])
    mid = 0.5 * (v.times_s[0] + v.times_s[-1])
    assert abs(t_seek - mid) < 0.1 * (v.times_s[-1] - v.times_s[0])
    # the page shows step k: its time, the robot's recorded estimate and state, the step's image
    pg.wait_for_function(
        f"window.ppRobot('ada') && Math.abs(window.ppStats.frameT - {t_k}) < 1e-6 "
        f"&& window.ppStats.frames > {frames_before}",
        timeout=5000,
    )
    shown: dict[str, Any] = pg.evaluate("window.ppRobot('ada')")
    out = v.outputs[k]
    assert shown["state"] == out.state[0]
    assert np.allclose(shown["position_px"], out.values[0, 2:4], atol=0.006)
    assert f"{t_k:.2f} /" in pg.inner_text("#clock")
    # the trail is the recorded estimates up to then (the history the seek sent), no later
    trail = np.array(pg.evaluate("window.ppTrail('ada')"))
    est = np.array([o.values[0, 2:4] for o in v.outputs[: k + 1]])
    est = est[np.isfinite(est).all(axis=1)]
    assert len(trail) == len(est)
    assert (
        np.allclose(trail[:, 1:], est, atol=0.006) and trail[-1, 0] <= t_k + 1e-4
    )  # times rounded to 0.1 ms
    # the events so far, none later
    listed = pg.inner_text("#events")
    before = {e["kind"] for evs in v.events[: k + 1] for e in evs}
    later = {e["kind"] for evs in v.events[k + 1 :] for e in evs} - before
    assert before and all(kind in listed for kind in before)
    assert not any(kind in listed for kind in later)
    assert not errors


def test_commands_are_refused_and_play_runs_to_the_end(
    console: ReplayConsole, page: tuple[Page, list[str]], tmp_path: Path
) -> None:
    pg, errors = page
    pg.evaluate("window.ppSend({type: 'go', robot: null})")
    pg.wait_for_selector("#refusal:not([hidden])", timeout=5000)
    assert "replays a recording" in pg.inner_text("#refusal")
    pg.keyboard.press("Space")  # space plays a recording (there is no Stop to press)
    pg.wait_for_function("document.getElementById('play').textContent === 'Pause'", timeout=5000)
    end = float(console.view.times_s[-1])
    pg.wait_for_function(
        f"document.getElementById('play').textContent === 'Play' "
        f"&& Math.abs(Number(document.getElementById('seek').value) - {end}) < 1e-3",
        timeout=15_000,
    )
    pg.screenshot(path=str(tmp_path / "replay.png"))
    assert not errors


def test_the_command_line_serves_the_recording(recording: Path) -> None:
    proc = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "pixelpath.cli",
            "replay",
            str(recording),
            "--console",
            "--port",
            "0",
        ],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        env=_env(),
    )
    try:
        assert proc.stdout is not None
        line = proc.stdout.readline()
        url = re.search(r"(http://127\.0\.0\.1:\d+/)", line)
        assert url, line
        assert " steps, " in proc.stdout.readline()  # what the recording holds
        import httpx

        scene = httpx.get(url.group(1) + "api/scene", timeout=10).json()
        assert scene["replay"] is True and scene["robots"] == ["ada"]
    finally:
        # SIGTERM (exit 143), not SIGINT: a test run started in the background by a shell has
        # SIGINT ignored, and so has every process it starts
        proc.terminate()
        try:
            out, err = proc.communicate(timeout=15)
        except subprocess.TimeoutExpired:
            proc.kill()
            out, err = proc.communicate()
    assert proc.returncode == 143, err + out


def test_operator_calls_are_shown_when_the_recording_has_them(tmp_path: Path) -> None:
    """A recording with ``/pixelpath/operator`` (format 2): the calls are listed as events of the
    step that applied them; without the channel nothing is missing but them."""
    import foxglove

    from pixelpath.record.mcap import Recorder
    from pixelpath.records import LoopOutput

    path = tmp_path / "ops.mcap"
    rec = Recorder(path, config_toml=CONFIG, calibration_json=None, image_size_px=(640, 360))
    if "/pixelpath/operator" not in rec._json:  # a pixelpath without the channel yet
        rec._json["/pixelpath/operator"] = foxglove.Channel(
            "/pixelpath/operator", message_encoding="json", context=rec._ctx
        )
    values = np.zeros((1, 11))
    for k in range(3):
        out = LoopOutput(k / 30, ("ada",), ("idle",), values, np.zeros((1, 4), dtype=bool))
        rec.tick(k / 30, [], [], out)
        if k == 1:
            call = {"k": 1, "t_s": 1 / 30, "call": "emergency_stop", "robot": None}
            rec._log("/pixelpath/operator", {**call, "start": True, "reason": "console"})
    rec.close()
    view = load_view(path)
    assert [len(e) for e in view.events] == [0, 1, 0]
    (event,) = view.events[1]
    assert event["kind"] == "operator: emergency_stop" and event["reason"] == "console"
    assert "/pixelpath/operator" in view.topics and view.frames == []
