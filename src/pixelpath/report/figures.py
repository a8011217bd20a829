"""Figures of a run (matplotlib, Agg backend; only reads results)."""

from __future__ import annotations

import io
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from pixelpath.io.atomic import atomic_write_bytes
from pixelpath.report.metrics import CONVERGED_PX

if TYPE_CHECKING:
    from pixelpath.sim.result import RunResult

__all__ = ["write_figures"]


def _plt() -> Any:
    import matplotlib

    matplotlib.use("Agg", force=True)
    import matplotlib.pyplot as plt

    return plt


def _save(fig: Any, path: Path) -> None:
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=110, bbox_inches="tight")
    atomic_write_bytes(path, buf.getvalue())


def path_figure(result: RunResult, path: Path) -> None:
    """The image plane (v down): image border, reference dashed, robot solid, start marked."""
    plt = _plt()
    s = result.scenario
    tr = result.trace
    w, h = s.width_px, s.height_px
    fig, ax = plt.subplots(figsize=(9, 9 * h / w + 0.6))
    ax.plot(
        [-0.5, w - 0.5, w - 0.5, -0.5, -0.5],
        [-0.5, -0.5, h - 0.5, h - 0.5, -0.5],
        color="0.3",
        lw=1.0,
        label="image border",
    )
    for i, poly in enumerate(s.obstacles):
        ax.fill(
            poly[:, 0],
            poly[:, 1],
            color="0.55",
            alpha=0.6,
            lw=0,
            label="obstacles" if i == 0 else None,
        )
    if s.path is not None:
        ref = s.path.point(np.linspace(0.0, s.path.s_max, 2000))
        wp = s.path.waypoints_px
        ax.plot(ref[:, 0], ref[:, 1], "--", color="tab:blue", lw=1.4, label="path", zorder=3)
        ax.plot(wp[:, 0], wp[:, 1], "x", color="k", ms=8, mew=2, label="waypoints", zorder=4)
    else:
        assert s.reference is not None
        ref = s.reference.sample()
        ax.plot(ref[:, 0], ref[:, 1], "--", color="tab:blue", lw=1.4, label="reference", zorder=3)
    ax.plot(tr["u_px"], tr["v_px"], "-", color="tab:red", lw=1.2, label="robot")
    ax.plot(tr["u_px"][0], tr["v_px"][0], "o", color="tab:red", ms=7, label="start")
    end_label = "arrival" if result.status == "arrived" else "end"
    ax.plot(
        tr["u_px"][-1],
        tr["v_px"][-1],
        "s",
        color="tab:red",
        ms=8,
        mfc="none",
        mew=1.5,
        label=end_label,
    )
    ax.set_xlim(-0.5 - 0.02 * w, w - 0.5 + 0.02 * w)
    ax.set_ylim(h - 0.5 + 0.02 * h, -0.5 - 0.02 * h)
    ax.set_aspect("equal")
    ax.set_xlabel("u [px]")
    ax.set_ylabel("v [px]")
    ax.set_title(f"Image plane — status: {result.status}")
    ax.legend(loc="upper left", bbox_to_anchor=(1.01, 1.0), fontsize=8, borderaxespad=0.0)
    _save(fig, path)
    plt.close(fig)


def speeds_figure(result: RunResult, path: Path) -> None:
    plt = _plt()
    tr = result.trace
    rob = result.scenario.config.robot
    fig, (a1, a2) = plt.subplots(2, 1, figsize=(9, 5.5), sharex=True)
    t = tr["t_s"]
    a1.step(t, tr["speed_mps"], where="post", color="tab:blue")
    a1.axhline(rob.max_speed_mps, ls=":", color="0.4", lw=1)
    a1.set_ylabel("speed [m/s]")
    a1.set_title("Commanded forward speed and turn rate")
    a2.step(t, tr["turn_radps"], where="post", color="tab:green")
    for y in (-rob.max_turn_radps, rob.max_turn_radps):
        a2.axhline(y, ls=":", color="0.4", lw=1)
    a2.set_ylabel("turn rate [rad/s]")
    a2.set_xlabel("t [s]")
    for ax in (a1, a2):
        ax.grid(alpha=0.3)
    _save(fig, path)
    plt.close(fig)


def error_figure(result: RunResult, path: Path, *, label: str = "image error") -> None:
    plt = _plt()
    tr = result.trace
    fig, ax = plt.subplots(figsize=(9, 4))
    err = np.maximum(tr["error_px"], 1e-3)
    ax.semilogy(tr["t_s"], err, color="tab:red", lw=1)
    ax.axhline(CONVERGED_PX, ls="--", color="0.4", lw=1, label=f"{CONVERGED_PX:g} px")
    conv = result.metrics.get("convergence_time_s")
    if conv is not None:
        ax.axvline(conv, ls=":", color="tab:blue", lw=1, label=f"converged at {conv:.1f} s")
    arrival = result.metrics.get("arrival_time_s")
    if arrival is not None:
        ax.axvline(arrival, ls="-.", color="tab:green", lw=1, label=f"arrived at {arrival:.1f} s")
    ax.set_xlabel("t [s]")
    ax.set_ylabel(f"{label} [px]")
    ax.set_title(f"{label.capitalize()} over time")
    ax.grid(alpha=0.3, which="both")
    ax.legend(fontsize=8)
    _save(fig, path)
    plt.close(fig)


def write_figures(result: RunResult, out_dir: Path) -> list[Path]:
    paths = [out_dir / "path.png", out_dir / "speeds.png", out_dir / "error.png"]
    path_figure(result, paths[0])
    speeds_figure(result, paths[1])
    label = "cross-track error" if result.scenario.path is not None else "image error"
    error_figure(result, paths[2], label=label)
    return paths
