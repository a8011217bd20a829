"""What the CLI shows and parses: the rich summary table, the lazy progress bar, argparse types."""

from __future__ import annotations

import argparse
import time
from typing import Any

__all__ = [
    "EXIT_BAD_INPUT",
    "EXIT_INTERNAL",
    "EXIT_OK",
    "LazyProgress",
    "bounded_float",
    "fmt",
    "metrics_rows",
    "positive_float",
    "positive_int",
    "summary",
]

#: Exit codes (re-exported by :mod:`pixelpath.cli`): success, internal error (a bug), bad input.
EXIT_OK, EXIT_INTERNAL, EXIT_BAD_INPUT = 0, 1, 2


class LazyProgress:
    """A progress bar that only appears once a run has taken more than a second."""

    def __init__(self, description: str, enabled: bool) -> None:
        self.description = description
        self.enabled = enabled
        self.started = time.perf_counter()
        self._progress: Any = None
        self._task: Any = None

    def __call__(self, fraction: float) -> None:
        if not self.enabled:
            return
        if self._progress is None:
            if time.perf_counter() - self.started < 1.0 or fraction >= 1.0:
                return
            from rich.progress import BarColumn, Progress, TimeRemainingColumn

            self._progress = Progress(
                "[progress.description]{task.description}",
                BarColumn(),
                "[progress.percentage]{task.percentage:>3.0f}%",
                TimeRemainingColumn(),
                transient=True,
            )
            self._progress.start()
            self._task = self._progress.add_task(self.description, total=1.0)
        self._progress.update(self._task, completed=fraction)

    def close(self) -> None:
        if self._progress is not None:
            self._progress.stop()


def summary(title: str, rows: list[tuple[str, str]]) -> None:
    from rich.console import Console
    from rich.table import Table

    table = Table(title=title, show_header=False, title_justify="left")
    table.add_column("metric", style="bold")
    table.add_column("value", justify="right")
    for k, v in rows:
        table.add_row(k, v)
    Console().print(table)


def robots_table(title: str, per_robot: dict[str, dict[str, Any]]) -> None:
    """One row per robot: status, arrival, errors after convergence (several robots only)."""
    from rich.console import Console
    from rich.table import Table

    table = Table(title=title, title_justify="left")
    for col in (
        "robot",
        "status",
        "arrival",
        "RMS after conv.",
        "max after conv.",
        "collided with",
    ):
        table.add_column(col, justify="left" if col in ("robot", "status") else "right")
    for name, m in per_robot.items():
        table.add_row(
            name,
            str(m["status"]),
            fmt(m.get("arrival_time_s"), " s", 2),
            fmt(m.get("rms_error_after_convergence_px"), " px"),
            fmt(m.get("max_error_after_convergence_px"), " px"),
            str(m.get("collided_with", "")),
        )
    Console().print(table)


def fmt(value: Any, unit: str = "", digits: int = 3) -> str:
    if value is None:
        return "—"
    if isinstance(value, float):
        return f"{value:.{digits}f}{unit}"
    return f"{value}{unit}"


def metrics_rows(metrics: dict[str, Any]) -> list[tuple[str, str]]:
    rows = [
        ("status", str(metrics["status"])),
        ("duration", fmt(metrics["duration_s"], " s", 2)),
        ("convergence time (< 2 px)", fmt(metrics["convergence_time_s"], " s", 2)),
        ("RMS error after convergence", fmt(metrics["rms_error_after_convergence_px"], " px")),
        ("max error after convergence", fmt(metrics["max_error_after_convergence_px"], " px")),
        ("final error", fmt(metrics["final_error_px"], " px")),
        ("RMS error (whole run)", fmt(metrics["rms_error_px"], " px", 2)),
        ("saturated fraction", fmt(metrics["saturated_fraction"], "", 3)),
        ("max speed", fmt(metrics["max_speed_mps"], " m/s")),
        ("max turn rate", fmt(metrics["max_turn_radps"], " rad/s")),
    ]
    if "arrival_time_s" in metrics:
        rows[2:2] = [
            ("arrival time", fmt(metrics["arrival_time_s"], " s", 2)),
            ("distance to goal at the end", fmt(metrics["final_goal_distance_px"], " px")),
        ]
        rows[4:4] = [("(errors are cross-track distances to the path)", "")]
    if "slowest_limit" in metrics:
        rows.append(
            (
                "slowest stretch of the speed profile",
                f"{metrics['slowest_speed_px_s']:.1f} px/s ({metrics['slowest_speed_mps']:.3f} m/s) "
                f"at arc {metrics['slowest_from_arc_px']:.0f}-{metrics['slowest_to_arc_px']:.0f} px,"
                f" {metrics['slowest_limit']} limit (cruise {metrics['cruise_speed_px_s']:.1f} px/s)",
            )
        )
    if "min_obstacle_clearance_px" in metrics:
        rows.append(("min obstacle clearance", fmt(metrics["min_obstacle_clearance_px"], " px", 1)))
    if "calibration_speed_error" in metrics:
        rows.append(
            (
                f"calibration ({metrics['calibration_method']}): speed error",
                f"{100 * metrics['calibration_speed_error']:.2f} % (predicted "
                f"{100 * metrics['calibration_predicted_speed_error']:.2f} %)",
            )
        )
    return rows


def positive_float(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"must be a number, got {text[:40]!r}") from None
    if not (value > 0 and value <= 1e6):
        raise argparse.ArgumentTypeError(f"must be > 0 and <= 1e6, got {text[:40]}")
    return value


def bounded_float(lo: float, hi: float) -> Any:
    """An argparse type: a number in ``[lo, hi]`` (the message echoes at most 40 characters)."""

    def parse(text: str) -> float:
        try:
            value = float(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"must be a number, got {text[:40]!r}") from None
        if not lo <= value <= hi:
            raise argparse.ArgumentTypeError(f"must be in [{lo:g}, {hi:g}], got {text[:40]}")
        return value

    return parse


def positive_int(text: str) -> int:
    if not (text.isascii() and text.strip().isdigit() and len(text.strip()) <= 12):
        raise argparse.ArgumentTypeError(f"must be an integer 1..1e12, got {text[:40]!r}")
    value = int(text)
    if value < 1:
        raise argparse.ArgumentTypeError(f"must be >= 1, got {value}")
    return value
