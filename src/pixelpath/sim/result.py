"""What a closed-loop run produces: the per-frame :class:`Trace` and the :class:`RunResult`.

Defined apart from :mod:`pixelpath.sim.world` (which makes them) so that what reads them (metrics,
figures, the run files) need not import the simulator.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray

from pixelpath._types import FloatArray
from pixelpath.calibration import MotionTrack
from pixelpath.scenario import Scenario
from pixelpath.sim.calibration_run import ExcitationRun

__all__ = ["STATUS_ORDER", "TRACE_COLUMNS", "RunResult", "Trace", "overall_status"]


TRACE_COLUMNS = (
    "t_s",
    "x_m",
    "y_m",
    "heading_rad",
    "u_px",
    "v_px",
    "u_meas_px",
    "v_meas_px",
    "u_ref_px",
    "v_ref_px",
    "speed_mps",
    "turn_radps",
    "error_px",
)


#: Run statuses from the worst to the best; a run of several robots has the worst of theirs.
STATUS_ORDER = (
    "collided",
    "left_view",
    "tracking_lost",
    "missed_goal",
    "timeout",
    "completed",
    "arrived",
)


def overall_status(statuses: list[str]) -> str:
    """The status of a run of several robots: the worst of theirs (:data:`STATUS_ORDER`)."""
    return min(statuses, key=lambda s: STATUS_ORDER.index(s) if s in STATUS_ORDER else -1)


@dataclass(frozen=True, slots=True)
class Trace:
    """One row per robot and camera frame, sorted by time then robot (``docs/outputs.md``).

    ``columns`` are float arrays of shape (K,); ``robot`` (K,) names each row's robot;
    ``camera`` (K,) the camera controlling it (with a camera network; empty otherwise).
    """

    columns: dict[str, FloatArray]
    saturated: NDArray[np.bool_]
    probing: NDArray[np.bool_]
    robot: NDArray[np.object_] = field(default_factory=lambda: np.zeros(0, dtype=object))
    camera: NDArray[np.object_] = field(default_factory=lambda: np.zeros(0, dtype=object))

    def __post_init__(self) -> None:
        if len(self.robot) != len(self.saturated):
            object.__setattr__(self, "robot", np.full(len(self.saturated), "robot", dtype=object))

    def __len__(self) -> int:
        return len(self.columns["t_s"])

    def __getitem__(self, name: str) -> FloatArray:
        return self.columns[name]

    @property
    def robots(self) -> tuple[str, ...]:
        """The robots, in the order of their first row."""
        return tuple(str(r) for r in dict.fromkeys(self.robot.tolist()))

    def for_robot(self, robot: str) -> Trace:
        """The rows of one robot."""
        sel = self.robot == robot
        return Trace(
            {k: v[sel] for k, v in self.columns.items()},
            self.saturated[sel],
            self.probing[sel],
            self.robot[sel],
            self.camera[sel] if len(self.camera) else self.camera,
        )

    @classmethod
    def merge(cls, traces: list[Trace]) -> Trace:
        """One trace of several robots' traces, rows sorted by time then robot (stable)."""
        if len(traces) == 1:
            return traces[0]
        names = list(traces[0].columns)
        t = np.concatenate([tr["t_s"] for tr in traces])
        which = np.concatenate([np.full(len(tr), i) for i, tr in enumerate(traces)])
        order = np.lexsort((which, t))
        columns = {}
        for name in names:
            parts = [tr.columns.get(name, np.full(len(tr), np.nan)) for tr in traces]
            columns[name] = np.concatenate(parts)[order]
        return cls(
            columns,
            np.concatenate([tr.saturated for tr in traces])[order],
            np.concatenate([tr.probing for tr in traces])[order],
            np.concatenate([tr.robot for tr in traces])[order],
            np.concatenate([tr.camera for tr in traces])[order]
            if all(len(tr.camera) == len(tr) for tr in traces)
            else np.zeros(0, dtype=object),
        )


@dataclass(frozen=True, slots=True)
class RunResult:
    scenario: Scenario
    status: str
    trace: Trace
    metrics: dict[str, Any] = field(default_factory=dict)
    wall_time_s: float = 0.0
    excitation: ExcitationRun | None = None  # the calibration drive, with source = "motion"
    statuses: dict[str, str] = field(default_factory=dict)  # per robot

    def motion_track(self) -> MotionTrack:
        """What the camera saw and what was commanded: the calibration drive if there was one,
        otherwise the task itself, of the first robot (the ``pixelpath calibrate motion`` input
        format)."""
        if self.excitation is not None:
            return self.excitation.track
        tr = self.trace.for_robot(self.trace.robots[0]) if len(self.trace) else self.trace
        meas = np.stack([tr["u_meas_px"], tr["v_meas_px"]], axis=-1)
        return MotionTrack(tr["t_s"], meas, tr["speed_mps"], tr["turn_radps"])
