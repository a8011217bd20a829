"""The loop: tasks, the operator's commands, the watchdogs, and controllers that misbehave."""

from __future__ import annotations

import math

import numpy as np
import pytest

import pixelpath.runtime.loop as loop_module
from pixelpath.control import ControlOutput, RobotLimits
from pixelpath.control.base import ControllerBase
from pixelpath.errors import ConfigError
from pixelpath.path import QuadraticPath
from pixelpath.path.references import CircleReference
from pixelpath.records import Command, FlatReference, FlatState
from pixelpath.runtime import (
    CurveTask,
    Loop,
    PathTask,
    RobotSpec,
    SteppedClock,
    SupervisorConfig,
    run,
)

from ._world import MODEL, World, speeds, within_limits

DT = 1.0 / 30.0
LIMITS = RobotLimits(max_speed_mps=0.5, max_turn_radps=2.0, max_accel_mps2=1.0)
PATH = QuadraticPath.from_waypoints([[300, 400], [500, 360], [700, 420], [900, 380]])


def _loop(n: int = 1, *, task: bool = True, **kwargs: object) -> Loop:
    specs = [
        RobotSpec(f"r{i}", LIMITS, task=PathTask(PATH, 30.0) if task else None) for i in range(n)
    ]
    return Loop(specs, MODEL, dt_s=DT, **kwargs)  # type: ignore[arg-type]


def _world(n: int = 1, **kwargs: object) -> World:
    starts = [(300.0 + 0.0 * i, 400.0 + 60.0 * i) for i in range(n)]
    return World([f"r{i}" for i in range(n)], starts, 0.0, **kwargs)  # type: ignore[arg-type]


def test_a_path_task_arrives_and_stops() -> None:
    loop, world = _loop(), _world()
    last = run(loop, world, world, SteppedClock(DT, 3000), until=lambda o: o.state[0] == "arrived")
    assert last is not None and last.state == ("arrived",)
    assert last.command.speed_mps[0] == 0.0
    goal = PATH.waypoints_px[-1]
    assert np.hypot(*(world.image_px()[0] - goal)) < 3.0
    assert within_limits(world, 0.5, 2.0, 1.0)
    assert world.stopped_all == 1
    kinds = [e.kind for o in world.outputs for e in o.events]
    assert kinds[:2] == ["task", "started"] and kinds[-1] == "arrived"


def test_robots_without_a_task_hold_still_until_one_arrives() -> None:
    loop, world = _loop(task=False), _world()
    run(loop, world, world, SteppedClock(DT, 30))
    assert np.all(speeds(world) == 0.0)
    loop.set_task("r0", PathTask(PATH, 30.0))
    clock = SteppedClock(DT, 60)
    run(loop, world, world, _Shifted(clock, 1.0))
    assert speeds(world)[-1, 0] > 0.05


class _Shifted:
    def __init__(self, clock: SteppedClock, t0: float) -> None:
        self.clock, self.t0 = clock, t0

    def ticks(self):  # type: ignore[no-untyped-def]
        return (self.t0 + t for t in self.clock.ticks())


def test_pause_brakes_and_go_resumes() -> None:
    loop, world = _loop(), _world()
    run(loop, world, world, SteppedClock(DT, 120))
    loop.pause()
    run(loop, world, world, _Shifted(SteppedClock(DT, 60), 4.0))
    s = speeds(world)[:, 0]
    assert s[-1] == 0.0 and loop.state[0] == "paused"
    assert np.all(np.diff(s[120:]) <= 1e-12)  # braked, never accelerated
    loop.go()
    run(loop, world, world, _Shifted(SteppedClock(DT, 90), 6.0))
    assert speeds(world)[-1, 0] > 0.05 and loop.state[0] == "running"
    assert within_limits(world, 0.5, 2.0, 1.0)


def test_emergency_stop_zeroes_every_robot_in_the_next_step_and_latches() -> None:
    loop, world = _loop(3), _world(3)
    run(loop, world, world, SteppedClock(DT, 90))
    assert np.all(speeds(world)[-1] > 0.05)
    loop.emergency_stop()
    run(loop, world, world, _Shifted(SteppedClock(DT, 30), 3.0))
    s = speeds(world)
    assert np.all(s[90:] == 0.0)
    loop.reset()
    run(loop, world, world, _Shifted(SteppedClock(DT, 60), 4.0))
    assert np.all(speeds(world)[-1] > 0.0)


