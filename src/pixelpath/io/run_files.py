"""Writing run outputs: ``metrics.json``, ``trace.csv``, ``camera.json`` (formats in docs/outputs.md).

Every file is written to a temporary name in the same directory and renamed into place, so a reader
never sees a half-written file and an interrupted run leaves the previous file intact.
"""

from __future__ import annotations

import csv
import io
import json
import math
import os
from pathlib import Path
from typing import TYPE_CHECKING, Any

from pixelpath.errors import ConfigError
from pixelpath.io.atomic import atomic_write_text
from pixelpath.report.metrics import FORMAT_VERSION

if TYPE_CHECKING:
    from pixelpath.sim.result import RunResult

__all__ = ["camera_json", "ensure_out_dir", "trace_csv", "write_run_files"]


def ensure_out_dir(path: str | Path) -> Path:
    """Create the output directory (and parents); a clear error if that is impossible."""
    p = Path(path)
    if p.exists() and not p.is_dir():
        raise ConfigError(f"--out: {p} exists and is not a directory")
    try:
        p.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise ConfigError(f"--out: cannot create {p}: {exc.strerror}") from None
    if not os.access(p, os.W_OK):
        raise ConfigError(f"--out: {p} is not writable")
    return p


def _cell(x: float) -> str:
    return "" if math.isnan(x) else repr(float(x))


def trace_csv(result: RunResult) -> str:
    """``trace.csv``: one row per robot and frame, sorted by time then robot; ``robot`` second."""
    cols = result.trace.columns
    names = list(cols)
    buf = io.StringIO()
    writer = csv.writer(buf, lineterminator="\n")
    cameras = result.trace.camera.tolist()
    tail = ["camera"] if cameras else []  # with a camera network: the controlling camera
    writer.writerow([names[0], "robot", *names[1:], *tail])
    arrays = [cols[n].tolist() for n in names]
    robots = result.trace.robot.tolist()
    for k, (robot, row) in enumerate(zip(robots, zip(*arrays, strict=True), strict=True)):
        extra = [cameras[k]] if cameras else []
        writer.writerow([_cell(row[0]), robot, *(_cell(x) for x in row[1:]), *extra])
    return buf.getvalue()


def camera_json(result: RunResult) -> dict[str, Any]:
    s = result.scenario
    out: dict[str, Any] = {
        "format_version": FORMAT_VERSION,
        "width_px": s.width_px,
        "height_px": s.height_px,
        "ground_to_image": s.ground_to_image.tolist(),
    }
    if s.tracked_plane_to_image is not None:
        # rendered sensing tracks the marker centre, markers.height_m above the floor
        out["tracked_height_m"] = s.tracked_height_m
        out["tracked_to_image"] = s.tracked_plane_to_image.tolist()
    if s.camera is not None:
        c = s.camera
        out["pinhole"] = {
            "focal_px": c.focal_px,
            "height_m": c.height_m,
            "tilt_deg": c.tilt_deg,
            "yaw_deg": c.yaw_deg,
            "roll_deg": c.roll_deg,
        }
    if s.network is not None:  # [[cameras]]: every camera, and each robot's home camera
        out["cameras"] = [
            {
                "name": cam.name,
                "width_px": cam.width_px,
                "height_px": cam.height_px,
                "ground_to_image": cam.ground_to_image.tolist(),
            }
            for cam in s.network.cameras
        ]
        out["home_camera"] = {str(k): v for k, v in s.network.home.items()}
    return out


def write_run_files(result: RunResult, out_dir: Path) -> list[Path]:
    """Write the three data files; returns their paths."""
    written = []
    m = out_dir / "metrics.json"
    atomic_write_text(m, json.dumps(result.metrics, indent=2) + "\n")
    written.append(m)
    t = out_dir / "trace.csv"
    atomic_write_text(t, trace_csv(result))
    written.append(t)
    c = out_dir / "camera.json"
    atomic_write_text(c, json.dumps(camera_json(result), indent=2) + "\n")
    written.append(c)
    return written
