"""The console's hub: what a process plugs the console into (the simulator, ``run``, ``replay``).

A process feeds the hub from the driver's ``on_step`` with every
:class:`~pixelpath.records.LoopOutput` and the frame of that step, if any (an image, or a function
that makes one — the simulator's renderer, called only when a browser is ready for a frame)::

    hub = ConsoleHub(Scene.from_scenario(scenario), operator=loop, planner=ScenarioPlanner(scenario))
    hub.start()
    run(loop, source, actuator, clock, on_step=lambda out: hub.on_step(out, frame))

:meth:`ConsoleHub.on_step` runs on the loop's thread and only puts the step in a one-slot mailbox
(the newest replaces an older one nobody took yet): the hub's own thread renders and JPEG-encodes
the frame and builds the state message, and the server's connections send the newest packet each,
so a slow or stalled browser drops frames and never delays control. The browser's commands come
back through :meth:`ConsoleHub.command`, which turns them into the loop's queued, thread-safe
operator calls (``set_task``, ``go``, ``pause``, ``stop``, ``emergency_stop``, ``reset``). Without
an operator (a recording) the hub is read-only. ``docs/console.md`` describes the interface.
"""

from __future__ import annotations

import contextlib
import json
import math
import os
import threading
import time
from collections import deque
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any, Protocol

import numpy as np
from numpy.typing import NDArray

from pixelpath._types import FloatArray
from pixelpath.console.messages import (
    Ack,
    Command,
    EmergencyStop,
    Go,
    MessageError,
    Pause,
    Play,
    Preview,
    Reset,
    Seek,
    SetPath,
    Stop,
)
from pixelpath.console.plan import Planner
from pixelpath.errors import ConfigError
from pixelpath.path.quadratic import QuadraticPath
from pixelpath.records import LoopOutput, RobotId, SupervisorEvent
from pixelpath.runtime.tasks import PathTask, Task

if TYPE_CHECKING:
    from pixelpath.scenario import Scenario

__all__ = ["ConsoleHub", "Frame", "Listener", "Operator", "Packet", "Scene"]

#: A frame: an 8-bit grey or BGR image (H, W[, 3]), a JPEG already encoded (``bytes``: a
#: recording's), or a function that makes an image (called on the hub's thread, only when a browser
#: is ready for a frame).
Frame = NDArray[np.uint8] | bytes | Callable[[], NDArray[np.uint8]]


#: The hub thread's niceness (Linux: per thread): below the loop's priority.
HUB_NICE = 10


class Operator(Protocol):
    """The loop's operator interface (:class:`pixelpath.runtime.Loop`): queued and thread-safe."""

    robots: tuple[RobotId, ...]

    def set_task(self, robot: RobotId, task: Task | None, *, start: bool = True) -> None: ...
    def go(self, robot: RobotId | None = None) -> None: ...
    def pause(self, robot: RobotId | None = None) -> None: ...
    def stop(self, robot: RobotId, reason: str = ...) -> None: ...
    def emergency_stop(self, reason: str = ...) -> None: ...
    def reset(self, robot: RobotId | None = None) -> None: ...


class Player(Protocol):
    """A recording's playback (``replay --console``): what ``seek`` and ``play`` commands move."""

    def seek(self, t_s: float) -> None: ...
    def play(self, playing: bool, speed: float | None = None) -> None: ...
    def playback(self) -> dict[str, Any]:
        """``{t_s, t0_s, t1_s, playing, speed}`` for the state message."""
        ...


class Listener(Protocol):
    """A browser connection (the server's): told when a new packet is ready, given the events."""

    def notify(self) -> None:
        """A new packet is in :attr:`ConsoleHub.latest` (thread-safe, returns at once)."""
        ...

    def push_events(self, events: Sequence[dict[str, Any]]) -> None:
        """Events to deliver (none may be lost, even when frames are dropped; thread-safe)."""
        ...

    def wants_frame(self) -> bool:
        """Whether it would send a frame now (it is not waiting for the last one to be drawn)."""
        ...


