"""``pixelpath run --console`` end to end: ``pixelpath lab`` and ``pixelpath run --console`` as two
processes on loopback (DDS link), the page in headless Chromium (Playwright, Debian's browser).

Click waypoints on the lab camera's image, Go: the lab robot arrives (judged by the lab's ground
truth); Stop halts it at the loop's next step (the run's recording: the first step after the
command zero and halted, and the lab robot heard zero). The browser's commands reach the live loop
through the one ``runtime.run`` of ``pixelpath run``.
"""

from __future__ import annotations

import csv
import os
import random
import re
import shutil
import signal
import socket
import subprocess
import sys
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np
import pytest

pytest.importorskip("cv2")
pytest.importorskip("cyclonedds")
pytest.importorskip("foxglove")
pytest.importorskip("playwright")
pytest.importorskip("uvicorn")

from playwright.sync_api import Page, sync_playwright

CHROMIUM = shutil.which("chromium")
pytestmark = [
    pytest.mark.slow,
    pytest.mark.skipif(CHROMIUM is None, reason="Debian's chromium is not installed"),
]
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
FPS = 30.0
# the lab robot starts at (150, 240) px facing +u: a short path that leaves in that direction
CLICKS = [(200.0, 241.0), (250.0, 234.0), (290.0, 238.0)]


def _env() -> dict[str, str]:
    return {**os.environ, "PYTHONPATH": SRC + os.pathsep + os.environ.get("PYTHONPATH", "")}


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def _config(tmp: Path, port: int) -> Path:
    text = (
        f'[camera]\nsource = "http://127.0.0.1:{port}/stream.mjpg"\nfps = {FPS}\n'
        '[calibration]\nsource = "lab"\n'
        "[markers]\nsize_m = 0.12\nbody_radius_m = 0.12\n"
        "[supervisor]\nframe_timeout_s = 0.2\n"
        '[[robots]]\nname = "ada"\nmarker_id = 1\n'
        f'link = {{ kind = "dds", namespace = "ada", domain_id = {random.randint(1, 200)} }}\n'
        f"[lab]\nfps = {FPS}\n[lab.camera]\n"
        "width_px = 640\nheight_px = 480\nfocal_px = 600.0\nheight_m = 2.0\ntilt_deg = 0.0\n"
        '[[lab.robots]]\nname = "ada"\nstart_px = [150.0, 240.0]\nheading_deg = 0.0\n'
    )
    path = tmp / "lab.toml"
    path.write_text(text)
    return path


def _stop(proc: subprocess.Popen[str], sig: int = signal.SIGTERM) -> None:
    if proc.poll() is None:
        proc.send_signal(sig)
    try:
        proc.communicate(timeout=15)
    except subprocess.TimeoutExpired:
        proc.kill()
        proc.communicate()


@pytest.fixture(scope="module")
def live(tmp_path_factory: pytest.TempPathFactory) -> Iterator[dict[str, Any]]:
    """The lab and ``pixelpath run --console`` (recording), and the console's URL."""
    tmp = tmp_path_factory.mktemp("live_console")
    port = _free_port()
    config = _config(tmp, port)
    ready = tmp / "ready.json"
    lab = subprocess.Popen(
        [
            *(sys.executable, "-m", "pixelpath.cli", "lab", str(config), "--port", str(port)),
            *("--ready-file", str(ready), "--truth", str(tmp / "truth.csv")),
        ],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE,
        text=True,
        env=_env(),
    )
    run = None
    try:
        deadline = time.monotonic() + 30
        while not ready.exists() and lab.poll() is None and time.monotonic() < deadline:
            time.sleep(0.05)
        assert ready.exists(), lab.stderr.read() if lab.stderr else ""
        run = subprocess.Popen(
            [
                *(sys.executable, "-m", "pixelpath.cli", "run", str(config), "--console"),
                *("--port", "0", "--record", str(tmp / "run.mcap"), "--status-every", "5"),
            ],
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
            env=_env(),
        )
        assert run.stdout is not None
        line = run.stdout.readline()  # the first line is the console's address
        m = re.search(r"(http://127\.0\.0\.1:\d+/)", line)
        assert m, line + (run.stderr.read() if run.stderr else "")
        yield {"url": m.group(1), "run": run, "lab": lab, "tmp": tmp}
    finally:
        if run is not None:
            _stop(run)
        _stop(lab)


@pytest.fixture(scope="module")
def page(live: dict[str, Any]) -> Iterator[tuple[Page, list[str]]]:
    errors: list[str] = []
    with sync_playwright() as p:
        browser = p.chromium.launch(executable_path=CHROMIUM, args=ARGS)
        pg = browser.new_page(viewport={"width": 1500, "height": 900})
        pg.on("pageerror", lambda e: errors.append(f"pageerror: {e}"))
        pg.on("console", lambda m: errors.append(m.text) if m.type == "error" else None)
        pg.goto(live["url"])
        pg.wait_for_function("window.ppStats && window.ppStats.frames >= 3", timeout=20_000)
        # the robot has been seen (its estimate is known): paths start where it is
        pg.wait_for_function(
            "window.ppRobot('ada') && window.ppRobot('ada').position_px[0] !== null",
            timeout=20_000,
        )
        yield pg, errors
        browser.close()


def _click(page: Page, u: float, v: float) -> None:
    page.click("#image", position=page.evaluate(f"window.ppImageToClient({u}, {v})"))


def _draw(page: Page, clicks: list[tuple[float, float]]) -> list[list[float]]:
    page.evaluate("window.ppClearDraft()")
    for k, (u, v) in enumerate(clicks):
        _click(page, u, v)
        page.wait_for_function(
            f"window.ppDraft().accepted.length === {k + 1} && !window.ppDraft().checking",
            timeout=5000,
        )
    path: list[list[float]] = page.evaluate("window.ppDraft().path")
    return path


