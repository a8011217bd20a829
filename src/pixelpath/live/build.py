"""The loop of a live config: what ``pixelpath run``, ``pixelpath replay`` and ``pixelpath calibrate
drive`` build from the same file, with the simulator's builder
(:func:`pixelpath.sim.world.build_loop`), so a live loop is configured exactly as a simulated one."""

from __future__ import annotations

import numpy as np

from pixelpath._types import FloatArray
from pixelpath.control import RobotLimits
from pixelpath.geometry.image_model import ImageModel
from pixelpath.live.config import LiveConfig, task_from_config
from pixelpath.runtime import Loop, PathTask, SupervisorConfig, Task

__all__ = ["DEFAULT_RATE_HZ", "live_loop", "live_rate_hz", "path_polylines"]

#: The loop's camera rate when neither ``[camera] fps`` nor the lab's says otherwise [Hz].
DEFAULT_RATE_HZ = 30.0


def live_rate_hz(config: LiveConfig) -> float:
    """The camera rate the loop is designed for: ``[camera] fps``, else the lab's, else 30 Hz."""
    if config.camera.fps is not None:
        return float(config.camera.fps)
    if config.lab is not None:
        return float(config.lab.fps)
    return DEFAULT_RATE_HZ


def live_tasks(config: LiveConfig, image_size_px: tuple[int, int]) -> dict[str, Task | None]:
    """Each robot's task from its ``task`` table (None: it holds still until one arrives)."""
    return {
        r.name: None
        if r.task is None
        else task_from_config(r.task, image_size_px=image_size_px, where=f"robots.{r.name}.task")
        for r in config.robots
    }


def live_loop(
    config: LiveConfig,
    model: ImageModel,
    image_size_px: tuple[int, int],
    *,
    latency_s: float = 0.0,
) -> Loop:
    """The loop of ``config`` with the image model ``model`` (the calibration)."""
    from pixelpath.sim.world import build_loop, controller_spec

    tasks = live_tasks(config, image_size_px)
    robots = []
    for r in config.robots:
        c = r.controller if r.controller is not None else config.controller
        limits = RobotLimits(r.max_speed_mps, r.max_turn_radps, r.max_accel_mps2, c.min_speed_mps)
        robots.append((r.name, limits, controller_spec(c), tasks[r.name]))
    sup = config.supervisor
    rate_hz = live_rate_hz(config)
    safety = None
    if config.safety.is_on(len(robots)):  # as in scenarios: on with several robots
        from pixelpath.control.safety import SafetyFilter

        o = config.observer
        settings = config.safety.filter_config(
            body_radius_m=config.markers.body_radius_m,
            max_speeds_mps=[r.max_speed_mps for r in config.robots],
            max_accels_mps2=[r.max_accel_mps2 for r in config.robots],
            dt_s=1.0 / rate_hz,
            accel_noise_px_s2=o.accel_noise_px_s2,
            meas_noise_px=o.min_noise_px,
            latency_s=latency_s,
        )
        safety = SafetyFilter(
            model,
            settings,
            [limits for _, limits, _, _ in robots],
            1.0 / rate_hz,
            image_size_px=image_size_px,
        )
    return build_loop(
        robots,
        model,
        rate_hz=rate_hz,
        observer=config.observer,
        noise_px=0.0,
        latency_s=latency_s,
        supervisor=SupervisorConfig(
            lost_after_s=sup.lost_after_s,
            frame_timeout_s=sup.frame_timeout_s,
            frame_overdue_s=1.0 / rate_hz + sup.overdue_margin_s,
        ),
        safety=safety,
    )


def path_polylines(tasks: dict[str, Task | None]) -> dict[str, FloatArray]:
    """Each path task's path sampled as a polyline (K, 2) [px], for the recording's annotations."""
    out: dict[str, FloatArray] = {}
    for name, task in tasks.items():
        if isinstance(task, PathTask):
            s = np.linspace(0.0, task.path.s_max, 200)
            out[name] = np.asarray(task.path.point(s), dtype=np.float64)
    return out
