"""The controller of a camera network: the frames of several camera nodes, merged into the loop's
steps, with a liveness watchdog per camera.

The camera nodes (:mod:`pixelpath.live.camera_node`) publish one sample per frame on the camera
bus (:mod:`pixelpath.links.camera_bus`). On the controller:

* :class:`NetworkFeed` keeps, per camera, the frames not yet used (the two newest) with their
  capture times on the controller's clock, and the camera's
  liveness: a camera that has sent nothing for ``camera_timeout_s`` is **lost** (said once on
  stderr), and is **back** with its next frame;
* :class:`NetworkClock` (the loop's clock port) ticks when frames arrive: after the first new frame
  of any camera it waits, at most ``gather_s``, until every live camera has a frame of that
  instant, then ticks once with them — the frames captured within ``instant_s`` (half a period) of
  the oldest — so a step holds the frames of one instant, merged by capture time, and a lost camera
  does not delay the steps. A frame of an instant that was already stepped without it (it came
  more than ``gather_s`` late) is dropped, never used as the measurement of a later instant. The
  tick's loop time is the newest capture time of its frames (seconds since the clock started).
  Without any frame for ``deadline_s`` it ticks anyway, frame-less (the supervisor's
  ``frame_timeout_s`` then stops every robot);
* :class:`NetworkSource` (the loop's measurement source port) hands the loop the tick's
  measurements, each tagged with its camera (:attr:`~pixelpath.records.Measurement.camera`): the
  loop's camera network (:mod:`pixelpath.runtime.views`) moves them into each robot's controlling
  image and hands robots between cameras.

A robot seen only by a camera that is lost gets no measurement: the supervisor stops it after
``lost_after_s`` (``lost``), in the step that passes it, and it resumes when the camera is back
(``reacquired``). All of it goes through :func:`pixelpath.runtime.run`; nothing here steps the
loop.
"""

from __future__ import annotations

import math
import sys
import threading
import time
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass, field

import numpy as np

from pixelpath._types import FloatArray
from pixelpath.errors import ConfigError
from pixelpath.links.camera_bus import CameraFrameMessage, ClockOffset
from pixelpath.records import Measurement, RobotId

__all__ = ["CameraLiveness", "NetworkClock", "NetworkFeed", "NetworkSource", "PendingFrame"]


@dataclass(frozen=True, slots=True)
class PendingFrame:
    """A camera's frame waiting for the next step: the message, when it arrived, and its capture
    and sending times on the controller's clock (:func:`time.monotonic`)."""

    message: CameraFrameMessage
    arrival_s: float
    t_capture_s: float
    t_sent_s: float


@dataclass(slots=True)
class CameraLiveness:
    """One camera as the controller sees it."""

    name: str
    alive: bool = False
    last_arrival_s: float = -math.inf
    node: str | None = None
    frames: int = 0
    dropped: int = 0  # frames that waited while two newer ones of the camera came
    late: int = 0  # frames of an instant already stepped (arrived after the step went without them)
    lost: int = 0  # times it was declared lost
    rejoined: int = 0  # times a new node process took over the camera
    offset: ClockOffset = field(default_factory=ClockOffset)
    #: (monotonic time, "lost" | "back") of every change
    changes: list[tuple[float, str]] = field(default_factory=list)


