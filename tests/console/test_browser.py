"""The console in headless Chromium (Playwright, Debian's browser) on the simulated demo world.

One world and one browser for the module (at 8x real time, so that the paths are short in wall
time): click four waypoints, refuse a click outside the image, Go, wait for "arrived", check the
robot's true trail against the clicked points' path; Stop halts every robot in the next step; the
page logs no JavaScript error. A screenshot is saved in pytest's tmp dir (and, with
``PIXELPATH_CONSOLE_SCREENSHOT=path``, there too: ``docs/images/console.png``).
"""

from __future__ import annotations

import math
import os
import shutil
import threading
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np
import pytest

pytest.importorskip("playwright")
pytest.importorskip("uvicorn")

from playwright.sync_api import Page, sync_playwright

from pixelpath.console.sim import SimConsole
from pixelpath.scenario import load_example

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
SPEED = 8.0
# the demo robot starts at (110, 640) px facing 4.2° below the image's u axis: the operator clicks
# a path that leaves in the direction the robot faces (the marker shows it), as a unicycle needs
CLICKS = [(260.0, 651.0), (410.0, 630.0), (560.0, 580.0), (630.0, 480.0)]


@pytest.fixture(scope="module")
def console() -> Iterator[SimConsole]:
    con = SimConsole(load_example("demo"), port=0, speed=SPEED)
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
def page(console: SimConsole) -> Iterator[tuple[Page, list[str]]]:
    errors: list[str] = []
    with sync_playwright() as p:
        browser = p.chromium.launch(executable_path=CHROMIUM, args=ARGS)
        pg = browser.new_page(viewport={"width": 1700, "height": 950})
        pg.on("pageerror", lambda e: errors.append(f"pageerror: {e}"))
        pg.on("console", lambda m: errors.append(m.text) if m.type == "error" else None)
        pg.goto(console.url)
        pg.wait_for_function("window.ppStats && window.ppStats.frames >= 3", timeout=20_000)
        yield pg, errors
        browser.close()


def _click(page: Page, u: float, v: float) -> None:
    pos = page.evaluate(f"window.ppImageToClient({u}, {v})")
    page.click("#image", position=pos)


def _state(page: Page) -> str:
    return str(page.inner_text("#robot-robot .state"))


def _wait_preview(page: Page, n: int) -> None:
    page.wait_for_function(
        f"window.ppDraft().accepted.length === {n} && !window.ppDraft().checking", timeout=5000
    )


