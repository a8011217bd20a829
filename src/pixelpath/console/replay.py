"""A recording in the console: ``pixelpath replay REC.mcap --console``.

:func:`load_view` reads what a recording of ``pixelpath run`` holds for the page: every step's
output (the loop's packed values, states and flags, as :class:`~pixelpath.records.LoopOutput`), the
recorded camera images (``/camera/image``: the JPEG bytes as recorded, sent to the page as they
are), the supervisor's events (``/pixelpath/event``) and, when the recording has the channel, the
operator's calls (``/pixelpath/operator``: shown as events, and a ``set_task``'s path drawn from
its step on). The robots' paths start as the recorded config's tasks.

:class:`ReplayConsole` serves it read-only: a :class:`~pixelpath.console.hub.ConsoleHub` without an
operator (every task and Go/Pause/Stop command gets a ``read_only`` error with the reason) and with
a player: ``seek`` and ``play`` messages move through the recorded steps at the recorded rate
(times ``speed``). Nothing is re-run: the page shows what the run did, step by step, with the
camera image of the newest recorded frame at or before the step. :meth:`ReplayConsole.run` is
the player's thread; after a seek the page gets a ``history`` message (each robot's trail and
error over the time before, and the events so far), so that it shows the state at that time.
"""

from __future__ import annotations

import bisect
import importlib
import json
import math
import threading
import time
import tomllib
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from pixelpath.console.hub import ConsoleHub, Scene
from pixelpath.console.server import ConsoleServer
from pixelpath.errors import ConfigError
from pixelpath.records import LoopOutput, RobotId
from pixelpath.runtime.tasks import PathTask, Task

__all__ = ["RecordingView", "ReplayConsole", "compressed_image", "load_view"]

#: History a seek sends: trails over this much loop time before the step, errors over the plot's.
TRAIL_S, PLOT_S = 60.0, 30.0

#: Paused, the step shown is sent again this often [s].
REFRESH_S = 0.25

_FLAGS = ("saturated", "probing", "clamped", "halted")


@dataclass(frozen=True, slots=True)
class RecordingView:
    """What the console shows of a recording.

    Attributes
    ----------
    path : str
    robots : tuple
        The robots, in the loop's order.
    image_size_px : (int, int)
    outputs : list of LoopOutput
        One per recorded step, in order (``events`` empty: see :attr:`events`).
    times_s : ndarray, shape (K,)
        The steps' loop times [s].
    frame_times_s : list of float
        The recorded images' loop times [s], increasing.
    frames : list of bytes
        The recorded images (JPEG), in the order of :attr:`frame_times_s`.
    events : list of list of dict
        Per step, the events it had (supervisor events and operator calls), as the page's
        ``events`` entries.
    tasks : dict
        robot -> the recorded config's task (None: none).
    set_tasks : list of (int, robot, Task or None)
        Operator ``set_task`` calls: the step that applied each, the robot, the task (only when
        the recording has ``/pixelpath/operator`` and the task can be rebuilt).
    topics : tuple of str
    """

    path: str
    robots: tuple[RobotId, ...]
    image_size_px: tuple[int, int]
    outputs: list[LoopOutput]
    times_s: np.ndarray
    frame_times_s: list[float]
    frames: list[bytes]
    events: list[list[dict[str, Any]]]
    tasks: dict[str, Task | None]
    set_tasks: list[tuple[int, RobotId, Task | None]]
    topics: tuple[str, ...]

    @property
    def rate_hz(self) -> float:
        """The recorded camera rate (from the median step) [Hz]."""
        t = self.times_s
        dt = float(np.median(np.diff(t))) if len(t) > 1 else math.nan
        return 1.0 / dt if math.isfinite(dt) and dt > 0 else 30.0

    def step_at(self, t_s: float) -> int:
        """The last step at or before ``t_s`` (the first one before the recording starts)."""
        k = int(np.searchsorted(self.times_s, t_s + 1e-9, side="right")) - 1
        return min(max(k, 0), len(self.outputs) - 1)

    def frame_at(self, k: int) -> bytes | None:
        """The newest recorded image at or before step ``k`` (None: none yet)."""
        i = bisect.bisect_right(self.frame_times_s, float(self.times_s[k]) + 1e-6) - 1
        return self.frames[i] if i >= 0 else None

    def frame_time_at(self, k: int) -> float | None:
        i = bisect.bisect_right(self.frame_times_s, float(self.times_s[k]) + 1e-6) - 1
        return self.frame_times_s[i] if i >= 0 else None


