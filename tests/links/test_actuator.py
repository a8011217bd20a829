"""LinkActuator: keep-alive at the rate, no stale command, a repeated stop, failures once."""

from __future__ import annotations

import time

import numpy as np
import pytest

from pixelpath.errors import ConfigError
from pixelpath.links import FakeLink, LinkActuator, LinkTiming
from pixelpath.records import LoopOutput


def output(speed: float, turn: float, robots: tuple[str, ...] = ("ada",)) -> LoopOutput:
    n = len(robots)
    values = np.full((n, 11), np.nan)
    values[:, 0] = speed
    values[:, 1] = turn
    values[:, 2:6] = [100.0, 200.0, 3.0, 4.0]
    return LoopOutput(0.0, robots, ("running",) * n, values, np.zeros((n, 4), dtype=bool))


def test_keep_alive_resends_unchanged_command_at_rate() -> None:
    link = FakeLink()
    act = LinkActuator({"ada": link}, LinkTiming(rate_hz=50.0, stale_after_s=5.0))
    try:
        act.send(output(0.2, 0.1))
        time.sleep(0.5)
        everything = link.sent
    finally:
        act.close()
    first = next(i for i, c in enumerate(everything) if c.speed_mps != 0.0)
    assert all(c.speed_mps == 0.0 for c in everything[:first])  # zero before the first command
    sent = everything[first:]
    assert {(c.speed_mps, c.turn_radps) for c in sent} == {(0.2, 0.1)}
    gaps = np.diff([c.t_s for c in sent])
    assert 18 <= len(sent) <= 27  # 0.5 s at 50 Hz (+ the immediate send); a loaded machine
    assert np.median(gaps) == pytest.approx(0.02, abs=0.005)
    assert gaps.max() < 0.1


def test_new_command_goes_out_at_once() -> None:
    link = FakeLink()
    act = LinkActuator({"ada": link}, LinkTiming(rate_hz=2.0, stale_after_s=5.0))
    try:
        act.send(output(0.1, 0.0))
        time.sleep(0.05)
        t0 = time.monotonic()
        act.send(output(0.3, 0.0))
        deadline = t0 + 0.2
        while time.monotonic() < deadline and link.sent[-1].speed_mps != 0.3:
            time.sleep(0.001)
        latest = link.sent[-1]
    finally:
        act.close()
    assert latest.speed_mps == 0.3
    assert latest.t_s - t0 < 0.05  # not the 0.5 s keep-alive period


def test_stale_command_is_replaced_by_zero() -> None:
    link = FakeLink()
    act = LinkActuator({"ada": link}, LinkTiming(rate_hz=100.0, stale_after_s=0.1))
    try:
        t0 = time.monotonic()
        act.send(output(0.4, 0.0))
        time.sleep(0.4)
        sent = link.sent
    finally:
        act.close()
    moving = [c for c in sent if c.speed_mps != 0.0]
    assert moving and all(c.speed_mps == 0.4 for c in moving)
    assert max(c.t_s for c in moving) - t0 <= 0.1 + 0.02
    assert sent[-1].speed_mps == 0.0 and sent[-1].turn_radps == 0.0
    assert sum(c.speed_mps == 0.0 for c in sent) >= 15


def test_stop_all_repeats_zero_for_the_duration() -> None:
    link = FakeLink()
    act = LinkActuator({"ada": link}, LinkTiming(rate_hz=40.0, stop_repeat_s=0.3))
    try:
        act.send(output(0.4, 1.0))
        time.sleep(0.05)
        t0 = time.monotonic()
        act.stop_all()
        took = time.monotonic() - t0
        after = [c for c in link.sent if c.t_s >= t0]
    finally:
        act.close()
    assert took == pytest.approx(0.3, abs=0.06)
    assert all((c.speed_mps, c.turn_radps) == (0.0, 0.0) for c in after)
    assert len(after) >= 0.3 * 40  # the stop's own sends (the keep-alive adds more)
    assert after[0].t_s - t0 < 0.01


def test_failure_is_reported_once_and_robot_gets_zero() -> None:
    good, bad = FakeLink(), FakeLink()
    act = LinkActuator({"ada": good, "bob": bad}, LinkTiming(rate_hz=100.0, stale_after_s=5.0))
    try:
        act.send(output(0.3, 0.0, ("ada", "bob")))
        time.sleep(0.05)
        assert act.failures() == []
        bad.fail("cable pulled")
        assert act.failures() == [("bob", "cable pulled")]
        assert act.failures() == []
        n = len(bad.sent)
        act.send(output(0.3, 0.0, ("ada", "bob")))
        time.sleep(0.05)
        later = bad.sent[n:]
    finally:
        act.close()
    assert later and all(c.speed_mps == 0.0 for c in later)
    assert act.stats("bob").failed == "cable pulled"
    assert good.sent[-1].speed_mps == 0.3


def test_a_raising_link_fails_and_others_continue() -> None:
    good, bad = FakeLink(), FakeLink()
    bad.fail("port gone", raise_on_send=True)
    act = LinkActuator({"ada": good, "bob": bad}, LinkTiming(rate_hz=100.0))
    try:
        act.send(output(0.2, 0.0, ("ada", "bob")))
        time.sleep(0.05)
        failures = act.failures()
        act.stop_all()
    finally:
        act.close()
    assert len(failures) == 1 and failures[0][0] == "bob"
    assert "OSError: port gone" in failures[0][1]
    assert good.sent[-1].speed_mps == 0.0 and good.closed and bad.closed


def test_non_finite_is_never_sent_and_state_is_published() -> None:
    link = FakeLink()
    act = LinkActuator({"ada": link}, LinkTiming(rate_hz=100.0))
    try:
        act.send(output(float("nan"), 0.0))
        time.sleep(0.03)
    finally:
        act.close()
    assert all(c.speed_mps == 0.0 for c in link.sent)
    (status,) = link.states
    assert status.position_px == (100.0, 200.0)
    assert status.heading_img_rad == pytest.approx(np.arctan2(4.0, 3.0))


def test_timing_is_checked() -> None:
    with pytest.raises(ConfigError, match=r"link.rate_hz: must be in \[0.1, 1000\] Hz"):
        LinkTiming(rate_hz=0.0)
