"""``pixelpath demo`` end to end (figures included), against an older install, timed alternately.

    python benchmarks/bench_demo.py --baseline OLD/bin/pixelpath [--runs 7]

Runs the two commands one after the other, ``--runs`` times each, alternating (so that a change in
the machine's load hits both), each into a fresh output folder, and prints the median wall times
and their ratio, and the median CPU time of a run (user + system, the command and its children:
the current one draws its figures in two more processes, on the second core). The runtime issue's
target: at least 2x faster than commit ba8244a.

Measured on the shared 2-core machine: 2.20x at a 1-minute load of 0.6 (1.18 s against 2.60 s,
5 runs, before the figure process was sent plain FigureData); 1.26x to 1.49x at loads of 17 to 22,
where the second core is not free: the CPU time of a run is 2.13 s against 2.66 s (1.25x), so the
rest of the speed-up is the figures drawn beside the simulation.
"""

from __future__ import annotations

import argparse
import os
import resource
import shutil
import statistics
import subprocess
import tempfile
import time
from pathlib import Path


def _time(command: str, out: Path) -> tuple[float, float]:
    """Wall time and CPU time (user + system, the command and its children) of one run [s]."""
    shutil.rmtree(out, ignore_errors=True)
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    started = time.perf_counter()
    subprocess.run([command, "demo", "--out", str(out), "--quiet"], check=True)
    wall = time.perf_counter() - started
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    cpu = after.ru_utime - before.ru_utime + after.ru_stime - before.ru_stime
    return wall, cpu


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--baseline", required=True, metavar="PIXELPATH", help="the older pixelpath")
    ap.add_argument("--current", default="pixelpath", metavar="PIXELPATH")
    ap.add_argument("--runs", type=int, default=7)
    args = ap.parse_args()
    base, new, base_cpu, new_cpu = [], [], [], []
    load = os.getloadavg()[0]
    with tempfile.TemporaryDirectory() as tmp:
        for _ in range(args.runs):
            wall, cpu = _time(args.baseline, Path(tmp) / "base")
            base.append(wall)
            base_cpu.append(cpu)
            wall, cpu = _time(args.current, Path(tmp) / "new")
            new.append(wall)
            new_cpu.append(cpu)
    b, n = statistics.median(base), statistics.median(new)
    print(f"{'':<10} {'median':>8} {'min':>8} {'max':>8} {'CPU':>8}")
    for name, wall, cpu in (("baseline", base, base_cpu), ("current", new, new_cpu)):
        print(
            f"{name:<10} {statistics.median(wall):>7.2f}s {min(wall):>7.2f}s {max(wall):>7.2f}s "
            f"{statistics.median(cpu):>7.2f}s"
        )
    print(f"speed-up: {b / n:.2f}x (target >= 2x)")
    load = max(load, os.getloadavg()[0])
    print(f"machine load (1 min average, the higher of before and after): {load:.2f}")


if __name__ == "__main__":
    main()