def test_a_lost_robot_is_stopped_within_one_period_and_others_go_on() -> None:
    lost_after = 0.2
    loop = _loop(2, supervisor=SupervisorConfig(lost_after_s=lost_after))
    world = _world(2)
    run(loop, world, world, SteppedClock(DT, 60))
    world.hidden.add("r1")
    run(loop, world, world, _Shifted(SteppedClock(DT, 30), 2.0))
    s = speeds(world)
    last_seen = 2.0 - DT
    t = np.array([o.t_s for o in world.outputs])
    late = t - last_seen > lost_after
    assert np.all(s[late, 1] == 0.0)
    first_zero = t[np.flatnonzero(late)[0]]
    assert first_zero - last_seen <= lost_after + DT + 1e-9
    assert np.all(s[60:, 0] > 0.0)  # the other robot is unaffected
    events = [(e.robot, e.kind) for o in world.outputs for e in o.events]
    assert ("r1", "lost") in events


def test_a_stalled_camera_stops_every_robot() -> None:
    loop = _loop(2, supervisor=SupervisorConfig(frame_timeout_s=0.3))
    world = _world(2)
    run(loop, world, world, SteppedClock(DT, 60))
    t = 2.0
    outs = []
    for k in range(15):  # no frames
        outs.append(loop.step(t + k * DT, frame=False))
    stalled = [o for o in outs if o.t_s - (2.0 - DT) > 0.3]
    assert stalled and all(np.all(o.command.speed_mps == 0.0) for o in stalled)
    assert any(e.kind == "stalled" for o in outs for e in o.events)


def test_an_overdue_frame_zeroes_every_robot_in_that_step_and_tracking_resumes() -> None:
    overdue = DT + 0.03
    loop = _loop(2, supervisor=SupervisorConfig(frame_overdue_s=overdue))
    world = _world(2)
    run(loop, world, world, SteppedClock(DT, 60))
    last = 59 * DT
    assert np.all(speeds(world)[-1] > 0.0)
    late = loop.step(last + DT + 0.02, frame=False)  # late, within the margin: no stop
    assert np.all(late.command.speed_mps > 0.0) and not late.events
    out = loop.step(last + overdue, frame=False)  # overdue: zero in this very step
    assert out.command.speed_mps.tolist() == [0.0, 0.0] and out.halted.all()
    assert [e.kind for e in out.events] == ["frame_overdue"]
    run(loop, world, world, _Shifted(SteppedClock(DT, 30), last + 2 * DT + 0.04))
    resumed = world.outputs[-30:]
    assert [e.kind for e in resumed[0].events] == ["resumed"]
    assert np.all(resumed[-1].command.speed_mps > 0.0)  # not latched: tracking goes on


def test_time_must_increase_and_robots_must_be_known() -> None:
    loop = _loop()
    loop.step(0.0)
    with pytest.raises(ConfigError, match="t_s must increase"):
        loop.step(0.0)
    with pytest.raises(ConfigError, match="unknown robot"):
        loop.stop("nobody")
    with pytest.raises(ConfigError, match="used twice"):
        Loop([RobotSpec("a"), RobotSpec("a")], MODEL, dt_s=DT)


def test_a_nonfinite_measurement_faults_that_robot() -> None:
    loop, world = _loop(2), _world(2)
    run(loop, world, world, SteppedClock(DT, 30))
    world.corrupt["r0"] = math.nan
    run(loop, world, world, _Shifted(SteppedClock(DT, 5), 1.0))
    world.corrupt.clear()
    run(loop, world, world, _Shifted(SteppedClock(DT, 30), 2.0))
    s = speeds(world)
    assert np.all(s[30:, 0] == 0.0)  # latched
    assert s[-1, 1] > 0.0
    assert any(e.kind == "nonfinite_measurement" for o in world.outputs for e in o.events)


class _Rogue(ControllerBase):
    """A controller that returns garbage: NaN, +inf, 10x the limit, or a sign flip every frame."""

    mode = "nan"

    def step(
        self,
        t_s: float,
        estimate: FlatState,
        reference: FlatReference,
        *,
        tracked: object = None,
    ) -> ControlOutput:
        n = self.n_robots
        k = round(t_s * 30.0)
        value = {
            "nan": math.nan,
            "inf": math.inf,
            "ten_x": 10.0 * self.limits.max_speed_mps,
            "flip": (-1.0) ** k * 10.0,
        }[self.mode]
        speed = np.full(n, value)
        turn = np.full(n, -value if self.mode == "flip" else value)
        self.speed_mps = speed
        none = np.zeros(n, bool)
        return ControlOutput(Command(speed, turn), np.full((n, 2), value), none, none, none)


