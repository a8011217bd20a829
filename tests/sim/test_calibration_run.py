"""`[calibration] source = "motion"`: excitation, calibration, then the task with the estimate."""

from __future__ import annotations

import tomllib
from typing import Any

import pytest

from pixelpath.errors import CalibrationError
from pixelpath.scenario import example_text, parse_scenario
from pixelpath.sim.world import simulate


def _scenario(name: str, **sections: dict[str, Any]) -> Any:
    d = tomllib.loads(example_text(name))
    for key, value in sections.items():
        d.setdefault(key, {}).update(value)
    return parse_scenario(d)


@pytest.mark.parametrize(("name", "duration"), [("circle", 60.0), ("demo", 120.0)])
def test_motion_calibration_closed_loop_within_20_percent_of_exact(
    name: str, duration: float
) -> None:
    exact = simulate(_scenario(name, run={"duration_s": duration})).metrics
    est = simulate(
        _scenario(name, run={"duration_s": duration}, calibration={"source": "motion"})
    ).metrics
    assert est["status"] == exact["status"]
    assert est["calibration_method"] == "motion"
    assert est["calibration_speed_error"] < 0.02  # largest relative speed error over the image
    assert est["rms_error_after_convergence_px"] <= 1.2 * exact["rms_error_after_convergence_px"]
    assert est["convergence_time_s"] is not None


def test_exact_run_has_no_calibration_metrics() -> None:
    m = simulate(_scenario("circle", run={"duration_s": 5.0})).metrics
    assert "calibration_speed_error" not in m


def test_a_too_short_excitation_is_lengthened_to_the_shortest_that_excites_everything() -> None:
    s = _scenario(
        "circle", run={"duration_s": 2.0}, calibration={"source": "motion", "duration_s": 1.0}
    )
    r = simulate(s)
    assert r.excitation is not None
    assert r.excitation.track.duration_s > 5.0
    assert r.metrics["calibration_speed_error"] < 0.05


def test_no_detections_during_the_excitation_is_refused() -> None:
    s = _scenario(
        "circle",
        run={"duration_s": 5.0},
        sensing={"dropout": 1.0},
        calibration={"source": "motion"},
    )
    with pytest.raises(CalibrationError):
        simulate(s)


def test_calibration_start_near_the_border_is_refused() -> None:
    s = _scenario(
        "circle",
        run={"duration_s": 5.0},
        calibration={"source": "motion", "start_px": [5.0, 5.0]},
    )
    with pytest.raises(CalibrationError, match="free floor"):
        simulate(s)
