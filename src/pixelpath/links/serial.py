"""A line protocol for microcontroller robots over a serial port (``docs/live.md``).

Host to robot, one ASCII line each, ``\\n``-terminated, fields separated by one space, an optional
NMEA-style checksum ``*HH`` (XOR of every byte before the ``*``, two hex digits) that pixelpath
always sends::

    V <seq> <speed_mps> <turn_radps>*HH     velocity command (mode = "velocity")
    W <seq> <left_radps> <right_radps>*HH   wheel speeds (mode = "wheels")
    H <seq>*HH                              heartbeat: keeps the current command alive

``seq`` counts commands modulo 65536. Every ``V``/``W`` line is also a heartbeat: pixelpath sends one
at the link's ``rate_hz`` even when nothing changed, and the robot stops by itself when it has heard
no valid line for its own timeout (the Arduino sketch's ``TIMEOUT_MS``, 500 ms).

Robot to host (all optional)::

    A <seq>          acknowledges the command or heartbeat <seq>
    E <text>         an error the robot reports (the link turns unhealthy)
    # <text>         anything else: ignored (boot banners, debug prints)

With ``require_ack = true`` a command not acknowledged within ``ack_timeout_s`` fails the link.
Wheel speeds of a differential drive: ``left = (v - w b / 2) / r``, ``right = (v + w b / 2) / r``
with wheel base ``b`` and wheel radius ``r``.

Examples
--------
>>> encode_line("V", 7, 0.25, -0.5)
'V 7 0.25 -0.5*5E'
>>> parse_line("V 7 0.25 -0.5*5E")
ProtocolLine(kind='V', seq=7, a=0.25, b=-0.5, text='')
>>> [round(x, 9) for x in wheel_speeds(0.2, 1.0, wheel_base_m=0.16, wheel_radius_m=0.05)]
[2.4, 5.6]
"""

from __future__ import annotations

import contextlib
import math
import threading
import time
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

from pixelpath.errors import ConfigError, TransportError
from pixelpath.links.base import RobotStatus
from pixelpath.records import Command

if TYPE_CHECKING:
    from pixelpath.live.config import SerialLinkConfig

__all__ = [
    "MAX_LINE",
    "ProtocolLine",
    "SerialLink",
    "checksum",
    "encode_line",
    "parse_line",
    "require_pyserial",
    "wheel_speeds",
]

#: Longest line either side sends or accepts [characters, without the newline].
MAX_LINE = 80


def require_pyserial() -> Any:
    """The ``serial`` module (pyserial), or :class:`ConfigError` naming the extra to install."""
    try:
        import serial
    except ImportError:
        raise ConfigError(
            'link.kind = "serial" needs pyserial: pip install "pixelpath[serial]"'
        ) from None
    return serial


def _reason(exc: BaseException) -> str:
    """A short reason for a port that does not open (pyserial nests the OS error in its text)."""
    code = getattr(exc, "errno", None)
    if isinstance(code, int):
        import errno as errnos
        import os

        hint = " (add the user to the 'dialout' group)" if code == errnos.EACCES else ""
        return f"{os.strerror(code)}{hint}"
    text = str(exc)
    if "Inappropriate ioctl" in text:
        return "not a serial device"
    return text


def checksum(body: str) -> str:
    """XOR of the bytes of ``body``, as two upper-case hex digits."""
    x = 0
    for byte in body.encode("ascii"):
        x ^= byte
    return f"{x:02X}"


def _num(x: float) -> str:
    text = f"{x:.6g}"
    return "0" if text in {"-0", "0"} else text


def encode_line(kind: str, seq: int, a: float | None = None, b: float | None = None) -> str:
    """One host line (without the newline): ``V``/``W`` with two numbers, ``H`` with none."""
    if kind == "H":
        body = f"H {seq % 65536}"
    elif kind in {"V", "W"}:
        if a is None or b is None or not (math.isfinite(a) and math.isfinite(b)):
            raise ConfigError(f"serial line {kind}: needs two finite numbers, got {a!r}, {b!r}")
        body = f"{kind} {seq % 65536} {_num(a)} {_num(b)}"
    else:
        raise ConfigError(f"serial line: kind must be V, W or H, got {kind!r}")
    return f"{body}*{checksum(body)}"


@dataclass(frozen=True, slots=True)
class ProtocolLine:
    """A parsed line: ``kind`` (V, W, H, A, E), ``seq``, the two numbers of V/W, the text of E."""

    kind: str
    seq: int
    a: float = 0.0
    b: float = 0.0
    text: str = ""


def parse_line(line: str) -> ProtocolLine | None:
    """Parse one line of either direction; None for a comment or an empty line.

    Raises
    ------
    TransportError
        A malformed line or a wrong checksum (the message says which).
    """
    line = line.strip()
    if not line or line.startswith("#"):
        return None
    if len(line) > MAX_LINE:
        raise TransportError(f"serial: line longer than {MAX_LINE} characters")
    if line.startswith("E"):
        return ProtocolLine("E", -1, text=line[1:].strip())
    body, star, given = line.partition("*")
    if star and given.upper() != checksum(body):
        raise TransportError(f"serial: checksum of {body!r} is {checksum(body)}, got {given!r}")
    parts = body.split(" ")
    kind = parts[0]
    try:
        if kind in {"V", "W"} and len(parts) == 4:
            a, b = float(parts[2]), float(parts[3])
            if not (math.isfinite(a) and math.isfinite(b)):
                raise ValueError("non-finite")
            return ProtocolLine(kind, int(parts[1]), a, b)
        if kind in {"H", "A"} and len(parts) == 2:
            return ProtocolLine(kind, int(parts[1]))
    except ValueError:
        pass
    raise TransportError(f"serial: malformed line {line[:40]!r}")


