"""Path tracking side by side: flatness vs pure pursuit, Stanley, rear-wheel feedback and LQR.

    python benchmarks/bench_tracking.py [--tune] [--jobs 2] [--quick] [--json out.json]
        [--speeds 30,60,max] [--noises 0.25,0.5,1] [--actuator off|on|both] [--observer KIND]
        [--params tuned.json] [--miscalibrated]

Every controller runs the same scenarios: the same camera, start (40 px off the path, heading along
the first chord), image speed along the path (the same speed profile under the robot's limits;
``max`` = ``speed_px_s = "max"``, as fast as the limits allow), noise, observer, actuator and robot
limits. The metric is the RMS and max cross-track error over the *tracking stretch* — the path
beyond ``TRACKING_FROM_ARC_PX`` of arc length from the start, the same stretch for every controller
and speed, after every controller has converged from the start offset — plus the arrival time.

``--tune`` first grid-searches each controller's parameters on a separate tuning set of paths
(0.5 px noise), separately for every speed and for each actuator condition (without, and with the
actuator errors when the tables with them are asked for: a controller is tuned for the robot it
drives), and uses the best (``--params FILE`` stores them, or reads them back without ``--tune``);
without either the scenario defaults are used.
``--actuator on`` adds the actuator errors of ``ACTUATOR_ERRORS`` (the ``realistic`` preset:
speed-scale and turn biases, per-frame noise) to the simulated robot. ``--miscalibrated`` adds the case of a camera model from
a wrong metric calibration (see docs/baselines.md).
"""

from __future__ import annotations

import argparse
import itertools
import json
import math
import os
import statistics
import sys
import time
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
CONTROLLERS = ("flatness", "pure_pursuit", "stanley", "rear_wheel", "lqr")
PEERS = CONTROLLERS[1:]
NOISES = (0.25, 0.5, 1.0)
GRIDS: dict[str, list[dict[str, float]]] = {
    "flatness": [
        {"natural_freq_radps": w, "damping": z}
        for w, z in itertools.product((1.5, 2.5, 4.0, 6.0, 10.0, 21.0), (0.7, 1.5))
    ],
    "pure_pursuit": [{"lookahead_px": L} for L in (8, 12, 18, 27, 40, 60)],
    "stanley": [
        {"cross_track_gain": k, "heading_gain_radps": hg}
        for k, hg in itertools.product((2.0, 4.0, 8.0, 16.0), (8.0, 16.0, 32.0))
    ],
    "rear_wheel": [
        {"rear_heading_gain_per_px": kth, "rear_cross_gain_per_px2": ke}
        for kth, ke in itertools.product((0.04, 0.08, 0.16, 0.32), (1e-3, 3e-3, 1e-2))
    ],
    "lqr": [
        {"lqr_cross_weight_per_px2": qe, "lqr_heading_weight": qt}
        for qe, qt in itertools.product((1e-3, 1e-2, 1e-1, 1.0), (0.1, 1.0, 10.0))
    ],
}
#: A small grid for a loaded machine (``--grid small``): five or fewer points per controller, around
#: the full grid's best values, each with one point of higher gains (with the actuator errors the
#: best gains are high).
SMALL_GRIDS: dict[str, list[dict[str, float]]] = {
    "flatness": [
        {"natural_freq_radps": w, "damping": z}
        for w, z in ((1.5, 1.5), (3.0, 1.5), (6.0, 1.0), (10.0, 1.0), (21.0, 0.7))
    ],
    "pure_pursuit": [{"lookahead_px": L} for L in (8, 12, 20, 30)],
    "stanley": [
        {"cross_track_gain": k, "heading_gain_radps": hg}
        for k, hg in ((4.0, 16.0), (8.0, 16.0), (8.0, 32.0), (16.0, 32.0), (32.0, 64.0))
    ],
    "rear_wheel": [
        {"rear_heading_gain_per_px": kth, "rear_cross_gain_per_px2": ke}
        for kth, ke in ((0.04, 1e-3), (0.04, 3e-3), (0.08, 3e-3), (0.16, 3e-3), (0.32, 1e-2))
    ],
    "lqr": [
        {"lqr_cross_weight_per_px2": qe, "lqr_heading_weight": qt}
        for qe, qt in ((1e-2, 0.1), (1e-1, 0.1), (1e-1, 1.0), (1.0, 1.0), (1.0, 10.0))
    ],
}
#: Actuator errors of a small differential-drive robot, issue 10's case: the scenario's ``[robot]
#: actuator = "realistic"`` preset (3 % speed-scale error, 0.03 rad/s turn bias, 2 % speed and
#: 0.05 rad/s turn noise per frame; docs/scenario.md) without its response lag.
ACTUATOR_ERRORS: dict[str, Any] = {"actuator": "realistic", "lag_s": 0.0}
#: The tracking stretch starts this far along the path (image arc length).
TRACKING_FROM_ARC_PX = 400.0

