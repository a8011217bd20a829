"""Operator calls in recordings: a run with a task change, a pause, stops and resets made while it
goes (from another thread, as the console makes them) replays bit for bit; the calls are in
``/pixelpath/operator``, which the mcap reader sees with its schema."""

from __future__ import annotations

import json
import subprocess
import sys
import threading
import tomllib
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

pytest.importorskip("foxglove")
pytest.importorskip("mcap")

from mcap.reader import make_reader

from pixelpath.kinematics import step_unicycle
from pixelpath.live.build import live_loop
from pixelpath.live.config import lab_image_model, parse_live_config
from pixelpath.path.quadratic import QuadraticPath
from pixelpath.path.references import CircleReference, EllipseReference, Figure8Reference
from pixelpath.record.mcap import CHANNELS, Recorder
from pixelpath.record.operator import decode_call, decode_task, encode_call, encode_task
from pixelpath.record.ports import RecordingPorts
from pixelpath.record.replay import read_recording, replay
from pixelpath.records import LoopOutput, Measurement, OperatorCall, RobotId
from pixelpath.runtime import CurveTask, PathTask, SteppedClock, run

SIZE = (1280, 720)
CONFIG = """
[camera]
source = "http://127.0.0.1:9/stream.mjpg"
fps = 30.0
[calibration]
source = "lab"
[markers]
size_m = 0.12
body_radius_m = 0.12
[[robots]]
name = "ada"
marker_id = 1
link = { kind = "none" }
task = { kind = "waypoints", waypoints_px = [[300.0, 300.0], [500.0, 270.0], [700.0, 300.0]], speed_px_s = 90.0 }
[[robots]]
name = "bob"
marker_id = 2
link = { kind = "none" }
[lab.camera]
width_px = 1280
height_px = 720
focal_px = 1000.0
height_m = 3.0
tilt_deg = 10.0
"""
STARTS_PX = [(300.0, 300.0), (300.0, 500.0)]


class _World:
    """Exact unicycles on the markers' plane of the lab camera, two frames missing every 29 steps,
    a link failure of bob at step 75."""

    def __init__(self, model: object) -> None:
        self.model = model
        xy = model.to_ground(np.array(STARTS_PX))  # type: ignore[attr-defined]
        self.poses = np.column_stack([xy, np.zeros(2)])
        self.k = 0

    def read(self, t_s: float, predicted_px: np.ndarray) -> list[Measurement] | None:
        self.k += 1
        if self.k % 29 in (0, 1):
            return None  # two frames missing now and then: the second is overdue
        px = self.model.to_image(self.poses[:, :2])  # type: ignore[attr-defined]
        return [Measurement(t_s, r, p) for r, p in zip(("ada", "bob"), px, strict=True)]

    def send(self, output: LoopOutput) -> None:
        c = output.command
        self.poses = step_unicycle(self.poses, c.speed_mps, c.turn_radps, 1 / 30)

    def stop_all(self) -> None:
        pass

    def failures(self) -> list[tuple[RobotId, str]]:
        return [("bob", "test: the link went away")] if self.k == 75 else []


def _path(points: list[list[float]]) -> PathTask:
    return PathTask(QuadraticPath.from_waypoints(points), speed_px_s=70.0)


def _operator(
    loop: object,
    at: dict[int, threading.Event],
    made: dict[int, threading.Event],
    done: threading.Event,
) -> None:
    """The operator, on its own thread: each call once the loop has passed a step (the loop's
    thread waits for the call to be made, so the steps that apply them do not depend on how fast
    the loop runs: the compiled kernels had outrun this thread)."""
    script = [
        (20, lambda: loop.set_task("bob", _path([[300, 500], [450, 520], [600, 480]]))),  # type: ignore[attr-defined]
        (40, lambda: loop.set_task("ada", _path([[420, 280], [520, 380], [640, 420]]))),  # type: ignore[attr-defined]
        (55, lambda: loop.pause("ada")),  # type: ignore[attr-defined]
        (65, lambda: loop.go()),  # type: ignore[attr-defined]
        (90, lambda: loop.stop("ada", "stopped from the test")),  # type: ignore[attr-defined]
        (100, lambda: loop.reset("ada")),  # type: ignore[attr-defined]
        (105, lambda: loop.reset("bob")),  # type: ignore[attr-defined]
        (120, lambda: loop.emergency_stop("test: emergency")),  # type: ignore[attr-defined]
        (130, lambda: loop.reset()),  # type: ignore[attr-defined]
        (135, lambda: loop.set_task("bob", CurveTask(CircleReference((640.0, 460.0), 8.0, radius_px=60.0)))),  # type: ignore[attr-defined]
    ]  # fmt: skip
    for k, call in script:
        at[k].wait(timeout=30)
        call()
        made[k].set()
    done.set()


def _record(path: Path) -> int:
    config = parse_live_config(tomllib.loads(CONFIG), "test")
    model = lab_image_model(config)
    loop = live_loop(config, model, SIZE)
    world = _World(model)
    at = {k: threading.Event() for k in (20, 40, 55, 65, 90, 100, 105, 120, 130, 135)}
    made = {k: threading.Event() for k in at}
    done = threading.Event()
    operator = threading.Thread(target=_operator, args=(loop, at, made, done), daemon=True)
    operator.start()
    steps = {"k": 0}

    def then(out: LoopOutput) -> None:
        steps["k"] += 1
        if steps["k"] in at:
            at[steps["k"]].set()
            made[steps["k"]].wait(timeout=30)

    with Recorder(path, config_toml=CONFIG, calibration_json=None, image_size_px=SIZE) as rec:
        ports = RecordingPorts(rec, world, world, loop=loop, then=then)
        run(loop, ports.source, ports.actuator, SteppedClock(1 / 30, 200), on_step=ports.on_step)
    operator.join(timeout=5)
    assert done.is_set()
    return steps["k"]


