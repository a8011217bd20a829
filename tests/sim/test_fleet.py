"""Several robots in one view: the fleet example, analytic and through the vision stack."""

from __future__ import annotations

import copy
import tomllib
from typing import Any

import pytest

from pixelpath.scenario import example_text, parse_scenario
from pixelpath.sim.world import simulate


def _fleet(scale: float = 1.0, **sensing: Any) -> dict[str, Any]:
    """The fleet example, optionally in a smaller image (every pixel quantity scaled)."""
    doc = tomllib.loads(example_text("fleet"))
    cam = doc["camera"]
    cam["width_px"] = round(cam["width_px"] * scale)
    cam["height_px"] = round(cam["height_px"] * scale)
    cam["focal_px"] *= scale
    for r in doc["robots"]:
        r["start_px"] = [c * scale for c in r["start_px"]]
        ref = r["reference"]
        ref["waypoints_px"] = [[c * scale for c in p] for p in ref["waypoints_px"]]
        ref["speed_px_s"] *= scale
    doc["sensing"].update(sensing)
    if scale < 1.0:  # keep the markers comfortably detectable in the smaller image
        doc["markers"] = {"size_m": 0.12, "height_m": 0.05, "body_radius_m": 0.15}
    return doc


def _alone(doc: dict[str, Any], i: int) -> dict[str, Any]:
    solo = copy.deepcopy(doc)
    solo["robots"] = [doc["robots"][i]]
    return solo


def test_the_fleet_example_arrives_with_one_row_per_robot_and_frame() -> None:
    result = simulate(parse_scenario(_fleet(), "fleet"))
    assert result.status == "arrived"
    assert result.statuses == {n: "arrived" for n in ("ada", "bob", "cyd", "dot")}
    assert set(result.metrics["robots"]) == {"ada", "bob", "cyd", "dot"}
    assert result.metrics["arrived"] == 4 and result.metrics["collisions"] == []
    tr = result.trace
    assert tr.robots == ("ada", "bob", "cyd", "dot")
    # rows sorted by time, then robot (in the scenario's order)
    t = tr["t_s"]
    assert all(t[k] <= t[k + 1] for k in range(len(t) - 1))
    first = [str(r) for r in tr.robot[:4]]
    assert first == ["ada", "bob", "cyd", "dot"]
    for name, m in result.metrics["robots"].items():
        assert m["rms_error_after_convergence_px"] < 0.4, name


@pytest.mark.slow
def test_fleet_through_the_vision_stack_tracks_as_well_as_each_robot_alone() -> None:
    doc = _fleet(scale=0.5, mode="rendered")
    fleet = simulate(parse_scenario(doc, "fleet"))
    assert fleet.status == "arrived", fleet.statuses
    for i, r in enumerate(doc["robots"]):
        alone = simulate(parse_scenario(_alone(doc, i), "alone"))
        assert alone.status == "arrived"
        together = fleet.metrics["robots"][r["name"]]["rms_error_after_convergence_px"]
        solo = alone.metrics["rms_error_after_convergence_px"]
        assert together <= 1.5 * solo, (r["name"], together, solo)


def test_robot_robot_contact_is_a_collision_with_whom() -> None:
    doc = _fleet()
    # send bob down onto cyd's lane: their paths cross
    doc["robots"][1]["reference"]["waypoints_px"] = [
        [150, 300],
        [430, 330],
        [700, 470],
        [1150, 460],
    ]
    doc["robots"][2]["reference"]["waypoints_px"] = [
        [150, 470],
        [440, 460],
        [700, 470],
        [1150, 300],
    ]
    safe = simulate(parse_scenario(doc, "crossing"))  # the safety filter is on by default
    assert safe.metrics["collisions"] == [], safe.statuses
    assert safe.metrics["min_separation_m"] >= safe.metrics["safety"]["radius_m"]
    doc["safety"] = {"enabled": False}
    result = simulate(parse_scenario(doc, "crossing"))
    assert result.status == "collided"
    assert result.statuses["bob"] == "collided" and result.statuses["cyd"] == "collided"
    assert result.metrics["robots"]["bob"]["collided_with"] == "cyd"
    assert result.metrics["robots"]["cyd"]["collided_with"] == "bob"
    assert result.statuses["ada"] == "arrived" and result.statuses["dot"] == "arrived"
    # the collided robots were stopped at once, and logged no further rows
    bob = result.trace.for_robot("bob")
    assert bob["speed_mps"][-1] == 0.0


@pytest.mark.parametrize(
    ("change", "expected"),
    [
        (lambda d: d["robots"][1].update(name="ada"), "robots[1].name: 'ada' is already"),
        (lambda d: d["robots"][1].update(marker_id=1), "robots[1].marker_id: 1 is already used"),
        (lambda d: d["robots"][1].update(start_px=[112, 152]), "robots[1]: starts"),
        (lambda d: d.update(robot={"start_px": [1, 2]}), "give [robot] + [reference]"),
        (
            lambda d: d["robots"][2]["reference"].update(speed_px_s=-1),
            "robots[2].reference.speed_px_s",
        ),
        (lambda d: d["robots"][0].update(marker_id=50), "robots[0].marker_id: must be < 50"),
    ],
)
def test_bad_fleets_name_the_robot(change: Any, expected: str) -> None:
    from pixelpath.errors import ConfigError

    doc = _fleet()
    change(doc)
    with pytest.raises(ConfigError) as err:
        parse_scenario(doc, "fleet")
    assert expected in str(err.value)
