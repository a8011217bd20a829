"""The excitation manoeuvre: limits, size, duration, and that it excites all five parameters."""

from __future__ import annotations

import numpy as np
import pytest

from pixelpath.calibration import (
    MotionTrack,
    calibrate_motion,
    excitation_manoeuvre,
    free_radius_m,
    speed_map_error,
)
from pixelpath.errors import ConfigError
from pixelpath.geometry.camera import PinholeCamera
from pixelpath.geometry.image_model import ImageModel

from ._sim import CENTER, HEIGHT, LIMITS, SIZE, WIDTH, Limits, excite, random_camera


@pytest.mark.parametrize("radius", [0.3, 0.9, 2.0])
@pytest.mark.parametrize("duration", [10.0, 30.0, 60.0])
@pytest.mark.parametrize(
    "limits",
    [LIMITS, Limits(max_speed_mps=0.2, max_turn_radps=3.0, max_accel_mps2=1.0)],
)
def test_respects_limits_and_space(radius: float, duration: float, limits: Limits) -> None:
    man = excitation_manoeuvre(free_radius_m=radius, duration_s=duration, **limits)
    dt = np.diff(man.t_s)
    assert np.allclose(dt, 1.0 / 30.0)
    assert man.max_radius_m <= radius
    assert man.max_radius_m >= 0.5 * radius or man.arc_radius_m < radius / 3.0
    assert np.all(man.speed_mps >= 0.0)
    assert np.max(man.speed_mps) <= limits["max_speed_mps"] + 1e-12
    assert np.max(np.abs(man.turn_radps)) <= limits["max_turn_radps"] + 1e-12
    assert np.max(np.abs(np.diff(man.speed_mps)) / dt) <= limits["max_accel_mps2"] * (1 + 1e-9)
    assert man.speed_mps[0] <= limits["max_accel_mps2"] / 30.0 + 1e-12  # starts from rest
    assert man.speed_mps[-1] == 0.0 and man.turn_radps[-1] == 0.0
    assert np.linalg.norm(man.pose_m[-1, :2]) < 1e-3  # back at the start
    assert man.petals >= 2
    # the requested duration (within a frame), unless two petals cannot be driven that fast at
    # the turn-rate limit: a petal is a 240 degree arc and two lines of a = rho / tan(30 deg)
    petal_time = (4.0 * np.pi / 3.0 + 2.0 / np.tan(np.pi / 6.0)) / limits["max_turn_radps"]
    expected = max(duration, 1.05 * 2.0 * petal_time)
    assert man.duration_s == pytest.approx(expected, abs=1.0 / 30.0)


def test_default_is_about_30_s_with_three_line_directions_and_arcs() -> None:
    man = excitation_manoeuvre(free_radius_m=1.0, **LIMITS)
    assert man.duration_s == pytest.approx(30.0, abs=1.0 / 30.0)
    assert man.petals >= 3
    straight = (man.speed_mps > 0.01) & (man.turn_radps == 0.0)
    heading = np.mod(man.pose_m[:-1, 2][straight[:-1]], np.pi)
    directions = np.unique(np.round(np.rad2deg(heading)) % 180)
    assert len(directions) >= 3
    assert np.any(man.turn_radps > 0.1)


def test_more_time_means_more_petals_and_both_turn_directions() -> None:
    short = excitation_manoeuvre(free_radius_m=1.0, duration_s=30.0, **LIMITS)
    long = excitation_manoeuvre(free_radius_m=1.0, duration_s=60.0, **LIMITS)
    assert long.petals > short.petals
    assert long.petals >= 4
    assert np.any(long.turn_radps > 0.1) and np.any(long.turn_radps < -0.1)


def test_stays_in_view_of_random_cameras() -> None:
    rng = np.random.default_rng(0)
    for _ in range(10):
        cam = random_camera(rng)
        d = excite(cam, rng)
        margin = 20.0  # free_radius_m keeps 30 px; allow for the zero-order-hold sampling
        assert np.all(d.true_px >= -0.5 + margin)
        assert np.all(d.true_px <= np.array([WIDTH, HEIGHT]) - 0.5 - margin)


@pytest.mark.parametrize("duration", [10.0, 20.0])
def test_short_manoeuvres_still_determine_all_parameters(duration: float) -> None:
    rng = np.random.default_rng(4)
    cam = random_camera(rng)
    d = excite(cam, rng, duration_s=duration, px_noise=0.5, speed_noise=0.01)
    cal = calibrate_motion(d.track, center_px=CENTER)
    assert speed_map_error(cal.model, d.model, SIZE).work_area < 0.02


def test_free_radius_from_scale_and_from_model() -> None:
    # 30 px margin: a centred start is 360 px from the top and bottom edges (pixel edges at -0.5)
    assert free_radius_m(SIZE, CENTER, metres_per_px=0.003) == pytest.approx(0.003 * 330.0)
    assert free_radius_m(SIZE, [100.0, 360.0], metres_per_px=0.003) == pytest.approx(
        0.003 * (100.5 - 30.0)
    )
    assert free_radius_m(SIZE, [10.0, 360.0], metres_per_px=0.003) == 0.0
    # a fronto-parallel model gives the same as its metres per pixel
    s = 0.003 * 500.0
    fronto = ImageModel(np.array([s, 0.0, -s, 0.0, 0.0]), CENTER)
    assert free_radius_m(SIZE, CENTER, model=fronto) == pytest.approx(0.003 * 330.0)
    # a tilted camera: the near (bottom) side limits it, less than the far side would
    cam = PinholeCamera(WIDTH, HEIGHT, 1000.0, 3.0, tilt_deg=35.0)
    model = ImageModel.from_ground_to_image(cam.ground_to_image, CENTER)
    r = free_radius_m(SIZE, CENTER, model=model)
    bottom = model.to_ground([CENTER[0], HEIGHT - 0.5 - 30.0])
    assert r == pytest.approx(float(np.linalg.norm(bottom - model.to_ground(CENTER))), rel=1e-9)


def test_rejects_bad_arguments() -> None:
    with pytest.raises(ConfigError, match="free_radius_m must be > 0"):
        excitation_manoeuvre(free_radius_m=0.0, **LIMITS)
    with pytest.raises(ConfigError, match="max_turn_radps"):
        excitation_manoeuvre(
            free_radius_m=1.0, max_speed_mps=0.3, max_turn_radps=-1.0, max_accel_mps2=0.5
        )
    with pytest.raises(ConfigError, match="petals"):
        excitation_manoeuvre(free_radius_m=1.0, petals=1, **LIMITS)
    with pytest.raises(ConfigError, match="exactly one"):
        free_radius_m(SIZE, CENTER)


def test_explicit_petal_count() -> None:
    man = excitation_manoeuvre(free_radius_m=1.0, petals=6, duration_s=40.0, **LIMITS)
    assert man.petals == 6
    # three left and three right arcs: the heading ends where it started
    assert man.pose_m[-1, 2] == pytest.approx(0.0, abs=1e-9)
    track = MotionTrack(man.t_s, np.zeros((man.t_s.size, 2)), man.speed_mps, man.turn_radps)
    assert track.duration_s == pytest.approx(man.duration_s)
