"""The control loop, written once: measure -> observe -> reference -> control -> filter -> supervise.

:class:`Loop` owns, for N robots, the observer state, each robot's task and reference generator, the
controllers (batched over robots that share a controller kind and parameters), an optional safety
filter and the :class:`~pixelpath.runtime.supervisor.Supervisor`. It is driven one camera frame at a
time::

    out = loop.step(t_s, measurements)      # -> LoopOutput, out.command for every robot

and it never reads ground truth, a clock or a file: the simulator, the live system and the replay of
a recording feed it the same way (:func:`pixelpath.runtime.run` is the driver they share). An
operator (the console, a test, the simulator's referee) changes tasks and stops robots while it runs
through :meth:`Loop.set_task`, :meth:`go`, :meth:`pause`, :meth:`stop`, :meth:`emergency_stop` and
:meth:`reset`; those calls are queued (thread-safe) and take effect at the start of the next step, so
a step always sees one consistent set of tasks.

**Speed.** A step is one pass of array arithmetic over all robots: the observer, the curves
(:class:`~pixelpath.path.references.CurveSet`) and the paths
(:class:`~pixelpath.path.follow.BatchFollower`, every robot on its own path, in one call) are
batched, and so are the controllers and the supervisor. With one robot the same stages run on
Python floats instead (numpy's per-call overhead dominates arrays of one element); the two forms
agree to ~1e-12 px, and a test runs both (``docs/architecture.md``).
"""

from __future__ import annotations

import itertools
import math
from collections import deque
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass
from typing import Any, Protocol, cast

import numpy as np
from numpy.typing import NDArray

from pixelpath._types import BoolArray, FloatArray, IntArray
from pixelpath.control.base import ControllerBase, ControlOutput
from pixelpath.control.baselines import (
    LqrController,
    PurePursuitController,
    RearWheelController,
    StanleyController,
)
from pixelpath.control.flatness import FlatnessController
from pixelpath.control.gains import RobotLimits
from pixelpath.errors import ConfigError
from pixelpath.estimation.ekf import EkfObserver
from pixelpath.estimation.observer import ImageObserver, ObserverGains
from pixelpath.flatness.maps import controls_to_flat_input
from pixelpath.geometry.image_model import ImageModel
from pixelpath.path.follow import BatchFollower, PathFollower, PathFrame
from pixelpath.path.references import CurveSet
from pixelpath.records import (
    Command,
    FlatReference,
    FlatState,
    LoopOutput,
    Measurement,
    MeasurementBatch,
    OperatorCall,
    RobotId,
    RobotState,
)
from pixelpath.runtime.specs import ControllerSpec, ObserverSpec, RobotSpec
from pixelpath.runtime.supervisor import Supervisor, SupervisorConfig
from pixelpath.runtime.tasks import REAPPROACHES, CurveTask, PathTask, Task, make_follower
from pixelpath.runtime.views import LoopViews, ViewsSpec

__all__ = ["STATES", "CommandFilter", "Loop", "SafetyStep"]

#: The robot states, by code (``docs/runtime.md``).
STATES: tuple[RobotState, ...] = ("idle", "ready", "running", "braking", "arrived", "paused")
_IDLE, _READY, _RUNNING, _BRAKING, _ARRIVED, _PAUSED = range(6)
_NAMES = np.array(STATES, dtype=object)
_NAN2 = (math.nan, math.nan)
#: The one-robot step's flag rows, one read-only (1, 4) array per combination (shared, not built)
_FLAGS1: dict[tuple[bool, ...], NDArray[np.bool_]] = {}
for _key in itertools.product((False, True), repeat=4):
    _FLAGS1[_key] = np.array([_key], dtype=bool)
    _FLAGS1[_key].setflags(write=False)
del _key


#: The slide rule's pull towards the reference point [1/s] (docs/safety.md §6).
_PULL_PER_S = 1.0


class FilterResult(Protocol):
    """What a safety filter returns (``pixelpath.control.safety.SafetyResult``)."""

    @property
    def command(self) -> Command: ...

    @property
    def intervened(self) -> BoolArray: ...

    @property
    def infeasible(self) -> BoolArray: ...


class CommandFilter(Protocol):
    """What the loop needs of a safety filter (``pixelpath.control.safety.SafetyFilter``).

    Called with every robot's flat state, the speed applied over the last period and the nominal
    commands; returns commands that keep the robots apart (and a record of the interventions).
    """

    def filter(
        self,
        position_px: FloatArray,
        velocity_px_s: FloatArray,
        prev_speed_mps: FloatArray,
        nominal: Command,
        *,
        active: BoolArray,
    ) -> FilterResult: ...


class _DirectedFilter(Protocol):
    """A filter that also takes each task's desired velocity (``takes_desired = True``)."""

    def filter(
        self,
        position_px: FloatArray,
        velocity_px_s: FloatArray,
        prev_speed_mps: FloatArray,
        nominal: Command,
        *,
        active: BoolArray,
        desired_velocity_px_s: FloatArray,
    ) -> FilterResult: ...


@dataclass(frozen=True, slots=True)
class SafetyStep:
    """What the safety filter did in the last step, per robot (``(R,)`` arrays).

    ``intervened``: the filter changed the robot's command; ``infeasible``: it had to stop it
    (braking fallback); ``correction``: the size of the change in units of the input limits
    (``SafetyResult.correction``), 0 where it did not intervene.
    """

    intervened: BoolArray
    infeasible: BoolArray
    correction: FloatArray


@dataclass(slots=True)
class _Group:
    """Robots (indices into the loop's arrays) that share one controller."""

    controller: ControllerBase
    index: IntArray
    spec: ControllerSpec
    limits: RobotLimits
    whole: bool = False  # every robot of the loop, in order: index with a full slice

    def rows(self) -> IntArray | slice:
        return slice(None) if self.whole else self.index


@dataclass(slots=True)
class _References:
    """Every robot's reference of this step (rows of robots without one hold their estimate)."""

    position_px: FloatArray
    velocity_px_s: FloatArray
    accel_px_s2: FloatArray
    progress_px: FloatArray  # arc length along the path; NaN for curves and no task
    path: tuple[FloatArray, ...] | None  # s, arc, remaining, tangent (R, 2), done (R,)


