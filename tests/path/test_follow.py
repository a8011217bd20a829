"""Tests of pixelpath.path.follow: monotone progress, the reference's timing and the stopping ramp.

docs/math.md §5–6: one global closest-point search at start-up, afterwards a monotone window
``[s_prev, s_prev + f]`` (never jumps across a self-intersection); with ``timing="arc_length"`` the
reference moves at constant image speed ``V`` and its velocity/acceleration are the chain rule of
``c(s(t))``; with ``timing="parameter"`` ``s_dot = kappa``; near the goal the speed ramps down to the
end speed and the frame is ``done`` within one frame of travel of the goal.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np
import pytest
from numpy.typing import NDArray
from scipy.optimize import least_squares

from pixelpath.errors import ConfigError
from pixelpath.path.follow import PathFollower, PathFrame
from pixelpath.path.quadratic import QuadraticPath

FloatArray = NDArray[np.float64]
DT = 1.0 / 30.0

DEMO = [
    [150, 560],
    [270, 500],
    [420, 520],
    [560, 430],
    [610, 260],
    [760, 190],
    [920, 280],
    [950, 470],
    [1060, 580],
    [1170, 560],
]
# benchmarks/bench_tracking.py EVAL_PATHS["self_crossing"]: the 6th chord crosses the 1st
SELF_CROSSING = [
    [200, 500],
    [600, 300],
    [900, 200],
    [1050, 360],
    [900, 520],
    [600, 420],
    [400, 200],
    [250, 150],
]


def _follower(path: QuadraticPath, **kwargs: Any) -> PathFollower:
    options: dict[str, Any] = {"speed_px_s": 30.0, "dt_s": DT, "window_forward_px": 5.0}
    options.update(kwargs)
    return PathFollower(path, **options)


def _s_dot(follower: PathFollower) -> Callable[[FloatArray], FloatArray]:
    """The progress rate the frame implies: ``velocity = c'(s) s_dot``, so ``s_dot = v.c' / |c'|²``."""
    path = follower.path

    def rate(s: FloatArray) -> FloatArray:
        vel = follower.frame(s).velocity_px_s
        d1 = path.tangent(s)
        return np.asarray(np.sum(vel * d1, axis=-1) / np.sum(d1 * d1, axis=-1))

    return rate


def _advance(
    rate: Callable[[FloatArray], FloatArray], s: FloatArray, t: float, n: int = 8
) -> FloatArray:
    """``s(t)`` from ``s(0) = s`` under ``ds/dt = rate(s)`` (RK4, ``n`` steps; ``t`` may be < 0)."""
    h = t / n
    for _ in range(n):
        k1 = rate(s)
        k2 = rate(s + 0.5 * h * k1)
        k3 = rate(s + 0.5 * h * k2)
        k4 = rate(s + h * k3)
        s = s + h / 6.0 * (k1 + 2.0 * k2 + 2.0 * k3 + k4)
    return s


def _away_from_kinks(s: FloatArray, kinks: FloatArray, margin: float) -> FloatArray:
    """Drop samples within ``margin`` of a point where c'' (or the speed profile) is not smooth."""
    keep = np.min(np.abs(s[:, None] - kinks[None, :]), axis=1) > margin
    return np.asarray(s[keep], dtype=np.float64)


def _crossing(path: QuadraticPath) -> tuple[float, float, FloatArray]:
    """The self-intersection ``c(s_a) = c(s_b)``, ``s_a < s_b``, of a path that crosses itself once."""
    s = np.linspace(0.0, path.s_max, 1501)
    pts = path.point(s)
    dist = np.linalg.norm(pts[:, None, :] - pts[None, :, :], axis=-1)
    dist[np.abs(s[:, None] - s[None, :]) < 100.0] = np.inf
    i, j = np.unravel_index(np.argmin(dist), dist.shape)
    fit = least_squares(lambda x: path.point(x[0]) - path.point(x[1]), [s[i], s[j]], xtol=1e-15)
    s_a, s_b = sorted(float(x) for x in fit.x)
    assert np.linalg.norm(path.point(s_a) - path.point(s_b)) < 1e-9
    return s_a, s_b, path.point(s_a)


