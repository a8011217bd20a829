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
"""

from __future__ import annotations

import math
from collections import deque
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass
from typing import Protocol

import numpy as np

from pixelpath._types import BoolArray, FloatArray
from pixelpath.control.base import ControllerBase, ControlOutput
from pixelpath.control.baselines import PurePursuitController, StanleyController
from pixelpath.control.flatness import FlatnessController
from pixelpath.control.gains import RobotLimits
from pixelpath.errors import ConfigError
from pixelpath.estimation.observer import ImageObserver, ObserverGains
from pixelpath.flatness.maps import controls_to_flat_input
from pixelpath.geometry.image_model import ImageModel
from pixelpath.path.follow import PathFollower, PathFrame
from pixelpath.records import (
    Command,
    FlatReference,
    FlatState,
    LoopOutput,
    Measurement,
    RobotId,
    RobotState,
)
from pixelpath.runtime.specs import ControllerSpec, ObserverSpec, RobotSpec
from pixelpath.runtime.supervisor import Supervisor, SupervisorConfig
from pixelpath.runtime.tasks import CurveTask, PathTask, Task, make_follower

__all__ = ["CommandFilter", "Loop"]

_MOVING: frozenset[RobotState] = frozenset({"running", "braking", "paused"})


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


class FilterResult(Protocol):
    @property
    def command(self) -> Command: ...

    @property
    def intervened(self) -> BoolArray: ...

    @property
    def infeasible(self) -> BoolArray: ...


@dataclass(slots=True)
class _Group:
    """Robots (indices into the loop's arrays) that share one controller."""

    controller: ControllerBase
    index: list[int]
    spec: ControllerSpec
    limits: RobotLimits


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
            model, spec.gains, limits, dt_s, n_robots=n_robots, probe=spec.probe
        )
    if not isinstance(task, PathTask):
        raise ConfigError(f"controller.kind: {spec.kind} follows paths only; give it a path task")
    if spec.kind == "pure_pursuit":
        return PurePursuitController(
            model, limits, dt_s, task.path, probe=spec.probe, lookahead_px=spec.lookahead_px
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
        obs = observer if observer is not None else ObserverSpec()
        self.observer_spec = obs
        n = len(names)
        gains = ObserverGains.steady_state_kalman(dt_s, obs.accel_noise_px_s2, obs.meas_noise_px)
        self.observer = ImageObserver(gains, n_robots=n, latency_s=obs.latency_s)
        self.supervisor = Supervisor(
            list(names),
            [r.limits for r in robots],
            supervisor if supervisor is not None else SupervisorConfig(),
            dt_s,
        )
        self.safety = safety
        self._index = {name: i for i, name in enumerate(names)}
        self.state: list[RobotState] = ["idle"] * n
        self.tasks: list[Task | None] = [None] * n
        self._follower: list[PathFollower | None] = [None] * n
        self._task_t0: list[float] = [0.0] * n
        self._groups: list[_Group] = []
        self._group_of: list[tuple[int, int]] = [(0, 0)] * n  # (group, position in group)
        self._ops: deque[Callable[[float], None]] = deque()
        self._last_frame_t: float | None = None
        self._t: float | None = None
        self._build_groups()
        for i, spec in enumerate(robots):
            if spec.task is not None:
                self._assign(0.0, i, spec.task, start)

    # ------------------------------------------------------------------ construction helpers
    def _build_groups(self) -> None:
        """One batched flatness controller per (spec, limits); one controller per baseline robot."""
        keyed: dict[tuple[ControllerSpec, RobotLimits], list[int]] = {}
        for i, spec in enumerate(self.specs):
            if spec.controller.kind == "flatness":
                keyed.setdefault((spec.controller, spec.limits), []).append(i)
            else:
                self._add_group([i], spec.controller, spec.limits, spec.task)
        for (cspec, limits), index in keyed.items():
            self._add_group(index, cspec, limits, None)

    def _add_group(
        self, index: list[int], spec: ControllerSpec, limits: RobotLimits, task: Task | None
    ) -> None:
        ctrl = _make_controller(spec, self.model, limits, self.dt_s, len(index), task)
        g = len(self._groups)
        self._groups.append(_Group(ctrl, index, spec, limits))
        for j, i in enumerate(index):
            self._group_of[i] = (g, j)

    def index(self, robot: RobotId) -> int:
        """Position of ``robot`` in the loop's arrays; ConfigError for an unknown robot."""
        try:
            return self._index[robot]
        except (KeyError, TypeError):
            raise ConfigError(
                f"robot: unknown robot {robot!r}; the loop has {list(self.robots)}"
            ) from None

    # ------------------------------------------------------------------ operator interface
    def set_task(self, robot: RobotId, task: Task | None, *, start: bool = True) -> None:
        """Give ``robot`` a new task (None: hold still), from the next step on."""
        i = self.index(robot)
        spec = self.specs[i].controller
        if task is not None and spec.kind != "flatness" and not isinstance(task, PathTask):
            raise ConfigError(f"task: robot {robot!r} uses {spec.kind}, which follows paths only")
        self._ops.append(lambda t: self._assign(t, i, task, start))

    def go(self, robot: RobotId | None = None) -> None:
        """Start (or resume) the task of one robot, or of every robot that has one."""
        which = self._select(robot)
        self._ops.append(lambda t: self._go(t, which))

    def pause(self, robot: RobotId | None = None) -> None:
        """Brake to a stop and hold, keeping the task and its progress (:meth:`go` resumes)."""
        which = self._select(robot)
        self._ops.append(lambda t: self._pause(t, which))

    def stop(self, robot: RobotId, reason: str = "stopped by the operator") -> None:
        """Zero ``robot`` at once and latch it (until :meth:`reset`)."""
        i = self.index(robot)
        self._ops.append(lambda t: self.supervisor.latch(t, i, "stopped", reason))

    def emergency_stop(self, reason: str = "emergency stop") -> None:
        """Every robot zero at once, latched until :meth:`reset`."""
        self._ops.append(lambda t: self.supervisor.emergency_stop(t, reason))

    def reset(self, robot: RobotId | None = None) -> None:
        """Clear latched faults (one robot's, or all and the emergency stop)."""
        i = None if robot is None else self.index(robot)
        self._ops.append(lambda t: self.supervisor.reset(t, i))

    def _select(self, robot: RobotId | None) -> list[int]:
        return list(range(len(self.robots))) if robot is None else [self.index(robot)]

    def _assign(self, t_s: float, i: int, task: Task | None, start: bool) -> None:
        g, j = self._group_of[i]
        group = self._groups[g]
        group.controller.stop([j])
        self.tasks[i] = task
        self._follower[i] = None
        if task is None:
            self.state[i] = "idle"
            self.supervisor.record(t_s, self.robots[i], "task", "no task: holding still")
            return
        if isinstance(task, PathTask):
            self._follower[i] = make_follower(task, self.model, group.limits, self.dt_s)
            if group.spec.kind != "flatness":  # the baselines hold their path
                ctrl = _make_controller(group.spec, self.model, group.limits, self.dt_s, 1, task)
                group.controller = ctrl
        self.state[i] = "ready"
        self.supervisor.record(t_s, self.robots[i], "task", type(task).__name__)
        if start:
            self._go(t_s, [i])

    def _go(self, t_s: float, which: list[int]) -> None:
        for i in which:
            if self.state[i] in ("ready", "paused"):
                if self.state[i] == "ready":
                    self._task_t0[i] = t_s
                self.state[i] = "running"
                self.supervisor.record(t_s, self.robots[i], "started", "task running")

    def _pause(self, t_s: float, which: list[int]) -> None:
        for i in which:
            if self.state[i] in ("running", "braking"):
                self.state[i] = "paused"
                self.supervisor.record(t_s, self.robots[i], "paused", "braking to a stop")

    # ------------------------------------------------------------------ the step
    def predictions(self) -> FloatArray:
        """Where each robot's next measurement should be (R, 2), NaN for untracked robots.

        The observer's state at the last capture advanced one period at its velocity; the sensors
        gate detections against it.
        """
        state = self.observer.predicted()
        pred = state.position_px + self.dt_s * state.velocity_px_s
        return np.where(self.observer.tracked[:, None], pred, np.nan)

    def _measurements(self, t_s: float, measurements: Iterable[Measurement]) -> FloatArray:
        y = np.full((len(self.robots), 2), np.nan)
        for m in measurements:
            i = self._index.get(m.robot)
            if i is None:
                continue
            p = m.position_px
            if not (math.isfinite(p[0]) and math.isfinite(p[1])):
                self.supervisor.latch(
                    t_s, i, "nonfinite_measurement", f"measurement {p.tolist()} px"
                )
                continue
            y[i] = p
        return y

    def step(
        self, t_s: float, measurements: Iterable[Measurement] = (), *, frame: bool = True
    ) -> LoopOutput:
        """One camera period at loop time ``t_s``.

        Parameters
        ----------
        t_s : float
            Loop time [s]; strictly increasing from step to step.
        measurements : iterable of Measurement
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
            raise ConfigError(f"loop.step: t_s must increase, got {t_s!r} after {self._t!r}")
        self._t = t
        while self._ops:
            self._ops.popleft()(t)
        sup = self.supervisor
        n = len(self.robots)
        y = self._measurements(t, measurements) if frame else np.full((n, 2), np.nan)
        if frame:
            self._last_frame_t = t
        est = self.observer.step(t, y)
        bad_state = ~np.all(np.isfinite(est.position_px) & np.isfinite(est.velocity_px_s), axis=-1)
        for i in np.flatnonzero(bad_state):
            sup.latch(t, int(i), "nonfinite_state", "observer state is not finite")
        since_frame = math.inf if self._last_frame_t is None else t - self._last_frame_t
        last = self.observer.last_measurement_t_s
        t0 = np.array(self._task_t0)
        since = t - np.maximum(np.where(np.isfinite(last), last, -math.inf), t0)
        moving = np.array([s in ("running", "braking") for s in self.state], dtype=bool)
        sup.watch(t, since, since_frame, moving)
        blocked = sup.blocked() | bad_state

        refs = self._references(t, est, blocked)
        speed = np.zeros(n)
        turn = np.zeros(n)
        flat_accel = np.zeros((n, 2))
        saturated = np.zeros(n, dtype=bool)
        probing = np.zeros(n, dtype=bool)
        for group in self._groups:
            self._control(t, group, est, refs, blocked, speed, turn, flat_accel, saturated, probing)

        if self.safety is not None:
            active = moving & ~blocked
            if active.any():
                res = self.safety.filter(
                    est.position_px,
                    est.velocity_px_s,
                    sup.applied_speed_mps,
                    Command(speed, turn),
                    active=active,
                )
                changed = active & (
                    (res.command.speed_mps != speed) | (res.command.turn_radps != turn)
                )
                speed = np.where(active, res.command.speed_mps, speed)
                turn = np.where(active, res.command.turn_radps, turn)
                for i in np.flatnonzero(res.infeasible & active):
                    sup.record(t, self.robots[i], "safety_infeasible", "braking: no safe input")
                flat_accel = self._implied(flat_accel, est, changed, speed, turn)

        prev = sup.applied_speed_mps
        verdict = sup.check(t, speed, turn)
        changed = (verdict.speed_mps != speed) | (verdict.turn_radps != turn)
        if changed.any():
            flat_accel = self._implied(
                flat_accel, est, changed, verdict.speed_mps, verdict.turn_radps, prev
            )
        flat_accel = np.where(np.isfinite(flat_accel), flat_accel, 0.0)
        self.observer.push_input(t, flat_accel)
        for group in self._groups:
            idx = group.index
            group.controller.speed_mps = verdict.speed_mps[idx].copy()
        self._advance_states(t, verdict.speed_mps, blocked)
        events = tuple(sup.take_events())
        reference_px = np.array(
            [r.position_px[0] if r is not None else (np.nan, np.nan) for r in refs]
        )
        progress = np.array(
            [float(r.arc_px[0]) if isinstance(r, PathFrame) else np.nan for r in refs]
        )
        return LoopOutput(
            t_s=t,
            robots=self.robots,
            command=Command(verdict.speed_mps, verdict.turn_radps),
            estimate=est,
            reference_px=reference_px.reshape(n, 2),
            measured_px=y,
            progress_px=progress,
            state=tuple(self.state),
            saturated=saturated & ~verdict.halted,
            probing=probing & ~verdict.halted,
            clamped=verdict.clamped,
            halted=verdict.halted,
            events=events,
        )

    # ------------------------------------------------------------------ step parts
    def _references(
        self, t: float, est: FlatState, blocked: BoolArray
    ) -> list[FlatReference | None]:
        refs: list[FlatReference | None] = []
        for i, task in enumerate(self.tasks):
            if task is None or self.state[i] not in _MOVING:
                refs.append(None)
                continue
            follower = self._follower[i]
            if follower is not None:
                frame = follower.at(t, est.position_px[i : i + 1])
                refs.append(frame)
                if self.state[i] == "running" and bool(frame.done[0]):
                    self.state[i] = "braking"
            else:
                assert isinstance(task, CurveTask)
                r = task.reference.at(t - self._task_t0[i])
                refs.append(
                    FlatReference(r.position_px[None], r.velocity_px_s[None], r.accel_px_s2[None])
                )
        return refs

    def _control(
        self,
        t: float,
        group: _Group,
        est: FlatState,
        refs: list[FlatReference | None],
        blocked: BoolArray,
        speed: FloatArray,
        turn: FloatArray,
        flat_accel: FloatArray,
        saturated: BoolArray,
        probing: BoolArray,
    ) -> None:
        idx = group.index
        ctrl = group.controller
        states = [self.state[i] for i in idx]
        run = np.array([s == "running" for s in states], dtype=bool) & ~blocked[idx]
        brake = np.array([s in ("braking", "paused") for s in states], dtype=bool) & ~blocked[idx]
        idle = ~(run | brake)
        if idle.any():
            ctrl.stop(np.flatnonzero(idle))
        if not (run.any() or brake.any()):
            return
        sub = FlatState(est.position_px[idx], est.velocity_px_s[idx])
        prev = ctrl.speed_mps.copy()
        outs: list[tuple[BoolArray, ControlOutput]] = []
        if run.any():
            ref = self._stack([refs[i] for i in idx], sub)
            tracked = self.observer.tracked[idx] & run
            outs.append((run, ctrl.step(t, sub, ref, tracked=tracked)))
        if brake.any():
            ctrl.speed_mps = prev
            outs.append((brake, ctrl.brake(sub)))
        for mask, out in outs:
            sel = [i for i, m in zip(idx, mask, strict=True) if m]
            speed[sel] = out.command.speed_mps[mask]
            turn[sel] = out.command.turn_radps[mask]
            flat_accel[sel] = out.flat_accel_px_s2[mask]
            saturated[sel] = out.saturated[mask]
            probing[sel] = out.probing[mask]

    @staticmethod
    def _stack(refs: list[FlatReference | None], est: FlatState) -> FlatReference:
        if len(refs) == 1 and refs[0] is not None:
            return refs[0]
        pos = est.position_px.copy()
        vel = np.zeros_like(pos)
        acc = np.zeros_like(pos)
        for j, r in enumerate(refs):
            if r is not None:
                pos[j], vel[j], acc[j] = r.position_px[0], r.velocity_px_s[0], r.accel_px_s2[0]
        return FlatReference(pos, vel, acc)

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
        floor = np.array([s.limits.min_speed_mps for s in self.specs])
        implied = controls_to_flat_input(
            self.model,
            est.position_px,
            est.velocity_px_s,
            np.maximum(p, floor),
            (speed - p) / self.dt_s,
            turn,
        )
        stop = (speed == 0.0) & (turn == 0.0)
        implied = np.where(stop[:, None], -est.velocity_px_s / self.dt_s, implied)
        return np.where(which[:, None], implied, flat_accel)

    def _advance_states(self, t: float, applied: FloatArray, blocked: BoolArray) -> None:
        for i, state in enumerate(self.state):
            if applied[i] != 0.0 or blocked[i]:
                continue
            if state == "braking":
                self.state[i] = "arrived"
                self.supervisor.record(t, self.robots[i], "arrived", "stopped at the goal")
