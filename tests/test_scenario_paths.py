"""Waypoint-path scenarios: every bad input is a one-line ConfigError naming the field."""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from pixelpath.errors import ConfigError
from pixelpath.scenario import (
    Scenario,
    WaypointsConfig,
    load_example,
    load_scenario,
    parse_scenario,
)
from pixelpath.sim.world import simulate

WAYPOINTS = [[300.0, 300.0], [600.0, 300.0], [900.0, 400.0]]


def _data(**sections: Any) -> dict[str, Any]:
    """A valid path scenario; each keyword replaces (lists) or updates (tables) one section."""
    data: dict[str, Any] = {
        "robot": {"start_px": [280.0, 320.0], "heading_deg": 0.0},
        "reference": {"kind": "waypoints", "waypoints_px": WAYPOINTS},
    }
    for key, value in sections.items():
        data[key] = value if not isinstance(value, dict) else {**data.get(key, {}), **value}
    return data


def _parse(**sections: Any) -> Scenario:
    return parse_scenario(_data(**sections), source="test")


def _error(**sections: Any) -> str:
    with pytest.raises(ConfigError) as info:
        _parse(**sections)
    msg = str(info.value)
    assert "\n" not in msg, msg
    assert msg.startswith("test: "), msg
    return msg


def test_a_valid_path_scenario_resolves() -> None:
    s = _parse()
    assert s.is_path and s.reference is None and s.path is not None
    np.testing.assert_allclose(s.path.waypoints_px, WAYPOINTS)
    np.testing.assert_allclose(s.path.point(0.0), WAYPOINTS[0])
    np.testing.assert_allclose(s.path.point(s.path.s_max), WAYPOINTS[-1])
    assert s.path.end == "midpoint"
    cfg = s.config.reference
    assert isinstance(cfg, WaypointsConfig)
    assert cfg.timing == "arc_length" and cfg.speed_px_s == 30.0
    assert s.obstacles == ()


def test_the_waypoints_example_resolves() -> None:
    s = load_example("waypoints")
    assert s.is_path and s.path is not None
    assert len(s.path.waypoints_px) == 5
    assert isinstance(s.config.reference, WaypointsConfig)
    assert s.config.reference.speed_px_s == 35.0


# ----------------------------------------------------------------------------- waypoints


@pytest.mark.parametrize(
    "waypoints",
    [[[300.0, 300.0], [300.0, 300.0]], [[300.0, 300.0], [300.0, 300.0 + 1e-9], [300.0, 300.0]]],
    ids=["duplicate", "three-within-tolerance"],
)
def test_fewer_than_two_distinct_waypoints(waypoints: list[list[float]]) -> None:
    msg = _error(reference={"waypoints_px": waypoints})
    assert "reference." in msg
    assert "need at least 2 distinct waypoints" in msg


def test_a_single_waypoint() -> None:
    msg = _error(reference={"waypoints_px": [[300.0, 300.0]]})
    assert msg.startswith("test: reference.waypoints_px: ")
    assert "2" in msg


@pytest.mark.parametrize(
    ("waypoints", "field"),
    [
        ([[300.0, 300.0], [math.nan, 300.0]], "reference.waypoints_px[1][0]"),
        ([[300.0, 300.0], [600.0, math.inf]], "reference.waypoints_px[1][1]"),
        ([[300.0, 300.0], [600.0, 300.0, 1.0]], "reference.waypoints_px[1]"),
        ([[300.0, 300.0], ["a", 300.0]], "reference.waypoints_px[1][0]"),
    ],
    ids=["nan", "inf", "three-coordinates", "string"],
)
def test_bad_waypoint_values(waypoints: list[Any], field: str) -> None:
    msg = _error(reference={"waypoints_px": waypoints})
    assert msg.startswith(f"test: {field}: "), msg


def test_nan_waypoint_in_a_toml_file(tmp_path: Path) -> None:
    p = tmp_path / "bad.toml"
    p.write_text('[reference]\nkind = "waypoints"\nwaypoints_px = [[300, 300], [600, nan]]\n')
    with pytest.raises(
        ConfigError,
        match=r"^bad.toml: reference.waypoints_px\[1\]\[1\]: must be a "
        r"finite number, got nan$",
    ):
        load_scenario(p)


