"""Read a recording back, and re-run the loop on it: ``pixelpath replay`` and ``pixelpath export``.

:func:`read_recording` reads the channels of :mod:`pixelpath.record.mcap` with the ``mcap`` reader.
:func:`replay` drives a loop (built from the recorded config by the caller, with the same code)
through :func:`pixelpath.runtime.run` with three replay ports: :class:`RecordedSource` (the recorded
measurements of each step, None where no frame came), :class:`CollectingActuator` (keeps the
commands, sends nothing) and a :class:`~pixelpath.runtime.clocks.ReplayClock` with the recorded loop
times. Before each step the recorded operator calls of that step (``/pixelpath/operator``: tasks,
go, pause, stop, emergency stop, reset, and the link failures, in the order the run applied them)
are made again on the loop (:func:`pixelpath.record.operator.apply_call`); a format-1 recording
(without that channel) has its link failures reported by the actuator at their step. The loop is
deterministic, so the commands come out bit for bit as recorded (:attr:`ReplayResult.identical`
compares the float64 bytes).
"""

from __future__ import annotations

import json
import struct
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from pixelpath._types import FloatArray
from pixelpath.errors import ConfigError
from pixelpath.record.mcap import FORMAT, INSTALL_HINT, decode_floats, jnum
from pixelpath.records import LoopOutput, Measurement, RobotId
from pixelpath.runtime.clocks import ReplayClock
from pixelpath.runtime.driver import run
from pixelpath.runtime.loop import Loop

__all__ = [
    "CollectingActuator",
    "RecordedSource",
    "Recording",
    "ReplayResult",
    "read_recording",
    "replay",
]


@dataclass(frozen=True, slots=True)
class Recording:
    """What a recording holds (the JSON channels; images are left in the file).

    Attributes
    ----------
    config : dict
        The ``/pixelpath/config`` message (``config_toml``, ``calibration_json``, ...).
    ticks, outputs : list of dict
        One ``/pixelpath/tick`` and one ``/pixelpath/output`` message per loop step, in order.
    events : list of dict
        The ``/pixelpath/event`` messages.
    topics : dict
        topic -> (schema name, schema encoding, message encoding, message count) of every channel.
    operator : list of dict
        The ``/pixelpath/operator`` messages, in the order they were applied.
    """

    config: dict[str, Any]
    ticks: list[dict[str, Any]]
    outputs: list[dict[str, Any]]
    events: list[dict[str, Any]]
    topics: dict[str, tuple[str, str, str, int]]
    operator: list[dict[str, Any]] = field(default_factory=list)

    @property
    def format(self) -> int:
        """The recording's format (``/pixelpath/config``'s ``format``)."""
        return int(self.config.get("format", 1))

    def recorded_values(self) -> FloatArray:
        """The recorded packed outputs, shape (K, R, 11) (float64, as the loop produced them)."""
        if not self.outputs:
            return np.zeros((0, 0, 11))
        r = len(self.outputs[0]["robots"])
        return np.stack([decode_floats(o["values_f64"], (r, 11)) for o in self.outputs])

    @property
    def dt_s(self) -> float:
        """The median step of the recorded loop times [s] (NaN with fewer than two steps)."""
        t = np.array([jnum(o["t_s"]) for o in self.outputs])
        return float(np.median(np.diff(t))) if len(t) > 1 else float("nan")


def read_recording(path: str | Path) -> Recording:
    """Read an MCAP recording of ``pixelpath run``.

    Raises
    ------
    ConfigError
        Not an MCAP file, or not one that ``pixelpath run`` wrote (no ``/pixelpath/config``).
    """
    try:
        from mcap.exceptions import McapError
        from mcap.reader import make_reader
    except ImportError as exc:
        raise ConfigError(INSTALL_HINT) from exc
    p = Path(path)
    config: dict[str, Any] | None = None
    ticks: list[dict[str, Any]] = []
    outputs: list[dict[str, Any]] = []
    events: list[dict[str, Any]] = []
    operator: list[dict[str, Any]] = []
    counts: dict[str, list[Any]] = {}
    want = {
        "/pixelpath/config",
        "/pixelpath/tick",
        "/pixelpath/output",
        "/pixelpath/event",
        "/pixelpath/operator",
    }
    with p.open("rb") as f:
        try:
            reader = make_reader(f)
            for schema, channel, message in reader.iter_messages(log_time_order=False):
                entry = counts.setdefault(
                    channel.topic,
                    [
                        schema.name if schema else "",
                        schema.encoding if schema else "",
                        channel.message_encoding,
                        0,
                    ],
                )
                entry[3] += 1
                if channel.topic not in want:
                    continue
                doc = json.loads(message.data)
                if channel.topic == "/pixelpath/config":
                    config = doc
                elif channel.topic == "/pixelpath/tick":
                    ticks.append(doc)
                elif channel.topic == "/pixelpath/output":
                    outputs.append(doc)
                elif channel.topic == "/pixelpath/operator":
                    operator.append(doc)
                else:
                    events.append(doc)
        except (McapError, ValueError, EOFError, struct.error) as exc:
            raise ConfigError(f"{p}: not a readable MCAP recording ({exc})"[:300]) from None
    if config is None:
        raise ConfigError(f"{p}: no /pixelpath/config channel: not a recording of pixelpath run")
    ticks.sort(key=lambda d: int(d["k"]))
    outputs.sort(key=lambda d: int(d["k"]))
    if [d["k"] for d in ticks] != [d["k"] for d in outputs]:
        raise ConfigError(f"{p}: the tick and output channels do not match (a truncated file?)")
    topics = {k: (v[0], v[1], v[2], int(v[3])) for k, v in counts.items()}
    if int(config.get("format", 1)) > FORMAT:
        raise ConfigError(
            f"{p}: recording format {config.get('format')!r}; this pixelpath reads up to {FORMAT}"
        )
    operator.sort(key=lambda d: int(d["k"]))  # stable: the order within a step is kept
    return Recording(config, ticks, outputs, events, topics, operator)