def _make_controller(
    spec: ControllerSpec,
    model: ImageModel,
    limits: RobotLimits,
    dt_s: float,
    n_robots: int,
    task: Task | None,
) -> ControllerBase:
    if spec.kind == "flatness":
        return FlatnessController(
            model,
            spec.gains,
            limits,
            dt_s,
            n_robots=n_robots,
            probe=spec.probe,
            saturation=spec.saturation,
            design=spec.design,
        )
    if not isinstance(task, PathTask):
        raise ConfigError(f"controller.kind: {spec.kind} follows paths only; give it a path task")
    if spec.kind == "pure_pursuit":
        return PurePursuitController(
            model, limits, dt_s, task.path, probe=spec.probe, lookahead_px=spec.lookahead_px
        )
    if spec.kind == "rear_wheel":
        return RearWheelController(
            model,
            limits,
            dt_s,
            task.path,
            probe=spec.probe,
            heading_gain_per_px=spec.rear_heading_gain_per_px,
            cross_track_gain_per_px2=spec.rear_cross_gain_per_px2,
        )
    if spec.kind == "lqr":
        return LqrController(
            model,
            limits,
            dt_s,
            task.path,
            probe=spec.probe,
            cross_weight_per_px2=spec.lqr_cross_weight_per_px2,
            heading_weight=spec.lqr_heading_weight,
        )
    return StanleyController(
        model,
        limits,
        dt_s,
        task.path,
        probe=spec.probe,
        cross_track_gain=spec.cross_track_gain,
        heading_gain_radps=spec.heading_gain_radps,
        softening_px_s=spec.softening_px_s,
    )


