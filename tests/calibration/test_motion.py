"""Motion calibration (docs/math.md §7): exactness, accuracy under noise, the mirror bit, refusals."""

from __future__ import annotations

import numpy as np
import pytest

from pixelpath.calibration import (
    MotionTrack,
    calibrate_motion,
    dead_reckon,
    predicted_speed_map_error,
    speed_map_error,
)
from pixelpath.calibration.result import speed_map_log_gradient
from pixelpath.errors import CalibrationError, ConfigError
from pixelpath.geometry.camera import PinholeCamera
from pixelpath.sim.dynamics import integrate_commands

from ._sim import (
    CENTER,
    HEIGHT,
    SIZE,
    WIDTH,
    drive,
    excite,
    mirrored,
    piecewise,
    random_camera,
    rel_error,
)

TILTED = PinholeCamera(WIDTH, HEIGHT, 1000.0, 3.0, tilt_deg=30.0, yaw_deg=20.0, roll_deg=5.0)


# --------------------------------------------------------------------------- exactness
@pytest.mark.parametrize("seed", [0, 1, 2])
@pytest.mark.parametrize("initial", ["auto", "fronto", "linear"])
def test_noise_free_excitation_recovers_theta(seed: int, initial: str) -> None:
    rng = np.random.default_rng(seed)
    cam = random_camera(rng)
    d = excite(cam, rng)
    cal = calibrate_motion(d.track, center_px=CENTER, initial=initial)  # type: ignore[arg-type]
    assert rel_error(cal.theta, d.model.theta) <= 1e-6
    assert np.allclose(cal.theta, d.model.theta, rtol=1e-6, atol=1e-9)
    assert cal.mirror_source == "turns"
    assert cal.method == "motion"
    assert cal.residual_rms < 1e-9
    assert cal.samples == len(d.track) == cal.valid_samples
    assert cal.duration_s == pytest.approx(d.track.duration_s)
    # the virtual-frame representative is N S^-1 of the estimate
    assert np.allclose(cal.image_to_ground, cal.model.image_to_ground.matrix)


