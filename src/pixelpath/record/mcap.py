"""Recordings of live runs: one MCAP file that Foxglove opens and that ``pixelpath replay`` re-runs.

A :class:`Recorder` writes, through ``foxglove-sdk`` (extra ``record``), the channels below
(``docs/live.md`` documents their fields). JSON messages carry every number as JSON's shortest
round-trip decimal of the float64 (Python's ``repr``), non-finite values as the strings ``"NaN"``,
``"Infinity"``, ``"-Infinity"``; the loop's packed outputs are also stored as raw float64 bytes
(base64, little-endian) so that a replay is compared bit for bit.

=========================  ==========================  ===========================================
topic                      schema (encoding)           one message per
=========================  ==========================  ===========================================
``/pixelpath/config``      ``pixelpath.Config`` json   run (first): the config file's text, the
                                                       calibration's text, versions
``/pixelpath/tick``        ``pixelpath.Tick`` json     loop step: what the loop consumed (time,
                                                       frame or not, measurements, link failures)
``/pixelpath/output``      ``pixelpath.Output`` json   loop step: every robot's state, command,
                                                       estimate, reference, measurement, flags
``/pixelpath/event``       ``pixelpath.Event`` json    supervisor event
``/pixelpath/operator``    ``pixelpath.Operator``      operator call (and link failure) a step
                           json                        applied, with that step's ``k``
                                                       (:mod:`pixelpath.record.operator`)
``/pixelpath/detections``  ``pixelpath.Detections``    camera frame processed: marker ids and
                           json                        corners [px]
``/camera/image``          ``foxglove.CompressedImage``  recorded frame (JPEG; every ``image_every``-th)
                           protobuf
``/camera/annotations``    ``foxglove.ImageAnnotations`` recorded frame: each robot's path, reference
                           protobuf                    point and trail over the image
=========================  ==========================  ===========================================

Log times are nanoseconds since the Unix epoch when the message was written; the loop's own time is
in the messages (``t_s``).
"""

from __future__ import annotations

import base64
import importlib
import json
import math
import time
from collections import deque
from collections.abc import Iterable, Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from pixelpath._types import FloatArray
from pixelpath.errors import ConfigError, OutputError
from pixelpath.record._json import jnum, num
from pixelpath.records import LoopOutput, Measurement, OperatorCall, RobotId, SupervisorEvent

__all__ = [
    "CHANNELS",
    "FORMAT",
    "INSTALL_HINT",
    "Recorder",
    "decode_floats",
    "encode_floats",
    "jnum",
    "num",
]

#: The recording's format: 2 carries ``/pixelpath/operator`` (operator calls and link failures,
#: which a replay re-applies from there); 1 (before it) only the link failures in the ticks.
FORMAT = 2

INSTALL_HINT = 'recordings need foxglove-sdk and mcap: pip install "pixelpath[record]"'

#: topic -> schema name of every channel a recording carries.
CHANNELS: dict[str, str] = {
    "/pixelpath/config": "pixelpath.Config",
    "/pixelpath/tick": "pixelpath.Tick",
    "/pixelpath/output": "pixelpath.Output",
    "/pixelpath/event": "pixelpath.Event",
    "/pixelpath/operator": "pixelpath.Operator",
    "/pixelpath/detections": "pixelpath.Detections",
    "/camera/image": "foxglove.CompressedImage",
    "/camera/annotations": "foxglove.ImageAnnotations",
}