@dataclass(frozen=True, slots=True)
class Scene:
    """What does not change while the console runs: the image and what is drawn on it.

    Attributes
    ----------
    width_px, height_px : int
        The camera image.
    rate_hz : float
        The camera rate.
    robots : tuple
        The robots' names, in the loop's order.
    obstacles : tuple of (name, polygon (K, 2) [px])
    landmarks : tuple of (marker id, corners (4, 2) [px])
    title : str
    replay : bool
        A recording (the page shows a time slider instead of the controls).
    """

    width_px: int
    height_px: int
    rate_hz: float
    robots: tuple[RobotId, ...]
    obstacles: tuple[tuple[str, FloatArray], ...] = ()
    landmarks: tuple[tuple[int, FloatArray], ...] = ()
    title: str = "pixelpath"
    replay: bool = False

    @classmethod
    def from_scenario(cls, scenario: Scenario, title: str | None = None) -> Scene:
        """The scene of a scenario (obstacles named as in the file, landmarks in the image)."""
        g = scenario.ground_to_image
        names = [o.name or f"obstacle {i + 1}" for i, o in enumerate(scenario.config.obstacles)]
        return cls(
            scenario.width_px,
            scenario.height_px,
            scenario.config.sensing.rate_hz,
            tuple(r.name for r in scenario.robots),
            tuple(zip(names, scenario.obstacles, strict=True)),
            tuple((lm.marker_id, g.apply(lm.corners_m())) for lm in scenario.landmarks),
            title if title is not None else scenario.source,
        )

    def message(self) -> dict[str, Any]:
        """The ``hello`` message."""
        return {
            "type": "hello",
            "title": self.title,
            "width_px": self.width_px,
            "height_px": self.height_px,
            "rate_hz": self.rate_hz,
            "robots": [_name(r) for r in self.robots],
            "obstacles": [{"name": n, "polygon_px": _round(p)} for n, p in self.obstacles],
            "landmarks": [{"id": i, "corners_px": _round(c)} for i, c in self.landmarks],
            "replay": self.replay,
        }


@dataclass(frozen=True, slots=True)
class Packet:
    """What the hub's thread made of one step: the state message and the JPEG (or None).

    The wall times [ms since the epoch] are the frame's way through the hub (the latency
    breakdown): captured, taken by the hub's thread, JPEG done (NaN without a JPEG).
    """

    seq: int
    t_s: float
    capture_wall_ms: float
    state_text: str
    jpeg: bytes | None
    paths_version: int
    taken_wall_ms: float = math.nan
    encoded_wall_ms: float = math.nan
    history_version: int = 0


@dataclass(slots=True)
class _Slot:
    output: LoopOutput
    frame: Frame | None
    wall_ms: float


@dataclass(slots=True)
class _Robot:
    heading_rad: float = math.nan
    task: PathTask | None = None
    path: list[list[float]] | None = None
    waypoints: list[list[float]] | None = None
    last_px: FloatArray = field(default_factory=lambda: np.full(2, np.nan))


def _name(r: RobotId) -> str | int:
    return r


def _round(a: Any, nd: int = 2) -> Any:
    return np.round(np.asarray(a, dtype=np.float64), nd).tolist()


def _finite(x: float, nd: int = 2) -> float | None:
    return round(x, nd) if math.isfinite(x) else None