@pytest.fixture(scope="module")
def demo_path() -> QuadraticPath:
    return QuadraticPath.from_waypoints(DEMO)


@pytest.fixture(scope="module")
def crossing_path() -> QuadraticPath:
    return QuadraticPath.from_waypoints(SELF_CROSSING)


# ----------------------------------------------------------------------------- progress


def test_first_call_is_a_global_search(demo_path: QuadraticPath) -> None:
    # a query next to the far end of the path: a window from s = 0 could never reach it
    s_true = 0.8 * demo_path.s_max
    n = demo_path.unit_tangent(s_true)
    query = demo_path.point(s_true) + 7.0 * np.array([-n[1], n[0]])
    follower = _follower(demo_path)
    assert follower.s_px is None
    frame = follower.at(0.0, query[None])
    assert isinstance(frame, PathFrame)
    assert frame.s_px.shape == (1,)
    assert frame.s_px[0] == pytest.approx(s_true, abs=1e-6)
    assert float(demo_path.closest(query).s) == pytest.approx(frame.s_px[0], abs=1e-12)
    np.testing.assert_allclose(frame.position_px[0], demo_path.point(s_true), atol=1e-6)
    # reset() re-arms the global search
    follower.reset()
    assert follower.s_px is None
    assert follower.at(0.0, demo_path.point(10.0)[None]).s_px[0] == pytest.approx(10.0, abs=1e-6)


def test_later_calls_stay_inside_the_monotone_window(demo_path: QuadraticPath) -> None:
    f = 5.0
    follower = _follower(demo_path, window_forward_px=f)
    s0 = 200.0
    assert follower.at(0.0, demo_path.point(s0)[None]).s_px[0] == pytest.approx(s0, abs=1e-6)
    # a query far ahead on the path: progress advances by at most the window
    ahead = follower.at(0.0, demo_path.point(s0 + 150.0)[None]).s_px[0]
    assert s0 < ahead <= s0 + f + 1e-9
    # a query behind: progress never decreases
    behind = follower.at(0.0, demo_path.point(s0 - 50.0)[None]).s_px[0]
    assert behind == ahead
    # a query just ahead within the window: found exactly
    s1 = ahead + 2.0
    assert follower.at(0.0, demo_path.point(s1)[None]).s_px[0] == pytest.approx(s1, abs=1e-6)


def test_progress_follows_a_robot_along_the_path_and_never_decreases(
    demo_path: QuadraticPath,
) -> None:
    rng = np.random.default_rng(1)
    s_true = np.arange(0.0, demo_path.s_max, 0.9)
    normal = demo_path.unit_tangent(s_true) @ np.array([[0.0, 1.0], [-1.0, 0.0]])
    queries = demo_path.point(s_true) + normal * rng.normal(0.0, 2.0, (len(s_true), 1))
    follower = _follower(demo_path)
    s = np.array([follower.at(0.0, q[None]).s_px[0] for q in queries])
    assert np.all(np.diff(s) >= 0.0)
    # with noise the closest point moves a little along the path as well; never by much
    np.testing.assert_allclose(s, s_true, atol=0.5)
    assert np.max(np.diff(s)) < 3.0


