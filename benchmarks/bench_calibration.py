"""Benchmark: accuracy and solve time of motion calibration and of point (DLT) calibration.

Synthetic data: random 1280x720 cameras (focal 900-1100 px, height 2.5-3.5 m, tilt 0-40 deg, any yaw,
roll within 15 deg), the exact unicycle driving :func:`excitation_manoeuvre` from the image centre (limits
0.5 m/s, 1.5 rad/s, 0.5 m/s^2), detection noise on the image track and 1 % white noise on the actual
speed. The accuracy measure is the true maximum relative error of the speed map ``||Q(c) u||`` over the
central work area (60 % of width and height) and over the full image, as a median over the cameras.

Usage::

    python benchmarks/bench_calibration.py [--cameras 10] [--json results.json]

The docs/math.md §7 column is the reference figure of the math note (different data: triangles and
circles; 4/8/25 DLT points), which the implementation should match or beat.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from collections.abc import Callable
from typing import Any

import numpy as np

from pixelpath.calibration import (
    calibrate_motion,
    calibrate_points,
    excitation_manoeuvre,
    free_radius_m,
    speed_map_error,
)
from pixelpath.calibration.motion import MotionTrack
from pixelpath.errors import CalibrationError
from pixelpath.geometry.camera import PinholeCamera
from pixelpath.geometry.image_model import ImageModel
from pixelpath.sim.dynamics import integrate_commands

WIDTH, HEIGHT = 1280, 720
SIZE = (WIDTH, HEIGHT)
CENTER = np.array([(WIDTH - 1) / 2.0, (HEIGHT - 1) / 2.0])
MAX_SPEED_MPS, MAX_TURN_RADPS, MAX_ACCEL_MPS2 = 0.5, 1.5, 0.5
DURATIONS = (10.0, 20.0, 30.0, 60.0)
NOISES = (0.25, 0.5, 1.0)
# docs/math.md §7 reference (work area): 20 random triangles, 0.5 px, 1 % speed: median 1.22 %
MATH_MOTION_WORK = {0.5: 0.0122}
# docs/math.md §7 DLT reference, 0.5 px + 2 mm (work area)
MATH_DLT_WORK = {("4", "spread"): 0.0085, ("25", "spread"): 0.0095, ("8", "clustered"): 0.023}


def random_camera(rng: np.random.Generator) -> PinholeCamera:
    return PinholeCamera(
        WIDTH,
        HEIGHT,
        focal_px=float(rng.uniform(900.0, 1100.0)),
        height_m=float(rng.uniform(2.5, 3.5)),
        tilt_deg=float(rng.uniform(0.0, 40.0)),
        yaw_deg=float(rng.uniform(-180.0, 180.0)),
        roll_deg=float(rng.uniform(-15.0, 15.0)),
    )


def steep_camera(rng: np.random.Generator) -> PinholeCamera:
    """Wide angle and strongly tilted: focal 500-700 px, tilt 40-52 deg, roll within 20 deg."""
    return PinholeCamera(
        WIDTH,
        HEIGHT,
        focal_px=float(rng.uniform(500.0, 700.0)),
        height_m=float(rng.uniform(2.0, 4.0)),
        tilt_deg=float(rng.uniform(40.0, 52.0)),
        yaw_deg=float(rng.uniform(-180.0, 180.0)),
        roll_deg=float(rng.uniform(-20.0, 20.0)),
    )


def simulate(
    camera: PinholeCamera, rng: np.random.Generator, duration_s: float, px_noise: float
) -> tuple[MotionTrack, ImageModel]:
    g2i = camera.ground_to_image
    truth = ImageModel.from_ground_to_image(g2i, CENTER)
    man = excitation_manoeuvre(
        free_radius_m=free_radius_m(SIZE, CENTER, model=truth),
        duration_s=duration_s,
        max_speed_mps=MAX_SPEED_MPS,
        max_turn_radps=MAX_TURN_RADPS,
        max_accel_mps2=MAX_ACCEL_MPS2,
    )
    k = man.t_s.size
    speed = man.speed_mps * (1.0 + 0.01 * rng.standard_normal(k))
    start = g2i.inverse.apply(CENTER)
    pose0 = np.array([start[0], start[1], rng.uniform(-np.pi, np.pi)])
    poses = integrate_commands(pose0, speed[:-1], man.turn_radps[:-1], np.diff(man.t_s))
    px = g2i.apply(poses[:, :2]) + px_noise * rng.standard_normal((k, 2))
    return MotionTrack(man.t_s, px, man.speed_mps, man.turn_radps), truth


def bench_motion(cameras: int) -> list[dict[str, Any]]:
    rows = []
    for noise in NOISES:
        for duration in DURATIONS:
            rng = np.random.default_rng(1000)  # the same cameras in every cell
            work, full, pred, times = [], [], [], []
            refused = 0
            for _ in range(cameras):
                camera = random_camera(rng)
                track, truth = simulate(camera, rng, duration, noise)
                t0 = time.perf_counter()
                try:
                    cal = calibrate_motion(track, center_px=CENTER)
                except CalibrationError:
                    refused += 1
                    continue
                times.append(time.perf_counter() - t0)
                err = speed_map_error(cal.model, truth, SIZE)
                work.append(err.work_area)
                full.append(err.full_image)
                pred.append(cal.speed_map_error.work_area)
            rows.append(
                {
                    "noise_px": noise,
                    "duration_s": duration,
                    "actual_duration_s": float(track.duration_s),
                    "cameras": cameras,
                    "refused": refused,
                    "work_area_median": float(np.median(work)),
                    "work_area_max": float(np.max(work)),
                    "full_image_median": float(np.median(full)),
                    "predicted_work_median": float(np.median(pred)),
                    "solve_s_median": float(np.median(times)),
                    "math_md_work": MATH_MOTION_WORK.get(noise) if duration == 30.0 else None,
                }
            )
    return rows


def bench_initial(cameras: int) -> list[dict[str, Any]]:
    """fronto vs linear vs auto starting points: same minimum? how fast?"""
    rows = []
    sets: dict[str, Callable[[np.random.Generator], PinholeCamera]] = {
        "standard": random_camera,
        "wide + steep": steep_camera,
    }
    for name, make in sets.items():
        rng = np.random.default_rng(3000)
        data = []
        for _ in range(cameras):
            camera = make(rng)
            data.append(simulate(camera, rng, 30.0, 0.5))
        errors: dict[str, list[float]] = {}
        for initial in ("fronto", "linear", "auto"):
            times, errs = [], []
            for track, truth in data:
                t0 = time.perf_counter()
                cal = calibrate_motion(track, center_px=CENTER, initial=initial)
                times.append(time.perf_counter() - t0)
                errs.append(speed_map_error(cal.model, truth, SIZE).work_area)
            errors[initial] = errs
            rows.append(
                {
                    "cameras": name,
                    "initial": initial,
                    "work_area_median": float(np.median(errs)),
                    "work_area_max": float(np.max(errs)),
                    "solve_s_median": float(np.median(times)),
                    "same_as_auto": None,
                }
            )
        for row in rows[-3:]:
            diff = np.abs(np.array(errors[str(row["initial"])]) - np.array(errors["auto"]))
            row["same_as_auto"] = int(np.sum(diff < 1e-4))
    return rows


def bench_points(cameras: int) -> list[dict[str, Any]]:
    corners = np.array([[256.0, 144.0], [1024.0, 144.0], [1024.0, 576.0], [256.0, 576.0]])
    rows = []
    for count in (4, 8, 25):
        for spread in ("spread", "clustered"):
            rng = np.random.default_rng(2000)
            work, full, times = [], [], []
            refused = 0
            for _ in range(cameras):
                g2i = random_camera(rng).ground_to_image
                truth = ImageModel.from_ground_to_image(g2i, CENTER)
                if spread == "spread":
                    pts = corners if count == 4 else rng.uniform([0.0, 0.0], SIZE, (count, 2))
                else:  # the central 25 % of the width and height (320 x 180 px)
                    half = 0.125 * np.array(SIZE, dtype=np.float64)
                    pts = rng.uniform(CENTER - half, CENTER + half, (count, 2))
                ground = g2i.inverse.apply(pts) + 0.002 * rng.standard_normal(pts.shape)
                image = pts + 0.5 * rng.standard_normal(pts.shape)
                t0 = time.perf_counter()
                try:
                    cal = calibrate_points(image, ground, center_px=CENTER)
                except CalibrationError:
                    refused += 1
                    continue
                times.append(time.perf_counter() - t0)
                err = speed_map_error(cal.model, truth, SIZE)
                work.append(err.work_area)
                full.append(err.full_image)
            rows.append(
                {
                    "points": count,
                    "spread": spread,
                    "cameras": cameras,
                    "refused": refused,
                    "work_area_median": _median(work),
                    "full_image_median": _median(full),
                    "solve_s_median": _median(times),
                    "math_md_work": MATH_DLT_WORK.get((str(count), spread)),
                }
            )
    return rows


def _median(values: list[float]) -> float | None:
    return float(np.median(values)) if values else None


def _pct(x: float | None) -> str:
    return "—" if x is None else f"{100.0 * x:.2f} %"


def _sec(x: float | None) -> str:
    return "—" if x is None else f"{x:.4f}"


def print_tables(
    motion: list[dict[str, Any]], initial: list[dict[str, Any]], points: list[dict[str, Any]]
) -> None:
    print("Motion calibration: speed-map error (median over cameras), 1 % speed noise")
    print(
        "| noise [px] | duration [s] | work area | work area max | full image | predicted (work) "
        "| solve [s] | refused | docs/math.md §7 |"
    )
    print("|---|---|---|---|---|---|---|---|---|")
    for r in motion:
        dur = f"{r['duration_s']:g}"
        if abs(r["actual_duration_s"] - r["duration_s"]) > 0.5:
            dur += f" ({r['actual_duration_s']:.1f})"
        print(
            f"| {r['noise_px']:g} | {dur} | {_pct(r['work_area_median'])} | "
            f"{_pct(r['work_area_max'])} | {_pct(r['full_image_median'])} | "
            f"{_pct(r['predicted_work_median'])} | {r['solve_s_median']:.3f} | "
            f"{r['refused']}/{r['cameras']} | {_pct(r['math_md_work'])} |"
        )
    print()
    print("Starting point (30 s, 0.5 px, 1 % speed noise)")
    print(
        "| cameras | initial | work area median | work area max | same minimum as auto | solve [s] |"
    )
    print("|---|---|---|---|---|---|")
    for r in initial:
        print(
            f"| {r['cameras']} | {r['initial']} | {_pct(r['work_area_median'])} | "
            f"{_pct(r['work_area_max'])} | {r['same_as_auto']} | {r['solve_s_median']:.3f} |"
        )
    print()
    print("Point calibration (DLT): speed-map error (median over cameras), 0.5 px + 2 mm noise")
    print("| points | layout | work area | full image | solve [s] | refused | docs/math.md §7 |")
    print("|---|---|---|---|---|---|---|")
    for r in points:
        print(
            f"| {r['points']} | {r['spread']} | {_pct(r['work_area_median'])} | "
            f"{_pct(r['full_image_median'])} | {_sec(r['solve_s_median'])} | "
            f"{r['refused']}/{r['cameras']} | {_pct(r['math_md_work'])} |"
        )


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--cameras", type=int, default=10, help="random cameras per cell")
    parser.add_argument("--json", metavar="PATH", help="also write the results as JSON")
    args = parser.parse_args(argv)
    t0 = time.perf_counter()
    motion = bench_motion(args.cameras)
    initial = bench_initial(args.cameras)
    points = bench_points(2 * args.cameras)
    print_tables(motion, initial, points)
    print(f"\n(total {time.perf_counter() - t0:.0f} s)")
    if args.json:
        with open(args.json, "w", encoding="utf-8") as fh:
            json.dump({"motion": motion, "initial": initial, "points": points}, fh, indent=2)
    return 0


if __name__ == "__main__":
    sys.exit(main())
