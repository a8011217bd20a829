"""Vision in the closed loop: rendered sensing, a swaying camera with landmarks, the run video, and
the scenario's vision fields.

Observed when these tests were written (1280x720, 30 Hz; "RMS" is the metric
``rms_error_after_convergence_px``, the cross-track error once it stays below 2 px):

* the full demo (120 s budget, arrives after ~52 s, ~1565 frames): analytic 0.234 px, rendered
  0.184 px, in 25-34 s of wall time for the rendered run (0.8 s analytic) — too slow for the suite,
  so the test uses its first four waypoints (start off the path, past the crate, arrival):
  analytic 0.408 px, rendered 0.347 px, 9 s;
* a 3° sway with 1° roll (8 s period) over a path kept 150 px inside the image, five landmarks,
  analytic sensing: fixed camera 0.305 px, swaying and stabilised 0.306 px (also with 2 mm/s of
  drift), swaying without stabilisation 34 px after 10 s and it never arrives;
* the same with rendered sensing on the first four waypoints: fixed 0.349 px, swaying 0.342 px
  (after 10 s: 0.027 px and 0.030 px), 8 s and 10 s of wall time.
"""

from __future__ import annotations

import tomllib
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from pixelpath.cli import main
from pixelpath.errors import ConfigError, VisionError
from pixelpath.geometry import ImageModel, apply_homography
from pixelpath.io.run_files import camera_json
from pixelpath.scenario import Scenario, example_text, parse_scenario
from pixelpath.sim import world
from pixelpath.sim.world import RunResult, simulate

cv2 = pytest.importorskip("cv2")

SWAY = {"kind": "sway", "sway_amplitude_deg": 3.0, "roll_amplitude_deg": 1.0, "period_s": 8.0}
LANDMARKS = [
    {"id": 10 + i, "center_px": c, "size_m": 0.12}
    for i, c in enumerate([[170, 150], [1110, 150], [1110, 610], [170, 610], [640, 110]])
]
# a path kept ~150 px inside the image, so a 3° sway never pushes the robot out of the frame
INNER_START = [300, 560]
INNER_WAYPOINTS = [[330, 500], [450, 450], [600, 480], [760, 400], [900, 300], [1000, 330]]


def _demo(**sections: Any) -> dict[str, Any]:
    """The demo scenario as a dict, with whole sections or keys overridden."""
    data = tomllib.loads(example_text("demo"))
    for key, value in sections.items():
        if isinstance(value, dict):
            data[key] = {**data.get(key, {}), **value}
        else:
            data[key] = value
    return data


def _short_demo(**sections: Any) -> Scenario:
    """The demo's first four waypoints: same start off the path, camera, obstacles and speeds."""
    data = _demo(**sections)
    data["reference"]["waypoints_px"] = data["reference"]["waypoints_px"][:4]
    return parse_scenario(data, source="short demo")


def _inner(*, moving: bool, n_waypoints: int = 6, **sections: Any) -> Scenario:
    data = _demo(**{"obstacles": [], "landmarks": LANDMARKS, **sections})
    data["robot"]["start_px"] = INNER_START
    data["reference"]["waypoints_px"] = INNER_WAYPOINTS[:n_waypoints]
    data["run"]["duration_s"] = 60.0
    if moving:
        data["camera"]["motion"] = {**SWAY, **data["camera"].get("motion", {})}
    return parse_scenario(data, source="inner")


def _rms(result: RunResult) -> float:
    value = result.metrics["rms_error_after_convergence_px"]
    assert value is not None, f"never converged ({result.status})"
    return float(value)


def _tail_rms(result: RunResult, after_s: float) -> float:
    t, err = result.trace["t_s"], result.trace["error_px"]
    return float(np.sqrt(np.mean(err[t >= after_s] ** 2)))


# ---------------------------------------------------------------------- rendered sensing
@pytest.fixture(scope="module")
def short_demo_runs() -> dict[str, RunResult]:
    return {
        mode: simulate(_short_demo(sensing={"mode": mode})) for mode in ("analytic", "rendered")
    }