def wheel_speeds(
    speed_mps: float, turn_radps: float, *, wheel_base_m: float, wheel_radius_m: float
) -> tuple[float, float]:
    """Left and right wheel speeds [rad/s] of a differential drive."""
    half = 0.5 * turn_radps * wheel_base_m
    return (speed_mps - half) / wheel_radius_m, (speed_mps + half) / wheel_radius_m


class SerialLink:
    """One robot on a serial port, speaking the protocol above.

    Parameters
    ----------
    port : str
        The device (``/dev/ttyUSB0``, ``/dev/ttyACM0``, a pty) or a pyserial URL (``loop://``).
    baud : int
    mode : {"velocity", "wheels"}
    wheel_base_m, wheel_radius_m : float, optional
        Needed with ``mode = "wheels"``.
    require_ack : bool
        Fail the link when a command is not acknowledged within ``ack_timeout_s``.

    Raises
    ------
    TransportError
        The port cannot be opened (one line; nothing is sent).
    """

    def __init__(
        self,
        port: str,
        *,
        baud: int = 115200,
        mode: str = "velocity",
        wheel_base_m: float | None = None,
        wheel_radius_m: float | None = None,
        require_ack: bool = False,
        ack_timeout_s: float = 1.0,
    ) -> None:
        serial = require_pyserial()
        if mode == "wheels" and (wheel_base_m is None or wheel_radius_m is None):
            raise ConfigError('serial: mode = "wheels" needs wheel_base_m and wheel_radius_m')
        self.port = port
        self.mode = mode
        self._wheel = (wheel_base_m, wheel_radius_m)
        self._require_ack = require_ack
        self._ack_timeout_s = ack_timeout_s
        try:
            self._serial: Any = serial.serial_for_url(
                port, baudrate=baud, timeout=0.1, write_timeout=0.5, exclusive=None
            )
        except (serial.SerialException, OSError, ValueError) as exc:
            raise TransportError(f"serial port {port}: cannot open: {_reason(exc)}"[:300]) from None
        self._seq = 0
        self._lock = threading.Lock()
        self._failure: str | None = None
        self._closed = False
        self.acked = -1
        self._last_ack_s = time.monotonic()
        self._first_unacked_s: float | None = None
        self.errors: list[str] = []
        self._reader = threading.Thread(target=self._read, name=f"serial-{port}", daemon=True)
        self._reader.start()

    @classmethod
    def from_config(cls, cfg: SerialLinkConfig, name: str = "") -> SerialLink:
        return cls(
            cfg.port,
            baud=cfg.baud,
            mode=cfg.mode,
            wheel_base_m=cfg.wheel_base_m,
            wheel_radius_m=cfg.wheel_radius_m,
            require_ack=cfg.require_ack,
            ack_timeout_s=cfg.ack_timeout_s,
        )

    def line(self, speed_mps: float, turn_radps: float) -> str:
        """The next command line (advances the sequence number)."""
        self._seq = (self._seq + 1) % 65536
        if self.mode == "wheels":
            base, radius = self._wheel
            assert base is not None and radius is not None  # checked in __init__
            left, right = wheel_speeds(
                speed_mps, turn_radps, wheel_base_m=base, wheel_radius_m=radius
            )
            return encode_line("W", self._seq, left, right)
        return encode_line("V", self._seq, speed_mps, turn_radps)

    def send(self, command: Command) -> None:
        with self._lock:
            if self._closed:
                raise TransportError(f"serial port {self.port}: link closed")
            data = (self.line(float(command.speed_mps), float(command.turn_radps)) + "\n").encode()
            try:
                self._serial.write(data)
            except Exception as exc:
                self._failure = f"serial port {self.port}: write failed: {exc}"[:200]
                raise TransportError(self._failure) from None
            if self._require_ack and self._first_unacked_s is None:
                self._first_unacked_s = time.monotonic()

    def healthy(self) -> tuple[bool, str]:
        if self._failure is not None:
            return False, self._failure
        if self._require_ack and self._first_unacked_s is not None:
            waited = time.monotonic() - max(self._first_unacked_s, self._last_ack_s)
            if waited > self._ack_timeout_s:
                return False, (
                    f"serial port {self.port}: no acknowledgement for {waited:.2f} s "
                    f"(ack_timeout_s = {self._ack_timeout_s:g})"
                )
        return True, ""

    def publish_state(self, status: RobotStatus) -> None:
        pass

    def _read(self) -> None:
        buf = b""
        while not self._closed:
            try:
                chunk = self._serial.read(256)
            except Exception as exc:
                if not self._closed:
                    self._failure = f"serial port {self.port}: read failed: {exc}"[:200]
                return
            if not chunk:
                continue
            buf += chunk
            while b"\n" in buf:
                raw, buf = buf.split(b"\n", 1)
                self._handle(raw.decode("ascii", "replace"))
            if len(buf) > 4 * MAX_LINE:
                buf = b""  # noise without newlines

    def _handle(self, text: str) -> None:
        try:
            msg = parse_line(text)
        except TransportError:
            return  # line noise from the robot is not a failure of the link
        if msg is None:
            return
        if msg.kind == "A":
            self.acked = msg.seq
            self._last_ack_s = time.monotonic()
            if msg.seq == self._seq:
                self._first_unacked_s = None
        elif msg.kind == "E":
            self.errors.append(msg.text)
            self._failure = f"serial port {self.port}: the robot reports: {msg.text}"[:200]

    def close(self) -> None:
        with self._lock:
            if self._closed:
                return
            self._closed = True
        self._reader.join(timeout=1.0)
        with contextlib.suppress(Exception):  # already gone (the device was unplugged)
            self._serial.close()
