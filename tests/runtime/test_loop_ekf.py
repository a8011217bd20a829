"""The loop with the EKF: the command correction, the limits on what is sent, the filter's input."""

from __future__ import annotations

import numpy as np
import pytest

from pixelpath.control import RobotLimits
from pixelpath.estimation import EkfObserver
from pixelpath.kinematics import step_unicycle
from pixelpath.path import QuadraticPath
from pixelpath.records import LoopOutput
from pixelpath.runtime import Loop, ObserverSpec, PathTask, RobotSpec, SteppedClock, run

from ._world import MODEL, World

DT = 1.0 / 30.0
PATH = QuadraticPath.from_waypoints([[300, 400], [500, 360], [700, 420], [900, 380], [1100, 400]])


class BiasedWorld(World):
    """Robots that drive ``scale`` times the speed sent and turn ``bias`` rad/s more than sent."""

    def __init__(self, *args: object, scale: float, bias: float, **kwargs: object) -> None:
        super().__init__(*args, **kwargs)  # type: ignore[arg-type]
        self.scale, self.bias = scale, bias

    def send(self, output: LoopOutput) -> None:
        self.outputs.append(output)
        s, w = output.command.speed_mps, output.command.turn_radps
        stop = (s == 0.0) & (w == 0.0)
        self.poses = step_unicycle(
            self.poses,
            np.where(stop, 0.0, self.scale * s),
            np.where(stop, 0.0, w + self.bias),
            self.dt_s,
        )


def _run(
    kind: str, n: int, limits: RobotLimits, scale: float, bias: float, *, batched: bool = False
) -> tuple[Loop, BiasedWorld]:
    specs = [RobotSpec(f"r{i}", limits, task=PathTask(PATH, 30.0)) for i in range(n)]
    loop = Loop(specs, MODEL, dt_s=DT, observer=ObserverSpec(kind=kind), batched=batched)  # type: ignore[arg-type]
    starts = [(300.0, 400.0 + 3.0 * i) for i in range(n)]
    world = BiasedWorld(loop.robots, starts, 0.0, noise_px=0.3, seed=4, scale=scale, bias=bias)
    run(loop, world, world, SteppedClock(DT, 900), until=lambda out: False)
    return loop, world


@pytest.mark.parametrize("n", [1, 2])
def test_the_ekf_learns_the_actuator_and_corrects_the_command(n: int) -> None:
    loop, world = _run("ekf", n, RobotLimits(), 1.05, 0.05)
    ekf = loop.observer
    assert isinstance(ekf, EkfObserver)
    np.testing.assert_allclose(ekf.speed_scale, 1.05, atol=0.01)
    np.testing.assert_allclose(ekf.turn_bias_radps, 0.05, atol=0.01)
    # the same run on an exact robot: what is sent differs by the correction
    _, exact = _run("ekf", n, RobotLimits(), 1.0, 0.0)
    sent = np.array([o.command.turn_radps for o in world.outputs[300:600]])
    plain = np.array([o.command.turn_radps for o in exact.outputs[300:600]])
    assert float(np.mean(sent - plain)) == pytest.approx(-0.05, abs=0.01)
    speed = np.array([o.command.speed_mps for o in world.outputs[300:600]])
    speed0 = np.array([o.command.speed_mps for o in exact.outputs[300:600]])
    assert float(np.mean(speed / speed0)) == pytest.approx(1 / 1.05, abs=0.01)


def test_the_linear_observer_leaves_an_offset_the_ekf_removes() -> None:
    def cross(kind: str) -> float:
        _, world = _run(kind, 1, RobotLimits(), 1.05, 0.05)
        true_px = np.array([o.estimate.position_px[0] for o in world.outputs[300:600]])
        return float(np.median(PATH.closest(true_px).distance_px))

    assert cross("kalman") > 3.0 * cross("ekf")


def test_limits_hold_on_what_is_sent_and_the_filter_gets_it() -> None:
    # a slow robot (it drives 60 % of what it is sent): the correction asks for more than the
    # limit, the supervisor clamps what is sent, and the filter is told what was sent
    limits = RobotLimits(max_speed_mps=0.12, max_turn_radps=2.0, max_accel_mps2=1.0)
    loop, world = _run("ekf", 1, limits, 0.6, 0.0)
    speeds = np.array([o.command.speed_mps[0] for o in world.outputs])
    assert speeds.max() <= 0.12 + 1e-12
    assert np.isclose(speeds, 0.12).mean() > 0.3  # clamped much of the time
    assert any(o.clamped[0] for o in world.outputs)
    ekf = loop.observer
    assert isinstance(ekf, EkfObserver)
    _, _, s_sent, w_sent = ekf._commands[-1]
    last = world.outputs[-1].command
    assert (s_sent, w_sent) == (float(last.speed_mps[0]), float(last.turn_radps[0]))
    assert ekf.speed_scale[0] == pytest.approx(0.6, abs=0.02)


def test_a_stop_is_sent_as_a_stop_whatever_the_bias() -> None:
    specs = [RobotSpec("r0", RobotLimits(), task=None)]
    loop = Loop(specs, MODEL, dt_s=DT, observer=ObserverSpec(kind="ekf"))
    ekf = loop.observer
    assert isinstance(ekf, EkfObserver)
    ekf._x = (*ekf._x[:4], 1.2, 0.3)  # as if it had learnt a scale and a bias
    world = World(loop.robots, [(600.0, 400.0)], 0.0, noise_px=0.3)
    run(loop, world, world, SteppedClock(DT, 30), until=lambda out: False)
    for o in world.outputs:
        assert o.command.speed_mps[0] == 0.0 and o.command.turn_radps[0] == 0.0
