"""The link of one robot: where its commands go, and whether that still works.

A :class:`Link` is deliberately small — ``send(command)``, ``healthy()``, ``close()`` and, for the
links that have somewhere to put it, ``publish_state(status)`` — so that a DDS writer, a Zenoh
publisher, a serial port and a test double are interchangeable behind
:class:`~pixelpath.links.actuator.LinkActuator`, which does the timing (keep-alive, staleness, the
repeated stop) for all of them.
"""

from __future__ import annotations

import math
import sys
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Protocol, TextIO, runtime_checkable

from pixelpath.records import Command, RobotState

__all__ = [
    "FakeLink",
    "Link",
    "LogLink",
    "NullLink",
    "RobotStatus",
    "SentCommand",
    "SubscriberWatch",
    "scalar_command",
]


@dataclass(frozen=True, slots=True)
class RobotStatus:
    """A robot's state as the loop sees it, for the links that publish it (``docs/live.md``).

    Attributes
    ----------
    t_s : float
        Loop time [s].
    position_px : (float, float)
        Estimated image position [px]; NaN when the loop has no estimate.
    heading_img_rad : float
        Direction of the estimated image velocity, ``atan2(v_dot, u_dot)`` [rad]; NaN when the
        robot is (almost) still.
    state : RobotState
        The loop's state of the robot (``running``, ``lost``, ...).
    speed_mps, turn_radps : float
        The command of this step.
    """

    t_s: float
    position_px: tuple[float, float]
    heading_img_rad: float
    state: RobotState
    speed_mps: float
    turn_radps: float


@runtime_checkable
class Link(Protocol):
    """One robot's command channel."""

    def send(self, command: Command) -> None:
        """Send one command (scalar ``speed_mps`` [m/s], ``turn_radps`` [rad/s]); may raise
        :class:`~pixelpath.errors.TransportError` (or ``OSError``) when the channel is broken."""
        ...

    def healthy(self) -> tuple[bool, str]:
        """``(True, "")``, or ``(False, reason)`` once the channel is known to be broken."""
        ...

    def publish_state(self, status: RobotStatus) -> None:
        """Publish the robot's state where the link has a place for it (else nothing)."""
        ...

    def close(self) -> None:
        """Release the channel (idempotent)."""
        ...


def scalar_command(speed_mps: float, turn_radps: float) -> Command:
    """A one-robot :class:`~pixelpath.records.Command` of plain floats.

    >>> c = scalar_command(0.2, -0.5)
    >>> float(c.speed_mps), float(c.turn_radps)
    (0.2, -0.5)
    """
    return Command(float(speed_mps), float(turn_radps))  # type: ignore[arg-type]


@dataclass(frozen=True, slots=True)
class SentCommand:
    """What a :class:`FakeLink` received: the monotonic time and the two values."""

    t_s: float
    speed_mps: float
    turn_radps: float


class NullLink:
    """``kind = "none"``: commands go nowhere; always healthy."""

    def send(self, command: Command) -> None:
        pass

    def healthy(self) -> tuple[bool, str]:
        return True, ""

    def publish_state(self, status: RobotStatus) -> None:
        pass

    def close(self) -> None:
        pass


class LogLink:
    """``kind = "log"``: every command is a line ``<name> v=<m/s> w=<rad/s>`` on ``stream``.

    Only changes are written (and the first command), so a 20 Hz keep-alive does not flood the log.
    """

    def __init__(self, name: str, stream: TextIO | None = None) -> None:
        self.name = name
        self._stream = stream if stream is not None else sys.stderr
        self._last: tuple[float, float] | None = None

    def send(self, command: Command) -> None:
        value = (float(command.speed_mps), float(command.turn_radps))
        if value != self._last:
            self._last = value
            print(f"{self.name} v={value[0]:.4f} w={value[1]:.4f}", file=self._stream, flush=True)

    def healthy(self) -> tuple[bool, str]:
        return True, ""

    def publish_state(self, status: RobotStatus) -> None:
        pass

    def close(self) -> None:
        pass


class FakeLink:
    """A link for tests: records every command with its time; can be made to fail.

    Parameters
    ----------
    clock : callable, optional
        Time source of the records (default ``time.monotonic``).

    Examples
    --------
    >>> link = FakeLink()
    >>> link.send(scalar_command(0.1, 0.0))
    >>> [(c.speed_mps, c.turn_radps) for c in link.sent]
    [(0.1, 0.0)]
    >>> link.fail("cable pulled")
    >>> link.healthy()
    (False, 'cable pulled')
    """

    def __init__(self, clock: Callable[[], float] = time.monotonic) -> None:
        self._clock = clock
        self._lock = threading.Lock()
        self._sent: list[SentCommand] = []
        self._states: list[RobotStatus] = []
        self._failure: str | None = None
        self._raise = False
        self.closed = False

    @property
    def sent(self) -> list[SentCommand]:
        """A copy of everything sent so far."""
        with self._lock:
            return list(self._sent)

    @property
    def states(self) -> list[RobotStatus]:
        with self._lock:
            return list(self._states)

    def fail(self, reason: str, *, raise_on_send: bool = False) -> None:
        """From now on the link is unhealthy (and ``send`` raises ``OSError`` if asked)."""
        self._failure = reason
        self._raise = raise_on_send

    def send(self, command: Command) -> None:
        if self._raise:
            raise OSError(self._failure or "fake link failure")
        v, w = float(command.speed_mps), float(command.turn_radps)
        if not (math.isfinite(v) and math.isfinite(w)):
            raise ValueError(f"fake link: non-finite command ({v}, {w})")
        with self._lock:
            self._sent.append(SentCommand(self._clock(), v, w))

    def healthy(self) -> tuple[bool, str]:
        return (False, self._failure) if self._failure is not None else (True, "")

    def publish_state(self, status: RobotStatus) -> None:
        with self._lock:
            self._states.append(status)

    def close(self) -> None:
        self.closed = True


class SubscriberWatch:
    """Turns "is a subscriber matched now?" into a failure once the robot went away.

    Nothing is wrong before the first subscriber matched (the robot may start later); after that,
    no subscriber for longer than ``grace_s`` is a failure (``require_subscriber``).

    Examples
    --------
    >>> watch = SubscriberWatch(0.5, "rt/cmd_vel")
    >>> watch.check(False, 0.0), watch.check(True, 1.0), watch.check(False, 1.2)
    (None, None, None)
    >>> watch.check(False, 1.8)
    'rt/cmd_vel: no subscriber for 0.60 s (the robot went away)'
    """

    def __init__(self, grace_s: float, what: str) -> None:
        self.grace_s = grace_s
        self.what = what
        self._seen = False
        self._lost_s: float | None = None

    def check(self, matched: bool, now_s: float) -> str | None:
        if matched:
            self._seen, self._lost_s = True, None
            return None
        if not self._seen:
            return None
        if self._lost_s is None:
            self._lost_s = now_s
        gone = now_s - self._lost_s
        if gone > self.grace_s:
            return f"{self.what}: no subscriber for {gone:.2f} s (the robot went away)"
        return None
