"""The simulated camera network: the corridor example against one wide camera, the referee, the
trace's camera column, and the scenario's [[cameras]] checks (docs/math.md §9)."""

from __future__ import annotations

import itertools
import tomllib
from typing import Any

import numpy as np
import pytest

from pixelpath.errors import ConfigError
from pixelpath.io.run_files import trace_csv
from pixelpath.scenario import example_text, load_example, parse_scenario
from pixelpath.sim.network_metrics import (
    floor_cross_track_m,
    handoff_jumps,
    single_view_equivalent,
)
from pixelpath.sim.world import prepare, simulate


@pytest.fixture(scope="module")
def corridor() -> Any:
    s = load_example("corridor")
    return s, simulate(s)


def test_the_corridor_robot_arrives_through_two_handoffs_each_once(corridor: Any) -> None:
    _, r = corridor
    assert r.status == "arrived"
    cams = r.trace.camera.tolist()
    switches = [(a, b) for a, b in itertools.pairwise(cams) if a != b]
    assert switches == [("left", "middle"), ("middle", "right")]
    assert r.metrics["handoffs"] == 2
    csv = trace_csv(r).splitlines()
    assert csv[0].endswith(",camera") and csv[1].endswith(",left") and csv[-1].endswith(",right")


def test_the_corridor_tracks_as_well_as_one_wide_camera(corridor: Any) -> None:
    """RMS floor cross-track (after 5 s) within 1.3x of the same floor path seen by one camera
    wide enough for the whole corridor, at the same floor resolution and pixel noise."""
    s, r = corridor
    wide = single_view_equivalent(s)
    assert wide.network is None and wide.width_px > 3 * 1280 * 0.8
    rw = simulate(wide)
    assert rw.status == "arrived"
    rms = []
    for res in (r, rw):
        e = floor_cross_track_m(res)
        rms.append(float(np.sqrt(np.mean(e[res.trace["t_s"] > 5.0] ** 2))))
    assert rms[0] <= 1.3 * rms[1]
    assert rms[0] < 0.002  # m: and small in itself


def test_the_command_does_not_jump_at_a_handoff(corridor: Any) -> None:
    """At each hand-off the speed and turn rate change by no more than the frame-to-frame changes
    of steady driving do (their 99th percentile; benchmarks/bench_network.py has the numbers)."""
    _, r = corridor
    j = handoff_jumps(r)
    assert len(j.frames) == 2
    assert np.all(j.speed_jump_mps <= np.percentile(j.speed_steps_mps, 99))
    assert np.all(j.turn_jump_radps <= np.percentile(j.turn_steps_radps, 99))


def test_left_view_means_seen_by_no_camera() -> None:
    """The referee: outside the home image but inside another camera's is still in view."""
    sim = prepare(load_example("corridor"))
    world = sim.world
    robot = world.robots[0]
    robot.poses.append(np.array([5.0, 0.0, 0.0]))  # only the middle and right cameras see it
    world._judge()
    assert robot.ending is None
    robot.poses.append(np.array([5.0, 3.0, 0.0]))  # beside the corridor: no camera sees it
    world._judge()
    assert robot.ending == "left_view"


def _bad(edit: Any) -> str:
    doc = tomllib.loads(example_text("corridor"))
    edit(doc)
    with pytest.raises(ConfigError) as exc:
        parse_scenario(doc, "corridor.toml")
    return str(exc.value)


def test_the_cameras_tables_are_checked_with_one_line_errors() -> None:
    msg = _bad(lambda d: d["robot"].update(camera="nope"))
    assert msg.startswith("corridor.toml: robot.camera: no camera named 'nope'")
    msg = _bad(lambda d: d["reference"].update(camera=["left", "left"]))
    assert "reference.camera: give one camera, or one per waypoint (7), got 2" in msg
    msg = _bad(lambda d: d["reference"]["waypoints_px"].__setitem__(3, [2000.0, 10.0]))
    assert "reference.waypoints_px[3]: [2000, 10] is outside camera 'middle'" in msg
    msg = _bad(lambda d: d["cameras"][1].update(name="left"))
    assert "cameras[1].name: 'left' is already cameras[0]'s" in msg
    msg = _bad(lambda d: d["cameras"][2].update(origin_m=[30.0, 0.0]))
    assert "share no overlap" in msg
    msg = _bad(lambda d: d.update(camera={"focal_px": 900.0}))
    assert "give [camera] for one camera, or [[cameras]] tables, not both" in msg
    msg = _bad(lambda d: d["handoff"].update(hysteresis_px=-1.0))
    assert "handoff.hysteresis_px: must be > 0" in msg
    msg = _bad(lambda d: d.update(obstacles=[{"rect_px": [0.0, 0.0, 10.0, 10.0]}]))
    assert msg == "corridor.toml: obstacles: with [[cameras]], not supported (yet)"
    msg = _bad(lambda d: d.update(markers={"height_m": 1.6}, sensing={"mode": "rendered"}))
    assert "markers.height_m: must be < half the height of camera 'left' (1.5 m), got 1.6" in msg
    msg = _bad(lambda d: d["cameras"][0].update(tilt_deg=70.0))
    assert "cameras[0].tilt_deg" in msg

    def no_cameras(d: Any) -> None:
        d.pop("cameras")
        d["reference"].pop("camera")
        d["robot"].pop("camera")

    assert "handoff: needs a camera network" in _bad(no_cameras)


