"""The unicycle EKF: its algebra, its two forms, its invariants and its accuracy in closed loop."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from pixelpath.errors import ConfigError
from pixelpath.estimation import EkfObserver, EkfParams
from pixelpath.estimation._ekf_kernel import predict_cov, update_heading, update_position
from pixelpath.geometry import ImageModel, PinholeCamera
from pixelpath.kinematics import step_unicycle

CAM = PinholeCamera(1280, 720, focal_px=1000, height_m=3.0, tilt_deg=25, yaw_deg=10, roll_deg=2)
MODEL = ImageModel.from_ground_to_image(CAM.ground_to_image, CAM.principal)
G = CAM.ground_to_image
DT = 1 / 30
IU, JU = np.triu_indices(6)


def _dense(p21: np.ndarray) -> np.ndarray:
    m = np.zeros((6, 6))
    m[IU, JU] = p21
    m[JU, IU] = p21
    return m


def _random_cov(rng: np.random.Generator) -> np.ndarray:
    a = rng.standard_normal((6, 6))
    return a @ a.T + 0.1 * np.eye(6)


def test_kernel_matches_dense_algebra() -> None:
    rng = np.random.default_rng(3)
    for _ in range(20):
        p = _random_cov(rng)
        jeu, jev, jpu, jpv, nu1, tau, a, nuc, on = rng.uniform(-2, 2, 9)
        qn, qw, qp, qk, qb = rng.uniform(0, 1, 5)
        h = nu1 * tau
        f = np.eye(6)
        f[0:2, 2] = h * np.array([jpu, jpv])
        f[0:2, 3] = tau * (1 - a) * np.array([jeu, jev])
        f[0:2, 4] = tau * a * nuc * np.array([jeu, jev])
        f[0:2, 5] = on * h * tau / 2 * np.array([jpu, jpv])
        f[2, 5] = on * tau
        f[3, 3], f[3, 4] = 1 - a, a * nuc
        gn = np.array([tau * jeu, tau * jev, 0, 1, 0, 0])
        gw = np.array([h / 2 * jpu, h / 2 * jpv, 1, 0, 0, 0])
        q = qn * np.outer(gn, gn) + qw * np.outer(gw, gw) + np.diag([qp, qp, 0, 0, qk, qb])
        want = f @ p @ f.T + q
        got = predict_cov(
            tuple(p[IU, JU]), jeu, jev, jpu, jpv, nu1, tau, a, nuc, on, qn, qw, qp, qk, qb
        )
        np.testing.assert_allclose(_dense(np.array(got)), want, rtol=1e-12, atol=1e-12)
        # position update
        r = rng.uniform(0.1, 1)
        s = p[:2, :2] + r * np.eye(2)
        si = np.linalg.inv(s)
        innov = rng.standard_normal(2)
        k = p[:, :2] @ si
        out = update_position(tuple(p[IU, JU]), si[0, 0], si[0, 1], si[1, 1], *innov)
        np.testing.assert_allclose(out[:6], k @ innov, rtol=1e-12, atol=1e-12)
        np.testing.assert_allclose(
            _dense(np.array(out[6:])), p - k @ p[:2, :], rtol=1e-12, atol=1e-12
        )
        # heading update
        hphi = rng.uniform(0.2, 2)
        hrow = np.zeros(6)
        hrow[2] = hphi
        sv = hrow @ p @ hrow + r
        kh = p @ hrow / sv
        out = update_heading(tuple(p[IU, JU]), hphi, 1 / sv, 0.3)
        np.testing.assert_allclose(out[:6], kh * 0.3, rtol=1e-12, atol=1e-12)
        np.testing.assert_allclose(
            _dense(np.array(out[6:])), p - np.outer(kh, hrow @ p), rtol=1e-12, atol=1e-12
        )


def _drive(
    ekf: EkfObserver,
    frames: int,
    rng: np.random.Generator,
    *,
    scale: float = 1.03,
    bias: float = 0.03,
    speed_noise: float = 0.02,
    turn_noise: float = 0.05,
    noise_px: float = 0.5,
) -> list[float]:
    """Drive ekf.n_robots robots in open loop on a wavy command, corrected by the filter."""
    n = ekf.n_robots
    pose = np.tile(np.r_[G.inverse.apply([300.0, 400.0]), 0.3], (n, 1))
    pose[:, 1] += 0.2 * np.arange(n)
    errs = []
    for k in range(frames):
        t = k * DT
        true_px = G.apply(pose[:, :2])
        est = ekf.step(t, true_px + noise_px * rng.standard_normal((n, 2)))
        if k > 60:
            errs.append(float(np.abs(est.position_px - true_px).max()))
        want_speed = np.full(n, 0.15 + 0.05 * math.sin(0.5 * t))
        want_turn = np.full(n, 0.3 * math.sin(0.2 * t))
        s, w = ekf.correct(want_speed, want_turn)
        ekf.push_command(t, s, w)
        driven_s = scale * s * (1 + speed_noise * rng.standard_normal(n))
        driven_w = w + bias + turn_noise * rng.standard_normal(n)
        pose = step_unicycle(pose, driven_s, driven_w, DT)
    return errs


@pytest.mark.parametrize("n_robots", [1, 3])
def test_biases_converge_to_the_simulated_ones(n_robots: int) -> None:
    ekf = EkfObserver(MODEL, EkfParams(), dt_s=DT, n_robots=n_robots)
    errs = _drive(ekf, 900, np.random.default_rng(1))
    assert ekf.tracked.all() and ekf.aligned.all()
    np.testing.assert_allclose(ekf.speed_scale, 1.03, atol=0.01)
    np.testing.assert_allclose(ekf.turn_bias_radps, 0.03, atol=0.012)
    assert float(np.median(errs)) < 0.3  # the filtered position, px (0.5 px noise)


def test_the_two_forms_agree_on_hostile_input() -> None:
    rng = np.random.default_rng(7)
    one = EkfObserver(MODEL, dt_s=DT, latency_s=0.05)
    many = EkfObserver(MODEL, dt_s=DT, n_robots=2, latency_s=0.05)
    pose = np.r_[G.inverse.apply([500.0, 400.0]), 0.3]
    for k in range(400):
        t = k * DT
        y = G.apply(pose[:2]) + 0.5 * rng.standard_normal(2)
        if k % 17 == 5:
            y = y + 40.0  # an outlier
        if k % 23 == 3:
            y = np.array([np.nan, 1.0])
        if k % 101 == 50:
            y = np.array([1e300, 1.0])
        yh = math.atan2(1.0, 1.0) if k % 9 == 0 else math.nan
        a = one.step(t, y[None], [yh])
        b = many.step(t, np.stack([y, y]), [yh, yh])
        np.testing.assert_allclose(a.position_px[0], b.position_px[0], rtol=0, atol=1e-9)
        np.testing.assert_allclose(a.velocity_px_s[0], b.velocity_px_s[1], rtol=0, atol=1e-9)
        s, w = (0.15, 0.2) if k % 50 != 7 else (math.inf, 0.0)
        one.push_command(t, [s], [w])
        many.push_command(t, [s, s], [w, w])
        pose = step_unicycle(pose, 1.03 * (s if math.isfinite(s) else 0), w + 0.03, DT)
        assert one.gated.tolist() == many.gated[:1].tolist()
    np.testing.assert_allclose(one.covariance[0], many.covariance[1], rtol=1e-9, atol=1e-12)


finite = st.floats(-1e4, 1e4, allow_nan=False)
hostile = st.one_of(
    finite, st.just(math.nan), st.just(math.inf), st.just(-math.inf), st.just(1e300)
)


@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(
    st.lists(st.tuples(hostile, hostile, hostile, hostile, hostile), min_size=1, max_size=40),
    st.integers(1, 2),
)
def test_state_finite_and_covariance_psd_under_hostile_input(
    rows: list[tuple[float, float, float, float, float]], n: int
) -> None:
    ekf = EkfObserver(MODEL, dt_s=DT, n_robots=n, latency_s=0.02)
    for k, (u, v, h, s, w) in enumerate(rows):
        est = ekf.step(k * DT, np.full((n, 2), [u, v]), np.full(n, h))
        assert np.isfinite(est.position_px).all() and np.isfinite(est.velocity_px_s).all()
        ekf.push_command(k * DT, np.full(n, s), np.full(n, w))
        p = ekf.covariance
        assert np.isfinite(p).all()
        np.testing.assert_array_equal(p, np.swapaxes(p, 1, 2))
        eig = np.linalg.eigvalsh(p)
        assert (eig >= -1e-9 * np.maximum(1.0, np.abs(eig).max(axis=-1, keepdims=True))).all()


def test_bad_parameters_are_refused() -> None:
    with pytest.raises(ConfigError, match=r"observer\.speed_noise"):
        EkfParams(speed_noise=-1.0)
    with pytest.raises(ConfigError, match=r"observer\.gate_chi2"):
        EkfParams(gate_chi2=math.nan)
    with pytest.raises(ConfigError, match="latency_s"):
        EkfObserver(MODEL, dt_s=DT, latency_s=-1)
    with pytest.raises(ConfigError, match="push_command"):
        EkfObserver(MODEL, dt_s=DT).push_command(0.0, [1.0, 2.0], [0.0])


def _tracking_rms(observer: str, actuator: str, natural_freq: float) -> float:
    """RMS cross-track error after 15 s on the benchmark's S-curve (0.5 px noise, 30 px/s)."""
    from pixelpath.scenario import parse_scenario
    from pixelpath.sim.world import simulate

    waypoints = [[150, 360], [350, 200], [550, 360], [750, 520], [950, 360], [1130, 200]]
    scenario = {
        "camera": {"focal_px": 1000, "height_m": 3.0, "tilt_deg": 25, "yaw_deg": 10, "roll_deg": 2},
        "robot": {"start_px": [130, 340], "heading_deg": -30.0, "actuator": actuator},
        "reference": {"kind": "waypoints", "waypoints_px": waypoints, "speed_px_s": 30.0},
        "controller": {"natural_freq_radps": natural_freq},
        "observer": {"kind": observer},
        "sensing": {"noise_px": 0.5},
        "run": {"duration_s": 60, "seed": 7},
    }
    res = simulate(parse_scenario(scenario))
    assert res.status == "arrived"
    err = res.trace["error_px"][res.trace["t_s"] >= 15.0]
    return float(np.sqrt(np.mean(err**2)))


def test_closed_loop_accuracy_ideal_and_realistic_actuator() -> None:
    ideal = _tracking_rms("ekf", "ideal", 0.7)
    assert ideal < 0.09  # px; the linear observer: about 0.1 (docs/math.md §10)
    assert ideal < 0.85 * _tracking_rms("kalman", "ideal", 0.7)
    real = _tracking_rms("ekf", "realistic", 3.0)
    assert real < 0.32
    assert real < 0.8 * _tracking_rms("kalman", "realistic", 3.0)
