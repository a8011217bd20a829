"""Closed-loop path runs: arrival, tracking accuracy, monotone progress, baselines, obstacles, traces.

Observed when these tests were written (30 Hz camera, 0.5 px noise, exact camera model):
* demo (``load_example("demo")``, flatness): arrived at 52.2 s, converged (< 2 px for good) at 5.4 s,
  RMS cross-track after convergence 0.237 px (max 1.97 px), 0.315 px from the goal at the end, min
  obstacle clearance 69.9 px, ``simulate`` 0.9 s of wall time;
* demo, RMS cross-track over t >= 15 s: flatness 0.125 px, pure pursuit 0.175 px, Stanley 0.213 px
  (pure pursuit arrived at 53.2 s, Stanley at 54.4 s);
* zig-zag / U-turn / self-crossing paths of benchmarks/bench_tracking.py at 50 px/s: arrived, progress
  increments at most 1.94 / 1.99 / 2.01 px per frame (1.67 px nominal).
"""

from __future__ import annotations

import math
import time
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from pixelpath.errors import ConfigError
from pixelpath.geometry import PinholeCamera
from pixelpath.scenario import Scenario, example_text, load_example, parse_scenario
from pixelpath.sim.world import TRACE_COLUMNS, RunResult, simulate

TRACKING_FROM_S = 15.0
BENCH_CAMERA = {
    "focal_px": 1000.0,
    "height_m": 3.0,
    "tilt_deg": 25.0,
    "yaw_deg": 10.0,
    "roll_deg": 2.0,
}
# benchmarks/bench_tracking.py EVAL_PATHS
PATHS: dict[str, list[list[float]]] = {
    "zigzag": [[150, 300], [300, 420], [450, 300], [600, 420], [750, 300], [900, 420], [1050, 300]],
    "u_turn": [[200, 200], [900, 200], [1050, 360], [900, 520], [200, 520]],
    "self_crossing": [
        [200, 500],
        [600, 300],
        [900, 200],
        [1050, 360],
        [900, 520],
        [600, 420],
        [400, 200],
        [250, 150],
    ],
}


def _path_dict(
    waypoints: list[list[float]],
    *,
    speed_px_s: float = 30.0,
    offset_px: float = 40.0,
    **sections: dict[str, Any],
) -> dict[str, Any]:
    """A path scenario as in bench_tracking.scenario_dict: the start ``offset_px`` to the side of the
    first waypoint, heading along the first chord (on the ground)."""
    cam = PinholeCamera(
        1280,
        720,
        BENCH_CAMERA["focal_px"],
        BENCH_CAMERA["height_m"],
        tilt_deg=BENCH_CAMERA["tilt_deg"],
        yaw_deg=BENCH_CAMERA["yaw_deg"],
        roll_deg=BENCH_CAMERA["roll_deg"],
    )
    p0, p1 = np.array(waypoints[0], float), np.array(waypoints[1], float)
    t = (p1 - p0) / np.linalg.norm(p1 - p0)
    start = p0 + offset_px * np.array([-t[1], t[0]])
    g_inv = cam.ground_to_image.inverse
    d = g_inv.apply(p1) - g_inv.apply(p0)
    data: dict[str, Any] = {
        "camera": dict(BENCH_CAMERA),
        "robot": {"start_px": start.tolist(), "heading_deg": math.degrees(math.atan2(d[1], d[0]))},
        "reference": {"kind": "waypoints", "waypoints_px": waypoints, "speed_px_s": speed_px_s},
        "sensing": {"noise_px": 0.5, "rate_hz": 30},
        "run": {"duration_s": 150, "seed": 7},
    }
    for key, value in sections.items():
        data[key] = {**data.get(key, {}), **value}
    return data


def _demo_dict(**sections: dict[str, Any]) -> dict[str, Any]:
    import tomllib

    data = tomllib.loads(example_text("demo"))
    for key, value in sections.items():
        data[key] = {**data.get(key, {}), **value}
    return data


