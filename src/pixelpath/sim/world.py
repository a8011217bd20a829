"""Run a scenario in closed loop through :mod:`pixelpath.runtime`, and record what happened.

The simulator is one way of feeding the shared loop: :class:`SimWorld` is its measurement source
(the camera sees the robots' true poses ``latency_s`` before each tick) and its actuator (each robot
integrates its command exactly until the next tick), and :class:`~pixelpath.runtime.SteppedClock`
is its clock; :func:`pixelpath.runtime.run` drives them, as it drives the live system. The loop
never sees ground truth. The world does the evaluation — each robot's error, its status (left the
view, hit an obstacle or another robot, arrived, lost) — and, like a referee, stops a robot whose
episode is over.

The sensor is chosen from the scenario by :func:`make_sensor` (:mod:`pixelpath.sim.vision_sensing`):
the analytic camera, the moving analytic camera, or the vision stack on rendered frames. Every
sensor returns positions in the reference image (the camera at ``t = 0``), gated against the loop's
predictions; the error and the field of view are judged there too, on the tracked point (the axle
centre, or the marker centre in rendered sensing).
"""

from __future__ import annotations

import itertools
import math
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from pixelpath._types import FloatArray
from pixelpath.calibration import Calibration
from pixelpath.control import ProbeConfig, RobotLimits
from pixelpath.control.safety import SafetyFilter
from pixelpath.estimation.ekf import EkfParams
from pixelpath.geometry.camera import in_image
from pixelpath.geometry.homography import Homography
from pixelpath.geometry.image_model import ImageModel
from pixelpath.geometry.polygons import polygon_contains, polygon_signed_distance
from pixelpath.records import LoopOutput, Measurement, RobotId
from pixelpath.report.metrics import compute_metrics, safety_metrics
from pixelpath.runtime import (
    ControllerSpec,
    CurveTask,
    Loop,
    ObserverSpec,
    PathTask,
    RobotSpec,
    SteppedClock,
    SupervisorConfig,
    Task,
    run,
)
from pixelpath.runtime.tasks import speed_profile
from pixelpath.runtime.views import ViewsSpec
from pixelpath.scenario import RobotSetup, Scenario, WaypointsConfig
from pixelpath.scenario.schema import ControllerConfig, ObserverConfig
from pixelpath.sim.calibration_run import ExcitationRun, calibrate_in_sim, calibration_metrics
from pixelpath.sim.dynamics import ActuatorModel, Actuators, step_unicycle
from pixelpath.sim.network_sensing import RenderedViews, ViewSensor
from pixelpath.sim.result import TRACE_COLUMNS, RunResult, Trace, overall_status
from pixelpath.sim.sensing import AnalyticCamera, NetworkCameras
from pixelpath.sim.vision_sensing import (
    AnalyticSensor,
    MovingAnalyticSensor,
    RenderedSensor,
    Sensor,
)

if TYPE_CHECKING:
    from pixelpath.scenario.cameras import NetworkSetup
    from pixelpath.sim.video import RunVideo

__all__ = [
    "TRACE_COLUMNS",
    "RunResult",
    "SimSetup",
    "SimWorld",
    "Trace",
    "build_loop",
    "controller_spec",
    "loop_from_scenario",
    "prepare",
    "simulate",
]


@dataclass(slots=True)
class _RobotTruth:
    """One simulated robot: its true history, its logged rows and its episode."""

    name: RobotId
    poses: list[FloatArray]
    goal_px: FloatArray | None = None
    arrive_px: float = 0.0
    speeds: list[float] = field(default_factory=list)
    turns: list[float] = field(default_factory=list)
    rows: list[list[float]] = field(default_factory=list)
    saturated: list[bool] = field(default_factory=list)
    probing: list[bool] = field(default_factory=list)
    status: str | None = None  # set when the episode ends
    ending: str | None = None  # decided this tick (by the referee or an event), ended after logging
    arrival_time_s: float | None = None
    collided_with: str | None = None
    cameras: list[str] = field(default_factory=list)  # the controlling camera per row (network)
    min_separation_m: float = math.inf  # the least true centre distance to any other robot
    below_radius_frames: int = 0  # frames with a true separation below the safety radius
    safety_correction: list[float] = field(default_factory=list)  # per frame, 0: not intervened
    safety_infeasible: int = 0  # frames the filter had to stop it


