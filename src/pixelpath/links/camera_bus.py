"""The camera bus: camera nodes publish what they saw in each frame, the controller subscribes.

One Zenoh key per camera, ``<key_prefix>/camera/<name>/frames`` (``key_prefix`` is ``[network]
key_prefix``, ``pixelpath`` by default), one sample per processed frame — also when no marker was
seen, so the samples are the camera's heartbeat. The payload is UTF-8 JSON (``docs/live.md``,
"Several cameras, several processes")::

    {"format": "pixelpath.camera_frame", "version": 1, "camera": "left", "node": "3f2a...",
     "seq": 1234, "t_capture_s": 9359.250113, "t_sent_s": 9359.253021, "processing_s": 0.0021,
     "image_size_px": [1280, 720],
     "measurements": [{"robot": "ada", "u_px": 640.25, "v_px": 360.5, "heading_img_rad": 1.57}]}

* ``t_capture_s``: when the frame was read from the camera, on the node's monotonic clock;
  ``t_sent_s``: when the sample was published, on the same clock. The controller puts every node's
  times on its own clock (:class:`ClockOffset`: the smallest ``arrival - t_sent`` seen, i.e. the
  offset between the clocks plus the smallest transport delay; on one machine the clocks are the
  same and this is the delay alone, ~0.2 ms);
* ``node``: a random id per node process (a restarted node is a new one: its ``seq`` restarts);
* numbers are JSON numbers (non-finite positions are never sent: a node leaves a robot out);
  ``heading_img_rad`` is ``null`` when not measured.

A sample that is not such a message (bad JSON, another format or version, a field missing or of
the wrong type, another camera's name on this camera's key) raises :class:`~pixelpath.errors.
TransportError` in :func:`decode_frame`; the subscriber counts it and drops it, it never stops the
controller.
"""

from __future__ import annotations

import contextlib
import json
import math
import os
import threading
import time
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

from pixelpath.errors import TransportError

__all__ = [
    "FORMAT",
    "VERSION",
    "CameraFrameMessage",
    "ClockOffset",
    "FramePublisher",
    "FrameSubscriber",
    "MeasuredMarker",
    "decode_frame",
    "encode_frame",
    "frames_key",
]

FORMAT = "pixelpath.camera_frame"
VERSION = 1
#: Largest payload accepted [bytes] (a frame of 200 robots is ~20 kB).
MAX_PAYLOAD = 1_000_000


def frames_key(key_prefix: str, camera: str) -> str:
    """The key of a camera's frames.

    >>> frames_key("pixelpath", "left")
    'pixelpath/camera/left/frames'
    """
    return f"{key_prefix.strip('/')}/camera/{camera}/frames"


@dataclass(frozen=True, slots=True)
class MeasuredMarker:
    """One robot seen in one frame: its marker centre in the camera's image [px]."""

    robot: str
    u_px: float
    v_px: float
    heading_img_rad: float = math.nan


@dataclass(frozen=True, slots=True)
class CameraFrameMessage:
    """One camera node's sample: what it measured in one frame (see the module docstring)."""

    camera: str
    node: str
    seq: int
    t_capture_s: float
    t_sent_s: float
    image_size_px: tuple[int, int]
    measurements: tuple[MeasuredMarker, ...]
    processing_s: float = 0.0


def encode_frame(msg: CameraFrameMessage) -> bytes:
    """The JSON payload of a message.

    >>> m = CameraFrameMessage("left", "n1", 7, 10.0, 10.01, (640, 360),
    ...                        (MeasuredMarker("ada", 320.5, 180.25),))
    >>> decode_frame(encode_frame(m)) == m
    True
    """
    doc = {
        "format": FORMAT,
        "version": VERSION,
        "camera": msg.camera,
        "node": msg.node,
        "seq": int(msg.seq),
        "t_capture_s": float(msg.t_capture_s),
        "t_sent_s": float(msg.t_sent_s),
        "processing_s": float(msg.processing_s),
        "image_size_px": [int(msg.image_size_px[0]), int(msg.image_size_px[1])],
        "measurements": [
            {
                "robot": m.robot,
                "u_px": float(m.u_px),
                "v_px": float(m.v_px),
                "heading_img_rad": None
                if not math.isfinite(m.heading_img_rad)
                else float(m.heading_img_rad),
            }
            for m in msg.measurements
            if math.isfinite(m.u_px) and math.isfinite(m.v_px)
        ],
    }
    return json.dumps(doc, separators=(",", ":"), allow_nan=False).encode("utf-8")