def _robot(r: Any) -> RobotId:
    return r if isinstance(r, int) else str(r)


class _Cursor:
    """The index of the recorded step being replayed (set by the clock)."""

    k = -1

    def at(self, k: int) -> None:
        self.k = k


class RecordedSource:
    """The recorded measurements of each step (None where the step had no frame)."""

    def __init__(self, recording: Recording, cursor: _Cursor) -> None:
        self._ticks = recording.ticks
        self._cursor = cursor

    def read(self, t_s: float, predicted_px: FloatArray) -> list[Measurement] | None:
        doc = self._ticks[self._cursor.k]
        if not doc["frame"]:
            return None
        return [
            Measurement(
                jnum(m["t_s"]),
                _robot(m["robot"]),
                np.array([jnum(m["u_px"]), jnum(m["v_px"])]),
                jnum(m["heading_img_rad"]),
            )
            for m in doc["measurements"]
        ]


class CollectingActuator:
    """Sends nothing: keeps every step's packed output; reports the recorded link failures of a
    format-1 recording (a later one has them in ``/pixelpath/operator``)."""

    def __init__(self, recording: Recording | None = None, cursor: _Cursor | None = None) -> None:
        old = recording is not None and recording.format < 2
        self._ticks = recording.ticks if recording is not None and old else []
        self._cursor = cursor
        self.values: list[FloatArray] = []
        self.stops = 0

    def send(self, output: LoopOutput) -> None:
        self.values.append(np.array(output.values, dtype=np.float64, copy=True))

    def stop_all(self) -> None:
        self.stops += 1

    def failures(self) -> list[tuple[RobotId, str]]:
        if self._cursor is None or self._cursor.k < 0 or not self._ticks:
            return []
        return [(_robot(r), str(why)) for r, why in self._ticks[self._cursor.k]["failures"]]


@dataclass(frozen=True, slots=True)
class ReplayResult:
    """Replayed and recorded commands, shape (K, R, 2) each (speed, turn), and the comparison.

    Attributes
    ----------
    identical : bool
        The float64 bytes of every command (and of the whole packed output) are equal.
    first_mismatch : int or None
        The first step whose commands differ.
    """

    replayed: FloatArray
    recorded: FloatArray
    identical: bool
    outputs_identical: bool
    first_mismatch: int | None


def replay(recording: Recording, loop: Loop) -> ReplayResult:
    """Re-run ``loop`` (built from ``recording.config``) on the recorded measurements."""
    from pixelpath.record.operator import apply_call, decode_call

    cursor = _Cursor()
    source = RecordedSource(recording, cursor)
    actuator = CollectingActuator(recording, cursor)
    times = [jnum(d["t_s"]) for d in recording.ticks]
    if not times:
        raise ConfigError("recording: no loop steps to replay")
    calls: dict[int, list[Any]] = {}
    for doc in recording.operator:
        calls.setdefault(int(doc["k"]), []).append(decode_call(doc))

    def on_tick(k: int) -> None:
        cursor.at(k)
        for call in calls.get(k, ()):  # queued now, applied by step k first, as in the run
            apply_call(loop, call)

    run(loop, source, actuator, ReplayClock(times, on_tick=on_tick))
    recorded_all = recording.recorded_values()
    replayed_all = np.stack(actuator.values)
    if replayed_all.shape != recorded_all.shape:
        raise ConfigError(
            f"recording: the config builds a loop of {replayed_all.shape[1]} robots, "
            f"the recording has {recorded_all.shape[1]}"
        )
    rec = np.ascontiguousarray(recorded_all[..., :2])
    rep = np.ascontiguousarray(replayed_all[..., :2])
    same = rec.view(np.uint64) == rep.view(np.uint64)
    bad = np.flatnonzero(~same.reshape(len(same), -1).all(axis=-1))
    outputs_same = recorded_all.tobytes() == replayed_all.tobytes()
    return ReplayResult(rep, rec, bad.size == 0, outputs_same, int(bad[0]) if bad.size else None)