def test_click_waypoints_go_arrive(
    console: SimConsole, page: tuple[Page, list[str]], tmp_path: Path
) -> None:
    pg, errors = page
    start = console.hub.position("robot").copy()
    for k, (u, v) in enumerate(CLICKS):
        _click(pg, u, v)
        _wait_preview(pg, k + 1)
    draft: dict[str, Any] = pg.evaluate("window.ppDraft()")
    # clicks land on the image pixels aimed at (canvas scaling and borders accounted for), to
    # the one CSS pixel that a mouse event resolves
    got = np.array(draft["accepted"])
    px_per_css = float(
        pg.evaluate("(c => c.width / c.clientWidth)(document.getElementById('image'))")
    )
    assert np.abs(got - np.array(CLICKS)).max() <= px_per_css + 1e-6
    assert len(draft["path"]) > 10  # the server's preview of the smooth path
    # a click outside the image is refused, with the reason shown
    _click(pg, -20.0, 300.0)
    pg.wait_for_selector("#refusal:not([hidden])", timeout=5000)
    assert "outside the image" in pg.inner_text("#refusal")
    assert len(pg.evaluate("window.ppDraft()")["candidate"]) == 4
    pg.click("#go")
    pg.wait_for_function(
        "document.querySelector('#robot-robot .state').textContent.includes('arrived')",
        timeout=30_000,
    )
    task = console.hub.task("robot")
    assert task is not None
    wp = task.path.waypoints_px
    assert np.abs(wp[1:] - got).max() < 1e-9
    assert np.hypot(*(wp[0] - start)) < 2.0  # the path starts where the robot was
    # the robot's true trail, from Go to arrival, stays within 3 px of the clicked points' path
    t_go = next(t for _, t, kind in console.hub.commands if kind == "set_path")
    trail = np.array([p[0] for t, p in list(console.world.trail) if t >= t_go])
    dist = np.asarray(task.path.closest(trail).distance_px)
    assert dist.max() <= 3.0, f"trail {dist.max():.2f} px from the path"
    # and passes each clicked point within 3 px; it stops at the last
    for c in got:
        assert np.hypot(*(trail - c).T).min() <= 3.0
    assert np.hypot(*(trail[-1] - got[-1])) <= 3.0
    # the next path is drawn as a preview; a waypoint behind the table is refused, with the reason
    for k, (u, v) in enumerate([(560.0, 300.0), (520.0, 140.0), (700.0, 100.0)]):
        _click(pg, u, v)
        _wait_preview(pg, k + 1)
    _click(pg, 900.0, 560.0)
    pg.wait_for_function(
        "document.getElementById('refusal').textContent.includes('table')", timeout=5000
    )
    assert len(pg.evaluate("window.ppDraft()")["accepted"]) == 3
    shot = tmp_path / "console.png"
    pg.screenshot(path=str(shot))
    extra = os.environ.get("PIXELPATH_CONSOLE_SCREENSHOT")
    if extra:
        shutil.copy(shot, extra)
    assert shot.stat().st_size > 10_000
    assert not errors


def test_stop_halts_every_robot_within_one_period(
    console: SimConsole, page: tuple[Page, list[str]]
) -> None:
    pg, errors = page
    pg.evaluate("window.ppClearDraft()")
    for k, (u, v) in enumerate([(655.0, 380.0), (640.0, 250.0)]):
        _click(pg, u, v)
        _wait_preview(pg, k + 1)
    pg.click("#go")
    deadline = time.monotonic() + 10.0
    while time.monotonic() < deadline:
        last = console.hub.trace[-1]
        if last.state[0] == "running" and last.values[0, 0] > 0.02:
            break
        time.sleep(0.01)
    else:
        pytest.fail("the robot did not start")
    pg.click("#stop")
    pg.wait_for_selector("#banner:not([hidden])", timeout=5000)
    _, t_cmd, _ = next(c for c in reversed(console.hub.commands) if c[2] == "emergency_stop")
    # t_cmd: the loop time of the last step finished when the command was applied; a step under
    # way then ends as it began (the operator's calls take effect at the start of a step), the
    # next one is zero and halted: within one camera period of the command
    after = [o for o in list(console.hub.trace) if o.t_s > t_cmd]
    k = next(i for i, o in enumerate(after) if o.halted.all())
    assert k <= 1
    first = after[k]
    dt = console.loop.dt_s
    assert first.t_s - t_cmd <= (k + 1) * dt + 1e-9
    assert np.all(first.values[:, 0] == 0.0) and np.all(first.values[:, 1] == 0.0)
    assert any(e.kind == "emergency_stop" for e in first.events)
    assert all(np.all(o.values[:, 0] == 0.0) for o in after[k:])  # latched
    assert "halted" in _state(pg)
    # space is Stop too; Reset clears it and leaves the robot paused
    pg.click("#reset")
    pg.wait_for_selector("#banner", state="hidden", timeout=5000)
    pg.wait_for_function(
        "!document.querySelector('#robot-robot .state').textContent.includes('halted')",
        timeout=5000,
    )
    assert "paused" in _state(pg)
    pg.keyboard.press("Space")
    pg.wait_for_selector("#banner:not([hidden])", timeout=5000)
    assert not errors
    assert math.isfinite(float(pg.evaluate("window.ppStats.latencies.length")))