@pytest.mark.parametrize(
    ("index", "point"),
    [(1, [1300.0, 300.0]), (2, [900.0, -5.0]), (0, [-0.6, 300.0]), (2, [900.0, 720.0])],
)
def test_a_waypoint_outside_the_image_is_refused(index: int, point: list[float]) -> None:
    waypoints = [list(p) for p in WAYPOINTS]
    waypoints[index] = point
    msg = _error(reference={"waypoints_px": waypoints})
    assert f"[{index}]: " in msg and "is outside the image" in msg
    assert "[-0.5, 1279.5] x [-0.5, 719.5]" in msg


@pytest.mark.parametrize(
    "waypoints",
    [[[300.0, 300.0], [600.0, 300.0], [1300.0, 400.0]], [[300.0, 300.0], [300.0, 300.0]]],
    ids=["outside", "not-distinct"],
)
def test_path_errors_name_the_scenario_field(waypoints: list[list[float]]) -> None:
    msg = _error(reference={"waypoints_px": waypoints})
    assert "reference.waypoints_px" in msg, msg
    assert "points_px" not in msg.replace("waypoints_px", "")


def test_a_curve_that_leaves_the_image_between_waypoints_is_refused() -> None:
    # zig-zag near the top edge with the oscillating "linear" end: the curve overshoots above v = 0
    zigzag = [[100.0 * (i + 1), 20.0 if i % 2 == 0 else 60.0] for i in range(7)]
    msg = _error(reference={"waypoints_px": zigzag, "end": "linear"}, robot={"start_px": [80, 100]})
    assert msg.startswith("test: reference: leaves the 1280x720 image")
    # the default (midpoint) stays within the waypoints' range and is accepted
    assert _parse(reference={"waypoints_px": zigzag}, robot={"start_px": [80, 100]}).is_path


@pytest.mark.parametrize(
    ("reference", "field", "expected"),
    [
        (
            {"end": "free"},
            "reference.end",
            "must be one of 'midpoint', 'linear', 'tangent' or 'min_energy', got 'free'",
        ),
        ({"end": 3}, "reference.end", "must be one of"),
        (
            {"timing": "time"},
            "reference.timing",
            "must be one of 'arc_length' or 'parameter', got 'time'",
        ),
        ({"speed_px_s": 0.0}, "reference.speed_px_s", "must be >= 0.01, got 0.0"),
        ({"speed_px_s": "fast"}, "reference.speed_px_s", "must be a number"),
        ({"arrive_px": 0.0}, "reference.arrive_px", "must be > 0"),
        ({"decel_px_s2": -1.0}, "reference.decel_px_s2", "must be >= 0.01"),
        ({"radius_px": 10.0}, "reference.radius_px", "unknown key"),
    ],
)
def test_bad_reference_fields(reference: dict[str, Any], field: str, expected: str) -> None:
    msg = _error(reference=reference)
    assert msg.startswith(f"test: {field}: "), msg
    assert expected in msg


# ----------------------------------------------------------------------------- end = "tangent"


def _image_heading(s: Scenario) -> np.ndarray:
    """The robot's start heading seen in the image at its start position (unit vector)."""
    g = s.ground_to_image
    x, y, th = s.start_pose
    d = np.array([math.cos(th), math.sin(th)])
    v = g.apply(np.array([x, y]) + 1e-6 * d) - g.apply(np.array([x, y]) - 1e-6 * d)
    return v / np.linalg.norm(v)


@pytest.mark.parametrize(
    "robot",
    [
        {"start_px": [280.0, 320.0], "heading_deg": 30.0},
        {"start_px": [250.0, 350.0], "heading_deg": -60.0},
        {"start_px": None, "start_m": [-1.5, -0.3], "heading_deg": 100.0},
    ],
    ids=["start_px", "start_px-2", "start_m"],
)
def test_tangent_end_starts_along_the_robots_heading(robot: dict[str, Any]) -> None:
    robot = {k: v for k, v in robot.items() if v is not None}
    data = _data(reference={"end": "tangent"})
    data["robot"] = robot
    s = parse_scenario(data, source="test")
    assert s.path is not None and s.path.end == "tangent"
    np.testing.assert_allclose(s.path.unit_tangent(0.0), _image_heading(s), atol=1e-6)
    # the curve still interpolates the waypoints, and it differs from the default start direction
    np.testing.assert_allclose(s.path.point(s.path.waypoint_s), WAYPOINTS, atol=1e-9)
    default = _parse(robot=robot if "start_px" in robot else {})
    assert default.path is not None
    assert np.linalg.norm(default.path.unit_tangent(0.0) - s.path.unit_tangent(0.0)) > 0.1


