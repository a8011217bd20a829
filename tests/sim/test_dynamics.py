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