def test_a_waypoint_past_the_home_horizon_is_refused() -> None:
    def away(d: Any) -> None:  # home looks sideways and steeply: the corridor's end is behind it
        d["cameras"][0].update(tilt_deg=45.0, yaw_deg=90.0, origin_m=[2.0, 0.0])
        d["robot"]["start_m"] = [1.8, 0.0]

    msg = _bad(away)
    assert msg == (
        "corridor.toml: reference.waypoints_px[6]: seen by 'right' but past the horizon of the "
        "robot's home camera 'left'; give the robot a home camera that looks towards it"
    )


@pytest.mark.slow
def test_rendered_cameras_hand_the_robot_over_by_its_marker() -> None:
    """Every camera renders its own frame and tracks the marker by id: the robot crosses from the
    left camera into the middle one, handed off once, and arrives on the path."""
    doc = tomllib.loads(example_text("corridor"))
    doc["sensing"]["mode"] = "rendered"
    ref = doc["reference"]
    ref["waypoints_px"] = [[696.2, 466.7], [1204.6, 290.8], [643.4, 448.4]]
    ref["camera"] = ["left", "left", "middle"]
    doc["robot"].update(start_m=[0.2, -0.35], heading_deg=20.0)
    doc["run"]["duration_s"] = 25.0
    s = parse_scenario(doc, "rendered corridor")
    assert s.tracked_height_m == s.config.markers.height_m
    r = simulate(s)
    assert r.status == "arrived"
    cams = r.trace.camera.tolist()
    assert [(a, b) for a, b in itertools.pairwise(cams) if a != b] == [("left", "middle")]
    e = floor_cross_track_m(r)
    assert float(np.sqrt(np.mean(e[r.trace["t_s"] > 5.0] ** 2))) < 0.003  # m
    j = handoff_jumps(r, settle_s=3.0)
    assert j.speed_jump_mps[0] <= np.percentile(j.speed_steps_mps, 99)
    assert j.turn_jump_radps[0] <= np.percentile(j.turn_steps_radps, 99)


def test_two_robots_in_different_cameras_pass_each_other() -> None:
    """Robots controlled in different images at once (one controller group per camera): one
    drives the corridor left to right, the other right to left, each handed off at each boundary."""
    net = load_example("corridor").network
    assert net is not None
    doc = tomllib.loads(example_text("corridor"))
    for key in ("robot", "reference"):
        doc.pop(key)
    xs = np.linspace(-1.2, 8.0, 6)

    def entry(name: str, cam: str, y: float, reverse: bool) -> dict[str, Any]:
        floor = np.stack([xs[::-1] if reverse else xs, np.full(6, y)], axis=-1)
        # each waypoint clicked in a camera that sees it
        seen_by = [next(c for c in net.cameras if c.sees(p[None])[0]) for p in floor]
        px = [c.ground_to_image.apply(p).tolist() for c, p in zip(seen_by, floor, strict=True)]
        return {
            "name": name,
            "camera": cam,
            "start_m": floor[0].tolist(),
            "heading_deg": 180.0 if reverse else 0.0,
            "reference": {
                "kind": "waypoints",
                "waypoints_px": px,
                "camera": [c.name for c in seen_by],
                "speed_px_s": 70.0,
            },
        }

    doc["robots"] = [
        entry("east", "left", 0.5, False),
        entry("west", "right", -0.5, True),
    ]
    r = simulate(parse_scenario(doc, "two"))
    assert r.statuses == {"east": "arrived", "west": "arrived"}
    for name, expect in (
        ("east", [("left", "middle"), ("middle", "right")]),
        ("west", [("right", "middle"), ("middle", "left")]),
    ):
        cams = r.trace.for_robot(name).camera.tolist()
        assert [(a, b) for a, b in itertools.pairwise(cams) if a != b] == expect