class SimWorld:
    """The simulated robots and camera: the loop's measurement source and actuator.

    Parameters
    ----------
    loop : Loop
        The loop it feeds (the referee stops robots through it).
    sensor : Sensor
        Measures every robot's tracked point in one frame.
    to_image : Homography
        The tracked point's plane to the reference image (truth: the field of view, contacts with
        obstacles and the error are judged on it).
    size_px : (int, int)
    robots : sequence of RobotSetup
        The robots, in the loop's order: start poses, goals, arrival radii.
    dt_s, latency_s : float
        Camera period and capture-to-arrival latency [s].
    rng : numpy.random.Generator
        The sensor's noise.
    obstacles : sequence of ndarray (K, 2)
        Image polygons a robot must not enter.
    body_radius_m : float
        Two robots closer than twice this (centre to centre, on the floor) have collided.
    video : RunVideo, optional
        Gets the camera view of each frame, with the first robot's overlays.
    end_on_loss : bool
        A robot the loop lost ends its episode (``tracking_lost``); False: it goes on, stopped
        by the supervisor until it is seen again (fault campaigns).
    network : NetworkSetup, optional
        A camera network (``[[cameras]]``): ``views`` measure, every robot's truth is logged in its
        home image, and a robot has left the view when no camera sees it.
    views : ViewSensor, optional
        The network's cameras, analytic or rendered (required with ``network``).
    safety_radius_m : float, optional
        The safety filter's radius: frames with a true separation below it are counted
        (``below_radius_frames``; default twice ``body_radius_m``, i.e. contact). When it is given
        (the filter is on), robots whose episode is over are still measured, so that the filter
        keeps them as obstacles where they are (without it, as before, they are not).
    actuators : Actuators, optional
        What each robot does with the command it is sent (default: exactly that).
    """

    def __init__(
        self,
        loop: Loop,
        sensor: Sensor,
        to_image: Homography,
        size_px: tuple[int, int],
        robots: Sequence[RobotSetup],
        *,
        dt_s: float,
        latency_s: float,
        rng: np.random.Generator,
        obstacles: Sequence[FloatArray] = (),
        body_radius_m: float = 0.1,
        video: RunVideo | None = None,
        end_on_loss: bool = True,
        network: NetworkSetup | None = None,
        views: ViewSensor | None = None,
        safety_radius_m: float | None = None,
        actuators: Actuators | None = None,
    ) -> None:
        self.loop = loop
        self.actuators = actuators
        self.safety_radius_m = 2.0 * body_radius_m if safety_radius_m is None else safety_radius_m
        self.see_ended = safety_radius_m is not None
        self.network = network
        self.views = views
        # with a network, each robot's truth is judged and logged in its home image
        self._home: list[Homography] | None = None
        if network is not None:
            self._home = [network.camera(str(r.camera)).ground_to_image for r in robots]
        self.end_on_loss = end_on_loss
        self.sensor = sensor
        self.to_image = to_image
        self.size_px = size_px
        self.dt_s = dt_s
        self.latency_s = latency_s
        self.rng = rng
        self.obstacles = [(p, p.min(axis=0), p.max(axis=0)) for p in obstacles]
        self.body_radius_m = body_radius_m
        self.video = video
        self.robots = [
            _RobotTruth(r.name, [np.array(r.start_pose, dtype=np.float64)], r.goal_px, r.arrive_px)
            for r in robots
        ]
        n = len(self.robots)
        self._measured: FloatArray = np.full((n, 2), np.nan)
        self._pose_cap: FloatArray = np.zeros((n, 3))
        self._true_px: FloatArray = np.zeros((n, 2))
        self._t_cap = 0.0

    # ------------------------------------------------------------------ truth
    def _pose_at(self, r: _RobotTruth, t_s: float) -> FloatArray:
        """True pose at a past time, from the tick poses and the commands held between them."""
        if t_s <= 0.0:
            return r.poses[0]
        dt = self.dt_s
        j = min(math.floor(t_s / dt + 1e-9), len(r.speeds) - 1)
        rem = t_s - j * dt
        if rem <= 1e-12:
            return r.poses[j]
        return step_unicycle(r.poses[j], r.speeds[j], r.turns[j], rem)

    def _judge(self) -> None:
        """The referee: end the episode of a robot that left the view or hit something."""
        w, h = self.size_px
        pose = np.array([r.poses[-1] for r in self.robots])
        if self.network is not None and self._home is not None:  # seen by no camera: left
            true_px = np.array([g.apply(p[:2]) for g, p in zip(self._home, pose, strict=True)])
            self._true_px = true_px
            inside = self.network.sees_any(pose[:, :2])
        else:
            self._true_px = true_px = self.to_image.apply(pose[:, :2])
            inside = in_image(true_px, w, h)
        active = [i for i, r in enumerate(self.robots) if r.status is None]
        for i in active:
            r = self.robots[i]
            if not inside[i]:
                r.ending = "left_view"
            elif any(
                lo[0] <= true_px[i, 0] <= hi[0]
                and lo[1] <= true_px[i, 1] <= hi[1]
                and bool(polygon_contains(p, true_px[i]))
                for p, lo, hi in self.obstacles
            ):
                r.ending = "collided"
        n = len(self.robots)
        if n > 1:
            # every robot is on the floor, also once its episode is over (parked at its goal, or
            # stopped): a running robot that touches a parked one has collided too
            dxy = pose[:, None, :2] - pose[None, :, :2]
            dist = np.hypot(dxy[..., 0], dxy[..., 1])
            np.fill_diagonal(dist, np.inf)
            nearest = dist.min(axis=1)
            for i in active:
                r = self.robots[i]
                r.min_separation_m = min(r.min_separation_m, float(nearest[i]))
                if nearest[i] < self.safety_radius_m:
                    r.below_radius_frames += 1
            touching = dist < 2.0 * self.body_radius_m
            is_active = np.zeros(n, dtype=bool)
            is_active[active] = True
            for i, j in zip(*np.nonzero(np.triu(touching, 1)), strict=True):
                a, b = self.robots[int(i)], self.robots[int(j)]
                for x, y, on in ((a, b, is_active[i]), (b, a, is_active[j])):
                    if on:
                        x.ending = x.ending or "collided"
                        x.collided_with = x.collided_with or str(y.name)
        for i in active:
            r = self.robots[i]
            if r.ending is not None:
                self.loop.stop(r.name, f"simulator: {r.ending}")

    # ------------------------------------------------------------------ ports
    def read(self, t_s: float, predicted_px: FloatArray) -> list[Measurement]:
        """Judge the truth at ``t_s``, then measure every robot as the camera saw it at capture."""
        self._judge()
        t_cap = t_s - self.latency_s
        self._t_cap = t_cap
        if self.latency_s > 0.0:
            for i, r in enumerate(self.robots):
                self._pose_cap[i] = self._pose_at(r, t_cap)
        else:
            self._pose_cap = np.array([r.poses[-1] for r in self.robots])
        if self.views is not None:
            return self._read_views(t_cap, predicted_px)
        self._measured = np.asarray(
            self.sensor.measure(t_cap, self._pose_cap, self.rng, predicted_px=predicted_px),
            dtype=np.float64,
        )
        # the camera sees every robot on the floor, also once its episode is over (parked at its
        # goal, or stopped after a collision): the loop keeps tracking it, and the safety filter
        # keeps it as an obstacle where it really is
        return [
            Measurement(t_cap, r.name, self._measured[i])
            for i, r in enumerate(self.robots)
            if (r.status is None or self.see_ended) and math.isfinite(self._measured[i, 0])
        ]

    def _read_views(self, t_cap: float, predicted_px: FloatArray) -> list[Measurement]:
        """Every camera of the network measures the robots it sees, tagged with its name."""
        assert self.views is not None
        views = self.loop.views

        def predicted(camera: str) -> FloatArray:
            if views is None:
                return predicted_px
            return views.predictions_in(camera, predicted_px)

        out: list[Measurement] = []
        for name, meas in self.views.measure_views(t_cap, self._pose_cap, self.rng, predicted):
            for i, r in enumerate(self.robots):
                if r.status is None and math.isfinite(meas[i, 0]):
                    out.append(Measurement(t_cap, r.name, meas[i], camera=name))
        return out

    def _in_home(self, output: LoopOutput, i: int, px: FloatArray) -> FloatArray:
        """A point of the loop's output for robot ``i`` (in its controlling camera's image) in the
        robot's home image."""
        views = self.loop.views
        if views is None or not np.isfinite(px).all():
            return px
        a, b = int(views.current[i]), int(views.home[i])
        return px if a == b else views.transfer(a, b).position(px)

    def send(self, output: LoopOutput) -> None:
        """Log this tick, integrate every robot's command over one period, close ended episodes."""
        t = output.t_s
        events = {(e.robot, e.kind) for e in output.events}
        values = output.values
        flags = output.flags
        pose_now = np.array([r.poses[-1] for r in self.robots])
        driven_speed, driven_turn = values[:, 0], values[:, 1]
        if self.actuators is not None:
            driven_speed, driven_turn = self.actuators.drive(driven_speed, driven_turn)
        pose_next = step_unicycle(pose_now, driven_speed, driven_turn, self.dt_s)
        driven = np.stack([driven_speed, driven_turn], axis=-1).tolist()
        safety = self.loop.safety_result if self.loop.safety is not None else None
        for i, r in enumerate(self.robots):
            if r.status is not None:
                continue
            v = values[i].tolist()
            speed, turn = v[0], v[1]
            row = [t, *pose_now[i].tolist(), *self._true_px[i].tolist()]
            if self.network is not None and output.cameras is not None:
                meas = self._in_home(output, i, values[i, 8:10])
                ref = self._in_home(output, i, values[i, 6:8])
                row.extend([*meas.tolist(), *ref.tolist(), speed, turn, math.nan, v[10]])
                r.cameras.append(output.cameras[i])
            else:
                row.extend([*self._measured[i].tolist(), v[6], v[7], speed, turn, math.nan, v[10]])
            r.rows.append(row)
            r.saturated.append(bool(flags[i, 0]))
            r.probing.append(bool(flags[i, 1]))
            if safety is not None:
                r.safety_correction.append(float(safety.correction[i]))
                r.safety_infeasible += bool(safety.infeasible[i])
            if self.video is not None and i == 0:
                ref_px, meas_px = values[0, 6:8], self._measured[0]
                if self.network is not None:  # the first camera's view, in the home image
                    ref_px = self._in_home(output, 0, ref_px)
                    meas_px = self._in_home(output, 0, values[0, 8:10])
                self.video.add(
                    self._t_cap,
                    self._pose_cap[0],
                    frame=self.sensor.last_frame,
                    true_px=self._true_px[0],
                    reference_px=ref_px,
                    measured_px=meas_px,
                )
            r.speeds.append(driven[i][0])  # the truth: what the robot did
            r.turns.append(driven[i][1])
            r.poses.append(pose_next[i])
            if r.ending is None and self.end_on_loss and (r.name, "lost") in events:
                r.ending = "tracking_lost"
            if r.ending is None and (r.name, "arrived") in events:
                g = self.to_image if self._home is None else self._home[i]
                final_px = g.apply(r.poses[-1][:2])
                goal = r.goal_px
                near = goal is not None and math.hypot(*(final_px - goal)) <= r.arrive_px
                r.ending = "arrived" if near else "missed_goal"
                r.arrival_time_s = t + self.dt_s if near else None
            if r.ending is not None:
                r.status, r.ending = r.ending, None

    def stop_all(self) -> None:
        """Nothing to send: a simulated robot stops when the run stops."""

    def failures(self) -> list[tuple[RobotId, str]]:
        """Simulated links never fail."""
        return []

    def done(self, output: LoopOutput) -> bool:
        """Every robot's episode is over."""
        return all(r.status is not None for r in self.robots)


