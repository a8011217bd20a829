"""Exact unicycle integration under held commands."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from pixelpath.sim.dynamics import integrate_commands, step_unicycle

poses = st.tuples(st.floats(-5, 5), st.floats(-5, 5), st.floats(-math.pi, math.pi))


def _fine_euler(pose: np.ndarray, v: float, w: float, dt: float, n: int) -> np.ndarray:
    x, y, phi = (float(a) for a in pose)
    h = dt / n
    for _ in range(n):
        x, y, phi = x + v * math.cos(phi) * h, y + v * math.sin(phi) * h, phi + w * h
    return np.array([x, y, phi])


@pytest.mark.parametrize(
    ("v", "w"), [(0.3, 0.0), (0.3, 1.5), (-0.2, -2.0), (0.5, 10.0), (0.0, 1.0)]
)
def test_step_matches_fine_euler(v: float, w: float) -> None:
    pose = np.array([0.4, -0.3, 0.7])
    dt = 0.2
    exact = step_unicycle(pose, v, w, dt)
    n = 20_000
    euler = _fine_euler(pose, v, w, dt, n)
    # forward Euler is first order: its error is about |v w| dt^2 / (2 n)
    np.testing.assert_allclose(exact, euler, rtol=0, atol=abs(v * w) * dt * dt / n + 1e-12)


def test_step_is_the_closed_form_arc() -> None:
    pose = np.array([1.0, 2.0, 0.3])
    v, w, dt = 0.4, 0.8, 0.5
    x = 1.0 + v / w * (math.sin(0.3 + w * dt) - math.sin(0.3))
    y = 2.0 - v / w * (math.cos(0.3 + w * dt) - math.cos(0.3))
    np.testing.assert_allclose(step_unicycle(pose, v, w, dt), [x, y, 0.3 + w * dt], rtol=1e-14)


@settings(max_examples=100, deadline=None)
@given(poses, st.floats(-1.0, 1.0), st.floats(0.0, 0.1))
def test_straight_line_limit(pose: tuple[float, float, float], v: float, dt: float) -> None:
    p = np.array(pose)
    straight = np.array([p[0] + v * dt * math.cos(p[2]), p[1] + v * dt * math.sin(p[2]), p[2]])
    np.testing.assert_array_equal(step_unicycle(p, v, 0.0, dt), straight)
    # a tiny turn rate is continuous with the straight line (no 0/0, no cancellation)
    for w in (1e-12, -1e-9, 1e-6):
        got = step_unicycle(p, v, w, dt)
        assert np.all(np.isfinite(got))
        np.testing.assert_allclose(got[:2], straight[:2], atol=abs(v) * abs(w) * dt * dt + 1e-15)


@settings(max_examples=100, deadline=None)
@given(poses, st.floats(-1.0, 1.0), st.floats(-3.0, 3.0), st.floats(0.0, 0.5), st.floats(0.0, 0.5))
def test_steps_compose(
    pose: tuple[float, float, float], v: float, w: float, a: float, b: float
) -> None:
    """Holding a command for a then b equals holding it for a + b (an exact flow)."""
    p = np.array(pose)
    two = step_unicycle(step_unicycle(p, v, w, a), v, w, b)
    np.testing.assert_allclose(two, step_unicycle(p, v, w, a + b), atol=1e-12)
    # the path length is |v| dt and the heading changes by w dt
    one = step_unicycle(p, v, w, a)
    chord = math.hypot(one[0] - p[0], one[1] - p[1])
    assert chord <= abs(v) * a + 1e-12
    assert one[2] == pytest.approx(p[2] + w * a, abs=1e-12)


def test_batched_step_equals_loop() -> None:
    rng = np.random.default_rng(3)
    pose = rng.normal(size=(6, 3))
    v = rng.uniform(-0.5, 0.5, 6)
    w = rng.uniform(-2, 2, 6)
    w[2] = 0.0
    out = step_unicycle(pose, v, w, 0.1)
    assert out.shape == (6, 3)
    for i in range(6):
        np.testing.assert_array_equal(out[i], step_unicycle(pose[i], v[i], w[i], 0.1))
    # a scalar command broadcasts over the robots
    np.testing.assert_array_equal(
        step_unicycle(pose, 0.2, 0.5, 0.1),
        np.array([step_unicycle(p, 0.2, 0.5, 0.1) for p in pose]),
    )


def test_integrate_commands() -> None:
    rng = np.random.default_rng(4)
    v, w = rng.uniform(0, 0.5, 20), rng.uniform(-2, 2, 20)
    poses_out = integrate_commands([0.0, 0.0, 0.0], v, w, 0.05)
    assert poses_out.shape == (21, 3)
    p = np.zeros(3)
    for k in range(20):
        p = step_unicycle(p, v[k], w[k], 0.05)
        np.testing.assert_array_equal(poses_out[k + 1], p)
    # a full circle returns to the start
    circle = integrate_commands(
        [1.0, 1.0, 0.5], np.full(100, 0.3), np.full(100, 2 * math.pi / 10), 0.1
    )
    np.testing.assert_allclose(circle[-1], [1.0, 1.0, 0.5 + 2 * math.pi], atol=1e-12)


# ---------------------------------------------------------------------- the simulated actuator
def test_actuator_scale_bias_and_stop() -> None:
    from pixelpath.sim.dynamics import ActuatorModel, Actuators

    act = Actuators(
        [ActuatorModel(speed_scale_error=0.03, turn_bias_radps=0.03), ActuatorModel()],
        1 / 30,
        np.random.default_rng(0),
    )
    s, w = act.drive(np.array([0.2, 0.2]), np.array([0.5, 0.5]))
    np.testing.assert_allclose(s, [0.206, 0.2], rtol=0, atol=1e-15)
    np.testing.assert_allclose(w, [0.53, 0.5], rtol=0, atol=1e-15)
    s, w = act.drive(np.array([0.0, 0.0]), np.array([0.0, 0.0]))  # a stop stops: no bias
    assert s.tolist() == [0.0, 0.0] and w.tolist() == [0.0, 0.0]
    s, w = act.drive(np.array([0.0, 0.0]), np.array([0.4, 0.4]))  # turning on the spot: biased
    np.testing.assert_allclose(w, [0.43, 0.4], rtol=0, atol=1e-15)


def test_actuator_noise_statistics_and_lag() -> None:
    from pixelpath.sim.dynamics import ActuatorModel, Actuators

    dt = 1 / 30
    act = Actuators(
        [ActuatorModel(speed_noise=0.02, turn_noise_radps=0.05)], dt, np.random.default_rng(1)
    )
    draws = np.array([act.drive(np.array([0.2]), np.array([0.1])) for _ in range(20000)])[..., 0]
    assert abs(draws[:, 0].mean() - 0.2) < 1e-3 and abs(draws[:, 0].std() / 0.2 - 0.02) < 1e-3
    assert abs(draws[:, 1].mean() - 0.1) < 2e-3 and abs(draws[:, 1].std() - 0.05) < 2e-3
    lag = Actuators([ActuatorModel(lag_s=0.1)], dt, np.random.default_rng(2))
    speeds = [float(lag.drive(np.array([0.3]), np.array([0.0]))[0][0]) for _ in range(3)]
    gain = 1 - math.exp(-dt / 0.1)
    np.testing.assert_allclose(speeds, 0.3 * (1 - (1 - gain) ** np.arange(1, 4)), rtol=1e-12)
    # after a stop the speed runs down through the lag
    down = float(lag.drive(np.array([0.0]), np.array([0.0]))[0][0])
    assert 0.0 < down < speeds[-1]


def test_actuator_bad_values_are_refused() -> None:
    from pixelpath.errors import ConfigError
    from pixelpath.sim.dynamics import ActuatorModel

    with pytest.raises(ConfigError, match=r"robot\.lag_s"):
        ActuatorModel(lag_s=-1.0)
    with pytest.raises(ConfigError, match=r"robot\.speed_scale_error"):
        ActuatorModel(speed_scale_error=math.nan)


def test_realistic_robot_in_a_scenario_drifts_without_the_correction() -> None:
    """The [robot] actuator keys reach the simulated robots; the ideal default changes nothing."""
    from pixelpath.scenario import parse_scenario
    from pixelpath.sim.world import simulate

    base = {
        "reference": {"kind": "waypoints", "waypoints_px": [[300, 400], [700, 380], [1000, 300]]},
        "robot": {"start_px": [300, 400], "heading_deg": 0},
        "sensing": {"noise_px": 0.0},
        "run": {"duration_s": 20, "seed": 3},
    }
    ideal = simulate(parse_scenario(base))
    given = dict(base, robot={**base["robot"], "actuator": "ideal"})  # type: ignore[dict-item]
    same = simulate(parse_scenario(given))
    np.testing.assert_array_equal(ideal.trace["u_px"], same.trace["u_px"])
    biased = {**base, "robot": {**base["robot"], "turn_bias_radps": 0.2}}  # type: ignore[dict-item]
    kalman = simulate(parse_scenario({**biased, "observer": {"kind": "kalman"}}))
    ekf = simulate(parse_scenario({**biased, "observer": {"kind": "ekf"}}))
    # the linear observer cannot see the bias: a steady offset; the EKF removes it
    k_err = kalman.trace["error_px"][kalman.trace["t_s"] > 8]
    e_err = ekf.trace["error_px"][ekf.trace["t_s"] > 8]
    assert float(np.median(k_err)) > 0.5
    assert float(np.median(e_err)) < 0.05
