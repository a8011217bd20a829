"""The image observer (docs/math.md §4): Kalman gain, pole placement, dropout and latency compensation."""

from __future__ import annotations

import math

import numpy as np
import pytest
import scipy.linalg
from hypothesis import given, settings
from hypothesis import strategies as st

from pixelpath.errors import ConfigError
from pixelpath.estimation import ImageObserver, ObserverGains

DT = 1.0 / 30.0


def _matrices(dt: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    a = np.array([[1.0, dt], [0.0, 1.0]])
    b = np.array([[dt * dt / 2.0], [dt]])
    c = np.array([[1.0, 0.0]])
    return a, b, c


def _dare_gain(dt: float, sigma_a: float, sigma: float) -> tuple[float, float]:
    """Steady-state Kalman (filter-form) gain from scipy's discrete Riccati solver."""
    a, b, c = _matrices(dt)
    q = sigma_a**2 * (b @ b.T)
    r = np.array([[sigma**2]])
    p = scipy.linalg.solve_discrete_are(a.T, c.T, q, r)  # prior covariance
    k = p @ c.T / (c @ p @ c.T + r)
    return float(k[0, 0]), float(k[1, 0] * dt)


def _error_dynamics(g: ObserverGains) -> np.ndarray:
    """Estimation error e+ = (I - K C) A e of the filter form."""
    a, _, c = _matrices(g.dt_s)
    k = np.array([[g.alpha], [g.beta / g.dt_s]])
    return (np.eye(2) - k @ c) @ a


def test_kalman_gain_matches_the_riccati_solution() -> None:
    g = ObserverGains.steady_state_kalman(DT, 40.0, 0.5)
    assert (g.alpha, g.beta) == pytest.approx((0.343518, 0.072021), abs=5e-7)
    assert (g.alpha, g.beta) == pytest.approx(_dare_gain(DT, 40.0, 0.5), rel=1e-9)


@settings(max_examples=25, deadline=None)
@given(st.floats(1.0 / 240.0, 0.2), st.floats(0.5, 500.0), st.floats(0.05, 5.0))
def test_kalman_gain_matches_the_riccati_solution_everywhere(
    dt: float, sigma_a: float, sigma: float
) -> None:
    g = ObserverGains.steady_state_kalman(dt, sigma_a, sigma)
    assert (g.alpha, g.beta) == pytest.approx(_dare_gain(dt, sigma_a, sigma), rel=1e-6)
    assert np.all(np.abs(np.linalg.eigvals(_error_dynamics(g))) < 1.0)


def _closed_form_exact(lam: float) -> tuple[float, float]:
    """docs/math.md's closed form evaluated with 60 significant digits (no cancellation)."""
    from decimal import Decimal, getcontext

    getcontext().prec = 60
    x = Decimal(lam)
    root = (x * x + 8 * x).sqrt()
    alpha = -(x * x + 8 * x - (x + 4) * root) / 8
    beta = (x * x + 4 * x - x * root) / 4
    return float(alpha), float(beta)


@pytest.mark.parametrize("lam", [1e-8, 1e-3, 1.0, 1e3, 1e5, 1e6, 1e8])
def test_kalman_closed_form_is_accurate_for_extreme_noise_ratios(lam: float) -> None:
    """lambda = sigma_a dt^2 / sigma. The textbook expressions cancel catastrophically for large
    lambda (at 1e6 they give beta = 2.0 exactly and the gains are rejected)."""
    sigma, dt = 0.1, 1.0 / 30.0
    g = ObserverGains.steady_state_kalman(dt, lam * sigma / dt**2, sigma)
    alpha, beta = _closed_form_exact(lam)
    assert g.alpha == pytest.approx(alpha, rel=1e-12)
    assert g.beta == pytest.approx(beta, rel=1e-12)
    assert 0 < g.alpha <= 1 and 0 < g.beta < 2


@pytest.mark.parametrize(("bandwidth", "rate"), [(8.0, 30.0), (3.0, 60.0), (20.0, 30.0)])
def test_from_poles_gives_a_double_pole(bandwidth: float, rate: float) -> None:
    g = ObserverGains.from_poles(1.0 / rate, bandwidth)
    rho = math.exp(-bandwidth / rate)
    m = _error_dynamics(g)
    # characteristic polynomial (z - rho)^2: trace 2 rho, determinant rho^2
    assert np.trace(m) == pytest.approx(2 * rho, rel=1e-12)
    assert np.linalg.det(m) == pytest.approx(rho * rho, rel=1e-12)
    np.testing.assert_allclose(np.linalg.eigvals(m), [rho, rho], atol=1e-6)
    if (bandwidth, rate) == (8.0, 30.0):
        assert rho == pytest.approx(0.76593, abs=1e-5)


def test_invalid_gains() -> None:
    with pytest.raises(ConfigError):
        ObserverGains(0.0, 0.1, DT)
    with pytest.raises(ConfigError):
        ObserverGains(0.5, 0.1, 0.0)
    with pytest.raises(ConfigError, match="accel_noise_px_s2"):
        ObserverGains.steady_state_kalman(DT, 0.0, 0.5)
    with pytest.raises(ConfigError):
        ObserverGains.steady_state_kalman(DT, 10.0, 0.0)
    with pytest.raises(ConfigError, match="latency_s"):
        ImageObserver(ObserverGains.from_poles(DT, 8.0), latency_s=-0.1)


def test_constant_velocity_track_converges() -> None:
    rng = np.random.default_rng(0)
    n = 3
    p0 = rng.uniform(100, 600, size=(n, 2))
    vel = rng.normal(0, 40, size=(n, 2))
    obs = ImageObserver(ObserverGains.steady_state_kalman(DT, 10.0, 0.5), n_robots=n)
    pos_err, vel_err = [], []
    for k in range(300):
        t = k * DT
        truth = p0 + vel * t
        est = obs.step(t, truth + rng.normal(0, 0.5, size=(n, 2)))
        obs.push_input(t, np.zeros((n, 2)))
        pos_err.append(np.abs(est.position_px - truth).max())
        vel_err.append(np.abs(est.velocity_px_s - vel).max())
    assert obs.tracked.all()
    assert vel_err[0] > 10.0  # starts at zero velocity
    assert max(vel_err[-60:]) < 3.0 and max(pos_err[-60:]) < 1.0
    # and noise-free it converges to the exact track
    obs = ImageObserver(ObserverGains.from_poles(DT, 12.0), n_robots=n)
    for k in range(200):
        est = obs.step(k * DT, p0 + vel * k * DT)
        obs.push_input(k * DT, np.zeros((n, 2)))
    np.testing.assert_allclose(est.velocity_px_s, vel, atol=1e-9)
    np.testing.assert_allclose(est.position_px, p0 + vel * 199 * DT, atol=1e-9)


def test_missing_measurements_only_predict() -> None:
    obs = ImageObserver(ObserverGains.steady_state_kalman(DT, 10.0, 0.5), n_robots=2)
    rng = np.random.default_rng(1)
    for k in range(10):
        obs.step(k * DT, np.array([[100.0, 200.0], [np.nan, np.nan]]) + rng.normal(0, 0.5, (2, 2)))
        obs.push_input(k * DT, np.zeros((2, 2)))
    assert list(obs.tracked) == [True, False]
    before = obs.predicted()  # the state at 9 dt; zero input over [9 dt, 10 dt)
    p, v = before.position_px.copy(), before.velocity_px_s.copy()
    last = obs.last_measurement_t_s.copy()
    est = obs.step(10 * DT, np.full((2, 2), np.nan))
    np.testing.assert_allclose(est.position_px[0], p[0] + v[0] * DT, rtol=1e-14)
    np.testing.assert_array_equal(est.velocity_px_s[0], v[0])
    p = p + v * DT
    accel = np.array([[3.0, -2.0], [0.0, 0.0]])
    obs.push_input(10 * DT, accel)
    # NaN in one coordinate is a missing detection too
    est = obs.step(11 * DT, np.array([[np.nan, 5.0], [np.nan, np.nan]]))
    np.testing.assert_allclose(
        est.position_px[0], p[0] + v[0] * DT + 0.5 * accel[0] * DT**2, rtol=1e-14
    )
    np.testing.assert_allclose(est.velocity_px_s[0], v[0] + accel[0] * DT, rtol=1e-14)
    np.testing.assert_array_equal(obs.last_measurement_t_s, last)
    assert list(obs.tracked) == [True, False]
    # a real measurement moves the estimate again
    est2 = obs.step(12 * DT, np.array([[150.0, 250.0], [np.nan, np.nan]]))
    assert est2.position_px[0, 0] > est.position_px[0, 0] + 5.0
    assert obs.last_measurement_t_s[0] == 12 * DT


class _DoubleIntegrator:
    """Noise-free truth: piecewise-constant accelerations a_k on [k dt, (k+1) dt), constant
    velocity before t = 0 (what the observer assumes before its first input)."""

    def __init__(self, p0: np.ndarray, v0: np.ndarray, accels: np.ndarray, dt: float) -> None:
        self.p0, self.v0, self.a, self.dt = p0, v0, accels, dt

    def at(self, t: float) -> tuple[np.ndarray, np.ndarray]:
        p, v = self.p0.copy(), self.v0.copy()
        if t <= 0.0:
            return p + v * t, v
        k_full = math.floor(t / self.dt + 1e-12)
        for k in range(k_full):
            a = self.a[k]
            p, v = p + v * self.dt + 0.5 * a * self.dt**2, v + a * self.dt
        rem = t - k_full * self.dt
        if rem > 0:
            a = self.a[k_full]
            p, v = p + v * rem + 0.5 * a * rem**2, v + a * rem
        return p, v


@pytest.mark.parametrize("latency", [0.1, 0.07])
def test_latency_is_compensated_by_prediction(latency: float) -> None:
    """Measurements captured at t - latency; the estimate returned at t is the state at t."""
    rng = np.random.default_rng(5)
    n, steps = 2, 150
    accels = rng.normal(0.0, 30.0, size=(steps + 1, n, 2))
    truth = _DoubleIntegrator(rng.uniform(200, 400, (n, 2)), rng.normal(0, 20, (n, 2)), accels, DT)
    gains = ObserverGains.from_poles(DT, 15.0)
    obs = ImageObserver(gains, n_robots=n, latency_s=latency)
    naive = ImageObserver(gains, n_robots=n, latency_s=0.0)  # same data, latency ignored
    err, naive_err = [], []
    for k in range(steps):
        t = k * DT
        y, _ = truth.at(t - latency)
        est = obs.step(t, y)
        est_naive = naive.step(t, y)
        obs.push_input(t, accels[k])
        naive.push_input(t, accels[k])
        p, v = truth.at(t)
        err.append(max(np.abs(est.position_px - p).max(), np.abs(est.velocity_px_s - v).max() * DT))
        naive_err.append(np.abs(est_naive.position_px - p).max())
    assert max(err[-30:]) < 1e-8
    assert min(naive_err[-30:]) > 0.05  # without the prediction the estimate lags
