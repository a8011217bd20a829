"""The example Arduino sketch, compiled for the host against a tiny Arduino shim and driven by the
serial link over a pty: it acknowledges, drives its wheels, and stops on its own 500 ms timeout."""

from __future__ import annotations

import os
import pty
import shutil
import subprocess
import threading
import time
import tty
from pathlib import Path

import pytest

pytest.importorskip("serial")

from pixelpath.links import LinkActuator, LinkTiming
from pixelpath.links.serial import SerialLink, checksum
from pixelpath.records import LoopOutput

ROOT = Path(__file__).resolve().parents[2]
SKETCH = ROOT / "examples" / "arduino" / "pixelpath_robot" / "pixelpath_robot.ino"
SHIM = Path(__file__).resolve().parent / "arduino_shim"


@pytest.fixture(scope="module")
def robot_binary(tmp_path_factory: pytest.TempPathFactory) -> Path:
    gxx = shutil.which("g++")
    if gxx is None:
        pytest.skip("no g++ to compile the sketch for the host")
    out = tmp_path_factory.mktemp("sketch") / "robot"
    cmd = [
        gxx,
        "-std=c++17",
        "-Wall",
        "-Wextra",
        "-Werror",
        f"-I{SHIM}",
        "-include",
        "Arduino.h",
        "-x",
        "c++",
        str(SKETCH),
        "-x",
        "none",
        str(SHIM / "main.cpp"),
        "-o",
        str(out),
    ]
    subprocess.run(cmd, check=True, capture_output=True, timeout=120)
    return out


class Robot:
    """The compiled sketch on the master side of a pty; PWM writes timestamped from its stderr."""

    def __init__(self, binary: Path) -> None:
        master, slave = pty.openpty()
        tty.setraw(slave)
        self.device = os.ttyname(slave)
        self._slave = slave
        self.proc = subprocess.Popen(
            [str(binary)], stdin=master, stdout=master, stderr=subprocess.PIPE, text=True
        )
        os.close(master)
        self.pwm: list[tuple[float, int, int]] = []
        self._thread = threading.Thread(target=self._read, daemon=True)
        self._thread.start()

    def _read(self) -> None:
        assert self.proc.stderr is not None
        for line in self.proc.stderr:
            parts = line.split()
            if parts and parts[0] == "PWM":
                self.pwm.append((time.monotonic(), int(parts[1]), int(parts[2])))

    def close(self) -> None:
        self.proc.kill()
        self.proc.wait(timeout=5)
        self._thread.join(timeout=5)
        assert self.proc.stderr is not None
        self.proc.stderr.close()
        os.close(self._slave)


def output(v: float, w: float) -> LoopOutput:
    import numpy as np

    values = np.zeros((1, 11))
    values[0, :2] = v, w
    return LoopOutput(0.0, ("ada",), ("running",), values, np.zeros((1, 4), dtype=bool))


def test_sketch_acks_drives_and_times_out(robot_binary: Path) -> None:
    robot = Robot(robot_binary)
    link = SerialLink(robot.device, require_ack=True, ack_timeout_s=0.3)
    act = LinkActuator({"ada": link}, LinkTiming(rate_hz=20.0, stale_after_s=5.0))
    try:
        time.sleep(0.2)
        act.send(output(0.2, 0.5))
        time.sleep(0.5)
        assert act.failures() == []  # every command acknowledged
        driving = [p for p in robot.pwm if p[2] > 0]
        # left (pin 5) = (0.2 - 0.5 * 0.08) / 0.033 rad/s, right (pin 6) = (0.2 + 0.04) / 0.033
        assert {(pin, duty) for _, pin, duty in driving} == {
            (5, int(0.16 / 0.033 / 20 * 255)),
            (6, int(0.24 / 0.033 / 20 * 255)),
        }
        act.close()  # no stop, no keep-alive: the robot's own timeout must stop it
        t_last = link_closed = time.monotonic()
        time.sleep(1.0)
    finally:
        act.close()
        robot.close()
    stops = [p for p in robot.pwm if p[0] > link_closed and p[2] == 0]
    assert {pin for _, pin, _ in stops} == {5, 6}
    delay = stops[0][0] - t_last
    assert (
        0.35 < delay < 0.8
    )  # TIMEOUT_MS = 500 after the last line it heard (sent <= 50 ms before)
    assert link.acked > 5


def test_sketch_ignores_bad_lines(robot_binary: Path) -> None:
    robot = Robot(robot_binary)
    fd = os.open(robot.device, os.O_RDWR | os.O_NOCTTY)
    try:
        time.sleep(0.2)
        bad = ["V 1 0.2 0.0*00", "V 2 nan 0.0", "V 3 0.2", "X 4 0 0", "V 5 0.2 0.0 7", "#V 6 1 1"]
        for line in bad:
            os.write(fd, (line + "\n").encode())
        os.write(fd, b"V 7 " + b"9" * 100 + b" 0\n")  # too long: dropped whole
        good = "V 8 0.1 0.0"
        os.write(fd, f"{good}*{checksum(good)}\n".encode())
        time.sleep(0.3)
        answer = os.read(fd, 4096).decode()
    finally:
        os.close(fd)
        robot.close()
    acks = [line for line in answer.splitlines() if line.startswith("A ")]
    assert acks == ["A 8"]