class Loop:
    """The control loop for ``robots`` seen through one camera model.

    Parameters
    ----------
    robots : sequence of RobotSpec
        Names must be unique. Each robot's task (if any) starts at the first step unless
        ``start=False``.
    model : ImageModel
        The controller's camera model (exact in simulation, or a calibration).
    dt_s : float
        The camera period [s]: the loop is stepped once per frame.
    observer : ObserverSpec
    supervisor : SupervisorConfig
    safety : CommandFilter, optional
        Runs between the controllers and the supervisor.
    start : bool
        Start every given task at the first step (default) or wait for :meth:`go`.
    batched : bool
        Always use the array form, even for one robot (the float form is faster for one robot and
        agrees with it to ~1e-12 px; tests compare them).
    views : ViewsSpec, optional
        A network of cameras (``docs/math.md`` §9, :mod:`pixelpath.runtime.views`): each robot is
        controlled in one camera's image at a time and handed between them; ``model`` is then
        unused (each camera has its own). Flatness controllers only, no safety filter (yet).

    Examples
    --------
    >>> from pixelpath.geometry import ImageModel, PinholeCamera
    >>> from pixelpath.path import QuadraticPath
    >>> from pixelpath.records import Measurement
    >>> from pixelpath.runtime import Loop, PathTask, RobotSpec
    >>> cam = PinholeCamera(1280, 720, focal_px=1000, height_m=3.0, tilt_deg=20)
    >>> model = ImageModel.from_ground_to_image(cam.ground_to_image, cam.principal)
    >>> path = QuadraticPath.from_waypoints([[300, 400], [600, 350], [900, 420]])
    >>> loop = Loop([RobotSpec("ada", task=PathTask(path, 30.0))], model, dt_s=1 / 30)
    >>> out = loop.step(0.0, [Measurement(0.0, "ada", [300.0, 400.0])])
    >>> out.state, out.robots
    (('running',), ('ada',))
    >>> bool(0.0 < out.command.speed_mps[0] < 0.05)  # the start-up probe, from rest
    True
    """

    def __init__(
        self,
        robots: Sequence[RobotSpec],
        model: ImageModel,
        *,
        dt_s: float,
        observer: ObserverSpec | None = None,
        supervisor: SupervisorConfig | None = None,
        safety: CommandFilter | None = None,
        start: bool = True,
        batched: bool = False,
        views: ViewsSpec | None = None,
    ) -> None:
        if not robots:
            raise ConfigError("loop: needs at least one robot")
        if not (math.isfinite(dt_s) and dt_s > 0.0):
            raise ConfigError(f"loop: dt_s must be a finite number > 0, got {dt_s!r}")
        names = [r.name for r in robots]
        if len(set(names)) != len(names):
            dup = next(n for n in names if names.count(n) > 1)
            raise ConfigError(f"loop: robot name {dup!r} is used twice")
        self.specs: tuple[RobotSpec, ...] = tuple(robots)
        self.robots: tuple[RobotId, ...] = tuple(names)
        self.model = model
        self.dt_s = float(dt_s)
        if observer is not None:
            obs = observer
        else:  # a camera network hands off the linear observer's state (not the EKF's, yet)
            obs = ObserverSpec(kind="kalman") if views is not None else ObserverSpec()
        self.observer_spec = obs
        n = len(names)
        self._n = n
        self.observer: ImageObserver | EkfObserver
        # the EKF also corrects the commands for the actuator's estimated scale and bias
        self._ekf: EkfObserver | None = None
        self._kalman: ImageObserver | None = None
        self._lead_s = 0.0
        if obs.kind == "ekf":
            self.observer = self._ekf = EkfObserver(
                model, obs.ekf_params(), dt_s=dt_s, n_robots=n, latency_s=obs.latency_s
            )
            self._lead_s = self._ekf.lead_s
        else:
            gains = ObserverGains.steady_state_kalman(
                dt_s, obs.accel_noise_px_s2, obs.meas_noise_px
            )
            self.observer = self._kalman = ImageObserver(gains, n_robots=n, latency_s=obs.latency_s)
        self.supervisor = Supervisor(
            list(names),
            [r.limits for r in robots],
            supervisor if supervisor is not None else SupervisorConfig(),
            dt_s,
        )
        self.safety = safety
        # --- camera network hook (runtime/views.py): None keeps the one-camera loop as it was
        self.views: LoopViews | None = None
        if views is not None:
            self.views = LoopViews(views, names)
            if safety is not None:
                raise ConfigError("loop: the safety filter does not support a camera network yet")
            if self._ekf is not None:
                raise ConfigError(
                    'observer.kind: a camera network needs kind = "kalman" for now (the hand-off '
                    "of the EKF's state is not built yet)"
                )
            kinds = {r.controller.kind for r in robots} - {"flatness"}
            if kinds:
                raise ConfigError(
                    f"controller.kind: a camera network needs flatness controllers, got "
                    f"{', '.join(sorted(kinds))}"
                )
        #: The safety filter's last step (None before the first one, or without a filter).
        self.safety_result: SafetyStep | None = None
        self._safety_infeasible = np.zeros(n, dtype=bool)
        self._reapproaches = np.zeros(n, dtype=np.intp)  # per robot, since its task was given
        self._fresh: set[int] = set()  # robots given a task since the references were rebuilt
        self._one = n == 1 and not batched and self.views is None
        self._index = {name: i for i, name in enumerate(names)}
        self._batch_index: dict[int, IntArray] = {}
        self._whole_index: IntArray | None = None  # the last index _whole_batch checked ...
        self._whole = False  # ... and its answer
        self._names_key = b""  # the robots' state codes of the last step and their names
        self._names: tuple[RobotState, ...] = ()
        self._code = np.zeros(n, dtype=np.int8)
        self.tasks: list[Task | None] = [None] * n
        self._follower: list[PathFollower | None] = [None] * n
        self._task_t0 = np.zeros(n)
        self._floor = np.array([s.limits.min_speed_mps for s in robots])
        self._groups: list[_Group] = []
        self._group_of: list[tuple[int, int]] = [(0, 0)] * n  # (group, position in group)
        self._ops: deque[tuple[OperatorCall, Callable[[float], None]]] = deque()
        #: The operator calls the last step applied (before anything else), in order.
        self.operator_calls: tuple[OperatorCall, ...] = ()
        self._last_frame_t: float | None = None
        self._t: float | None = None
        # the batched references, rebuilt when a task changes
        self._dirty = True
        self._curve_idx: IntArray = np.zeros(0, dtype=np.intp)
        self._curves: CurveSet | None = None
        self._path_idx: IntArray = np.zeros(0, dtype=np.intp)
        self._paths: BatchFollower | None = None
        self._build_groups()
        for i, spec in enumerate(robots):
            if spec.task is not None:
                self._assign(0.0, i, spec.task, start)

    # ------------------------------------------------------------------ construction helpers
    def _build_groups(self) -> None:
        """One batched flatness controller per (spec, limits); one controller per baseline robot."""
        keyed: dict[tuple[ControllerSpec, RobotLimits, int], list[int]] = {}
        view = self.views.current.tolist() if self.views is not None else [-1] * self._n
        for i, spec in enumerate(self.specs):
            if spec.controller.kind == "flatness":
                keyed.setdefault((spec.controller, spec.limits, view[i]), []).append(i)
            else:
                self._add_group([i], spec.controller, spec.limits, spec.task)
        for (cspec, limits, k), index in keyed.items():
            model = self.model if self.views is None else self.views.models[k]
            self._add_group(index, cspec, limits, None, model)

    def _add_group(
        self,
        index: list[int],
        spec: ControllerSpec,
        limits: RobotLimits,
        task: Task | None,
        model: ImageModel | None = None,
    ) -> None:
        model = self.model if model is None else model
        ctrl = _make_controller(spec, model, limits, self.dt_s, len(index), task)
        if isinstance(ctrl, FlatnessController):  # the sampled design knows where it is evaluated
            ctrl.set_lead(self._lead_s)
        g = len(self._groups)
        whole = index == list(range(self._n))
        self._groups.append(_Group(ctrl, np.array(index, dtype=np.intp), spec, limits, whole))
        for j, i in enumerate(index):
            self._group_of[i] = (g, j)

    @property
    def state(self) -> list[RobotState]:
        """Every robot's state (``docs/runtime.md``), in the loop's order."""
        return [STATES[c] for c in self._code.tolist()]

    def index(self, robot: RobotId) -> int:
        """Position of ``robot`` in the loop's arrays; ConfigError for an unknown robot."""
        try:
            return self._index[robot]
        except (KeyError, TypeError):
            raise ConfigError(
                f"robot: unknown robot {robot!r:.60}; the loop has {list(self.robots)[:20]}"
            ) from None

    # ------------------------------------------------------------------ operator interface
    def set_task(self, robot: RobotId, task: Task | None, *, start: bool = True) -> None:
        """Give ``robot`` a new task (None: hold still), from the next step on."""
        i = self.index(robot)
        spec = self.specs[i].controller
        if task is not None and spec.kind != "flatness" and not isinstance(task, PathTask):
            raise ConfigError(f"task: robot {robot!r} uses {spec.kind}, which follows paths only")
        call = OperatorCall("set_task", robot, task, start)
        self._ops.append((call, lambda t: self._assign(t, i, task, start)))

    def go(self, robot: RobotId | None = None) -> None:
        """Start (or resume) the task of one robot, or of every robot that has one."""
        which = self._select(robot)
        self._ops.append((OperatorCall("go", robot), lambda t: self._go(t, which)))

    def pause(self, robot: RobotId | None = None) -> None:
        """Brake to a stop and hold, keeping the task and its progress (:meth:`go` resumes)."""
        which = self._select(robot)
        self._ops.append((OperatorCall("pause", robot), lambda t: self._pause(t, which)))

    def stop(self, robot: RobotId, reason: str = "stopped by the operator") -> None:
        """Zero ``robot`` at once and latch it (until :meth:`reset`)."""
        i = self.index(robot)
        call = OperatorCall("stop", robot, reason=reason)
        self._ops.append((call, lambda t: self.supervisor.latch(t, i, "stopped", reason)))

    def link_failed(self, robot: RobotId, reason: str) -> None:
        """``robot``'s link failed: zero it at once and latch it (until :meth:`reset`)."""
        i = self.index(robot)
        call = OperatorCall("link_failed", robot, reason=reason)
        latch = self.supervisor.latch
        self._ops.append((call, lambda t: latch(t, i, "link_failed", f"link: {reason}")))

    def emergency_stop(self, reason: str = "emergency stop") -> None:
        """Every robot zero at once, latched until :meth:`reset`."""
        call = OperatorCall("emergency_stop", reason=reason)
        self._ops.append((call, lambda t: self.supervisor.emergency_stop(t, reason)))

    def reset(self, robot: RobotId | None = None) -> None:
        """Clear latched faults (one robot's, or all and the emergency stop)."""
        i = None if robot is None else self.index(robot)
        self._ops.append((OperatorCall("reset", robot), lambda t: self.supervisor.reset(t, i)))

    def _select(self, robot: RobotId | None) -> list[int]:
        return list(range(self._n)) if robot is None else [self.index(robot)]

    def _assign(self, t_s: float, i: int, task: Task | None, start: bool) -> None:
        g, j = self._group_of[i]
        group = self._groups[g]
        group.controller.stop([j])
        self.tasks[i] = task
        self._follower[i] = None
        self._dirty = True
        self._fresh.add(i)
        self._reapproaches[i] = 0
        if task is None:
            self._code[i] = _IDLE
            self.supervisor.record(t_s, self.robots[i], "task", "no task: holding still")
            return
        if isinstance(task, PathTask):
            model = self.model if self.views is None else self.views.home_model(i)
            self._follower[i] = make_follower(task, model, group.limits, self.dt_s)
            if group.spec.kind != "flatness":  # the baselines hold their path
                ctrl = _make_controller(group.spec, self.model, group.limits, self.dt_s, 1, task)
                group.controller = ctrl
        self._code[i] = _READY
        self.supervisor.record(t_s, self.robots[i], "task", type(task).__name__)
        if start:
            self._go(t_s, [i])

    def _go(self, t_s: float, which: list[int]) -> None:
        for i in which:
            if self._code[i] in (_READY, _PAUSED):
                if self._code[i] == _READY:
                    self._task_t0[i] = t_s
                self._code[i] = _RUNNING
                self.supervisor.record(t_s, self.robots[i], "started", "task running")

    def _pause(self, t_s: float, which: list[int]) -> None:
        for i in which:
            if self._code[i] in (_RUNNING, _BRAKING):
                self._code[i] = _PAUSED
                self.supervisor.record(t_s, self.robots[i], "paused", "braking to a stop")

    def _rebuild_references(self) -> None:
        """The batched curves and paths of the current tasks (paths keep their progress)."""
        self._dirty = False
        curve = [i for i, t in enumerate(self.tasks) if isinstance(t, CurveTask)]
        self._curve_idx = np.array(curve, dtype=np.intp)
        self._curves = (
            CurveSet([t.reference for t in self.tasks if isinstance(t, CurveTask)])
            if curve
            else None
        )
        old_idx, old = self._path_idx, self._paths
        kept: dict[int, float] = {}
        if old is not None and old.started:
            s_old = old.s_px
            for k, i in enumerate(old_idx.tolist()):
                follower = self._follower[i]
                if follower is not None and math.isfinite(s_old[k]) and i not in self._fresh:
                    kept[i] = float(s_old[k])
        self._fresh.clear()  # a robot given a new path since the last rebuild starts it afresh
        path = [i for i, f in enumerate(self._follower) if f is not None]
        self._path_idx = np.array(path, dtype=np.intp)
        followers = [f for f in self._follower if f is not None]
        self._paths = BatchFollower.from_followers(followers) if followers else None
        keep = [k for k, i in enumerate(path) if i in kept]
        if self._paths is not None and keep:
            self._paths.restore(np.array(keep), [kept[path[k]] for k in keep])

    # ------------------------------------------------------------------ the step
    def predictions(self) -> FloatArray:
        """Where each robot's next measurement should be (R, 2), NaN for untracked robots.

        The observer's state at the last capture advanced one period at its velocity; the sensors
        gate detections against it.
        """
        state = self.observer.predicted()
        pred = state.position_px + self.dt_s * state.velocity_px_s
        return np.where(self.observer.tracked[:, None], pred, np.nan)

    def step(
        self,
        t_s: float,
        measurements: Iterable[Measurement] | MeasurementBatch = (),
        *,
        frame: bool = True,
    ) -> LoopOutput:
        """One camera period at loop time ``t_s``.

        Parameters
        ----------
        t_s : float
            Loop time [s]; strictly increasing from step to step.
        measurements : iterable of Measurement, or MeasurementBatch
            This frame's detections (at most one per robot; unknown robots are ignored).
        frame : bool
            False when no frame arrived (the source stalled): the watchdogs run, nothing is fused.

        Returns
        -------
        LoopOutput
            The commands to send now (finite and within limits) and what produced them.
        """
        t = float(t_s)
        if not math.isfinite(t) or (self._t is not None and not t > self._t):
            raise ConfigError(f"loop.step: t_s must increase, got {t_s!r:.40} after {self._t!r}")
        self._t = t
        if self._ops:  # the operator's calls since the last step, in order (thread-safe deque)
            applied = []
            while self._ops:
                call, apply = self._ops.popleft()
                apply(t)
                applied.append(call)
            self.operator_calls = tuple(applied)
        elif self.operator_calls:
            self.operator_calls = ()
        if frame:
            self._last_frame_t = t
        if self._one:
            return self._step1(t, measurements, frame)
        if self.views is not None:  # camera network hook: tag the controlling cameras
            return self.views.tag(self._step_n(t, measurements, frame))
        return self._step_n(t, measurements, frame)

    def _regroup(self) -> None:
        """Camera network hook: rebuild the controller groups after a hand-off (one model per
        camera), carrying every robot's speed state ``nu`` and probe timer over unchanged."""
        speed, probe = np.zeros(self._n), np.full(self._n, np.nan)
        for group in self._groups:
            speed[group.index] = group.controller.speed_mps
            probe[group.index] = group.controller.probe_left_s
        self._groups = []
        self._build_groups()
        for group in self._groups:
            group.controller.speed_mps = speed[group.index].copy()
            group.controller.probe_left_s = probe[group.index].copy()

    # ------------------------------------------------------------------ many robots: arrays
    def _ingest(
        self, t: float, measurements: Iterable[Measurement] | MeasurementBatch, frame: bool
    ) -> FloatArray:
        y = np.full((self._n, 2), np.nan)
        if not frame:
            return y
        if self.views is not None:  # camera network hook: measurements into the current images
            return self.views.ingest(self, t, measurements)
        if isinstance(measurements, MeasurementBatch):
            key = id(measurements.robots)
            index = self._batch_index.get(key)
            if index is None or len(index) != len(measurements.robots):
                index = np.array(
                    [self._index.get(r, -1) for r in measurements.robots], dtype=np.intp
                )
                self._batch_index = {key: index}
            p = measurements.position_px
            if self._whole_batch(index) and np.isfinite(p).all():  # every robot, in order
                return np.array(p, dtype=np.float64)
            known = index >= 0
            finite = np.isfinite(p)
            bad = known & ~(finite[:, 0] & finite[:, 1])
            for k in np.flatnonzero(bad):
                self._bad_measurement(t, int(index[k]), p[k])
            ok = known & ~bad
            y[index[ok]] = p[ok]
            return y
        for m in measurements:
            i = self._index.get(m.robot)
            if i is None:
                continue
            p = m.position_px
            if not (math.isfinite(p[0]) and math.isfinite(p[1])):
                self._bad_measurement(t, i, p)
                continue
            y[i] = p
        return y

    def _whole_batch(self, index: IntArray) -> bool:
        """Whether a batch's robot index is every robot of the loop, in the loop's order."""
        if index is not self._whole_index:  # checked once per index array (the batches share it)
            self._whole_index = index
            self._whole = index.shape == (self._n,) and bool(
                np.array_equal(index, np.arange(self._n))
            )
        return self._whole

    def _bad_measurement(self, t: float, i: int, p: FloatArray) -> None:
        text = ", ".join(f"{x!r:.24}" for x in p.tolist())
        self.supervisor.latch(t, i, "nonfinite_measurement", f"measurement ({text}) px")

    def _step_n(
        self, t: float, measurements: Iterable[Measurement] | MeasurementBatch, frame: bool
    ) -> LoopOutput:
        sup = self.supervisor
        y = self._ingest(t, measurements, frame)
        ekf = self._ekf
        if ekf is not None:
            est = ekf.step(t, y, _headings(self._index, self._n, measurements, frame))
        else:
            est = self.observer.step(t, y)
        finite = np.isfinite(est.position_px + est.velocity_px_s)
        bad_state = ~(finite[:, 0] & finite[:, 1])  # not .all(axis=-1): ~15x slower on (n, 2)
        if bad_state.any():
            for i in np.flatnonzero(bad_state):
                sup.latch(t, int(i), "nonfinite_state", "observer state is not finite")
        if self.views is not None:  # camera network hook: hand-offs (runtime/views.py)
            est = self.views.handoff(self, t, est, y)
            if self.views.changed:
                self.views.changed = False
                self._regroup()
        since_frame = math.inf if self._last_frame_t is None else t - self._last_frame_t
        last = self.observer.last_measurement_t_s
        since = t - np.maximum(last, self._task_t0)
        code = self._code
        moving = (code == _RUNNING) | (code == _BRAKING)
        sup.watch(t, since, since_frame, moving)
        blocked = sup.blocked() | bad_state
        lead = self._lead_s
        law = est  # the state the references and the laws are evaluated at (docs/math.md §11)
        if ekf is not None and lead > 0.0:
            law = ekf.ahead
        if self.views is None:
            refs = self._references(t + lead, law)
        else:  # camera network hook: references in the home images, moved to the current ones
            refs = self.views.references(self, t, est)
        n = self._n
        speed = np.zeros(n)
        turn = np.zeros(n)
        flat_accel = np.zeros((n, 2))
        saturated = np.zeros(n, dtype=bool)
        probing = np.zeros(n, dtype=bool)
        tracked = self.observer.tracked
        for group in self._groups:
            self._control(
                t, group, law, refs, blocked, tracked, speed, turn, flat_accel, saturated, probing
            )
        rearm: BoolArray | None = None
        if self.safety is not None:
            # what each task asks for now: the reference's velocity and a pull towards it
            desired = refs.velocity_px_s + _PULL_PER_S * (refs.position_px - est.position_px)
            speed, turn, flat_accel, rearm = self._filter(
                t, est, moving & ~blocked, speed, turn, flat_accel, desired
            )
        prev = sup.applied_speed_mps
        if ekf is not None:  # what to send so that the robot does what was asked (before limits)
            speed, turn = ekf.correct(speed, turn)
        verdict = sup.check(t, speed, turn)
        if ekf is not None:
            ekf.push_command(t, verdict.speed_mps, verdict.turn_radps)
            driven = verdict.speed_mps * ekf.speed_scale  # the speed the robot is expected to do
        else:
            assert self._kalman is not None
            # the supervisor changed the command, or holds the robot at zero (a halted robot's
            # estimate must stop with it, not coast on: a lost robot would drift away)
            changed = (verdict.speed_mps != speed) | (verdict.turn_radps != turn) | blocked
            if changed.any():
                flat_accel = self._implied(
                    flat_accel, est, changed, verdict.speed_mps, verdict.turn_radps, prev
                )
            self._kalman.push_input(t, flat_accel)
            driven = verdict.speed_mps
        for group in self._groups:
            group.controller.speed_mps = driven[group.rows()].copy()
        if rearm is not None:
            self._rearm(rearm & (verdict.speed_mps < self._floor))
        arrived = (self._code == _BRAKING) & (verdict.speed_mps == 0.0) & ~blocked
        if arrived.any():
            for i in np.flatnonzero(arrived):
                if self.safety is not None and self._reapproach(
                    t, int(i), tuple(est.position_px[i].tolist())
                ):
                    continue
                self._code[i] = _ARRIVED
                sup.record(t, self.robots[i], "arrived", "stopped at the goal")
        has_ref = ~np.isnan(refs.progress_px) | self._curve_mask(moving | (code == _PAUSED))
        values = np.empty((self._n, 11))
        values[:, 0] = verdict.speed_mps
        values[:, 1] = verdict.turn_radps
        values[:, 2:4] = est.position_px
        values[:, 4:6] = est.velocity_px_s
        ref_px = refs.position_px
        if lead > 0.0 and len(self._curve_idx):  # a timed curve's reference back at t (O(lead^3))
            c = self._curve_idx
            if len(c) == self._n:  # every robot on a curve: whole arrays, the same arithmetic
                ref_px = ref_px - (lead * refs.velocity_px_s - 0.5 * lead * lead * refs.accel_px_s2)
            else:
                ref_px = ref_px.copy()
                ref_px[c] -= lead * refs.velocity_px_s[c] - 0.5 * lead * lead * refs.accel_px_s2[c]
        if has_ref.all():
            values[:, 6:8] = ref_px
        else:
            values[:, 6:8] = np.where(has_ref[:, None], ref_px, np.nan)
        values[:, 8:10] = y
        values[:, 10] = refs.progress_px
        flags = np.empty((self._n, 4), dtype=bool)
        flags[:, 0] = saturated & ~verdict.halted
        flags[:, 1] = probing & ~verdict.halted
        flags[:, 2] = verdict.clamped
        flags[:, 3] = verdict.halted
        return LoopOutput(
            t, self.robots, self._state_names(), values, flags, tuple(sup.take_events())
        )

    def _state_names(self) -> tuple[RobotState, ...]:
        """Every robot's state name (the tuple of the last step while no state changed)."""
        key = self._code.tobytes()
        if key != self._names_key:
            self._names_key = key
            self._names = tuple(_NAMES[self._code].tolist())
        return self._names

    def _curve_mask(self, active: BoolArray) -> BoolArray:
        if len(self._curve_idx) == self._n:  # every robot on a curve
            return active
        mask = np.zeros(self._n, dtype=bool)
        mask[self._curve_idx] = active[self._curve_idx]
        return mask

    def _references(self, t: float, est: FlatState) -> _References:
        """Every robot's reference: curves and paths each in one batched call."""
        if self._dirty:
            self._rebuild_references()
        n = self._n
        code = self._code
        active = (code == _RUNNING) | (code == _BRAKING) | (code == _PAUSED)
        every = bool(active.all())
        if every and self._curves is not None and len(self._curve_idx) == n:
            # every robot on a curve, every one active: the curves' arrays are the references
            r = self._curves.at(t - self._task_t0)
            return _References(
                r.position_px, r.velocity_px_s, r.accel_px_s2, np.full(n, np.nan), None
            )
        if every and self._paths is not None and len(self._path_idx) == n:
            # every robot on a path, every one active: no gathers or scatters
            pos_px = est.position_px
            out = self._paths.advance(pos_px[:, 0], pos_px[:, 1])
            done = out[11]
            code[done & (code == _RUNNING)] = _BRAKING
            return _References(
                np.stack(out[0:2], axis=-1),
                np.stack(out[2:4], axis=-1),
                np.stack(out[4:6], axis=-1),
                out[7],
                (out[6], out[7], out[8], np.stack(out[9:11], axis=-1), done),
            )
        pos = est.position_px.copy()
        vel = np.zeros((n, 2))
        acc = np.zeros((n, 2))
        progress = np.full(n, np.nan)
        path_out: tuple[FloatArray, ...] | None = None
        if self._curves is not None:
            idx = self._curve_idx
            r = self._curves.at(t - self._task_t0[idx])
            on = active[idx]
            sel = idx[on]
            pos[sel], vel[sel], acc[sel] = r.position_px[on], r.velocity_px_s[on], r.accel_px_s2[on]
        if self._paths is not None:
            idx = self._path_idx
            on = active[idx]
            if on.any():
                sel = idx[on]
                out = self._paths.advance(pos[sel, 0], pos[sel, 1], np.flatnonzero(on))
                pos[sel] = np.stack(out[0:2], axis=-1)
                vel[sel] = np.stack(out[2:4], axis=-1)
                acc[sel] = np.stack(out[4:6], axis=-1)
                progress[sel] = out[7]
                done = out[11]
                going = code[sel] == _RUNNING
                code[sel[done & going]] = _BRAKING
                s_all, arc_all, rem_all = np.zeros(n), np.zeros(n), np.zeros(n)
                tan_all = np.zeros((n, 2))
                done_all = np.zeros(n, dtype=bool)
                s_all[sel], arc_all[sel], rem_all[sel] = out[6], out[7], out[8]
                tan_all[sel] = np.stack(out[9:11], axis=-1)
                done_all[sel] = done
                path_out = (s_all, arc_all, rem_all, tan_all, done_all)
        return _References(pos, vel, acc, progress, path_out)

    def _control(
        self,
        t: float,
        group: _Group,
        est: FlatState,
        refs: _References,
        blocked: BoolArray,
        tracked: BoolArray,
        speed: FloatArray,
        turn: FloatArray,
        flat_accel: FloatArray,
        saturated: BoolArray,
        probing: BoolArray,
    ) -> None:
        idx = group.rows()
        ctrl = group.controller
        code = self._code[idx]
        free = ~blocked[idx]
        run = (code == _RUNNING) & free
        brake = ((code == _BRAKING) | (code == _PAUSED)) & free
        idle = ~(run | brake)
        if idle.any():
            ctrl.stop(np.flatnonzero(idle))
        if not (run.any() or brake.any()):
            return
        sub = FlatState(est.position_px[idx], est.velocity_px_s[idx])
        prev = ctrl.speed_mps.copy()
        outs: list[tuple[BoolArray, ControlOutput]] = []
        if run.any():
            ref: FlatReference = FlatReference(
                refs.position_px[idx], refs.velocity_px_s[idx], refs.accel_px_s2[idx]
            )
            if group.spec.kind != "flatness":
                assert refs.path is not None  # baselines follow paths (checked at set_task)
                s, arc, rem, tan, done = (a[idx] for a in refs.path)
                ref = PathFrame(
                    ref.position_px,
                    ref.velocity_px_s,
                    ref.accel_px_s2,
                    s,
                    arc,
                    rem,
                    tan,
                    done.astype(bool),
                )
            outs.append((run, ctrl.step(t, sub, ref, tracked=tracked[idx] & run)))
        if brake.any():
            ctrl.speed_mps = prev
            outs.append((brake, ctrl.brake(sub)))
        if group.whole and len(outs) == 1 and bool(run.all()):  # one output for every robot
            out = outs[0][1]
            speed[:] = out.command.speed_mps
            turn[:] = out.command.turn_radps
            flat_accel[:] = out.flat_accel_px_s2
            saturated[:] = out.saturated
            probing[:] = out.probing
            return
        for mask, out in outs:
            sel = group.index[mask]
            speed[sel] = out.command.speed_mps[mask]
            turn[sel] = out.command.turn_radps[mask]
            flat_accel[sel] = out.flat_accel_px_s2[mask]
            saturated[sel] = out.saturated[mask]
            probing[sel] = out.probing[mask]

    def _filter(
        self,
        t: float,
        est: FlatState,
        active: BoolArray,
        speed: FloatArray,
        turn: FloatArray,
        flat_accel: FloatArray,
        desired: FloatArray | None = None,
    ) -> tuple[FloatArray, FloatArray, FloatArray, BoolArray]:
        """The safety filter between the controllers and the supervisor (docs/safety.md).

        Every robot is in the filter's problem (the inactive ones as obstacles at their estimate);
        only ``active`` ones get a new command. Returns the commands, the observer inputs they imply
        and which robots the filter slowed (their probe is re-armed if they end below the speed
        floor). The result is kept in :attr:`safety_result` for the recorders. A filter that raises
        (a bug) stops the active robots and is reported as ``safety_infeasible``: never an exception
        in the loop. ``desired`` (R, 2): the image velocity each task asks for (the slide rule's
        direction, docs/safety.md §6), passed to filters that take ``desired_velocity_px_s``.
        """
        assert self.safety is not None
        n = self._n
        sup = self.supervisor
        try:
            if desired is not None and getattr(self.safety, "takes_desired", False):
                res = cast(_DirectedFilter, self.safety).filter(
                    est.position_px,
                    est.velocity_px_s,
                    sup.applied_speed_mps,
                    Command(speed, turn),
                    active=active,
                    desired_velocity_px_s=desired,
                )
            else:
                res = self.safety.filter(
                    est.position_px,
                    est.velocity_px_s,
                    sup.applied_speed_mps,
                    Command(speed, turn),
                    active=active,
                )
            safe_speed = np.where(active, res.command.speed_mps, speed)
            safe_turn = np.where(active, res.command.turn_radps, turn)
            infeasible = np.asarray(res.infeasible, dtype=bool) & active
            intervened = np.asarray(res.intervened, dtype=bool) & active
            correction = np.asarray(getattr(res, "correction", np.zeros(n)), dtype=np.float64)
            ok = np.isfinite(safe_speed) & np.isfinite(safe_turn)
        except Exception as exc:  # a bug in a filter: stop, report, never raise in the loop
            reason = f"filter failed ({type(exc).__name__}): stopping"
            safe_speed, safe_turn = np.zeros(n), np.zeros(n)
            ok = np.zeros(n, dtype=bool)
            infeasible = intervened = active.copy()
            correction = np.zeros(n)
        else:
            reason = "braking: no safe input"
        bad = active & ~ok
        if bad.any():  # the safest command there is: stop
            safe_speed = np.where(bad, 0.0, safe_speed)
            safe_turn = np.where(bad, 0.0, safe_turn)
            infeasible = infeasible | bad
        onset = infeasible & ~self._safety_infeasible
        self._safety_infeasible = infeasible
        for i in np.flatnonzero(onset):
            sup.record(t, self.robots[i], "safety_infeasible", reason)
        self.safety_result = SafetyStep(
            intervened, infeasible, np.where(intervened & np.isfinite(correction), correction, 0.0)
        )
        changed = (safe_speed != speed) | (safe_turn != turn)
        if changed.any():
            flat_accel = self._implied(flat_accel, est, changed, safe_speed, safe_turn)
        return safe_speed, safe_turn, flat_accel, active & (safe_speed < speed)

    def _reapproach(self, t: float, i: int, position_px: tuple[float, ...]) -> bool:
        """A robot the filter pushed aside came to rest off its goal: drive again, straight to it.

        Only for a :class:`PathTask` with ``arrive_px``, at most ``REAPPROACHES`` times per
        task given (docs/safety.md §6). Returns whether it got the new path.
        """
        task = self.tasks[i]
        if not isinstance(task, PathTask) or task.arrive_px is None:
            return False
        if self._reapproaches[i] >= REAPPROACHES:
            return False
        u, v = position_px
        if not (math.isfinite(u) and math.isfinite(v)):
            return False
        # from closer than the start-up probe's run (straight ahead, then track) a new path can
        # only overshoot: leave the robot where it is
        probe = self.specs[i].controller.probe
        m_per_px = float(self.model.speed_scale(np.array([u, v])))
        goal = task.path.waypoints_px[-1]
        if math.hypot(u - goal[0], v - goal[1]) * m_per_px <= probe.speed_mps * probe.duration_s:
            return False
        new = task.reapproach((u, v))
        if new is None:
            return False
        count = int(self._reapproaches[i])
        self.supervisor.record(
            t, self.robots[i], "task", f"re-approach: stopped {u:.1f}, {v:.1f} px, off the goal"
        )
        self._assign(t, i, new, True)
        self._reapproaches[i] = count + 1
        return True

    def _rearm(self, which: BoolArray) -> None:
        """Re-arm the start-up probe of robots the filter slowed below the speed floor.

        The flatness controller's flat map is singular at rest (docs/math.md §3): a robot the filter
        brought (nearly) to a stop must start again the way it starts from rest, straight ahead,
        then track. Its integrated speed is kept (the speed actually applied).
        """
        if not which.any():
            return
        for group in self._groups:
            idx = group.index
            sel = np.flatnonzero(which[idx])
            if sel.size:
                ctrl = group.controller
                keep = ctrl.speed_mps.copy()
                ctrl.stop(sel)
                ctrl.speed_mps = keep

    def _implied(
        self,
        flat_accel: FloatArray,
        est: FlatState,
        which: BoolArray,
        speed: FloatArray,
        turn: FloatArray,
        prev: FloatArray | None = None,
    ) -> FloatArray:
        """Replace the observer input of ``which`` robots by the image acceleration that the
        command actually sent implies (a stop: the velocity brought to rest within one period)."""
        p = self.supervisor.applied_speed_mps if prev is None else prev
        args = (
            est.position_px,
            est.velocity_px_s,
            np.maximum(p, self._floor),
            (speed - p) / self.dt_s,
            turn,
        )
        with np.errstate(all="ignore"):
            if self.views is None:
                implied = controls_to_flat_input(self.model, *args)
            else:  # camera network hook: each robot's current camera model
                implied = self.views.flat_input(*args)
        stop = (speed == 0.0) & (turn == 0.0)
        implied = np.where(stop[:, None], -est.velocity_px_s / self.dt_s, implied)
        implied = np.where(np.isfinite(implied), implied, 0.0)
        return np.where(which[:, None], implied, flat_accel)

    # ------------------------------------------------------------------ one robot: floats
    def _step1(
        self, t: float, measurements: Iterable[Measurement] | MeasurementBatch, frame: bool
    ) -> LoopOutput:
        """:meth:`_step_n` for one robot, stage for stage on Python floats (same decisions)."""
        sup = self.supervisor
        yu = yv = yh = math.nan
        if frame:
            y = (
                self._ingest(t, measurements, frame)
                if isinstance(measurements, MeasurementBatch)
                else None
            )
            if y is not None:
                yu, yv = y[0].tolist()
            else:
                for m in measurements:  # type: ignore[union-attr]
                    if m.robot != self.robots[0]:
                        continue
                    mu, mv = m.position_px.tolist()
                    if mu - mu != 0.0 or mv - mv != 0.0:  # NaN or inf
                        self._bad_measurement(t, 0, m.position_px)
                    else:
                        yu, yv = mu, mv
                        yh = m.heading_img_rad
        ekf = self._ekf
        if ekf is not None:
            pu, pv, vu, vv = ekf.step1(t, yu, yv, yh)
        else:
            pu, pv, vu, vv = self.observer.step1(t, yu, yv)
        bad_state = pu - pu != 0.0 or pv - pv != 0.0 or vu - vu != 0.0 or vv - vv != 0.0
        if bad_state:
            sup.latch(t, 0, "nonfinite_state", "observer state is not finite")
        tracked, last_t, *_ = self.observer.state1()
        since_frame = math.inf if self._last_frame_t is None else t - self._last_frame_t
        t0 = self._task_t0.item(0)
        since = t - (last_t if last_t > t0 else t0)
        code = self._code.item(0)
        blocked = sup.watch1(t, since, since_frame, code in (_RUNNING, _BRAKING)) or bad_state
        task = self.tasks[0]
        lead = self._lead_s
        cu, cv, cvu, cvv = pu, pv, vu, vv  # the state the reference and the law are evaluated at
        if ekf is not None and lead > 0.0:
            cu, cv, cvu, cvv = ekf.ahead1()
        ref: tuple[Any, ...] = (cu, cv, 0.0, 0.0, 0.0, 0.0)
        progress = math.nan
        has_ref = False
        if task is not None and code in (_RUNNING, _BRAKING, _PAUSED):
            has_ref = True
            follower = self._follower[0]
            if follower is not None:
                ref = follower.advance1(cu, cv)
                progress = ref[7]
                if code == _RUNNING and ref[11]:
                    code = _BRAKING
                    self._code[0] = _BRAKING
            else:
                assert isinstance(task, CurveTask)
                r = task.reference.at(t - t0 + lead)
                ref = (*r.position_px.tolist(), *r.velocity_px_s.tolist(), *r.accel_px_s2.tolist())
        group = self._groups[0]
        ctrl = group.controller
        speed = turn = au = av = 0.0
        sat = probe = False
        if blocked or code not in (_RUNNING, _BRAKING, _PAUSED):
            ctrl.stop([0])
        elif code == _RUNNING and isinstance(ctrl, FlatnessController):
            speed, turn, au, av, sat, probe, _ = ctrl.step1((cu, cv, cvu, cvv), ref, tracked)
        else:  # a baseline, or the stopping law: their array form, for one robot
            est1 = FlatState(np.array([[cu, cv]]), np.array([[cvu, cvv]]))
            if code == _RUNNING:
                frame1 = _frame1(ref)
                out = ctrl.step(t, est1, frame1, tracked=np.array([tracked]))
            else:
                out = ctrl.brake(est1)
            speed, turn = float(out.command.speed_mps[0]), float(out.command.turn_radps[0])
            au, av = out.flat_accel_px_s2[0].tolist()
            sat, probe = bool(out.saturated[0]), bool(out.probing[0])
        rearm1 = False
        if self.safety is not None:  # one robot: only the border and the obstacles constrain it
            sp, tu, acc, rm = self._filter(
                t,
                FlatState(np.array([[pu, pv]]), np.array([[vu, vv]])),
                np.array([code in (_RUNNING, _BRAKING) and not blocked]),
                np.array([speed]),
                np.array([turn]),
                np.array([[au, av]]),
            )
            speed, turn = float(sp[0]), float(tu[0])
            au, av = acc[0].tolist()
            rearm1 = bool(rm[0])
        prev = sup.applied_speed_mps.item(0)
        if ekf is not None:  # what to send so that the robot does what was asked (before limits)
            speed, turn = ekf.correct1(speed, turn)
        s, w, clamped, halted = sup.check1(t, speed, turn)
        if ekf is not None:
            ekf.push_command1(t, s, w)
            ctrl.speed_mps[0] = s * ekf.scale1()
        elif s != speed or w != turn or blocked:  # a halted robot's estimate stops with it
            est1 = FlatState(np.array([[pu, pv]]), np.array([[vu, vv]]))
            au, av = self._implied(
                np.array([[au, av]]),
                est1,
                np.array([True]),
                np.array([s]),
                np.array([w]),
                np.array([prev]),
            )[0].tolist()
        if self._kalman is not None:
            self._kalman.push_input1(t, au, av)
            ctrl.speed_mps[0] = s
        if rearm1 and s < self._floor[0]:
            self._rearm(np.array([True]))
        if (
            code == _BRAKING
            and s == 0.0
            and not blocked
            and (self.safety is None or not self._reapproach(t, 0, (pu, pv)))
        ):
            self._code[0] = _ARRIVED
            sup.record(t, self.robots[0], "arrived", "stopped at the goal")
        flags = _FLAGS1[(sat and not halted, probe and not halted, clamped, halted)]
        ru, rv = ref[:2] if has_ref else _NAN2
        if lead > 0.0 and has_ref and self._follower[0] is None:  # a curve's, back at t
            hl = 0.5 * lead * lead
            ru, rv = ru - lead * ref[2] + hl * ref[4], rv - lead * ref[3] + hl * ref[5]
        values = np.array([[s, w, pu, pv, vu, vv, ru, rv, yu, yv, progress]])
        events = tuple(sup.take_events()) if sup.events else ()
        return LoopOutput(t, self.robots, (STATES[self._code.item(0)],), values, flags, events)


def _headings(
    index: dict[RobotId, int],
    n: int,
    measurements: Iterable[Measurement] | MeasurementBatch,
    frame: bool,
) -> FloatArray:
    """The markers' image headings of this frame, ``(n,)`` (NaN where none was measured)."""
    h = np.full(n, np.nan)
    if frame and not isinstance(measurements, MeasurementBatch):
        for m in measurements:
            i = index.get(m.robot)
            if i is not None and math.isfinite(m.position_px[0]):
                h[i] = m.heading_img_rad
    return h


def _frame1(ref: tuple[Any, ...]) -> PathFrame:
    """A path follower's float frame as a one-robot :class:`PathFrame` (for the baselines)."""
    a = np.array([ref[:11]])
    return PathFrame(
        a[:, 0:2],
        a[:, 2:4],
        a[:, 4:6],
        a[:, 6],
        a[:, 7],
        a[:, 8],
        a[:, 9:11],
        np.array([bool(ref[11])]),
    )
