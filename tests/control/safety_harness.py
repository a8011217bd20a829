"""Closed-loop harness for the safety filter (tests and benchmarks only; not part of the package).

N unicycles start on a circle on the floor and swap to the antipodes. Each frame: the true poses two
frames ago are projected by the camera, 0.5 px noise is added, a batched ``ImageObserver`` (with the
2-frame latency) estimates the flat state, a batched ``FlatnessController`` tracks a straight timed
reference from start to goal, an optional filter changes the commands, and the unicycles are
integrated exactly (``step_unicycle``). The harness judges collisions on the true poses.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from pixelpath.control import FlatnessController, Gains, ProbeConfig, RobotLimits
from pixelpath.control.safety import SafetyConfig, SafetyFilter, estimate_margin_px
from pixelpath.estimation import ImageObserver, ObserverGains
from pixelpath.flatness import controls_to_flat_input
from pixelpath.geometry import ImageModel, PinholeCamera
from pixelpath.kinematics import step_unicycle
from pixelpath.records import Command, FlatReference

FloatArray = NDArray[np.float64]

CAMERA = PinholeCamera(1280, 720, focal_px=1000, height_m=3.0, tilt_deg=20)
IMAGE_SIZE = (1280, 720)
DT_S = 1.0 / 30.0
LATENCY_FRAMES = 2
NOISE_PX = 0.5
ACCEL_NOISE_PX_S2 = 40.0  # the observer's white-noise acceleration
BODY_FRACTION = (
    0.4  # body radius / radius_m: bodies touch at 0.8 radius_m; below radius_m is a collision
)
CIRCLE_CENTER_M = np.array([0.0, 0.15])  # inside the footprint of the tilted camera


def camera_model() -> ImageModel:
    return ImageModel.from_ground_to_image(CAMERA.ground_to_image, CAMERA.principal)


# the filter's own wrapper signature: (position_px, velocity_px_s, prev_speed, nominal, active) -> command
FilterFn = Callable[[FloatArray, FloatArray, FloatArray, Command, NDArray[np.bool_]], Command]

#: The image velocity each robot's reference asks for in the current step (as the runtime loop
#: passes it to the filter: the reference's velocity plus a 1/s pull towards it); filter functions
#: may read ``DESIRED[0]``.
DESIRED: list[FloatArray] = [np.zeros((0, 2))]


@dataclass
class SwapRun:
    n: int
    min_separation_m: float
    radius_m: float
    arrived: NDArray[np.bool_]
    final_error_m: FloatArray
    steps: int
    filter_time_s: list[float] = field(default_factory=list)
    total_time_s: float = 0.0
    interventions: int = 0
    infeasible: int = 0
    arrival_time_s: float = float("nan")
    poses: list[FloatArray] = field(default_factory=list)
    est_error_px: list[FloatArray] = field(
        default_factory=list
    )  # |estimate - true now|, (N,) per step


def swap_setup(n: int, *, circle_radius_m: float = 0.95) -> tuple[FloatArray, FloatArray, float]:
    """Starts, goals (floor, metres, true camera ground frame) and a safety radius that fits n."""
    ang = 2 * np.pi * np.arange(n) / n + 0.1
    ring = np.stack([np.cos(ang), np.sin(ang)], axis=-1) * circle_radius_m
    starts = CIRCLE_CENTER_M + ring
    goals = CIRCLE_CENTER_M - ring
    spacing = 2 * circle_radius_m * np.sin(np.pi / n) if n > 1 else 1.0
    radius = float(min(0.25, 0.4 * spacing))
    return starts, goals, radius


def run_swap(
    n: int,
    *,
    safety: bool | FilterFn = True,
    seed: int = 0,
    speed_mps: float = 0.15,
    horizon_s: float | None = None,
    config: SafetyConfig | None = None,
    limits: RobotLimits | None = None,
    circle_radius_m: float = 0.95,
    arrive_tol_m: float = 0.05,
    record: bool = False,
    reprobe: bool = True,
) -> SwapRun:
    """One swap run. ``safety``: True (our filter), False (none), or a filter function."""
    rng = np.random.default_rng(seed)
    model = camera_model()
    g2i = CAMERA.ground_to_image
    lim = limits if limits is not None else RobotLimits(max_speed_mps=0.4, max_turn_radps=2.5)
    starts, goals, radius = swap_setup(n, circle_radius_m=circle_radius_m)
    margin = estimate_margin_px(DT_S, ACCEL_NOISE_PX_S2, NOISE_PX, LATENCY_FRAMES * DT_S)
    cfg = (
        config
        if config is not None
        else SafetyConfig(radius_m=radius, range_m=radius + 0.6, estimate_margin_px=margin)
    )
    heading0 = np.arctan2(goals[:, 1] - starts[:, 1], goals[:, 0] - starts[:, 0])
    pose = np.concatenate([starts, heading0[:, None]], axis=1)
    # the reference in the camera's (true) ground frame, mapped to the image exactly
    length = np.linalg.norm(goals - starts, axis=1)
    direction = (goals - starts) / length[:, None]
    travel_s = float(np.max(length) / speed_mps)
    horizon = horizon_s if horizon_s is not None else travel_s + 25.0
    steps = round(horizon / DT_S)

    ctrl = FlatnessController(
        model,
        Gains.from_natural_frequency(1.2),
        lim,
        DT_S,
        n_robots=n,
        probe=ProbeConfig(speed_mps=speed_mps, duration_s=0.5),
    )
    obs = ImageObserver(
        ObserverGains.steady_state_kalman(DT_S, ACCEL_NOISE_PX_S2, NOISE_PX),
        n_robots=n,
        latency_s=LATENCY_FRAMES * DT_S,
    )
    filt: FilterFn | None
    if safety is True:
        sf = SafetyFilter(model, cfg, lim, DT_S, image_size_px=IMAGE_SIZE)

        def filt(
            c: FloatArray, cd: FloatArray, prev: FloatArray, nom: Command, act: NDArray[np.bool_]
        ) -> Command:
            res = sf.filter(c, cd, prev, nom, active=act, desired_velocity_px_s=DESIRED[0])
            run.interventions += int(res.intervened.sum())
            run.infeasible += int(res.infeasible.sum())
            return res.command

    elif safety is False:
        filt = None
    else:
        filt = safety
    run = SwapRun(n, np.inf, radius, np.zeros(n, bool), np.zeros(n), steps)
    history = [pose.copy()] * (LATENCY_FRAMES + 1)
    iu, ju = np.triu_indices(n, 1)
    goal_px = g2i.apply(goals)
    # half the arrival tolerance, in pixels where the image is coarsest
    arrive_px = 0.5 * float(
        np.min(np.linalg.norm(g2i.apply(goals + np.array([arrive_tol_m, 0.0])) - goal_px, axis=1))
    )
    done = np.zeros(n, dtype=bool)
    t0 = time.perf_counter()
    arrived_at = np.full(n, np.nan)
    for k in range(steps):
        t = k * DT_S
        seen = history[-1 - LATENCY_FRAMES]
        meas = g2i.apply(seen[:, :2]) + rng.normal(0.0, NOISE_PX, (n, 2))
        est = obs.step(t, meas)
        if record:
            run.est_error_px.append(
                np.linalg.norm(est.position_px - g2i.apply(pose[:, :2]), axis=1)
            )
        s = np.clip(speed_mps * t, 0.0, length)
        moving = (speed_mps * t < length)[:, None]
        wd = starts + direction * s[:, None]
        wd_dot = np.where(moving, direction * speed_mps, 0.0)
        cdes = g2i.apply(wd)
        # the true ground frame differs from the model's virtual one by a rigid motion: map through
        # the camera, which is exact (image velocity = J_true w_dot)
        eps = 1e-4
        cdes_dot = (g2i.apply(wd + wd_dot * eps) - g2i.apply(wd - wd_dot * eps)) / (2 * eps)
        # constant ground velocity: c_ddot = 2 r c_dot (the drift alone)
        cdes_ddot = 2.0 * model.drift_rate(cdes, cdes_dot)[:, None] * cdes_dot
        ref = FlatReference(cdes, cdes_dot, cdes_ddot)
        prev = ctrl.speed_mps.copy()
        out = ctrl.step(t, est, ref, tracked=obs.tracked)
        # the stopping law: a robot whose reference has ended and whose estimate is at its goal
        # brakes to rest and stays there (no ground truth: the goal test is in the image)
        done |= ~moving[:, 0] & (np.linalg.norm(est.position_px - goal_px, axis=1) < arrive_px)
        brake = np.maximum(prev - lim.max_accel_mps2 * DT_S, 0.0)
        cmd = Command(
            np.where(done, brake, out.command.speed_mps),
            np.where(done, 0.0, out.command.turn_radps),
        )
        if filt is not None:
            DESIRED[0] = np.where(done[:, None], np.nan, cdes_dot + (cdes - est.position_px))
            act = obs.tracked & ~done
            tf = time.perf_counter()
            cmd = filt(est.position_px, est.velocity_px_s, prev, cmd, act)
            run.filter_time_s.append(time.perf_counter() - tf)
        speed = np.clip(np.asarray(cmd.speed_mps, dtype=np.float64), 0.0, lim.max_speed_mps)
        turn = np.clip(
            np.asarray(cmd.turn_radps, dtype=np.float64), -lim.max_turn_radps, lim.max_turn_radps
        )
        ctrl.speed_mps = speed.copy()
        if reprobe:
            # a robot the filter brought below the controller's speed floor starts again from rest:
            # the flat map is singular there, so re-arm its probe (straight ahead, then track)
            slow = (
                (speed < lim.min_speed_mps) & (speed != np.asarray(out.command.speed_mps)) & ~done
            )
            if slow.any():
                ctrl.stop(np.flatnonzero(slow))
                ctrl.speed_mps = speed.copy()
        flat_accel = controls_to_flat_input(
            model,
            est.position_px,
            est.velocity_px_s,
            np.maximum(prev, lim.min_speed_mps),
            (speed - prev) / DT_S,
            turn,
        )
        obs.push_input(t, flat_accel)
        pose = step_unicycle(pose, speed, turn, DT_S)
        history.append(pose.copy())
        if record:
            run.poses.append(pose.copy())
        if len(history) > LATENCY_FRAMES + 2:
            history.pop(0)
        if n > 1:
            d = np.linalg.norm(pose[iu, :2] - pose[ju, :2], axis=1)
            run.min_separation_m = min(run.min_separation_m, float(d.min()))
        err = np.linalg.norm(pose[:, :2] - goals, axis=1)
        newly = np.isnan(arrived_at) & (err < arrive_tol_m)
        arrived_at[newly] = t
    run.total_time_s = time.perf_counter() - t0
    run.final_error_m = np.linalg.norm(pose[:, :2] - goals, axis=1)
    run.arrived = run.final_error_m < arrive_tol_m
    run.arrival_time_s = (
        float(np.nanmax(arrived_at)) if np.all(np.isfinite(arrived_at)) else float("nan")
    )
    return run
