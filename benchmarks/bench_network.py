"""The corridor across three cameras against one wide camera, and the commands at the hand-offs.

    python benchmarks/bench_network.py [--seeds 5] [--rendered] [--json out.json]

For each seed, runs the built-in ``corridor`` (three cameras, hand-offs) and its single-view
equivalent (:func:`pixelpath.sim.network_metrics.single_view_equivalent`: one straight-down
camera wide enough for the whole corridor, same height and focal length, hence the same floor
distance per pixel, the same pixel noise, the same floor waypoints and mean floor speed). Prints:

* RMS floor cross-track after 5 s [mm] of both, and their ratio (issue 15: <= 1.3);
* per hand-off: the change of the commanded speed and turn rate from the frame before to the frame
  after, beside the frame-to-frame changes of steady driving away from hand-offs (median, 95th and
  99th percentile, max) and the hand-off's rank among them (the percentile it sits at);
* the number of hand-offs (2 = each boundary once: no flapping) and arrivals.

``--rendered`` closes both loops through rendered frames and the marker detector instead (every
camera renders its own frame; slow: minutes per seed). Medians over the seeds. The machine's load is printed (the runs are not timed for speed).
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import tomllib
from typing import Any

import numpy as np

from pixelpath.scenario import example_text, parse_scenario
from pixelpath.sim.network_metrics import floor_cross_track_m, handoff_jumps, single_view_equivalent
from pixelpath.sim.world import simulate


def _rms_mm(result: Any) -> float:
    e = floor_cross_track_m(result)
    return float(1000.0 * np.sqrt(np.mean(e[result.trace["t_s"] > 5.0] ** 2)))


def _rank(value: float, steps: np.ndarray) -> float:
    """The percentile of ``value`` among ``steps`` (100: larger than every one)."""
    return float(100.0 * np.mean(steps < value))


def run_seed(seed: int, *, rendered: bool = False) -> dict[str, Any]:
    doc = tomllib.loads(example_text("corridor"))
    doc["run"]["seed"] = seed
    if rendered:
        doc["sensing"]["mode"] = "rendered"
    s = parse_scenario(doc, f"corridor seed {seed}")
    r = simulate(s)
    rw = simulate(single_view_equivalent(s))
    j = handoff_jumps(r)
    return {
        "seed": seed,
        "arrived": r.status == "arrived",
        "wide_arrived": rw.status == "arrived",
        "handoffs": [f"{a}->{b}" for a, b in j.pairs],
        "rms_mm": _rms_mm(r),
        "wide_rms_mm": _rms_mm(rw),
        "speed_jump_mps": j.speed_jump_mps.tolist(),
        "turn_jump_radps": j.turn_jump_radps.tolist(),
        "speed_rank_pct": [_rank(x, j.speed_steps_mps) for x in j.speed_jump_mps],
        "turn_rank_pct": [_rank(x, j.turn_steps_radps) for x in j.turn_jump_radps],
        "speed_steps_pct": np.percentile(j.speed_steps_mps, [50, 95, 99, 100]).tolist(),
        "turn_steps_pct": np.percentile(j.turn_steps_radps, [50, 95, 99, 100]).tolist(),
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, default=5)
    ap.add_argument("--rendered", action="store_true", help="rendered frames and the detector")
    ap.add_argument("--json", metavar="PATH", help="also write the per-seed numbers here")
    args = ap.parse_args()
    load = os.getloadavg()[0]
    rows = [run_seed(seed, rendered=args.rendered) for seed in range(args.seeds)]
    med = statistics.median

    sensing = "rendered" if args.rendered else "analytic"
    print(f"corridor (3 cameras) vs one wide camera, {sensing}, {args.seeds} seeds (medians)")
    print(f"{'':<34} {'corridor':>10} {'one camera':>11} {'ratio':>7} {'target':>8}")
    a, b = med(r["rms_mm"] for r in rows), med(r["wide_rms_mm"] for r in rows)
    ratios = [r["rms_mm"] / r["wide_rms_mm"] for r in rows]
    print(
        f"{'RMS floor cross-track after 5 s':<34} {a:>8.3f}mm {b:>9.3f}mm {med(ratios):>7.2f} {'<= 1.3':>8}"
    )
    print(f"{'worst seed ratio':<34} {'':>10} {'':>11} {max(ratios):>7.2f}")
    print(
        f"{'arrived':<34} {sum(r['arrived'] for r in rows):>10d} "
        f"{sum(r['wide_arrived'] for r in rows):>11d}"
    )
    pairs = {tuple(r["handoffs"]) for r in rows}
    print(f"{'hand-offs (every seed)':<34} {' | '.join(' '.join(p) for p in pairs)}")
    print()
    print("commands at the hand-offs vs frame-to-frame changes of steady driving (medians)")
    header = f"{'':<26} {'hand-off 1':>11} {'hand-off 2':>11} {'p50':>9} {'p95':>9} {'p99':>9} {'max':>9}"
    print(header)
    for key, steps, unit in (
        ("speed_jump_mps", "speed_steps_pct", "m/s"),
        ("turn_jump_radps", "turn_steps_pct", "rad/s"),
    ):
        n_h = min(len(r[key]) for r in rows)
        jumps = [med(r[key][k] for r in rows) for k in range(n_h)]
        pct = [med(r[steps][k] for r in rows) for k in range(4)]
        cells = " ".join(f"{x:>11.2e}" for x in jumps)
        print(
            f"{'|d ' + key.split('_')[0] + '| [' + unit + ']':<26} {cells} "
            + " ".join(f"{x:>9.2e}" for x in pct)
        )
        rank = "speed_rank_pct" if key.startswith("speed") else "turn_rank_pct"
        ranks = [med(r[rank][k] for r in rows) for k in range(n_h)]
        worst = max(max(r[rank]) for r in rows)
        print(
            f"{'  percentile rank':<26} "
            + " ".join(f"{x:>10.1f}%" for x in ranks)
            + f"   (worst over seeds and hand-offs {worst:.1f}%)"
        )
    load = max(load, os.getloadavg()[0])
    print(f"machine load (1 min average, the higher of before and after): {load:.2f}")
    if args.json:
        with open(args.json, "w", encoding="utf-8") as fh:
            json.dump({"seeds": rows, "load": load}, fh, indent=2)


if __name__ == "__main__":
    main()