def _bad(what: str) -> TransportError:
    return TransportError(f"camera bus: {what}"[:300])


def _number(doc: dict[str, Any], key: str, where: str = "") -> float:
    v = doc.get(key)
    if isinstance(v, bool) or not isinstance(v, int | float) or not math.isfinite(v):
        raise _bad(f"{where}{key}: expected a finite number, got {str(v)[:40]!r}")
    return float(v)


def _text(doc: dict[str, Any], key: str, where: str = "") -> str:
    v = doc.get(key)
    if not isinstance(v, str) or not v or len(v) > 200:
        raise _bad(f"{where}{key}: expected a name, got {str(v)[:40]!r}")
    return v


def decode_frame(data: bytes, *, camera: str | None = None) -> CameraFrameMessage:
    """A message from its payload; :class:`TransportError` (one line) if it is not one.

    ``camera``: the camera whose key the sample came on (its ``camera`` field must say the same).

    >>> decode_frame(b'{"format": "pixelpath.camera_frame", "version": 2}')
    Traceback (most recent call last):
    ...
    pixelpath.errors.TransportError: camera bus: version: expected 1, got 2
    """
    if len(data) > MAX_PAYLOAD:
        raise _bad(f"payload of {len(data)} bytes (more than {MAX_PAYLOAD})")
    try:
        doc = json.loads(data.decode("utf-8"))
    except (UnicodeDecodeError, ValueError, RecursionError) as exc:
        raise _bad(f"not JSON: {exc}") from None
    if not isinstance(doc, dict):
        raise _bad(f"expected a JSON object, got {type(doc).__name__}")
    if doc.get("format") != FORMAT:
        raise _bad(f"format: expected {FORMAT!r}, got {str(doc.get('format'))[:40]!r}")
    if doc.get("version") != VERSION:
        raise _bad(f"version: expected {VERSION}, got {str(doc.get('version'))[:20]}")
    name = _text(doc, "camera")
    if camera is not None and name != camera:
        raise _bad(f"camera: {name!r} on the key of camera {camera!r}")
    seq = doc.get("seq")
    if isinstance(seq, bool) or not isinstance(seq, int) or seq < 0:
        raise _bad(f"seq: expected an integer >= 0, got {str(seq)[:40]!r}")
    size = doc.get("image_size_px")
    if not (
        isinstance(size, list)
        and len(size) == 2
        and all(isinstance(x, int) and not isinstance(x, bool) and 0 < x <= 100_000 for x in size)
    ):
        raise _bad(f"image_size_px: expected two integers > 0, got {str(size)[:40]}")
    items = doc.get("measurements")
    if not isinstance(items, list):
        raise _bad("measurements: expected a list")
    marks = []
    for k, item in enumerate(items):
        where = f"measurements[{k}]."
        if not isinstance(item, dict):
            raise _bad(f"measurements[{k}]: expected an object")
        h = item.get("heading_img_rad")
        heading = math.nan if h is None else _number(item, "heading_img_rad", where)
        marks.append(
            MeasuredMarker(
                _text(item, "robot", where),
                _number(item, "u_px", where),
                _number(item, "v_px", where),
                heading,
            )
        )
    return CameraFrameMessage(
        camera=name,
        node=_text(doc, "node"),
        seq=int(seq),
        t_capture_s=_number(doc, "t_capture_s"),
        t_sent_s=_number(doc, "t_sent_s"),
        image_size_px=(int(size[0]), int(size[1])),
        measurements=tuple(marks),
        processing_s=_number(doc, "processing_s") if "processing_s" in doc else 0.0,
    )


class ClockOffset:
    """The offset of a node's monotonic clock to ours: the smallest ``arrival - t_sent`` of its
    recent samples (``window`` of them), i.e. the clocks' offset plus the smallest transport delay.

    >>> c = ClockOffset()
    >>> c.add(sent_s=5.0, arrival_s=105.002); c.add(sent_s=6.0, arrival_s=106.001)
    >>> round(c.offset_s, 6), round(c.to_local(5.5), 6)
    (100.001, 105.501)
    """

    def __init__(self, window: int = 300) -> None:
        self._recent: deque[float] = deque(maxlen=window)
        self.offset_s = math.nan

    def add(self, *, sent_s: float, arrival_s: float) -> None:
        self._recent.append(arrival_s - sent_s)
        self.offset_s = min(self._recent)

    def reset(self) -> None:
        """Forget the samples (a node restarted: a new clock, perhaps)."""
        self._recent.clear()
        self.offset_s = math.nan

    def to_local(self, t_s: float) -> float:
        """A time of the node's clock on ours."""
        return t_s + self.offset_s


