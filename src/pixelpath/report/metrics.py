"""Tracking metrics computed from a trace (pure numpy)."""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

import numpy as np

if TYPE_CHECKING:
    from pixelpath.sim.result import Trace

__all__ = [
    "CONVERGED_PX",
    "FORMAT_VERSION",
    "compute_metrics",
    "convergence_index",
    "safety_metrics",
]

FORMAT_VERSION = 1
CONVERGED_PX = 2.0


def convergence_index(error_px: np.ndarray, threshold_px: float = CONVERGED_PX) -> int | None:
    """First index after which the error stays below ``threshold_px`` (None if it never does)."""
    above = np.flatnonzero(~(error_px < threshold_px))
    if above.size == 0:
        return 0
    first = int(above[-1]) + 1
    return first if first < error_px.size else None


def _f(x: float | np.floating[Any]) -> float | None:
    x = float(x)
    return x if np.isfinite(x) else None


def compute_metrics(trace: Trace, status: str, dt_s: float) -> dict[str, Any]:
    """The ``metrics.json`` contents (see ``docs/outputs.md``)."""
    err = trace["error_px"]
    t = trace["t_s"]
    k = convergence_index(err)
    after = err[k:] if k is not None else np.array([])
    active = ~trace.probing
    return {
        "format_version": FORMAT_VERSION,
        "status": status,
        "duration_s": _f(t[-1] + dt_s),
        "frames": int(err.size),
        "rms_error_px": _f(np.sqrt(np.mean(err**2))),
        "max_error_px": _f(err.max()),
        "convergence_time_s": _f(t[k]) if k is not None else None,
        "rms_error_after_convergence_px": _f(np.sqrt(np.mean(after**2))) if after.size else None,
        "max_error_after_convergence_px": _f(after.max()) if after.size else None,
        "final_error_px": _f(err[-1]),
        "saturated_fraction": _f(np.mean(trace.saturated[active])) if active.any() else 0.0,
        "max_speed_mps": _f(np.abs(trace["speed_mps"]).max()),
        "max_turn_radps": _f(np.abs(trace["turn_radps"]).max()),
        "measurement_fraction": _f(np.mean(np.isfinite(trace["u_meas_px"]))),
    }


def safety_metrics(correction: np.ndarray, infeasible_frames: int) -> dict[str, Any]:
    """One robot's safety-filter interventions, from its trace's ``safety_correction`` column.

    ``safety_interventions``: frames in which the filter changed its command; ``safety_correction_max``
    and ``safety_correction_mean`` (over those frames): the size of the change in units of the input
    limits (docs/safety.md); ``safety_infeasible``: frames in which it had to stop the robot.

    >>> m = safety_metrics(np.array([0.0, 0.5, 1.5, 0.0]), 0)
    >>> m["safety_interventions"], m["safety_correction_max"], m["safety_correction_mean"]
    (2, 1.5, 1.0)
    """
    corr = np.asarray(correction, dtype=np.float64)
    on = corr > 0
    return {
        "safety_interventions": int(np.count_nonzero(on)),
        "safety_correction_max": _f(corr[on].max()) if on.any() else 0.0,
        "safety_correction_mean": _f(corr[on].mean()) if on.any() else 0.0,
        "safety_infeasible": int(infeasible_frames),
    }