class NetworkFeed:
    """The newest unused frame of every camera, and every camera's liveness.

    Parameters
    ----------
    cameras : sequence of str
        The network's cameras (frames of others are ignored).
    camera_timeout_s : float
        A camera silent for this long is lost [s].
    log : callable, optional
        Where the lost/back lines go (stderr by default; None: nowhere).
    monotonic : callable
        The clock (tests pass a fake one).
    """

    def __init__(
        self,
        cameras: Sequence[str],
        *,
        camera_timeout_s: float,
        log: Callable[[str], None] | None = lambda s: print(s, file=sys.stderr, flush=True),
        monotonic: Callable[[], float] = time.monotonic,
    ) -> None:
        if not (math.isfinite(camera_timeout_s) and camera_timeout_s > 0):
            raise ConfigError(f"network.camera_timeout_s: must be > 0, got {camera_timeout_s!r}")
        self.names = tuple(cameras)
        self.timeout_s = float(camera_timeout_s)
        self.cameras = {n: CameraLiveness(n) for n in self.names}
        self._pending: dict[str, list[PendingFrame]] = {}
        self._last_t = -math.inf  # the newest capture time of the last step
        self._cond = threading.Condition()
        self._log = log
        self._now = monotonic
        self.ignored = 0

    # ------------------------------------------------------------------ the bus's side
    def on_frame(self, msg: CameraFrameMessage, arrival_s: float) -> None:
        """A sample arrived (from the subscriber's thread)."""
        with self._cond:
            cam = self.cameras.get(msg.camera)
            if cam is None:
                self.ignored += 1
                return
            if cam.node != msg.node:
                if cam.node is not None:
                    cam.rejoined += 1
                cam.node = msg.node
                cam.offset.reset()  # a new process: perhaps a new machine's clock
            cam.offset.add(sent_s=msg.t_sent_s, arrival_s=arrival_s)
            queue = self._pending.setdefault(msg.camera, [])
            queue.append(
                PendingFrame(
                    msg,
                    arrival_s,
                    cam.offset.to_local(msg.t_capture_s),
                    cam.offset.to_local(msg.t_sent_s),
                )
            )
            if len(queue) > 2:  # the steps fell behind: keep the two newest
                del queue[0]
                cam.dropped += 1
            cam.frames += 1
            cam.last_arrival_s = arrival_s
            if not cam.alive:
                self._change(cam, True, arrival_s)
            self._cond.notify_all()

    # ------------------------------------------------------------------ the clock's side
    def _change(self, cam: CameraLiveness, alive: bool, t_s: float) -> None:
        cam.alive = alive
        cam.changes.append((t_s, "back" if alive else "lost"))
        if not alive:
            cam.lost += 1
        if self._log is not None:
            if alive:
                first = len(cam.changes) == 1
                self._log(f"pixelpath run: camera {cam.name} {'joined' if first else 'back'}")
            else:
                self._log(
                    f"pixelpath run: camera {cam.name} lost (no frame for {self.timeout_s:g} s)"
                )

    def check_liveness(self) -> None:
        """Declare lost every live camera silent for ``camera_timeout_s``."""
        with self._cond:
            self._check_locked()

    def alive(self) -> tuple[str, ...]:
        with self._cond:
            return tuple(n for n, c in self.cameras.items() if c.alive)

    def take(
        self, timeout_s: float, gather_s: float, instant_s: float
    ) -> list[PendingFrame] | None:
        """The frames of the next step; None when no frame came within ``timeout_s``.

        Waits up to ``timeout_s`` for a first new frame, then up to ``gather_s`` more until every
        live camera has a frame of the same instant: the step's frames are those captured within
        ``instant_s`` of its oldest one (one per camera; newer ones wait for the next step). A
        frame captured within ``instant_s`` after the previous step's newest (its instant was
        stepped without it: it came too late) is dropped and counted in ``late``.
        """
        now = self._now
        deadline = now() + timeout_s
        with self._cond:
            while True:
                self._check_locked()
                self._drop_late_locked(instant_s)
                if self._pending:
                    break
                remaining = deadline - now()
                if remaining <= 0:
                    return None
                self._cond.wait(min(remaining, self.timeout_s))
            first = min(q[0].arrival_s for q in self._pending.values())
            until = max(first + gather_s, now())
            while True:
                self._drop_late_locked(instant_s)
                base = min(q[0].t_capture_s for q in self._pending.values())
                alive = [n for n, c in self.cameras.items() if c.alive]
                if all(
                    n in self._pending and self._pending[n][0].t_capture_s < base + instant_s
                    for n in alive
                ):
                    break
                remaining = until - now()
                if remaining <= 0:
                    break
                self._cond.wait(remaining)
                self._check_locked()
            frames = []
            for name in list(self._pending):
                queue = self._pending[name]
                if queue[0].t_capture_s < base + instant_s:
                    frames.append(queue.pop(0))
                if not queue:
                    del self._pending[name]
            self._last_t = max(p.t_capture_s for p in frames)
            order = {n: k for k, n in enumerate(self.names)}
            return sorted(frames, key=lambda p: (p.t_capture_s, order[p.message.camera]))

    def _drop_late_locked(self, instant_s: float) -> None:
        for name in list(self._pending):
            queue = self._pending[name]
            while queue and queue[0].t_capture_s < self._last_t + instant_s:
                queue.pop(0)
                self.cameras[name].late += 1
            if not queue:
                del self._pending[name]

    def _check_locked(self) -> None:
        now = self._now()
        for cam in self.cameras.values():
            if cam.alive and now - cam.last_arrival_s > self.timeout_s:
                self._change(cam, False, now)

    def wake(self) -> None:
        """Wake a waiting :meth:`take` (to stop)."""
        with self._cond:
            self._cond.notify_all()


