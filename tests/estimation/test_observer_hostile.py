"""Issue 9 §1/§5: the observer under hostile measurements, inputs and arguments.

±inf and absurd rows are missing detections, a finite outlier is gated, the state is always finite,
the one-robot float path gives exactly what the array path gives, and the closed loop is not
poisoned by one outlier frame.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from numpy.typing import NDArray

from pixelpath.control import FlatnessController, Gains, ProbeConfig, RobotLimits
from pixelpath.errors import ConfigError
from pixelpath.estimation import ImageObserver, ObserverGains
from pixelpath.geometry import ImageModel, PinholeCamera
from pixelpath.path.references import CircleReference
from pixelpath.sim.dynamics import step_unicycle

DT = 1.0 / 30.0
GAINS = ObserverGains.steady_state_kalman(DT, 10.0, 0.5)
SPECIAL = [math.nan, math.inf, -math.inf, 5e-324, 1e308, -1e308, 1e100, -1e100, 2e6]
hostile = st.one_of(
    st.floats(0.0, 1280.0),
    st.sampled_from(SPECIAL),
    st.floats(allow_nan=True, allow_infinity=True),
)


def _rows(n: int, k: int) -> st.SearchStrategy[NDArray[np.float64]]:
    return st.lists(hostile, min_size=2 * n * k, max_size=2 * n * k).map(
        lambda xs: np.array(xs).reshape(k, n, 2)
    )


def _assert_finite(obs: ImageObserver) -> None:
    assert np.all(np.isfinite(obs.position_px)) and np.all(np.isfinite(obs.velocity_px_s))
    assert np.all(np.abs(obs.position_px).sum(axis=-1) <= 1e6)


@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(
    latency=st.sampled_from([0.0, 0.05]),
    meas=_rows(2, 15),
    accel=_rows(2, 15),
    gaps=st.lists(st.sampled_from([DT, DT, 2 * DT, 0.0, 1e6]), min_size=15, max_size=15),
)
def test_hostile_streams_keep_the_state_finite_and_both_paths_agree(
    latency: float, meas: np.ndarray, accel: np.ndarray, gaps: list[float]
) -> None:
    """Robot 0 of a two-robot observer (array path) and a one-robot observer (float path) get the
    same stream: identical results, always finite."""
    one = ImageObserver(GAINS, n_robots=1, latency_s=latency)
    two = ImageObserver(GAINS, n_robots=2, latency_s=latency)
    t = 0.0
    for k in range(meas.shape[0]):
        t += gaps[k]
        e1 = one.step(t, meas[k, :1])
        e2 = two.step(t, meas[k])
        for est in (e1, e2):
            assert np.all(np.isfinite(est.position_px)) and np.all(np.isfinite(est.velocity_px_s))
        np.testing.assert_array_equal(e1.position_px[0], e2.position_px[0])
        np.testing.assert_array_equal(e1.velocity_px_s[0], e2.velocity_px_s[0])
        assert one.tracked[0] == two.tracked[0] and one.gated[0] == two.gated[0]
        assert one.last_measurement_t_s[0] == two.last_measurement_t_s[0]
        one.push_input(t, accel[k, :1])
        two.push_input(t, accel[k])
        _assert_finite(one)
        _assert_finite(two)


@pytest.mark.parametrize("n", [1, 2])
@pytest.mark.parametrize("bad", [math.inf, -math.inf, 1e100, 2e6])
def test_infinite_and_absurd_rows_are_missing_detections(n: int, bad: float) -> None:
    """Issue 9: ±inf was fused and the state was NaN for good."""
    obs = ImageObserver(GAINS, n_robots=n)
    truth = np.array([[100.0, 200.0]] * n)
    vel = np.array([30.0, -10.0])
    for k in range(20):
        obs.step(k * DT, truth + vel * k * DT)
        obs.push_input(k * DT, np.zeros((n, 2)))
    before = obs.predicted()
    y = truth + vel * 20 * DT
    y[0, 1] = bad
    est = obs.step(20 * DT, y)
    np.testing.assert_allclose(
        est.position_px[0], before.position_px[0] + before.velocity_px_s[0] * DT, rtol=1e-14
    )
    assert obs.tracked.all() and not obs.gated[0]
    assert obs.last_measurement_t_s[0] == 19 * DT
    est = obs.step(21 * DT, truth + vel * 21 * DT)
    assert np.all(np.isfinite(est.position_px))
    assert np.allclose(est.position_px[0], truth[0] + vel * 21 * DT, atol=1.0)


@pytest.mark.parametrize("n", [1, 3])
def test_a_finite_outlier_is_gated_and_a_real_jump_reacquired(n: int) -> None:
    obs = ImageObserver(GAINS, n_robots=n)
    p = np.full((n, 2), 300.0)
    for k in range(10):
        obs.step(k * DT, p)
    before = obs.predicted().position_px.copy()
    est = obs.step(10 * DT, p + 5000.0)
    assert obs.gated.all()
    np.testing.assert_array_equal(est.position_px, before)
    obs.step(11 * DT, p)  # a good one resets the count
    assert not obs.gated.any()
    # three consecutive measurements far away: the robot really is there
    for k in range(12, 14):
        obs.step(k * DT, p + 500.0)
        assert obs.gated.all()
    est = obs.step(14 * DT, p + 500.0)
    assert not obs.gated.any()
    np.testing.assert_array_equal(est.position_px, p + 500.0)
    np.testing.assert_array_equal(est.velocity_px_s, np.zeros((n, 2)))


def test_non_finite_flat_input_is_read_as_zero() -> None:
    for n in (1, 2):
        obs = ImageObserver(GAINS, n_robots=n)
        obs.step(0.0, np.full((n, 2), 100.0))
        obs.push_input(0.0, np.full((n, 2), np.nan))
        est = obs.step(DT, np.full((n, 2), np.nan))
        np.testing.assert_array_equal(est.position_px, np.full((n, 2), 100.0))
        obs.push_input(DT, np.full((n, 2), 1e300))
        est = obs.step(2 * DT, np.full((n, 2), np.nan))
        np.testing.assert_array_equal(est.velocity_px_s, np.zeros((n, 2)))


def test_a_prediction_that_runs_away_drops_the_track() -> None:
    for n in (1, 2):
        obs = ImageObserver(GAINS, n_robots=n)
        for k in range(5):
            obs.step(k * DT, np.full((n, 2), 100.0) + 20.0 * k)
        est = obs.step(1e9, np.full((n, 2), np.nan))  # a long dropout: 1e9 s of prediction
        assert not obs.tracked.any()
        assert np.all(est.position_px == 0.0) and np.all(est.velocity_px_s == 0.0)
        est = obs.step(1e9 + DT, np.full((n, 2), 50.0))  # seen again: a fresh track
        assert obs.tracked.all()
        np.testing.assert_array_equal(est.position_px, np.full((n, 2), 50.0))


@pytest.mark.parametrize(
    ("call", "message"),
    [
        (lambda: ImageObserver(GAINS).step(0.0, np.zeros((2, 2))), r"\(1, 2\), got \(2, 2\)"),
        (lambda: ImageObserver(GAINS).step(0.0, np.zeros(2)), r"got \(2,\)"),
        (lambda: ImageObserver(GAINS, n_robots=3).step(0.0, np.zeros((2, 2))), r"\(3, 2\)"),
        (lambda: ImageObserver(GAINS).push_input(0.0, np.zeros((2, 2))), "flat_accel_px_s2"),
        (lambda: ImageObserver(GAINS).step(math.nan, np.zeros((1, 2))), "t_s"),
        (lambda: ImageObserver(GAINS).push_input(math.inf, np.zeros((1, 2))), "t_s"),
        (lambda: ImageObserver(GAINS).step(0.0, [["a", "b"]]), "measured_px"),
        (lambda: ImageObserver(GAINS, n_robots=0), "n_robots"),
        (lambda: ImageObserver(GAINS, latency_s=math.inf), "latency_s"),
        (lambda: ImageObserver(GAINS, gate_px=math.nan), "gate_px"),
        (lambda: ImageObserver(GAINS, reacquire_frames=0), "reacquire_frames"),
        (lambda: ObserverGains(0.5, 0.1, math.inf), "dt"),
        (lambda: ObserverGains(math.nan, 0.1, DT), "alpha"),
        (lambda: ObserverGains.steady_state_kalman(DT, math.inf, 0.5), "accel_noise"),
        (lambda: ObserverGains.steady_state_kalman(DT, 10.0, 1e308), "noise_px"),
        (lambda: ObserverGains.steady_state_kalman(1e-300 * 0.0, 10.0, 0.5), "dt_s"),
        (lambda: ObserverGains.from_poles(DT, math.inf), "bandwidth"),
    ],
)
def test_bad_arguments_are_refused_with_the_argument_named(call: object, message: str) -> None:
    with pytest.raises(ConfigError, match=message):
        call()  # type: ignore[operator]


def test_from_poles_is_accurate_at_tiny_bandwidth() -> None:
    g = ObserverGains.from_poles(DT, 1e-9)
    x = 1e-9 * DT
    assert g.alpha == pytest.approx(2 * x, rel=1e-6) and g.beta == pytest.approx(x * x, rel=1e-6)


def _closed_loop(outlier: float | None, frame: int = 120, steps: int = 270) -> np.ndarray:
    """Observer + flatness controller on a simulated unicycle seen by a camera; commands (steps, 2)."""
    cam = PinholeCamera(1280, 720, 1000.0, 3.0, tilt_deg=15.0)
    g2i = cam.ground_to_image
    model = ImageModel.from_ground_to_image(g2i, (639.5, 359.5))
    ref = CircleReference((640.0, 360.0), 30.0, radius_px=120.0)
    ctl = FlatnessController(
        model, Gains.from_natural_frequency(1.5), RobotLimits(), DT, probe=ProbeConfig()
    )
    obs = ImageObserver(GAINS)
    w0 = g2i.inverse.apply(ref.at(0.0).position_px)
    pose = np.array([w0[0], w0[1], 0.3])
    rng = np.random.default_rng(7)
    commands = np.empty((steps, 2))
    for k in range(steps):
        t = k * DT
        y = g2i.apply(pose[:2])[None, :] + 0.3 * rng.standard_normal((1, 2))
        if outlier is not None and k == frame:
            y = np.array([[outlier, outlier]])
        est = obs.step(t, y)
        r = ref.at(t)
        out = ctl.step(t, est, r, tracked=obs.tracked)
        obs.push_input(t, out.flat_accel_px_s2)
        commands[k] = out.command.speed_mps[0], out.command.turn_radps[0]
        pose = step_unicycle(pose, commands[k, 0], commands[k, 1], DT)
    return commands


@pytest.mark.parametrize("outlier", [1e100, 5000.0, -1e7])
def test_one_outlier_frame_does_not_poison_later_commands(outlier: float) -> None:
    """Issue 9: a single finite 1e100 px outlier poisoned 147 of the next 150 commands.

    The outlier comes at frame 120, when the loop tracks the circle (after the start-up turn)."""
    clean = _closed_loop(None)
    hit = _closed_loop(outlier)
    assert np.all(np.isfinite(hit))
    # poisoned: off the clean run's command by a tenth of the limit (0.05 m/s, 0.2 rad/s)
    after = np.abs(hit[121:] - clean[121:])
    poisoned = (after[:, 0] > 0.05) | (after[:, 1] > 0.2)
    assert int(poisoned.sum()) == 0, int(poisoned.sum())
    # the loop is really tracking (otherwise the comparison says nothing)
    assert np.all(clean[100:, 0] > 0.05)
