"""Cost of the path reference (windowed closest point + reference frame): numpy today vs the kernels.

    python benchmarks/bench_reference.py [--repeats N] [--steps N] [--clock wall|cpu] [--json out.json]

"Today" is the numpy reference implementation, per robot:
``QuadraticPath.closest(p, near_s=s_prev, window_px=(0, f))``, ``max(s, s_prev)`` and
``PathFollower.frame`` (for many robots on one path, one vectorised call of each). "New" is

* one robot: ``PathFollower.advance1`` (Python floats; ``PathFollower.at`` wraps it in arrays);
* many robots, each on its own path: ``BatchFollower.advance`` over a ``PathSet``;
* many robots on one path: ``PathFollower.at`` (the batched kernel).

Robots walk along their paths (about 1 px per frame with noise); medians over ``--steps`` steps,
then the median over ``--repeats`` runs (``--clock wall``: time.perf_counter, the default; the
machines are shared and noisy, so ``--clock cpu`` times with time.process_time instead, which
leaves out the time the process waits for a core, not the slowdown of a shared one).
Targets (issue 8 part 4): one robot <= 7 us for closest + frame; 100 robots on 100 paths
<= 1.5 us per robot.
"""

from __future__ import annotations

import argparse
import json
import statistics
import time
from collections.abc import Callable
from typing import Any

import numpy as np
from numpy.typing import NDArray

from pixelpath.path._kernel import FloatPath, closest1, frame1
from pixelpath.path.follow import BatchFollower, PathFollower
from pixelpath.path.quadratic import QuadraticPath
from pixelpath.scenario import load_example

FloatArray = NDArray[np.float64]
DT = 1.0 / 30.0
WINDOW_PX = 19.0  # about what the demo scenario derives (3x the top speed per frame + 2 px)


def _demo_path() -> QuadraticPath:
    path = load_example("demo").path
    assert path is not None
    return path


def _random_paths(n: int, seed: int) -> list[QuadraticPath]:
    """``n`` curves through 8 waypoints each, loosely spread over a 1280x720 image."""
    rng = np.random.default_rng(seed)
    paths = []
    for _ in range(n):
        start = rng.uniform([100, 100], [400, 620])
        steps = rng.normal([140.0, 0.0], [40.0, 90.0], (7, 2))
        paths.append(QuadraticPath.from_waypoints(np.vstack([start, start + np.cumsum(steps, 0)])))
    return paths


def _walks(paths: list[QuadraticPath], steps: int, seed: int) -> FloatArray:
    """Positions (steps, R, 2): robot r walks along paths[r] from 10 px in."""
    rng = np.random.default_rng(seed)
    out = np.empty((steps, len(paths), 2))
    for r, p in enumerate(paths):
        s = np.clip(10.0 + np.cumsum(rng.normal(1.0, 0.5, steps)), 0.0, p.s_max)
        out[:, r] = p.point(s) + rng.normal(0.0, 0.5, (steps, 2))
    return out


def _follower(path: QuadraticPath, n_robots: int = 1) -> PathFollower:
    return PathFollower(
        path, speed_px_s=30.0, dt_s=DT, window_forward_px=WINDOW_PX, n_robots=n_robots
    )


CLOCK: list[Callable[[], float]] = [time.perf_counter]


def _median_step(run: Callable[[int], object], steps: int) -> float:
    clock = CLOCK[0]
    times = []
    for k in range(1, steps):
        t0 = clock()
        run(k)
        times.append(clock() - t0)
    return statistics.median(times)


def one_robot(steps: int) -> dict[str, tuple[float, float]]:
    """Seconds per call, (today, new), for each component of one robot on the demo path."""
    path = _demo_path()
    walk = _walks([path], steps, 1)[:, 0]
    ref = _follower(path)
    s_ref = [float(path.closest(walk[0]).s)]

    def today_closest(k: int) -> None:
        s = path.closest(walk[k], near_s=s_ref[0], window_px=(0.0, WINDOW_PX)).s
        s_ref[0] = float(np.maximum(s, s_ref[0]))

    def today_frame(k: int) -> None:
        ref.frame(np.array([s_ref[0]]))

    def today_step(k: int) -> None:
        today_closest(k)
        today_frame(k)

    fp = FloatPath(path)
    new = _follower(path)
    opt = new._opt
    s_new = [float(s_ref[0]), 0]
    wu, wv = walk[:, 0].tolist(), walk[:, 1].tolist()

    def new_closest(k: int) -> None:
        s_prev = s_new[0]
        hi = min(s_prev + WINDOW_PX, fp.s_max)
        j, s = closest1(fp, fp.first_segment(s_prev, 0), wu[k], wv[k], s_prev, hi)
        s_new[0], s_new[1] = max(s, s_prev), j

    def new_frame(k: int) -> None:
        frame1(fp, opt, s_new[0], int(s_new[1]))

    new.advance1(wu[0], wv[0])
    wrapped = _follower(path)
    wrapped.at(0.0, walk[0:1])
    rows = {}
    for name, old, fresh in (
        ("closest (windowed)", today_closest, new_closest),
        ("frame", today_frame, new_frame),
    ):
        s_ref[0] = s_new[0] = float(path.closest(walk[0]).s)
        rows[name] = (_median_step(old, steps), _median_step(fresh, steps))
    s_ref[0] = float(path.closest(walk[0]).s)
    rows["step: advance1"] = (
        _median_step(today_step, steps),
        _median_step(lambda k: new.advance1(wu[k], wv[k]), steps),
    )
    s_ref[0] = float(path.closest(walk[0]).s)
    rows["step: at() -> PathFrame"] = (
        _median_step(today_step, steps),
        _median_step(lambda k: wrapped.at(0.0, walk[k : k + 1]), steps),
    )
    return rows


