"""The loop's safety hook: the filter between the controllers and the supervisor, in both forms.

An infeasible step, a filter that returns non-finite commands and a filter that raises all become
a stop and one ``safety_infeasible`` event, never an exception; a robot the filter slows below the
speed floor has its start-up probe re-armed; one robot is filtered too (border and obstacles).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pytest

from pixelpath.control import RobotLimits, SafetyConfig, SafetyFilter
from pixelpath.path import QuadraticPath
from pixelpath.records import Command, Measurement
from pixelpath.runtime import ControllerSpec, Loop, PathTask, RobotSpec, SteppedClock, run

from ._world import CAMERA, MODEL, World

DT = 1.0 / 30.0
LIMITS = RobotLimits(max_speed_mps=0.5, max_turn_radps=2.0, max_accel_mps2=1.0)
PATH = QuadraticPath.from_waypoints([[300, 400], [500, 360], [700, 420], [900, 380]])


@dataclass
class _Result:
    command: Command
    intervened: np.ndarray
    infeasible: np.ndarray
    correction: np.ndarray


class _Scripted:
    """A filter that scales the speeds, or flags, returns NaN, or raises from a given call on."""

    def __init__(self, mode: str, *, scale: float = 1.0, after: int = 5) -> None:
        self.mode, self.scale, self.after, self.calls = mode, scale, after, 0
        self.active: list[np.ndarray] = []

    def filter(self, position_px, velocity_px_s, prev_speed_mps, nominal, *, active):  # type: ignore[no-untyped-def]
        self.calls += 1
        self.active.append(np.asarray(active).copy())
        n = len(position_px)
        speed = np.asarray(nominal.speed_mps, dtype=float) * self.scale
        turn = np.asarray(nominal.turn_radps, dtype=float).copy()
        bad = np.zeros(n, dtype=bool)
        if self.calls > self.after:
            if self.mode == "raise":
                raise RuntimeError("boom")
            if self.mode == "nan":
                speed[:] = np.nan
            if self.mode == "infeasible":
                speed[:], turn[:], bad[:] = 0.0, 0.0, True
        changed = (speed != nominal.speed_mps) | bad
        return _Result(Command(speed, turn), changed, bad, np.where(changed, 0.5, 0.0))


def _loop(n: int, safety: object, *, batched: bool = False) -> Loop:
    specs = [RobotSpec(f"r{i}", LIMITS, task=PathTask(PATH, 30.0)) for i in range(n)]
    return Loop(specs, MODEL, dt_s=DT, safety=safety, batched=batched)  # type: ignore[arg-type]


def _world(n: int) -> World:
    return World([f"r{i}" for i in range(n)], [(300.0, 400.0 + 60.0 * i) for i in range(n)], 0.0)


@pytest.mark.parametrize("n", [1, 3])
@pytest.mark.parametrize("mode", ["infeasible", "nan", "raise"])
def test_a_failing_step_stops_the_robots_and_is_reported_once(n: int, mode: str) -> None:
    filt = _Scripted(mode, after=20)
    loop, world = _loop(n, filt), _world(n)
    run(loop, world, world, SteppedClock(DT, 40))
    outs = world.outputs
    assert all(np.all(o.command.speed_mps == 0.0) for o in outs[21:])
    assert any(np.any(o.command.speed_mps > 0.0) for o in outs[:20])
    events = [(e.robot, e.kind) for o in outs for e in o.events if e.kind == "safety_infeasible"]
    assert sorted(events) == sorted((f"r{i}", "safety_infeasible") for i in range(n))
    res = loop.safety_result
    assert res is not None and res.infeasible.all()


@pytest.mark.parametrize("batched", [False, True])
def test_one_robot_is_filtered_in_both_forms(batched: bool) -> None:
    filt = _Scripted("scale", scale=0.5, after=10**9)
    loop, world = _loop(1, filt, batched=batched), _world(1)
    free_loop, free_world = _loop(1, None, batched=batched), _world(1)
    run(loop, world, world, SteppedClock(DT, 30))
    run(free_loop, free_world, free_world, SteppedClock(DT, 30))
    assert filt.calls == 30
    slow = np.array([o.command.speed_mps[0] for o in world.outputs])
    free = np.array([o.command.speed_mps[0] for o in free_world.outputs])
    assert slow[-1] < 0.75 * free[-1]
    res = loop.safety_result
    assert res is not None and res.intervened[0] and res.correction[0] == 0.5


def test_robots_the_filter_stops_probe_again_from_rest() -> None:
    # the filter holds every robot at zero for a while: their probes must start over afterwards
    filt = _Scripted("scale", scale=0.0, after=10**9)
    loop, world = _loop(2, filt), _world(2)
    run(loop, world, world, SteppedClock(DT, 60))
    assert all(np.all(o.command.speed_mps == 0.0) for o in world.outputs)
    ctrl = loop._groups[0].controller
    assert np.all(np.isnan(ctrl.probe_left_s))  # re-armed: the next run starts with the probe
    filt.scale = 1.0
    out = loop.step(
        60 * DT, [Measurement(60 * DT, f"r{i}", [300.0, 400.0 + 60 * i]) for i in range(2)]
    )
    assert out.probing.all()


def test_inactive_robots_stay_in_the_filter_as_obstacles() -> None:
    filt = _Scripted("scale", after=10**9)
    loop, world = _loop(3, filt), _world(3)
    loop.pause("r1")
    run(loop, world, world, SteppedClock(DT, 10))
    assert all(len(a) == 3 for a in filt.active)
    assert not filt.active[-1][1] and filt.active[-1][0] and filt.active[-1][2]


def test_the_real_filter_keeps_one_robot_off_the_border() -> None:
    # a path that runs off the image bottom: the robot must stop border_margin_px inside it
    size = (1280, 720)
    path = QuadraticPath.from_waypoints([[640, 500], [640, 650], [640, 800]])
    cfg = SafetyConfig(radius_m=0.25, range_m=1.0, border_margin_px=40.0)
    filt = SafetyFilter(MODEL, cfg, LIMITS, DT, image_size_px=size)
    loop = Loop([RobotSpec("r0", LIMITS, task=PathTask(path, 60.0))], MODEL, dt_s=DT, safety=filt)
    g_inv = CAMERA.ground_to_image.inverse
    d = g_inv.apply(np.array([640.0, 520.0])) - g_inv.apply(np.array([640.0, 500.0]))
    world = World(["r0"], [(640.0, 500.0)], float(np.arctan2(d[1], d[0])))
    run(loop, world, world, SteppedClock(DT, 400))
    final_v = float(world.image_px()[0, 1])
    assert final_v <= size[1] - 0.5 - cfg.border_margin_px + 2.0  # within the estimate's error
    assert final_v > 600.0  # it did drive towards the border


@pytest.mark.parametrize(
    ("filtered", "saturation"),
    [
        (True, "project"),
        (True, "curvature"),
        (False, "project"),
        (False, "curvature"),
    ],
)
def test_a_robot_that_stops_off_its_goal_drives_to_it_again(
    filtered: bool, saturation: str
) -> None:
    # the robot starts 30 px beside the end of its path: its progress is at the end at once, so it
    # stops where it is; with a filter in the loop (one that changes nothing here) and arrive_px it
    # drives a new straight path to the goal (docs/safety.md §6), without one it stays off it
    goal = np.array([600.0, 400.0])
    path = QuadraticPath.from_waypoints([[300.0, 400.0], goal])
    task = PathTask(path, 30.0, arrive_px=10.0)
    filt = _Scripted("scale", after=10**9) if filtered else None
    spec = RobotSpec("r0", LIMITS, task=task, controller=ControllerSpec(saturation=saturation))
    loop = Loop([spec], MODEL, dt_s=DT, safety=filt)  # type: ignore[arg-type]
    world = World(["r0"], [(590.0, 480.0)], 0.0)
    run(loop, world, world, SteppedClock(DT, 900), until=lambda o: o.state[0] == "arrived")
    gap = float(np.hypot(*(world.image_px()[0] - goal)))
    events = [e.reason for o in world.outputs for e in o.events if e.kind == "task"]
    assert loop.state == ["arrived"]
    # within the start-up probe's run (5 cm, about 23 px here) it is left where it stopped
    probe_px = 0.05 / float(MODEL.speed_scale(goal))
    if filtered:
        assert gap <= probe_px, (gap, probe_px)
        assert any(r.startswith("re-approach") for r in events)
        assert isinstance(loop.tasks[0], PathTask) and loop.tasks[0].arrive_px == 10.0
    else:
        assert gap > 70.0
        assert not any(r.startswith("re-approach") for r in events)


def test_a_new_path_starts_from_its_own_beginning() -> None:
    # a task given while another path ran: the new path's progress starts afresh (it had kept the
    # old path's progress, so a shorter new path was over at once)
    loop = Loop([RobotSpec("r0", LIMITS, task=PathTask(PATH, 30.0))], MODEL, dt_s=DT, batched=True)
    world = World(["r0"], [(300.0, 400.0)], 0.0)

    def swap_task(out: object) -> None:
        if len(world.outputs) == 200:
            here = world.image_px()[0]
            loop.set_task(
                "r0", PathTask(QuadraticPath.from_waypoints([here, here + np.array([60.0, 0.0])]))
            )

    run(loop, world, world, SteppedClock(DT, 206), on_step=swap_task)
    assert loop.state == ["running"]
    assert world.outputs[-1].values[0, 10] < 10.0  # the arc length along the new path


def test_path_task_checks_arrive_px() -> None:
    from pixelpath.errors import ConfigError

    with pytest.raises(ConfigError, match="arrive_px"):
        PathTask(PATH, 30.0, arrive_px=0.0)
    task = PathTask(PATH, 30.0, arrive_px=4.0)
    goal = PATH.waypoints_px[-1]
    assert task.reapproach((float(goal[0]) + 3.0, float(goal[1]))) is None  # within it
    again = task.reapproach((float(goal[0]) - 40.0, float(goal[1]) + 10.0))
    assert again is not None and again.arrive_px == 4.0 and again.speed_px_s == 30.0
    np.testing.assert_allclose(again.path.waypoints_px[-1], goal)
