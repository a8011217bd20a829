"""The robot's end of a serial link in the lab: a pseudo-terminal that speaks the line protocol.

The lab opens a pty pair, keeps the master (the robot's side) and links the configured serial
``port`` path to the slave device (``/dev/pts/N``), so ``pixelpath run`` opens the same path it
would open for a real robot. Each valid ``V``/``W`` line is a command (wheel speeds are turned back
into speed and turn rate), each ``H`` a heartbeat; every valid line is acknowledged with
``A <seq>``. Malformed lines and wrong checksums are counted and ignored, as the Arduino sketch does.
"""

from __future__ import annotations

import contextlib
import os
import pty
import select
import threading
import tty
from collections.abc import Callable
from pathlib import Path

from pixelpath.errors import ConfigError, TransportError
from pixelpath.links.serial import MAX_LINE, parse_line

__all__ = ["PtyRobot"]


class PtyRobot:
    """A simulated microcontroller on a pty.

    Parameters
    ----------
    link_path : Path
        Where the slave device is linked (the config's ``port``); an existing symlink is replaced,
        anything else there is an error.
    on_command : callable
        ``on_command(speed_mps, turn_radps)`` per command line.
    on_heartbeat : callable, optional
        Per ``H`` line.
    mode : {"velocity", "wheels"}
    wheel_base_m, wheel_radius_m : float, optional
        To turn ``W`` lines back into speed and turn rate.
    """

    def __init__(
        self,
        link_path: Path,
        on_command: Callable[[float, float], None],
        *,
        on_heartbeat: Callable[[], None] | None = None,
        mode: str = "velocity",
        wheel_base_m: float | None = None,
        wheel_radius_m: float | None = None,
    ) -> None:
        self.link_path = link_path
        self._on_command = on_command
        self._on_heartbeat = on_heartbeat
        self._mode = mode
        self._wheel = (wheel_base_m, wheel_radius_m)
        if link_path.is_symlink():
            link_path.unlink()
        elif link_path.exists():
            raise ConfigError(
                f"serial port {link_path}: exists and is not a symlink; the lab links its pty "
                "there, so name a free path (e.g. /tmp/pixelpath-ada)"
            )
        self._master, self._slave = pty.openpty()
        tty.setraw(self._slave)
        self.device = os.ttyname(self._slave)
        try:
            link_path.parent.mkdir(parents=True, exist_ok=True)
            link_path.symlink_to(self.device)
        except OSError as exc:
            os.close(self._master)
            os.close(self._slave)
            raise TransportError(
                f"serial port {link_path}: cannot link the lab's pty there: {exc.strerror or exc}"
            ) from None
        self.received = 0
        self.rejected = 0
        self.last_seq = -1
        self._closed = threading.Event()
        self._thread = threading.Thread(
            target=self._serve, name=f"pty-{link_path.name}", daemon=True
        )
        self._thread.start()

    def _serve(self) -> None:
        buf = b""
        while not self._closed.is_set():
            ready, _, _ = select.select([self._master], [], [], 0.1)
            if not ready:
                continue
            try:
                chunk = os.read(self._master, 1024)
            except OSError:
                return
            if not chunk:
                continue
            buf += chunk
            while b"\n" in buf:
                raw, buf = buf.split(b"\n", 1)
                self._handle(raw.decode("ascii", "replace"))
            if len(buf) > 4 * MAX_LINE:
                buf = b""
                self.rejected += 1

    def _handle(self, text: str) -> None:
        try:
            msg = parse_line(text)
        except TransportError:
            self.rejected += 1
            return
        if msg is None or msg.kind not in {"V", "W", "H"}:
            return
        self.last_seq = msg.seq
        if msg.kind == "H":
            if self._on_heartbeat is not None:
                self._on_heartbeat()
        else:
            v, w = msg.a, msg.b
            if msg.kind == "W":
                base, radius = self._wheel
                if base is None or radius is None:
                    self.rejected += 1
                    return
                v = 0.5 * radius * (msg.a + msg.b)
                w = radius * (msg.b - msg.a) / base
            self.received += 1
            self._on_command(v, w)
        with contextlib.suppress(OSError):
            os.write(self._master, f"A {msg.seq}\n".encode())

    def close(self) -> None:
        if self._closed.is_set():
            return
        self._closed.set()
        self._thread.join(timeout=1.0)
        with contextlib.suppress(OSError):
            if self.link_path.is_symlink() and os.readlink(self.link_path) == self.device:
                self.link_path.unlink()
        for fd in (self._master, self._slave):
            with contextlib.suppress(OSError):
                os.close(fd)
