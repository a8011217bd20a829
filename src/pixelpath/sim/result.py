"""What a closed-loop run produces: the per-frame :class:`Trace` and the :class:`RunResult`.

Defined apart from :mod:`pixelpath.sim.world` (which makes them) so that what reads them (metrics,
figures, the run files) need not import the simulator.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray

from pixelpath.calibration import MotionTrack
from pixelpath.scenario import Scenario
from pixelpath.sim.calibration_run import ExcitationRun

__all__ = ["TRACE_COLUMNS", "RunResult", "Trace"]

FloatArray = NDArray[np.float64]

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


@dataclass(frozen=True, slots=True)
class Trace:
    """One row per camera frame (see ``docs/outputs.md``). Arrays of shape (K,)."""

    columns: dict[str, FloatArray]
    saturated: NDArray[np.bool_]
    probing: NDArray[np.bool_]

    def __len__(self) -> int:
        return len(self.columns["t_s"])

    def __getitem__(self, name: str) -> FloatArray:
        return self.columns[name]


@dataclass(frozen=True, slots=True)
class RunResult:
    scenario: Scenario
    status: str
    trace: Trace
    metrics: dict[str, Any] = field(default_factory=dict)
    wall_time_s: float = 0.0
    excitation: ExcitationRun | None = None  # the calibration drive, with source = "motion"

    def motion_track(self) -> MotionTrack:
        """What the camera saw and what was commanded: the calibration drive if there was one,
        otherwise the task itself (the ``pixelpath calibrate motion`` input format)."""
        if self.excitation is not None:
            return self.excitation.track
        tr = self.trace
        meas = np.stack([tr["u_meas_px"], tr["v_meas_px"]], axis=-1)
        return MotionTrack(tr["t_s"], meas, tr["speed_mps"], tr["turn_radps"])
