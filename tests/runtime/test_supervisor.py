"""The supervisor holds whatever the controller does: finite, limited commands; latched faults."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from pixelpath.control import RobotLimits
from pixelpath.errors import ConfigError
from pixelpath.runtime import Supervisor, SupervisorConfig

LIMITS = RobotLimits(max_speed_mps=0.5, max_turn_radps=2.0, max_accel_mps2=1.0)
DT = 1.0 / 30.0

any_float = st.floats(allow_nan=True, allow_infinity=True, allow_subnormal=True) | st.sampled_from(
    [math.nan, math.inf, -math.inf, 1e308, -1e308, 5e-324, -0.0, 0.0]
)


def _sup(n: int = 1) -> Supervisor:
    return Supervisor(list(range(n)), [LIMITS] * n, SupervisorConfig(), DT)


@settings(max_examples=300, deadline=None)
@given(st.lists(st.tuples(any_float, any_float), min_size=1, max_size=40))
def test_every_command_is_finite_and_within_limits(commands: list[tuple[float, float]]) -> None:
    sup = _sup()
    prev = 0.0
    for speed, turn in commands:
        v = sup.check(0.0, np.array([speed]), np.array([turn]))
        s, w = float(v.speed_mps[0]), float(v.turn_radps[0])
        assert math.isfinite(s) and math.isfinite(w)
        assert 0.0 <= s <= LIMITS.max_speed_mps
        assert abs(w) <= LIMITS.max_turn_radps
        assert s == 0.0 or abs(s - prev) <= LIMITS.max_accel_mps2 * DT * (1 + 1e-12)
        prev = s


def test_nonfinite_command_latches_a_fault_until_reset() -> None:
    sup = _sup(2)
    v = sup.check(0.0, np.array([math.nan, 0.03]), np.array([0.0, 0.1]))
    assert v.speed_mps.tolist() == [0.0, 0.03] and v.halted.tolist() == [True, False]
    events = sup.take_events()
    assert [(e.robot, e.kind) for e in events] == [(0, "nonfinite_command")]
    for _ in range(5):  # latched: a good command does not clear it
        v = sup.check(0.0, np.array([0.03, 0.03]), np.array([0.0, 0.0]))
        assert v.speed_mps[0] == 0.0 and v.halted[0]
    sup.reset(1.0, 0)
    v = sup.check(1.0, np.array([0.03, 0.03]), np.array([0.0, 0.0]))
    assert v.speed_mps[0] == pytest.approx(0.03) and not v.halted[0]


def test_emergency_stop_zeroes_everyone_at_once_and_latches() -> None:
    sup = _sup(3)
    for _ in range(20):
        sup.check(0.0, np.full(3, 0.5), np.zeros(3))
    assert np.all(sup.applied_speed_mps > 0.3)
    sup.emergency_stop(1.0)
    v = sup.check(1.0, np.full(3, 0.5), np.ones(3))
    assert np.all(v.speed_mps == 0.0) and np.all(v.turn_radps == 0.0) and np.all(v.halted)
    sup.reset(2.0, 1)  # one robot's reset does not clear the emergency stop
    assert np.all(sup.check(2.0, np.full(3, 0.03), np.zeros(3)).speed_mps == 0.0)
    sup.reset(2.0)
    assert np.all(sup.check(2.0, np.full(3, 0.03), np.zeros(3)).speed_mps > 0.0)


def test_clamps_are_counted() -> None:
    sup = _sup()
    v = sup.check(0.0, np.array([5.0]), np.array([-20.0]))
    assert v.clamped[0] and v.speed_mps[0] == pytest.approx(LIMITS.max_accel_mps2 * DT)
    assert v.turn_radps[0] == -LIMITS.max_turn_radps
    assert sup.clamp_count.tolist() == [1]


def test_watchdogs_stop_lost_robots_and_stalled_cameras() -> None:
    sup = _sup(2)
    cfg = sup.config
    expected = np.array([True, True])
    sup.watch(0.0, np.array([0.0, cfg.lost_after_s + 1e-9]), 0.0, expected)
    assert sup.blocked().tolist() == [False, True]
    sup.watch(0.1, np.array([0.0, 0.0]), 0.0, expected)  # seen again: clears by itself
    assert sup.blocked().tolist() == [False, False]
    sup.watch(0.2, np.array([0.0, 0.0]), cfg.frame_timeout_s + 1e-9, expected)
    assert sup.blocked().tolist() == [True, True]
    kinds = [e.kind for e in sup.take_events()]
    assert kinds == ["lost", "reacquired", "stalled"]


def test_an_overdue_frame_holds_every_robot_without_latching() -> None:
    overdue = DT + 0.03
    sup = Supervisor([0, 1], [LIMITS] * 2, SupervisorConfig(frame_overdue_s=overdue), DT)
    seen = np.zeros(2)
    expected = np.array([True, True])
    sup.watch(0.0, seen, DT + 0.029, expected)  # late but not overdue: jitter
    assert sup.blocked().tolist() == [False, False]
    sup.watch(0.1, seen, overdue - 1e-9, expected)  # the clock's deadline, to rounding
    assert sup.blocked().tolist() == [True, True] and sup.fault == [None, None]
    v = sup.check(0.1, np.array([0.3, 0.2]), np.array([0.5, 0.0]))
    assert v.speed_mps.tolist() == [0.0, 0.0] and v.halted.all()
    sup.watch(0.2, seen, 0.0, expected)  # the frame came: clears by itself
    assert sup.blocked().tolist() == [False, False]
    sup.watch(0.3, seen, overdue, expected)
    sup.watch(0.9, seen, 0.6, expected)  # and then the camera stalls
    sup.watch(1.0, seen, 0.0, expected)
    assert not sup.overdue and not sup.stalled
    kinds = [(e.kind, e.robot) for e in sup.take_events()]
    assert kinds == [
        ("frame_overdue", None),
        ("resumed", None),
        ("frame_overdue", None),
        ("stalled", None),
        ("resumed", None),
    ]


def test_without_frame_overdue_a_late_frame_waits_for_frame_timeout() -> None:
    sup = _sup(1)  # the simulator's supervisor
    sup.watch(0.0, np.zeros(1), 0.3, np.array([True]))
    assert sup.blocked().tolist() == [False] and not sup.take_events()


@pytest.mark.parametrize("bad", [0.0, -1.0, math.nan, math.inf, 1e9])
def test_config_is_checked(bad: float) -> None:
    with pytest.raises(ConfigError, match=r"supervisor\.lost_after_s"):
        SupervisorConfig(lost_after_s=bad)
    with pytest.raises(ConfigError, match=r"supervisor\.frame_overdue_s"):
        SupervisorConfig(frame_overdue_s=bad)


@settings(max_examples=200, deadline=None)
@given(
    st.lists(
        st.tuples(any_float, any_float, st.booleans(), st.integers(0, 3)), min_size=1, max_size=30
    )
)
def test_the_one_robot_float_form_decides_as_the_array_form(
    steps: list[tuple[float, float, bool, int]],
) -> None:
    """check1/watch1 (the loop's one-robot path) against check/watch, step for step."""
    config = SupervisorConfig(frame_overdue_s=DT + 0.03)
    a, b = (Supervisor([0], [LIMITS], config, DT) for _ in range(2))
    for k, (speed, turn, seen, frame) in enumerate(steps):
        t = 0.1 * k
        since = 0.0 if seen else 1.0
        since_frame = (0.0, DT + 0.01, DT + 0.03, 1.0)[frame]
        a.watch(t, np.array([since]), since_frame, np.array([True]))
        blocked = b.watch1(t, since, since_frame, True)
        assert blocked == bool(a.blocked()[0])
        va = a.check(t, np.array([speed]), np.array([turn]))
        vb = b.check1(t, speed, turn)
        assert (float(va.speed_mps[0]), float(va.turn_radps[0])) == vb[:2]
        assert (bool(va.clamped[0]), bool(va.halted[0])) == vb[2:]
    assert [(e.kind, e.robot) for e in a.take_events()] == [
        (e.kind, e.robot) for e in b.take_events()
    ]
    assert a.fault == b.fault and a.clamp_count.tolist() == b.clamp_count.tolist()