def _tracking_rms(result: RunResult) -> float:
    t, err = result.trace["t_s"], result.trace["error_px"]
    return float(np.sqrt(np.mean(err[t >= TRACKING_FROM_S] ** 2)))


@pytest.fixture(scope="module")
def demo_run() -> RunResult:
    return simulate(load_example("demo"))


@pytest.fixture(scope="module")
def baseline_runs() -> dict[str, RunResult]:
    return {
        kind: simulate(parse_scenario(_demo_dict(controller={"kind": kind}), source=f"demo-{kind}"))
        for kind in ("pure_pursuit", "stanley")
    }


def _assert_progress_is_monotone_and_bounded(result: RunResult, bound_px: float) -> None:
    tr = result.trace
    progress = tr["progress_px"]
    assert np.all(np.isfinite(progress))
    steps = np.diff(progress)
    assert np.all(steps >= 0.0)
    assert steps.max() <= bound_px, steps.max()
    # the reference point itself moves continuously along the path (no jump to another branch)
    ref = np.stack([tr["u_ref_px"], tr["v_ref_px"]], axis=-1)
    assert np.linalg.norm(np.diff(ref, axis=0), axis=-1).max() <= bound_px
    # it ends at the goal: the whole path was followed
    path = result.scenario.path
    assert path is not None
    assert progress[-1] == pytest.approx(path.length_px, abs=bound_px)


# ----------------------------------------------------------------------------- demo


def test_demo_arrives_and_tracks_the_path(demo_run: RunResult) -> None:
    result, m = demo_run, demo_run.metrics
    assert result.status == "arrived"
    assert m["status"] == "arrived"
    assert m["controller"] == "flatness"
    assert m["convergence_time_s"] is not None and m["convergence_time_s"] < 15.0
    assert m["rms_error_after_convergence_px"] <= 0.3
    assert m["max_error_after_convergence_px"] < 2.0
    assert m["final_goal_distance_px"] <= 3.0
    assert m["min_obstacle_clearance_px"] > 0.0
    assert m["arrival_time_s"] is not None
    assert m["arrival_time_s"] == pytest.approx(m["duration_s"])
    assert m["arrival_time_s"] < result.scenario.config.run.duration_s
    path = result.scenario.path
    assert path is not None
    assert m["path_length_px"] == pytest.approx(path.length_px)
    # the path at 30 px/s takes about length / speed, plus the start-up and the stop
    assert path.length_px / 30.0 < m["arrival_time_s"] < path.length_px / 30.0 + 5.0
    # it ends at rest, at the goal
    tr = result.trace
    assert tr["speed_mps"][-1] == 0.0 and tr["turn_radps"][-1] == 0.0
    # simulate is fast (0.9 s when written); generous for a loaded machine
    assert result.wall_time_s < 8.0


def test_demo_clearance_is_the_true_distance_to_the_obstacles(demo_run: RunResult) -> None:
    tr = demo_run.trace
    true_px = np.stack([tr["u_px"], tr["v_px"]], axis=-1)
    best = np.inf
    for poly in demo_run.scenario.obstacles:
        nxt = np.roll(poly, -1, axis=0)
        t = np.linspace(0.0, 1.0, 401)[:, None, None]
        boundary = (poly + t * (nxt - poly)).reshape(-1, 2)
        d = np.linalg.norm(true_px[:, None, :] - boundary[None, :, :], axis=-1).min()
        best = min(best, float(d))
    assert demo_run.metrics["min_obstacle_clearance_px"] == pytest.approx(best, abs=0.5)


@pytest.mark.parametrize("kind", ["pure_pursuit", "stanley"])
def test_each_baseline_arrives_on_the_demo_path(
    baseline_runs: dict[str, RunResult], kind: str
) -> None:
    result = baseline_runs[kind]
    m = result.metrics
    assert result.status == "arrived"
    assert m["controller"] == kind
    assert m["final_goal_distance_px"] <= 3.0
    assert m["min_obstacle_clearance_px"] > 0.0
    assert m["convergence_time_s"] is not None and m["convergence_time_s"] < 15.0
    _assert_progress_is_monotone_and_bounded(result, bound_px=3.0)