# ---------------------------------------------------------------------- building a run
def make_sensor(scenario: Scenario, camera: AnalyticCamera) -> Sensor:
    """The sensor named by ``sensing.mode``, the camera's motion and ``sensing.stabilize``.

    Analytic with a fixed camera and no stabilisation: ``camera`` itself (the same random draws as
    ever). Analytic with a moving camera (or stabilisation): the moving analytic sensor. Rendered:
    the vision stack, its reference frame's noise drawn from its own generator.
    """
    cfg = scenario.config
    if cfg.sensing.mode == "rendered":
        reference_rng = np.random.default_rng([cfg.run.seed, 0x726566])
        return RenderedSensor.from_scenario(scenario, reference_rng=reference_rng)
    if scenario.camera_moves or scenario.stabilizes:
        return MovingAnalyticSensor.from_scenario(scenario)
    return AnalyticSensor(camera)


def network_cameras(scenario: Scenario) -> ViewSensor:
    """The cameras of a scenario's network (``[[cameras]]``): analytic, with the scenario's noise and
    dropout, or rendered (``sensing.mode = "rendered"``)."""
    net = scenario.network
    assert net is not None
    sens = scenario.config.sensing
    if sens.mode == "rendered":
        return RenderedViews(scenario)
    return NetworkCameras(
        tuple(
            (
                c.name,
                AnalyticCamera(
                    c.ground_to_image, c.width_px, c.height_px, sens.noise_px, sens.dropout
                ),
            )
            for c in net.cameras
        ),
        tuple(c.sees for c in net.cameras),
    )