@pytest.mark.slow
def test_rendered_sensing_converges_and_arrives_like_analytic(
    short_demo_runs: dict[str, RunResult],
) -> None:
    analytic, rendered = short_demo_runs["analytic"], short_demo_runs["rendered"]
    assert analytic.status == rendered.status == "arrived"
    m = rendered.metrics
    assert m["convergence_time_s"] is not None and m["convergence_time_s"] < 15.0
    assert m["final_goal_distance_px"] <= 3.0
    assert m["measurement_fraction"] > 0.98
    assert _rms(rendered) <= 2.0 * _rms(analytic)
    # the measurements really come from the images: not the analytic camera's 0.5 px noise
    tr = rendered.trace
    seen = np.isfinite(tr["u_meas_px"])
    residual = np.hypot(
        tr["u_meas_px"][seen] - tr["u_px"][seen], tr["v_meas_px"][seen] - tr["v_px"][seen]
    )
    assert 0.0 < np.median(residual) < 0.3


def test_rendered_sensing_tracks_the_marker_plane() -> None:
    """The controller's model, the start and the error use the marker plane, not the floor."""
    analytic = _short_demo()
    rendered = _short_demo(sensing={"mode": "rendered"}, markers={"height_m": 0.08})
    cam = rendered.camera
    assert cam is not None and rendered.tracked_height_m == 0.08
    marker_plane = cam.plane_to_image(0.08)
    assert rendered.tracked_to_image.approx_equal(marker_plane)
    assert rendered.ground_to_image.approx_equal(cam.ground_to_image)
    expected = ImageModel.from_ground_to_image(marker_plane, rendered.image_center_px)
    np.testing.assert_allclose(rendered.exact_image_model().theta, expected.theta, rtol=1e-12)
    assert not np.allclose(rendered.exact_image_model().theta, analytic.exact_image_model().theta)
    # robot.start_px is where the marker is seen: the axle is elsewhere on the floor
    start_px = np.array(rendered.config.robot.start_px)
    np.testing.assert_allclose(marker_plane.apply(rendered.start_pose[:2]), start_px, atol=1e-9)
    assert np.hypot(*(cam.ground_to_image.apply(rendered.start_pose[:2]) - start_px)) > 1.0


# ---------------------------------------------------------------------- moving camera
MOTIONS = {
    "sway": {},
    "sway_and_drift": {"sway_amplitude_deg": 2.0, "drift_mps": 0.002, "drift_heading_deg": 45.0},
}


@pytest.mark.parametrize("motion", list(MOTIONS))
def test_a_swaying_camera_is_as_good_as_a_fixed_one_when_stabilised(motion: str) -> None:
    over = {"camera": {"motion": MOTIONS[motion]}}
    fixed = simulate(_inner(moving=False))
    stabilised = simulate(_inner(moving=True, **over))
    unstabilised = simulate(_inner(moving=True, sensing={"stabilize": False}, **over))
    assert fixed.status == stabilised.status == "arrived"
    assert stabilised.metrics["measurement_fraction"] == 1.0
    assert _rms(stabilised) <= 1.5 * _rms(fixed)
    assert _tail_rms(stabilised, 10.0) <= 1.5 * _tail_rms(fixed, 10.0)
    # without stabilisation the controller chases the swaying image of the robot
    assert unstabilised.status != "arrived"
    assert _tail_rms(unstabilised, 10.0) >= 3.0 * _tail_rms(fixed, 10.0)


def test_stabilisation_is_on_by_default_only_when_the_camera_moves() -> None:
    assert _inner(moving=True).stabilizes
    assert not _inner(moving=False).stabilizes
    assert not _inner(moving=True, sensing={"stabilize": False}).stabilizes
    assert _inner(moving=False, sensing={"stabilize": True}).stabilizes


def test_the_analytic_fixed_camera_draws_exactly_as_before() -> None:
    """The default sensor is the analytic camera itself: same draws, so seeds keep their traces."""
    s = _short_demo()
    sensor = world.make_sensor(s, world.AnalyticCamera(s.ground_to_image, 1280, 720, 0.5, 0.1))
    assert isinstance(sensor, world.AnalyticSensor)
    a, b = np.random.default_rng(3), np.random.default_rng(3)
    for k in range(20):
        pose = np.array([0.01 * k, 0.2, 0.0])
        got = sensor.measure(k / 30.0, pose, a, predicted_px=np.zeros(2))
        want = sensor.camera.measure(pose, b)
        np.testing.assert_array_equal(got, want)
    assert a.random() == b.random()