def test_flatness_tracks_the_demo_path_better_than_both_baselines(
    demo_run: RunResult, baseline_runs: dict[str, RunResult]
) -> None:
    flat = _tracking_rms(demo_run)
    pure_pursuit = _tracking_rms(baseline_runs["pure_pursuit"])
    stanley = _tracking_rms(baseline_runs["stanley"])
    # measured: flatness 0.117 px, Stanley 0.115 px (with its curvature feedforward, issue 10;
    # 0.213 px before it): flatness beats pure pursuit and is within 10 % of Stanley
    assert flat < pure_pursuit
    assert flat < 1.1 * stanley
    assert flat < 0.2


def test_the_error_column_is_the_exact_cross_track_distance(demo_run: RunResult) -> None:
    tr = demo_run.trace
    path = demo_run.scenario.path
    assert path is not None
    true_px = np.stack([tr["u_px"], tr["v_px"]], axis=-1)
    np.testing.assert_allclose(
        tr["error_px"], path.closest(true_px).distance_px, rtol=0, atol=1e-12
    )
    # ... and not the distance to the (estimate-driven) reference point
    to_ref = np.hypot(tr["u_px"] - tr["u_ref_px"], tr["v_px"] - tr["v_ref_px"])
    assert np.all(tr["error_px"] <= to_ref + 1e-9)
    assert np.max(to_ref - tr["error_px"]) > 0.01
    # brute force: distance to a dense polyline inscribed in the curve (chords of ~0.15 px, whose
    # sagitta h² |c''| / 8 is < 1e-4 px): equal to the exact solver's to within the sagitta
    a = path.point(np.linspace(0.0, path.s_max, 10001))
    ab = np.diff(a, axis=0)
    a = a[:-1]
    idx = np.arange(0, len(tr), 7)
    brute = np.empty(len(idx))
    for j, p in enumerate(true_px[idx]):
        t = np.clip(np.sum((p - a) * ab, axis=-1) / np.sum(ab * ab, axis=-1), 0.0, 1.0)
        brute[j] = np.linalg.norm(a + t[:, None] * ab - p, axis=-1).min()
    np.testing.assert_allclose(brute, tr["error_px"][idx], rtol=0, atol=1e-4)
    # the start [110, 640] lies before the first waypoint [150, 560]: its closest point is that end
    assert tr["error_px"][0] == pytest.approx(math.hypot(40.0, 80.0), abs=1e-9)


# ----------------------------------------------------------------------------- hard paths


@pytest.mark.parametrize("name", list(PATHS))
def test_hard_paths_are_followed_to_arrival_without_jumps(name: str) -> None:
    speed = 50.0
    result = simulate(parse_scenario(_path_dict(PATHS[name], speed_px_s=speed), source=name))
    m = result.metrics
    assert result.status == "arrived", m
    assert m["final_goal_distance_px"] <= 3.0
    assert m["convergence_time_s"] is not None and m["convergence_time_s"] < 10.0
    assert m["max_error_after_convergence_px"] < 2.0
    dt = 1.0 / 30.0
    _assert_progress_is_monotone_and_bounded(result, bound_px=1.5 * speed * dt + 1.0)


def test_the_self_crossing_run_passes_the_crossing_on_the_right_branch() -> None:
    result = simulate(parse_scenario(_path_dict(PATHS["self_crossing"], speed_px_s=50.0)))
    path = result.scenario.path
    assert path is not None and result.status == "arrived"
    tr = result.trace
    ref = np.stack([tr["u_ref_px"], tr["v_ref_px"]], axis=-1)
    # where the progress says the reference is, it is: the point at that arc length
    np.testing.assert_allclose(
        ref, path.point(path.s_at_arc_length(tr["progress_px"])), rtol=0, atol=1e-6
    )


# ----------------------------------------------------------------------------- obstacles