def compressed_image(data: bytes) -> tuple[float, bytes]:
    """``foxglove.CompressedImage`` protobuf bytes → (timestamp [s], image bytes).

    The fields read: ``timestamp`` (1: ``sec`` 1, ``nsec`` 2) and ``data`` (2); the others are
    skipped. A malformed message raises :class:`ConfigError`.

    >>> compressed_image(bytes([0x0A, 0x04, 0x08, 0x02, 0x10, 0x05, 0x12, 0x02, 0xFF, 0xD8]))
    (2.000000005, b'\\xff\\xd8')
    """
    fields = _protobuf(data)
    head = fields.get(1, b"")
    stamp = _protobuf(head) if isinstance(head, bytes) else {}
    sec, nsec = stamp.get(1, 0), stamp.get(2, 0)
    image = fields.get(2, b"")
    if not isinstance(sec, int) or not isinstance(nsec, int) or not isinstance(image, bytes):
        raise ConfigError("/camera/image: not a foxglove.CompressedImage")
    return sec + nsec * 1e-9, image


def _protobuf(data: bytes) -> dict[int, int | bytes]:
    """The last value of each field of one protobuf message (varints and length-delimited)."""
    out: dict[int, int | bytes] = {}
    i, n = 0, len(data)

    def varint() -> int:
        nonlocal i
        shift = value = 0
        while True:
            if i >= n or shift > 63:
                raise ConfigError("/camera/image: a truncated protobuf message")
            b = data[i]
            i += 1
            value |= (b & 0x7F) << shift
            shift += 7
            if not b & 0x80:
                return value

    while i < n:
        key = varint()
        field, wire = key >> 3, key & 7
        if wire == 0:
            out[field] = varint()
        elif wire == 2:
            size = varint()
            if i + size > n:
                raise ConfigError("/camera/image: a truncated protobuf message")
            out[field] = data[i : i + size]
            i += size
        elif wire == 1:
            i += 8
        elif wire == 5:
            i += 4
        else:
            raise ConfigError(f"/camera/image: protobuf wire type {wire} is not supported")
    return out


def _robot(r: Any) -> RobotId:
    return r if isinstance(r, int) else str(r)


def _event_entry(doc: dict[str, Any]) -> dict[str, Any]:
    robot = doc.get("robot")
    return {
        "t_s": round(_num(doc.get("t_s")), 4),
        "robot": None if robot is None else _robot(robot),
        "kind": str(doc.get("kind", "")),
        "reason": str(doc.get("reason", "")),
    }


def _num(x: Any) -> float:
    try:
        return float(x)
    except (TypeError, ValueError):
        return math.nan


def _operator_entry(doc: dict[str, Any]) -> dict[str, Any]:
    robot = doc.get("robot")
    reason = str(doc.get("reason") or "")
    return {
        "t_s": round(_num(doc.get("t_s")), 4),
        "robot": None if robot is None else _robot(robot),
        "kind": f"operator: {doc.get('call', '?')}",
        "reason": reason,
    }


def _operator_task(doc: dict[str, Any]) -> Task | None:
    """The task of a recorded ``set_task`` call, if this pixelpath can rebuild it (else None)."""
    try:  # recordings of format 2 (the operator channel); older pixelpath: events only
        op: Any = importlib.import_module("pixelpath.record.operator")
    except ImportError:
        return None
    try:
        task: Task | None = op.decode_task(doc.get("task"))
    except Exception:  # an unknown task encoding: shown as an event only
        return None
    return task


