"""``pixelpath export REC.mcap --out DIR``: a recording's ``trace.csv``, ``metrics.json`` and figures.

The files have the formats of ``pixelpath sim`` (``docs/outputs.md``), with what a live run knows:
there is no ground truth, so ``x_m``, ``y_m`` and ``heading_rad`` are empty and ``u_px``, ``v_px``
are the observer's estimate; ``error_px`` is the estimate's cross-track distance to the path for a
waypoint task, its distance to the reference point otherwise. ``metrics.json`` holds the metrics of
each robot (``robots``) and the recording's counts. Figures: ``path.png`` (image plane) and
``speeds.png`` (commands).
"""

from __future__ import annotations

import argparse
import io
import json
from pathlib import Path
from typing import Any, cast

import numpy as np

from pixelpath.cli._console import EXIT_OK

__all__ = ["add_export_parser", "export_recording"]


def add_export_parser(sub: Any) -> None:
    p = sub.add_parser(
        "export",
        help="write a recording's trace.csv, metrics.json and figures",
        description="Write trace.csv, metrics.json, path.png and speeds.png of a pixelpath run "
        "recording (docs/live.md).",
    )
    p.add_argument("recording", metavar="REC.mcap")
    p.add_argument("--out", required=True, metavar="DIR", help="output folder (created)")
    p.add_argument("--no-figures", action="store_true", help="only the data files")
    p.set_defaults(func=_cmd_export)


class _TraceOnly:
    def __init__(self, trace: Any) -> None:
        self.trace = trace


def export_recording(path: str | Path, out_dir: Path, *, figures: bool = True) -> list[Path]:
    """Write the export files of the recording at ``path`` into ``out_dir``; returns their paths."""
    import tomllib

    from pixelpath.io.atomic import atomic_write_bytes, atomic_write_text
    from pixelpath.io.run_files import trace_csv
    from pixelpath.live.build import live_tasks
    from pixelpath.live.config import parse_live_config
    from pixelpath.record.replay import read_recording
    from pixelpath.report.metrics import compute_metrics
    from pixelpath.runtime import PathTask
    from pixelpath.sim.result import TRACE_COLUMNS, Trace

    rec = read_recording(path)
    config = parse_live_config(tomllib.loads(rec.config["config_toml"]), "recorded config")
    size = rec.config.get("image_size_px") or [1280, 720]
    tasks = live_tasks(config, (int(size[0]), int(size[1])))
    values = rec.recorded_values()  # (K, R, 11)
    robots = [str(r["robot"]) for r in rec.outputs[0]["robots"]] if rec.outputs else []
    t = np.array([float(o["t_s"]) for o in rec.outputs])
    flags = np.array(
        [[[r["saturated"], r["probing"]] for r in o["robots"]] for o in rec.outputs], dtype=bool
    ).reshape(len(t), len(robots), 2)
    states = [[r["state"] for r in o["robots"]] for o in rec.outputs]
    dt = rec.dt_s if np.isfinite(rec.dt_s) else 1.0 / 30.0
    traces = []
    per_robot: dict[str, Any] = {}
    nan = np.full(len(t), np.nan)
    for i, name in enumerate(robots):
        v = values[:, i, :]
        est = v[:, 2:4]
        task = tasks.get(name)
        if isinstance(task, PathTask):
            err = np.asarray(task.path.closest(est).distance_px, dtype=float)
        else:
            err = np.linalg.norm(est - v[:, 6:8], axis=-1)
        cols = dict.fromkeys(TRACE_COLUMNS, nan)
        cols.update(
            t_s=t,
            u_px=v[:, 2],
            v_px=v[:, 3],
            u_meas_px=v[:, 8],
            v_meas_px=v[:, 9],
            u_ref_px=v[:, 6],
            v_ref_px=v[:, 7],
            speed_mps=v[:, 0],
            turn_radps=v[:, 1],
            error_px=err,
        )
        tr = Trace(
            {k: np.asarray(c, dtype=float) for k, c in cols.items()},
            flags[:, i, 0],
            flags[:, i, 1],
            np.full(len(t), name, dtype=object),
        )
        traces.append(tr)
        final = states[-1][i] if states else "idle"
        status = "arrived" if final == "arrived" else "completed"
        m = compute_metrics(tr, status, dt) if len(t) else {"status": status}
        m["final_state"] = final
        per_robot[name] = m
    out_dir.mkdir(parents=True, exist_ok=True)
    metrics = {
        "source": "recording",
        "steps": len(t),
        "frames": sum(1 for d in rec.ticks if d["frame"]),
        "events": len(rec.events),
        "robots": per_robot,
    }
    written = []
    p = out_dir / "metrics.json"
    atomic_write_text(p, json.dumps(metrics, indent=2) + "\n")
    written.append(p)
    if traces:
        p = out_dir / "trace.csv"
        atomic_write_text(p, trace_csv(cast(Any, _TraceOnly(Trace.merge(traces)))))
        written.append(p)
    if figures and traces:
        for name, draw in (("path.png", _path_figure), ("speeds.png", _speeds_figure)):
            buf = io.BytesIO()
            fig = draw(traces, tasks, size)
            fig.savefig(buf, format="png", dpi=100)
            atomic_write_bytes(out_dir / name, buf.getvalue())
            written.append(out_dir / name)
    return written


def _path_figure(traces: list[Any], tasks: dict[str, Any], size: list[int]) -> Any:
    from matplotlib.figure import Figure

    from pixelpath.runtime import PathTask

    fig = Figure(figsize=(8, 8 * size[1] / size[0] + 0.5))
    ax = fig.subplots()
    for tr in traces:
        name = tr.robots[0]
        task = tasks.get(name)
        if isinstance(task, PathTask):
            p = task.path.point(np.linspace(0, task.path.s_max, 200))
            ax.plot(p[:, 0], p[:, 1], "--", lw=1, color="0.5")
        ax.plot(tr["u_px"], tr["v_px"], lw=1.5, label=f"{name} (estimate)")
    ax.set_xlim(0, size[0])
    ax.set_ylim(size[1], 0)
    ax.set_aspect("equal")
    ax.set_xlabel("u [px]")
    ax.set_ylabel("v [px]")
    ax.legend(fontsize=8)
    ax.set_title("Image plane: paths (dashed) and estimated tracks")
    return fig


def _speeds_figure(traces: list[Any], tasks: dict[str, Any], size: list[int]) -> Any:
    from matplotlib.figure import Figure

    fig = Figure(figsize=(9, 5))
    a1, a2 = fig.subplots(2, 1, sharex=True)
    for tr in traces:
        a1.step(tr["t_s"], tr["speed_mps"], where="post", lw=1, label=tr.robots[0])
        a2.step(tr["t_s"], tr["turn_radps"], where="post", lw=1)
    a1.set_ylabel("speed [m/s]")
    a2.set_ylabel("turn rate [rad/s]")
    a2.set_xlabel("t [s]")
    a1.legend(fontsize=8)
    a1.set_title("Commanded forward speed and turn rate")
    return fig


def _cmd_export(args: argparse.Namespace) -> int:
    from pixelpath.io.run_files import ensure_out_dir

    out = ensure_out_dir(args.out)
    files = export_recording(args.recording, out, figures=not args.no_figures)
    for f in files:
        print(f)
    return EXIT_OK
