"""The console's WebSocket messages: the browser's commands (validated) and the server's replies.

Every message is one JSON object with a ``type``. Commands from the browser are strict pydantic
models (unknown keys, NaN, wrong types are refused); :func:`parse_command` turns text into one of
them or raises :class:`MessageError` with a code and one line, which the server sends back as an
``error`` reply — a bad message changes nothing. ``docs/console.md`` lists them all.

Frames go the other way as binary messages: a :data:`FRAME_HEADER` (magic, frame id, loop time of
the capture, and the wall times of the frame's way through the server: captured, taken by the hub,
encoded, handed to the socket) followed by the JPEG bytes.
"""

from __future__ import annotations

import json
import math
import struct
from typing import Annotated, Any, Literal

from pydantic import BaseModel, ConfigDict, Field, Strict, TypeAdapter, ValidationError

__all__ = [
    "FRAME_HEADER",
    "FRAME_MAGIC",
    "Ack",
    "Command",
    "EmergencyStop",
    "Go",
    "MessageError",
    "Pause",
    "Play",
    "Preview",
    "Reset",
    "Seek",
    "SetPath",
    "Stop",
    "frame_header",
    "parse_command",
]

#: Binary frame header: magic, frame id (uint32), capture loop time [s], then four wall times [ms
#: since the epoch]: the capture, the hub taking the step, the JPEG done, the frame handed to the
#: socket (float64, little-endian); the JPEG follows. The page adds its own (received, decoded,
#: drawn): the latency breakdown of ``docs/console.md``.
FRAME_HEADER = struct.Struct("<4sIddddd")
FRAME_MAGIC = b"PPF2"

#: Largest waypoint list the console accepts in one message.
MAX_WAYPOINTS = 200

SFloat = Annotated[float, Strict()]
SInt = Annotated[int, Strict()]
RobotName = Annotated[str, Strict(), Field(min_length=1, max_length=64)] | SInt
Point = tuple[SFloat, SFloat]


class _Message(BaseModel):
    model_config = ConfigDict(extra="forbid", allow_inf_nan=False, frozen=True)

    #: The browser's own id for the message, echoed in the reply (optional).
    id: SInt | None = Field(None, ge=0, le=2**53)


class Preview(_Message):
    """Check ``waypoints_px`` for ``robot`` (its current position is prepended) and return the
    smooth path it would follow, or the reason it cannot."""

    type: Literal["preview"]
    robot: RobotName
    waypoints_px: list[Point] = Field(min_length=1, max_length=MAX_WAYPOINTS)


class SetPath(_Message):
    """Give ``robot`` the path through its position and ``waypoints_px``; ``start``: go at once."""

    type: Literal["set_path"]
    robot: RobotName
    waypoints_px: list[Point] = Field(min_length=1, max_length=MAX_WAYPOINTS)
    start: bool = False


class Go(_Message):
    """Start (or resume) one robot's task, or every robot's (``robot`` null)."""

    type: Literal["go"]
    robot: RobotName | None = None


class Pause(_Message):
    """Brake one robot (or every robot) to a stop, keeping the task."""

    type: Literal["pause"]
    robot: RobotName | None = None


class Stop(_Message):
    """Zero one robot at once, latched until reset."""

    type: Literal["stop"]
    robot: RobotName


class EmergencyStop(_Message):
    """Every robot zero at once, latched until reset."""

    type: Literal["emergency_stop"]


class Reset(_Message):
    """Clear one robot's latched faults and stop, or every robot's and the emergency stop."""

    type: Literal["reset"]
    robot: RobotName | None = None


class Seek(_Message):
    """A recording (``replay --console``): show the step at loop time ``t_s`` [s]."""

    type: Literal["seek"]
    t_s: SFloat | SInt = Field(ge=-1e9, le=1e9)


class Play(_Message):
    """A recording: play (``playing``) or pause, at ``speed`` recorded seconds per wall second."""

    type: Literal["play"]
    playing: bool
    speed: SFloat | SInt | None = Field(None, gt=0, le=100)