def load_view(path: str | Path) -> RecordingView:
    """Read a recording of ``pixelpath run`` for the console.

    Raises
    ------
    ConfigError
        Not a readable recording, or one without steps.
    """
    from pixelpath.live.build import live_tasks
    from pixelpath.live.config import parse_live_config
    from pixelpath.record.mcap import decode_floats
    from pixelpath.record.replay import read_recording

    recording = read_recording(path)
    if not recording.outputs:
        raise ConfigError(f"{path}: the recording has no loop steps")
    size_doc = recording.config.get("image_size_px")
    if size_doc is None:
        raise ConfigError("recording: image_size_px is missing from /pixelpath/config")
    size = (int(size_doc[0]), int(size_doc[1]))
    robots = tuple(_robot(r["robot"]) for r in recording.outputs[0]["robots"])
    outputs: list[LoopOutput] = []
    for doc in recording.outputs:
        rows = doc["robots"]
        values = decode_floats(doc["values_f64"], (len(rows), 11))
        flags = np.array([[bool(r.get(f, False)) for f in _FLAGS] for r in rows], dtype=bool)
        state = tuple(str(r["state"]) for r in rows)
        outputs.append(LoopOutput(_num(doc["t_s"]), robots, state, values, flags))  # type: ignore[arg-type]
    times = np.array([o.t_s for o in outputs])
    events: list[list[dict[str, Any]]] = [[] for _ in outputs]
    for e in recording.events:
        k = int(np.searchsorted(times, _num(e.get("t_s")) - 1e-9, side="left"))
        events[min(k, len(outputs) - 1)].append(_event_entry(e))
    index = {int(o["k"]): i for i, o in enumerate(recording.outputs)}
    logged: list[tuple[int, int]] = []  # (log time [ns], step index) of each output
    images: list[tuple[int, bytes]] = []  # (log time [ns], JPEG)
    operator: list[dict[str, Any]] = []
    _read_extra(Path(path), index, logged, images, operator)
    # an image belongs to the step whose output was written last before it (the recorder writes
    # a step's output, then its image): exact, unlike the image's own timestamp (whole
    # nanoseconds, negative loop times clamped to 0)
    logged.sort()
    log_ns = [t for t, _ in logged]
    frame_times: list[float] = []
    frames: list[bytes] = []
    for t_ns, jpeg in sorted(images, key=lambda x: x[0]):
        j = bisect.bisect_right(log_ns, t_ns) - 1
        if j >= 0:
            frame_times.append(float(times[logged[j][1]]))
            frames.append(jpeg)
    set_tasks: list[tuple[int, RobotId, Task | None]] = []
    for doc in operator:
        found = index.get(int(doc.get("k", -1)))
        if found is None:
            continue
        k = found
        events[k].append(_operator_entry(doc))
        if doc.get("call") == "set_task" and doc.get("robot") is not None:
            set_tasks.append((k, _robot(doc["robot"]), _operator_task(doc)))
    tasks: dict[str, Task | None] = {}
    try:
        config = parse_live_config(
            tomllib.loads(recording.config["config_toml"]), "recorded config"
        )
        tasks = live_tasks(config, size)
    except (ConfigError, KeyError, tomllib.TOMLDecodeError):
        pass  # the paths are not shown; everything else is
    return RecordingView(
        str(path),
        robots,
        size,
        outputs,
        times,
        frame_times,
        frames,
        events,
        tasks,
        set_tasks,
        tuple(recording.topics),
    )


def _read_extra(
    path: Path,
    index: dict[int, int],
    logged: list[tuple[int, int]],
    images: list[tuple[int, bytes]],
    operator: list[dict[str, Any]],
) -> None:
    """What :func:`~pixelpath.record.replay.read_recording` leaves in the file: the outputs' log
    times, the images, the operator calls."""
    from mcap.reader import make_reader

    topics = ["/pixelpath/output", "/camera/image", "/pixelpath/operator"]
    with path.open("rb") as f:
        reader = make_reader(f)
        for _, channel, message in reader.iter_messages(topics=topics, log_time_order=False):
            if channel.topic == "/camera/image":
                images.append((message.log_time, compressed_image(message.data)[1]))
                continue
            doc = json.loads(message.data)
            if not isinstance(doc, dict):
                continue
            if channel.topic == "/pixelpath/output":
                i = index.get(int(doc.get("k", -1)))
                if i is not None:
                    logged.append((message.log_time, i))
            else:
                operator.append(doc)


