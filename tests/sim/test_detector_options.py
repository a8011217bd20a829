"""``[detector]``: the rendered sensor's detector options, windowed detection on by default."""

from __future__ import annotations

import numpy as np
import pytest

from pixelpath.errors import ConfigError
from pixelpath.scenario import parse_scenario
from pixelpath.sim.vision_sensing import RenderedSensor
from pixelpath.vision.detect import MarkerDetector
from pixelpath.vision.windowed import WindowedDetector

BASE = {
    "reference": {"kind": "circle", "radius_px": 120},
    "sensing": {"mode": "rendered"},
    "run": {"duration_s": 2},
}


def _sensor(**detector: object) -> RenderedSensor:
    doc = {**BASE, "detector": detector} if detector else BASE
    scenario = parse_scenario(doc, "s")
    return RenderedSensor.from_scenario(scenario, reference_rng=np.random.default_rng(0))


def test_windowed_by_default_and_only_the_robots_ids_allowed() -> None:
    sensor = _sensor()
    assert isinstance(sensor.detector, WindowedDetector)
    full = _sensor(windowed=False).detector
    assert isinstance(full, MarkerDetector)
    assert full.config.allowed_ids == frozenset({0})


def test_options_reach_the_detector() -> None:
    det = _sensor(windowed=False, refine="contour", error_correction_rate=0.3).detector
    assert isinstance(det, MarkerDetector)
    assert det.config.refine == "contour" and det.config.error_correction_rate == 0.3


@pytest.mark.parametrize(
    ("options", "field"),
    [
        ({"adaptive_window_min_px": 4}, "detector.adaptive_window_min_px"),
        ({"full_every": 0}, "detector.full_every"),
    ],
)
def test_bad_options_name_the_field(options: dict[str, object], field: str) -> None:
    with pytest.raises(ConfigError, match=field.replace(".", r"\.")):
        _sensor(**options)