#: Floors of the EKF's actuator noise when the scenario leaves it to the robots' keys.
MIN_SPEED_NOISE = 0.002
MIN_TURN_NOISE_RADPS = 0.005


def actuators_from_scenario(scenario: Scenario, dt_s: float) -> Actuators | None:
    """The robots' simulated actuators (``[robot]``/``[[robots]]`` actuator keys); None if ideal.

    The noise has its own random stream, from ``run.seed``: the sensor's noise is the same with
    and without it.
    """
    models = [ActuatorModel(*r.config.actuator_values()) for r in scenario.robots]
    if all(m.ideal for m in models):
        return None
    rng = np.random.default_rng([scenario.config.run.seed, 0xAC7])
    return Actuators(models, dt_s, rng)


def _task(robot: RobotSetup) -> Task:
    ref = robot.task
    if isinstance(ref, WaypointsConfig):
        assert robot.path is not None
        return PathTask(robot.path, ref.speed_px_s, ref.timing, ref.decel_px_s2, ref.arrive_px)
    assert robot.reference is not None
    return CurveTask(robot.reference)


def controller_spec(c: ControllerConfig) -> ControllerSpec:
    """The runtime controller of a ``[controller]`` table (scenarios and live configs)."""
    return ControllerSpec(
        kind=c.kind,
        natural_freq_radps=c.natural_freq_radps,
        damping=c.damping,
        probe=ProbeConfig(c.probe_speed_mps, c.probe_duration_s),
        lookahead_px=c.lookahead_px,
        cross_track_gain=c.cross_track_gain,
        heading_gain_radps=c.heading_gain_radps,
        softening_px_s=c.softening_px_s,
        rear_heading_gain_per_px=c.rear_heading_gain_per_px,
        rear_cross_gain_per_px2=c.rear_cross_gain_per_px2,
        lqr_cross_weight_per_px2=c.lqr_cross_weight_per_px2,
        lqr_heading_weight=c.lqr_heading_weight,
        saturation=c.saturation,
        design=c.design,
    )