@pytest.fixture(scope="module")
def recorded(tmp_path_factory: pytest.TempPathFactory) -> Path:
    path = tmp_path_factory.mktemp("operator") / "run.mcap"
    _record(path)
    return path


def _loop_of(recording: object) -> object:
    config = parse_live_config(tomllib.loads(recording.config["config_toml"]), "recorded")  # type: ignore[attr-defined]
    return live_loop(config, lab_image_model(config), SIZE)


def test_a_run_with_operator_calls_replays_bit_for_bit(recorded: Path) -> None:
    recording = read_recording(recorded)
    calls = [(d["call"], d["robot"]) for d in recording.operator]
    assert calls == [
        ("set_task", "bob"),
        ("set_task", "ada"),
        ("pause", "ada"),
        ("go", None),
        ("link_failed", "bob"),
        ("stop", "ada"),
        ("reset", "ada"),
        ("reset", "bob"),
        ("emergency_stop", None),
        ("reset", None),
        ("set_task", "bob"),
    ]
    ks = [d["k"] for d in recording.operator]
    assert ks == sorted(ks) and ks[0] >= 20  # applied by the steps after the calls
    result = replay(recording, _loop_of(recording))  # type: ignore[arg-type]
    assert result.identical and result.outputs_identical
    v = result.replayed
    assert np.any(v[:, 1, 0] > 0.05) and np.any(v[:, 0, 0] > 0.05)  # both drove
    kinds = {e["kind"] for e in recording.events}
    assert {"paused", "stopped", "link_failed", "emergency_stop", "reset"} <= kinds
    assert "frame_overdue" in kinds


def test_without_its_operator_calls_the_same_recording_does_not_replay(recorded: Path) -> None:
    recording = read_recording(recorded)
    first = recording.operator[0]["k"]
    recording.operator.clear()
    result = replay(recording, _loop_of(recording))  # type: ignore[arg-type]
    assert not result.identical
    assert result.first_mismatch is not None and result.first_mismatch >= first


def test_the_mcap_reader_sees_the_operator_channel_and_its_schema(recorded: Path) -> None:
    with recorded.open("rb") as f:
        reader = make_reader(f)
        summary = reader.get_summary()
        assert summary is not None
        channel = next(c for c in summary.channels.values() if c.topic == "/pixelpath/operator")
        schema = summary.schemas[channel.schema_id]
        docs = [json.loads(m.data) for _, c, m in reader.iter_messages(topics=[channel.topic])]
    assert schema.name == CHANNELS["/pixelpath/operator"] == "pixelpath.Operator"
    assert schema.encoding == "jsonschema" and channel.message_encoding == "json"
    props = json.loads(schema.data)["properties"]
    assert set(props) == {"k", "t_s", "call", "robot", "start", "reason", "task"}
    assert all(set(d) == set(props) for d in docs) and len(docs) == 11
    assert docs[0]["task"]["kind"] == "path" and docs[-1]["task"]["kind"] == "curve"


def test_pixelpath_replay_reproduces_it(recorded: Path) -> None:
    src = str(Path(__file__).resolve().parents[2] / "src")
    rep = subprocess.run(
        [sys.executable, "-m", "pixelpath.cli", "replay", str(recorded)],
        capture_output=True,
        text=True,
        env={"PYTHONPATH": src, "PATH": ""},
        timeout=120,
    )
    assert rep.returncode == 0, rep.stderr
    assert "every command identical" in rep.stdout


coordinate = st.floats(-2000.0, 2000.0, allow_nan=False, allow_subnormal=False)


@settings(max_examples=40, deadline=None)
@given(
    st.lists(st.tuples(coordinate, coordinate), min_size=2, max_size=8),
    st.sampled_from(["midpoint", "linear", "min_energy"]),
    st.one_of(st.just("max"), st.floats(0.5, 500.0)),
)
def test_a_path_task_comes_back_float64_for_float64(
    points: list[tuple[float, float]], end: str, speed: float | str
) -> None:
    try:
        path = QuadraticPath.from_waypoints(points, end=end)  # type: ignore[arg-type]
    except Exception:  # waypoints the path itself refuses (all merged into one)
        return
    task = PathTask(path, speed)  # type: ignore[arg-type]
    call = OperatorCall("set_task", "ada", task, False)
    again = decode_call(json.loads(json.dumps(encode_call(3, 0.1, call))))
    assert again.kind == "set_task" and again.robot == "ada" and again.start is False
    back = again.task
    assert isinstance(back, PathTask)
    assert (back.speed_px_s, back.timing, back.decel_px_s2) == (speed, task.timing, 20.0)
    for name in ("waypoints_px", "waypoint_s", "a2", "a1", "a0", "h", "s0"):
        assert getattr(back.path, name).tobytes() == getattr(path, name).tobytes()
    s = np.linspace(0.0, path.s_max, 17)
    assert back.path.point(s).tobytes() == path.point(s).tobytes()


@pytest.mark.parametrize(
    "ref",
    [
        CircleReference((640.1, 360.3), 7.3, 12.5, 33.0, True, radius_px=99.9),
        EllipseReference((600.0, 300.0), 9.0, semi_axes_px=(210.7, 99.1)),
        Figure8Reference((640.0, 360.0), 11.1, phase_deg=0.1, size_px=(401.3, 180.2)),
    ],
)
def test_a_curve_task_comes_back_equal(ref: object) -> None:
    task = CurveTask(ref)  # type: ignore[arg-type]
    assert decode_task(json.loads(json.dumps(encode_task(task)))) == task
    assert encode_task(None) is None and decode_task(None) is None