@pytest.fixture(scope="module")
def inner_rendered() -> dict[str, RunResult]:
    short = {"n_waypoints": 4, "sensing": {"mode": "rendered"}}
    return {
        "fixed": simulate(_inner(moving=False, **short)),
        "sway": simulate(_inner(moving=True, **short)),
    }


@pytest.mark.slow
def test_rendered_swaying_camera_with_landmarks(inner_rendered: dict[str, RunResult]) -> None:
    fixed, sway = inner_rendered["fixed"], inner_rendered["sway"]
    assert fixed.status == sway.status == "arrived"
    assert sway.metrics["measurement_fraction"] > 0.98
    assert _rms(sway) <= 1.5 * _rms(fixed)
    assert _tail_rms(sway, 10.0) <= 1.5 * _tail_rms(fixed, 10.0)


def test_the_rendered_sensor_stabilises_and_gates() -> None:
    s = _inner(moving=True, sensing={"mode": "rendered"})
    sensor = world.make_sensor(s, world.AnalyticCamera(s.tracked_to_image, 1280, 720))
    assert isinstance(sensor, world.RenderedSensor)
    assert sensor.stabilizer is not None
    # built from what the detector saw in the t = 0 frame: every landmark, near its true corners
    assert sorted(sensor.stabilizer.landmark_ids) == [lm["id"] for lm in LANDMARKS]
    cam = s.camera
    assert cam is not None
    truth_corners = np.array([cam.ground_to_image.apply(lm.corners_m()) for lm in s.landmarks])
    order = [sensor.stabilizer.landmark_ids.index(lm.marker_id) for lm in s.landmarks]
    err = np.linalg.norm(sensor.stabilizer.reference_px[order] - truth_corners, axis=-1)
    assert err.max() < 0.5
    pose = np.array([*s.start_pose[:2], 0.7])
    truth = s.tracked_to_image.apply(pose[:2])
    rng = np.random.default_rng(0)
    t = 2.0  # the view has swayed by tens of pixels by now
    assert sensor.motion is not None
    swayed = sensor.motion.plane_to_image(t, s.tracked_height_m).apply(pose[:2])
    assert np.hypot(*(swayed - truth)) > 20.0
    meas = sensor.measure(t, pose, rng, predicted_px=truth)
    assert np.hypot(*(meas - truth)) < 0.5
    assert sensor.last_frame is not None and sensor.last_frame.shape == (720, 1280)
    gated = sensor.measure(t, pose, rng, predicted_px=truth + np.array([0.0, 80.0]))
    assert np.all(np.isnan(gated))
    assert sensor.stats.gated == 1 and sensor.stats.measured == 1


# ---------------------------------------------------------------------- video
def _read_video(path: Path) -> tuple[int, tuple[int, ...]]:
    cap = cv2.VideoCapture(str(path))
    assert cap.isOpened()
    n, shape = 0, ()
    while True:
        ok, frame = cap.read()
        if not ok:
            break
        n, shape = n + 1, frame.shape
    cap.release()
    return n, shape


@pytest.mark.parametrize("mode", ["analytic", "rendered"])
def test_simulate_writes_the_camera_view(tmp_path: Path, mode: str) -> None:
    s = _short_demo(sensing={"mode": mode}, run={"duration_s": 1.5})
    out = tmp_path / "run.mp4"
    result = simulate(s, video=out)
    assert _read_video(out) == (len(result.trace), (720, 1280, 3))
    assert [p.name for p in tmp_path.iterdir()] == ["run.mp4"]
    if mode == "analytic":  # the video has its own noise: the run is the same without it
        plain = simulate(s)
        for name in result.trace.columns:
            np.testing.assert_array_equal(result.trace[name], plain.trace[name])
    else:  # the trace's true positions are the marker centre's, and camera.json says so
        cam = camera_json(result)
        assert cam["tracked_height_m"] == s.config.markers.height_m
        xy = np.stack([result.trace["x_m"], result.trace["y_m"]], axis=-1)
        uv = np.stack([result.trace["u_px"], result.trace["v_px"]], axis=-1)
        np.testing.assert_allclose(apply_homography(cam["tracked_to_image"], xy), uv, atol=1e-9)


