"""The safety filter in the simulator: swaps through the shared loop, judged on the true poses.

N robots on a circle drive to the opposite points (``pixelpath.scenarios.make.swap_toml``), with
0.5 px noise and 2 frames of latency. Must hold: no collision, the true separation never below the
safety radius, every robot arrives; without the filter the same scenario collides. N = 2, 4, 8 here,
rendered sensing with N = 4 marked slow; N = 16 and 40 (minutes each) run in
``benchmarks/bench_safety.py --sim 16 40 --sim-duration 300`` (docs/safety.md §6 has the numbers).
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


def _check(text: str, n: int, *, compare: bool = True, arrive: bool = True) -> None:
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
    if arrive:
        assert all(s == "arrived" for s in statuses.values()), statuses
        assert m["safety"]["infeasible"] == 0


@pytest.mark.parametrize("n", [2, 4])
def test_swap_small(n: int) -> None:
    _check(swap_toml(n), n)


def test_swap_8_example() -> None:
    _check(load_example_text("swap"), 8, compare=False)


@pytest.mark.slow
def test_swap_4_rendered() -> None:
    _check(swap_toml(4, rendered=True), 4, compare=False)


def test_crossing_keeps_the_robots_apart() -> None:
    m, _, statuses = _run(crossing_toml())
    assert m["collisions"] == []
    assert m["min_separation_m"] >= m["safety"]["radius_m"]
    assert m["safety"]["interventions"] > 0
    assert all(s == "arrived" for s in statuses.values()), statuses  # none left beside its goal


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


# ------------------------------------------------------------------ [safety] in scenarios
def _doc(n: int, **safety: object) -> dict:
    data = tomllib.loads(swap_toml(max(n, 2), duration_s=5.0))
    data["robots"] = data["robots"][:n]
    if safety:
        data["safety"] = safety
    else:
        data.pop("safety")
    return data


def test_safety_defaults_on_with_several_robots_off_with_one() -> None:
    from pixelpath.scenario import parse_scenario

    assert parse_scenario(_doc(2)).safety_on
    one = parse_scenario(_doc(1))
    assert not one.safety_on and one.safety_config() is None
    assert parse_scenario(_doc(1, enabled=True)).safety_on
    assert not parse_scenario(_doc(3, enabled=False)).safety_on
    cfg = parse_scenario(_doc(2)).safety_config()
    assert cfg is not None
    assert cfg.radius_m == pytest.approx(2 * 0.1 + 0.05)  # from markers.body_radius_m
    assert cfg.deadlock_turn_radps > 0 and cfg.deadlock_wait_s > 0


def test_safety_margin_grows_with_noise_and_latency() -> None:
    from pixelpath.scenario import parse_scenario

    def margin(noise: float, latency: float) -> tuple[float, float]:
        d = _doc(2)
        d["sensing"].update(noise_px=noise, latency_s=latency)
        cfg = parse_scenario(d).safety_config()
        assert cfg is not None
        return cfg.estimate_margin_px, cfg.estimate_margin_m

    base = margin(0.5, 0.0)
    assert margin(1.0, 0.0)[0] > base[0]
    assert margin(0.5, 0.1)[0] > base[0] and margin(0.5, 0.1)[1] > base[1]
    d = _doc(2, estimate_margin_px=0.0, estimate_margin_m=0.0)
    cfg = parse_scenario(d).safety_config()
    assert cfg is not None and cfg.estimate_margin_px == 0.0 and cfg.estimate_margin_m == 0.0


@pytest.mark.parametrize(
    ("tie_break", "turn", "wait"),
    [
        ("both", True, True),
        ("right_hand", True, False),
        ("priority", False, True),
        ("none", False, False),
    ],
)
def test_tie_break_selects_the_rules(tie_break: str, turn: bool, wait: bool) -> None:
    from pixelpath.scenario import parse_scenario

    cfg = parse_scenario(_doc(2, tie_break=tie_break)).safety_config()
    assert cfg is not None
    assert (cfg.deadlock_turn_radps > 0) == turn and (cfg.deadlock_wait_s > 0) == wait


@pytest.mark.parametrize(
    ("safety", "expected"),
    [
        ({"radius_m": 0.15}, "safety.radius_m: must be >= 2 x markers.body_radius_m"),
        ({"radius_m": -1.0}, "safety.radius_m"),
        ({"range_m": 0.3}, "safety.range_m"),
        ({"bogus": 1}, "safety.bogus"),
        ({"tie_break": "left"}, "safety.tie_break"),
        ({"barrier_gain_per_s": 100.0}, "safety.barrier_gain_per_s"),
    ],
)
def test_bad_safety_tables_name_the_field(safety: dict, expected: str) -> None:
    from pixelpath.errors import ConfigError
    from pixelpath.scenario import parse_scenario

    with pytest.raises(ConfigError, match=expected.replace(".", r"\.")) as err:
        parse_scenario(_doc(2, **safety))
    assert "\n" not in str(err.value)