_NUMBER = {"type": ["number", "string"]}
_SCHEMAS: dict[str, dict[str, Any]] = {
    "pixelpath.Config": {
        "type": "object",
        "properties": {
            "format": {"type": "integer"},
            "pixelpath_version": {"type": "string"},
            "config_path": {"type": "string"},
            "config_toml": {"type": "string"},
            "calibration_json": {"type": ["string", "null"]},
            "image_size_px": {"type": ["array", "null"], "items": {"type": "integer"}},
        },
    },
    "pixelpath.Tick": {
        "type": "object",
        "properties": {
            "k": {"type": "integer"},
            "t_s": _NUMBER,
            "frame": {"type": "boolean"},
            "measurements": {
                "type": "array",
                "items": {
                    "type": "object",
                    "properties": {
                        "robot": {"type": ["string", "integer"]},
                        "t_s": _NUMBER,
                        "u_px": _NUMBER,
                        "v_px": _NUMBER,
                        "heading_img_rad": _NUMBER,
                    },
                },
            },
            "failures": {"type": "array", "items": {"type": "array"}},
        },
    },
    "pixelpath.Output": {
        "type": "object",
        "properties": {
            "k": {"type": "integer"},
            "t_s": _NUMBER,
            "robots": {
                "type": "array",
                "items": {
                    "type": "object",
                    "properties": {
                        "robot": {"type": ["string", "integer"]},
                        "state": {"type": "string"},
                        "speed_mps": _NUMBER,
                        "turn_radps": _NUMBER,
                        "estimate_px": {"type": "array"},
                        "velocity_px_s": {"type": "array"},
                        "reference_px": {"type": "array"},
                        "measured_px": {"type": "array"},
                        "progress_px": _NUMBER,
                        "saturated": {"type": "boolean"},
                        "probing": {"type": "boolean"},
                        "clamped": {"type": "boolean"},
                        "halted": {"type": "boolean"},
                    },
                },
            },
            "values_f64": {"type": "string", "contentEncoding": "base64"},
        },
    },
    "pixelpath.Event": {
        "type": "object",
        "properties": {
            "t_s": _NUMBER,
            "robot": {"type": ["string", "integer", "null"]},
            "kind": {"type": "string"},
            "reason": {"type": "string"},
        },
    },
    "pixelpath.Operator": {
        "type": "object",
        "properties": {
            "k": {"type": "integer"},
            "t_s": _NUMBER,
            "call": {
                "type": "string",
                "enum": [
                    "set_task",
                    "go",
                    "pause",
                    "stop",
                    "emergency_stop",
                    "reset",
                    "link_failed",
                ],
            },
            "robot": {"type": ["string", "integer", "null"]},
            "start": {"type": "boolean"},
            "reason": {"type": "string"},
            "task": {"type": ["object", "null"]},
        },
    },
    "pixelpath.Detections": {
        "type": "object",
        "properties": {
            "t_s": _NUMBER,
            "ids": {"type": "array", "items": {"type": "integer"}},
            "corners_px": {"type": "array"},
        },
    },
}


def _foxglove() -> Any:
    try:
        return importlib.import_module("foxglove")
    except ImportError as exc:
        raise ConfigError(INSTALL_HINT) from exc


def encode_floats(a: FloatArray) -> str:
    """Raw little-endian float64 bytes, base64.

    >>> decode_floats(encode_floats(np.array([[0.1, -2.0]])), (1, 2)).tolist()
    [[0.1, -2.0]]
    """
    return base64.b64encode(np.ascontiguousarray(a, dtype="<f8").tobytes()).decode("ascii")


def decode_floats(text: str, shape: tuple[int, ...]) -> FloatArray:
    """The array of :func:`encode_floats` back, with ``shape``."""
    out: FloatArray = np.frombuffer(base64.b64decode(text), dtype="<f8").reshape(shape).copy()
    return out


def _robot(r: RobotId | None) -> RobotId | None:
    return r if r is None or isinstance(r, int) else str(r)