def test_tangent_end_runs() -> None:
    s = _parse(reference={"end": "tangent"}, robot={"heading_deg": -10.0}, run={"duration_s": 5.0})
    result = simulate(s)
    assert result.status == "timeout"  # 5 s is not enough to finish; nothing went wrong
    assert np.all(np.isfinite(result.trace["error_px"]))


def test_tangent_end_uses_the_heading_at_the_default_start() -> None:
    g = [[300.0, 20.0, 200.0], [10.0, -280.0, 600.0], [0.1, 0.3, 1.0]]  # origin far from centre
    data = _data(
        reference={"end": "tangent", "waypoints_px": [[640, 360], [800, 300], [900, 400]]},
        camera={"ground_to_image": g},
    )
    data["robot"] = {"heading_deg": 30.0}
    s = parse_scenario(data, source="test")
    assert s.path is not None
    np.testing.assert_allclose(s.path.unit_tangent(0.0), _image_heading(s), atol=1e-6)


# ----------------------------------------------------------------------------- obstacles


@pytest.mark.parametrize(
    ("obstacle", "expected"),
    [
        (
            {"rect_px": [700.0, 500.0, 600.0, 600.0]},
            "obstacles[0]: rect_px: need u1 > u0 and v1 > v0",
        ),
        (
            {"rect_px": [600.0, 500.0, 600.0, 600.0]},
            "obstacles[0]: rect_px: need u1 > u0 and v1 > v0",
        ),
        (
            {"rect_px": [600.0, 600.0, 700.0, 500.0]},
            "obstacles[0]: rect_px: need u1 > u0 and v1 > v0",
        ),
        (
            {
                "rect_px": [600.0, 500.0, 700.0, 600.0],
                "polygon_px": [[100.0, 600.0], [200.0, 600.0], [150.0, 650.0]],
            },
            "obstacles[0]: give exactly one of rect_px",
        ),
        ({"name": "nothing"}, "obstacles[0]: give exactly one of rect_px"),
        ({"polygon_px": [[100.0, 600.0], [200.0, 600.0]]}, "obstacles[0].polygon_px: "),
        (
            {"polygon_px": [[100.0, 600.0], [200.0, math.nan], [150.0, 650.0]]},
            "obstacles[0].polygon_px[1][1]: must be a finite number",
        ),
        ({"rect_px": [600.0, 500.0, 700.0]}, "obstacles[0].rect_px"),
        ({"rect_px": [600.0, 500.0, 700.0, 600.0], "size": 3}, "obstacles[0].size: unknown key"),
    ],
)
def test_bad_obstacles(obstacle: dict[str, Any], expected: str) -> None:
    msg = _error(obstacles=[obstacle])
    assert msg.startswith(f"test: {expected}"), msg


def test_the_index_of_a_bad_obstacle_is_named() -> None:
    good = {"rect_px": [600.0, 500.0, 700.0, 600.0]}
    msg = _error(obstacles=[good, good, {"rect_px": [1.0, 2.0, 0.0, 3.0]}])
    assert msg.startswith("test: obstacles[2]: rect_px: need u1 > u0")


def test_valid_obstacles_resolve_to_polygons() -> None:
    s = _parse(
        obstacles=[
            {"name": "box", "rect_px": [600.0, 500.0, 700.0, 600.0]},
            {"polygon_px": [[100.0, 600.0], [200.0, 600.0], [150.0, 650.0]]},
        ]
    )
    assert len(s.obstacles) == 2
    np.testing.assert_array_equal(s.obstacles[0], [[600, 500], [700, 500], [700, 600], [600, 600]])
    np.testing.assert_array_equal(s.obstacles[1], [[100, 600], [200, 600], [150, 650]])


@pytest.mark.parametrize("index", [0, 1])
def test_a_path_through_an_obstacle_is_refused(index: int) -> None:
    blocking = {"rect_px": [580.0, 250.0, 640.0, 350.0]}
    other = {"polygon_px": [[100.0, 600.0], [200.0, 600.0], [150.0, 650.0]]}
    obstacles = [blocking, other] if index == 0 else [other, blocking]
    msg = _error(obstacles=obstacles)
    assert msg.startswith(f"test: obstacles[{index}]: the reference passes through it")


