"""``pixelpath demo`` (the showcase) and ``pixelpath sim --example waypoints``.

Measured when written (2 cores): ``main(["demo", ...])`` 2.3–2.8 s in process (simulation 0.9 s, the
rest figures and the matplotlib import); the ``pixelpath demo`` console script 3–4 s end to end.
"""

from __future__ import annotations

import contextlib
import csv
import io
import itertools
import json
import os
import shutil
import struct
import subprocess
import sys
import time
import zlib
from pathlib import Path

import pytest

from pixelpath.cli import main
from pixelpath.io.outputs import MARKER

FILES = ["camera.json", "error.png", "metrics.json", "path.png", "speeds.png", "trace.csv"]
LIMIT_S = 10.0


def _time_limit() -> float:
    """10 s, stretched in proportion when the machine is busier than its core count."""
    load = os.getloadavg()[0] if hasattr(os, "getloadavg") else 0.0
    return LIMIT_S * max(1.0, load / (os.cpu_count() or 1))


def _png_size(path: Path) -> tuple[int, int]:
    data = path.read_bytes()
    assert data[:8] == b"\x89PNG\r\n\x1a\n"
    pos, kinds = 8, []
    while pos < len(data):
        (length,) = struct.unpack(">I", data[pos : pos + 4])
        kind, body = data[pos + 4 : pos + 8], data[pos + 8 : pos + 8 + length]
        (crc,) = struct.unpack(">I", data[pos + 8 + length : pos + 12 + length])
        assert zlib.crc32(kind + body) == crc, kind
        kinds.append(kind)
        if kind == b"IHDR":
            size = struct.unpack(">II", body[:8])
        pos += 12 + length
    assert kinds[0] == b"IHDR" and kinds[-1] == b"IEND" and b"IDAT" in kinds
    return size


@pytest.fixture(scope="module")
def demo_run(tmp_path_factory: pytest.TempPathFactory) -> tuple[int, Path, str, float]:
    out = tmp_path_factory.mktemp("demo") / "out"
    buf = io.StringIO()
    started = time.perf_counter()
    with contextlib.redirect_stdout(buf):
        code = main(["demo", "--out", str(out)])
    return code, out, buf.getvalue(), time.perf_counter() - started


def test_demo_succeeds_quickly(demo_run: tuple[int, Path, str, float]) -> None:
    code, _, stdout, elapsed = demo_run
    assert code == 0
    assert elapsed < _time_limit(), f"pixelpath demo took {elapsed:.1f} s"
    assert "demo finished in" in stdout and "open path.png first" in stdout
    assert "arrival time" in stdout and "min obstacle clearance" in stdout


def test_demo_writes_the_outputs(demo_run: tuple[int, Path, str, float]) -> None:
    _, out, _, _ = demo_run
    assert sorted(p.name for p in out.iterdir() if p.name != MARKER) == FILES
    for name in ("path.png", "speeds.png", "error.png"):
        w, h = _png_size(out / name)
        assert w > 200 and h > 200
    metrics = json.loads((out / "metrics.json").read_text())
    assert metrics["status"] == "arrived"
    assert metrics["controller"] == "flatness"
    assert metrics["final_goal_distance_px"] <= 3.0
    assert metrics["min_obstacle_clearance_px"] > 0.0
    assert metrics["arrival_time_s"] == pytest.approx(metrics["duration_s"])
    assert metrics["rms_error_after_convergence_px"] <= 0.3
    with (out / "trace.csv").open(newline="") as fh:
        rows = list(csv.reader(fh))
    assert rows[0][-1] == "progress_px" and rows[0][0] == "t_s"
    assert len(rows) == 1 + metrics["frames"]
    progress = [float(r[-1]) for r in rows[1:]]
    assert all(b >= a for a, b in itertools.pairwise(progress))
    camera = json.loads((out / "camera.json").read_text())
    assert camera["pinhole"]["yaw_deg"] == 5.0 and camera["pinhole"]["roll_deg"] == 1.0


def test_the_demo_console_script_end_to_end(tmp_path: Path) -> None:
    script = shutil.which("pixelpath", path=str(Path(sys.executable).parent))
    cmd = [script] if script else [sys.executable, "-m", "pixelpath.cli"]
    started = time.perf_counter()
    # --quiet: nothing on stdout or stderr on success
    proc = subprocess.run(
        [*cmd, "demo", "--out", str(tmp_path), "--quiet"],
        capture_output=True,
        text=True,
        timeout=120,
        check=False,
    )
    elapsed = time.perf_counter() - started
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout == "" and proc.stderr == ""
    assert elapsed < _time_limit(), f"pixelpath demo took {elapsed:.1f} s"
    assert sorted(p.name for p in tmp_path.iterdir() if p.name != MARKER) == FILES
    assert json.loads((tmp_path / "metrics.json").read_text())["status"] == "arrived"


def test_sim_example_waypoints(tmp_path: Path) -> None:
    buf = io.StringIO()
    with contextlib.redirect_stdout(buf):
        code = main(["sim", "--example", "waypoints", "--out", str(tmp_path)])
    assert code == 0
    assert sorted(p.name for p in tmp_path.iterdir() if p.name != MARKER) == FILES
    metrics = json.loads((tmp_path / "metrics.json").read_text())
    assert metrics["status"] == "arrived"
    assert metrics["final_goal_distance_px"] <= 3.0
    assert "min_obstacle_clearance_px" not in metrics  # no obstacles in this example
    assert metrics["path_length_px"] > 0.0
    assert "arrival time" in buf.getvalue()