class Recorder:
    """Write a live run to an MCAP file (and, optionally, serve it live to Foxglove).

    Parameters
    ----------
    path : Path
        The MCAP file (overwritten).
    config_toml : str
        The live config's text (so that the recording replays on its own).
    calibration_json : str or None
        The calibration file's text.
    config_path : str
        Where the config was read from (for messages only).
    image_every : int
        Record every n-th camera frame as JPEG (1: every frame); 0 records no images.
    jpeg_quality : int
    paths_px : mapping of robot to ndarray (K, 2)
        Each robot's path polyline in the image, drawn in the annotations.
    trail_length : int
        Measured positions kept per robot for the trail annotation.
    foxglove_server : bool
        Also start the Foxglove WebSocket server on 127.0.0.1 (``port``) with the same channels.
    port : int
        Port of that server (8765: what the Foxglove app expects).
    image_size_px : (int, int), optional
        The camera's frame size (recorded with the config: the loop's tasks depend on it).
    """

    def __init__(
        self,
        path: Path | None,
        *,
        config_toml: str,
        calibration_json: str | None,
        config_path: str = "",
        image_every: int = 1,
        jpeg_quality: int = 80,
        paths_px: Mapping[str, FloatArray] | Mapping[RobotId, FloatArray] | None = None,
        trail_length: int = 60,
        foxglove_server: bool = False,
        port: int = 8765,
        image_size_px: tuple[int, int] | None = None,
    ) -> None:
        fg = _foxglove()
        if image_every < 0:
            raise ConfigError(f"recording.image_every: must be >= 0, got {image_every}")
        self.path = path
        self.image_every = int(image_every)
        self.jpeg_quality = int(jpeg_quality)
        self.paths_px = {r: np.asarray(p, dtype=np.float64) for r, p in (paths_px or {}).items()}
        self._trails: dict[RobotId, deque[tuple[float, float]]] = {}
        self._trail_length = int(trail_length)
        self._ctx = fg.Context()
        self._writer: Any = None
        self._server: Any = None
        if path is not None:
            try:
                self._writer = fg.open_mcap(str(path), allow_overwrite=True, context=self._ctx)
            except Exception as exc:
                raise OutputError(f"{path}: cannot write the recording ({exc})") from None
        if foxglove_server:
            self._server = fg.start_server(
                name="pixelpath", host="127.0.0.1", port=port, context=self._ctx
            )
        self._json: dict[str, Any] = {}
        for topic, schema_name in CHANNELS.items():
            if schema_name.startswith("pixelpath."):
                schema = fg.Schema(
                    name=schema_name,
                    encoding="jsonschema",
                    data=json.dumps(_SCHEMAS[schema_name]).encode(),
                )
                self._json[topic] = fg.Channel(
                    topic, schema=schema, message_encoding="json", context=self._ctx
                )
        from foxglove.channels import CompressedImageChannel, ImageAnnotationsChannel

        self._image = CompressedImageChannel("/camera/image", context=self._ctx)
        self._annotations = ImageAnnotationsChannel("/camera/annotations", context=self._ctx)
        self._k = 0
        self._frames = 0
        self._log(
            "/pixelpath/config",
            {
                "format": FORMAT,
                "pixelpath_version": _version(),
                "config_path": config_path,
                "config_toml": config_toml,
                "calibration_json": calibration_json,
                "image_size_px": None if image_size_px is None else list(image_size_px),
            },
        )

    # ------------------------------------------------------------------ writing
    def _log(self, topic: str, doc: Mapping[str, Any]) -> None:
        data = json.dumps(doc, allow_nan=False, separators=(",", ":")).encode()
        self._json[topic].log(data, log_time=time.time_ns())

    def tick(
        self,
        t_s: float,
        measurements: Sequence[Measurement] | None,
        failures: Iterable[tuple[RobotId, str]],
        output: LoopOutput,
        calls: Sequence[OperatorCall] = (),
    ) -> None:
        """Record one loop step: what it consumed (with the operator calls it applied first,
        :attr:`pixelpath.runtime.Loop.operator_calls`) and what it produced."""
        k = self._k
        self._k += 1
        if calls:
            from pixelpath.record.operator import encode_call

            for call in calls:
                self._log("/pixelpath/operator", encode_call(k, t_s, call))
        self._log(
            "/pixelpath/tick",
            {
                "k": k,
                "t_s": num(t_s),
                "frame": measurements is not None,
                "measurements": [
                    {
                        "robot": _robot(m.robot),
                        "t_s": num(m.t_s),
                        "u_px": num(m.position_px[0]),
                        "v_px": num(m.position_px[1]),
                        "heading_img_rad": num(m.heading_img_rad),
                    }
                    for m in (measurements or ())
                ],
                "failures": [[_robot(r), str(why)] for r, why in failures],
            },
        )
        values = output.values
        flags = output.flags.tolist()
        rows = []
        for i, r in enumerate(output.robots):
            v = [num(x) for x in values[i].tolist()]
            f = flags[i]
            rows.append(
                {
                    "robot": _robot(r),
                    "state": output.state[i],
                    "speed_mps": v[0],
                    "turn_radps": v[1],
                    "estimate_px": v[2:4],
                    "velocity_px_s": v[4:6],
                    "reference_px": v[6:8],
                    "measured_px": v[8:10],
                    "progress_px": v[10],
                    "saturated": f[0],
                    "probing": f[1],
                    "clamped": f[2],
                    "halted": f[3],
                }
            )
            m = values[i, 8:10]
            if math.isfinite(m[0]) and math.isfinite(m[1]):
                trail = self._trails.setdefault(r, deque(maxlen=self._trail_length))
                trail.append((float(m[0]), float(m[1])))
        self._log(
            "/pixelpath/output",
            {"k": k, "t_s": num(output.t_s), "robots": rows, "values_f64": encode_floats(values)},
        )
        for e in output.events:
            self.event(e)

    def event(self, e: SupervisorEvent) -> None:
        self._log(
            "/pixelpath/event",
            {"t_s": num(e.t_s), "robot": _robot(e.robot), "kind": e.kind, "reason": e.reason},
        )

    def frame(
        self,
        t_s: float,
        image: Any,
        detections: Any,
        output: LoopOutput | None,
    ) -> None:
        """Record a processed camera frame: its detections, and (every ``image_every``-th) the
        JPEG with the annotations of ``output`` (the step that used it)."""
        self._log(
            "/pixelpath/detections",
            {
                "t_s": num(t_s),
                "ids": [] if detections is None else detections.ids.tolist(),
                "corners_px": [] if detections is None else detections.corners_px.tolist(),
            },
        )
        n = self._frames
        self._frames += 1
        if self.image_every == 0 or n % self.image_every:
            return
        from foxglove.messages import CompressedImage

        from pixelpath.vision._cv import require_cv2

        cv2 = require_cv2()
        ok, jpeg = cv2.imencode(".jpg", image, [cv2.IMWRITE_JPEG_QUALITY, self.jpeg_quality])
        if not ok:  # pragma: no cover - OpenCV encodes any uint8 image
            return
        stamp = _timestamp(t_s)
        now = time.time_ns()
        self._image.log(
            CompressedImage(timestamp=stamp, frame_id="camera", data=jpeg.tobytes(), format="jpeg"),
            log_time=now,
        )
        self._annotations.log(self._annotate(stamp, output), log_time=now)

    def _annotate(self, stamp: Any, output: LoopOutput | None) -> Any:
        from foxglove.messages import (
            CircleAnnotation,
            Color,
            ImageAnnotations,
            Point2,
            PointsAnnotation,
            PointsAnnotationType,
        )

        # Foxglove's image origin is the top-left corner of the top-left pixel; pixelpath's is
        # that pixel's centre: add half a pixel
        def pts(a: Iterable[Sequence[float]]) -> list[Any]:
            return [Point2(x=float(u) + 0.5, y=float(v) + 0.5) for u, v in a]

        path_color = Color(r=0.2, g=0.6, b=1.0, a=0.9)
        trail_color = Color(r=1.0, g=0.6, b=0.1, a=0.9)
        ref_color = Color(r=1.0, g=0.1, b=0.1, a=1.0)
        points = []
        circles = []
        for path in self.paths_px.values():
            points.append(
                PointsAnnotation(
                    timestamp=stamp,
                    type=PointsAnnotationType.LineStrip,
                    points=pts(path.tolist()),
                    outline_color=path_color,
                    thickness=2.0,
                )
            )
        for trail in self._trails.values():
            if len(trail) >= 2:
                points.append(
                    PointsAnnotation(
                        timestamp=stamp,
                        type=PointsAnnotationType.LineStrip,
                        points=pts(trail),
                        outline_color=trail_color,
                        thickness=2.0,
                    )
                )
        if output is not None:
            for ref in output.reference_px.tolist():
                if math.isfinite(ref[0]) and math.isfinite(ref[1]):
                    circles.append(
                        CircleAnnotation(
                            timestamp=stamp,
                            position=pts([ref])[0],
                            diameter=10.0,
                            thickness=2.0,
                            outline_color=ref_color,
                        )
                    )
        return ImageAnnotations(points=points, circles=circles)

    def close(self) -> None:
        """Finish the file (idempotent) and stop the live server."""
        if self._writer is not None:
            self._writer.close()
            self._writer = None
        if self._server is not None:
            self._server.stop()
            self._server = None

    def __enter__(self) -> Recorder:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def _timestamp(t_s: float) -> Any:
    from foxglove.messages import Timestamp

    t = max(0.0, float(t_s)) if math.isfinite(t_s) else 0.0
    sec = int(t)
    return Timestamp(sec=sec, nsec=round((t - sec) * 1e9) % 1_000_000_000)


def _version() -> str:
    from pixelpath import __version__

    return str(__version__)
