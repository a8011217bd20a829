"""Windowed ArUco detection against full-frame detection, side by side, at 1280x720.

    python benchmarks/bench_windowed.py [--frames N] [--repeats R] [--full-every K] [--json out.json]

Renders ``N`` frames (default 90) of 1 and of 5 robots driving arcs under a tilted camera (markers
of ~32 px), then per frame runs, alternately on the same frame, :meth:`MarkerDetector.detect` on the
full frame (the baseline) and :meth:`WindowedDetector.detect` (windows around each predicted
marker, a full-frame pass every ``K`` frames, default 10, and whenever one of the robots' ids is
not tracked: lost or not yet seen), best of
``R`` repeats per frame (the windowed detector's state advances once per frame: repeats re-run the
same frame from a copy of its state). The table gives the median and mean per frame [ms], the
ratio of medians (target >= 3x) and of means, and the largest corner difference between the two
(must be <= 0.01 px).
"""

from __future__ import annotations

import argparse
import copy
import json
import statistics
import time

import numpy as np

from pixelpath.geometry import PinholeCamera
from pixelpath.sim.render import Renderer
from pixelpath.vision.detect import MarkerDetector
from pixelpath.vision.windowed import WindowedDetector

W, H = 1280, 720


def frames(n_robots: int, n_frames: int, seed: int) -> list[np.ndarray]:
    cam = PinholeCamera(W, H, focal_px=1000.0, height_m=2.2, tilt_deg=30.0)
    rng = np.random.default_rng(seed)
    image_to_plane = np.linalg.inv(cam.plane_to_image(0.05).matrix)
    # spread out (robots that collide hide each other's markers, which forces full passes)
    spots = np.array([[640, 360], [320, 200], [960, 200], [320, 520], [960, 520]], dtype=float)
    uv = spots[:n_robots] + rng.uniform(-40, 40, (n_robots, 2))
    q = np.column_stack([uv, np.ones(n_robots)]) @ image_to_plane.T
    poses = np.column_stack([q[:, :2] / q[:, 2:], rng.uniform(-np.pi, np.pi, n_robots)])
    turn = rng.uniform(0.03, 0.06, n_robots) * rng.choice([-1, 1], n_robots)
    r = Renderer(W, H)
    out = []
    for _ in range(n_frames):
        poses = poses + np.column_stack(
            [0.008 * np.cos(poses[:, 2]), 0.008 * np.sin(poses[:, 2]), turn]
        )
        out.append(r.render(cam.world_to_image, poses, list(range(n_robots)), rng).image)
    return out


def bench(
    images: list[np.ndarray], n_robots: int, repeats: int, full_every: int
) -> dict[str, float]:
    det = MarkerDetector()
    win = WindowedDetector(det, full_every=full_every, expected=range(n_robots))
    t_full: list[float] = []
    t_win: list[float] = []
    worst = 0.0
    for im in images:
        best_f = best_w = float("inf")
        keys = ("_last", "_velocity", "_since_full", "_full", "_windowed", "_n_windows")
        state = copy.deepcopy([getattr(win, k) for k in keys])
        for _ in range(repeats):
            t0 = time.perf_counter()
            a = det.detect(im)
            best_f = min(best_f, time.perf_counter() - t0)
            for k, v in zip(keys, copy.deepcopy(state), strict=True):
                setattr(win, k, v)
            t0 = time.perf_counter()
            b = win.detect(im)
            best_w = min(best_w, time.perf_counter() - t0)
        t_full.append(best_f)
        t_win.append(best_w)
        oa, ob = np.argsort(a.ids, kind="stable"), np.argsort(b.ids, kind="stable")
        if a.ids[oa].tolist() != b.ids[ob].tolist():
            worst = float("inf")
        elif len(a):
            worst = max(worst, float(np.abs(a.corners_px[oa] - b.corners_px[ob]).max()))
    mf, mw = statistics.median(t_full) * 1e3, statistics.median(t_win) * 1e3
    af, aw = statistics.fmean(t_full) * 1e3, statistics.fmean(t_win) * 1e3
    st = win.stats
    return {
        "full_median_ms": mf,
        "windowed_median_ms": mw,
        "ratio_median": mf / mw,
        "full_mean_ms": af,
        "windowed_mean_ms": aw,
        "ratio_mean": af / aw,
        "max_corner_diff_px": worst,
        "full_passes": st.full_frames,
        "windowed_passes": st.windowed_frames,
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--frames", type=int, default=90)
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--full-every", type=int, default=10)
    parser.add_argument("--json", type=str, default=None, help="also write the numbers here")
    args = parser.parse_args()
    res: dict[str, dict[str, float]] = {}
    print(
        f"{W}x{H}, {args.frames} frames, best of {args.repeats}, full pass every {args.full_every}"
    )
    print(
        f"{'robots':>6s} {'full med':>9s} {'win med':>8s} {'ratio':>6s}   "
        f"{'full mean':>9s} {'win mean':>8s} {'ratio':>6s}   {'max diff px':>11s} {'passes':>8s}"
    )
    for n in (1, 5):
        r = bench(frames(n, args.frames, seed=n), n, args.repeats, args.full_every)
        res[f"{n}_robots"] = r
        print(
            f"{n:6d} {r['full_median_ms']:9.2f} {r['windowed_median_ms']:8.2f} "
            f"{r['ratio_median']:5.1f}x   {r['full_mean_ms']:9.2f} {r['windowed_mean_ms']:8.2f} "
            f"{r['ratio_mean']:5.1f}x   {r['max_corner_diff_px']:11.2e} "
            f"{int(r['full_passes']):3d}/{int(r['windowed_passes']):<3d}"
        )
    print("target: ratio of medians >= 3x; max diff <= 0.01 px (passes: full/windowed)")
    if args.json:
        with open(args.json, "w", encoding="utf-8") as fh:
            json.dump(res, fh, indent=2)


if __name__ == "__main__":
    main()
