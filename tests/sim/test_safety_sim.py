"""The safety filter in the simulator: swaps through the shared loop, judged on the true poses.

N robots on a circle drive to the opposite points (``pixelpath.scenarios.make.swap_toml``), with
0.5 px noise and 2 frames of latency. Must hold: no collision, the true separation never below the
safety radius, every robot arrives; without the filter the same scenario collides. N = 2, 4, 8 here,
16 marked slow; N = 40 runs in ``benchmarks/bench_safety.py --sim`` (about a minute).
"""

from __future__ import annotations

import time
import tomllib

import pytest

from pixelpath.scenario import load_example, parse_scenario
from pixelpath.scenarios.make import crossing_toml, swap_toml
from pixelpath.sim.world import simulate


def _run(text: str, *, safety: bool = True) -> tuple[dict, float, dict[str, str]]:
    data = tomllib.loads(text)
    data.setdefault("safety", {})["enabled"] = safety
    scenario = parse_scenario(data)
    t0 = time.perf_counter()
    result = simulate(scenario)
    return result.metrics, time.perf_counter() - t0, result.statuses


def _check(text: str, n: int, *, compare: bool = True) -> None:
    m, wall, statuses = _run(text)
    radius = m["safety"]["radius_m"]
    last = max(r["arrival_time_s"] or float("nan") for r in m["robots"].values())
    line = (
        f"\nswap N={n}: min separation {m['min_separation_m']:.4f} m = "
        f"{m['min_separation_m'] / radius:.3f} x radius; arrived {m['arrived']}/{n}, the last at "
        f"{last:.1f} s; interventions {m['safety']['interventions']}, infeasible "
        f"{m['safety']['infeasible']}; wall {wall:.1f} s"
    )
    if compare:
        bare, _, _ = _run(text, safety=False)
        line += f" (no filter: collided at {bare['duration_s']:.1f} s, {bare['collisions']})"
        assert bare["collisions"], "the scenario must collide without the filter"
    print(line)
    assert m["collisions"] == []
    assert m["min_separation_m"] >= radius
    assert m["safety"]["below_radius_frames"] == 0
    assert all(s == "arrived" for s in statuses.values()), statuses
    assert m["safety"]["infeasible"] == 0


@pytest.mark.parametrize("n", [2, 4])
def test_swap_small(n: int) -> None:
    _check(swap_toml(n), n)


def test_swap_8_example() -> None:
    _check(load_example_text("swap"), 8, compare=False)


@pytest.mark.slow
def test_swap_8_other_seed_and_16() -> None:
    _check(swap_toml(8, seed=3), 8, compare=False)
    _check(swap_toml(16), 16, compare=False)


@pytest.mark.slow
def test_swap_4_rendered() -> None:
    _check(swap_toml(4, rendered=True), 4, compare=False)


def test_crossing_keeps_the_robots_apart() -> None:
    m, _, _ = _run(crossing_toml())
    assert m["collisions"] == []
    assert m["min_separation_m"] >= m["safety"]["radius_m"]
    assert m["safety"]["interventions"] > 0


def load_example_text(name: str) -> str:
    from pixelpath.scenario import example_text

    return example_text(name)


def test_shipped_examples_are_the_generated_ones() -> None:
    from pixelpath.scenario import example_text

    assert example_text("swap") == swap_toml(8)
    assert example_text("crossing") == crossing_toml()
    s = load_example("swap")
    assert len(s.robots) == 8 and s.safety_on


def test_interventions_in_trace_and_metrics() -> None:
    scenario = parse_scenario(tomllib.loads(swap_toml(2, duration_s=20.0)))
    result = simulate(scenario)
    corr = result.trace["safety_correction"]
    per = result.metrics["robots"]
    assert (corr > 0).sum() == sum(m["safety_interventions"] for m in per.values()) > 0
    for name, m in per.items():
        rows = result.trace.for_robot(name)["safety_correction"]
        assert m["safety_correction_max"] == pytest.approx(rows.max())
        assert m["min_separation_m"] >= scenario.safety_config().radius_m  # type: ignore[union-attr]
