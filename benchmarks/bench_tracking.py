"""Path tracking: flatness vs pure pursuit vs Stanley, same simulator, sensing, observer and limits.

    python benchmarks/bench_tracking.py [--tune] [--jobs 2] [--json out.json] [--quick]
        [--observer kalman|ekf] [--actuator ideal|realistic] [--lag-s S]

Every controller runs the same scenarios: the same camera, start (40 px off the path, heading along
the first chord), image speed along the path, noise, observer and robot limits. The comparison metric
is the RMS and max cross-track error over the *tracking phase* (t >= 15 s, after every controller has
converged from the start offset), plus the convergence time (error below 2 px for good) and the
arrival time. ``--tune`` first grid-searches each controller's parameters on a separate tuning set of
paths (0.5 px noise) and uses the best; without it the scenario defaults (which are the tuned values,
see docs/baselines.md) are used. ``--observer`` picks the observer of every controller (default:
the scenario default) and ``--actuator`` the simulated robots' actuator (``realistic``: 3 % speed
scale error, 0.03 rad/s turn bias, 2 % speed and 0.05 rad/s turn noise per frame, 0.05 s lag;
``--lag-s 0`` gives issue 10's case, without the lag).
"""

from __future__ import annotations

import argparse
import itertools
import json
import math
import statistics
from concurrent.futures import ProcessPoolExecutor
from typing import Any

import numpy as np

from pixelpath.scenario import parse_scenario
from pixelpath.sim.world import simulate

CAMERA = {"focal_px": 1000, "height_m": 3.0, "tilt_deg": 25, "yaw_deg": 10, "roll_deg": 2}
EVAL_PATHS: dict[str, list[list[float]]] = {
    "demo": [
        [150, 560],
        [270, 500],
        [420, 520],
        [560, 430],
        [610, 260],
        [760, 190],
        [920, 280],
        [950, 470],
        [1060, 580],
        [1170, 560],
    ],
    "s_curve": [[150, 360], [350, 200], [550, 360], [750, 520], [950, 360], [1130, 200]],
    "zigzag": [[150, 300], [300, 420], [450, 300], [600, 420], [750, 300], [900, 420], [1050, 300]],
    "u_turn": [[200, 200], [900, 200], [1050, 360], [900, 520], [200, 520]],
    "self_crossing": [
        [200, 500],
        [600, 300],
        [900, 200],
        [1050, 360],
        [900, 520],
        [600, 420],
        [400, 200],
        [250, 150],
    ],
    "corners": [[200, 600], [640, 600], [640, 150], [1100, 150]],
}
TUNE_PATHS: dict[str, list[list[float]]] = {
    "wave": [[150, 500], [400, 250], [650, 500], [900, 250], [1130, 500]],
    "ell": [[200, 150], [200, 550], [1000, 550]],
    "hook": [[250, 600], [700, 550], [1000, 350], [900, 150], [600, 250]],
}
NOISES = (0.25, 0.5, 1.0)
GRIDS: dict[str, list[dict[str, float]]] = {
    "flatness": [{"natural_freq_radps": w} for w in (0.7, 1.0, 1.5, 2.0, 3.0)],
    "pure_pursuit": [{"lookahead_px": L} for L in (8, 10, 12, 15, 20, 30, 40)],
    "stanley": [
        {"cross_track_gain": k, "heading_gain_radps": hg}
        for k, hg in itertools.product((0.5, 1.0, 2.0, 4.0, 8.0), (4.0, 8.0, 16.0))
    ],
}
TRACKING_FROM_S = 15.0
#: Set from the command line (and in the worker processes): the observer and the actuator.
OPTIONS: dict[str, Any] = {"observer": None, "actuator": None, "lag_s": None}


def scenario_dict(
    waypoints: list[list[float]],
    kind: str,
    params: dict[str, float],
    noise: float,
    seed: int,
    speed_px_s: float,
) -> dict[str, Any]:
    from pixelpath.geometry import PinholeCamera

    cam = PinholeCamera(1280, 720, **CAMERA)
    p0, p1 = np.array(waypoints[0], float), np.array(waypoints[1], float)
    t = (p1 - p0) / np.linalg.norm(p1 - p0)
    start = p0 + 40.0 * np.array([-t[1], t[0]])
    g_inv = cam.ground_to_image.inverse
    d = g_inv.apply(p1) - g_inv.apply(p0)
    heading = math.degrees(math.atan2(d[1], d[0]))
    robot: dict[str, Any] = {"start_px": start.tolist(), "heading_deg": heading}
    if OPTIONS["actuator"] is not None:
        robot["actuator"] = OPTIONS["actuator"]
    if OPTIONS["lag_s"] is not None:
        robot["lag_s"] = OPTIONS["lag_s"]
    out = {
        "camera": dict(CAMERA),
        "robot": robot,
        "reference": {"kind": "waypoints", "waypoints_px": waypoints, "speed_px_s": speed_px_s},
        "controller": {"kind": kind, **params},
        "sensing": {"noise_px": noise, "rate_hz": 30},
        "run": {"duration_s": 150, "seed": seed},
    }
    if OPTIONS["observer"] is not None:
        out["observer"] = {"kind": OPTIONS["observer"]}
    return out


def _set_options(options: dict[str, Any]) -> None:
    OPTIONS.update(options)


