"""Run a scenario in closed loop and record what happened.

One camera period per step: the camera captures the true pose ``latency_s`` before the tick, the
observer fuses that measurement, the reference is evaluated (a time-parameterised curve, or the
closest point of a path to the *estimated* position), the controller computes a command, and the
robot integrates that command exactly until the next tick. The observer, the reference and the
controller never see ground truth; only the evaluation (error, status, collisions) does.

The sensor is chosen from the scenario by :func:`_make_sensor` (:mod:`pixelpath.sim.vision_sensing`):
the analytic camera, the moving analytic camera, or the vision stack on rendered frames. Every
sensor returns positions in the reference image (the camera at ``t = 0``), gated against the
observer's prediction; the error and the field of view are judged there too, on the tracked point
(the axle centre, or the marker centre in rendered sensing).
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import NDArray

from pixelpath.calibration import Calibration
from pixelpath.control import (
    ControllerBase,
    ControlOutput,
    FlatnessController,
    Gains,
    ProbeConfig,
    PurePursuitController,
    RobotLimits,
    StanleyController,
)
from pixelpath.estimation.observer import ImageObserver, ObserverGains
from pixelpath.geometry.camera import in_image
from pixelpath.geometry.image_model import ImageModel
from pixelpath.geometry.polygons import polygon_contains, polygon_signed_distance
from pixelpath.path.follow import PathFollower, PathFrame
from pixelpath.records import FlatReference, FlatState
from pixelpath.report.metrics import compute_metrics
from pixelpath.scenario import Scenario, WaypointsConfig
from pixelpath.sim.calibration_run import ExcitationRun, calibrate_in_sim, calibration_metrics
from pixelpath.sim.dynamics import step_unicycle
from pixelpath.sim.result import TRACE_COLUMNS, RunResult, Trace
from pixelpath.sim.sensing import AnalyticCamera
from pixelpath.sim.vision_sensing import (
    AnalyticSensor,
    MovingAnalyticSensor,
    RenderedSensor,
    Sensor,
)

if TYPE_CHECKING:
    from pixelpath.sim.video import RunVideo

__all__ = ["TRACE_COLUMNS", "RunResult", "Trace", "make_controller", "simulate"]

FloatArray = NDArray[np.float64]


def make_controller(s: Scenario, model: ImageModel, dt: float) -> ControllerBase:
    """The controller named by ``controller.kind``, configured from the scenario."""
    c, r = s.config.controller, s.config.robot
    limits = RobotLimits(r.max_speed_mps, r.max_turn_radps, r.max_accel_mps2, c.min_speed_mps)
    probe = ProbeConfig(c.probe_speed_mps, c.probe_duration_s)
    if c.kind == "flatness":
        gains = Gains.from_natural_frequency(c.natural_freq_radps, c.damping)
        return FlatnessController(model, gains, limits, dt, n_robots=1, probe=probe)
    assert s.path is not None  # checked when the scenario was resolved
    if c.kind == "pure_pursuit":
        return PurePursuitController(
            model, limits, dt, s.path, probe=probe, lookahead_px=c.lookahead_px
        )
    return StanleyController(
        model,
        limits,
        dt,
        s.path,
        probe=probe,
        cross_track_gain=c.cross_track_gain,
        heading_gain_radps=c.heading_gain_radps,
        softening_px_s=c.softening_px_s,
    )


def _make_follower(s: Scenario, model: ImageModel, dt: float) -> PathFollower:
    """The path follower, with its window and end speed derived from the model and the limits."""
    cfg = s.config.reference
    assert isinstance(cfg, WaypointsConfig) and s.path is not None
    path = s.path
    grid = path.point(np.linspace(0.0, path.s_max, 401))
    m_per_px = model.speed_scale(grid)
    # fastest the robot can move in the image in one frame, with margin: the progress window
    window = 3.0 * s.config.robot.max_speed_mps / float(m_per_px.min()) * dt + 2.0
    # image speed at the goal: twice the controller's speed floor, in px/s there
    end_speed = 2.0 * s.config.controller.min_speed_mps / float(m_per_px[-1])
    speed = cfg.speed_px_s
    return PathFollower(
        path,
        speed_px_s=speed,
        dt_s=dt,
        window_forward_px=window,
        timing=cfg.timing,
        decel_px_s2=cfg.decel_px_s2,
        end_speed_px_s=min(end_speed, speed),
    )


def _pose_at(
    t_s: float, dt: float, poses: list[FloatArray], speeds: list[float], turns: list[float]
) -> FloatArray:
    """True pose at a past time, from the logged tick poses and the commands held between them."""
    if t_s <= 0.0:
        return poses[0]
    j = min(math.floor(t_s / dt + 1e-9), len(speeds) - 1)
    rem = t_s - j * dt
    if rem <= 1e-12:
        return poses[j]
    return step_unicycle(poses[j], speeds[j], turns[j], rem)


def _batch1(ref: FlatReference) -> FlatReference:
    if ref.position_px.ndim == 2:
        return ref
    return FlatReference(ref.position_px[None], ref.velocity_px_s[None], ref.accel_px_s2[None])


def _make_sensor(scenario: Scenario, camera: AnalyticCamera) -> Sensor:
    """The sensor named by ``sensing.mode``, the camera's motion and ``sensing.stabilize``.

    Analytic with a fixed camera and no stabilisation: ``camera`` itself, used exactly as before
    (same random draws). Analytic with a moving camera (or stabilisation): the moving analytic
    sensor. Rendered: the vision stack, its reference frame's noise drawn from its own generator.
    """
    cfg = scenario.config
    if cfg.sensing.mode == "rendered":
        reference_rng = np.random.default_rng([cfg.run.seed, 0x726566])
        return RenderedSensor.from_scenario(scenario, reference_rng=reference_rng)
    if scenario.camera_moves or scenario.stabilizes:
        return MovingAnalyticSensor.from_scenario(scenario)
    return AnalyticSensor(camera)


def _prediction(observer: ImageObserver, dt: float) -> FloatArray | None:
    """Where the next measurement should be: the observer's state at the last capture, advanced
    one period at its velocity; None until the robot has been tracked."""
    if not bool(observer.tracked[0]):
        return None
    state = observer.predicted()
    out: FloatArray = state.position_px[0] + dt * state.velocity_px_s[0]
    return out


def simulate(
    scenario: Scenario,
    *,
    model: ImageModel | None = None,
    progress: Callable[[float], None] | None = None,
    video: Path | None = None,
) -> RunResult:
    """Run ``scenario`` in closed loop.

    Parameters
    ----------
    scenario : Scenario
    model : ImageModel, optional
        The controller's camera model; defaults to the exact limited parameters of the true camera
        (of the tracked point's plane, :meth:`Scenario.exact_image_model`).
    progress : callable, optional
        Called with the fraction done (0..1) about a hundred times during the run.
    video : Path, optional
        Also write the camera view with overlays here (mp4v, one frame per camera frame; see
        :mod:`pixelpath.sim.video`). Written atomically: nothing is left behind on an error.
    """
    if video is None:
        return _run(scenario, model, progress, None)
    from pixelpath.sim.video import RunVideo

    cfg = scenario.config
    with RunVideo(Path(video), scenario, fps=cfg.sensing.rate_hz, seed=cfg.run.seed) as out:
        return _run(scenario, model, progress, out)


def _run(
    scenario: Scenario,
    model: ImageModel | None,
    progress: Callable[[float], None] | None,
    video: RunVideo | None,
) -> RunResult:
    cfg = scenario.config
    sens = cfg.sensing
    dt = 1.0 / sens.rate_hz
    n_steps = max(1, round(cfg.run.duration_s * sens.rate_hz))
    rng = np.random.default_rng(cfg.run.seed)
    # the true image of the tracked point (axle centre, or marker centre when rendered) in the
    # reference image: field of view, collisions and the error are judged on it
    g = scenario.tracked_to_image
    w_px, h_px = scenario.width_px, scenario.height_px
    camera = AnalyticCamera(g, w_px, h_px, sens.noise_px, sens.dropout)
    sensor = _make_sensor(scenario, camera)
    excitation: ExcitationRun | None = None
    calibration: Calibration | None = None
    if model is None and cfg.calibration.source == "motion":
        # its own random stream: the task then sees the same noise as with the exact model
        excitation = calibrate_in_sim(
            scenario, sensor, np.random.default_rng([cfg.run.seed, 0xCA1])
        )
        calibration = excitation.calibration
    elif model is None and cfg.calibration.source == "file":
        calibration = scenario.calibration_file
    if calibration is not None:
        model = calibration.model
    model = model if model is not None else scenario.exact_image_model()
    controller = make_controller(scenario, model, dt)
    obs_gains = ObserverGains.steady_state_kalman(
        dt, cfg.observer.accel_noise_px_s2, max(sens.noise_px, cfg.observer.min_noise_px)
    )
    observer = ImageObserver(obs_gains, n_robots=1, latency_s=sens.latency_s)
    follower = _make_follower(scenario, model, dt) if scenario.path is not None else None
    timed = scenario.reference
    obstacles = scenario.obstacles
    boxes = [(p, p.min(axis=0), p.max(axis=0)) for p in obstacles]
    goal = scenario.path.waypoints_px[-1] if scenario.path is not None else None
    arrive_px = cfg.reference.arrive_px if isinstance(cfg.reference, WaypointsConfig) else 0.0

    cols = {name: np.full(n_steps, np.nan) for name in TRACE_COLUMNS}
    progress_px = np.full(n_steps, np.nan)
    saturated = np.zeros(n_steps, dtype=bool)
    probing = np.zeros(n_steps, dtype=bool)
    poses: list[FloatArray] = [np.array(scenario.start_pose, dtype=np.float64)]
    speeds: list[float] = []
    turns: list[float] = []
    status = "completed" if follower is None else "timeout"
    ended = False
    braking = False
    arrival_time: float | None = None
    started = time.perf_counter()
    every = max(1, n_steps // 100)
    k = 0
    for k in range(n_steps):
        t = k * dt
        pose = poses[-1]
        true_px = camera.project(pose)
        t_cap = t - sens.latency_s
        pose_cap = _pose_at(t_cap, dt, poses, speeds, turns)
        meas = sensor.measure(t_cap, pose_cap, rng, predicted_px=_prediction(observer, dt))
        estimate: FlatState = observer.step(t, meas[None, :])
        last = observer.last_measurement_t_s[0]
        since = t - (last if np.isfinite(last) else 0.0)

        if follower is not None:
            ref: FlatReference = follower.at(t, estimate.position_px)
        else:
            assert timed is not None
            ref = _batch1(timed.at(t))

        if not in_image(true_px, w_px, h_px):
            status, ended = "left_view", True
        elif since > sens.lost_after_s:
            status, ended = "tracking_lost", True
        elif any(
            bool(np.all((true_px >= lo) & (true_px <= hi))) and bool(polygon_contains(p, true_px))
            for p, lo, hi in boxes
        ):
            status, ended = "collided", True

        out: ControlOutput | None = None
        if ended:
            controller.stop()  # at once, never a stale command
            speed, turn = 0.0, 0.0
        else:
            if isinstance(ref, PathFrame) and bool(ref.done[0]):
                braking = True
            if braking:
                out = controller.brake(estimate)
            else:
                out = controller.step(t, estimate, ref, tracked=observer.tracked)
            observer.push_input(t, out.flat_accel_px_s2)
            speed, turn = float(out.command.speed_mps[0]), float(out.command.turn_radps[0])
            saturated[k], probing[k] = bool(out.saturated[0]), bool(out.probing[0])
        if isinstance(ref, PathFrame):
            progress_px[k] = float(ref.arc_px[0])
        cols["t_s"][k] = t
        cols["x_m"][k], cols["y_m"][k], cols["heading_rad"][k] = pose
        cols["u_px"][k], cols["v_px"][k] = true_px
        cols["u_meas_px"][k], cols["v_meas_px"][k] = meas
        cols["u_ref_px"][k], cols["v_ref_px"][k] = ref.position_px[0]
        if video is not None:
            video.add(
                t_cap,
                pose_cap,
                frame=sensor.last_frame,
                true_px=true_px,
                reference_px=ref.position_px[0],
                measured_px=meas,
            )
        cols["speed_mps"][k], cols["turn_radps"][k] = speed, turn
        speeds.append(speed)
        turns.append(turn)
        poses.append(step_unicycle(pose, speed, turn, dt))
        if progress is not None and k % every == 0:
            progress(k / n_steps)
        if braking and not ended and speed == 0.0:
            # stopped at the goal: arrived if close enough (judged on the true position)
            assert goal is not None
            final_px = camera.project(poses[-1])
            near = math.hypot(*(final_px - goal)) <= arrive_px
            status, ended = ("arrived" if near else "missed_goal"), True
            arrival_time = (k + 1) * dt if near else None
        if ended:
            break
    n = k + 1
    columns = {name: col[:n] for name, col in cols.items()}
    true_track = np.stack([columns["u_px"], columns["v_px"]], axis=-1)
    if scenario.path is not None:
        # the error of a path run is the cross-track distance to the path (exact, all frames at once)
        columns["error_px"] = np.asarray(scenario.path.closest(true_track).distance_px, dtype=float)
        columns["progress_px"] = progress_px[:n]
    else:
        ref_track = np.stack([columns["u_ref_px"], columns["v_ref_px"]], axis=-1)
        columns["error_px"] = np.linalg.norm(true_track - ref_track, axis=-1)
    trace = Trace(columns, saturated[:n], probing[:n])
    metrics = compute_metrics(trace, status, dt)
    if scenario.path is not None:
        assert goal is not None
        metrics["arrival_time_s"] = arrival_time
        final_px = camera.project(poses[-1])
        metrics["final_goal_distance_px"] = float(math.hypot(*(final_px - goal)))
        metrics["path_length_px"] = float(scenario.path.length_px)
    if obstacles:
        clearance = min(float(polygon_signed_distance(p, true_track).min()) for p in obstacles)
        metrics["min_obstacle_clearance_px"] = clearance
    metrics["controller"] = cfg.controller.kind
    if calibration is not None:
        metrics.update(calibration_metrics(calibration, scenario.exact_image_model(), (w_px, h_px)))
    if progress is not None:
        progress(1.0)
    return RunResult(scenario, status, trace, metrics, time.perf_counter() - started, excitation)