def test_reference_never_jumps_to_the_other_branch_at_a_crossing(
    crossing_path: QuadraticPath,
) -> None:
    path = crossing_path
    s_a, s_b, cross = _crossing(path)
    assert s_b - s_a > 500.0
    # walk exactly along the path through the crossing twice, stopping at it for 10 frames each time
    walk = np.concatenate(
        [
            np.arange(0.0, s_a, 1.0),
            [s_a] * 10,
            np.arange(s_a, s_b, 1.0),
            [s_b] * 10,
            np.arange(s_b, path.s_max, 1.0),
        ]
    )
    queries = path.point(walk)
    queries[walk == s_a] = cross
    queries[walk == s_b] = cross
    follower = _follower(path)
    s = np.array([follower.at(0.0, q[None]).s_px[0] for q in queries])
    assert np.all(np.diff(s) >= 0.0)
    assert np.max(np.diff(s)) < 1.5
    np.testing.assert_allclose(s, walk, atol=1e-6)  # on each pass the crossing is the right branch
    # the global search is ambiguous there: the windowed answer is not just what it returns
    first_pass = follower.frame(np.array([s_a]))
    assert np.linalg.norm(first_pass.tangent[0] - path.unit_tangent(s_b)) > 0.5


def test_at_the_crossing_a_query_on_the_other_branch_does_not_pull_the_reference(
    crossing_path: QuadraticPath,
) -> None:
    path = crossing_path
    s_a, s_b, cross = _crossing(path)
    # a point 3 px along the *second* branch: globally closest to the second branch
    query = cross + 3.0 * path.unit_tangent(s_b)
    assert abs(float(path.closest(query).s) - s_b) < 4.0
    follower = _follower(path, window_forward_px=5.0)
    follower.at(0.0, path.point(s_a - 1.0)[None])
    s = follower.at(0.0, query[None]).s_px[0]
    assert s_a - 1.0 <= s <= s_a - 1.0 + 5.0  # still on the first branch
    assert np.linalg.norm(path.point(s) - cross) < 5.0


def test_several_robots_progress_independently(demo_path: QuadraticPath) -> None:
    starts = np.array([10.0, 300.0, 700.0])
    many = _follower(demo_path, n_robots=3)
    singles = [_follower(demo_path) for _ in starts]
    rng = np.random.default_rng(5)
    for k in range(40):
        s_true = starts + 0.8 * k + rng.normal(0.0, 0.3, 3)
        q = demo_path.point(s_true) + rng.normal(0.0, 1.0, (3, 2))
        frame = many.at(0.0, q)
        for i, single in enumerate(singles):
            # one robot runs in Python floats, several in numpy: equal but for the last bits of
            # numpy's SIMD transcendentals (tests/path/test_kernel.py pins the agreement)
            one = single.at(0.0, q[i : i + 1])
            assert frame.s_px[i] == pytest.approx(one.s_px[0], rel=0, abs=1e-12)
            np.testing.assert_allclose(
                frame.velocity_px_s[i], one.velocity_px_s[0], rtol=0, atol=1e-12
            )
            np.testing.assert_allclose(frame.accel_px_s2[i], one.accel_px_s2[0], rtol=0, atol=1e-12)


# ----------------------------------------------------------------------------- timing


def _ramp_start_arc(follower: PathFollower) -> float:
    """Arc length at which the stopping ramp starts (below it the speed is V)."""
    v, e, a = follower.speed_px_s, follower.end_speed_px_s, follower.decel_px_s2
    return follower.path.length_px - (v * v - e * e) / (2.0 * a)


def test_arc_length_timing_moves_at_constant_image_speed(demo_path: QuadraticPath) -> None:
    follower = _follower(demo_path, speed_px_s=30.0)
    s = np.linspace(0.0, float(demo_path.s_at_arc_length(_ramp_start_arc(follower) - 1.0)), 5001)
    frame = follower.frame(s)
    speed = np.linalg.norm(frame.velocity_px_s, axis=-1)
    np.testing.assert_allclose(speed, 30.0, rtol=0, atol=1e-9)
    # the velocity is along the path; the tangent field is the unit tangent
    np.testing.assert_allclose(frame.velocity_px_s, 30.0 * frame.tangent, atol=1e-9)
    np.testing.assert_allclose(frame.tangent, demo_path.unit_tangent(s), atol=1e-12)
    np.testing.assert_allclose(frame.position_px, demo_path.point(s), atol=1e-12)
    np.testing.assert_allclose(frame.arc_px, demo_path.arc_length(s), atol=1e-9)
    np.testing.assert_allclose(frame.remaining_px, demo_path.length_px - frame.arc_px, atol=1e-9)
    assert not frame.done.any()
    # constant speed: the acceleration is normal to the velocity (pure curvature)
    along = np.sum(frame.accel_px_s2 * frame.tangent, axis=-1)
    np.testing.assert_allclose(along, 0.0, atol=1e-9)


