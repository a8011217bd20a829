"""The speed profile under the limits: never above a limit, the cruise where nothing binds, the
follower's hook (one robot, batched, frame) and the closed loop at the limit on the zig-zag."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from pixelpath.control import RobotLimits
from pixelpath.errors import ConfigError
from pixelpath.flatness.maps import flat_to_controls
from pixelpath.geometry import ImageModel, PinholeCamera
from pixelpath.path.follow import BatchFollower, PathFollower, PathSet
from pixelpath.path.quadratic import QuadraticPath
from pixelpath.path.timing import HEADROOM, SpeedProfile
from pixelpath.scenario import parse_scenario
from pixelpath.sim.world import simulate

CAM = PinholeCamera(1280, 720, 1000.0, 3.0, tilt_deg=25.0, yaw_deg=10.0, roll_deg=2.0)
MODEL = ImageModel.from_ground_to_image(CAM.ground_to_image, (639.5, 359.5))
DT = 1.0 / 30.0
ZIGZAG = [[150, 300], [300, 420], [450, 300], [600, 420], [750, 300], [900, 420], [1050, 300]]


def _follower(path: QuadraticPath, profile: SpeedProfile | None, cruise: float) -> PathFollower:
    return PathFollower(
        path,
        speed_px_s=cruise,
        dt_s=DT,
        window_forward_px=30.0,
        end_speed_px_s=5.0,
        profile=profile,
    )


def _controls(
    follower: PathFollower, s: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    fr = follower.frame(s)
    speed, turn, accel = flat_to_controls(MODEL, fr.position_px, fr.velocity_px_s, fr.accel_px_s2)
    return speed, turn, accel, fr.remaining_px


def _reasonable(w: list[tuple[float, float]]) -> bool:
    """Waypoints 40 px apart or more, turning by less than 120° at each (no doubling back)."""
    p = np.array(w)
    d = np.diff(p, axis=0)
    if np.min(np.linalg.norm(d, axis=-1)) <= 40.0:
        return False
    norm = np.linalg.norm(d, axis=-1)
    cos = np.sum(d[1:] * d[:-1], axis=-1) / (norm[1:] * norm[:-1])
    return bool(np.all(cos > math.cos(math.radians(120.0))))


waypoints = st.lists(
    st.tuples(st.floats(150.0, 1130.0), st.floats(120.0, 600.0)), min_size=3, max_size=7
).filter(_reasonable)


@settings(max_examples=25, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(
    wps=waypoints,
    cruise=st.one_of(st.none(), st.floats(20.0, 400.0)),
    vmax=st.floats(0.1, 1.0),
    wmax=st.floats(0.3, 3.0),
    amax=st.floats(0.2, 2.0),
)
def test_the_profile_never_exceeds_a_limit(
    wps: list[tuple[float, float]], cruise: float | None, vmax: float, wmax: float, amax: float
) -> None:
    path = QuadraticPath.from_waypoints(np.array(wps))
    limits = RobotLimits(max_speed_mps=vmax, max_turn_radps=wmax, max_accel_mps2=amax)
    profile = SpeedProfile.from_limits(path, MODEL, limits, cruise_px_s=cruise)
    follower = _follower(path, profile, profile.cruise_px_s)
    s = path.s_at_arc_length(np.linspace(0.0, path.length_px, 3001))
    speed, turn, accel, remaining = _controls(follower, s)
    eta_v, eta_w, eta_a = HEADROOM
    tol = 1.02  # sampling between the profile's sub-samples
    assert np.all(speed <= eta_v * vmax * tol)
    assert np.all(np.abs(turn) <= eta_w * wmax * tol)
    # the acceleration (the stopping ramp before the goal is the follower's own, 20 px/s²)
    ramp = remaining < (profile.cruise_px_s**2) / 40.0 + 1.0
    assert np.all(np.abs(accel[~ramp]) <= eta_a * amax * tol + 1e-9)
    if cruise is not None:
        assert profile.cruise_px_s <= cruise
    stretch = profile.slowest()
    assert stretch.limit in ("cruise", "speed", "turn", "accel")
    assert stretch.speed_px_s == pytest.approx(float(np.sqrt(profile.speed_sq.min())))


def test_the_cruise_where_nothing_binds() -> None:
    path = QuadraticPath.from_waypoints([[200, 300], [600, 350], [1000, 300]])
    profile = SpeedProfile.from_limits(path, MODEL, RobotLimits(), cruise_px_s=30.0)
    assert profile.cruise_px_s == 30.0
    np.testing.assert_array_equal(np.sqrt(profile.speed_sq), 30.0)
    assert profile.slowest().limit == "cruise"
    # the follower's frames are those without a profile, bit for bit
    s = np.linspace(0.0, path.s_max, 301)
    a, b = _follower(path, profile, 30.0).frame(s), _follower(path, None, 30.0).frame(s)
    np.testing.assert_array_equal(a.velocity_px_s, b.velocity_px_s)
    np.testing.assert_array_equal(a.accel_px_s2, b.accel_px_s2)
    one, ref = _follower(path, profile, 30.0), _follower(path, None, 30.0)
    for p in path.point(s[::10]) + 3.0:
        assert one.advance1(*p) == ref.advance1(*p)


def test_a_tight_turn_slows_in_advance_and_speeds_up_after() -> None:
    path = QuadraticPath.from_waypoints([[150, 400], [600, 400], [640, 250], [1100, 250]])
    limits = RobotLimits(max_turn_radps=1.0, max_accel_mps2=0.5)
    profile = SpeedProfile.from_limits(path, MODEL, limits, cruise_px_s=100.0)
    v = np.sqrt(profile.speed_sq)
    k = int(np.argmin(v))
    stretch = profile.slowest()
    assert stretch.limit == "turn" and v[k] < 90.0
    assert v[0] == pytest.approx(100.0) and v[-1] == pytest.approx(100.0)
    # it brakes at the acceleration limit before the slowest knot and speeds up at it after
    assert np.any(profile.limit[:k] == 3) and np.any(profile.limit[k:] == 3)
    braking = np.flatnonzero(profile.limit[:k] == 3)
    run = braking[: int(np.argmax(np.diff(np.append(braking, -9)) != 1)) + 1]  # the first run
    assert np.all(np.diff(v[run[0] : run[-1] + 2]) < 0)


def test_max_runs_at_the_speed_limit_on_a_straight_path() -> None:
    path = QuadraticPath.from_waypoints([[200, 300], [1000, 300]])
    profile = SpeedProfile.from_limits(path, MODEL, RobotLimits(max_speed_mps=0.4))
    assert np.all(profile.ground_speed_mps <= HEADROOM[0] * 0.4 * (1 + 1e-12))
    np.testing.assert_allclose(profile.ground_speed_mps, HEADROOM[0] * 0.4, rtol=1e-3)
    assert profile.slowest().limit == "speed"


def test_the_batched_follower_applies_each_robots_profile() -> None:
    paths = [
        QuadraticPath.from_waypoints(np.array(ZIGZAG, float)),
        QuadraticPath.from_waypoints([[200, 300], [1000, 300]]),
    ]
    limits = RobotLimits()
    profiles = [SpeedProfile.from_limits(p, MODEL, limits) for p in paths]
    singles = [_follower(p, pr, pr.cruise_px_s) for p, pr in zip(paths, profiles, strict=True)]
    batch = BatchFollower.from_followers(singles)
    rng = np.random.default_rng(3)
    s = np.array([10.0, 10.0])
    for _ in range(30):
        q = np.stack([paths[r].point(s[r]) for r in range(2)]) + rng.normal(0, 2.0, (2, 2))
        out = batch.at(0.0, q)
        for r in range(2):
            one = singles[r].advance1(*q[r])
            np.testing.assert_allclose(out.velocity_px_s[r], one[2:4], rtol=1e-12, atol=1e-12)
            np.testing.assert_allclose(out.accel_px_s2[r], one[4:6], rtol=1e-12, atol=1e-9)
        s = s + 25.0
    assert PathSet.from_paths(paths).n_paths == 2


def test_bad_options_are_config_errors() -> None:
    path = QuadraticPath.from_waypoints([[200, 300], [1000, 300]])
    with pytest.raises(ConfigError, match=r"reference\.speed_px_s"):
        SpeedProfile.from_limits(path, MODEL, RobotLimits(), cruise_px_s=-1.0)
    with pytest.raises(ConfigError, match="headroom"):
        SpeedProfile.from_limits(path, MODEL, RobotLimits(), headroom=(1.2, 0.8, 0.5))
    profile = SpeedProfile.from_limits(path, MODEL, RobotLimits(), cruise_px_s=30.0)
    with pytest.raises(ConfigError, match="timing"):
        PathFollower(
            path,
            speed_px_s=30.0,
            dt_s=DT,
            window_forward_px=30.0,
            timing="parameter",
            profile=profile,
        )


def _zigzag_run(speed: object) -> tuple[float, float, str, dict[str, object]]:
    start = [150.0 - 40.0 * 120.0 / 192.1, 300.0 + 40.0 * 150.0 / 192.1]
    res = simulate(
        parse_scenario(
            {
                "camera": {
                    "focal_px": 1000,
                    "height_m": 3.0,
                    "tilt_deg": 25,
                    "yaw_deg": 10,
                    "roll_deg": 2,
                },
                "robot": {"start_px": start, "heading_deg": 45.0},
                "reference": {"kind": "waypoints", "waypoints_px": ZIGZAG, "speed_px_s": speed},
                "controller": {"kind": "flatness", "natural_freq_radps": 3.0},
                "sensing": {"noise_px": 0.5, "rate_hz": 30},
                "run": {"duration_s": 60, "seed": 7},
            }
        )
    )
    tracking = res.trace["progress_px"] >= 400.0
    err = res.trace["error_px"][tracking]
    return float(err.max()), float(res.trace.saturated[tracking].mean()), res.status, res.metrics


@pytest.mark.slow
def test_at_the_limit_the_zigzag_no_longer_overshoots() -> None:
    """At the speed limit the turn rate used to sit at its cap at each apex and the flatness law
    overshot on re-accelerating (4.6 px, issue 10); the profile slows for the apexes instead."""
    worst, saturated, status, metrics = _zigzag_run("max")
    assert status == "arrived"
    assert saturated == 0.0
    assert worst < 2.0, worst
    assert metrics["slowest_limit"] in ("turn", "accel")
    assert float(metrics["slowest_speed_px_s"]) < float(metrics["cruise_speed_px_s"])  # type: ignore[arg-type]


def test_the_acceleration_holds_across_a_join_where_g_prime_jumps() -> None:
    """Found by hypothesis: g' peaks one-sidedly at a segment join, between the sub-samples."""
    wps = [(150.0, 213.0), (168.0, 171.0), (150.0, 120.0), (190.0, 121.0)]
    test_the_profile_never_exceeds_a_limit.hypothesis.inner_test(  # type: ignore[attr-defined]
        wps, None, 1.0, 2.0, 0.25
    )
