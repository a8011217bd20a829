"""Closest point on a waypoint path: exact batched solver vs dense argmin vs per-segment Brent.

    python benchmarks/bench_closest.py [--json out.json] [--repeats N] [--seed S]

A path through 8 random waypoints in a 1280x720 image, 10^4 random queries. Prints the median time
per query over ``--repeats`` runs (time.perf_counter; the machines are shared and noisy) and the
largest distance by which each method is worse than the exact one, for

1. ``QuadraticPath.closest``: every (query, segment) cubic solved at once in closed form;
2. dense-sampling argmin: the path sampled so that neighbouring samples are <= 0.02 px apart,
   ``argmin |sample - q|²`` in chunks (the baseline the exact method must beat);
3. ``scipy.optimize.minimize_scalar(method="bounded")`` on every segment for every query (on a
   subset of the queries, reported per query).

Exits with status 1 if the exact method is slower than the argmin.
"""

from __future__ import annotations

import argparse
import json
import math
import statistics
import sys
import time
from collections.abc import Callable

import numpy as np
from numpy.typing import NDArray
from scipy.optimize import minimize_scalar

from pixelpath.path import QuadraticPath

FloatArray = NDArray[np.float64]
WIDTH, HEIGHT = 1280, 720
RESOLUTION_PX = 0.02
CHUNK_ELEMENTS = 4_000_000  # queries x samples per argmin chunk (~32 MB of float64)


def dense_samples(path: QuadraticPath, resolution_px: float) -> tuple[FloatArray, FloatArray]:
    """Parameters and points with consecutive points at most ``resolution_px`` apart."""
    s_parts = []
    for j in range(path.n_segments):
        # |c'| is convex in σ (|c'|² is a convex quadratic), so its maximum is at an end
        start = np.hypot(*path.a1[j])
        end = np.hypot(*(path.a1[j] + 2 * path.a2[j] * path.h[j]))
        n = math.ceil(path.h[j] * max(start, end) / resolution_px) + 1
        s_parts.append(path.s0[j] + np.linspace(0.0, path.h[j], n))
    s = np.concatenate(s_parts)
    points = path.point(s)
    gaps = np.hypot(*np.diff(points, axis=0).T)
    if gaps.max() > resolution_px * (1 + 1e-9):
        raise RuntimeError(f"sampling too coarse: {gaps.max()} px > {resolution_px} px")
    return s, points


