"""A robot the supervisor holds at zero (lost: no measurement for lost_after_s) stops in the
linear observer's estimate too: the estimate does not coast on at the last velocity (it did, and a
robot lost for seconds had its path progress run to the goal, or was handed to another camera,
while it stood still)."""

from __future__ import annotations

import numpy as np
import pytest

from pixelpath.geometry.camera import PinholeCamera
from pixelpath.geometry.image_model import ImageModel
from pixelpath.path.quadratic import QuadraticPath
from pixelpath.records import Measurement
from pixelpath.runtime import Loop, ObserverSpec, PathTask, RobotSpec


@pytest.mark.parametrize("n_robots", [1, 2])  # the float form and the array form
def test_a_lost_robots_estimate_stops_with_it(n_robots: int) -> None:
    from pixelpath.sim.dynamics import step_unicycle

    g = PinholeCamera(1280, 720, 900.0, 3.0).ground_to_image
    model = ImageModel.from_ground_to_image(g, (639.5, 359.5))
    names = [f"r{k}" for k in range(n_robots)]
    specs = []
    for k, name in enumerate(names):
        y0 = 200.0 + 150.0 * k
        path = QuadraticPath.from_waypoints([[100.0, y0], [600.0, y0 + 40.0], [1100.0, y0]])
        specs.append(RobotSpec(name, task=PathTask(path, 90.0)))
    dt = 1 / 30
    loop = Loop(specs, model, dt_s=dt, observer=ObserverSpec(kind="kalman"))
    start = g.inverse.apply(np.array([[100.0, 200.0 + 150.0 * k] for k in range(n_robots)]))
    ahead = g.inverse.apply(np.array([[110.0, 200.0 + 150.0 * k] for k in range(n_robots)]))
    d = ahead - start
    pose = np.column_stack([start, np.arctan2(d[:, 1], d[:, 0])])
    last_seen = None
    out = None
    for step in range(150):
        t = step * dt
        seen = step < 60  # then nobody sees the robots for 3 s
        pos = g.apply(pose[:, :2])
        meas = [Measurement(t, n, pos[k]) for k, n in enumerate(names)] if seen else []
        out = loop.step(t, meas)
        if seen:
            last_seen = out.estimate.position_px.copy()
        pose = step_unicycle(pose, out.command.speed_mps, out.command.turn_radps, dt)
    assert out is not None and last_seen is not None
    assert np.all(out.halted) and np.all(out.command.speed_mps == 0.0)
    # held: the estimate came to rest near where it was last seen (the robot drove on for
    # lost_after_s = 0.2 s and a period before it was stopped: ~25 px at 90 px/s)
    assert np.all(np.linalg.norm(out.estimate.velocity_px_s, axis=-1) < 1e-6)
    assert np.all(np.linalg.norm(out.estimate.position_px - last_seen, axis=-1) < 30.0)
    assert np.all(out.progress_px < 250.0)  # it did not run on (3 s more would be ~270 px)