class ConsoleHub:
    """Between the loop and the browsers (see the module's description).

    Parameters
    ----------
    scene : Scene
    operator : Operator, optional
        The loop to command; None: read-only (a recording), commands get a ``read_only`` error.
    planner : Planner, optional
        Checks and builds paths from clicks; None: no paths (``set_path``/``preview`` refused).
    jpeg_quality : int
        1..100.
    trace_steps : int
        How many recent steps :attr:`trace` keeps (tests check stops in it).
    player : Player, optional
        A recording's playback: ``seek`` and ``play`` commands go to it (refused without one).
    read_only_reason : str
        What a refused command is told without an operator.
    """

    def __init__(
        self,
        scene: Scene,
        *,
        operator: Operator | None = None,
        planner: Planner | None = None,
        jpeg_quality: int = 80,
        trace_steps: int = 4000,
        player: Player | None = None,
        read_only_reason: str = "this console only watches",
    ) -> None:
        if not 1 <= jpeg_quality <= 100:
            raise ConfigError(f"console: jpeg_quality must be in 1..100, got {jpeg_quality!r}")
        self.scene = scene
        self.operator = operator
        self.planner = planner
        self.jpeg_quality = int(jpeg_quality)
        self._index = {r: i for i, r in enumerate(scene.robots)}
        self._names = {str(r): r for r in scene.robots}
        self._robots = [_Robot() for _ in scene.robots]
        self._lock = threading.Lock()
        self._wake = threading.Event()
        self._slot: _Slot | None = None
        self.player = player
        self.read_only_reason = read_only_reason
        self._events: deque[SupervisorEvent | dict[str, Any]] = deque(maxlen=10_000)
        self._history: dict[str, Any] | None = None
        self._history_version = 0
        self._listeners: list[Listener] = []
        self._thread: threading.Thread | None = None
        self._closed = threading.Event()
        self._seq = 0
        self._paths_version = 0
        self._cv2: Any = None
        #: The newest packet (read by the connections).
        self.latest: Packet | None = None
        #: The last steps' outputs (the loop's thread appends; read them after the run or racily).
        self.trace: deque[LoopOutput] = deque(maxlen=trace_steps)
        #: Commands applied: (wall time [s], loop time of the last step then, command type).
        self.commands: deque[tuple[float, float, str]] = deque(maxlen=1000)
        #: Frames encoded; the hub's thread's time per packet, and per frame made (render + JPEG)
        #: [s] (the console's cost).
        self.frames_encoded = 0
        self.encode_s: deque[float] = deque(maxlen=1000)
        self.frame_s: deque[float] = deque(maxlen=1000)
        self.last_error: str | None = None

    # ------------------------------------------------------------------ the loop's side
    def on_step(
        self,
        output: LoopOutput,
        frame: Frame | None = None,
        *,
        capture_wall_ms: float | None = None,
    ) -> None:
        """Hand the hub one step (the driver's ``on_step``); returns at once.

        Parameters
        ----------
        output : LoopOutput
        frame : image or callable, optional
            This step's camera frame (or how to make it); None: no frame this step.
        capture_wall_ms : float, optional
            Wall time of the capture [ms since the epoch]; default: now.
        """
        wall = time.time() * 1000.0 if capture_wall_ms is None else capture_wall_ms
        self.trace.append(output)
        if output.events:
            self._events.extend(output.events)
        self._slot = _Slot(output, frame, wall)  # one slot: the newest replaces the older
        self._wake.set()

    # ------------------------------------------------------------------ the hub's thread
    def start(self) -> None:
        """Start the hub's thread (idempotent)."""
        if self._thread is None:
            self._thread = threading.Thread(target=self._work, name="console-hub", daemon=True)
            self._thread.start()

    def close(self) -> None:
        """Stop the hub's thread."""
        self._closed.set()
        self._wake.set()
        if self._thread is not None:
            self._thread.join(timeout=5.0)
            self._thread = None

    def attach(self, listener: Listener) -> None:
        with self._lock:
            self._listeners.append(listener)

    def detach(self, listener: Listener) -> None:
        with self._lock:
            if listener in self._listeners:
                self._listeners.remove(listener)

    @property
    def watching(self) -> int:
        """How many browsers are connected."""
        return len(self._listeners)

    def _work(self) -> None:
        # below the loop's priority: when the CPU is short, the loop's thread goes first
        with contextlib.suppress(AttributeError, OSError):
            os.setpriority(os.PRIO_PROCESS, threading.get_native_id(), HUB_NICE)
        while not self._closed.is_set():
            self._wake.wait(0.5)
            self._wake.clear()
            slot, self._slot = self._slot, None
            if slot is None:
                continue
            try:
                self._publish(slot, time.time() * 1000.0)
            except Exception as exc:  # a broken frame must not end the console
                self.last_error = f"{type(exc).__name__}: {exc}"[:300]

    def _publish(self, slot: _Slot, taken_wall_ms: float) -> None:
        started = time.perf_counter()
        events = []
        while self._events:
            events.append(self._events.popleft())
        with self._lock:
            listeners = list(self._listeners)
        jpeg = None
        encoded_wall_ms = math.nan
        if slot.frame is not None and any(x.wants_frame() for x in listeners):
            if isinstance(slot.frame, bytes):
                jpeg = slot.frame  # already a JPEG (a recording's)
            else:
                image = slot.frame() if callable(slot.frame) else slot.frame
                jpeg = self._encode(image)
            encoded_wall_ms = time.time() * 1000.0
            self.frame_s.append(time.perf_counter() - started)
        self._seq += 1
        state = self._state(slot.output, self._seq)
        packet = Packet(
            self._seq,
            slot.output.t_s,
            slot.wall_ms,
            json.dumps(state, separators=(",", ":"), allow_nan=False),
            jpeg,
            self._paths_version,
            taken_wall_ms,
            encoded_wall_ms,
            self._history_version,
        )
        self.latest = packet
        if jpeg is not None:
            self.frames_encoded += 1
        event_msgs = [e if isinstance(e, dict) else _event(e) for e in events]
        for listener in listeners:
            if event_msgs:
                listener.push_events(event_msgs)
            listener.notify()
        self.encode_s.append(time.perf_counter() - started)

    def _encode(self, image: NDArray[np.uint8]) -> bytes:
        if self._cv2 is None:
            from pixelpath.vision._cv import require_cv2

            self._cv2 = require_cv2()
        cv2 = self._cv2
        ok, buf = cv2.imencode(".jpg", image, [cv2.IMWRITE_JPEG_QUALITY, self.jpeg_quality])
        if not ok:
            raise ConfigError("console: JPEG encoding failed")
        return bytes(buf)

    def _state(self, out: LoopOutput, seq: int) -> dict[str, Any]:
        values = out.values.tolist()
        flags = out.flags.tolist()
        robots = []
        for i, name in enumerate(out.robots):
            k = self._index.get(name)
            r = self._robots[k] if k is not None else _Robot()
            v = values[i]
            pu, pv, vu, vv, ru, rv, mu, mv = v[2], v[3], v[4], v[5], v[6], v[7], v[8], v[9]
            if math.hypot(vu, vv) > 2.0:
                r.heading_rad = math.atan2(vv, vu)
            err = math.hypot(pu - ru, pv - rv)
            robots.append(
                {
                    "id": _name(name),
                    "state": out.state[i],
                    "position_px": [_finite(pu), _finite(pv)],
                    "velocity_px_s": [_finite(vu), _finite(vv)],
                    "heading_rad": _finite(r.heading_rad, 4),
                    "reference_px": [_finite(ru), _finite(rv)] if math.isfinite(ru) else None,
                    "measured_px": [_finite(mu), _finite(mv)] if math.isfinite(mu) else None,
                    "error_px": _finite(err, 3),
                    "speed_mps": _finite(v[0], 4),
                    "turn_radps": _finite(v[1], 4),
                    "progress_px": _finite(v[10]),
                    "halted": bool(flags[i][3]),
                    "saturated": bool(flags[i][0]),
                }
            )
        state = {"type": "state", "seq": seq, "t_s": round(out.t_s, 4), "robots": robots}
        if self.player is not None:
            state["playback"] = self.player.playback()
        return state

    def push_events(self, events: Sequence[dict[str, Any]]) -> None:
        """Events from elsewhere than a step's output (a recording's), as ``events`` messages'
        entries (``t_s``, ``robot``, ``kind``, ``reason``): sent with the next packet."""
        self._events.extend(events)

    def set_history(self, message: dict[str, Any]) -> None:
        """What the page should show up to now after a jump in time (a recording's seek): a
        ``history`` message (every robot's ``trail`` and ``errors``, the ``events``), sent to
        every browser with the next packet, and to browsers that connect later."""
        self._history = {**message, "type": "history"}
        self._history_version += 1

    def history_message(self) -> dict[str, Any] | None:
        """The last :meth:`set_history` message (None: none)."""
        return self._history

    def paths_message(self) -> dict[str, Any]:
        """Every robot's active path and waypoints (``paths``)."""
        return {
            "type": "paths",
            "version": self._paths_version,
            "robots": [
                {"id": _name(n), "path_px": r.path, "waypoints_px": r.waypoints}
                for n, r in zip(self.scene.robots, self._robots, strict=True)
            ],
        }

    def show_path(self, robot: RobotId, task: Task | None) -> None:
        """Show ``robot``'s path (a task it was given elsewhere: its config, a recording); a task
        that is not a path clears it. Thread-safe enough: the page gets it with the next packet."""
        r = self._robots[self._index[robot]]
        if isinstance(task, PathTask):
            r.task = task
            r.path = _sample(task.path)
            r.waypoints = _round(task.path.waypoints_px)
        else:
            r.task, r.path, r.waypoints = None, None, None
        self._paths_version += 1

    # ------------------------------------------------------------------ the browser's side
    def robot(self, name: str | int) -> RobotId:
        """The robot called ``name`` (``unknown_robot`` MessageError otherwise)."""
        if name in self._index:
            return name
        if str(name) in self._names:
            return self._names[str(name)]
        known = ", ".join(str(r) for r in self.scene.robots[:20])
        raise MessageError(
            "unknown_robot", f"robot: unknown robot {str(name)[:60]!r}; have {known}"
        )

    def task(self, robot: RobotId) -> PathTask | None:
        """The last path task the console gave ``robot`` (None: none yet)."""
        return self._robots[self._index[robot]].task

    def position(self, robot: RobotId) -> FloatArray:
        """The robot's newest estimated position [px] (NaN before the first step)."""
        last = self.trace[-1] if self.trace else None
        if last is None:
            return np.full(2, np.nan)
        return np.asarray(last.values[last.index(robot), 2:4], dtype=np.float64)

    def command(self, cmd: Command) -> dict[str, Any] | None:
        """Apply one validated command; returns the reply (None for an ``ack``).

        Raises
        ------
        MessageError
            The command cannot be applied (``read_only``, ``unknown_robot``, ``infeasible``); it
            changed nothing.
        """
        if isinstance(cmd, Ack):
            return None
        op = self.operator
        ref = cmd.id
        try:
            if isinstance(cmd, Preview):
                robot = self.robot(cmd.robot)
                task = self._plan(robot, cmd.waypoints_px)
                return {
                    "type": "preview",
                    "ref": ref,
                    "robot": _name(robot),
                    "ok": True,
                    "path_px": _sample(task.path),
                    "length_px": round(float(task.path.length_px), 2),
                }
            if isinstance(cmd, Seek | Play):
                if self.player is None:
                    raise MessageError("bad_message", f"{cmd.type}: only a recording plays")
                if isinstance(cmd, Seek):
                    self.player.seek(float(cmd.t_s))
                else:
                    self.player.play(cmd.playing, None if cmd.speed is None else float(cmd.speed))
                return {"type": "ok", "ref": ref, "command": cmd.type}
            if op is None:
                raise MessageError("read_only", f"{cmd.type}: {self.read_only_reason}")
            last_t = self.trace[-1].t_s if self.trace else math.nan
            if isinstance(cmd, SetPath):
                robot = self.robot(cmd.robot)
                task = self._plan(robot, cmd.waypoints_px)
                op.set_task(robot, task, start=cmd.start)
                r = self._robots[self._index[robot]]
                r.task = task
                r.path = _sample(task.path)
                r.waypoints = _round(task.path.waypoints_px)
                self._paths_version += 1
            elif isinstance(cmd, Go):
                op.go(None if cmd.robot is None else self.robot(cmd.robot))
            elif isinstance(cmd, Pause):
                op.pause(None if cmd.robot is None else self.robot(cmd.robot))
            elif isinstance(cmd, Stop):
                op.stop(self.robot(cmd.robot), "stopped from the console")
            elif isinstance(cmd, EmergencyStop):
                op.emergency_stop("emergency stop from the console")
            elif isinstance(cmd, Reset):
                op.reset(None if cmd.robot is None else self.robot(cmd.robot))
            self.commands.append((time.time(), last_t, cmd.type))
            # t_s: the loop time of the last step before the command (it applies from the next)
            return {"type": "ok", "ref": ref, "command": cmd.type, "t_s": _finite(last_t, 6)}
        except MessageError as exc:
            exc.ref = ref
            raise

    def _plan(self, robot: RobotId, waypoints: Sequence[tuple[float, float]]) -> PathTask:
        if self.planner is None:
            raise MessageError("read_only", "path: this console cannot plan paths")
        start = self.position(robot)
        if not np.all(np.isfinite(start)):
            raise MessageError("infeasible", f"robot {robot!r} has not been seen yet")
        try:
            return self.planner.plan(robot, start.tolist(), [list(p) for p in waypoints])
        except ConfigError as exc:
            raise MessageError("infeasible", str(exc)) from None


def _sample(path: QuadraticPath, n: int = 240) -> list[list[float]]:
    """Points along ``path`` for the page [px]."""
    return _round(path.point(np.linspace(0.0, path.s_max, n)))  # type: ignore[no-any-return]


def _event(e: SupervisorEvent) -> dict[str, Any]:
    return {
        "t_s": round(e.t_s, 4),
        "robot": None if e.robot is None else _name(e.robot),
        "kind": e.kind,
        "reason": e.reason,
    }