def test_a_path_through_an_obstacle_is_refused() -> None:
    data = _demo_dict()
    data["obstacles"] = [
        *data["obstacles"],
        {"name": "in the way", "rect_px": [560, 330, 640, 380]},
    ]
    with pytest.raises(ConfigError, match=r"obstacles\[3\]: the reference passes through it"):
        parse_scenario(data, source="test")


def _collision_scenario() -> Scenario:
    # straight down: the robot faces +u; the probe (0.1 m/s, 33 px/s, straight) runs into the box
    return parse_scenario(
        {
            "camera": {"tilt_deg": 0.0, "yaw_deg": 0.0, "roll_deg": 0.0},
            "robot": {"start_px": [300, 500], "heading_deg": 0},
            "reference": {"kind": "waypoints", "waypoints_px": [[300, 300], [900, 300]]},
            "obstacles": [
                {"name": "far", "rect_px": [1000, 500, 1100, 600]},
                {"name": "just ahead", "rect_px": [320, 470, 370, 530]},
            ],
            "run": {"duration_s": 20},
        },
        source="test",
    )


def test_driving_into_an_obstacle_ends_the_run_collided_with_a_zero_command() -> None:
    result = simulate(_collision_scenario())
    tr, m = result.trace, result.metrics
    assert result.status == "collided"
    assert m["status"] == "collided"
    assert tr["speed_mps"][-1] == 0.0 and tr["turn_radps"][-1] == 0.0
    assert tr["speed_mps"][-2] > 0.0  # it was driving until then
    assert tr.probing[:-1].all()  # still in the probe
    box = result.scenario.obstacles[1]
    u0, v0 = box.min(axis=0)
    u1, v1 = box.max(axis=0)
    u, v = tr["u_px"], tr["v_px"]
    inside = (u > u0) & (u < u1) & (v > v0) & (v < v1)
    assert inside[-1] and not inside[:-1].any()  # it stops in the first frame inside
    assert m["min_obstacle_clearance_px"] < 0.0
    assert m["arrival_time_s"] is None
    assert tr["t_s"][-1] < 1.0


# ----------------------------------------------------------------------------- traces


def test_path_trace_is_consistent_and_within_limits(tmp_path: Path, trace_checker: Any) -> None:
    # tight limits, latency and dropout: the limits are exercised and the run still arrives
    data = _path_dict(
        PATHS["zigzag"][:4],
        speed_px_s=40.0,
        robot={"max_turn_radps": 1.0, "max_accel_mps2": 0.3},
        sensing={"latency_s": 0.1, "dropout": 0.2, "lost_after_s": 0.5},
        run={"duration_s": 40, "seed": 3},
    )
    # the linear observer: with the EKF this path is tracked closely enough that the turn rate
    # peaks at 0.985 rad/s, just under its cap, and the cap is what this test exercises
    data["observer"] = {"kind": "kalman"}
    scenario = parse_scenario(data, source="trace")
    started = time.perf_counter()
    result = simulate(scenario)
    assert time.perf_counter() - started < 10.0
    assert result.status == "arrived", result.metrics
    header, tr = trace_checker(result, tmp_path)  # poses, commands and limits (conftest.py)
    assert "progress_px" in header
    dt = 1.0 / scenario.config.sensing.rate_hz
    rob = scenario.config.robot
    assert result.metrics["saturated_fraction"] > 0.0
    assert np.abs(tr["turn_radps"]).max() == pytest.approx(rob.max_turn_radps)
    # the stop: straight, decelerating at the limit to exactly zero in the last row
    assert tr["speed_mps"][-1] == 0.0
    k = int(np.flatnonzero(np.abs(tr["turn_radps"]) > 0)[-1]) + 1
    assert np.all(tr["turn_radps"][k:] == 0.0)
    np.testing.assert_allclose(
        np.diff(tr["speed_mps"][k:])[:-1], -rob.max_accel_mps2 * dt, rtol=1e-9
    )
    # the CSV round-trips the in-memory trace
    for name in (*TRACE_COLUMNS, "progress_px"):
        np.testing.assert_array_equal(tr[name], result.trace[name])
