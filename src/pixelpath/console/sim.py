"""The console on the simulator: a scenario's world in real time, driven by the operator.

:class:`SimConsole` builds the scenario's loop, sensor and camera model as ``pixelpath sim`` does
(:func:`pixelpath.sim.world.prepare`), puts every robot idle (the operator gives the tasks), and
runs it with :func:`pixelpath.runtime.run` on a :class:`~pixelpath.runtime.clocks_realtime.RealtimeClock`
until it is closed or interrupted, feeding a :class:`~pixelpath.console.hub.ConsoleHub` from
``on_step``.

:class:`ConsoleWorld` is its measurement source and actuator: the robots' true poses, integrated
exactly over each period, measured by the scenario's sensor, with a referee that stops (latched,
through the loop) a robot that leaves the view, enters an obstacle or touches another robot — once,
when it happens, so that after a reset the operator can drive it out again. Unlike the batch
simulator it keeps no per-step log (it runs for hours) and never ends an episode: a robot that
arrives waits for its next path. The frames shown are the sensor's own in rendered sensing, and
otherwise rendered by the simulator's renderer (without the camera effects: noise, blur, its JPEG
pass) on the hub's thread, only when a browser is ready for one.
"""

from __future__ import annotations

import math
from collections import deque
from collections.abc import Callable
from typing import Any

import numpy as np
from numpy.typing import NDArray

from pixelpath._types import FloatArray
from pixelpath.console.hub import ConsoleHub, Frame, Scene
from pixelpath.console.plan import ScenarioPlanner
from pixelpath.console.server import ConsoleServer
from pixelpath.geometry.camera import in_image
from pixelpath.geometry.polygons import polygon_contains
from pixelpath.kinematics import step_unicycle
from pixelpath.records import LoopOutput, Measurement, RobotId
from pixelpath.runtime import Loop, run
from pixelpath.runtime.clocks_realtime import RealtimeClock
from pixelpath.scenario import Scenario
from pixelpath.sim.vision_sensing import Sensor

__all__ = ["ConsoleWorld", "SimConsole"]


class ConsoleWorld:
    """The simulated robots and camera for the console (a measurement source and an actuator).

    Parameters
    ----------
    scenario : Scenario
    loop : Loop
        The referee stops robots through it.
    sensor : Sensor
        The scenario's sensor (:func:`pixelpath.sim.world.make_sensor`).
    rng : numpy.random.Generator
        The sensor's noise.
    trail_steps : int
        How many recent true positions :attr:`trail` keeps.
    """

    def __init__(
        self,
        scenario: Scenario,
        loop: Loop,
        sensor: Sensor,
        rng: np.random.Generator,
        *,
        trail_steps: int = 20_000,
    ) -> None:
        self.scenario = scenario
        self.loop = loop
        self.sensor = sensor
        self.rng = rng
        cfg = scenario.config
        self.dt_s = 1.0 / cfg.sensing.rate_hz
        self.latency_s = cfg.sensing.latency_s
        self.names: tuple[RobotId, ...] = tuple(r.name for r in scenario.robots)
        self.marker_ids = [r.marker_id for r in scenario.robots]
        self.poses: FloatArray = np.array([r.start_pose for r in scenario.robots], dtype=float)
        n_hist = max(2, math.ceil(self.latency_s / self.dt_s) + 2)
        # (t, poses, speeds, turns) of the last few ticks, for the capture ``latency_s`` back
        self._history: deque[tuple[float, FloatArray, FloatArray, FloatArray]] = deque(
            maxlen=n_hist
        )
        self._g = scenario.tracked_to_image
        self._size = (scenario.width_px, scenario.height_px)
        self._obstacles = scenario.obstacles
        self._radius_m = cfg.markers.body_radius_m
        self._bad = np.zeros(len(self.names), dtype=bool)  # in a bad spot at the last judgement
        self._t = 0.0
        self._t_cap = 0.0
        self._pose_cap = self.poses.copy()
        #: Recent true tracked points: (loop time [s], (R, 2) [px]).
        self.trail: deque[tuple[float, FloatArray]] = deque(maxlen=trail_steps)
        self._renderer: Any = None
        self._render_rng = np.random.default_rng([cfg.run.seed, 0x636F6E73])
        cam = scenario.camera
        self._camera = cam
        motion_cfg = cfg.camera.motion
        self._motion: Any = None
        if cam is not None and motion_cfg is not None:
            from pixelpath.sim.camera_motion import CameraMotion

            self._motion = CameraMotion.from_config(cam, motion_cfg)

    # ------------------------------------------------------------------ the referee
    def _judge(self, t_s: float) -> None:
        px = self._g.apply(self.poses[:, :2])
        self.trail.append((t_s, px))
        w, h = self._size
        why: list[str | None] = [None] * len(self.names)
        inside = in_image(px, w, h)
        for i in range(len(self.names)):
            if not inside[i]:
                why[i] = "left the view"
                continue
            for k, poly in enumerate(self._obstacles):
                if bool(polygon_contains(poly, px[i])):
                    why[i] = f"hit obstacles[{k}]"
                    break
        for i in range(len(self.names)):
            for j in range(i + 1, len(self.names)):
                d = math.dist(self.poses[i, :2], self.poses[j, :2])
                if d < 2.0 * self._radius_m:
                    why[i] = why[i] or f"touched {self.names[j]}"
                    why[j] = why[j] or f"touched {self.names[i]}"
        for i, reason in enumerate(why):
            bad = reason is not None
            if bad and not self._bad[i]:
                self.loop.stop(self.names[i], f"simulator: {reason}")
            self._bad[i] = bad

    # ------------------------------------------------------------------ ports
    def read(self, t_s: float, predicted_px: FloatArray) -> list[Measurement]:
        """Judge the truth at ``t_s``, then measure every robot as the camera saw it at capture."""
        self._t = t_s
        self._judge(t_s)
        t_cap = t_s - self.latency_s
        self._t_cap = t_cap
        self._pose_cap = self._poses_at(t_cap)
        measured = np.asarray(
            self.sensor.measure(t_cap, self._pose_cap, self.rng, predicted_px=predicted_px),
            dtype=np.float64,
        ).reshape(len(self.names), 2)
        return [
            Measurement(t_cap, name, measured[i])
            for i, name in enumerate(self.names)
            if math.isfinite(measured[i, 0])
        ]

    def _poses_at(self, t_s: float) -> FloatArray:
        if self.latency_s <= 0.0 or not self._history:
            return self.poses.copy()
        for t0, poses, speed, turn in reversed(self._history):
            if t0 <= t_s + 1e-12:
                return np.asarray(step_unicycle(poses, speed, turn, t_s - t0), dtype=np.float64)
        return self._history[0][1].copy()

    def send(self, output: LoopOutput) -> None:
        """Integrate every robot's command exactly over one period."""
        speed = output.values[:, 0].copy()
        turn = output.values[:, 1].copy()
        self._history.append((output.t_s, self.poses.copy(), speed, turn))
        self.poses = np.asarray(step_unicycle(self.poses, speed, turn, self.dt_s), dtype=float)

    def stop_all(self) -> None:
        """Nothing to send: a simulated robot stops when the run stops."""

    def failures(self) -> list[tuple[RobotId, str]]:
        """Simulated links never fail."""
        return []

    # ------------------------------------------------------------------ the view
    def frame(self) -> Frame | None:
        """This step's camera frame for the console: the sensor's own, or a deferred rendering."""
        own = self.sensor.last_frame
        if own is not None:
            return np.asarray(own, dtype=np.uint8)
        if self._camera is None:
            return None
        t_cap, poses = self._t_cap, self._pose_cap.copy()
        return lambda: self._render(t_cap, poses)

    def _render(self, t_cap: float, poses: FloatArray) -> NDArray[np.uint8]:
        """Render the frame of ``poses`` at ``t_cap`` (on the hub's thread)."""
        if self._renderer is None:
            from dataclasses import replace

            from pixelpath.sim.render import Renderer
            from pixelpath.sim.vision_sensing import make_renderer

            # a view for a person, not a detector's input: without the camera effects (sensor
            # noise, blur, the renderer's own JPEG pass), which cost ~70 % of the rendering
            cfg = make_renderer(self.scenario).config
            clean = replace(cfg, noise_sigma=0.0, blur_px=0.0, jpeg_quality=100)
            self._renderer = Renderer.from_config(clean)
        from pixelpath.sim.camera_motion import camera_world_to_image

        assert self._camera is not None
        p = camera_world_to_image(self._camera, self._motion, t_cap)
        image: NDArray[np.uint8] = self._renderer.render(
            p, poses, self.marker_ids, self._render_rng
        ).image
        return image