class ReplayConsole:
    """A recording in the console, read-only, with a time slider (see the module's description).

    Parameters
    ----------
    view : RecordingView
        :func:`load_view`'s.
    host, port, token, allow_origins : as for :class:`~pixelpath.console.server.ConsoleServer`
    speed : float
        Playback: recorded seconds per wall second.
    playing : bool
        Start playing (else paused at the first step).
    """

    def __init__(
        self,
        view: RecordingView,
        *,
        host: str = "127.0.0.1",
        port: int = 8780,
        token: str | None = None,
        allow_origins: Sequence[str] = (),
        speed: float = 1.0,
        playing: bool = False,
    ) -> None:
        if not (math.isfinite(speed) and 0.0 < speed <= 100.0):
            raise ConfigError(f"--speed: must be in (0, 100], got {speed:g}")
        self.view = view
        w, h = view.image_size_px
        scene = Scene(
            w, h, view.rate_hz, view.robots, title=f"{Path(view.path).name} (replay)", replay=True
        )
        self.hub = ConsoleHub(
            scene,
            player=self,
            read_only_reason="this console replays a recording: it only watches",
            trace_steps=16,
        )
        self.server = ConsoleServer(
            self.hub, host=host, port=port, token=token, allow_origins=allow_origins
        )
        self._lock = threading.Lock()
        self._wake = threading.Event()
        self._closed = threading.Event()
        self._speed = float(speed)
        self._playing = bool(playing)
        self._t = float(view.times_s[0])  # the playback time (recorded loop time) [s]
        self._wall = time.monotonic()  # when _t was last advanced
        self._seek_to: float | None = float(view.times_s[0])
        self._shown = -1
        self._paths: dict[RobotId, Task | None] = {}
        #: Steps shown (seeks and playback).
        self.steps_shown = 0

    @property
    def url(self) -> str:
        return self.server.url

    # ------------------------------------------------------------------ the player (hub's side)
    def seek(self, t_s: float) -> None:
        with self._lock:
            # to the step shown: the last at or before t_s
            self._t = float(self.view.times_s[self.view.step_at(t_s)])
            self._wall = time.monotonic()
            self._seek_to = self._t
        self._wake.set()

    def play(self, playing: bool, speed: float | None = None) -> None:
        with self._lock:
            self._advance()
            if speed is not None:
                self._speed = float(speed)
            if playing and self._t >= float(self.view.times_s[-1]):
                self._t = float(self.view.times_s[0])  # play again from the start
                self._seek_to = self._t
            self._playing = bool(playing)
        self._wake.set()

    def playback(self) -> dict[str, Any]:
        with self._lock:
            t = self._t
            playing, speed = self._playing, self._speed
        return {
            "t_s": round(t, 4),
            "t0_s": round(float(self.view.times_s[0]), 4),
            "t1_s": round(float(self.view.times_s[-1]), 4),
            "playing": playing,
            "speed": speed,
            "steps": len(self.view.outputs),
        }

    def _advance(self) -> None:
        now = time.monotonic()
        if self._playing:
            self._t += (now - self._wall) * self._speed
            end = float(self.view.times_s[-1])
            if self._t >= end:
                self._t, self._playing = end, False
        self._wall = now

    # ------------------------------------------------------------------ the player's thread
    def start(self) -> None:
        self.server.start()

    def run(self) -> None:
        """Play until :meth:`close` (blocking): show each step when its time comes."""
        period = 1.0 / self.view.rate_hz
        while not self._closed.is_set():
            with self._lock:
                self._advance()
                seek, self._seek_to = self._seek_to, None
                k = self.view.step_at(self._t)
                playing = self._playing
                wait = period / self._speed if playing else REFRESH_S
            if seek is not None:
                self._jump(k)
            elif k != self._shown:
                self._forward(k)
            elif not playing:
                # paused: the same step again (a browser that had frames in flight when it was
                # first shown gets its image now)
                self._show(k)
            self._wake.wait(wait)
            self._wake.clear()

    def _forward(self, k: int) -> None:
        """Playing on: the events of the steps passed, then step ``k``."""
        passed = [e for j in range(self._shown + 1, k + 1) for e in self.view.events[j]]
        if passed:
            self.hub.push_events(passed)
        self._show(k)

    def _jump(self, k: int) -> None:
        """A seek: the history up to step ``k``, then the step."""
        v = self.view
        t = float(v.times_s[k])
        lo = int(np.searchsorted(v.times_s, t - TRAIL_S, side="left"))
        robots = []
        for i, name in enumerate(v.robots):
            pts = np.array([o.values[i, 2:4] for o in v.outputs[lo : k + 1]])
            ref = np.array([o.values[i, 6:8] for o in v.outputs[lo : k + 1]])
            ts = v.times_s[lo : k + 1]
            ok = np.isfinite(pts).all(axis=1)
            trail = [
                [round(float(a), 4), round(float(b), 2), round(float(c), 2)]
                for a, (b, c) in zip(ts[ok], pts[ok], strict=True)
            ]
            err_ok = ok & np.isfinite(ref).all(axis=1) & (ts >= t - PLOT_S)
            err = np.hypot(*(pts[err_ok] - ref[err_ok]).T) if err_ok.any() else np.zeros(0)
            errors = [
                [round(float(a), 4), round(float(b), 3)]
                for a, b in zip(ts[err_ok], err, strict=True)
            ]
            robots.append({"id": name, "trail": trail, "errors": errors})
        events = [e for j in range(k + 1) for e in v.events[j]][-100:]
        self.hub.set_history({"t_s": round(t, 4), "robots": robots, "events": events})
        self._show(k)

    def _show(self, k: int) -> None:
        v = self.view
        self._paths_at(k)
        self.hub.on_step(v.outputs[k], v.frame_at(k))
        self._shown = k
        self.steps_shown += 1

    def _paths_at(self, k: int) -> None:
        """Each robot's path at step ``k``: its last recorded ``set_task`` by then, else the
        config's task."""
        for name in self.view.robots:
            task = self.view.tasks.get(str(name))
            for j, robot, t in self.view.set_tasks:
                if j <= k and robot == name:
                    task = t
            if name not in self._paths or self._paths[name] is not task:
                self._paths[name] = task
                self.hub.show_path(name, task if isinstance(task, PathTask) else None)

    def close(self) -> None:
        """End :meth:`run` and stop the server."""
        self._closed.set()
        self._wake.set()
        self.server.close()

    def __enter__(self) -> ReplayConsole:
        self.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
