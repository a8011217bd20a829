"""Closed-loop runs of the simulator: the acceptance criteria of the core issue, with real numbers.

Observed when these tests were written (30 Hz, 0.5 px noise, 60 s):
* circle example: converged (< 2 px for good) at 5.7 s, RMS after convergence 0.263 px;
* ellipse / figure8 examples: 6.8 s / 0.234 px and 7.4 s / 0.240 px;
* latency 0.1 s + dropout 0.3, tilt 0–45° with yaw and roll: converged at 4.8–7.0 s, RMS after
  convergence 0.297–0.303 px; over 30 random cameras and seeds 0.25–0.32 px (RMS over [30, 60] s
  0.19–0.28 px).
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from pixelpath.scenario import Scenario, load_example, parse_scenario
from pixelpath.sim.world import TRACE_COLUMNS, RunResult, simulate


def _circle(**sections: dict[str, Any]) -> Scenario:
    """A circle run (radius 150 px round the image centre, 30 s period), overridable per section."""
    data: dict[str, Any] = {
        "camera": {"tilt_deg": 20.0, "yaw_deg": 10.0, "roll_deg": 2.0},
        "robot": {"start_px": [640, 360], "heading_deg": 90},
        "reference": {"kind": "circle", "center_px": [640, 360], "radius_px": 150, "period_s": 30},
        "sensing": {"noise_px": 0.5},
        "run": {"duration_s": 60, "seed": 0},
    }
    for key, value in sections.items():
        data[key] = {**data.get(key, {}), **value}
    return parse_scenario(data, source="test")


def _tail_rms(result: RunResult, after_s: float) -> float:
    t, err = result.trace["t_s"], result.trace["error_px"]
    return float(np.sqrt(np.mean(err[t >= after_s] ** 2)))


@pytest.mark.parametrize("name", ["circle", "ellipse", "figure8"])
def test_builtin_examples_converge(name: str) -> None:
    result = simulate(load_example(name))
    m = result.metrics
    assert result.status == "completed"
    assert m["duration_s"] == pytest.approx(result.scenario.config.run.duration_s)
    assert m["convergence_time_s"] is not None and m["convergence_time_s"] < 15.0
    assert m["rms_error_after_convergence_px"] <= 0.4
    assert m["max_error_after_convergence_px"] < 2.0
    assert _tail_rms(result, 30.0) <= 0.4
    if name == "circle":
        # the start is the circle's centre: 150 px off
        assert result.trace["error_px"][0] == pytest.approx(150.0, abs=1e-6)
        assert m["max_speed_mps"] <= result.scenario.config.robot.max_speed_mps


@pytest.mark.parametrize(
    ("tilt", "yaw", "roll"),
    [
        (0.0, 0.0, 0.0),
        (0.0, 60.0, -10.0),
        (15.0, -30.0, 5.0),
        (30.0, 120.0, 10.0),
        (45.0, -135.0, -15.0),
    ],
)
def test_converges_with_latency_and_dropout(tilt: float, yaw: float, roll: float) -> None:
    scenario = _circle(
        camera={"tilt_deg": tilt, "yaw_deg": yaw, "roll_deg": roll},
        sensing={"latency_s": 0.1, "dropout": 0.3, "lost_after_s": 0.5},
    )
    result = simulate(scenario)
    m = result.metrics
    assert result.status == "completed"
    assert m["measurement_fraction"] == pytest.approx(0.7, abs=0.05)
    assert m["convergence_time_s"] is not None and m["convergence_time_s"] < 15.0
    assert m["rms_error_after_convergence_px"] <= 0.6
    assert _tail_rms(result, 30.0) <= 0.6


def test_no_measurements_means_tracking_lost_and_no_motion() -> None:
    result = simulate(_circle(sensing={"dropout": 1.0}))
    tr = result.trace
    assert result.status == "tracking_lost"
    assert result.metrics["status"] == "tracking_lost"
    assert np.all(np.isnan(tr["u_meas_px"]))
    assert tr["speed_mps"][-1] == 0.0 and tr["turn_radps"][-1] == 0.0
    # never tracked, so never commanded: the robot stays exactly where it started
    assert np.all(tr["speed_mps"] == 0.0)
    np.testing.assert_array_equal(tr["x_m"], tr["x_m"][0])
    np.testing.assert_array_equal(tr["y_m"], tr["y_m"][0])
    # it gives up right after lost_after_s (0.2 s)
    assert 0.2 < tr["t_s"][-1] <= 0.2 + 2.0 / 30.0


def test_losing_the_track_mid_run_stops_the_robot_at_once() -> None:
    """dropout 1.0 after a good start is not configurable; a short lost_after_s with heavy dropout
    is: a gap of 2 frames at 90 % dropout comes quickly."""
    result = simulate(_circle(sensing={"dropout": 0.9, "lost_after_s": 0.05}, run={"seed": 3}))
    tr = result.trace
    assert result.status == "tracking_lost"
    assert tr["speed_mps"][-1] == 0.0 and tr["turn_radps"][-1] == 0.0
    assert len(tr) < 60 * 30


def test_leaving_the_view_stops_the_robot() -> None:
    # 8 px below the top edge, heading up the image (no yaw), and a probe that drives 0.1 m straight
    scenario = _circle(
        camera={"tilt_deg": 0.0, "yaw_deg": 0.0, "roll_deg": 0.0},
        robot={"start_px": [640, 8], "heading_deg": 90},
    )
    result = simulate(scenario)
    tr = result.trace
    assert result.status == "left_view"
    assert tr["speed_mps"][-1] == 0.0 and tr["turn_radps"][-1] == 0.0
    assert tr["v_px"][-1] < -0.5  # the last row is the one outside the image
    assert np.all(tr["v_px"][:-1] >= -0.5)
    assert tr["t_s"][-1] < 1.0  # still in the probe
    assert result.metrics["final_error_px"] == pytest.approx(tr["error_px"][-1])


@pytest.mark.parametrize(
    "sections",
    [
        {
            "sensing": {"latency_s": 0.1, "dropout": 0.3, "lost_after_s": 0.5},
            "run": {"duration_s": 30},
        },
        # 100 Hz with no probe: the speed floor (0.02 m/s) is more than one step of acceleration
        {
            "sensing": {"rate_hz": 100},
            "controller": {"probe_duration_s": 0.0},
            "run": {"duration_s": 15},
        },
        # a fast reference that hits the turn-rate and acceleration limits while converging
        {
            "robot": {"max_turn_radps": 1.0, "max_accel_mps2": 0.3, "start_px": [300, 600]},
            "reference": {"period_s": 15},
            "run": {"duration_s": 30},
        },
    ],
    ids=["latency-dropout", "100hz-no-probe", "limits"],
)
def test_trace_is_consistent_and_within_limits(
    sections: dict[str, Any], tmp_path: Path, trace_checker: Any
) -> None:
    scenario = _circle(**sections)
    result = simulate(scenario)
    assert result.status == "completed"
    header, tr = trace_checker(result, tmp_path)  # poses, commands and limits (conftest.py)
    assert header == ["t_s", "robot", *TRACE_COLUMNS[1:]]
    dt = 1.0 / scenario.config.sensing.rate_hz
    # the error column is the distance from the true position to the reference
    err = np.hypot(tr["u_px"] - tr["u_ref_px"], tr["v_px"] - tr["v_ref_px"])
    np.testing.assert_allclose(tr["error_px"], err, rtol=1e-12, atol=1e-12)
    # measurements: empty cells exactly where a frame was dropped, else within noise of the truth
    meas = np.stack([tr["u_meas_px"], tr["v_meas_px"]], -1)
    seen = ~np.isnan(meas[:, 0])
    np.testing.assert_array_equal(seen, ~np.isnan(meas[:, 1]))
    assert result.metrics["measurement_fraction"] == pytest.approx(seen.mean())
    # a measurement arriving at row k was captured latency_s earlier: here a whole number of rows
    lag = round(scenario.config.sensing.latency_s / dt)
    true_px = np.stack([tr["u_px"], tr["v_px"]], -1)
    captured = np.concatenate([np.repeat(true_px[:1], lag, axis=0), true_px[: len(true_px) - lag]])
    resid = (meas - captured)[seen]
    assert np.std(resid) == pytest.approx(scenario.config.sensing.noise_px, rel=0.1)
    assert abs(float(np.mean(resid))) < 0.05
    if lag:
        assert 0.6 < seen.mean() < 0.8
        # ... and not of the robot's position at the arrival time
        assert np.std((meas - true_px)[seen]) > 1.5 * scenario.config.sensing.noise_px
    if "robot" in sections:
        assert result.metrics["saturated_fraction"] > 0.0  # the limits were really exercised
        assert np.abs(tr["turn_radps"]).max() == pytest.approx(scenario.config.robot.max_turn_radps)


def test_same_seed_same_trace_different_seed_different_trace() -> None:
    sections = {
        "sensing": {"dropout": 0.2, "latency_s": 0.05},
        "run": {"duration_s": 10, "seed": 7},
    }
    a = simulate(_circle(**sections)).trace
    b = simulate(_circle(**sections)).trace
    for name in TRACE_COLUMNS:
        np.testing.assert_array_equal(a[name], b[name])
    np.testing.assert_array_equal(a.saturated, b.saturated)
    c = simulate(_circle(sensing=sections["sensing"], run={"duration_s": 10, "seed": 8})).trace
    assert not np.array_equal(np.isnan(a["u_meas_px"]), np.isnan(c["u_meas_px"]))
    assert not np.allclose(a["x_m"], c["x_m"])


def test_metrics_follow_the_trace() -> None:
    result = simulate(_circle(run={"duration_s": 20}))
    tr, m = result.trace, result.metrics
    err = tr["error_px"]
    assert m["frames"] == len(tr) == 600
    assert m["rms_error_px"] == pytest.approx(math.sqrt(np.mean(err**2)))
    assert m["max_error_px"] == pytest.approx(err.max())
    k = int(np.flatnonzero(err >= 2.0)[-1]) + 1
    assert m["convergence_time_s"] == pytest.approx(tr["t_s"][k])
    assert m["rms_error_after_convergence_px"] == pytest.approx(math.sqrt(np.mean(err[k:] ** 2)))
    assert m["max_speed_mps"] == pytest.approx(np.abs(tr["speed_mps"]).max())
