"""The live loop: the same builder as the simulator's, the safety filter as in scenarios."""

from __future__ import annotations

import copy
from typing import Any

import numpy as np
import pytest

from pixelpath.errors import ConfigError
from pixelpath.kinematics import step_unicycle
from pixelpath.live.build import live_loop
from pixelpath.live.config import lab_image_model, parse_live_config
from pixelpath.path import QuadraticPath
from pixelpath.records import Measurement
from pixelpath.runtime import PathTask

ROBOT: dict[str, Any] = {
    "link": {"kind": "none"},
    "task": {"kind": "waypoints", "waypoints_px": [[400, 360], [800, 360]]},
}


def _config(n: int, **extra: Any) -> Any:
    robots = [{"name": f"r{i}", "marker_id": i, **copy.deepcopy(ROBOT)} for i in range(n)]
    for i, r in enumerate(robots):
        r["task"]["waypoints_px"] = [[400, 200 + 60 * i], [800, 200 + 60 * i]]
    data = {
        "camera": {"source": "frames/"},
        "calibration": {"source": "lab"},
        "robots": robots,
        "lab": {"robots": [{"name": f"r{i}", "start_px": [400, 200 + 60 * i]} for i in range(n)]},
        **extra,
    }
    return parse_live_config(data)


def _loop(cfg: Any) -> Any:
    return live_loop(cfg, lab_image_model(cfg), (1280, 720))


def test_the_safety_filter_is_on_with_several_robots_as_in_scenarios() -> None:
    assert _loop(_config(1)).safety is None
    assert _loop(_config(3)).safety is not None
    assert _loop(_config(3, safety={"enabled": False})).safety is None
    assert _loop(_config(1, safety={"enabled": True})).safety is not None


def test_two_live_robots_driven_head_on_are_kept_apart() -> None:
    """Two robots told to drive through each other's start: the filter's commands never let their
    estimates close below the radius (measured in the image model's floor frame)."""
    cfg = _config(2)
    model = lab_image_model(cfg)
    loop = _loop(cfg)
    a, b = model.to_ground(np.array([[400.0, 360.0], [800.0, 360.0]]))
    pose = np.array([[*a, np.arctan2(*(b - a)[::-1])], [*b, np.arctan2(*(a - b)[::-1])]])
    loop.set_task("r0", PathTask(QuadraticPath.from_waypoints([[400, 360], [800, 360]]), 40.0))
    loop.set_task("r1", PathTask(QuadraticPath.from_waypoints([[800, 360], [400, 360]]), 40.0))
    radius = loop.safety.config.radius_m  # type: ignore[union-attr]
    closest = np.inf
    for k in range(450):
        t = k / 30
        px = model.to_image(pose[:, :2])
        out = loop.step(t, [Measurement(t, f"r{i}", px[i]) for i in range(2)])
        pose = step_unicycle(pose, out.command.speed_mps, out.command.turn_radps, 1 / 30)
        closest = min(closest, float(np.linalg.norm(pose[0, :2] - pose[1, :2])))
    assert closest >= radius


def test_a_bad_safety_key_is_one_line() -> None:
    with pytest.raises(ConfigError, match=r"safety\.radius_m") as info:
        _config(2, safety={"radius_m": -1.0})
    assert "\n" not in str(info.value)
