"""Shared checks of a written run: the trace's ground truth and the robot limits."""

from __future__ import annotations

import csv
import json
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from pixelpath.geometry import Homography
from pixelpath.io.run_files import write_run_files
from pixelpath.sim.dynamics import step_unicycle
from pixelpath.sim.world import TRACE_COLUMNS, RunResult

Trace = dict[str, np.ndarray]


def read_trace(path: Path) -> tuple[list[str], Trace]:
    """trace.csv as its header and float columns (empty cells are NaN)."""
    with path.open(newline="") as fh:
        rows = list(csv.reader(fh))
    header, body = rows[0], rows[1:]
    cols = {
        name: np.array([float(r[i]) if r[i] != "" else np.nan for r in body])
        for i, name in enumerate(header)
        if name != "robot"
    }
    if "robot" in header:
        cols["robot"] = np.array([r[header.index("robot")] for r in body], dtype=object)
    return header, cols


def check_written_trace(result: RunResult, out_dir: Path) -> tuple[list[str], Trace]:
    """Write the run's files and check what a reader of them can check.

    Each logged pose projects to the logged true image position through camera.json's
    ground_to_image; the next pose is the exact unicycle step of this row's command; rows are one
    camera period apart; no limit is exceeded (speed, turn rate, and acceleration from rest).
    """
    scenario = result.scenario
    write_run_files(result, out_dir)
    header, tr = read_trace(out_dir / "trace.csv")
    assert header[0] == "t_s" and header[1] == "robot"
    assert [h for h in header if h != "robot"][: len(TRACE_COLUMNS)] == list(TRACE_COLUMNS)
    cam = json.loads((out_dir / "camera.json").read_text())
    g = Homography(np.array(cam["ground_to_image"]))
    dt = 1.0 / scenario.config.sensing.rate_hz
    pose = np.stack([tr["x_m"], tr["y_m"], tr["heading_rad"]], axis=-1)
    np.testing.assert_allclose(
        g.apply(pose[:, :2]), np.stack([tr["u_px"], tr["v_px"]], -1), rtol=0, atol=1e-9
    )
    nxt = step_unicycle(pose[:-1], tr["speed_mps"][:-1], tr["turn_radps"][:-1], dt)
    np.testing.assert_allclose(nxt, pose[1:], rtol=0, atol=1e-9)
    np.testing.assert_allclose(np.diff(tr["t_s"]), dt, rtol=1e-9)
    rob = scenario.config.robot
    assert np.all(tr["speed_mps"] >= 0.0)
    assert np.all(tr["speed_mps"] <= rob.max_speed_mps + 1e-9)
    assert np.all(np.abs(tr["turn_radps"]) <= rob.max_turn_radps + 1e-9)
    dv = np.diff(np.concatenate([[0.0], tr["speed_mps"]]))
    assert np.all(np.abs(dv) / dt <= rob.max_accel_mps2 + 1e-9)
    return header, tr


@pytest.fixture
def trace_checker() -> Callable[[RunResult, Path], tuple[list[str], Any]]:
    """:func:`check_written_trace`, for tests in this folder."""
    return check_written_trace


@pytest.fixture
def trace_reader() -> Callable[[Path], tuple[list[str], Any]]:
    """:func:`read_trace`, for tests in this folder."""
    return read_trace
