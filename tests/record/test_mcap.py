"""Recordings: the MCAP opens with the mcap reader, carries the documented channels, and a replay
reproduces every recorded command bit for bit."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("foxglove")
pytest.importorskip("mcap")

from mcap.reader import make_reader

from pixelpath.record.mcap import CHANNELS, Recorder
from pixelpath.record.ports import RecordingPorts
from pixelpath.record.replay import read_recording, replay
from pixelpath.records import LoopOutput
from pixelpath.runtime import run
from pixelpath.scenario import load_example
from pixelpath.sim.world import loop_from_scenario, prepare
from pixelpath.vision.detect import Detections


class _Flaky:
    """The simulator's ports with a dropped frame every 7th step and a link failure at step 40."""

    def __init__(self, world: object) -> None:
        self.world = world
        self.k = 0

    def read(self, t_s: float, predicted_px: np.ndarray) -> object:
        self.k += 1
        reading = self.world.read(t_s, predicted_px)  # type: ignore[attr-defined]
        return None if self.k % 7 == 0 else reading

    def send(self, output: LoopOutput) -> None:
        self.world.send(output)  # type: ignore[attr-defined]

    def stop_all(self) -> None:
        pass

    def failures(self) -> list[tuple[str, str]]:
        return [("robot", "link: test")] if self.k == 40 else []


def _record(path: Path, *, image: bool) -> int:
    scenario = load_example("waypoints")
    sim = prepare(scenario)
    flaky = _Flaky(sim.world)
    frame = np.full((72, 128, 3), 200, np.uint8)
    det = Detections(np.array([3]), np.array([[[1.0, 1.0], [9.0, 1.0], [9.0, 9.0], [1.0, 9.0]]]))
    path_px = {"robot": np.array([[0.0, 0.0], [50.0, 40.0]])}
    with Recorder(
        path, config_toml="[camera]\n", calibration_json="{}", image_every=3, paths_px=path_px
    ) as rec:
        ports = RecordingPorts(
            rec,
            flaky,
            flaky,
            loop=sim.loop,
            frame_of=(lambda: (0.0, frame, det)) if image else None,
        )
        run(
            sim.loop,
            ports.source,
            ports.actuator,
            sim.clock,
            until=lambda o: flaky.k >= 120,
            on_step=ports.on_step,
        )
    return flaky.k


def test_replay_reproduces_every_command_bit_for_bit(tmp_path: Path) -> None:
    path = tmp_path / "run.mcap"
    steps = _record(path, image=False)
    recording = read_recording(path)
    assert len(recording.ticks) == steps
    assert sum(not t["frame"] for t in recording.ticks) == steps // 7
    kinds = {e["kind"] for e in recording.events}
    assert "link_failed" in kinds
    scenario = load_example("waypoints")
    result = replay(recording, loop_from_scenario(scenario, scenario.exact_image_model()))
    assert result.identical and result.outputs_identical and result.first_mismatch is None
    assert np.any(result.replayed[:, 0, 0] > 0)  # the robot drove
    assert result.replayed.tobytes() == result.recorded.tobytes()


def test_a_replay_that_differs_in_the_last_bit_is_caught(tmp_path: Path) -> None:
    path = tmp_path / "run.mcap"
    _record(path, image=False)
    recording = read_recording(path)
    k = next(i for i, t in enumerate(recording.ticks) if i > 30 and t["measurements"])
    m = recording.ticks[k]["measurements"][0]
    m["u_px"] = float(np.nextafter(m["u_px"], np.inf))  # one ulp
    scenario = load_example("waypoints")
    result = replay(recording, loop_from_scenario(scenario, scenario.exact_image_model()))
    assert not result.identical and result.first_mismatch is not None
    assert k <= result.first_mismatch <= k + 3  # from that step on (the observer's latency)


def test_the_file_carries_the_documented_channels_and_schemas(tmp_path: Path) -> None:
    path = tmp_path / "run.mcap"
    steps = _record(path, image=True)
    with path.open("rb") as f:
        reader = make_reader(f)
        summary = reader.get_summary()
        assert summary is not None
        topics = {c.topic: summary.schemas[c.schema_id] for c in summary.channels.values()}
    assert set(topics) == set(CHANNELS)
    for topic, schema in topics.items():
        assert schema.name == CHANNELS[topic]
        assert schema.encoding == (
            "protobuf" if schema.name.startswith("foxglove.") else "jsonschema"
        )
    recording = read_recording(path)
    counts = {t: v[3] for t, v in recording.topics.items()}
    assert counts["/pixelpath/detections"] == counts["/pixelpath/tick"] - steps // 7
    assert counts["/camera/image"] == counts["/camera/annotations"]
    assert counts["/camera/image"] == -(-counts["/pixelpath/detections"] // 3)
    assert recording.config["config_toml"] == "[camera]\n"


def test_a_file_that_is_not_a_recording_is_one_line(tmp_path: Path) -> None:
    bad = tmp_path / "bad.mcap"
    bad.write_bytes(b"not an mcap file at all")
    with pytest.raises(Exception, match="not a readable MCAP recording") as info:
        read_recording(bad)
    assert "\n" not in str(info.value)


def test_the_live_view_serves_on_loopback(tmp_path: Path) -> None:
    import socket

    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = int(s.getsockname()[1])
    rec = Recorder(None, config_toml="", calibration_json=None, foxglove_server=True, port=port)
    try:
        with socket.create_connection(("127.0.0.1", port), timeout=5):
            pass  # the Foxglove WebSocket server accepts connections on 127.0.0.1
    finally:
        rec.close()
