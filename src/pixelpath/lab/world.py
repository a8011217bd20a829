"""The lab's simulated robots: unicycles that integrate the commands they hear, and stop on silence.

Each robot keeps the last command it received and when; :meth:`LabWorld.step` integrates every
robot exactly over the step (:func:`pixelpath.sim.dynamics.step_unicycle`, as the simulator does),
except that a robot that has heard nothing for ``timeout_s`` holds zero, as a real robot's own
command timeout would (diff_drive_controller's ``cmd_vel_timeout``, the Arduino sketch's). Commands
arrive from the listeners' threads; a lock keeps a step and a command apart.
"""

from __future__ import annotations

import math
import threading
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np

from pixelpath._types import FloatArray
from pixelpath.errors import ConfigError
from pixelpath.sim.dynamics import step_unicycle

__all__ = ["LabRobotState", "LabWorld"]


@dataclass(frozen=True, slots=True)
class LabRobotState:
    """One robot at one instant (what the truth log records).

    Attributes
    ----------
    name : str
    pose : (x_m, y_m, heading_rad)
        True pose in the ground frame.
    speed_mps, turn_radps : float
        The command being applied (zero after a timeout).
    heard_s : float
        Monotonic time of the last command received (``-inf`` before the first).
    timed_out : bool
        The robot-side timeout holds it at zero.
    received : int
        Commands received so far.
    """

    name: str
    pose: tuple[float, float, float]
    speed_mps: float
    turn_radps: float
    heard_s: float
    timed_out: bool
    received: int


class LabWorld:
    """Simulated unicycle robots driven by received commands.

    Parameters
    ----------
    names : sequence of str
    start_poses : array_like, shape (R, 3)
        ``[x_m, y_m, heading_rad]`` of each robot.
    timeout_s : float
        A robot that hears nothing for this long stops [s].
    clock : callable
        Monotonic time [s].
    on_command : callable, optional
        ``on_command(t_s, name, speed_mps, turn_radps)`` for every command accepted (the lab's
        command log).

    Examples
    --------
    >>> t = [0.0]
    >>> world = LabWorld(["ada"], [[0.0, 0.0, 0.0]], timeout_s=0.5, clock=lambda: t[0])
    >>> world.command("ada", 0.2, 0.0)
    >>> t[0] = 1.0; world.step(1.0)  # heard 1 s ago: timed out, holds still
    >>> world.state("ada").pose, world.state("ada").timed_out
    ((0.0, 0.0, 0.0), True)
    >>> world.command("ada", 0.2, 0.0); t[0] = 1.25; world.step(0.25)
    >>> round(world.state("ada").pose[0], 6)
    0.05
    """

    def __init__(
        self,
        names: Sequence[str],
        start_poses: FloatArray | Sequence[Sequence[float]],
        *,
        timeout_s: float = 0.5,
        clock: Callable[[], float] = time.monotonic,
        on_command: Callable[[float, str, float, float], None] | None = None,
    ) -> None:
        poses = np.array(start_poses, dtype=np.float64).reshape(-1, 3)
        if poses.shape[0] != len(names):
            raise ConfigError(f"lab: {len(names)} robots but {poses.shape[0]} start poses")
        if not (math.isfinite(timeout_s) and timeout_s > 0.0):
            raise ConfigError(f"lab.robot_timeout_s: must be > 0, got {timeout_s!r}")
        self.names = tuple(names)
        self.timeout_s = float(timeout_s)
        self._index = {n: i for i, n in enumerate(self.names)}
        self._clock = clock
        self._on_command = on_command
        self._lock = threading.Lock()
        self._pose = poses
        n = len(self.names)
        self._cmd = np.zeros((n, 2))
        self._heard = np.full(n, -math.inf)
        self._received = np.zeros(n, dtype=np.int64)
        self._timed_out = np.ones(n, dtype=bool)
        self.timeouts = 0  # times a moving robot was stopped by its own timeout
        #: While true every command is dropped on arrival, as if the links were cut (kill tests).
        self.deaf = False
        self.dropped = 0

    def command(self, name: str, speed_mps: float, turn_radps: float) -> None:
        """A command arrived for ``name`` (from any thread); non-finite values count as zero."""
        i = self._index[name]
        v, w = float(speed_mps), float(turn_radps)
        if not (math.isfinite(v) and math.isfinite(w)):
            v, w = 0.0, 0.0
        with self._lock:
            if self.deaf:
                self.dropped += 1
                return
            now = self._clock()
            self._cmd[i] = (v, w)
            self._heard[i] = now
            self._received[i] += 1
        if self._on_command is not None:
            self._on_command(now, name, v, w)

    def heartbeat(self, name: str) -> None:
        """A keep-alive without a command (the serial ``H`` line): refreshes the timeout."""
        i = self._index[name]
        with self._lock:
            if self.deaf:
                self.dropped += 1
                return
            self._heard[i] = self._clock()

    def step(self, dt_s: float) -> None:
        """Integrate every robot over ``dt_s`` with its command (zero once it timed out)."""
        now = self._clock()
        with self._lock:
            silent = now - self._heard > self.timeout_s
            moving = np.any(self._cmd != 0.0, axis=1)
            self.timeouts += int(np.count_nonzero(silent & ~self._timed_out & moving))
            self._timed_out = silent
            cmd = np.where(silent[:, None], 0.0, self._cmd)
            self._pose = step_unicycle(self._pose, cmd[:, 0], cmd[:, 1], dt_s)

    def poses(self) -> FloatArray:
        """Every robot's true pose, shape (R, 3) (a copy)."""
        with self._lock:
            return self._pose.copy()

    def state(self, name: str) -> LabRobotState:
        return self.states()[self._index[name]]

    def states(self) -> list[LabRobotState]:
        """Every robot's state, in order."""
        with self._lock:
            pose, cmd, heard = self._pose.copy(), self._cmd.copy(), self._heard.copy()
            out, received = self._timed_out.copy(), self._received.copy()
        return [
            LabRobotState(
                n,
                (float(pose[i, 0]), float(pose[i, 1]), float(pose[i, 2])),
                0.0 if out[i] else float(cmd[i, 0]),
                0.0 if out[i] else float(cmd[i, 1]),
                float(heard[i]),
                bool(out[i]),
                int(received[i]),
            )
            for i, n in enumerate(self.names)
        ]