class SimConsole:
    """A scenario in real time with the console: loop, world, clock, hub and server.

    Parameters
    ----------
    scenario : Scenario
    host, port, token : as for :class:`~pixelpath.console.server.ConsoleServer`
    speed : float
        Simulated seconds per wall second (1: real time).
    jpeg_quality : int
    allow_origins : sequence of str

    Examples
    --------
    ::

        with SimConsole(load_example("demo"), port=0) as console:
            print(console.url)
            console.run()                 # until Ctrl-C, or console.close() from another thread
    """

    def __init__(
        self,
        scenario: Scenario,
        *,
        host: str = "127.0.0.1",
        port: int = 8780,
        token: str | None = None,
        speed: float = 1.0,
        jpeg_quality: int = 80,
        allow_origins: tuple[str, ...] = (),
    ) -> None:
        from pixelpath.sim.world import prepare

        sim = prepare(scenario)
        self.scenario = scenario
        self.loop = sim.loop
        for name in self.loop.robots:  # the operator gives the tasks
            self.loop.set_task(name, None)
        rng = np.random.default_rng(scenario.config.run.seed)
        self.world = ConsoleWorld(scenario, self.loop, sim.world.sensor, rng)
        self.clock = RealtimeClock(self.loop.dt_s, speed=speed)
        self.hub = ConsoleHub(
            Scene.from_scenario(scenario),
            operator=self.loop,
            planner=ScenarioPlanner(scenario),
            jpeg_quality=jpeg_quality,
        )
        self.server = ConsoleServer(
            self.hub, host=host, port=port, token=token, allow_origins=allow_origins
        )
        self.steps = 0
        self.last: LoopOutput | None = None
        #: Wall time of each step's loop work (read, step, send, hub) [s], recent steps.
        self.step_s: deque[float] = deque(maxlen=20_000)

    @property
    def url(self) -> str:
        return self.server.url

    def start(self) -> None:
        """Start serving (the loop runs in :meth:`run`)."""
        self.server.start()

    def run(self, *, until: Callable[[LoopOutput], bool] | None = None) -> LoopOutput | None:
        """Drive the loop in real time until :meth:`close`, ``until`` or Ctrl-C (blocking)."""
        import time

        hub, world, clock = self.hub, self.world, self.clock

        def on_step(out: LoopOutput) -> None:
            hub.on_step(out, world.frame())
            self.steps += 1
            self.step_s.append(time.monotonic() - clock.tick_wall_s)

        self.last = run(self.loop, world, world, clock, until=until, on_step=on_step)
        return self.last

    def close(self) -> None:
        """End :meth:`run` at its next tick and stop the server."""
        self.clock.close()
        self.server.close()

    def __enter__(self) -> SimConsole:
        self.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
