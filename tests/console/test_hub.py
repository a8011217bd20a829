"""The hub between the loop and the browsers: a one-slot mailbox, no lost events, commands."""

from __future__ import annotations

import json
import time
from typing import Any

import numpy as np
import pytest

from pixelpath.console.hub import ConsoleHub, Scene
from pixelpath.console.messages import MessageError, parse_command
from pixelpath.console.plan import ScenarioPlanner
from pixelpath.errors import ConfigError
from pixelpath.records import LoopOutput, SupervisorEvent
from pixelpath.runtime import Loop, RobotSpec
from pixelpath.scenario import load_example


class Listener:
    def __init__(self) -> None:
        self.events: list[dict[str, Any]] = []
        self.notified = 0

    def notify(self) -> None:
        self.notified += 1

    def push_events(self, events: Any) -> None:
        self.events.extend(events)

    def wants_frame(self) -> bool:
        return True


def _output(t: float, events: tuple[SupervisorEvent, ...] = ()) -> LoopOutput:
    values = np.full((1, 11), np.nan)
    values[0, :6] = [0.1, 0.0, 300.0 + t, 400.0, 30.0, 0.0]
    values[0, 6:8] = [303.0 + t, 404.0]
    return LoopOutput(t, ("ada",), ("running",), values, np.zeros((1, 4), dtype=bool), events)


def _wait(pred: Any) -> None:
    deadline = time.monotonic() + 5.0
    while not pred():
        assert time.monotonic() < deadline
        time.sleep(0.005)


def test_the_mailbox_keeps_the_newest_and_no_event_is_lost() -> None:
    hub = ConsoleHub(Scene(1280, 720, 30.0, ("ada",)))
    listener = Listener()
    hub.attach(listener)
    # the hub's thread is not running yet: 50 steps pile into one slot
    for k in range(50):
        ev = (SupervisorEvent(k / 30, "ada", "task", f"n{k}"),) if k % 10 == 0 else ()
        hub.on_step(_output(k / 30, ev), frame=np.zeros((8, 8), np.uint8))
    assert len(hub.trace) == 50
    hub.start()
    try:
        _wait(lambda: hub.latest is not None)
        packet = hub.latest
        assert packet is not None and packet.t_s == pytest.approx(49 / 30)
        assert packet.jpeg is not None and packet.jpeg[:2] == b"\xff\xd8"
        state = json.loads(packet.state_text)
        robot = state["robots"][0]
        assert robot["error_px"] == pytest.approx(5.0)
        assert robot["heading_rad"] == pytest.approx(0.0)
        assert [e["reason"] for e in listener.events] == [f"n{k}" for k in range(0, 50, 10)]
    finally:
        hub.close()


def test_frames_are_made_only_for_watchers() -> None:
    hub = ConsoleHub(Scene(64, 48, 30.0, ("ada",)))
    calls = []

    def render() -> Any:
        calls.append(1)
        return np.zeros((48, 64, 3), np.uint8)

    hub.start()
    try:
        hub.on_step(_output(0.0), frame=render)
        _wait(lambda: hub.latest is not None)
        assert calls == [] and hub.latest is not None and hub.latest.jpeg is None
        hub.attach(Listener())
        hub.on_step(_output(0.1), frame=render)
        _wait(lambda: hub.latest is not None and hub.latest.jpeg is not None)
        assert calls == [1]
    finally:
        hub.close()