@pytest.mark.parametrize("mode", ["nan", "inf", "ten_x", "flip"])
def test_the_supervisor_holds_whatever_the_controller_does(
    mode: str, monkeypatch: pytest.MonkeyPatch
) -> None:
    def rogue(spec, model, limits, dt_s, n_robots, task):  # type: ignore[no-untyped-def]
        c = _Rogue(model, limits, dt_s, n_robots=n_robots)
        c.mode = mode
        return c

    monkeypatch.setattr(loop_module, "_make_controller", rogue)
    loop, world = _loop(2), _world(2)
    run(loop, world, world, SteppedClock(DT, 60))
    assert within_limits(world, 0.5, 2.0, 1.0)
    s = speeds(world)
    if mode in ("nan", "inf"):
        assert np.all(s == 0.0)  # zero in the very step the garbage appeared
        faults = [(e.robot, e.kind) for o in world.outputs for e in o.events]
        assert ("r0", "nonfinite_command") in faults and ("r1", "nonfinite_command") in faults
        assert all(o.halted.all() for o in world.outputs)
    else:
        assert all(o.clamped.any() for o in world.outputs[1:])
    assert np.all(np.isfinite(loop.observer.position_px))


def test_a_curve_task_starts_its_clock_when_started() -> None:
    ref = CircleReference((640.0, 400.0), period_s=30.0, radius_px=120.0)
    loop = Loop([RobotSpec("a", LIMITS, task=CurveTask(ref))], MODEL, dt_s=DT, start=False)
    world = World(["a"], [(760.0, 400.0)], math.pi / 2)
    run(loop, world, world, SteppedClock(DT, 30))
    assert np.all(speeds(world) == 0.0) and loop.state == ["ready"]
    loop.go()
    run(loop, world, world, _Shifted(SteppedClock(DT, 600), 1.0))
    out = world.outputs[-1]
    expected = ref.at(out.t_s - 1.0).position_px
    np.testing.assert_allclose(out.reference_px[0], expected, atol=1e-9)
    assert np.hypot(*(world.image_px()[0] - expected)) < 5.0


class _Interrupting(World):
    """A source that is interrupted (Ctrl-C) in the middle of a run."""

    def __init__(self, at_step: int, **kwargs: object) -> None:
        super().__init__(["r0"], [(300.0, 400.0)], 0.0, **kwargs)  # type: ignore[arg-type]
        self.at_step = at_step
        self.reads = 0
        self.zeroed: list[float] = []

    def read(self, t_s: float, predicted_px: np.ndarray) -> list:  # type: ignore[override]
        self.reads += 1
        if self.reads > self.at_step:
            raise KeyboardInterrupt
        return super().read(t_s, predicted_px)

    def stop_all(self) -> None:
        super().stop_all()
        self.zeroed.append(self.reads)


def test_an_interrupted_run_still_commands_every_robot_to_zero() -> None:
    loop, world = _loop(), _Interrupting(60)
    with pytest.raises(KeyboardInterrupt):
        run(loop, world, world, SteppedClock(DT, 1000))
    assert speeds(world)[-1, 0] > 0.0  # it was moving when interrupted
    assert world.zeroed == [61]  # stop_all ran once, on the way out


class _Dropping(World):
    """A world whose link to r1 drops after 30 steps."""

    def failures(self) -> list[tuple[object, str]]:
        return [("r1", "serial cable unplugged")] if len(self.outputs) == 30 else []


def test_a_dropped_link_stops_that_robot_at_once_and_latches() -> None:
    loop = _loop(2)
    world = _Dropping([f"r{i}" for i in range(2)], [(300.0, 400.0), (300.0, 460.0)], 0.0)
    run(loop, world, world, SteppedClock(DT, 90))
    s = speeds(world)
    assert s[29, 1] > 0.0 and np.all(s[30:, 1] == 0.0) and s[-1, 0] > 0.0
    events = [(e.robot, e.kind, e.reason) for o in world.outputs for e in o.events]
    assert ("r1", "link_failed", "link: serial cable unplugged") in events