def test_a_failed_run_leaves_no_video(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    from pixelpath.sim import video as video_mod

    calls = {"n": 0}
    add = video_mod.RunVideo.add

    def failing(self: Any, *args: Any, **kwargs: Any) -> None:
        calls["n"] += 1
        if calls["n"] == 5:
            raise RuntimeError("boom")
        add(self, *args, **kwargs)

    monkeypatch.setattr(video_mod.RunVideo, "add", failing)
    with pytest.raises(RuntimeError, match="boom"):
        simulate(_short_demo(run={"duration_s": 1.0}), video=tmp_path / "run.mp4")
    assert list(tmp_path.iterdir()) == []
    with pytest.raises(VisionError, match="does not exist"):
        simulate(_short_demo(run={"duration_s": 1.0}), video=tmp_path / "nope" / "run.mp4")


def test_cli_sim_video(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    scenario = tmp_path / "short.toml"
    text = example_text("demo").replace("duration_s = 120", "duration_s = 2")
    assert "duration_s = 2\n" in text
    scenario.write_text(text)
    video = tmp_path / "view.mp4"
    code = main(["sim", str(scenario), "--out", str(tmp_path / "out"), "--video", str(video)])
    assert code == 0
    assert _read_video(video) == (60, (720, 1280, 3))
    assert str(video) in capsys.readouterr().out


def test_the_run_video_stays_trackable(tmp_path: Path) -> None:
    """The overlays never cover the robot's marker: `pixelpath track` reads the sim's own video."""
    scenario = tmp_path / "short.toml"
    text = example_text("circle").replace("duration_s = 60", "duration_s = 8")
    assert "duration_s = 8\n" in text
    scenario.write_text(text)
    video = tmp_path / "view.mp4"
    assert (
        main(["sim", str(scenario), "--out", str(tmp_path / "o"), "--video", str(video), "--quiet"])
        == 0
    )
    assert main(["track", str(video), "--out", str(tmp_path / "t"), "--quiet"]) == 0
    rows = (tmp_path / "t" / "detections.csv").read_text().splitlines()[1:]
    assert len(rows) >= 0.95 * 240  # one detection in (nearly) every one of the 240 frames


# ---------------------------------------------------------------------- scenario validation
def _error(data: dict[str, Any]) -> str:
    with pytest.raises(ConfigError) as info:
        parse_scenario(data, source="test")
    msg = str(info.value)
    assert "\n" not in msg and msg.startswith("test: ")
    return msg.removeprefix("test: ")


def _moving(**sections: Any) -> dict[str, Any]:
    data = _demo(**{"landmarks": LANDMARKS, **sections})
    data["robot"]["start_px"] = INNER_START
    data["reference"]["waypoints_px"] = INNER_WAYPOINTS
    data["obstacles"] = []
    data["camera"]["motion"] = {**SWAY, **data["camera"].get("motion", {})}
    return data


G = [[400.0, 0.0, 640.0], [0.0, -400.0, 360.0], [0.0, 0.0, 1.0]]


def _lm(i: int, **over: Any) -> list[dict[str, Any]]:
    out = [dict(lm) for lm in LANDMARKS]
    out[i].update(over)
    return out


CASES: list[tuple[str, dict[str, Any], str]] = [
    (
        "landmark id is the robot's",
        _moving(landmarks=_lm(0, id=0)),
        "landmarks[0].id: 0 is the robot's marker id (markers.id)",
    ),
    (
        "three landmarks with a moving camera",
        _moving(landmarks=LANDMARKS[:3]),
        "landmarks: stabilisation (camera.motion) needs at least 4 landmarks, got 3",
    ),
    (
        "stabilize without landmarks",
        _demo(sensing={"stabilize": True}),
        "landmarks: stabilisation (sensing.stabilize = true) needs at least 4 landmarks, got 0",
    ),
    (
        "motion with a homography camera",
        {"camera": {"ground_to_image": G, "motion": SWAY}, "reference": {"kind": "circle"}},
        "camera.motion: needs the physical camera",
    ),
    (
        "rendered with a homography camera",
        {
            "camera": {"ground_to_image": G},
            "reference": {"kind": "circle"},
            "sensing": {"mode": "rendered"},
        },
        'sensing.mode: "rendered" needs the physical camera',
    ),
    (
        "stabilize with a homography camera",
        {
            "camera": {"ground_to_image": G},
            "reference": {"kind": "circle"},
            "sensing": {"stabilize": True},
        },
        "sensing.stabilize: needs the physical camera",
    ),
    (
        "robot marker too small",
        _demo(sensing={"mode": "rendered"}, markers={"size_m": 0.03}),
        "markers.size_m: the robot's marker is only",
    ),
    (
        "landmark too small",
        _moving(sensing={"mode": "rendered"}, landmarks=_lm(1, size_m=0.03)),
        "landmarks[1].size_m: only",
    ),
    (
        "unknown dictionary",
        _demo(markers={"dictionary": "DICT_9X9_50"}),
        "markers.dictionary: must be one of",
    ),
    (
        "id outside the dictionary",
        _demo(markers={"id": 50}),
        "markers.id: must be < 50 for DICT_5X5_50",
    ),
    (
        "plate too small for the marker",
        _demo(markers={"size_m": 0.15}),
        "markers.body_radius_m: must be > ",
    ),
    (
        "landmark outside the image",
        _moving(landmarks=_lm(2, center_px=[1275, 600])),
        "landmarks[2]: not wholly inside the 1280x720 reference image",
    ),
    (
        "duplicate landmark ids",
        _moving(landmarks=_lm(3, id=10)),
        "landmarks[3].id: 10 is already used by landmarks[0]",
    ),
    (
        "landmark with two centres",
        _moving(landmarks=_lm(0, center_m=[0.0, 0.0])),
        "landmarks[0]: give exactly one of center_m and center_px",
    ),
    (
        "landmarks leave the view while swaying",
        _moving(
            landmarks=[
                {"id": 10 + i, "center_px": c}
                for i, c in enumerate([[60, 50], [1220, 50], [1220, 670], [60, 670]])
            ]
        ),
        "landmarks: only ",
    ),
    (
        "collinear landmarks",
        _moving(landmarks=[{"id": 10 + i, "center_px": [300 + 150 * i, 360]} for i in range(5)]),
        "landmarks: their centres lie nearly on one line",
    ),
    (
        "unknown motion key",
        _moving(camera={"motion": {**SWAY, "amplitude": 1}}),
        "camera.motion.amplitude: unknown key",
    ),
    (
        "zero sway period",
        _moving(camera={"motion": {**SWAY, "period_s": 0}}),
        "camera.motion.period_s: must be >= 0.1",
    ),
    ("unknown mode", _demo(sensing={"mode": "video"}), "sensing.mode: "),
    ("stabilize not a boolean", _demo(sensing={"stabilize": "yes"}), "sensing.stabilize: "),
]


@pytest.mark.parametrize(("data", "expected"), [c[1:] for c in CASES], ids=[c[0] for c in CASES])
def test_vision_fields_are_validated(data: dict[str, Any], expected: str) -> None:
    msg = _error(data)
    assert msg.startswith(expected), msg
    if expected == "landmarks: only ":
        assert "landmarks stay wholly in view while the camera moves (at t = " in msg


def test_vision_checks_depend_on_the_mode() -> None:
    """A marker too small to detect is fine when nothing detects it (analytic sensing), and the
    valid moving-camera scenario parses."""
    parse_scenario(_demo(markers={"size_m": 0.03}), source="test")
    s = parse_scenario(_moving(), source="test")
    assert s.camera_moves and s.stabilizes and len(s.landmarks) == 5
    # center_px is mapped to the floor through the reference camera
    assert s.camera is not None
    np.testing.assert_allclose(
        s.camera.ground_to_image.apply(s.landmarks[0].center_m),
        LANDMARKS[0]["center_px"],
        atol=1e-9,
    )