def test_noise_free_with_jittered_timestamps_and_gaps() -> None:
    rng = np.random.default_rng(7)
    cam = random_camera(rng)
    t, v, w = piecewise(
        [(0.3, 0.0, 3.0), (0.3, 0.6, 4.0), (0.25, 0.0, 3.0), (0.3, -0.5, 5.0), (0.3, 0.0, 3.0)]
    )
    t = t + rng.uniform(-0.008, 0.008, t.size) * (np.arange(t.size) > 0)
    d = drive(cam.ground_to_image, v, w, t, rng, heading_rad=0.4)
    pos = np.array(d.track.position_px)
    pos[rng.choice(t.size, t.size // 5, replace=False)] = np.nan  # 20 % missed detections
    pos[200:240] = np.nan  # and a gap
    track = MotionTrack(t, pos, v, w)
    cal = calibrate_motion(track, center_px=CENTER)
    assert np.allclose(cal.theta, d.model.theta, rtol=1e-6, atol=1e-9)
    assert cal.valid_samples == int(np.isfinite(pos[:, 0]).sum())


def test_dead_reckon_is_the_exact_unicycle() -> None:
    t, v, w = piecewise([(0.3, 0.0, 1.0), (0.2, 0.8, 2.0), (-0.1, -0.3, 1.0)])
    t = t * (1.0 + 0.1 * np.sin(np.arange(t.size)))  # non-uniform steps, still increasing
    t = np.cumsum(np.concatenate([[0.0], np.abs(np.diff(t)) + 1e-3]))
    track = MotionTrack(t, np.zeros((t.size, 2)), v, w)
    expected = integrate_commands(np.zeros(3), v[:-1], w[:-1], np.diff(t))
    assert np.allclose(dead_reckon(track), expected, atol=1e-12)


# --------------------------------------------------------------------------- accuracy under noise
@pytest.mark.slow
def test_speed_map_error_median_over_20_cameras() -> None:
    """0.5 px detection noise and 1 % speed noise, 30 s excitation: median error <= 2 %."""
    rng = np.random.default_rng(2024)
    true_err, ratio, mahal = [], [], []
    for _ in range(20):
        cam = random_camera(rng)
        d = excite(cam, rng, px_noise=0.5, speed_noise=0.01)
        cal = calibrate_motion(d.track, center_px=CENTER)
        assert np.sign(cal.theta[2]) == np.sign(d.model.theta[2])
        err = speed_map_error(cal.model, d.model, SIZE)
        true_err.append(err.work_area)
        ratio.append(err.work_area / cal.speed_map_error.work_area)
        diff = cal.theta - d.model.theta
        mahal.append(float(diff @ np.linalg.solve(cal.covariance, diff)))
    assert np.median(true_err) <= 0.02
    assert np.max(true_err) <= 0.05
    # predicted 1-sigma error vs the true maximum error over the grid: same ballpark
    assert 0.4 <= np.median(ratio) <= 3.0
    # the covariance itself: (d theta)^T C^-1 (d theta) ~ chi2(5), median 4.35
    assert 1.5 <= np.median(mahal) <= 12.0


def test_predicted_error_scales_with_noise() -> None:
    """Same camera and manoeuvre: 4x the detection noise predicts and gives more error."""
    cam = TILTED
    low = excite(cam, np.random.default_rng(3), px_noise=0.25, speed_noise=0.0)
    high = excite(cam, np.random.default_rng(3), px_noise=1.0, speed_noise=0.0)
    cal_low = calibrate_motion(low.track, center_px=CENTER)
    cal_high = calibrate_motion(high.track, center_px=CENTER)
    ratio = cal_high.speed_map_error.work_area / cal_low.speed_map_error.work_area
    assert 3.0 <= ratio <= 5.5  # first order: 4x
    assert cal_high.residual_rms > 2.0 * cal_low.residual_rms


def test_outlier_detections_are_handled_by_the_robust_loss() -> None:
    rng = np.random.default_rng(11)
    cam = random_camera(rng)
    d = excite(cam, rng, px_noise=0.5, speed_noise=0.01)
    clean = speed_map_error(calibrate_motion(d.track, center_px=CENTER).model, d.model, SIZE)
    pos = np.array(d.track.position_px)
    rows = rng.choice(len(d.track), 20, replace=False)
    angle = rng.uniform(0.0, 2.0 * np.pi, rows.size)
    pos[rows] += 30.0 * np.stack([np.cos(angle), np.sin(angle)], axis=-1)
    bad = MotionTrack(d.track.t_s, pos, d.track.speed_mps, d.track.turn_radps)
    robust = speed_map_error(calibrate_motion(bad, center_px=CENTER).model, d.model, SIZE)
    plain = speed_map_error(
        calibrate_motion(bad, center_px=CENTER, loss="linear", max_predicted_error=1.0).model,
        d.model,
        SIZE,
    )
    assert robust.work_area <= 0.01
    assert robust.work_area <= clean.work_area + 0.005
    assert plain.work_area > 2.0 * robust.work_area  # without the robust loss the jumps hurt


# --------------------------------------------------------------------------- the mirror bit
def test_mirror_sign_from_turns_for_a_mirrored_video() -> None:
    rng = np.random.default_rng(5)
    g2i = mirrored(TILTED.ground_to_image)
    t, v, w = piecewise([(0.3, 0.0, 3.0), (0.3, 0.7, 4.0), (0.3, 0.0, 3.0), (0.3, -0.6, 4.0)])
    d = drive(g2i, v, w, t, rng, px_noise=0.3)
    assert d.model.theta[2] > 0  # a mirrored image has l22 > 0
    cal = calibrate_motion(d.track, center_px=CENTER, turn_sign_source="turns")
    assert cal.theta[2] > 0
    assert cal.mirror_source == "turns"
    assert rel_error(cal.theta, d.model.theta) < 0.02
    # "auto" sees the turns disagree with the downward-camera convention and refuses
    with pytest.raises(CalibrationError, match="mirrored"):
        calibrate_motion(d.track, center_px=CENTER)
    # the convention alone gets it wrong, with the same distances
    conv = calibrate_motion(d.track, center_px=CENTER, turn_sign_source="convention")
    assert conv.theta[2] < 0
    assert np.allclose(np.abs(conv.theta), np.abs(cal.theta))


def test_clockwise_turn_convention_is_caught() -> None:
    rng = np.random.default_rng(6)
    d = excite(TILTED, rng, px_noise=0.5)
    flipped = MotionTrack(d.track.t_s, d.track.position_px, d.track.speed_mps, -d.track.turn_radps)
    with pytest.raises(CalibrationError, match="clockwise"):
        calibrate_motion(flipped, center_px=CENTER)
    assert calibrate_motion(d.track, center_px=CENTER).theta[2] < 0


def test_mirror_sign_from_convention_without_turns_while_moving() -> None:
    """A triangle with slow in-place turns: three directions (rank 5) but no turning while moving."""
    rng = np.random.default_rng(8)
    turn = (0.0, 2.0 * np.pi / 3.0 / 4.0, 4.0)  # 120 degrees in 4 s, standing still
    t, v, w = piecewise([(0.3, 0.0, 4.0), turn, (0.3, 0.0, 4.0), turn, (0.3, 0.0, 4.0)])
    d = drive(TILTED.ground_to_image, v, w, t, rng, heading_rad=1.0)
    cal = calibrate_motion(d.track, center_px=CENTER)
    assert cal.mirror_source == "convention"
    assert np.allclose(cal.theta, d.model.theta, rtol=1e-6, atol=1e-9)
    with pytest.raises(CalibrationError, match="mirror sign"):
        calibrate_motion(d.track, center_px=CENTER, turn_sign_source="turns")


# --------------------------------------------------------------------------- refusals
def _refused(track: MotionTrack, match: str) -> None:
    with pytest.raises(CalibrationError, match=match):
        calibrate_motion(track, center_px=CENTER)


def test_refuses_one_straight_line() -> None:
    t, v, w = piecewise([(0.3, 0.0, 10.0)])
    d = drive(TILTED.ground_to_image, v, w, t, np.random.default_rng(0), px_noise=0.5)
    _refused(d.track, "one straight line")
    # back and forth on the same line too
    t, v, w = piecewise([(0.3, 0.0, 4.0), (-0.3, 0.0, 4.0), (0.3, 0.0, 4.0)])
    d = drive(TILTED.ground_to_image, v, w, t, np.random.default_rng(0), px_noise=0.5)
    _refused(d.track, "one straight line")


def test_refuses_parallel_lines() -> None:
    """Two parallel legs; the sideways connection was not detected."""
    quarter = (0.0, np.pi / 2.0, 1.0)
    t, v, w = piecewise([(0.3, 0.0, 5.0), quarter, (0.3, 0.0, 2.0), quarter, (0.3, 0.0, 5.0)])
    d = drive(TILTED.ground_to_image, v, w, t, np.random.default_rng(1), px_noise=0.5)
    pos = np.array(d.track.position_px)
    pos[150:240] = np.nan
    _refused(MotionTrack(t, pos, v, w), "parallel lines")


def test_refuses_two_directions_without_pairs_across_the_turns() -> None:
    """A square with slow in-place turns: 4 of 5 parameters (docs/math.md §7); the rank check says so."""
    slow = (0.0, np.pi / 2.0 / 3.0, 3.0)
    t, v, w = piecewise([(0.3, 0.0, 3.0), slow, (0.3, 0.0, 3.0), slow, (0.3, 0.0, 3.0)])
    d = drive(TILTED.ground_to_image, v, w, t, np.random.default_rng(2), px_noise=0.5)
    _refused(d.track, "only 4 of the 5")


def test_refuses_too_short() -> None:
    t, v, w = piecewise([(0.3, 0.6, 3.0)])
    d = drive(TILTED.ground_to_image, v, w, t, np.random.default_rng(3))
    _refused(d.track, "too short")


def test_refuses_barely_moving() -> None:
    t, v, w = piecewise([(0.002, 0.3, 20.0)])
    d = drive(TILTED.ground_to_image, v, w, t, np.random.default_rng(4), px_noise=0.5)
    _refused(d.track, "barely moved")
    # commanded speeds of zero while something moves in the image
    t, v, w = piecewise([(0.3, 0.5, 20.0)])
    d = drive(TILTED.ground_to_image, v, w, t, np.random.default_rng(4))
    _refused(MotionTrack(t, d.track.position_px, 0.0 * v, w), "barely moved")


def test_refuses_missing_detections() -> None:
    t, v, w = piecewise([(0.3, 0.5, 20.0)])
    nan = np.full((t.size, 2), np.nan)
    _refused(MotionTrack(t, nan, v, w), "no detections")
    some = nan.copy()
    some[::40] = 600.0  # 16 detections
    _refused(MotionTrack(t, some, v, w), "too few detections")


def test_refuses_poorly_determined_result() -> None:
    """A short gentle arc passes the structural checks; its predicted error is too large."""
    t, v, w = piecewise([(0.3, 0.05, 6.0)])
    d = drive(TILTED.ground_to_image, v, w, t, np.random.default_rng(9), px_noise=1.0)
    with pytest.raises(CalibrationError, match="predicted speed-map error"):
        calibrate_motion(d.track, center_px=CENTER, turn_sign_source="convention")


# --------------------------------------------------------------------------- inputs
def test_motion_track_validates_its_arrays() -> None:
    t = np.arange(5.0)
    z = np.zeros(5)
    p = np.zeros((5, 2))
    with pytest.raises(ConfigError, match="position_px must have shape"):
        MotionTrack(t, np.zeros((4, 2)), z, z)
    with pytest.raises(ConfigError, match="increase strictly"):
        MotionTrack(np.array([0.0, 1.0, 1.0, 2.0, 3.0]), p, z, z)
    half = p.copy()
    half[2, 0] = np.nan
    with pytest.raises(ConfigError, match="one NaN coordinate"):
        MotionTrack(t, half, z, z)
    with pytest.raises(ConfigError, match=r"speed_mps\[3\]"):
        MotionTrack(t, p, np.array([0.0, 0.0, 0.0, np.nan, 0.0]), z)
    track = MotionTrack(t, p, z, z)
    assert not track.t_s.flags.writeable
    with pytest.raises(ConfigError, match="loss must be one of"):
        calibrate_motion(track, center_px=CENTER, loss="l2")  # type: ignore[arg-type]
    with pytest.raises(ConfigError, match="center_px"):
        calibrate_motion(track, center_px=[1.0])


# --------------------------------------------------------------------------- the uncertainty map
def test_speed_map_log_gradient_matches_finite_differences() -> None:
    rng = np.random.default_rng(0)
    theta = np.array([2.9, 0.26, -2.8, -0.25, -0.21])
    c = rng.uniform(-0.8, 0.8, (20, 2))
    u = rng.standard_normal((20, 2))
    _, grad = speed_map_log_gradient(theta, c, u)
    for i in range(5):
        step = np.zeros(5)
        step[i] = 1e-6
        plus, _ = speed_map_log_gradient(theta + step, c, u)
        minus, _ = speed_map_log_gradient(theta - step, c, u)
        assert np.allclose(grad[:, i], (plus - minus) / 2e-6, rtol=1e-6, atol=1e-8)


def test_predicted_error_is_zero_without_covariance_and_grows_with_it() -> None:
    d = excite(TILTED, np.random.default_rng(0))
    cov = np.diag([1e-6, 1e-6, 1e-6, 1e-6, 1e-6])
    small = predicted_speed_map_error(d.model, cov, SIZE)
    big = predicted_speed_map_error(d.model, 4.0 * cov, SIZE)
    assert predicted_speed_map_error(d.model, 0.0 * cov, SIZE).full_image == 0.0
    assert big.work_area == pytest.approx(2.0 * small.work_area)
    assert small.full_image >= small.work_area > 0


# --------------------------------------------------------------------------- plausibility (issue 9)
def _scaled(
    track: MotionTrack, *, time: float = 1.0, speed: float = 1.0, turn: float = 1.0
) -> MotionTrack:
    return MotionTrack(
        track.t_s * time, track.position_px, track.speed_mps * speed, track.turn_radps * turn
    )


@pytest.fixture(scope="module")
def good_drive() -> MotionTrack:
    return excite(TILTED, np.random.default_rng(21), px_noise=0.5, speed_noise=0.02).track


def test_consistent_data_passes_the_plausibility_checks(good_drive: MotionTrack) -> None:
    from pixelpath.calibration.motion import _turn_consistency

    cal = calibrate_motion(good_drive, center_px=CENTER)
    slope, total = _turn_consistency(good_drive, dead_reckon(good_drive), cal.theta, CENTER, 500.0)
    assert abs(slope - 1.0) < 0.05 and total > 10.0


@pytest.mark.parametrize(
    ("change", "message"),
    [
        # issue 9: t_s times 1e6 gave l11 = 3276 (true ~1.6) with a predicted error of 8 %
        ({"time": 1e6}, "implausible time stamps.*t_s must be in seconds"),
        ({"time": 1000.0}, "implausible time stamps"),  # milliseconds
        ({"time": 3.0}, r"turns 0\.3[34] rad per radian of commanded turning"),
        ({"time": 1.5}, r"turns 0\.6[67] rad per radian"),
        ({"turn": 180.0 / np.pi}, "turn_radps in rad/s"),  # degrees per second
        ({"speed": 100.0}, "speed_mps.*must be in m/s"),  # cm/s
        ({"speed": 30.0}, "implausible scale"),
    ],
)
def test_implausible_data_is_refused_with_what_is_wrong(
    good_drive: MotionTrack, change: dict[str, float], message: str
) -> None:
    with pytest.raises(CalibrationError, match=message):
        calibrate_motion(_scaled(good_drive, **change), center_px=CENTER, max_predicted_error=10.0)


def test_scaled_commands_are_caught_even_when_the_predicted_error_is_small(
    good_drive: MotionTrack,
) -> None:
    """Before the checks, t_s x 3 calibrated with a predicted error of a few percent (and a scale
    wrong by 3x); the turning the image shows exposes it."""
    from pixelpath.calibration.motion import _turn_consistency

    bad = _scaled(good_drive, time=3.0)
    cal = calibrate_motion(good_drive, center_px=CENTER)
    slope, _ = _turn_consistency(bad, dead_reckon(bad), cal.theta, CENTER, 500.0)
    assert slope == pytest.approx(1.0 / 3.0, rel=0.05)


def test_turn_rates_beyond_any_robot_are_refused(good_drive: MotionTrack) -> None:
    turns = np.array(good_drive.turn_radps)
    turns[5] = 500.0
    bad = MotionTrack(good_drive.t_s, good_drive.position_px, good_drive.speed_mps, turns)
    with pytest.raises(CalibrationError, match=r"turn_radps\[5\] = 500.*must be in rad/s"):
        calibrate_motion(bad, center_px=CENTER)
