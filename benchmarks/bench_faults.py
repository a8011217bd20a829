"""Fault campaign: the supervisor's guarantees over many short runs with random faults.

    python benchmarks/bench_faults.py [--runs 10000] [--seed 0] [--json out.json]

Each run is a random short path task with random sensing noise, latency and ``lost_after_s``; a
:class:`~pixelpath.sim.faults.FaultySource` between the simulated camera and the loop drops
detections, delays frames, adds noise bursts and jumps, injects NaN positions and stalls the stream
(random rates per run). Every step is checked: a finite command within the speed, turn-rate and
acceleration limits, zero once a robot has been unseen for longer than ``lost_after_s`` plus one
period, zero for every robot once no frame has come for ``frame_timeout_s`` plus one period.
Prints the counts; ``failures`` must be 0.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import time

from pixelpath.sim.faults import run_fault_campaign


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=10_000)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--json", metavar="FILE")
    args = ap.parse_args()
    started = time.perf_counter()
    counts = run_fault_campaign(args.runs, seed=args.seed)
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


if __name__ == "__main__":
    main()