def observer_spec(
    o: ObserverConfig,
    *,
    noise_px: float,
    latency_s: float,
    actuators: Sequence[tuple[float, float, float, float, float]] = (),
) -> ObserverSpec:
    """The observer of a scenario or a live config (``[observer]``).

    The EKF's actuator noise and lag default to the simulated robots' (``actuators``: each
    robot's speed-scale error, turn bias, speed noise, turn noise and lag, as its measurement noise
    defaults to the sensor's), with floors; the biases are always estimated, never given.
    """
    speed_noise = max([a[2] for a in actuators] + [MIN_SPEED_NOISE])
    turn_noise = max([a[3] for a in actuators] + [MIN_TURN_NOISE_RADPS])
    lag = max([a[4] for a in actuators] + [0.0])
    return ObserverSpec(
        o.accel_noise_px_s2,
        max(noise_px, o.min_noise_px),
        latency_s,
        kind=o.kind,
        ekf=EkfParams(
            heading_noise_rad=o.heading_noise_rad,
            speed_noise=speed_noise if o.speed_noise is None else o.speed_noise,
            turn_noise_radps=turn_noise if o.turn_noise_radps is None else o.turn_noise_radps,
            position_noise_px=o.position_noise_px,
            scale_walk_per_sqrt_s=o.scale_walk_per_sqrt_s,
            bias_walk_radps_per_sqrt_s=o.bias_walk_radps_per_sqrt_s,
            scale_sigma=o.scale_sigma,
            bias_sigma_radps=o.bias_sigma_radps,
            lag_s=lag if o.lag_s is None else o.lag_s,
            gate_chi2=o.gate_chi2,
            align_px=o.align_px,
            lead_periods=o.lead_periods,
        ),
    )


