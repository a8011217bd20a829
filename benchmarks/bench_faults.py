"""Fault campaign: the supervisor's guarantees over many short runs with random faults.

    python benchmarks/bench_faults.py [--runs 10000] [--seed 0] [--json out.json]

Each run is a random short path task with random sensing noise, latency and ``lost_after_s``; a
:class:`~pixelpath.sim.faults.FaultySource` between the simulated camera and the loop drops
detections, delays frames, adds noise bursts and jumps, injects NaN positions and stalls the stream
(random rates per run). Every step is checked: a finite command within the speed, turn-rate and
acceleration limits, zero once a robot has been unseen for longer than ``lost_after_s`` plus one
period, zero for every robot once no frame has come for ``frame_timeout_s`` plus one period.
Prints the counts; ``failures`` must be 0.

    python benchmarks/bench_faults.py --safety [--runs 1000] [--robots 8] [--duration-s 15]

runs the safety filter's campaign instead (:func:`~pixelpath.sim.faults.run_safety_campaign`):
8-robot swaps with the filter on and random dropout, extra latency and noise bursts; ``failures``
(collisions, runs with a true separation below the safety radius, exceptions) must be 0.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import time
from concurrent.futures import ProcessPoolExecutor
from typing import Any

from pixelpath.sim.faults import (
    CampaignCounts,
    SafetyCampaignCounts,
    run_fault_campaign,
    run_safety_campaign,
)


def _part(args: tuple[int, int, float]) -> CampaignCounts:
    runs, seed, duration = args
    return run_fault_campaign(runs, seed=seed, duration_s=duration)


def _safety_part(args: tuple[int, int, float, int]) -> SafetyCampaignCounts:
    runs, seed, duration, robots = args
    return run_safety_campaign(runs, seed=seed, duration_s=duration, n_robots=robots)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=10_000)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--duration-s", type=float, default=None, help="each run's length")
    ap.add_argument("--safety", action="store_true", help="the safety filter's campaign")
    ap.add_argument("--robots", type=int, default=8, help="robots per swap (--safety)")
    ap.add_argument(
        "--jobs", type=int, default=2, help="worker processes (seeds seed..seed+jobs-1)"
    )
    ap.add_argument("--json", metavar="FILE")
    args = ap.parse_args()
    if args.safety:
        _safety(args)
        return
    if args.duration_s is None:
        args.duration_s = 8.0
    started = time.perf_counter()
    share = [args.runs // args.jobs + (k < args.runs % args.jobs) for k in range(args.jobs)]
    with ProcessPoolExecutor(args.jobs) as pool:
        parts = list(
            pool.map(_part, [(n, args.seed + k, args.duration_s) for k, n in enumerate(share)])
        )
    counts = CampaignCounts()
    for part in parts:
        for field in dataclasses.fields(CampaignCounts):
            setattr(counts, field.name, getattr(counts, field.name) + getattr(part, field.name))
    elapsed = time.perf_counter() - started
    rows = dataclasses.asdict(counts)
    width = max(len(k) for k in rows)
    print(f"fault campaign: {counts.runs} runs, {elapsed:.0f} s")
    for key, value in rows.items():
        print(f"  {key:<{width}}  {value}")
    print(f"  {'failures':<{width}}  {counts.failures()}  (must be 0)")
    if args.json:
        with open(args.json, "w", encoding="utf-8") as fh:
            json.dump({**rows, "failures": counts.failures(), "wall_s": elapsed}, fh, indent=2)


def _safety(args: Any) -> None:
    started = time.perf_counter()
    runs = args.runs if args.runs != 10_000 else 1000
    duration = 15.0 if args.duration_s is None else args.duration_s
    share = [runs // args.jobs + (k < runs % args.jobs) for k in range(args.jobs)]
    jobs = [(n, args.seed + k, duration, args.robots) for k, n in enumerate(share)]
    with ProcessPoolExecutor(args.jobs) as pool:
        parts = list(pool.map(_safety_part, jobs))
    counts = SafetyCampaignCounts()
    for part in parts:
        for field in dataclasses.fields(SafetyCampaignCounts):
            a, b = getattr(counts, field.name), getattr(part, field.name)
            merged = min(a, b) if field.name == "min_separation_over_radius" else a + b
            setattr(counts, field.name, merged)
    elapsed = time.perf_counter() - started
    rows = dataclasses.asdict(counts)
    width = max(len(k) for k in rows)
    print(
        f"safety fault campaign: {counts.runs} runs of {args.robots}-robot swaps, {elapsed:.0f} s"
    )
    for key, value in rows.items():
        print(f"  {key:<{width}}  {value}")
    print(f"  {'failures':<{width}}  {counts.failures()}  (must be 0)")
    if args.json:
        with open(args.json, "w", encoding="utf-8") as fh:
            json.dump({**rows, "failures": counts.failures(), "wall_s": elapsed}, fh, indent=2)


if __name__ == "__main__":
    main()