class Ack(_Message):
    """The browser has drawn frame ``frame_id`` (the server sends the next frame only then)."""

    type: Literal["ack"]
    frame_id: SInt = Field(ge=0, le=2**32 - 1)


Command = Preview | SetPath | Go | Pause | Stop | EmergencyStop | Reset | Seek | Play | Ack
_ADAPTER: TypeAdapter[Command] = TypeAdapter(Annotated[Command, Field(discriminator="type")])


class MessageError(ValueError):
    """A message the console refuses: ``code`` (``bad_message``, ``too_large``, ``rate_limited``,
    ``read_only``, ``unknown_robot``, ``infeasible``) and a one-line ``message``."""

    def __init__(self, code: str, message: str, *, ref: int | None = None) -> None:
        super().__init__(message)
        self.code = code
        self.message = message
        self.ref = ref

    def reply(self) -> dict[str, Any]:
        """The ``error`` message sent back to the browser."""
        return {"type": "error", "code": self.code, "message": self.message, "ref": self.ref}


def parse_command(text: str | bytes, *, max_chars: int = 65_536) -> Command:
    """Validate one message from the browser.

    Raises
    ------
    MessageError
        ``too_large`` above ``max_chars``; ``bad_message`` for anything that is not one valid
        command (the message names the field).

    Examples
    --------
    >>> parse_command('{"type": "go", "robot": "ada"}')
    Go(id=None, type='go', robot='ada')
    >>> try:
    ...     parse_command('{"type": "go", "robot": "ada", "speed": 3}')
    ... except MessageError as e:
    ...     print(e.code, "-", e.message)
    bad_message - go.speed: unknown field
    """
    if len(text) > max_chars:
        raise MessageError("too_large", f"message: at most {max_chars} characters, got {len(text)}")
    try:
        data = json.loads(text)
    except (ValueError, RecursionError):
        raise MessageError("bad_message", "message: not valid JSON") from None
    if not isinstance(data, dict):
        raise MessageError(
            "bad_message", f"message: must be a JSON object, got {type(data).__name__}"
        )
    ref = data.get("id") if isinstance(data.get("id"), int) else None
    try:
        return _ADAPTER.validate_python(data)
    except ValidationError as exc:
        raise MessageError("bad_message", _one_line(exc, data), ref=ref) from None


def _one_line(exc: ValidationError, data: dict[str, Any]) -> str:
    err = exc.errors()[0]
    loc = [str(p) for p in err["loc"]]
    kind = data.get("type")
    if err["type"] == "union_tag_invalid" or err["type"] == "union_tag_not_found":
        return f"message.type: must be one of {', '.join(_TYPES)}, got {str(kind)[:40]!r}"
    where = ".".join(loc[1:]) if len(loc) > 1 else "message"
    if err["type"] == "extra_forbidden":
        return f"{loc[0]}.{where}: unknown field"
    return f"{loc[0]}.{where}: {err['msg']}"[:300]


_TYPES = (
    "preview",
    "set_path",
    "go",
    "pause",
    "stop",
    "emergency_stop",
    "reset",
    "seek",
    "play",
    "ack",
)


def frame_header(
    frame_id: int,
    t_s: float,
    wall_ms: float,
    taken_wall_ms: float = math.nan,
    encoded_wall_ms: float = math.nan,
    sent_wall_ms: float = math.nan,
) -> bytes:
    """The binary header of one frame (:data:`FRAME_HEADER`; unknown times NaN).

    >>> len(frame_header(7, 0.5, 1.7e12)), FRAME_HEADER.unpack(frame_header(7, 0.5, 2.0))[:4]
    (48, (b'PPF2', 7, 0.5, 2.0))
    """
    return FRAME_HEADER.pack(
        FRAME_MAGIC,
        frame_id & 0xFFFFFFFF,
        t_s,
        wall_ms,
        taken_wall_ms,
        encoded_wall_ms,
        sent_wall_ms,
    )