def _session(mode: str, connect: list[str], listen: list[str]) -> tuple[str, Any]:
    from pixelpath.links.zenoh import _acquire

    return _acquire(mode, connect, listen, False)


def _release(key: str) -> None:
    from pixelpath.links.zenoh import _release as release

    release(key)


class FramePublisher:
    """A camera node's publisher on the bus: a peer session that connects to ``endpoint`` (the
    controller's), scouting off. Zenoh keeps retrying the connection, so the node may start
    before the controller and rejoins after it restarts.
    """

    def __init__(self, endpoint: str, key_prefix: str, camera: str) -> None:
        self.camera = camera
        self.key = frames_key(key_prefix, camera)
        self.node = os.urandom(8).hex()
        self.seq = 0
        self._lock = threading.Lock()
        self._closed = False
        self._session_key, session = _session("peer", [endpoint], [])
        try:
            self._pub: Any = session.declare_publisher(self.key)
        except Exception as exc:
            _release(self._session_key)
            raise TransportError(f"camera bus: cannot publish on {self.key}: {exc}"[:300]) from None

    def publish(
        self,
        t_capture_s: float,
        image_size_px: tuple[int, int],
        measurements: tuple[MeasuredMarker, ...],
        *,
        processing_s: float = 0.0,
    ) -> CameraFrameMessage:
        """Publish one frame's measurements (stamped ``t_sent_s`` now); returns the message."""
        with self._lock:
            if self._closed:
                raise TransportError(f"camera bus: {self.key}: closed")
            msg = CameraFrameMessage(
                self.camera,
                self.node,
                self.seq,
                t_capture_s,
                time.monotonic(),
                image_size_px,
                measurements,
                processing_s,
            )
            self.seq += 1
            try:
                self._pub.put(encode_frame(msg))
            except Exception as exc:
                raise TransportError(f"camera bus: {self.key}: put failed: {exc}"[:300]) from None
            return msg

    def matched(self) -> bool:
        """Whether a subscriber (the controller) currently matches the key."""
        with self._lock:
            return (not self._closed) and bool(self._pub.matching_status.matching)

    def close(self) -> None:
        with self._lock:
            if self._closed:
                return
            self._closed = True
            with contextlib.suppress(Exception):
                self._pub.undeclare()
        _release(self._session_key)


class FrameSubscriber:
    """The controller's subscription to every camera's frames: a peer session listening on
    ``endpoint``. Each valid sample calls ``on_frame(message, arrival_s)`` (``arrival_s`` on
    :func:`time.monotonic`) from Zenoh's thread; an invalid one is counted in :attr:`rejected`
    (the last reason in :attr:`last_error`) and dropped.
    """

    def __init__(
        self,
        endpoint: str,
        key_prefix: str,
        cameras: list[str] | tuple[str, ...],
        on_frame: Callable[[CameraFrameMessage, float], None],
    ) -> None:
        self.rejected = 0
        self.last_error: str | None = None
        self._subs: list[Any] = []
        self._session_key, session = _session("peer", [], [endpoint])
        try:
            for cam in cameras:
                self._subs.append(
                    session.declare_subscriber(
                        frames_key(key_prefix, cam), self._handler(cam, on_frame)
                    )
                )
        except Exception as exc:
            self.close()
            raise TransportError(f"camera bus: cannot subscribe: {exc}"[:300]) from None
        self._closed = False

    def _handler(
        self, camera: str, on_frame: Callable[[CameraFrameMessage, float], None]
    ) -> Callable[[Any], None]:
        def on_sample(sample: Any) -> None:
            arrival = time.monotonic()
            try:
                msg = decode_frame(bytes(sample.payload.to_bytes()), camera=camera)
            except TransportError as exc:
                self.rejected += 1
                self.last_error = str(exc)
                return
            on_frame(msg, arrival)

        return on_sample

    def close(self) -> None:
        subs, self._subs = self._subs, []
        for sub in subs:
            with contextlib.suppress(Exception):
                sub.undeclare()
        if getattr(self, "_session_key", None) is not None:
            _release(self._session_key)
            self._session_key = None  # type: ignore[assignment]