def test_commands_become_loop_operator_calls() -> None:
    scenario = load_example("demo")
    loop = Loop([RobotSpec("robot")], scenario.exact_image_model(), dt_s=1 / 30)
    hub = ConsoleHub(
        Scene.from_scenario(scenario), operator=loop, planner=ScenarioPlanner(scenario)
    )
    with pytest.raises(MessageError) as exc:
        hub.command(
            parse_command('{"type": "preview", "robot": "robot", "waypoints_px": [[300, 600]]}')
        )
    assert exc.value.code == "infeasible" and "not been seen" in exc.value.message
    from pixelpath.records import Measurement

    hub.on_step(loop.step(0.0, [Measurement(0.0, "robot", [110.0, 640.0])]))
    reply = hub.command(
        parse_command(
            '{"type": "preview", "robot": "robot", "waypoints_px": [[300, 640]], "id": 4}'
        )
    )
    assert reply is not None and reply["ok"] and reply["ref"] == 4
    assert reply["path_px"][0] == pytest.approx([110.0, 640.0], abs=0.01)
    assert loop.state == ["idle"]  # a preview changes nothing
    hub.command(
        parse_command('{"type": "set_path", "robot": "robot", "waypoints_px": [[300, 640]]}')
    )
    out = loop.step(1 / 30, [Measurement(1 / 30, "robot", [110.0, 640.0])])
    assert out.state == ("ready",)
    hub.command(parse_command('{"type": "go", "robot": "robot"}'))
    assert loop.step(2 / 30, [Measurement(2 / 30, "robot", [110.0, 640.0])]).state == ("running",)
    hub.command(parse_command('{"type": "emergency_stop"}'))
    out = loop.step(3 / 30, [Measurement(3 / 30, "robot", [110.0, 640.0])])
    assert out.halted.all() and out.values[0, 0] == 0.0
    assert [c[2] for c in hub.commands] == ["set_path", "go", "emergency_stop"]
    assert hub.paths_message()["robots"][0]["waypoints_px"][-1] == [300.0, 640.0]


def test_bad_settings() -> None:
    with pytest.raises(ConfigError, match="jpeg_quality"):
        ConsoleHub(Scene(64, 48, 30.0, ("ada",)), jpeg_quality=0)


class Player:
    def __init__(self) -> None:
        self.calls: list[tuple[Any, ...]] = []

    def seek(self, t_s: float) -> None:
        self.calls.append(("seek", t_s))

    def play(self, playing: bool, speed: float | None = None) -> None:
        self.calls.append(("play", playing, speed))

    def playback(self) -> dict[str, Any]:
        return {"t_s": 1.0, "t0_s": 0.0, "t1_s": 2.0, "playing": False, "speed": 1.0}


def test_a_recording_plays_and_refuses_every_command_that_drives() -> None:
    player = Player()
    hub = ConsoleHub(
        Scene(64, 48, 30.0, ("ada",), replay=True), player=player, read_only_reason="replaying"
    )
    assert hub.scene.message()["replay"] is True
    assert hub.command(parse_command('{"type": "seek", "t_s": 1.5}'))["command"] == "seek"  # type: ignore[index]
    hub.command(parse_command('{"type": "play", "playing": true, "speed": 2}'))
    assert player.calls == [("seek", 1.5), ("play", True, 2.0)]
    for text in (
        '{"type": "go", "robot": null}',
        '{"type": "emergency_stop"}',
        '{"type": "set_path", "robot": "ada", "waypoints_px": [[3, 4]]}',
    ):
        with pytest.raises(MessageError) as exc:
            hub.command(parse_command(text))
        assert exc.value.code == "read_only" and "replaying" in exc.value.message
    # the state carries the playback; a history message waits for the next packet
    hub.set_history({"t_s": 1.0, "robots": [], "events": []})
    assert hub.history_message() == {"type": "history", "t_s": 1.0, "robots": [], "events": []}
    hub.start()
    try:
        hub.on_step(_output(1.0))
        _wait(lambda: hub.latest is not None)
        assert hub.latest is not None and hub.latest.history_version == 1
        assert json.loads(hub.latest.state_text)["playback"]["t1_s"] == 2.0
    finally:
        hub.close()


def test_seek_and_play_are_refused_live() -> None:
    hub = ConsoleHub(Scene(64, 48, 30.0, ("ada",)))
    with pytest.raises(MessageError) as exc:
        hub.command(parse_command('{"type": "seek", "t_s": 1.0}'))
    assert exc.value.code == "bad_message" and "recording" in exc.value.message
    with pytest.raises(MessageError):
        parse_command('{"type": "play", "playing": true, "speed": 0}')


def test_an_encoded_jpeg_is_sent_as_it_is() -> None:
    hub = ConsoleHub(Scene(64, 48, 30.0, ("ada",)))
    listener = Listener()
    hub.attach(listener)
    hub.start()
    try:
        hub.on_step(_output(0.0), frame=b"\xff\xd8not re-encoded")
        _wait(lambda: hub.latest is not None)
        assert hub.latest is not None and hub.latest.jpeg == b"\xff\xd8not re-encoded"
        assert hub.latest.encoded_wall_ms >= hub.latest.taken_wall_ms >= hub.latest.capture_wall_ms
    finally:
        hub.close()