@pytest.mark.parametrize("timing", ["arc_length", "parameter"])
@pytest.mark.parametrize("where", ["cruise", "ramp"])
def test_velocity_and_acceleration_are_the_chain_rule_along_a_moving_progress(
    demo_path: QuadraticPath, timing: str, where: str
) -> None:
    """Feed ``s(t)`` with the frame's own ``s_dot`` and difference the reference in time."""
    follower = _follower(
        demo_path, speed_px_s=30.0, timing=timing, decel_px_s2=20.0, end_speed_px_s=8.0
    )
    ramp_s = float(demo_path.s_at_arc_length(_ramp_start_arc(follower)))
    if where == "cruise":
        s0 = np.linspace(5.0, ramp_s - 5.0, 400)
    else:
        s0 = np.linspace(ramp_s + 1.0, demo_path.s_max - 2.0, 200)
    kinks = np.concatenate([demo_path.s0, [demo_path.s_max, ramp_s]])
    s0 = _away_from_kinks(s0, kinks, margin=0.2)
    rate = _s_dot(follower)
    h = 2e-3  # s
    s_plus, s_minus = _advance(rate, s0, h), _advance(rate, s0, -h)
    frame, plus, minus = follower.frame(s0), follower.frame(s_plus), follower.frame(s_minus)
    vel_fd = (plus.position_px - minus.position_px) / (2.0 * h)
    acc_fd = (plus.velocity_px_s - minus.velocity_px_s) / (2.0 * h)
    scale_v = np.abs(frame.velocity_px_s).max()
    scale_a = max(np.abs(frame.accel_px_s2).max(), 1.0)
    np.testing.assert_allclose(frame.velocity_px_s, vel_fd, rtol=0, atol=1e-6 * scale_v)
    np.testing.assert_allclose(frame.accel_px_s2, acc_fd, rtol=0, atol=1e-5 * scale_a)
    if where == "ramp":
        # the ramp is really active in these samples (V, or kappa, is scaled down)
        assert np.all(follower.speed_profile(frame.remaining_px)[0] < 30.0)


def test_parameter_timing_has_a_constant_progress_rate(demo_path: QuadraticPath) -> None:
    kappa = 25.0
    follower = _follower(demo_path, speed_px_s=kappa, timing="parameter")
    s = np.linspace(0.0, float(demo_path.s_at_arc_length(_ramp_start_arc(follower) - 1.0)), 3001)
    frame = follower.frame(s)
    np.testing.assert_allclose(_s_dot(follower)(s), kappa, rtol=1e-12)
    np.testing.assert_allclose(
        frame.velocity_px_s, kappa * demo_path.tangent(s), rtol=0, atol=1e-12
    )
    # s_ddot = 0: the acceleration is c'' s_dot² only
    np.testing.assert_allclose(
        frame.accel_px_s2, kappa**2 * demo_path.second_derivative(s), rtol=0, atol=1e-12
    )
    # so the image speed varies with |c'| (unlike arc-length timing)
    speed = np.linalg.norm(frame.velocity_px_s, axis=-1)
    assert speed.max() - speed.min() > 1.0


# ----------------------------------------------------------------------------- stopping


