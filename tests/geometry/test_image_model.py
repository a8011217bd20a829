"""The limited-parameter image model (docs/math.md §1): canonical form, metric, gauge invariance."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from pixelpath.errors import CalibrationError, ConfigError
from pixelpath.geometry import (
    Homography,
    ImageModel,
    PinholeCamera,
    canonicalize,
    ground_velocity_jacobian,
    image_velocity_jacobian,
)

W, H = 1280, 720
CENTER = np.array([(W - 1) / 2.0, (H - 1) / 2.0])


@st.composite
def cameras(draw: st.DrawFn) -> PinholeCamera:
    return PinholeCamera(
        W,
        H,
        focal_px=draw(st.floats(700.0, 1600.0)),
        height_m=draw(st.floats(1.5, 5.0)),
        tilt_deg=draw(st.floats(0.0, 45.0)),
        yaw_deg=draw(st.floats(-180.0, 180.0)),
        roll_deg=draw(st.floats(-30.0, 30.0)),
    )


image_points = arrays(np.float64, (8, 2), elements=st.floats(0.0, 1.0)).map(
    lambda a: a * [W - 1, H - 1]
)


def _se2(angle: float, t: tuple[float, float]) -> np.ndarray:
    c, s = math.cos(angle), math.sin(angle)
    return np.array([[c, -s, t[0]], [s, c, t[1]], [0.0, 0.0, 1.0]])


def _normalizer(scale: float = 500.0) -> np.ndarray:
    return np.array([[scale, 0, CENTER[0]], [0, scale, CENTER[1]], [0, 0, 1.0]])


CAM = PinholeCamera(W, H, 1000.0, 3.0, tilt_deg=20.0, yaw_deg=10.0, roll_deg=2.0)
MODEL = ImageModel.from_ground_to_image(CAM.ground_to_image, CENTER)


@settings(max_examples=40, deadline=None)
@given(cameras(), st.floats(0.1, 10.0) | st.floats(-10.0, -0.1))
def test_canonical_form_reproduces_the_homography(cam: PinholeCamera, k: float) -> None:
    h_n = k * cam.ground_to_image.inverse.matrix @ _normalizer()
    theta, rot, b = canonicalize(h_n)
    l11, l12, l22, p1, p2 = theta
    e = np.eye(3)
    e[:2, :2], e[:2, 2] = rot, b
    n = np.array([[l11, l12, 0.0], [0.0, l22, 0.0], [p1, p2, 1.0]])
    hn = h_n / h_n[2, 2]
    assert np.abs(hn - e @ n).max() < 1e-12 * np.abs(hn).max()
    np.testing.assert_allclose(rot.T @ rot, np.eye(2), atol=1e-14)
    assert np.linalg.det(rot) == pytest.approx(1.0)
    assert l11 > 0
    # handedness: a camera looking down with v pointing down is a mirror image
    assert l22 < 0
    # the model built from the same homography carries the same theta, whatever its scale
    m = ImageModel.from_image_to_ground(Homography(k * cam.ground_to_image.inverse.matrix), CENTER)
    np.testing.assert_allclose(m.theta, theta, rtol=1e-12, atol=1e-15)


@settings(max_examples=40, deadline=None)
@given(cameras(), image_points)
def test_q_is_the_true_q_up_to_a_fixed_rotation(cam: PinholeCamera, pts: np.ndarray) -> None:
    g = cam.ground_to_image
    model = ImageModel.from_ground_to_image(g, CENTER)
    q_model = model.q_matrix(pts)
    q_true = ground_velocity_jacobian(g.inverse, pts)
    # same determinant (the handedness and local area scale) and the same image metric
    np.testing.assert_allclose(np.linalg.det(q_model), np.linalg.det(q_true), rtol=1e-9)
    np.testing.assert_allclose(model.det_q(pts), np.linalg.det(q_true), rtol=1e-9)
    metric_model = np.swapaxes(q_model, -1, -2) @ q_model
    metric_true = np.swapaxes(q_true, -1, -2) @ q_true
    np.testing.assert_allclose(
        metric_model, metric_true, rtol=1e-9, atol=1e-9 * np.abs(metric_true).max()
    )
    # Q_model = R Q_true with one rotation R for every point
    r = q_model @ np.linalg.inv(q_true)
    np.testing.assert_allclose(r, np.broadcast_to(r[0], r.shape), atol=1e-9)
    np.testing.assert_allclose(r[0].T @ r[0], np.eye(2), atol=1e-9)
    assert np.linalg.det(r[0]) == pytest.approx(1.0, abs=1e-9)
    # J Q = I, both for the model and between the two true Jacobians
    j_model = model.j_matrix(pts)
    np.testing.assert_allclose(
        j_model @ q_model, np.broadcast_to(np.eye(2), q_model.shape), atol=1e-9
    )
    j_true = image_velocity_jacobian(g, pts)
    np.testing.assert_allclose(j_true @ q_true, np.broadcast_to(np.eye(2), q_true.shape), atol=1e-9)
    np.testing.assert_allclose(
        j_model, j_true @ r[0].T, rtol=1e-9, atol=1e-9 * np.abs(j_true).max()
    )


@settings(max_examples=60, deadline=None)
@given(
    cameras(),
    st.floats(-math.pi, math.pi),
    st.floats(-20.0, 20.0),
    st.floats(-20.0, 20.0),
)
def test_theta_is_invariant_to_the_ground_frame(
    cam: PinholeCamera, angle: float, tx: float, ty: float
) -> None:
    """G' = G E^-1 (a new ground origin and heading) gives the same limited parameters."""
    g = cam.ground_to_image.matrix
    e = _se2(angle, (tx, ty))
    g2 = g @ np.linalg.inv(e)
    m1 = ImageModel.from_ground_to_image(Homography(g), CENTER)
    m2 = ImageModel.from_ground_to_image(Homography(g2), CENTER)
    # ~1e-12 relative to the largest parameter (measured: 3e-15 over 2000 random draws)
    assert np.abs(m2.theta - m1.theta).max() < 1e-12 * np.abs(m1.theta).max()


