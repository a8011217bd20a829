"""The serial line protocol and the serial link over a pty: commands, wheel speeds, acks, errors."""

from __future__ import annotations

import math
import os
import pty
import select
import time
import tty
from pathlib import Path

import pytest
from hypothesis import given
from hypothesis import strategies as st

pytest.importorskip("serial")

from pixelpath.errors import TransportError
from pixelpath.lab.serial_robot import PtyRobot
from pixelpath.links import LinkActuator, LinkTiming, make_link, scalar_command
from pixelpath.links.serial import (
    SerialLink,
    checksum,
    encode_line,
    parse_line,
    wheel_speeds,
)
from pixelpath.live.config import SerialLinkConfig

finite = st.floats(-100, 100, allow_nan=False)


@given(st.sampled_from("VW"), st.integers(0, 10**6), finite, finite)
def test_lines_round_trip_to_six_digits(kind: str, seq: int, a: float, b: float) -> None:
    line = encode_line(kind, seq, a, b)
    assert len(line) <= 80 and "\n" not in line
    msg = parse_line(line)
    assert msg is not None and (msg.kind, msg.seq) == (kind, seq % 65536)
    assert msg.a == pytest.approx(a, rel=1e-5, abs=1e-9) and msg.b == pytest.approx(
        b, rel=1e-5, abs=1e-9
    )


def test_protocol_rejects_garbage() -> None:
    assert parse_line("# booting") is None and parse_line("") is None
    assert parse_line("H 3") is not None  # the checksum is optional
    with pytest.raises(TransportError, match="checksum"):
        parse_line("V 1 0.5 0.0*00")
    for bad in ("V 1 0.5", "V x 0.5 0", "V 1 nan 0", "Q 1", "V 1 0.5 0 9"):
        with pytest.raises(TransportError, match="malformed"):
            parse_line(f"{bad}*{checksum(bad)}")
    assert parse_line("E motor driver fault") is not None


def test_wheel_speeds_invert() -> None:
    left, right = wheel_speeds(0.2, 1.5, wheel_base_m=0.16, wheel_radius_m=0.033)
    assert 0.5 * 0.033 * (left + right) == pytest.approx(0.2)
    assert 0.033 * (right - left) / 0.16 == pytest.approx(1.5)


def raw_pair() -> tuple[int, str]:
    master, slave = pty.openpty()
    tty.setraw(slave)
    return master, os.ttyname(slave)


def read_lines(fd: int, n: int, timeout_s: float = 2.0) -> list[str]:
    buf = b""
    deadline = time.monotonic() + timeout_s
    while buf.count(b"\n") < n and time.monotonic() < deadline:
        ready, _, _ = select.select([fd], [], [], 0.05)
        if ready:
            buf += os.read(fd, 1024)
    return buf.decode().splitlines()


def test_link_writes_checksummed_lines() -> None:
    master, device = raw_pair()
    link = SerialLink(device)
    try:
        link.send(scalar_command(0.25, -0.5))
        link.send(scalar_command(0.0, 0.0))
        lines = read_lines(master, 2)
    finally:
        link.close()
        os.close(master)
    assert lines == [encode_line("V", 1, 0.25, -0.5), encode_line("V", 2, 0.0, 0.0)]


def test_wheels_mode_through_the_lab_robot(tmp_path: Path) -> None:
    heard: list[tuple[float, float]] = []
    robot = PtyRobot(
        tmp_path / "ada.tty",
        lambda v, w: heard.append((v, w)),
        mode="wheels",
        wheel_base_m=0.16,
        wheel_radius_m=0.033,
    )
    cfg = SerialLinkConfig.model_validate(
        {
            "kind": "serial",
            "port": str(tmp_path / "ada.tty"),
            "mode": "wheels",
            "wheel_base_m": 0.16,
            "wheel_radius_m": 0.033,
            "require_ack": True,
        }
    )
    link = make_link("ada", cfg)
    act = LinkActuator({"ada": link}, LinkTiming(rate_hz=50.0, stop_repeat_s=0.2))
    try:
        act.stop_all()
        time.sleep(0.1)
        assert act.failures() == []  # acknowledged
        assert isinstance(link, SerialLink) and link.acked > 0
    finally:
        act.close()
        robot.close()
    assert len(heard) >= 10 and all(math.isclose(v, 0.0, abs_tol=1e-12) for v, _ in heard)
    assert robot.rejected == 0
    assert not (tmp_path / "ada.tty").exists()  # the lab removed its link


def test_no_ack_fails_the_link() -> None:
    master, device = raw_pair()
    link = SerialLink(device, require_ack=True, ack_timeout_s=0.1)
    act = LinkActuator({"ada": link}, LinkTiming(rate_hz=50.0, stop_repeat_s=0.0))
    try:
        act.stop_all()
        time.sleep(0.3)
        failures = act.failures()
    finally:
        act.close()
        os.close(master)
    assert len(failures) == 1 and "no acknowledgement" in failures[0][1]


def test_robot_error_line_fails_the_link() -> None:
    master, device = raw_pair()
    link = SerialLink(device)
    try:
        os.write(master, b"E battery low\n")
        deadline = time.monotonic() + 2.0
        while link.healthy()[0] and time.monotonic() < deadline:
            time.sleep(0.01)
        ok, reason = link.healthy()
    finally:
        link.close()
        os.close(master)
    assert not ok and "the robot reports: battery low" in reason


def test_unreachable_port_is_one_line(tmp_path: Path) -> None:
    with pytest.raises(TransportError) as info:
        SerialLink(str(tmp_path / "ttyUSB9"))
    text = str(info.value)
    assert text.startswith(f"serial port {tmp_path / 'ttyUSB9'}: cannot open:") and "\n" not in text
