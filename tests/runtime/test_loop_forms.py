"""The loop's one-robot float form and its array form give the same results (to ~1e-12 px)."""

from __future__ import annotations

import numpy as np
import pytest

from pixelpath.records import LoopOutput, Measurement
from pixelpath.runtime import run
from pixelpath.scenario import load_example, parse_scenario
from pixelpath.sim.world import loop_from_scenario, prepare


def _record(scenario: object) -> list[tuple[float, list[Measurement]]]:
    """What the camera delivered to the loop in a simulated run, frame by frame."""
    sim = prepare(scenario)  # type: ignore[arg-type]
    frames: list[tuple[float, list[Measurement]]] = []

    class Tap:
        def read(self, t_s: float, predicted_px: np.ndarray) -> list[Measurement]:
            m = sim.world.read(t_s, predicted_px)
            frames.append((t_s, m))
            return m

    run(sim.loop, Tap(), sim.world, sim.clock, until=sim.world.done)
    return frames


def _replay(
    scenario: object, frames: list[tuple[float, list[Measurement]]], batched: bool
) -> list[LoopOutput]:
    loop = loop_from_scenario(scenario, scenario.exact_image_model())  # type: ignore[attr-defined]
    if batched:
        loop = type(loop)(
            loop.specs,
            loop.model,
            dt_s=loop.dt_s,
            observer=loop.observer_spec,
            supervisor=loop.supervisor.config,
            batched=True,
        )
    return [loop.step(t, m) for t, m in frames]


CASES = {
    "demo path": lambda: load_example("demo"),
    "circle": lambda: load_example("circle"),
    "figure8 with latency": lambda: load_example("figure8"),
    "stanley with dropout": lambda: parse_scenario(
        {
            "reference": {
                "kind": "waypoints",
                "waypoints_px": [[200, 300], [600, 250], [1000, 400]],
            },
            "robot": {"start_px": [180, 330], "heading_deg": 0},
            "controller": {"kind": "stanley"},
            "sensing": {"dropout": 0.2, "latency_s": 0.05},
            "run": {"duration_s": 40},
        },
        "stanley",
    ),
    "ekf, actuator errors, latency and dropout": lambda: parse_scenario(
        {
            "reference": {
                "kind": "waypoints",
                "waypoints_px": [[200, 300], [600, 250], [1000, 400]],
            },
            "robot": {"start_px": [180, 330], "heading_deg": 0, "actuator": "realistic"},
            "observer": {"kind": "ekf"},
            "sensing": {"dropout": 0.2, "latency_s": 0.05},
            "run": {"duration_s": 40},
        },
        "ekf",
    ),
    "ekf on a circle": lambda: parse_scenario(
        {
            "reference": {"kind": "circle", "radius_px": 120.0},
            "robot": {"actuator": "realistic", "lag_s": 0.05},
            "observer": {"kind": "ekf"},
            "run": {"duration_s": 20},
        },
        "ekf circle",
    ),
}


@pytest.mark.parametrize("case", sorted(CASES))
def test_float_and_array_forms_agree(case: str) -> None:
    scenario = CASES[case]()
    frames = _record(scenario)
    fast = _replay(scenario, frames, batched=False)
    slow = _replay(scenario, frames, batched=True)
    assert len(fast) == len(slow) > 100
    for a, b in zip(fast, slow, strict=True):
        assert a.state == b.state
        np.testing.assert_allclose(a.reference_px, b.reference_px, rtol=0, atol=1e-9)
        np.testing.assert_allclose(
            a.estimate.position_px, b.estimate.position_px, rtol=0, atol=1e-9
        )
        np.testing.assert_allclose(a.command.speed_mps, b.command.speed_mps, rtol=0, atol=1e-12)
        np.testing.assert_allclose(a.command.turn_radps, b.command.turn_radps, rtol=0, atol=1e-9)
        assert [e.kind for e in a.events] == [e.kind for e in b.events]
        assert a.probing.tolist() == b.probing.tolist() and a.halted.tolist() == b.halted.tolist()
    ref = np.array([o.reference_px[0] for o in fast]) - np.array([o.reference_px[0] for o in slow])
    assert np.nanmax(np.abs(ref)) <= 1e-10
