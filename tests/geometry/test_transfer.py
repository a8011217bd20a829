"""The exact transfer of flat states between two cameras' images (docs/math.md §9)."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from pixelpath.errors import CalibrationError, ConfigError
from pixelpath.flatness import maps
from pixelpath.geometry import PinholeCamera
from pixelpath.geometry.homography import Homography
from pixelpath.geometry.image_model import ImageModel
from pixelpath.geometry.transfer import ImageTransfer, fit_image_transfer


def _cameras(shift_m: float = 2.0) -> tuple[PinholeCamera, PinholeCamera]:
    a = PinholeCamera(1280, 720, focal_px=900, height_m=3.0, tilt_deg=20, yaw_deg=8, roll_deg=2)
    b = PinholeCamera(
        1280,
        720,
        focal_px=950,
        height_m=3.2,
        tilt_deg=15,
        yaw_deg=-5,
        roll_deg=-1,
        origin_m=(shift_m, 0.0),
    )
    return a, b


def _transfer() -> tuple[ImageTransfer, PinholeCamera, PinholeCamera]:
    a, b = _cameras()
    m = b.ground_to_image.matrix @ a.ground_to_image.inverse.matrix
    return ImageTransfer(Homography(m)), a, b


def _track(t: np.ndarray) -> np.ndarray:
    """A smooth image-A track, (n, 2) px."""
    return np.stack([700 + 120 * np.sin(0.4 * t) + 30 * t, 380 + 90 * np.cos(0.3 * t)], axis=-1)


def test_position_is_the_floor_point_seen_by_both_cameras() -> None:
    tr, a, b = _transfer()
    floor = np.array([[1.5, 0.2], [2.0, -0.4], [1.0, 0.5]])
    in_a, in_b = a.ground_to_image.apply(floor), b.ground_to_image.apply(floor)
    np.testing.assert_allclose(tr.position(in_a), in_b, atol=1e-9)
    np.testing.assert_allclose(tr.inverse.position(in_b), in_a, atol=1e-9)


def test_velocity_and_acceleration_match_finite_differences() -> None:
    tr, _, _ = _transfer()
    t, h = np.linspace(0.0, 8.0, 25), 1e-3
    c = _track(t)
    cd = (_track(t + h) - _track(t - h)) / (2 * h)
    cdd = (_track(t + h) - 2 * c + _track(t - h)) / h**2
    b = lambda s: tr.position(_track(s))  # noqa: E731
    cd_b_fd = (b(t + h) - b(t - h)) / (2 * h)
    cdd_b_fd = (b(t + h) - 2 * b(t) + b(t - h)) / h**2
    pos_b, vel_b, acc_b = tr.flat_state(c, cd, cdd)
    assert acc_b is not None
    np.testing.assert_allclose(pos_b, b(t), atol=1e-9)
    np.testing.assert_allclose(vel_b, cd_b_fd, rtol=1e-5, atol=1e-4)
    np.testing.assert_allclose(acc_b, cdd_b_fd, rtol=1e-3, atol=1e-2)
    np.testing.assert_allclose(tr.velocity(c, cd), vel_b, atol=1e-12)


def test_state_jacobian_matches_finite_differences() -> None:
    tr, _, _ = _transfer()
    x0 = np.array([640.0, 400.0, 35.0, -12.0])

    def f(x: np.ndarray) -> np.ndarray:
        p, w, _ = tr.flat_state(x[:2], x[2:])
        return np.concatenate([p, w])

    fd = np.empty((4, 4))
    for k in range(4):
        e = np.zeros(4)
        e[k] = 1e-4
        fd[:, k] = (f(x0 + e) - f(x0 - e)) / 2e-4
    jf = tr.state_jacobian(x0[:2], x0[2:])
    np.testing.assert_allclose(jf, fd, rtol=1e-6, atol=1e-9)
    np.testing.assert_array_equal(jf[:2, 2:], 0.0)
    np.testing.assert_allclose(jf[:2, :2], tr.jacobian(x0[:2]), atol=1e-15)


def test_covariance_transfer_matches_a_monte_carlo_sample() -> None:
    tr, _, _ = _transfer()
    rng = np.random.default_rng(4)
    mean = np.array([640.0, 400.0, 35.0, -12.0])
    cov = np.diag([0.25, 0.25, 4.0, 4.0])
    cov[0, 2] = cov[2, 0] = 0.3
    x = rng.multivariate_normal(mean, cov, size=200_000)
    p, w, _ = tr.flat_state(x[:, :2], x[:, 2:])
    sample = np.cov(np.concatenate([p, w], axis=1).T)
    predicted = tr.covariance(mean[:2], mean[2:], cov)
    np.testing.assert_allclose(predicted, predicted.T, atol=0)
    np.testing.assert_allclose(sample, predicted, rtol=0.03, atol=0.01)


def test_speed_and_turn_rate_agree_in_both_images() -> None:
    tr, a, b = _transfer()
    model_a = ImageModel.from_ground_to_image(a.ground_to_image, a.principal)
    model_b = tr.image_model(model_a, b.principal)
    true_b = ImageModel.from_ground_to_image(b.ground_to_image, b.principal)
    np.testing.assert_allclose(model_b.theta, true_b.theta, rtol=1e-9, atol=1e-12)
    t, h = np.linspace(0.0, 8.0, 9), 1e-3
    c = _track(t)
    cd = (_track(t + h) - _track(t - h)) / (2 * h)
    cdd = (_track(t + h) - 2 * c + _track(t - h)) / h**2
    speed_a, turn_a, _ = maps.flat_to_controls(model_a, c, cd, cdd)
    pos_b, vel_b, acc_b = tr.flat_state(c, cd, cdd)
    assert acc_b is not None
    speed_b, turn_b, _ = maps.flat_to_controls(model_b, pos_b, vel_b, acc_b)
    np.testing.assert_allclose(speed_b, speed_a, rtol=1e-10)
    np.testing.assert_allclose(turn_b, turn_a, rtol=1e-8, atol=1e-12)


@settings(max_examples=60, deadline=None)
@given(
    st.floats(-0.3, 0.3),
    st.floats(-200, 200),
    st.floats(-1e-4, 1e-4),
    st.floats(0.8, 1.2),
)
def test_round_trip_is_the_identity(angle: float, shift: float, persp: float, zoom: float) -> None:
    c, s = np.cos(angle), np.sin(angle)
    m = np.array([[zoom * c, -zoom * s, shift], [zoom * s, zoom * c, 0.5 * shift], [persp, 0, 1]])
    tr = ImageTransfer(Homography(m))
    p = np.array([[100.0, 200.0], [640.0, 360.0], [1100.0, 650.0]])
    w = np.array([[10.0, 0.0], [-3.0, 4.0], [0.5, 0.5]])
    pb, wb, _ = tr.flat_state(p, w)
    pa, wa, _ = tr.inverse.flat_state(pb, wb)
    np.testing.assert_allclose(pa, p, atol=1e-7)
    np.testing.assert_allclose(wa, w, atol=1e-9)
    jf = tr.state_jacobian(p, w)
    back = tr.inverse.state_jacobian(pb, wb)
    np.testing.assert_allclose(back @ jf, np.broadcast_to(np.eye(4), (3, 4, 4)), atol=1e-8)


def test_fit_recovers_the_homography_through_noise_and_outliers() -> None:
    tr, a, b = _transfer()
    rng = np.random.default_rng(7)
    floor = rng.uniform([1.0, -0.8], [2.2, 0.8], size=(120, 2))
    in_a = a.ground_to_image.apply(floor)
    in_b = b.ground_to_image.apply(floor) + rng.normal(0, 0.3, (120, 2))
    bad = rng.choice(120, 20, replace=False)
    in_b[bad] += rng.uniform(30, 80, (20, 2))
    fit = fit_image_transfer(in_a, in_b, threshold_px=2.0)
    assert not fit.inliers[bad].any()
    assert fit.inliers.sum() >= 95
    assert 0.2 < fit.rms_px < 0.6  # the noise (0.3 px per axis is 0.42 px RMS), not the outliers
    probe = a.ground_to_image.apply(np.array([[1.6, 0.0], [1.2, 0.6]]))
    np.testing.assert_allclose(fit.transfer.position(probe), tr.position(probe), atol=0.3)


def test_fit_refuses_too_few_or_bad_points() -> None:
    with pytest.raises(CalibrationError, match="at least 4"):
        fit_image_transfer([[0, 0], [1, 0], [0, 1]], [[0, 0], [1, 0], [0, 1]])
    with pytest.raises(CalibrationError, match="finite"):
        fit_image_transfer([[0, 0], [1, 0], [0, 1], [np.nan, 1]], [[0, 0], [1, 0], [0, 1], [1, 1]])
    with pytest.raises(CalibrationError, match="matching"):
        fit_image_transfer([[0, 0], [1, 0], [0, 1], [1, 1]], [[0, 0], [1, 0], [0, 1]])
    with pytest.raises(ConfigError, match=r"\(\.\.\., 4, 4\)"):
        _transfer()[0].covariance([0.0, 0.0], [1.0, 0.0], np.eye(3))