def test_speed_ramps_down_to_the_end_speed_near_the_goal(demo_path: QuadraticPath) -> None:
    v, e, a = 30.0, 6.0, 15.0
    follower = _follower(demo_path, speed_px_s=v, end_speed_px_s=e, decel_px_s2=a)
    ramp = _ramp_start_arc(follower)
    arc = np.linspace(ramp - 20.0, demo_path.length_px, 2001)
    frame = follower.frame(demo_path.s_at_arc_length(arc))
    speed = np.linalg.norm(frame.velocity_px_s, axis=-1)
    expected = np.minimum(v, np.sqrt(e * e + 2.0 * a * (demo_path.length_px - arc)))
    np.testing.assert_allclose(speed, expected, rtol=1e-9)
    assert np.all(np.diff(speed) <= 1e-12)  # never speeds up towards the goal
    assert speed[0] == pytest.approx(v)
    assert speed[-1] == pytest.approx(e)  # the end speed at the goal
    np.testing.assert_allclose(follower.speed_profile(0.0)[0], e)
    np.testing.assert_allclose(follower.speed_profile(-5.0)[0], e)  # clipped
    # in the ramp the reference decelerates at decel_px_s2 along the path
    in_ramp = arc > ramp + 1.0
    along = np.sum(frame.accel_px_s2 * frame.tangent, axis=-1)
    np.testing.assert_allclose(along[in_ramp], -a, rtol=1e-9)


@pytest.mark.parametrize("timing", ["arc_length", "parameter"])
def test_done_comes_within_one_frame_of_the_goal(demo_path: QuadraticPath, timing: str) -> None:
    """An ideal robot that moves exactly with the reference: done in the last frame of travel."""
    follower = _follower(demo_path, speed_px_s=30.0, timing=timing, end_speed_px_s=10.0)
    rate = _s_dot(follower)
    s = np.array([float(demo_path.s_at_arc_length(demo_path.length_px - 60.0))])
    frames: list[PathFrame] = []
    for _ in range(200):
        frames.append(follower.at(0.0, demo_path.point(s)))
        if frames[-1].done[0]:
            break
        s = _advance(rate, s, DT)
    last = frames[-1]
    assert last.done[0]
    assert not any(f.done[0] for f in frames[:-1])
    travel = np.linalg.norm(last.velocity_px_s[0]) * DT  # one frame of travel at the end speed
    assert last.remaining_px[0] <= travel + 1e-9
    assert frames[-2].remaining_px[0] > np.linalg.norm(frames[-2].velocity_px_s[0]) * DT
    goal = demo_path.waypoints_px[-1]
    assert np.linalg.norm(last.position_px[0] - goal) <= travel + 1e-9
    # at (and past) the end of the path it is always done
    assert follower.frame(np.array([demo_path.s_max])).done[0]
    assert not follower.frame(np.array([demo_path.s_max - 30.0])).done[0]


# ----------------------------------------------------------------------------- arguments


@pytest.mark.parametrize(
    ("kwargs", "field"),
    [
        ({"speed_px_s": 0.0}, "speed_px_s"),
        ({"speed_px_s": -3.0}, "speed_px_s"),
        ({"speed_px_s": float("nan")}, "speed_px_s"),
        ({"speed_px_s": float("inf")}, "speed_px_s"),
        ({"decel_px_s2": 0.0}, "decel_px_s2"),
        ({"decel_px_s2": float("nan")}, "decel_px_s2"),
        ({"end_speed_px_s": 0.0}, "end speed"),
        ({"end_speed_px_s": 31.0}, "end speed"),
        ({"end_speed_px_s": float("nan")}, "end speed"),
        ({"timing": "time"}, "timing"),
        ({"dt_s": 0.0}, "dt_s"),
        ({"dt_s": -0.1}, "dt_s"),
        ({"window_forward_px": 0.0}, "window_forward_px"),
        ({"window_forward_px": -1.0}, "window_forward_px"),
        ({"window_forward_px": float("nan")}, "window_forward_px"),
        ({"n_robots": 0}, "n_robots"),
    ],
)
def test_bad_arguments_are_config_errors(
    demo_path: QuadraticPath, kwargs: dict[str, Any], field: str
) -> None:
    with pytest.raises(ConfigError, match=field) as info:
        _follower(demo_path, **kwargs)
    assert "\n" not in str(info.value)
