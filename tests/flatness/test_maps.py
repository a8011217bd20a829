"""Flat maps of the unicycle in the image (docs/math.md §2–3), checked against a simulated unicycle."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from pixelpath.flatness import (
    controls_to_flat_input,
    decoupling_matrix,
    drift,
    flat_input_to_controls,
    flat_to_controls,
    flat_to_pose,
    pose_to_flat,
)
from pixelpath.geometry import ImageModel, PinholeCamera

W, H = 1280, 720
CENTER = ((W - 1) / 2.0, (H - 1) / 2.0)

# ----------------------------------------------------------------------------- the test unicycle
# nu = 0.3 + 0.1 sin t, omega = 0.5 cos 0.7 t, so phi = phi0 + (0.5 / 0.7) sin 0.7 t exactly and the
# position is a quadrature, done with 8-point Gauss-Legendre on every 10 ms step (error ~1e-16 m).
STEP = 0.01
N_STEPS = 600
_GL_X, _GL_W = np.polynomial.legendre.leggauss(8)


def _nu(t: np.ndarray) -> np.ndarray:
    return 0.3 + 0.1 * np.sin(t)


def _nu_dot(t: np.ndarray) -> np.ndarray:
    return 0.1 * np.cos(t)


def _omega(t: np.ndarray) -> np.ndarray:
    return 0.5 * np.cos(0.7 * t)


def _phi(t: np.ndarray, phi0: float) -> np.ndarray:
    return phi0 + (0.5 / 0.7) * np.sin(0.7 * t)


def unicycle(phi0: float, sign: float = 1.0) -> tuple[np.ndarray, np.ndarray]:
    """Times (K,) and true poses (K, 3) on the grid ``k * STEP``; ``sign=-1`` drives backwards."""
    t = np.arange(N_STEPS + 1) * STEP
    nodes = t[:-1, None] + 0.5 * STEP * (_GL_X[None, :] + 1.0)
    ph = _phi(nodes, phi0)
    v = sign * _nu(nodes)
    dx = 0.5 * STEP * (v * np.cos(ph)) @ _GL_W
    dy = 0.5 * STEP * (v * np.sin(ph)) @ _GL_W
    x = np.concatenate([[0.0], np.cumsum(dx)])
    y = np.concatenate([[0.0], np.cumsum(dy)])
    return t, np.stack([x, y, _phi(t, phi0)], axis=-1)


def finite_differences(c: np.ndarray) -> tuple[slice, np.ndarray, np.ndarray]:
    """5-point first and second derivatives at the interior samples (index slice, c_dot, c_ddot)."""
    h = STEP
    cm2, cm1, c0, cp1, cp2 = c[:-4], c[1:-3], c[2:-2], c[3:-1], c[4:]
    cd = (-cp2 + 8 * cp1 - 8 * cm1 + cm2) / (12 * h)
    cdd = (-cp2 + 16 * cp1 - 30 * c0 + 16 * cm1 - cm2) / (12 * h * h)
    return slice(2, -2), cd, cdd


@st.composite
def cameras(draw: st.DrawFn) -> PinholeCamera:
    return PinholeCamera(
        W,
        H,
        focal_px=draw(st.floats(700.0, 1400.0)),
        height_m=draw(st.floats(2.5, 5.0)),
        tilt_deg=draw(st.floats(0.0, 45.0)),
        yaw_deg=draw(st.floats(-180.0, 180.0)),
        roll_deg=draw(st.floats(-180.0, 180.0)),
    )


def _wrap(a: np.ndarray) -> np.ndarray:
    return (a + np.pi) % (2 * np.pi) - np.pi


@settings(max_examples=12, deadline=None)
@given(cameras(), st.floats(-math.pi, math.pi), st.sampled_from([1.0, -1.0]))
def test_flat_maps_recover_the_simulated_unicycle(
    cam: PinholeCamera, phi0: float, sign: float
) -> None:
    t, pose = unicycle(phi0, sign)
    g = cam.ground_to_image
    model = ImageModel.from_ground_to_image(g, CENTER)
    c = g.apply(pose[:, :2])
    idx, cd, cdd = finite_differences(c)
    c0, tt, truth = c[idx], t[idx], pose[idx]

    # f4, f5 and nu_dot (measured errors ~1e-10 over 20 random cameras; the brief asks ~1e-6)
    speed, turn, accel = flat_to_controls(model, c0, cd, cdd, direction=sign)
    np.testing.assert_allclose(speed, sign * _nu(tt), rtol=0, atol=1e-8)
    np.testing.assert_allclose(turn, _omega(tt), rtol=0, atol=1e-8)
    np.testing.assert_allclose(accel, sign * _nu_dot(tt), rtol=0, atol=1e-8)

    # f3: heading in the virtual frame = true heading + one gauge rotation for all samples
    flat_pose = flat_to_pose(model, c0, cd, direction=sign)
    offset = _wrap(flat_pose[:, 2] - truth[:, 2])
    np.testing.assert_allclose(_wrap(offset - offset[0]), 0.0, atol=1e-8)
    # f1, f2: positions differ by the rigid motion with that same rotation
    a = offset[0]
    rot = np.array([[math.cos(a), -math.sin(a)], [math.sin(a), math.cos(a)]])
    moved = truth[:, :2] @ rot.T
    shift = flat_pose[:, :2] - moved
    np.testing.assert_allclose(shift, np.broadcast_to(shift[0], shift.shape), atol=1e-8)

    # the forward map reproduces the image acceleration from the true controls
    cdd_model = controls_to_flat_input(
        model, c0, cd, sign * _nu(tt), sign * _nu_dot(tt), _omega(tt)
    )
    np.testing.assert_allclose(cdd_model, cdd, rtol=0, atol=1e-8 * (1 + np.abs(cdd).max()))
    # and pose_to_flat, fed the virtual-frame pose, gives back position, velocity and acceleration
    pc, pcd, pcdd = pose_to_flat(model, flat_pose, sign * _nu(tt), _omega(tt), sign * _nu_dot(tt))
    np.testing.assert_allclose(pc, c0, atol=1e-8)
    np.testing.assert_allclose(pcd, cd, atol=1e-7)
    np.testing.assert_allclose(pcdd, cdd, atol=1e-6 * (1 + np.abs(cdd).max()))


@st.composite
def flat_states(draw: st.DrawFn) -> tuple[ImageModel, np.ndarray, np.ndarray, float, float, float]:
    cam = draw(cameras())
    model = ImageModel.from_ground_to_image(cam.ground_to_image, CENTER)
    c = np.array([draw(st.floats(0.0, W - 1.0)), draw(st.floats(0.0, H - 1.0))])
    phi = draw(st.floats(-math.pi, math.pi))
    nu = draw(st.floats(0.05, 1.0))
    cd = model.image_velocity(c, nu * np.array([math.cos(phi), math.sin(phi)]))
    return model, c, cd, nu, draw(st.floats(-2.0, 2.0)), draw(st.floats(-3.0, 3.0))


@settings(max_examples=80, deadline=None)
@given(flat_states())
def test_flat_input_and_controls_are_inverse(
    state: tuple[ImageModel, np.ndarray, np.ndarray, float, float, float],
) -> None:
    model, c, cd, nu, nu_dot, omega = state
    cdd = controls_to_flat_input(model, c, cd, nu, nu_dot, omega)
    accel, turn = flat_input_to_controls(model, c, cd, nu, cdd)
    assert accel == pytest.approx(nu_dot, abs=1e-9 * (1 + abs(nu_dot)))
    assert turn == pytest.approx(omega, abs=1e-9 * (1 + abs(omega)))
    # flat_to_controls agrees (it reads nu off the image velocity)
    s, w, a = flat_to_controls(model, c, cd, cdd)
    assert s == pytest.approx(nu, rel=1e-12)
    assert w == pytest.approx(omega, abs=1e-9 * (1 + abs(omega)))
    assert a == pytest.approx(nu_dot, abs=1e-9 * (1 + abs(nu_dot)))
    # the decoupling matrix and the drift make up the same map, and det T = nu det J
    t_mat = decoupling_matrix(model, c, cd, nu)
    np.testing.assert_allclose(
        t_mat @ [nu_dot, omega] + drift(model, c, cd), cdd, rtol=1e-10, atol=1e-9
    )
    j = model.j_matrix(c)
    assert np.linalg.det(t_mat) == pytest.approx(nu * np.linalg.det(j), rel=1e-9)
    assert np.linalg.det(t_mat) == pytest.approx(nu / model.det_q(c), rel=1e-9)


def test_affine_camera_has_no_drift() -> None:
    rng = np.random.default_rng(5)
    c = rng.uniform([0, 0], [W - 1, H - 1], size=(20, 2))
    cd = rng.normal(0.0, 100.0, size=(20, 2))
    # a pinhole straight down (any yaw and roll) has p = 0 up to rounding
    cam = PinholeCamera(W, H, 1000.0, 3.0, yaw_deg=40.0, roll_deg=-12.0)
    model = ImageModel.from_ground_to_image(cam.ground_to_image, CENTER)
    assert np.abs(drift(model, c, cd)).max() < 1e-12 * np.abs(cd).max()
    # an exactly affine model: exactly zero, and the acceleration map is linear in the inputs
    affine = ImageModel(np.array([1.2, 0.1, -0.9, 0.0, 0.0]), CENTER)
    np.testing.assert_array_equal(drift(affine, c, cd), 0.0)
    tilted = ImageModel.from_ground_to_image(
        PinholeCamera(W, H, 1000.0, 3.0, 30.0).ground_to_image, CENTER
    )
    assert np.abs(drift(tilted, c, cd)).max() > 1e-3 * np.abs(cd).max()  # the check can fail


def test_min_speed_floor_is_used_in_the_divisions() -> None:
    model = ImageModel.from_ground_to_image(
        PinholeCamera(W, H, 1000.0, 3.0, 25.0).ground_to_image, CENTER
    )
    c = np.array([500.0, 300.0])
    cd = np.array([3.0, -1.0])
    vf = np.array([20.0, 15.0])
    floor = flat_input_to_controls(model, c, cd, 0.02, vf, min_speed_mps=0.02)
    for slow in (0.0, 1e-6, 0.001, 0.0199):
        got = flat_input_to_controls(model, c, cd, slow, vf, min_speed_mps=0.02)
        assert np.all(np.isfinite(got))
        np.testing.assert_allclose(got, floor, rtol=1e-15)
    backwards = flat_input_to_controls(model, c, cd, -0.001, vf, min_speed_mps=0.02)
    np.testing.assert_allclose(
        backwards, flat_input_to_controls(model, c, cd, -0.02, vf), rtol=1e-15
    )
    # above the floor the floor does nothing
    fast = flat_input_to_controls(model, c, cd, 0.3, vf, min_speed_mps=0.02)
    np.testing.assert_allclose(fast, flat_input_to_controls(model, c, cd, 0.3, vf), rtol=0)
    assert not np.allclose(fast, floor)


def test_batched_maps_equal_single_calls() -> None:
    cam = PinholeCamera(W, H, 1000.0, 3.0, 30.0, 20.0, 5.0)
    model = ImageModel.from_ground_to_image(cam.ground_to_image, CENTER)
    rng = np.random.default_rng(11)
    c = rng.uniform([0, 0], [W - 1, H - 1], size=(3, 4, 2))
    cd = rng.normal(0, 50, size=(3, 4, 2))
    vf = rng.normal(0, 20, size=(3, 4, 2))
    nu = rng.uniform(0.05, 0.5, size=(3, 4))
    a, w = flat_input_to_controls(model, c, cd, nu, vf, min_speed_mps=0.02)
    assert a.shape == w.shape == (3, 4)
    for i in range(3):
        for j in range(4):
            ai, wi = flat_input_to_controls(
                model, c[i, j], cd[i, j], nu[i, j], vf[i, j], min_speed_mps=0.02
            )
            assert a[i, j] == pytest.approx(float(ai), rel=1e-13, abs=1e-15)
            assert w[i, j] == pytest.approx(float(wi), rel=1e-13, abs=1e-15)
    back = controls_to_flat_input(model, c, cd, nu, a, w)
    assert back.shape == (3, 4, 2)
    t_mat = decoupling_matrix(model, c, cd, nu)
    assert t_mat.shape == (3, 4, 2, 2)