def build_loop(
    robots: Sequence[tuple[RobotId, RobotLimits, ControllerSpec, Task | None]],
    model: ImageModel,
    *,
    rate_hz: float,
    observer: ObserverConfig,
    noise_px: float,
    latency_s: float,
    supervisor: SupervisorConfig,
    views: ViewsSpec | None = None,
    safety: SafetyFilter | None = None,
    actuators: Sequence[tuple[float, float, float, float, float]] = (),
) -> Loop:
    """The loop of a scenario or a live config: each robot's ``(name, limits, controller,
    task)``, the camera rate, the observer (:func:`observer_spec`), the supervisor's watchdogs, the
    safety filter and (several cameras) the camera network. The one place that turns configuration
    into a :class:`~pixelpath.runtime.Loop`."""
    specs = [RobotSpec(name, limits, cspec, task) for name, limits, cspec, task in robots]
    obs = observer_spec(observer, noise_px=noise_px, latency_s=latency_s, actuators=actuators)
    return Loop(
        specs,
        model,
        dt_s=1.0 / rate_hz,
        observer=obs,
        supervisor=supervisor,
        safety=safety,
        views=views,
    )


def loop_from_scenario(scenario: Scenario, model: ImageModel) -> Loop:
    """The loop that drives the scenario's robots with ``model`` (the scenario's own settings)."""
    cfg = scenario.config
    c, sens = cfg.controller, cfg.sensing
    cspec = controller_spec(c)
    robots = []
    for r in scenario.robots:
        rc = r.config
        limits = RobotLimits(
            rc.max_speed_mps, rc.max_turn_radps, rc.max_accel_mps2, c.min_speed_mps
        )
        robots.append((r.name, limits, cspec, _task(r)))
    views = None
    net = scenario.network
    if net is not None:
        home: dict[RobotId, str] = {k: v for k, v in net.home.items()}
        views = ViewsSpec(net.network(), net.rule, home)
    safety = None
    safety_cfg = scenario.safety_config()
    if safety_cfg is not None:
        safety = SafetyFilter(
            model,
            safety_cfg,
            [limits for _, limits, _, _ in robots],
            1.0 / sens.rate_hz,
            image_size_px=(scenario.width_px, scenario.height_px),
            obstacles_px=scenario.obstacles,
        )
    observer = cfg.observer
    if net is not None and "kind" not in observer.model_fields_set:
        # the EKF's hand-off between cameras is not built yet: a network uses the linear observer
        observer = observer.model_copy(update={"kind": "kalman"})
    return build_loop(
        robots,
        model,
        rate_hz=sens.rate_hz,
        observer=observer,
        noise_px=sens.noise_px,
        latency_s=sens.latency_s,
        supervisor=SupervisorConfig(lost_after_s=sens.lost_after_s),
        views=views,
        safety=safety,
        actuators=[r.config.actuator_values() for r in scenario.robots],
    )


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
        (of the tracked point's plane, :meth:`Scenario.exact_image_model`), or the calibration the
        scenario asks for.
    progress : callable, optional
        Called with the fraction done (0..1) about a hundred times during the run.
    video : Path, optional
        Also write the camera view with overlays here (see :mod:`pixelpath.sim.video`). Written
        atomically: nothing is left behind on an error.
    """
    if video is None:
        return _run(scenario, model, progress, None)
    from pixelpath.sim.video import RunVideo

    cfg = scenario.config
    with RunVideo(Path(video), scenario, fps=cfg.sensing.rate_hz, seed=cfg.run.seed) as out:
        return _run(scenario, model, progress, out)


@dataclass(frozen=True, slots=True)
class SimSetup:
    """Everything a simulated run is made of, before it runs (see :func:`prepare`)."""

    loop: Loop
    world: SimWorld
    clock: SteppedClock
    calibration: Calibration | None
    excitation: ExcitationRun | None


def prepare(
    scenario: Scenario,
    *,
    model: ImageModel | None = None,
    video: RunVideo | None = None,
    end_on_loss: bool = True,
) -> SimSetup:
    """The loop, the world and the clock of ``scenario`` (calibrating first if it asks for it).

    :func:`simulate` runs them with :func:`pixelpath.runtime.run`; a fault campaign puts a
    :class:`~pixelpath.sim.faults.FaultySource` between the world and the loop.
    """
    cfg = scenario.config
    sens = cfg.sensing
    dt = 1.0 / sens.rate_hz
    n_steps = max(1, round(cfg.run.duration_s * sens.rate_hz))
    rng = np.random.default_rng(cfg.run.seed)
    g = scenario.tracked_to_image
    size = (scenario.width_px, scenario.height_px)
    camera = AnalyticCamera(g, size[0], size[1], sens.noise_px, sens.dropout)
    views: ViewSensor | None = None
    if scenario.network is None:
        sensor: Sensor = make_sensor(scenario, camera)
    else:  # every camera measures; the single-camera sensor only stands in for the first one
        sensor = AnalyticSensor(camera)
        views = network_cameras(scenario)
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
    loop = loop_from_scenario(scenario, model)
    world = SimWorld(
        loop,
        sensor,
        g,
        size,
        scenario.robots,
        dt_s=dt,
        latency_s=sens.latency_s,
        rng=rng,
        obstacles=scenario.obstacles,
        body_radius_m=cfg.markers.body_radius_m,
        video=video,
        end_on_loss=end_on_loss,
        network=scenario.network,
        views=views,
        safety_radius_m=safety.radius_m if (safety := scenario.safety_config()) else None,
        actuators=actuators_from_scenario(scenario, dt),
    )
    return SimSetup(loop, world, SteppedClock(dt, n_steps), calibration, excitation)


def _run(
    scenario: Scenario,
    model: ImageModel | None,
    progress: Callable[[float], None] | None,
    video: RunVideo | None,
) -> RunResult:
    sim = prepare(scenario, model=model, video=video)
    n_steps = sim.clock.n_steps
    every = max(1, n_steps // 100)
    steps = 0

    def on_step(out: LoopOutput) -> None:
        nonlocal steps
        if progress is not None and steps % every == 0:
            progress(steps / n_steps)
        steps += 1

    started = time.perf_counter()
    world = sim.world
    run(sim.loop, world, world, sim.clock, until=world.done, on_step=on_step)
    dt = sim.clock.dt_s
    elapsed = time.perf_counter() - started
    result = _result(scenario, world, dt, sim.calibration, sim.excitation, elapsed)
    if progress is not None:
        progress(1.0)
    return result


# ---------------------------------------------------------------------- evaluation
def _robot_trace(scenario: Scenario, setup: RobotSetup, r: _RobotTruth) -> Trace:
    n_cols = len(TRACE_COLUMNS) + 1
    data = np.array(r.rows, dtype=np.float64).reshape(-1, n_cols)
    columns = {name: data[:, j].copy() for j, name in enumerate(TRACE_COLUMNS)}
    true_track = np.stack([columns["u_px"], columns["v_px"]], axis=-1)
    if setup.path is not None:
        # the error of a path run is the cross-track distance to the path (exact, all frames at once)
        columns["error_px"] = np.asarray(setup.path.closest(true_track).distance_px, dtype=float)
        columns["progress_px"] = data[:, -1].copy()
    else:
        ref_track = np.stack([columns["u_ref_px"], columns["v_ref_px"]], axis=-1)
        columns["error_px"] = np.linalg.norm(true_track - ref_track, axis=-1)
    if scenario.safety_on:
        # 0 where the filter let the command through; else the size of its change (docs/safety.md)
        corr = np.zeros(len(data))
        corr[: len(r.safety_correction)] = r.safety_correction[: len(data)]
        columns["safety_correction"] = corr
    robot = np.full(len(data), str(setup.name), dtype=object)
    camera = np.array(r.cameras, dtype=object)
    return Trace(columns, np.array(r.saturated, bool), np.array(r.probing, bool), robot, camera)


def _robot_metrics(
    scenario: Scenario, setup: RobotSetup, r: _RobotTruth, trace: Trace, status: str, dt: float
) -> dict[str, Any]:
    metrics = compute_metrics(trace, status, dt)
    g = scenario.tracked_to_image
    if scenario.network is not None and setup.camera is not None:
        g = scenario.network.camera(setup.camera).ground_to_image
        metrics["handoffs"] = sum(a != b for a, b in itertools.pairwise(r.cameras))
    final_px = g.apply(r.poses[-1][:2])
    if setup.path is not None:
        goal = setup.path.waypoints_px[-1]
        metrics["arrival_time_s"] = r.arrival_time_s
        metrics["final_goal_distance_px"] = float(math.hypot(*(final_px - goal)))
        metrics["path_length_px"] = float(setup.path.length_px)
        metrics.update(_profile_metrics(scenario, setup))
    if scenario.obstacles:
        track = np.stack([trace["u_px"], trace["v_px"]], axis=-1)
        clearance = min(float(polygon_signed_distance(p, track).min()) for p in scenario.obstacles)
        metrics["min_obstacle_clearance_px"] = clearance
    if r.collided_with is not None:
        metrics["collided_with"] = r.collided_with
    if len(scenario.robots) > 1:
        metrics["min_separation_m"] = _finite(r.min_separation_m)
    if scenario.safety_on:
        metrics.update(safety_metrics(trace["safety_correction"], r.safety_infeasible))
        metrics["below_safety_radius_frames"] = r.below_radius_frames
    return metrics


def _finite(x: float) -> float | None:
    return x if math.isfinite(x) else None


def _profile_metrics(scenario: Scenario, setup: RobotSetup) -> dict[str, Any]:
    """The speed profile's cruise and slowest stretch, and what limits it (docs/paths.md)."""
    task = _task(setup)
    rc = setup.config
    limits = RobotLimits(
        rc.max_speed_mps,
        rc.max_turn_radps,
        rc.max_accel_mps2,
        scenario.config.controller.min_speed_mps,
    )
    if not isinstance(task, PathTask):
        return {}
    profile = speed_profile(task, scenario.exact_image_model(), limits)
    if profile is None:
        return {}
    slow = profile.slowest()
    return {
        "cruise_speed_px_s": profile.cruise_px_s,
        "slowest_speed_px_s": slow.speed_px_s,
        "slowest_speed_mps": slow.speed_mps,
        "slowest_from_arc_px": slow.from_arc_px,
        "slowest_to_arc_px": slow.to_arc_px,
        "slowest_limit": slow.limit,
    }


def _result(
    scenario: Scenario,
    world: SimWorld,
    dt: float,
    calibration: Calibration | None,
    excitation: ExcitationRun | None,
    wall_time_s: float,
) -> RunResult:
    cfg = scenario.config
    traces: list[Trace] = []
    per_robot: dict[str, dict[str, Any]] = {}
    statuses: dict[str, str] = {}
    for setup, r in zip(scenario.robots, world.robots, strict=True):
        # a run that ends by the clock: a curve is completed, a path that did not arrive timed out
        status = r.status or ("timeout" if setup.path is not None else "completed")
        trace = _robot_trace(scenario, setup, r)
        traces.append(trace)
        statuses[str(setup.name)] = status
        per_robot[str(setup.name)] = _robot_metrics(scenario, setup, r, trace, status, dt)
    trace = Trace.merge(traces)
    status = overall_status(list(statuses.values()))
    if len(traces) == 1:
        metrics = dict(next(iter(per_robot.values())))
    else:
        metrics = compute_metrics(trace, status, dt)
        metrics["arrived"] = sum(s == "arrived" for s in statuses.values())
        metrics["collisions"] = sorted(
            n for n, m in per_robot.items() if "collided_with" in m or statuses[n] == "collided"
        )
        metrics["rms_error_after_convergence_px"] = _worst(
            per_robot, "rms_error_after_convergence_px"
        )
        metrics["max_error_after_convergence_px"] = _worst(
            per_robot, "max_error_after_convergence_px"
        )
        metrics["convergence_time_s"] = _worst(per_robot, "convergence_time_s")
        seps = [m["min_separation_m"] for m in per_robot.values() if m["min_separation_m"]]
        metrics["min_separation_m"] = min(seps) if seps else None
        if scenario.safety_on:
            cfg_s = scenario.safety_config()
            assert cfg_s is not None
            metrics["safety"] = {
                "radius_m": cfg_s.radius_m,
                "estimate_margin_px": cfg_s.estimate_margin_px,
                "interventions": sum(m["safety_interventions"] for m in per_robot.values()),
                "infeasible": sum(m["safety_infeasible"] for m in per_robot.values()),
                "below_radius_frames": sum(
                    m["below_safety_radius_frames"] for m in per_robot.values()
                ),
            }
    metrics["controller"] = cfg.controller.kind
    if calibration is not None:
        metrics.update(
            calibration_metrics(calibration, scenario.exact_image_model(), world.size_px)
        )
    metrics["robots"] = per_robot
    return RunResult(scenario, status, trace, metrics, wall_time_s, excitation, statuses)


def _worst(per_robot: dict[str, dict[str, Any]], key: str) -> float | None:
    """The largest value of ``key`` over the robots; None if any robot has none (never got there)."""
    values = [m.get(key) for m in per_robot.values()]
    if any(v is None for v in values):
        return None
    return max(float(v) for v in values if v is not None)
