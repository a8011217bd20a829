"""``pixelpath demo`` end to end (figures included), against an older install, timed alternately.

    python benchmarks/bench_demo.py --baseline OLD/bin/pixelpath [--runs 7]

Runs the two commands one after the other, ``--runs`` times each, alternating (so that a change in
the machine's load hits both), each into a fresh output folder, and prints the median wall times
and their ratio. The runtime issue's target: at least 2x faster than commit ba8244a.
"""

from __future__ import annotations

import argparse
import os
import shutil
import statistics
import subprocess
import tempfile
import time
from pathlib import Path


def _time(command: str, out: Path) -> float:
    shutil.rmtree(out, ignore_errors=True)
    started = time.perf_counter()
    subprocess.run([command, "demo", "--out", str(out), "--quiet"], check=True)
    return time.perf_counter() - started


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--baseline", required=True, metavar="PIXELPATH", help="the older pixelpath")
    ap.add_argument("--current", default="pixelpath", metavar="PIXELPATH")
    ap.add_argument("--runs", type=int, default=7)
    args = ap.parse_args()
    base, new = [], []
    load = os.getloadavg()[0]
    with tempfile.TemporaryDirectory() as tmp:
        for _ in range(args.runs):
            base.append(_time(args.baseline, Path(tmp) / "base"))
            new.append(_time(args.current, Path(tmp) / "new"))
    b, n = statistics.median(base), statistics.median(new)
    print(f"{'':<10} {'median':>8} {'min':>8} {'max':>8}")
    print(f"{'baseline':<10} {b:>7.2f}s {min(base):>7.2f}s {max(base):>7.2f}s")
    print(f"{'current':<10} {n:>7.2f}s {min(new):>7.2f}s {max(new):>7.2f}s")
    print(f"speed-up: {b / n:.2f}x (target >= 2x)")
    load = max(load, os.getloadavg()[0])
    print(f"machine load (1 min average, the higher of before and after): {load:.2f}")


if __name__ == "__main__":
    main()