Job = tuple[str, list[list[float]], str, dict[str, float], float, int, Any, bool, str | None, str]


def scenario_dict(
    waypoints: list[list[float]],
    kind: str,
    params: dict[str, float],
    noise: float,
    seed: int,
    speed_px_s: float | str,
    *,
    actuator: bool = False,
    observer: str | None = None,
    model: str = "exact",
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
    if actuator:
        robot.update(ACTUATOR_ERRORS)
    out: dict[str, Any] = {
        "camera": dict(CAMERA),
        "robot": robot,
        "reference": {"kind": "waypoints", "waypoints_px": waypoints, "speed_px_s": speed_px_s},
        "controller": {"kind": kind, **params},
        "sensing": {"noise_px": noise, "rate_hz": 30},
        "run": {"duration_s": 150, "seed": seed},
    }
    if observer is not None:
        out["observer"] = {"kind": observer}
    return out


def _model(kind: str) -> Any:
    """The controller's image model: exact, or from a metric calibration with errors."""
    if kind == "exact":
        return None
    from pixelpath.geometry import ImageModel, PinholeCamera

    # a metric calibration 2° off in tilt and 5 % off in height
    wrong = dict(CAMERA, tilt_deg=CAMERA["tilt_deg"] + 2.0, height_m=CAMERA["height_m"] * 1.05)
    cam = PinholeCamera(1280, 720, **wrong)
    return ImageModel.from_ground_to_image(cam.ground_to_image, (639.5, 359.5))


def run_one(job: Job) -> dict[str, Any]:
    name, wps, kind, params, noise, seed, speed, actuator, observer, model = job
    cfg = scenario_dict(wps, kind, params, noise, seed, speed, actuator=actuator, observer=observer)
    res = simulate(parse_scenario(cfg), model=_model(model))
    tr = res.trace
    err = tr["error_px"]
    on_track = tr["progress_px"] >= TRACKING_FROM_ARC_PX
    track = err[on_track]
    sat_track = np.asarray(tr.saturated)[on_track]
    turn_track = tr["turn_radps"][on_track]
    m = res.metrics
    return {
        "path": name,
        "controller": kind,
        "params": params,
        "noise_px": noise,
        "seed": seed,
        "speed": speed,
        "actuator": actuator,
        "model": model,
        "status": res.status,
        "rms_tracking_px": float(np.sqrt(np.mean(track**2))) if track.size else math.nan,
        "max_tracking_px": float(track.max()) if track.size else math.nan,
        "mean_tracking_px": float(np.mean(track)) if track.size else math.nan,
        "convergence_time_s": m["convergence_time_s"],
        "arrival_time_s": m["arrival_time_s"],
        "final_goal_distance_px": m["final_goal_distance_px"],
        "saturated_fraction": float(np.mean(tr.saturated)) if len(tr.saturated) else 0.0,
        # frames of the tracking stretch with a limit acting (a chattering law lives at its limits)
        "saturated_tracking_fraction": float(np.mean(sat_track)) if sat_track.size else math.nan,
        "turn_step_rms_radps": float(np.sqrt(np.mean(np.diff(turn_track) ** 2)))
        if turn_track.size > 1
        else math.nan,
    }


def _map(jobs: list[Job], n_jobs: int) -> list[dict[str, Any]]:
    started = time.perf_counter()
    # the slowest runs first (low speeds), so the pool ends together
    order = sorted(range(len(jobs)), key=lambda i: -_cost(jobs[i]))
    if n_jobs <= 1:
        done = [run_one(jobs[i]) for i in order]
    else:
        with ProcessPoolExecutor(n_jobs) as pool:
            done = list(pool.map(run_one, [jobs[i] for i in order], chunksize=1))
    rows: list[dict[str, Any]] = [{}] * len(jobs)
    for i, r in zip(order, done, strict=True):
        rows[i] = r
    print(f"  ({len(jobs)} runs in {time.perf_counter() - started:.0f} s)", file=sys.stderr)
    return rows


def _cost(job: Job) -> float:
    speed = job[6]
    return 1.0 / (150.0 if speed == "max" else float(speed))


def _speed_label(speed: Any) -> str:
    return "max" if speed == "max" else f"{float(speed):g}"


def _params_key(speed: Any, actuator: bool) -> str:
    """The key of a condition's tuned parameters: ``"30"``, or ``"30/actuator"``."""
    return _speed_label(speed) + ("/actuator" if actuator else "")


def tune(
    n_jobs: int,
    speeds: list[Any],
    observer: str | None,
    kinds: tuple[str, ...],
    grids: dict[str, list[dict[str, float]]],
    acts: list[bool],
    max_at_limit: float = math.inf,
) -> dict[str, dict[str, dict[str, float]]]:
    """Best parameters per speed, actuator condition and controller on the tuning paths.

    With ``max_at_limit`` a parameter set whose runs have a limit acting in more than that
    fraction of the tracking stretch's frames scores infinity (a law that chatters at its limits
    is not tracking; with the actuator errors the RMS alone rewards it).
    """
    print(
        "tuning on",
        ", ".join(TUNE_PATHS),
        "at 0.5 px noise, per speed and actuator condition (objective: mean RMS cross-track over"
        " the tracking stretch; a run that does not arrive scores infinity)",
    )
    jobs: list[Job] = [
        (n, w, kind, p, 0.5, 100 + i, speed, act, observer, "exact")
        for speed in speeds
        for act in acts
        for kind in kinds
        for p in grids[kind]
        for i, (n, w) in enumerate(TUNE_PATHS.items())
    ]
    rows = _map(jobs, n_jobs)
    best: dict[str, dict[str, dict[str, float]]] = {}
    for speed, act in itertools.product(speeds, acts):
        label = _params_key(speed, act)
        best[label] = {}
        for kind in kinds:
            scores = []
            for p in grids[kind]:
                mine = [
                    r
                    for r in rows
                    if r["params"] == p
                    and r["controller"] == kind
                    and r["speed"] == speed
                    and r["actuator"] == act
                ]
                ok = all(
                    r["status"] == "arrived" and r["saturated_tracking_fraction"] <= max_at_limit
                    for r in mine
                )
                score = statistics.mean(r["rms_tracking_px"] for r in mine) if ok else math.inf
                scores.append((score, p))
            s_best, p_best = min(scores, key=lambda x: x[0])
            edge = _at_edge(grids[kind], p_best)
            best[label][kind] = p_best
            print(
                f"  {label:>12s} px/s {kind:13s} -> {json.dumps(p_best):60s} {s_best:7.4f} px"
                + (f"  (at the grid's edge: {edge})" if edge else "")
            )
    return best


def _at_edge(grid: list[dict[str, float]], params: dict[str, float]) -> str:
    edges = []
    for key, value in params.items():
        values = sorted({p[key] for p in grid})
        if value in (values[0], values[-1]) and len(values) > 1:
            edges.append(key)
    return ", ".join(edges)


def _fmt(x: float) -> str:
    return f"{x:6.3f}" if math.isfinite(x) else "   nan"


def _table(
    rows: list[dict[str, Any]], speed: Any, actuator: bool, paths: list[str], noises: list[float]
) -> dict[str, Any]:
    """Print one speed x actuator table; return its summary."""
    label = _speed_label(speed)
    print()
    print(
        f"image speed {label} px/s, actuator errors {'on' if actuator else 'off'}: RMS cross-track"
        f" [px] over the path beyond {TRACKING_FROM_ARC_PX:g} px (max in brackets for flatness)"
    )
    head = f"{'path':14s} {'noise':>5s} | " + " ".join(f"{k[:12]:>12s}" for k in CONTROLLERS)
    print(head + " | flat / best peer")
    print("-" * (len(head) + 18))
    ratios: list[float] = []
    cases: list[dict[str, Any]] = []
    for n in paths:
        for noise in noises:
            by = {
                r["controller"]: r
                for r in rows
                if r["path"] == n
                and r["noise_px"] == noise
                and r["speed"] == speed
                and r["actuator"] == actuator
                and r["model"] == "exact"
            }
            if len(by) != len(CONTROLLERS):
                continue
            cells = []
            for k in CONTROLLERS:
                r = by[k]
                mark = "" if r["status"] == "arrived" else "!"
                cells.append(f"{_fmt(r['rms_tracking_px'])}{mark:1s}".rjust(12))
            best_peer = min(PEERS, key=lambda k: by[k]["rms_tracking_px"])
            ratio = by["flatness"]["rms_tracking_px"] / by[best_peer]["rms_tracking_px"]
            ratios.append(ratio)
            cases.append(
                {
                    "path": n,
                    "noise_px": noise,
                    "flatness_px": by["flatness"]["rms_tracking_px"],
                    "best_peer": best_peer,
                    "best_peer_px": by[best_peer]["rms_tracking_px"],
                    "ratio": ratio,
                }
            )
            print(f"{n:14s} {noise:5.2f} | " + " ".join(cells) + f" | {ratio:5.2f} ({best_peer})")
    medians = {}
    for k in CONTROLLERS:
        vals = [
            r["rms_tracking_px"]
            for r in rows
            if r["controller"] == k
            and r["noise_px"] == 0.5
            and r["speed"] == speed
            and r["actuator"] == actuator
            and r["model"] == "exact"
            and r["path"] in paths
        ]
        medians[k] = statistics.median(vals) if vals else math.nan
    sat = {
        k: statistics.median(
            r["saturated_tracking_fraction"]
            for r in rows
            if r["controller"] == k
            and r["speed"] == speed
            and r["actuator"] == actuator
            and r["model"] == "exact"
            and r["noise_px"] > 0
            and r["path"] in paths
        )
        for k in CONTROLLERS
    }
    dw = {
        k: statistics.median(
            r["turn_step_rms_radps"]
            for r in rows
            if r["controller"] == k
            and r["speed"] == speed
            and r["actuator"] == actuator
            and r["model"] == "exact"
            and r["noise_px"] > 0
            and r["path"] in paths
        )
        for k in CONTROLLERS
    }
    print(
        "at a limit (fraction of the tracking stretch's frames, median over the runs): "
        + ", ".join(f"{k} {v:.2f}" for k, v in sat.items())
    )
    print(
        "turn-rate step per frame (RMS, rad/s, median over the runs): "
        + ", ".join(f"{k} {v:.2f}" for k, v in dw.items())
    )
    if ratios:
        worse = sum(r > 1.0 for r in ratios)
        print(
            "median over the paths at 0.5 px: "
            + ", ".join(f"{k} {v:.3f}" for k, v in medians.items())
            + f"; flatness worse than the best peer in {worse} of {len(ratios)} cases"
            + f" (worst ratio {max(ratios):.2f})"
        )
    return {
        "speed": label,
        "actuator": actuator,
        "median_0.5px": medians,
        "saturated_tracking_fraction": sat,
        "turn_step_rms_radps": dw,
        "cases": cases,
    }


def _bias_table(rows: list[dict[str, Any]], speeds: list[Any], paths: list[str]) -> dict[str, Any]:
    print()
    print(
        "noise-free (no sensing noise, no actuator errors): median over the paths of the RMS [px]"
    )
    out: dict[str, Any] = {}
    for speed in speeds:
        label = _speed_label(speed)
        med = {}
        for k in CONTROLLERS:
            vals = [
                r["rms_tracking_px"]
                for r in rows
                if r["controller"] == k
                and r["noise_px"] == 0.0
                and r["speed"] == speed
                and r["path"] in paths
            ]
            med[k] = statistics.median(vals) if vals else math.nan
        out[label] = med
        print(f"  {label:>4s} px/s: " + ", ".join(f"{k} {v:.4f}" for k, v in med.items()))
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description="flatness vs pure pursuit, Stanley, rear-wheel, LQR")
    ap.add_argument("--tune", action="store_true", help="grid-search each controller first")
    ap.add_argument("--grid", choices=("full", "small"), default="full", help="the tuning grids")
    ap.add_argument(
        "--params", metavar="FILE", help="tuned parameters: written by --tune, else read"
    )
    ap.add_argument("--jobs", type=int, default=min(2, os.cpu_count() or 1))
    ap.add_argument("--speeds", default="30,60,max", help="image speeds, px/s, or max")
    ap.add_argument("--noises", default=",".join(f"{n:g}" for n in NOISES))
    ap.add_argument(
        "--actuator-noises",
        default=None,
        help="noise levels of the runs with actuator errors (default: --noises)",
    )
    ap.add_argument("--actuator", choices=("off", "on", "both"), default="both")
    ap.add_argument("--observer", default=None, help="[observer] kind for every run")
    ap.add_argument("--quick", action="store_true", help="three paths, 0.5 px noise only")
    ap.add_argument("--miscalibrated", action="store_true", help="also a wrong metric model")
    ap.add_argument(
        "--flatness-saturation",
        choices=("project", "curvature"),
        default="project",
        help="the flatness controller's limits: the projection (default) or the earlier law",
    )
    ap.add_argument(
        "--max-at-limit",
        type=float,
        default=math.inf,
        metavar="FRACTION",
        help="--tune refuses parameters with a limit acting in more than this fraction of the"
        " tracking stretch's frames (e.g. 0.05; default: no such rule)",
    )
    ap.add_argument("--json", metavar="FILE")
    args = ap.parse_args()
    speeds: list[Any] = [s if s == "max" else float(s) for s in args.speeds.split(",")]
    noises = [float(n) for n in args.noises.split(",")]
    paths = ["demo", "zigzag", "u_turn"] if args.quick else list(EVAL_PATHS)
    act_noises = (
        noises
        if args.actuator_noises is None
        else [float(n) for n in args.actuator_noises.split(",")]
    )
    if args.quick:
        noises = act_noises = [0.5]
    acts = {"off": [False], "on": [True], "both": [False, True]}[args.actuator]

    params: dict[str, dict[str, dict[str, float]]]
    if args.tune:
        grids = GRIDS if args.grid == "full" else SMALL_GRIDS
        if args.flatness_saturation == "curvature":
            grids = {
                **grids,
                "flatness": [{**p, "saturation": "curvature"} for p in grids["flatness"]],
            }
        params = tune(args.jobs, speeds, args.observer, CONTROLLERS, grids, acts, args.max_at_limit)
        if args.params:
            with open(args.params, "w") as fh:
                json.dump(params, fh, indent=2)
    elif args.params:
        with open(args.params) as fh:
            params = json.load(fh)
    else:
        params = {_params_key(s, a): {k: {} for k in CONTROLLERS} for s in speeds for a in acts}

    def tuned(speed: Any, act: bool) -> dict[str, dict[str, Any]]:
        # the condition's parameters; a file without it: the other condition's at that speed
        keys = [_params_key(speed, act), _params_key(speed, not act)]
        found = next(params[k] for k in keys if k in params)
        # the flatness controller's limits: the projection (as measured) or the earlier law
        sat = args.flatness_saturation
        return {**found, "flatness": {**found["flatness"], "saturation": sat}}

    jobs: list[Job] = []
    for speed in speeds:
        p = tuned(speed, False)
        for n in paths:
            for k in CONTROLLERS:
                for act in acts:
                    for noise in act_noises if act else noises:
                        jobs.append(
                            (
                                n,
                                EVAL_PATHS[n],
                                k,
                                tuned(speed, act)[k],
                                noise,
                                7,
                                speed,
                                act,
                                args.observer,
                                "exact",
                            )
                        )
                jobs.append(
                    (n, EVAL_PATHS[n], k, p[k], 0.0, 7, speed, False, args.observer, "exact")
                )
                if args.miscalibrated and speed == speeds[0]:
                    jobs.append(
                        (n, EVAL_PATHS[n], k, p[k], 0.5, 7, speed, False, args.observer, "wrong")
                    )
    rows = _map(jobs, args.jobs)

    print()
    print(
        "30 Hz camera, start 40 px off the path; every controller with the same observer"
        f" ({args.observer or 'default'}), speed profile and limits; tuned per speed"
    )
    summaries = [_table(rows, s, a, paths, noises) for s in speeds for a in acts]
    bias = _bias_table(rows, speeds, paths)
    if args.miscalibrated:
        print()
        print("wrong metric model (tilt +2°, height +5%), 0.5 px noise: median over the paths [px]")
        for speed in speeds[:1]:
            vals = {
                k: statistics.median(
                    r["rms_tracking_px"]
                    for r in rows
                    if r["controller"] == k and r["model"] == "wrong" and r["speed"] == speed
                )
                for k in CONTROLLERS
            }
            print(
                f"  {_speed_label(speed):>4s} px/s: "
                + ", ".join(f"{k} {v:.3f}" for k, v in vals.items())
            )
    print()
    print("parameters:", json.dumps(params))
    if args.json:
        with open(args.json, "w") as fh:
            json.dump(
                {"params": params, "rows": rows, "summaries": summaries, "bias": bias},
                fh,
                indent=2,
            )


if __name__ == "__main__":
    main()