@pytest.mark.parametrize(
    ("robot", "field"),
    [
        ({"start_px": [650.0, 550.0]}, "robot.start_px"),
        ({"start_px": None, "start_m": [0.0, 0.0]}, "robot.start_m"),
        ({"start_px": None}, "robot.start_px"),
    ],  # the default start: the image centre
    ids=["start_px", "start_m", "default"],
)
def test_a_start_inside_an_obstacle_is_refused(robot: dict[str, Any], field: str) -> None:
    data = _data(
        obstacles=[
            {"polygon_px": [[100.0, 600.0], [200.0, 600.0], [150.0, 650.0]]},
            {"rect_px": [600.0, 330.0, 700.0, 560.0]},
        ]
    )
    data["robot"] = {k: v for k, v in robot.items() if v is not None}
    with pytest.raises(ConfigError, match=rf"^test: {field}: the start is inside obstacles\[1\]$"):
        parse_scenario(data, source="test")


# ----------------------------------------------------------------------------- controller


@pytest.mark.parametrize("kind", ["pure_pursuit", "stanley"])
@pytest.mark.parametrize("reference", ["circle", "ellipse", "figure8"])
def test_baselines_need_a_path(kind: str, reference: str) -> None:
    data = {"reference": {"kind": reference}, "controller": {"kind": kind}}
    with pytest.raises(ConfigError, match=rf"^test: controller.kind: {kind} follows paths only"):
        parse_scenario(data, source="test")


@pytest.mark.parametrize("kind", ["flatness", "pure_pursuit", "stanley"])
def test_every_controller_accepts_a_path(kind: str) -> None:
    assert _parse(controller={"kind": kind}).config.controller.kind == kind


def test_an_unknown_controller_kind() -> None:
    msg = _error(controller={"kind": "mpc"})
    assert msg.startswith("test: controller.kind: must be one of")


# ----------------------------------------------------------------------------- feasibility


def test_a_speed_too_fast_for_the_robot_is_refused_with_parameter_timing() -> None:
    msg = _error(reference={"speed_px_s": 500.0, "timing": "parameter"})
    assert msg.startswith("test: reference.speed_px_s: the reference needs up to ")
    assert "above robot.max_speed_mps = 0.5; lower it" in msg
    # the same speed is feasible for a faster robot
    fast = _parse(
        reference={"speed_px_s": 500.0, "timing": "parameter"}, robot={"max_speed_mps": 3.0}
    )
    assert fast.is_path


@pytest.mark.parametrize("speed", [500.0, "max"])
def test_a_speed_too_fast_for_the_robot_runs_slower_with_arc_length_timing(speed: Any) -> None:
    """Arc-length timing slows down where the limits need (pixelpath.path.timing), not refused."""
    from pixelpath.control import RobotLimits
    from pixelpath.runtime.tasks import PathTask, speed_profile

    s = _parse(reference={"speed_px_s": speed})
    assert s.path is not None
    profile = speed_profile(PathTask(s.path, speed), s.exact_image_model(), RobotLimits())
    assert profile is not None
    assert profile.ground_speed_mps.max() <= 0.9 * 0.5 * (1 + 1e-9)
    assert profile.slowest().limit in ("speed", "turn", "accel")


def test_max_needs_arc_length_timing() -> None:
    msg = _error(reference={"speed_px_s": "max", "timing": "parameter"})
    assert 'speed_px_s = "max" needs timing = "arc_length"' in msg


def test_a_speed_too_slow_for_the_speed_floor_is_refused() -> None:
    msg = _error(reference={"speed_px_s": 1.0})
    assert msg.startswith("test: reference.speed_px_s: the reference slows to ")
    assert "below twice controller.min_speed_mps = 0.02" in msg


def test_a_path_that_doubles_back_is_refused_or_runs() -> None:
    data = _data(
        reference={"waypoints_px": [[300.0, 300.0], [600.0, 300.0], [300.0, 300.0]]},
        run={"duration_s": 30.0},
    )
    try:
        s = parse_scenario(data, source="test")
    except ConfigError as exc:
        assert "reference.waypoints_px" in str(exc)
        return
    with np.errstate(all="ignore"):
        result = simulate(s)
    assert np.all(np.isfinite(result.trace["u_ref_px"]))
