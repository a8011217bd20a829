"""The simulator behind the console: idle robots, the referee, the command line."""

from __future__ import annotations

import os
import re
import signal
import subprocess
import sys
import time
from pathlib import Path

import httpx
import numpy as np
import pytest

from pixelpath.cli import main
from pixelpath.console.sim import SimConsole
from pixelpath.scenario import load_example

SRC = str(Path(__file__).resolve().parents[2] / "src")


def test_robots_start_idle_and_the_referee_stops_once_per_incident() -> None:
    con = SimConsole(load_example("demo"), port=0)
    try:
        loop, world = con.loop, con.world
        m = world.read(0.0, loop.predictions())
        out = loop.step(0.0, m)
        assert out.state == ("idle",) and out.values[0, 0] == 0.0
        world.send(out)
        # put the robot inside the crate: one stop, not one per step
        inside = con.scenario.tracked_to_image.inverse.apply(np.array([400.0, 300.0]))
        world.poses[0, :2] = inside
        for k in range(1, 4):
            out = loop.step(k / 30, world.read(k / 30, loop.predictions()))
            world.send(out)
            kinds = [e.kind for e in out.events]
            assert kinds == (["stopped"] if k == 1 else [])
        assert out.halted.all()
        frame = world.frame()
        assert callable(frame)
        image = frame()
        assert image.shape == (720, 1280) and image.dtype == np.uint8
    finally:
        con.close()


def test_console_options_refuse_batch_outputs(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["demo", "--console", "--video", "x.mp4"]) == 2
    assert "--video: not available with --console" in capsys.readouterr().err
    assert main(["demo", "--console", "--speed", "0"]) == 2
    assert main(["demo", "--console", "--port", "70000"]) == 2


def test_ctrl_c_ends_the_console_cleanly(tmp_path: Path) -> None:
    env = {**os.environ, "PYTHONPATH": SRC}
    proc = subprocess.Popen(
        [sys.executable, "-m", "pixelpath.cli", "demo", "--console", "--port", "0"],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        env=env,
        cwd=tmp_path,
    )
    try:
        assert proc.stdout is not None
        line = proc.stdout.readline()
        url = re.search(r"http://\S+", line)
        assert url is not None, line
        assert httpx.get(url.group(0), timeout=5).status_code == 200
        time.sleep(0.3)
        proc.send_signal(signal.SIGINT)
        _, err = proc.communicate(timeout=15)
        assert proc.returncode == 0, err
        assert "console stopped" in err and "Traceback" not in err
        assert not list(tmp_path.iterdir())  # a console run writes no outputs
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
