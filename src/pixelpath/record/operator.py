"""Operator calls in a recording: ``/pixelpath/operator``, and how a replay makes them again.

Every call of the loop's operator interface that a step applied
(:attr:`pixelpath.runtime.Loop.operator_calls`: a task given or changed, go, pause, stop, emergency
stop, reset — from the console or any other caller — and the link failures the driver reported) is
one JSON message, with the index ``k`` of the step that applied it. :func:`encode_call` writes it,
:func:`decode_call` reads it back to an equal :class:`~pixelpath.records.OperatorCall` (a task's
numbers as JSON's shortest round-trip decimals, so the task is the same float64 for float64), and
:func:`apply_call` queues it on a loop, so that ``pixelpath replay`` re-applies it before the same
step and the commands come out bit for bit.

The message (schema ``pixelpath.Operator``, ``docs/live.md``)::

    {"k": 41, "t_s": 1.3667, "call": "set_task", "robot": "ada", "start": true, "reason": "",
     "task": {"kind": "path", "speed_px_s": 120.0, "timing": "arc_length", "decel_px_s2": 20.0,
              "path": {"end": "midpoint", "waypoints_px": [[...]], "waypoint_s": [...],
                       "a2": [[...]], "a1": [[...]], "a0": [[...]], "h": [...], "s0": [...]}}}

A path task carries its whole piecewise-quadratic path (the coefficients, not only the waypoints:
whoever planned it — the console's planner, a script — is not needed to rebuild it); a curve task
carries its reference's type (``CircleReference``, ``EllipseReference``, ``Figure8Reference``) and
fields.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping
from typing import Any

import numpy as np

from pixelpath.errors import ConfigError
from pixelpath.path.quadratic import QuadraticPath
from pixelpath.path.references import (
    CircleReference,
    EllipseReference,
    Figure8Reference,
    TimedReference,
)
from pixelpath.record._json import jnum, num
from pixelpath.records import OperatorCall, RobotId
from pixelpath.runtime.loop import Loop
from pixelpath.runtime.tasks import CurveTask, PathTask, Task

__all__ = ["apply_call", "decode_call", "decode_task", "encode_call", "encode_task"]

_PATH_ARRAYS = ("waypoints_px", "waypoint_s", "a2", "a1", "a0", "h", "s0")
_REFERENCES: dict[str, type[TimedReference]] = {
    c.__name__: c for c in (CircleReference, EllipseReference, Figure8Reference)
}
_KINDS = ("set_task", "go", "pause", "stop", "emergency_stop", "reset", "link_failed")


def _floats(a: Any) -> Any:
    """An array as nested lists of :func:`~pixelpath.record.mcap.num` values."""
    arr = np.asarray(a, dtype=np.float64)
    return [num(x) for x in arr.tolist()] if arr.ndim == 1 else [_floats(row) for row in arr]


def _array(doc: Any) -> Any:
    return np.array(_unfloat(doc), dtype=np.float64)


def _unfloat(doc: Any) -> Any:
    return [_unfloat(x) for x in doc] if isinstance(doc, list) else jnum(doc)


def _scalar(x: Any) -> Any:
    if isinstance(x, bool | int | str) or x is None:
        return x
    if isinstance(x, float):
        return num(x)
    if isinstance(x, tuple | list):
        return [_scalar(v) for v in x]
    raise ConfigError(f"operator: cannot record a task field of type {type(x).__name__}")


def encode_task(task: Task | None) -> dict[str, Any] | None:
    """A task as JSON (None: hold still).

    >>> path = QuadraticPath.from_waypoints([[100.0, 100.0], [300.0, 150.0]])
    >>> doc = encode_task(PathTask(path, 40.0))
    >>> doc["kind"], doc["path"]["waypoints_px"]
    ('path', [[100.0, 100.0], [300.0, 150.0]])
    >>> again = decode_task(doc)
    >>> bool(np.array_equal(again.path.a1, path.a1)), again.speed_px_s
    (True, 40.0)
    """
    if task is None:
        return None
    if isinstance(task, PathTask):
        p = task.path
        path: dict[str, Any] = {"end": p.end}
        path.update({name: _floats(getattr(p, name)) for name in _PATH_ARRAYS})
        speed = task.speed_px_s
        return {
            "kind": "path",
            "speed_px_s": speed if isinstance(speed, str) else num(speed),
            "timing": task.timing,
            "decel_px_s2": num(task.decel_px_s2),
            "path": path,
        }
    if isinstance(task, CurveTask):
        ref = task.reference
        name = type(ref).__name__
        if name not in _REFERENCES:
            raise ConfigError(f"operator: cannot record a curve of type {name}")
        fields = {f.name: _scalar(getattr(ref, f.name)) for f in dataclasses.fields(ref)}
        return {"kind": "curve", "reference": {"type": name, **fields}}
    raise ConfigError(f"operator: cannot record a task of type {type(task).__name__}")


def decode_task(doc: Mapping[str, Any] | None) -> Task | None:
    """The task of :func:`encode_task` back (equal float64 for float64)."""
    if doc is None:
        return None
    kind = doc.get("kind")
    if kind == "path":
        p = doc["path"]
        path = QuadraticPath(
            waypoints_px=_array(p["waypoints_px"]).reshape(-1, 2),
            waypoint_s=_array(p["waypoint_s"]),
            end=p["end"],
            a2=_array(p["a2"]).reshape(-1, 2),
            a1=_array(p["a1"]).reshape(-1, 2),
            a0=_array(p["a0"]).reshape(-1, 2),
            h=_array(p["h"]),
            s0=_array(p["s0"]),
        )
        speed = doc["speed_px_s"]
        return PathTask(
            path,
            speed if speed == "max" else jnum(speed),
            timing=doc["timing"],
            decel_px_s2=jnum(doc["decel_px_s2"]),
        )
    if kind == "curve":
        ref = dict(doc["reference"])
        cls = _REFERENCES.get(str(ref.pop("type", "")))
        if cls is None:
            raise ConfigError(f"recording: unknown curve type in /pixelpath/operator: {doc!r:.80}")
        kwargs: dict[str, Any] = {}
        for f in dataclasses.fields(cls):
            if f.name in ref:
                v = ref[f.name]
                kwargs[f.name] = (
                    tuple(jnum(x) for x in v)
                    if isinstance(v, list)
                    else (jnum(v) if isinstance(v, str) else v)
                )
        return CurveTask(cls(**kwargs))
    raise ConfigError(f"recording: unknown task kind in /pixelpath/operator: {kind!r:.40}")


def _robot(r: Any) -> RobotId | None:
    return r if r is None or isinstance(r, int) else str(r)


def encode_call(k: int, t_s: float, call: OperatorCall) -> dict[str, Any]:
    """The ``/pixelpath/operator`` message of ``call``, applied by step ``k`` at loop time ``t_s``."""
    return {
        "k": int(k),
        "t_s": num(t_s),
        "call": call.kind,
        "robot": _robot(call.robot),
        "start": bool(call.start),
        "reason": str(call.reason),
        "task": encode_task(call.task),
    }


def decode_call(doc: Mapping[str, Any]) -> OperatorCall:
    """The :class:`~pixelpath.records.OperatorCall` of a ``/pixelpath/operator`` message."""
    kind = doc.get("call")
    if kind not in _KINDS:
        raise ConfigError(f"recording: unknown operator call {kind!r:.40} in /pixelpath/operator")
    return OperatorCall(
        kind,
        _robot(doc.get("robot")),
        decode_task(doc.get("task")),
        bool(doc.get("start", True)),
        str(doc.get("reason", "")),
    )


def apply_call(loop: Loop, call: OperatorCall) -> None:
    """Queue ``call`` on ``loop`` (through the method that made it): the next step applies it."""
    kind, robot = call.kind, call.robot
    if kind == "set_task":
        if robot is None:
            raise ConfigError("recording: set_task without a robot in /pixelpath/operator")
        loop.set_task(robot, call.task, start=call.start)
    elif kind == "go":
        loop.go(robot)
    elif kind == "pause":
        loop.pause(robot)
    elif kind == "reset":
        loop.reset(robot)
    elif kind == "emergency_stop":
        loop.emergency_stop(call.reason)
    elif robot is None:
        raise ConfigError(f"recording: {kind} without a robot in /pixelpath/operator")
    elif kind == "stop":
        loop.stop(robot, call.reason)
    else:
        loop.link_failed(robot, call.reason)
