"""Issue 9 §1/§2/§5: hostile scenario values are refused with the field named, in one short line;
whatever is accepted runs to finite commands within the limits."""

from __future__ import annotations

import copy
import math
import tomllib
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from pixelpath.errors import ConfigError, PixelpathError
from pixelpath.scenario import example_text, load_scenario, parse_scenario

CIRCLE = tomllib.loads(example_text("circle"))
WAYPOINTS = tomllib.loads(example_text("waypoints"))


def _with(base: dict[str, Any], table: str, key: str, value: Any) -> dict[str, Any]:
    doc = copy.deepcopy(base)
    doc.setdefault(table, {})[key] = value
    return doc


@pytest.mark.parametrize(
    ("table", "key", "value", "field"),
    [
        # the examples quoted in issue 9
        ("controller", "damping", 1e308, "controller.damping: must be <= 10"),
        ("sensing", "noise_px", 1e308, "sensing.noise_px: must be <= 100"),
        ("sensing", "rate_hz", 1e-300, "sensing.rate_hz: must be >= 1"),
        ("camera", "focal_px", 1e-300, "camera.focal_px: must be >= 1"),
        ("camera", "focal_px", 1e300, "camera.focal_px: must be <= 1e+06"),
        ("controller", "natural_freq_radps", 1e308, "controller.natural_freq_radps"),
        ("robot", "max_speed_mps", 1e308, "robot.max_speed_mps: must be <= 20"),
        ("robot", "max_accel_mps2", 5e-324, "robot.max_accel_mps2: must be >= 0.001"),
        ("controller", "min_speed_mps", 1e-300, "controller.min_speed_mps"),
        ("robot", "heading_deg", 1e308, "robot.heading_deg"),
        ("reference", "radius_px", 1e308, "reference.radius_px"),
        ("reference", "period_s", 1e-300, "reference.period_s"),
        ("observer", "accel_noise_px_s2", 1e308, "observer.accel_noise_px_s2"),
        ("run", "seed", 2**70, "run.seed"),
        # found by the fuzzer below: a height of 2e-154 m was blamed on a singular homography
        ("camera", "height_m", 2.2e-154, "camera.height_m: must be >= 0.001"),
    ],
)
def test_absurd_values_are_refused_with_the_field_named(
    table: str, key: str, value: Any, field: str
) -> None:
    with pytest.raises(ConfigError, match=field.replace("+", r"\+")) as info:
        parse_scenario(_with(CIRCLE, table, key, value), source="s.toml")
    assert "\n" not in str(info.value)


def test_waypoint_speed_of_1e_300_px_s_is_refused() -> None:
    """Issue 9: 'a rate of 1e-300 px/s' was accepted."""
    with pytest.raises(ConfigError, match=r"reference\.speed_px_s: must be >= 0\.01"):
        parse_scenario(_with(WAYPOINTS, "reference", "speed_px_s", 1e-300))
    with pytest.raises(ConfigError, match=r"reference\.waypoints_px\[1\]\[0\]"):
        parse_scenario(_with(WAYPOINTS, "reference", "waypoints_px", [[0, 0], [1e308, 5]]))


def test_an_obstacle_with_100k_vertices_is_refused() -> None:
    """Issue 9 §4: an obstacle with 100k vertices took 5 GB."""
    ring = [[100 + 50 * math.cos(a), 100 + 50 * math.sin(a)] for a in np.linspace(0, 6, 100_000)]
    doc = copy.deepcopy(CIRCLE)
    doc["obstacles"] = [{"polygon_px": ring}]
    with pytest.raises(ConfigError, match=r"obstacles\[0\]\.polygon_px: must have at most 1000"):
        parse_scenario(doc)


def test_a_100k_character_value_gives_a_short_line() -> None:
    """Issue 9: a 100,000-character ``kind`` produced a 100 KB error line."""
    with pytest.raises(ConfigError) as info:
        parse_scenario(_with(CIRCLE, "reference", "kind", "k" * 100_000))
    assert len(str(info.value)) < 300 and "chars)" in str(info.value)


def test_deep_toml_nesting_is_one_line(tmp_path: Path) -> None:
    """Issue 9: deep nesting raised RecursionError inside the TOML parser."""
    path = tmp_path / "deep.toml"
    path.write_text("a = " + "[" * 50_000 + "]" * 50_000 + "\n")
    with pytest.raises(ConfigError, match="nested too deeply"):
        load_scenario(path)
    path.write_text("a = " + "{b = " * 3000 + "1" + "}" * 3000 + "\n")
    with pytest.raises(ConfigError, match=r"deep\.toml"):
        load_scenario(path)


_LEAVES = [
    (table, key)
    for base in (CIRCLE, WAYPOINTS)
    for table, body in base.items()
    if isinstance(body, dict)
    for key, value in body.items()
    if isinstance(value, int | float) and not isinstance(value, bool)
]
_VALUES = st.one_of(
    st.floats(allow_nan=True, allow_infinity=True),
    st.sampled_from([0.0, -1.0, 1e308, -1e308, 1e-300, 5e-324, 1e6, 1e20]),
    st.integers(-(2**70), 2**70),
)


@settings(max_examples=80, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(st.sampled_from(_LEAVES), _VALUES, st.sampled_from(["circle", "waypoints"]))
def test_scenario_value_fuzz(leaf: tuple[str, str], value: float, base: str) -> None:
    """Any number in any numeric field: a Scenario, or a one-line PixelpathError naming a field."""
    doc = _with(CIRCLE if base == "circle" else WAYPOINTS, leaf[0], leaf[1], value)
    try:
        parse_scenario(doc, source="f.toml")
    except PixelpathError as exc:
        text = str(exc)
        assert "\n" not in text and len(text) < 300 and text.startswith("f.toml")