def argmin_closest(
    samples_s: FloatArray, samples: FloatArray, queries: FloatArray
) -> tuple[FloatArray, FloatArray]:
    """Nearest sample per query, ``argmin(|p|² − 2 p·q)`` in chunks of queries."""
    sq = np.sum(samples * samples, axis=1)
    chunk = max(1, CHUNK_ELEMENTS // len(samples))
    best = np.empty(len(queries), dtype=np.intp)
    for start in range(0, len(queries), chunk):
        q = queries[start : start + chunk]
        best[start : start + chunk] = np.argmin(sq[None, :] - 2.0 * (q @ samples.T), axis=1)
    distance = np.hypot(*(samples[best] - queries).T)
    return samples_s[best], distance


def _segment_d2(
    x: float, a2u: float, a2v: float, a1u: float, a1v: float, cu: float, cv: float
) -> float:
    du = (a2u * x + a1u) * x + cu
    dv = (a2v * x + a1v) * x + cv
    return du * du + dv * dv


def brent_closest(path: QuadraticPath, queries: FloatArray) -> tuple[FloatArray, FloatArray]:
    """Bounded Brent on every segment, best over segments (one query at a time)."""
    a2, a1, a0 = path.a2.tolist(), path.a1.tolist(), path.a0.tolist()
    h, s0 = path.h.tolist(), path.s0.tolist()
    s_out = np.empty(len(queries))
    d_out = np.empty(len(queries))
    for i, (qu, qv) in enumerate(queries.tolist()):
        best_d2, best_s = math.inf, 0.0
        for j in range(path.n_segments):
            coefficients = (a2[j][0], a2[j][1], a1[j][0], a1[j][1], a0[j][0] - qu, a0[j][1] - qv)
            res = minimize_scalar(
                _segment_d2, bounds=(0.0, h[j]), args=coefficients, method="bounded"
            )
            if res.fun < best_d2:
                best_d2, best_s = float(res.fun), s0[j] + float(res.x)
        s_out[i], d_out[i] = best_s, math.sqrt(best_d2)
    return s_out, d_out


def median_time(run: Callable[[], object], repeats: int) -> float:
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        run()
        times.append(time.perf_counter() - t0)
    return statistics.median(times)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--json", metavar="FILE", help="also write the results as JSON")
    ap.add_argument("--repeats", type=int, default=5, help="timing repeats (median), default 5")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--queries", type=int, default=10_000)
    ap.add_argument("--brent-queries", type=int, default=200)
    ap.add_argument("--single-queries", type=int, default=1000)
    args = ap.parse_args()

    rng = np.random.default_rng(args.seed)
    path = QuadraticPath.from_waypoints(
        rng.uniform([0, 0], [WIDTH - 1, HEIGHT - 1], (8, 2)), image_size_px=(WIDTH, HEIGHT)
    )
    queries = rng.uniform([-0.5, -0.5], [WIDTH - 0.5, HEIGHT - 0.5], (args.queries, 2))
    samples_s, samples = dense_samples(path, RESOLUTION_PX)

    exact = path.closest(queries)
    t_exact = median_time(lambda: path.closest(queries), args.repeats)

    n_single = min(args.single_queries, len(queries))
    single = queries[:n_single]
    t_single = median_time(lambda: [path.closest(q) for q in single], args.repeats)
    near = exact.s[:n_single]
    t_window = median_time(
        lambda: [
            path.closest(q, near_s=s, window_px=(0.0, 20.0))
            for q, s in zip(single, near, strict=True)
        ],
        args.repeats,
    )

    argmin_s, argmin_d = argmin_closest(samples_s, samples, queries)
    t_argmin = median_time(
        lambda: argmin_closest(samples_s, samples, queries), max(1, args.repeats // 2)
    )

    n_brent = min(args.brent_queries, len(queries))
    brent_s, brent_d = brent_closest(path, queries[:n_brent])
    t_brent = median_time(lambda: brent_closest(path, queries[:n_brent]), max(1, args.repeats // 2))

    ref = exact.distance_px
    rows = [
        {
            "method": "exact, batched (QuadraticPath.closest)",
            "queries": len(queries),
            "us_per_query": t_exact / len(queries) * 1e6,
            "max_worse_px": 0.0,
            "max_better_px": 0.0,
        },
        {
            "method": "exact, one call per query",
            "queries": n_single,
            "us_per_query": t_single / n_single * 1e6,
            "max_worse_px": 0.0,
            "max_better_px": 0.0,
        },
        {
            "method": "exact, one call, window (0, 20) px",
            "queries": n_single,
            "us_per_query": t_window / n_single * 1e6,
            "max_worse_px": None,
            "max_better_px": None,
        },
        {
            "method": f"dense argmin @ {RESOLUTION_PX} px ({len(samples)} samples)",
            "queries": len(queries),
            "us_per_query": t_argmin / len(queries) * 1e6,
            "max_worse_px": float(np.max(argmin_d - ref)),
            "max_better_px": float(np.max(ref - argmin_d)),
        },
        {
            "method": "scipy minimize_scalar bounded, per segment",
            "queries": n_brent,
            "us_per_query": t_brent / n_brent * 1e6,
            "max_worse_px": float(np.max(brent_d - ref[:n_brent])),
            "max_better_px": float(np.max(ref[:n_brent] - brent_d)),
        },
    ]
    ratio = rows[0]["us_per_query"] / rows[3]["us_per_query"]
    passed = ratio <= 1.0

    print(
        f"closest point: path through 8 random waypoints in {WIDTH}x{HEIGHT} "
        f"({path.n_segments} segments, {path.length_px:.0f} px long), seed {args.seed}"
    )
    print(f"median over {args.repeats} repeats (argmin and Brent: {max(1, args.repeats // 2)})")
    header = f"{'method':<48} | {'queries':>7} | {'us/query':>10} | {'worse than exact [px]':>21}"
    print(header)
    print("-" * len(header))
    for row in rows:
        worse = "-" if row["max_worse_px"] is None else f"{row['max_worse_px']:.3g}"
        print(
            f"{row['method']:<48} | {row['queries']:>7} | {row['us_per_query']:>10.2f} | {worse:>21}"
        )
    print()
    print(
        f"exact / argmin time ratio: {ratio:.2e} (requirement <= 1: {'met' if passed else 'MISSED'}); "
        f"exact / Brent: {rows[0]['us_per_query'] / rows[4]['us_per_query']:.2e}"
    )
    print(
        "largest amount by which a baseline beat the exact distance [px]: "
        f"argmin {rows[3]['max_better_px']:.2g}, Brent {rows[4]['max_better_px']:.2g}"
    )
    print(
        f"parameter agreement: max |s_argmin - s_exact| = {np.max(np.abs(argmin_s - exact.s)):.3g} px, "
        f"max |s_brent - s_exact| = {np.max(np.abs(brent_s - exact.s[:n_brent])):.3g} px"
    )
    if args.json:
        with open(args.json, "w") as fh:
            json.dump(
                {
                    "seed": args.seed,
                    "n_segments": path.n_segments,
                    "length_px": path.length_px,
                    "repeats": args.repeats,
                    "rows": rows,
                    "exact_over_argmin": ratio,
                    "requirement_met": passed,
                },
                fh,
                indent=2,
            )
    return 0 if passed else 1


if __name__ == "__main__":
    sys.exit(main())