def test_a_mirrored_ground_frame_flips_only_the_handedness() -> None:
    g = CAM.ground_to_image.matrix
    mirrored = ImageModel.from_ground_to_image(Homography(g @ np.diag([1.0, -1.0, 1.0])), CENTER)
    assert MODEL.handedness == -1 and mirrored.handedness == 1
    np.testing.assert_allclose(
        np.abs(mirrored.theta[[0, 2]]), np.abs(MODEL.theta[[0, 2]]), rtol=1e-12
    )
    assert np.all(mirrored.det_q(CENTER) > 0) and np.all(MODEL.det_q(CENTER) < 0)


@settings(max_examples=60, deadline=None)
@given(cameras(), image_points, arrays(np.float64, (8, 2), elements=st.floats(-300.0, 300.0)))
def test_ground_and_image_velocity_are_inverse(
    cam: PinholeCamera, pts: np.ndarray, vel: np.ndarray
) -> None:
    model = ImageModel.from_ground_to_image(cam.ground_to_image, CENTER)
    xi = model.ground_velocity(pts, vel)
    np.testing.assert_allclose(
        model.image_velocity(pts, xi), vel, atol=1e-9 * (1 + np.abs(vel).max())
    )
    # batching over points: equals the stacked single-point calls
    singles = np.array([model.ground_velocity(p, v) for p, v in zip(pts, vel, strict=True)])
    np.testing.assert_allclose(xi, singles, rtol=1e-15, atol=0)
    # speeds are frame-independent: the true Q gives the same |xi|
    xi_true = np.einsum(
        "...ij,...j->...i", ground_velocity_jacobian(cam.ground_to_image.inverse, pts), vel
    )
    np.testing.assert_allclose(
        np.linalg.norm(xi, axis=-1), np.linalg.norm(xi_true, axis=-1), rtol=1e-9, atol=1e-15
    )


@settings(max_examples=30, deadline=None)
@given(cameras())
def test_virtual_frame_is_a_rigid_motion_of_the_true_frame(cam: PinholeCamera) -> None:
    model = ImageModel.from_ground_to_image(cam.ground_to_image, CENTER)
    pts = np.array(
        [[100.0, 80.0], [1200.0, 90.0], [640.0, 700.0], [300.0, 500.0], [CENTER[0], CENTER[1]]]
    )
    w_true = cam.ground_to_image.inverse.apply(pts)
    w_virt = model.to_ground(pts)
    d_true = np.linalg.norm(w_true[:, None] - w_true[None], axis=-1)
    d_virt = np.linalg.norm(w_virt[:, None] - w_virt[None], axis=-1)
    np.testing.assert_allclose(d_virt, d_true, atol=1e-9)

    # orientation is preserved too (no reflection): signed triangle areas agree
    def area(w: np.ndarray) -> float:
        a, b = w[1] - w[0], w[2] - w[0]
        return float(a[0] * b[1] - a[1] * b[0])

    assert area(w_virt) == pytest.approx(area(w_true), rel=1e-9)
    np.testing.assert_allclose(model.to_image(w_virt), pts, atol=1e-7)


def test_det_q_sign_is_the_handedness() -> None:
    pts = np.array([[0.0, 0.0], [1279.0, 719.0], [640.0, 10.0]])
    assert MODEL.handedness == -1
    assert np.all(MODEL.det_q(pts) < 0)
    assert np.all(MODEL.depth_factor(pts) > 0) and np.all(MODEL.sees_ground(pts))
    # a camera whose image v points up (flip v) is right-handed
    flip = np.array([[1.0, 0.0, 0.0], [0.0, -1.0, H - 1.0], [0.0, 0.0, 1.0]])
    up = ImageModel.from_ground_to_image(Homography(flip @ CAM.ground_to_image.matrix), CENTER)
    assert up.handedness == 1 and np.all(up.det_q(pts) > 0)
    np.testing.assert_allclose(
        np.sqrt(np.abs(MODEL.det_q(CENTER))), MODEL.speed_scale(CENTER), rtol=1e-15
    )


