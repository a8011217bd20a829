"""Run a scenario in closed loop and record what happened.

One camera period per step: the camera captures the true pose ``latency_s`` before the tick, the
observer fuses that measurement, the controller computes a command from the observer's estimate and
the reference, and the robot integrates that command exactly until the next tick. The loop never
hands ground truth to the observer or the controller.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray

from pixelpath.control.flatness import FlatnessController, ProbeConfig
from pixelpath.control.gains import Gains, RobotLimits
from pixelpath.estimation.observer import ImageObserver, ObserverGains
from pixelpath.geometry.image_model import ImageModel
from pixelpath.records import FlatReference
from pixelpath.report.metrics import compute_metrics
from pixelpath.scenario import Scenario
from pixelpath.sim.dynamics import step_unicycle
from pixelpath.sim.sensing import AnalyticCamera, in_image

__all__ = ["RunResult", "Trace", "TRACE_COLUMNS", "simulate"]

FloatArray = NDArray[np.float64]

TRACE_COLUMNS = (
    "t_s", "x_m", "y_m", "heading_rad", "u_px", "v_px", "u_meas_px", "v_meas_px",
    "u_ref_px", "v_ref_px", "speed_mps", "turn_radps", "error_px",
)


@dataclass(frozen=True, slots=True)
class Trace:
    """One row per camera frame (see ``docs/outputs.md``). Arrays of shape (K,)."""

    columns: dict[str, FloatArray]
    saturated: NDArray[np.bool_]
    probing: NDArray[np.bool_]

    def __len__(self) -> int:
        return len(self.columns["t_s"])

    def __getitem__(self, name: str) -> FloatArray:
        return self.columns[name]


@dataclass(frozen=True, slots=True)
class RunResult:
    scenario: Scenario
    status: str
    trace: Trace
    metrics: dict[str, Any] = field(default_factory=dict)
    wall_time_s: float = 0.0


def _make_controller(s: Scenario, model: ImageModel, dt: float) -> FlatnessController:
    c, r = s.config.controller, s.config.robot
    limits = RobotLimits(r.max_speed_mps, r.max_turn_radps, r.max_accel_mps2, c.min_speed_mps)
    gains = Gains.from_natural_frequency(c.natural_freq_radps, c.damping)
    probe = ProbeConfig(c.probe_speed_mps, c.probe_duration_s)
    return FlatnessController(model, gains, limits, dt, n_robots=1, probe=probe)


def _pose_at(
    t_s: float, dt: float, poses: list[FloatArray], speeds: list[float], turns: list[float]
) -> FloatArray:
    """True pose at a past time, from the logged tick poses and the commands held between them."""
    if t_s <= 0.0:
        return poses[0]
    j = min(int(math.floor(t_s / dt + 1e-9)), len(speeds) - 1)
    rem = t_s - j * dt
    if rem <= 1e-12:
        return poses[j]
    return step_unicycle(poses[j], speeds[j], turns[j], rem)


def simulate(
    scenario: Scenario,
    *,
    model: ImageModel | None = None,
    progress: Callable[[float], None] | None = None,
) -> RunResult:
    """Run ``scenario`` in closed loop.

    Parameters
    ----------
    scenario : Scenario
    model : ImageModel, optional
        The controller's camera model; defaults to the exact limited parameters of the true camera.
    progress : callable, optional
        Called with the fraction done (0..1) about a hundred times during the run.
    """
    cfg = scenario.config
    sens = cfg.sensing
    dt = 1.0 / sens.rate_hz
    n_steps = max(1, int(round(cfg.run.duration_s * sens.rate_hz)))
    rng = np.random.default_rng(cfg.run.seed)
    g = scenario.ground_to_image
    w_px, h_px = scenario.width_px, scenario.height_px
    camera = AnalyticCamera(g, w_px, h_px, sens.noise_px, sens.dropout)
    model = model if model is not None else scenario.exact_image_model()
    controller = _make_controller(scenario, model, dt)
    obs_gains = ObserverGains.steady_state_kalman(
        dt, cfg.observer.accel_noise_px_s2, max(sens.noise_px, cfg.observer.min_noise_px)
    )
    observer = ImageObserver(obs_gains, n_robots=1, latency_s=sens.latency_s)
    reference = scenario.reference

    cols = {name: np.full(n_steps, np.nan) for name in TRACE_COLUMNS}
    saturated = np.zeros(n_steps, dtype=bool)
    probing = np.zeros(n_steps, dtype=bool)
    poses: list[FloatArray] = [np.array(scenario.start_pose, dtype=np.float64)]
    speeds: list[float] = []
    turns: list[float] = []
    status = "completed"
    started = time.perf_counter()
    every = max(1, n_steps // 100)
    k = 0
    for k in range(n_steps):
        t = k * dt
        pose = poses[-1]
        true_px = camera.project(pose)
        ref: FlatReference = reference.at(t)
        t_cap = t - sens.latency_s
        meas = camera.measure(_pose_at(t_cap, dt, poses, speeds, turns), rng)
        estimate = observer.step(t, meas[None, :])
        last = observer.last_measurement_t_s[0]
        since = t - (last if np.isfinite(last) else 0.0)
        if not in_image(true_px, w_px, h_px):
            status = "left_view"
        elif since > sens.lost_after_s:
            status = "tracking_lost"
        if status != "completed":
            controller.stop()
            speed, turn = 0.0, 0.0
        else:
            out = controller.step(
                t, estimate, FlatReference(ref.position_px[None], ref.velocity_px_s[None],
                                           ref.accel_px_s2[None]),
                tracked=observer.tracked,
            )
            observer.push_input(t, out.flat_accel_px_s2)
            speed, turn = float(out.command.speed_mps[0]), float(out.command.turn_radps[0])
            saturated[k], probing[k] = bool(out.saturated[0]), bool(out.probing[0])
        cols["t_s"][k] = t
        cols["x_m"][k], cols["y_m"][k], cols["heading_rad"][k] = pose
        cols["u_px"][k], cols["v_px"][k] = true_px
        cols["u_meas_px"][k], cols["v_meas_px"][k] = meas
        cols["u_ref_px"][k], cols["v_ref_px"][k] = ref.position_px
        cols["speed_mps"][k], cols["turn_radps"][k] = speed, turn
        cols["error_px"][k] = math.hypot(*(true_px - ref.position_px))
        speeds.append(speed)
        turns.append(turn)
        poses.append(step_unicycle(pose, speed, turn, dt))
        if progress is not None and k % every == 0:
            progress(k / n_steps)
        if status != "completed":
            break
    n = k + 1
    trace = Trace({name: col[:n] for name, col in cols.items()}, saturated[:n], probing[:n])
    metrics = compute_metrics(trace, status, dt)
    if progress is not None:
        progress(1.0)
    return RunResult(scenario, status, trace, metrics, time.perf_counter() - started)