def _truth(path: Path) -> dict[str, np.ndarray]:
    with path.open() as f:
        rows = [r for r in csv.DictReader(f) if r.get("received") not in (None, "")]
    keys = ("t_s", "u_px", "v_px", "speed_mps", "timed_out")
    return {k: np.array([float(r[k]) for r in rows]) for k in keys}


def _distance_to_polyline(points: np.ndarray, line: np.ndarray) -> np.ndarray:
    a, b = line[:-1], line[1:]
    ab = b - a
    t = np.einsum("...ij,ij->...i", points[:, None, :] - a, ab) / np.einsum("ij,ij->i", ab, ab)
    closest = a + np.clip(t, 0.0, 1.0)[..., None] * ab
    return np.asarray(np.linalg.norm(points[:, None, :] - closest, axis=-1).min(axis=1))


def test_click_go_the_lab_robot_arrives_then_stop_halts_it(
    live: dict[str, Any], page: tuple[Page, list[str]]
) -> None:
    pg, errors = page
    tmp = live["tmp"]
    path = np.array(_draw(pg, CLICKS))
    assert len(path) > 10  # the server's preview: the path the controller will follow
    t_go = time.monotonic()
    pg.click("#go")
    pg.wait_for_function(
        "document.querySelector('#robot-ada .state').textContent.includes('arrived')",
        timeout=30_000,
    )
    t_arrived = time.monotonic()
    truth = _truth(tmp / "truth.csv")
    deadline = t_arrived + 10.0
    while truth["t_s"][-1] < t_arrived + 0.2 and time.monotonic() < deadline:
        time.sleep(0.2)  # the lab flushes its truth every 10 frames: wait for it to catch up
        truth = _truth(tmp / "truth.csv")
    uv = np.stack([truth["u_px"], truth["v_px"]], axis=-1)
    final = float(np.hypot(*(uv[-1] - np.array(CLICKS[-1]))))
    moving = uv[(truth["t_s"] >= t_go) & (truth["speed_mps"] > 0)]
    cross = _distance_to_polyline(moving, path)
    rms = float(np.sqrt(np.mean(cross**2)))
    print(f"final distance {final:.2f} px; cross-track max {cross.max():.2f}, RMS {rms:.2f} px")
    # the path is 140 px long. The robot ended 0.64 px from the last click and 1.23 px at most
    # from the path at a load average of 5, but 2.5-14 px (and 6-14 px) at loads of 12-16 on the
    # shared 2-core machine, where the lab's frames and the loop's steps come late: the bounds
    # only say that it drove the path it was given to its end (docs/console.md); the live
    # system's accuracy is tests/live/test_e2e.py's
    assert final < 20.0
    assert cross.max() < 20.0 and rms < 6.0

    # a second path; Stop while it drives: the loop's next step is zero and halted
    _draw(pg, [(340.0, 246.0), (400.0, 262.0), (460.0, 262.0)])
    pg.click("#go")
    pg.wait_for_function(
        "window.ppRobot('ada').state === 'running' && window.ppRobot('ada').speed_mps > 0.02",
        timeout=10_000,
    )
    pg.click("#stop")
    pg.wait_for_selector("#banner:not([hidden])", timeout=5000)
    reply = pg.evaluate(
        "window.ppStats.replies.filter(r => r.command === 'emergency_stop').pop() || null"
    )
    assert reply is not None and reply["t_s"] is not None
    time.sleep(1.0)
    assert not errors
    run = live["run"]
    t_end = time.monotonic()  # the lab's truth is on this machine's monotonic clock too
    # SIGTERM (exit 143), not SIGINT: a test run started in the background by a shell has SIGINT
    # ignored, and so has every process it starts
    run.terminate()
    _, err = run.communicate(timeout=20)
    assert run.returncode == 143, err

    from pixelpath.record.mcap import jnum
    from pixelpath.record.replay import read_recording

    rec = read_recording(tmp / "run.mcap")
    # t_cmd: the loop time of the last step finished when the command was applied; a step
    # already under way then ends as it began, the next one (its frame captured at most one
    # camera period after the command) is zero and halted, and so is every step after it
    t_cmd = float(reply["t_s"])
    after = [o for o in rec.outputs if jnum(o["t_s"]) > t_cmd]

    def zero(o: dict[str, Any]) -> bool:
        r = o["robots"][0]
        return bool(r["halted"]) and jnum(r["speed_mps"]) == 0.0 and jnum(r["turn_radps"]) == 0.0

    k = next(i for i, o in enumerate(after) if zero(o))
    assert k <= 1, f"{k} steps after the command were not halted"
    dt = 1.0 / FPS
    print(f"halted at step {k + 1} after the command, {jnum(after[k]['t_s']) - t_cmd:.4f} s")
    assert jnum(after[k]["t_s"]) - t_cmd <= 2.5 * dt  # frames come every period (+ jitter)
    assert all(zero(o) for o in after[k:])  # latched
    assert any(e["kind"] == "emergency_stop" for e in rec.events)
    # the lab robot heard zero: at rest in the last 0.8 s before the run ended, and not by its
    # own timeout (it still heard the run's keep-alive zeros)
    truth = _truth(tmp / "truth.csv")
    last = (truth["t_s"] >= t_end - 0.8) & (truth["t_s"] <= t_end - 0.05)
    assert last.sum() >= 10
    assert np.all(truth["speed_mps"][last] == 0.0)
    assert np.all(truth["timed_out"][last] == 0.0)