def many_paths(n: int, steps: int, today_steps: int) -> tuple[float, float]:
    """Seconds per step for ``n`` robots each on its own path: (today's per-robot loop, batch)."""
    paths = _random_paths(n, 2)
    walk = _walks(paths, steps, 3)
    followers = [_follower(p) for p in paths]
    s_ref = [float(p.closest(walk[0, r]).s) for r, p in enumerate(paths)]

    def today(k: int) -> None:
        for r, p in enumerate(paths):
            s = p.closest(walk[k, r], near_s=s_ref[r], window_px=(0.0, WINDOW_PX)).s
            s_ref[r] = float(np.maximum(s, s_ref[r]))
            followers[r].frame(np.array([s_ref[r]]))

    batch = BatchFollower.from_followers(followers)
    batch.advance(walk[0, :, 0], walk[0, :, 1])
    qu = np.ascontiguousarray(walk[:, :, 0])
    qv = np.ascontiguousarray(walk[:, :, 1])
    return (
        _median_step(today, min(steps, today_steps)),
        _median_step(lambda k: batch.advance(qu[k], qv[k]), steps),
    )


def one_path(n: int, steps: int) -> tuple[float, float]:
    """Seconds per step for ``n`` robots on the demo path: (today's vectorised numpy, new at())."""
    path = _demo_path()
    rng = np.random.default_rng(4)
    s0 = rng.uniform(0.0, 0.8 * path.s_max, n)
    s_true = s0[None, :] + np.cumsum(rng.normal(1.0, 0.5, (steps, n)), axis=0)
    walk = path.point(np.clip(s_true, 0.0, path.s_max)) + rng.normal(0.0, 0.5, (steps, n, 2))
    ref = _follower(path, n)
    s_ref = [path.closest(walk[0]).s]

    def today(k: int) -> None:
        s = path.closest(walk[k], near_s=s_ref[0], window_px=(0.0, WINDOW_PX)).s
        s_ref[0] = np.maximum(s, s_ref[0])
        ref.frame(s_ref[0])

    new = _follower(path, n)
    new.at(0.0, walk[0])
    return _median_step(today, steps), _median_step(lambda k: new.at(0.0, walk[k]), steps)


def main() -> None:
    ap = argparse.ArgumentParser(description=(__doc__ or "").splitlines()[0])
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--steps", type=int, default=400)
    ap.add_argument("--clock", choices=["wall", "cpu"], default="wall")
    ap.add_argument("--json", metavar="FILE")
    args = ap.parse_args()
    CLOCK[0] = time.process_time if args.clock == "cpu" else time.perf_counter
    reps, steps = args.repeats, args.steps

    def med(values: list[tuple[float, float]]) -> tuple[float, float]:
        return statistics.median(v[0] for v in values), statistics.median(v[1] for v in values)

    table: list[dict[str, Any]] = []
    runs = [one_robot(steps) for _ in range(reps)]
    for name in runs[0]:
        old, new = med([r[name] for r in runs])
        table.append(
            {
                "case": "1 robot, demo path",
                "component": name,
                "robots": 1,
                "today_us": old * 1e6,
                "new_us": new * 1e6,
            }
        )
    for n, today_steps in ((100, 40), (1000, 8)):
        old, new = med(
            [many_paths(n, steps // 4 if n > 100 else steps, today_steps) for _ in range(reps)]
        )
        table.append(
            {
                "case": f"{n} robots, {n} paths",
                "component": "closest + frame",
                "robots": n,
                "today_us": old * 1e6,
                "new_us": new * 1e6,
            }
        )
    for n in (100, 1000):
        old, new = med([one_path(n, steps // 4) for _ in range(reps)])
        table.append(
            {
                "case": f"{n} robots, 1 path",
                "component": "closest + frame",
                "robots": n,
                "today_us": old * 1e6,
                "new_us": new * 1e6,
            }
        )

    print(
        f"path reference cost, medians of {args.clock} time "
        "(today = numpy reference implementation)"
    )
    head = f"{'case':<23} | {'component':<24} | {'today [us]':>11} | {'new [us]':>9} | "
    print(head + f"{'ratio':>6} | {'new/robot [us]':>14}")
    print("-" * (len(head) + 25))
    for row in table:
        row["ratio"] = row["today_us"] / row["new_us"]
        row["new_per_robot_us"] = row["new_us"] / row["robots"]
        print(
            f"{row['case']:<23} | {row['component']:<24} | {row['today_us']:>11.1f} | "
            f"{row['new_us']:>9.2f} | {row['ratio']:>5.0f}x | {row['new_per_robot_us']:>14.3f}"
        )
    print()
    print("targets: 1 robot closest + frame <= 7 us; 100 robots on 100 paths <= 1.5 us/robot")
    if args.json:
        with open(args.json, "w") as fh:
            json.dump(table, fh, indent=2)


if __name__ == "__main__":
    main()