class NetworkClock:
    """The loop's clock over a :class:`NetworkFeed` (see the module docstring).

    Attributes
    ----------
    frames : list of PendingFrame, or None
        The frames of the current tick (in capture order); None on a frame-less tick.
    t0_s : float
        The monotonic time that is loop time 0.
    frame_ticks, empty_ticks : int
    """

    def __init__(
        self,
        feed: NetworkFeed,
        *,
        deadline_s: float,
        gather_s: float,
        instant_s: float,
        latency_s: float = 0.0,
        stop: threading.Event | None = None,
        monotonic: Callable[[], float] = time.monotonic,
    ) -> None:
        for name, v in (
            ("deadline_s", deadline_s),
            ("gather_s", gather_s),
            ("instant_s", instant_s),
        ):
            if not (math.isfinite(v) and v > 0.0):
                raise ConfigError(f"clock: {name} must be a finite number > 0, got {v!r}")
        self.feed = feed
        self.deadline_s = float(deadline_s)
        self.gather_s = float(gather_s)
        self.instant_s = float(instant_s)
        self.latency_s = float(latency_s)
        self.stop = stop if stop is not None else threading.Event()
        self._now = monotonic
        self.frames: list[PendingFrame] | None = None
        self.t0_s = math.nan
        self.frame_ticks = 0
        self.empty_ticks = 0

    def ticks(self) -> Iterator[float]:
        """Loop times, strictly increasing, until :attr:`stop` is set."""
        self.t0_s = t0 = self._now()
        last = -math.inf
        while not self.stop.is_set():
            frames = self.feed.take(self.deadline_s, self.gather_s, self.instant_s)
            if self.stop.is_set():
                return
            if frames is None:
                t = self._now() - t0
                self.empty_ticks += 1
            else:
                t = max(p.t_capture_s for p in frames) - t0 + self.latency_s
                self.frame_ticks += 1
            t = max(t, last + 1e-6)
            last = t
            self.frames = frames
            yield t


class NetworkSource:
    """The loop's measurement source over a :class:`NetworkClock`: the tick's frames as
    measurements tagged with their camera; None on a frame-less tick.

    Robots the loop does not know are left out (counted in :attr:`unknown`).
    """

    def __init__(self, clock: NetworkClock, robots: Sequence[RobotId]) -> None:
        self.clock = clock
        self.robots = {str(r): r for r in robots}
        self.unknown = 0
        self.frames = 0
        self.measured = 0

    def read(self, t_s: float, predicted_px: FloatArray) -> list[Measurement] | None:
        frames = self.clock.frames
        if frames is None:
            return None
        t0 = self.clock.t0_s
        out: list[Measurement] = []
        for p in frames:
            msg = p.message
            tc = p.t_capture_s - t0
            for m in msg.measurements:
                robot = self.robots.get(m.robot)
                if robot is None:
                    self.unknown += 1
                    continue
                px = np.array((m.u_px, m.v_px))
                out.append(Measurement(tc, robot, px, m.heading_img_rad, msg.camera))
        self.frames += len(frames)
        self.measured += len(out)
        return out