def run_one(
    job: tuple[str, list[list[float]], str, dict[str, float], float, int, float],
) -> dict[str, Any]:
    name, wps, kind, params, noise, seed, speed = job
    res = simulate(parse_scenario(scenario_dict(wps, kind, params, noise, seed, speed)))
    tr = res.trace
    err = tr["error_px"]
    track = err[tr["t_s"] >= TRACKING_FROM_S]
    m = res.metrics
    return {
        "path": name,
        "controller": kind,
        "params": params,
        "noise_px": noise,
        "seed": seed,
        "status": res.status,
        "rms_tracking_px": float(np.sqrt(np.mean(track**2))) if track.size else math.nan,
        "max_tracking_px": float(track.max()) if track.size else math.nan,
        "convergence_time_s": m["convergence_time_s"],
        "arrival_time_s": m["arrival_time_s"],
        "final_goal_distance_px": m["final_goal_distance_px"],
    }


def _map(jobs: list[Any], n_jobs: int) -> list[dict[str, Any]]:
    if n_jobs <= 1:
        return [run_one(j) for j in jobs]
    with ProcessPoolExecutor(n_jobs, initializer=_set_options, initargs=(dict(OPTIONS),)) as pool:
        return list(pool.map(run_one, jobs, chunksize=2))


def tune(n_jobs: int, speed: float) -> dict[str, dict[str, float]]:
    best: dict[str, dict[str, float]] = {}
    print(
        "tuning on",
        ", ".join(TUNE_PATHS),
        "at 0.5 px noise (objective: mean RMS cross-track, t >= 15 s;"
        " a run that does not arrive scores infinity)",
    )
    for kind, grid in GRIDS.items():
        jobs = [
            (n, w, kind, p, 0.5, 100 + i, speed)
            for p in grid
            for i, (n, w) in enumerate(TUNE_PATHS.items())
        ]
        rows = _map(jobs, n_jobs)
        scores = []
        for p in grid:
            mine = [r for r in rows if r["params"] == p]
            ok = all(r["status"] == "arrived" for r in mine)
            scores.append(
                (statistics.mean(r["rms_tracking_px"] for r in mine) if ok else math.inf, p)
            )
        for s, p in scores:
            print(f"  {kind:13s} {json.dumps(p):55s} {s:8.3f} px")
        best[kind] = min(scores, key=lambda x: x[0])[1]
        print(f"  -> {kind}: {best[kind]}")
    return best


def main() -> None:
    ap = argparse.ArgumentParser(description="flatness vs pure pursuit vs Stanley")
    ap.add_argument("--tune", action="store_true", help="grid-search each controller first")
    ap.add_argument("--jobs", type=int, default=2)
    ap.add_argument("--speed", type=float, default=30.0, help="image speed along the path, px/s")
    ap.add_argument("--quick", action="store_true", help="one noise level, three paths")
    ap.add_argument("--json", metavar="FILE")
    ap.add_argument("--observer", choices=("kalman", "ekf"), help="default: the scenario default")
    ap.add_argument("--actuator", choices=("ideal", "realistic"), help="default: ideal")
    ap.add_argument("--lag-s", type=float, help="the actuator's lag [s] (default: the preset's)")
    args = ap.parse_args()
    OPTIONS.update(observer=args.observer, actuator=args.actuator, lag_s=args.lag_s)
    params = tune(args.jobs, args.speed) if args.tune else {k: {} for k in GRIDS}
    paths = dict(list(EVAL_PATHS.items())[:3]) if args.quick else EVAL_PATHS
    noises = (0.5,) if args.quick else NOISES
    jobs = [
        (n, w, kind, params[kind], noise, 7, args.speed)
        for n, w in paths.items()
        for noise in noises
        for kind in GRIDS
    ]
    rows = _map(jobs, args.jobs)
    print()
    print(
        f"image speed {args.speed:g} px/s along the path, 30 Hz camera, start 40 px off the path;"
    )
    print(
        f"cross-track error over t >= {TRACKING_FROM_S:g} s; conv = error < 2 px for good; arr = arrival"
    )
    hdr = f"{'path':14s} {'noise':>5s} | " + " | ".join(f"{k:^30s}" for k in GRIDS) + " | ratio"
    print(hdr)
    print(
        f"{'':14s} {'px':>5s} | "
        + " | ".join(f"{'RMS':>6s} {'max':>6s} {'conv':>6s} {'arr':>7s}" for _ in GRIDS)
        + " | best baseline / flatness (RMS)"
    )
    print("-" * len(hdr))
    ratios = []
    for n in paths:
        for noise in noises:
            cells = []
            by = {r["controller"]: r for r in rows if r["path"] == n and r["noise_px"] == noise}
            for kind in GRIDS:
                r = by[kind]
                conv = "—" if r["convergence_time_s"] is None else f"{r['convergence_time_s']:.1f}"
                arr = "—" if r["arrival_time_s"] is None else f"{r['arrival_time_s']:.1f}"
                cells.append(
                    f"{r['rms_tracking_px']:6.3f} {r['max_tracking_px']:6.2f} {conv:>6s} {arr:>7s}"
                )
            best_base = min(by["pure_pursuit"]["rms_tracking_px"], by["stanley"]["rms_tracking_px"])
            ratio = best_base / by["flatness"]["rms_tracking_px"]
            ratios.append(ratio)
            print(f"{n:14s} {noise:5.2f} | " + " | ".join(cells) + f" | {ratio:5.2f}x")
    print()
    print(
        f"median ratio (best baseline RMS / flatness RMS): {statistics.median(ratios):.2f}x; "
        f"min {min(ratios):.2f}x; max {max(ratios):.2f}x"
    )
    print("parameters:", json.dumps(params), "options:", json.dumps(OPTIONS))
    for noise in noises:
        mine = [
            r["rms_tracking_px"]
            for r in rows
            if r["controller"] == "flatness" and r["noise_px"] == noise
        ]
        print(f"flatness median RMS at {noise:g} px noise: {statistics.median(mine):.3f} px")
    if args.json:
        with open(args.json, "w") as fh:
            json.dump({"params": params, "rows": rows, "ratios": ratios}, fh, indent=2)


if __name__ == "__main__":
    main()
