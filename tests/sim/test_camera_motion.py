"""The moving camera (sim.camera_motion) and the analytic moving-camera sensor (sim.vision_sensing).

Invariants: the camera at t = 0 is the reference camera; sway is a rotation about the fixed optical
centre (so every plane maps by the same homography and floor landmarks stabilise the marker plane
exactly); drift moves the centre at drift_mps and adds exactly the parallax d h / (Z - h); the DLT
registration of noise-free landmark corners maps every frame back to the reference image.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from pixelpath.geometry import PinholeCamera
from pixelpath.geometry.homography import apply_homography
from pixelpath.sim.camera_motion import CameraMotion, camera_world_to_image
from pixelpath.sim.vision_sensing import MovingAnalyticSensor, dlt_homography

CAM = PinholeCamera(1280, 720, 1000.0, 3.0, tilt_deg=20.0, yaw_deg=5.0, roll_deg=1.0)
SWAY = CameraMotion(CAM, sway_amplitude_deg=3.0, roll_amplitude_deg=1.0, period_s=8.0)
# five floor landmarks near the corners and the top of the image (as in the closed-loop tests)
LANDMARK_PX = np.array([[170, 150], [1110, 150], [1110, 610], [170, 610], [640, 110]], float)


def _corners_m(size_m: float = 0.12) -> np.ndarray:
    centers = CAM.ground_to_image.inverse.apply(LANDMARK_PX)
    square = 0.5 * size_m * np.array([[-1, 1], [1, 1], [1, -1], [-1, -1]], float)
    return centers[:, None, :] + square[None]


def _unit(m: np.ndarray) -> np.ndarray:
    m = m / np.linalg.norm(m)
    return m * np.sign(m.flat[np.argmax(np.abs(m))])


times = st.floats(-50.0, 200.0, allow_nan=False)


def test_the_camera_at_time_zero_is_the_reference_camera() -> None:
    np.testing.assert_allclose(SWAY.world_to_image(0.0), CAM.world_to_image, rtol=0, atol=1e-9)
    drifting = CameraMotion(CAM, sway_amplitude_deg=2.0, drift_mps=0.05, drift_heading_deg=30.0)
    np.testing.assert_allclose(drifting.world_to_image(0.0), CAM.world_to_image, atol=1e-9)
    np.testing.assert_array_equal(camera_world_to_image(CAM, None, 12.3), CAM.world_to_image)
    assert SWAY.reference_to_frame(0.0).approx_equal(SWAY.reference_to_frame(0.0).identity())


@settings(deadline=None)
@given(t=times)
def test_the_camera_is_a_pure_function_of_time(t: float) -> None:
    a = SWAY.world_to_image(t)
    SWAY.world_to_image(t + 1.0)  # no hidden state
    np.testing.assert_array_equal(a, SWAY.world_to_image(t))


@settings(deadline=None)
@given(t=times)
def test_sway_is_a_rotation_about_the_fixed_optical_centre(t: float) -> None:
    p = SWAY.world_to_image(t)
    r = np.linalg.inv(CAM.intrinsics) @ p[:, :3]
    np.testing.assert_allclose(r @ r.T, np.eye(3), atol=1e-12)
    assert np.linalg.det(r) == pytest.approx(1.0, abs=1e-12)
    # the optical centre is the null vector of P
    np.testing.assert_allclose(p @ np.append(CAM.center_m, 1.0), 0.0, atol=1e-9)
    # the rotation from the reference stays within the amplitudes (3° on two axes, 1° roll)
    angle = math.degrees(
        math.acos(np.clip((np.trace(CAM.camera_to_world_rotation().T @ r.T) - 1) / 2, -1, 1))
    )
    # (composing small rotations adds a second-order term, ~1e-4 relative here)
    assert angle <= 1.001 * math.hypot(3.0, 3.0, 1.0)
    # every plane maps from the reference to the frame by the same homography
    floor = SWAY.reference_to_frame(t, 0.0)
    marker = SWAY.reference_to_frame(t, 0.05)
    np.testing.assert_allclose(_unit(floor.matrix), _unit(marker.matrix), atol=1e-12)


def test_the_sway_reaches_its_amplitudes_and_moves_the_view() -> None:
    ts = np.linspace(0.0, 48.0, 4801)
    angles = np.array([SWAY.angles_rad(float(t)) for t in ts])
    np.testing.assert_allclose(np.degrees(np.abs(angles).max(axis=0)), [3.0, 3.0, 1.0], rtol=1e-3)
    # the image centre's floor point moves by tens of pixels in the reference image
    centre = np.array([639.5, 359.5])
    moved = [SWAY.reference_to_frame(float(t)).inverse.apply(centre) for t in ts[::50]]
    shift = np.linalg.norm(np.array(moved) - centre, axis=-1)
    assert 30.0 < shift.max() < 120.0


@settings(deadline=None)
@given(t=st.floats(0.0, 100.0), heading=st.floats(-180.0, 180.0))
def test_drift_moves_the_optical_centre_at_drift_mps(t: float, heading: float) -> None:
    m = CameraMotion(CAM, drift_mps=0.02, drift_heading_deg=heading)
    d = m.center_m(t) - CAM.center_m
    assert d[2] == 0.0
    assert np.linalg.norm(d) == pytest.approx(0.02 * t, abs=1e-12)
    if t > 1.0:
        diff = (math.degrees(math.atan2(d[1], d[0])) - heading + 180.0) % 360.0 - 180.0
        assert diff == pytest.approx(0.0, abs=1e-6)  # equal as directions (+-180 deg are one)


@settings(max_examples=50, deadline=None)
@given(
    seed=st.integers(0, 2**32 - 1),
    n=st.integers(4, 30),
)
def test_dlt_recovers_a_homography_from_exact_points(seed: int, n: int) -> None:
    rng = np.random.default_rng(seed)
    h = np.eye(3) + np.diag([0.2, 0.2, 0.0]) @ rng.normal(size=(3, 3))
    h[2, :2] = rng.normal(scale=1e-4, size=2)
    src = rng.uniform([0, 0], [1280, 720], size=(n, 2))
    dst = apply_homography(h, src)
    est = dlt_homography(src, dst)
    np.testing.assert_allclose(apply_homography(est, src), dst, atol=1e-6)
    np.testing.assert_allclose(_unit(est), _unit(h), atol=1e-8)


def _sensor(
    motion: CameraMotion | None, *, height_m: float, noise_px: float = 0.0, stabilize: bool = True
) -> MovingAnalyticSensor:
    return MovingAnalyticSensor(
        reference=CAM,
        motion=motion,
        tracked_height_m=height_m,
        landmark_corners_m=_corners_m(),
        noise_px=noise_px,
        dropout=0.0,
        stabilize=stabilize,
    )


poses = st.tuples(st.floats(-0.8, 0.8), st.floats(-0.3, 0.8), st.floats(-math.pi, math.pi))


@settings(max_examples=60, deadline=None)
@given(t=st.floats(0.0, 60.0), pose=poses, height=st.sampled_from([0.0, 0.05]))
def test_noise_free_stabilisation_maps_back_to_the_reference_exactly(
    t: float, pose: tuple[float, float, float], height: float
) -> None:
    """Pure sway: the floor landmarks register the marker plane too, to numerical precision."""
    sensor = _sensor(SWAY, height_m=height)
    truth = CAM.plane_to_image(height).apply(np.array(pose[:2]))
    meas = sensor.measure(t, np.array(pose), np.random.default_rng(0))
    np.testing.assert_allclose(meas, truth, atol=1e-6)
    # without stabilisation the measurement is where the point is in the swaying frame
    raw = _sensor(SWAY, height_m=height, stabilize=False).measure(
        t, np.array(pose), np.random.default_rng(0)
    )
    np.testing.assert_allclose(
        raw, SWAY.plane_to_image(t, height).apply(np.array(pose[:2])), atol=1e-9
    )


@settings(deadline=None)
@given(t=st.floats(5.0, 20.0), pose=poses)
def test_drift_adds_exactly_the_parallax_of_the_marker_height(
    t: float, pose: tuple[float, float, float]
) -> None:
    """Floor landmarks register the floor: a point M at height h lands where the ray from the
    optical centre C through M meets the floor, ``M + (M - C) h / (Z - h)``; the truth is that
    footprint for the reference centre C0, so a drift d = C - C0 moves it by ``d h / (Z - h)``."""
    h_m = 0.05
    motion = CameraMotion(CAM, sway_amplitude_deg=2.0, drift_mps=0.01, drift_heading_deg=40.0)
    sensor = _sensor(motion, height_m=h_m)
    m = np.array(pose[:2])
    meas = sensor.measure(t, np.array(pose), np.random.default_rng(0))
    k = h_m / (CAM.height_m - h_m)
    footprint = m + (m - motion.center_m(t)[:2]) * k
    np.testing.assert_allclose(meas, CAM.ground_to_image.apply(footprint), atol=1e-6)
    truth_footprint = m + (m - CAM.center_m[:2]) * k
    truth = CAM.plane_to_image(h_m).apply(m)
    np.testing.assert_allclose(CAM.ground_to_image.apply(truth_footprint), truth, atol=1e-9)
    d = motion.center_m(t)[:2] - CAM.center_m[:2]
    assert np.linalg.norm(footprint - truth_footprint) == pytest.approx(np.linalg.norm(d) * k)
    assert np.hypot(*(meas - truth)) > 1e-3  # the parallax is real, not numerical noise


def test_the_moving_sensor_gates_drops_and_needs_four_landmarks() -> None:
    pose = np.array([0.1, 0.2, 0.0])
    sensor = _sensor(SWAY, height_m=0.0, noise_px=0.5)
    truth = CAM.ground_to_image.apply(pose[:2])
    ok = sensor.measure(
        1.0, pose, np.random.default_rng(1), predicted_px=truth + np.array([10.0, 0.0])
    )
    assert np.hypot(*(ok - truth)) < 3.0
    gated = sensor.measure(
        1.0, pose, np.random.default_rng(1), predicted_px=truth + np.array([80.0, 0.0])
    )
    assert np.all(np.isnan(gated)) and sensor.stats.gated == 1
    # only three of the five landmarks in view: the frame cannot be registered
    off = _corners_m().copy()
    off[:2] += (
        CAM.ground_to_image.inverse.apply(np.array([-900.0, 360.0])) - off[:2].mean(axis=1)[:, None]
    )
    few = MovingAnalyticSensor(
        reference=CAM,
        motion=SWAY,
        tracked_height_m=0.0,
        landmark_corners_m=off,
        noise_px=0.0,
        dropout=0.0,
        stabilize=True,
    )
    assert np.all(np.isnan(few.measure(1.0, pose, np.random.default_rng(1))))
    assert few.stats.unstabilised == 1
    # the robot outside the frame
    far = CAM.ground_to_image.inverse.apply(np.array([-200.0, 300.0]))
    out = sensor.measure(1.0, np.array([*far, 0.0]), np.random.default_rng(1))
    assert np.all(np.isnan(out)) and sensor.stats.out_of_view == 1


def test_the_draws_do_not_depend_on_the_outcome() -> None:
    """A gated or unseen frame consumes the same random numbers as a good one, so one rejection
    does not reshuffle the noise of every later frame."""
    pose = np.array([0.1, 0.2, 0.0])
    a, b = np.random.default_rng(5), np.random.default_rng(5)
    s = _sensor(SWAY, height_m=0.0, noise_px=0.5)
    s.measure(2.0, pose, a)
    s.measure(2.0, pose, b, predicted_px=np.array([0.0, 0.0]))  # gated
    assert a.random() == b.random()