def test_coefficients_are_theta_center_and_scale() -> None:
    model = ImageModel((0.9, -0.1, -1.2, 0.05, -0.02), (600.0, 350.0), 400.0)
    coeffs = model.coefficients
    assert coeffs == (0.9, -0.1, -1.2, 0.05, -0.02, 600.0, 350.0, 400.0)
    assert all(type(c) is float for c in coeffs)
    assert coeffs[:5] == tuple(model.theta) and coeffs[5:7] == tuple(model.center_px)


@pytest.mark.parametrize("which", ["image", "ground"])
def test_velocity_jacobians_match_finite_differences(which: str) -> None:
    g = CAM.ground_to_image
    rng = np.random.default_rng(3)
    if which == "image":
        w0 = g.inverse.apply(rng.uniform([50, 50], [1230, 670], size=(6, 2)))
        c0 = g.apply(w0)
        jac = image_velocity_jacobian(g, c0)
        fun, x0 = g.apply, w0
        h = 1e-5  # metres
    else:
        c0 = rng.uniform([50, 50], [1230, 670], size=(6, 2))
        jac = ground_velocity_jacobian(g.inverse, c0)
        fun, x0 = g.inverse.apply, c0
        h = 1e-2  # pixels
    fd = np.empty((6, 2, 2))
    for j in range(2):
        dx = np.zeros(2)
        dx[j] = h
        fd[:, :, j] = (
            -fun(x0 + 2 * dx) + 8 * fun(x0 + dx) - 8 * fun(x0 - dx) + fun(x0 - 2 * dx)
        ) / (12 * h)
    np.testing.assert_allclose(jac, fd, rtol=1e-7, atol=1e-7 * np.abs(jac).max())
    # the model's J agrees up to the gauge rotation: same singular values
    c = c0 if which == "ground" else g.apply(x0)
    np.testing.assert_allclose(
        np.linalg.svd(MODEL.j_matrix(c), compute_uv=False),
        np.linalg.svd(image_velocity_jacobian(g, c), compute_uv=False),
        rtol=1e-9,
    )


def test_jacobians_are_scale_free() -> None:
    g = CAM.ground_to_image
    c = np.array([[100.0, 200.0], [900.0, 600.0]])
    np.testing.assert_allclose(
        image_velocity_jacobian(Homography(-3.0 * g.matrix), c),
        image_velocity_jacobian(g, c),
        rtol=1e-12,
    )
    np.testing.assert_allclose(
        ground_velocity_jacobian(Homography(7.0 * g.inverse.matrix), c),
        ground_velocity_jacobian(g.inverse, c),
        rtol=1e-12,
    )


def test_normalised_theta_of_a_typical_camera_is_order_one() -> None:
    l11, l12, l22, p1, p2 = MODEL.theta
    assert 0.3 < l11 < 10 and 0.3 < abs(l22) < 10
    assert abs(l12) < 1 and 0.0 < math.hypot(p1, p2) < 1
    # in pixel units the same numbers would be tiny: the normalisation is what makes them O(1)
    pixel_model = ImageModel.from_ground_to_image(CAM.ground_to_image, CENTER, scale_px=1.0)
    assert pixel_model.theta[0] < 1e-2
    # ... while every physical quantity is the same
    c, v = np.array([300.0, 200.0]), np.array([20.0, -5.0])
    np.testing.assert_allclose(
        np.linalg.norm(pixel_model.ground_velocity(c, v)),
        np.linalg.norm(MODEL.ground_velocity(c, v)),
        rtol=1e-9,
    )


def test_straight_down_camera_has_no_vanishing_line() -> None:
    cam = PinholeCamera(W, H, 1000.0, 2.0, yaw_deg=33.0, roll_deg=-7.0)
    model = ImageModel.from_ground_to_image(cam.ground_to_image, CENTER)
    np.testing.assert_allclose(model.theta[3:], 0.0, atol=1e-12)
    # fronto-parallel: L is a scaled mirror, metres per normalised unit = 500 h / f
    np.testing.assert_allclose(model.theta[:3], [1.0, 0.0, -1.0], atol=1e-12)


def test_invalid_models_and_homographies() -> None:
    with pytest.raises(ConfigError):
        ImageModel(np.array([1.0, 0.0, -1.0, 0.0]), CENTER)
    with pytest.raises(ConfigError):
        ImageModel(np.array([1.0, 0.0, -1.0, np.nan, 0.0]), CENTER)
    with pytest.raises(ConfigError):
        ImageModel(np.array([-1.0, 0.0, -1.0, 0.0, 0.0]), CENTER)
    with pytest.raises(ConfigError):
        ImageModel(np.array([1.0, 0.0, 0.0, 0.0, 0.0]), CENTER)
    with pytest.raises(ConfigError):
        ImageModel(np.array([1.0, 0.0, -1.0, 0.0, 0.0]), CENTER, scale_px=0.0)
    with pytest.raises(CalibrationError):
        canonicalize(np.array([[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 1.0, 0.0]]))  # h33 = 0
    with pytest.raises(CalibrationError):
        canonicalize(np.eye(2))
