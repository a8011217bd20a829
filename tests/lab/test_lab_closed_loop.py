"""The loop drives a lab robot over a real DDS link to the end of its waypoint path.

The measurements are the lab's own truth (where each marker is in the image, plus noise), not its
video: this checks the lab's world, its camera model (``calibration.source = "lab"``), the link
and the actuator's keep-alive together, in closed loop on the wall clock. The video path is the
live system's own end-to-end test.
"""

from __future__ import annotations

import random
import time
from collections.abc import Iterator

import numpy as np
import pytest

from pixelpath.control import RobotLimits
from pixelpath.lab.app import Lab
from pixelpath.links import actuator_from_config
from pixelpath.live.config import lab_image_model, parse_live_config, task_from_config
from pixelpath.path.quadratic import QuadraticPath
from pixelpath.records import Measurement
from pixelpath.runtime import Loop, ObserverSpec, RobotSpec, SupervisorConfig, run

pytest.importorskip("cv2")
pytest.importorskip("cyclonedds")

RATE_HZ = 30.0


class WallClock:
    def __init__(self, rate_hz: float, duration_s: float) -> None:
        self.period, self.duration = 1.0 / rate_hz, duration_s

    def ticks(self) -> Iterator[float]:
        t0 = time.monotonic()
        k = 0
        while k * self.period < self.duration:
            delay = t0 + k * self.period - time.monotonic()
            if delay > 0:
                time.sleep(delay)
            yield k * self.period
            k += 1


class LabTruth:
    """Each robot's marker in the image, as the lab's world has it, with 0.3 px of noise."""

    def __init__(self, lab: Lab) -> None:
        self.lab = lab
        self.rng = np.random.default_rng(0)

    def read(self, t_s: float, predicted_px: np.ndarray) -> list[Measurement]:
        states = self.lab.world.states()
        px = self.lab.marker_plane.apply(np.array([s.pose[:2] for s in states]))
        px = px + self.rng.normal(0.0, 0.3, px.shape)
        return [Measurement(t_s, s.name, px[i]) for i, s in enumerate(states)]


@pytest.mark.slow
def test_loop_drives_a_lab_robot_over_dds_to_the_goal() -> None:
    d = random.randint(1, 200)
    cfg = parse_live_config(
        {
            "camera": {"source": "http://127.0.0.1:1/stream.mjpg"},
            "calibration": {"source": "lab"},
            "markers": {"size_m": 0.1, "body_radius_m": 0.12},
            "robots": [
                {
                    "name": "ada",
                    "marker_id": 1,
                    "max_speed_mps": 0.4,
                    "link": {"kind": "dds", "namespace": "ada", "domain_id": d},
                    "task": {
                        "kind": "waypoints",
                        "waypoints_px": [[400, 500], [600, 420], [800, 380]],
                        "speed_px_s": 80.0,
                    },
                }
            ],
            "lab": {
                "fps": 5.0,  # the video is not used here
                "camera": {"width_px": 1280, "height_px": 720, "tilt_deg": 10.0},
                "robots": [{"name": "ada", "start_px": [380, 510], "heading_deg": 0.0}],
            },
        }
    )
    robot = cfg.robots[0]
    assert robot.task is not None
    task = task_from_config(robot.task, image_size_px=(1280, 720))
    c = cfg.controller
    limits = RobotLimits(
        robot.max_speed_mps, robot.max_turn_radps, robot.max_accel_mps2, c.min_speed_mps
    )
    loop = Loop(
        [RobotSpec("ada", limits, task=task)],
        lab_image_model(cfg),
        dt_s=1.0 / RATE_HZ,
        observer=ObserverSpec(meas_noise_px=0.5),
        supervisor=SupervisorConfig(),
    )
    track: list[tuple[float, float]] = []
    with Lab(cfg) as lab:
        actuator = actuator_from_config(cfg)

        def on_step(out: object) -> None:
            x, y, _ = lab.world.state("ada").pose
            track.append(tuple(lab.marker_plane.apply(np.array([x, y])).tolist()))

        try:
            last = run(
                loop,
                LabTruth(lab),
                actuator,
                WallClock(RATE_HZ, 25.0),
                until=lambda out: out.state[0] in {"arrived", "fault", "stopped"},
                on_step=on_step,
            )
        finally:
            actuator.close()
        time.sleep(0.1)
        state = lab.world.state("ada")
    assert last is not None and last.state[0] == "arrived", last.events if last else None
    final_px = lab.marker_plane.apply(np.array(state.pose[:2]))
    assert np.linalg.norm(final_px - [800.0, 380.0]) < 6.0  # px: arrive_px is 3, plus the ramp
    assert (state.speed_mps, state.turn_radps) == (0.0, 0.0)  # stop_all reached it
    path = getattr(task, "path", None)
    assert isinstance(path, QuadraticPath)
    # true cross-track error once past the start-up transient (the first 30 % of the run)
    pts = np.array(track[len(track) * 3 // 10 :])
    rms = float(np.sqrt(np.mean(path.closest(pts).distance_px ** 2)))
    print(f"cross-track RMS {rms:.2f} px over {len(pts)} steps")
    assert rms < 4.0  # measured 2.3 px on a loaded 2-core machine
