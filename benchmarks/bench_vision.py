"""Cost of the vision pipeline per frame, and renderer speed, at 1280x720.

    python benchmarks/bench_vision.py [--frames N] [--repeats R] [--json out.json]

Renders ~100 frames (1-4 robots driving, 4 floor landmarks, tilted camera) once, then per frame:

* ``cv2 detectMarkers``: the OpenCV call alone, with exactly the detector parameters pixelpath uses
  (SUBPIX refinement, its window) — the baseline;
* ``detect + track``: :meth:`MarkerDetector.detect` (the same call plus conversion to float64
  ``Detections``) and :meth:`MarkerTracker.update` (ids to robots, border test, centre and heading);
  target: at most 15 % above the baseline;
* ``stabilise``: :meth:`Stabilizer.estimate` from the landmarks (informational).

Both pipelines run on the same frames, alternately, best of ``--repeats`` per frame, and the table
shows medians over frames (the machines are shared and noisy; the per-frame ratio is the steadier
number). Then the renderer: frames per second
with a static camera (the floor is cached) and a moving camera (the floor is re-warped every frame),
against the 30 Hz real-time budget of 33 ms. Last, the closed-loop sensors of
``pixelpath.sim.vision_sensing``: one ``RenderedSensor.measure`` (render, detect, stabilise, track)
per frame for a fixed and a swaying camera (3°, roll 1°, five landmarks), with the error of the
measurement against the true marker centre in the reference image, and the analytic moving-camera
sensor's cost.
"""

from __future__ import annotations

import argparse
import json
import statistics
import time
from collections.abc import Callable
from typing import Any

import numpy as np

from pixelpath.geometry import PinholeCamera
from pixelpath.sim.render import Landmark, Renderer
from pixelpath.vision import MarkerDetector, MarkerTracker, Stabilizer

W, H = 1280, 720
LANDMARKS = [(40, (-1.3, -0.6)), (41, (1.3, -0.6)), (42, (1.2, 0.9)), (43, (-1.2, 0.95))]
ROBOT_IDS = [1, 2, 3, 4]


def _camera(k: int = 0, moving: bool = False) -> np.ndarray:
    if not moving:
        return PinholeCamera(W, H, 1000.0, 2.6, tilt_deg=20.0).world_to_image
    return PinholeCamera(
        W,
        H,
        1000.0,
        2.6 + 0.02 * np.sin(0.3 * k),
        tilt_deg=20.0 + 2.0 * np.sin(0.21 * k),
        yaw_deg=2.0 * np.sin(0.13 * k),
        roll_deg=1.5 * np.sin(0.17 * k),
    ).world_to_image


def _poses(k: int, n: int) -> np.ndarray:
    t = k / 30.0
    base = np.array([[-0.6, -0.2], [0.5, -0.3], [0.4, 0.5], [-0.5, 0.45]])[:n]
    phase = np.arange(n)
    xy = base + 0.15 * np.column_stack([np.cos(t + phase), np.sin(t + phase)])
    return np.column_stack([xy, t + phase + np.pi / 2])


def _time(fn: Callable[[], Any], repeats: int) -> float:
    best = float("inf")
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        best = min(best, time.perf_counter() - t0)
    return best


def _time_pair(
    fn_a: Callable[[], Any], fn_b: Callable[[], Any], repeats: int
) -> tuple[float, float]:
    """Best-of-``repeats`` times of two functions run alternately (A B B A A B ...), so that load
    changes on a shared machine hit both alike."""
    best_a = best_b = float("inf")
    for r in range(repeats):
        order = ((0, fn_a), (1, fn_b)) if r % 2 == 0 else ((1, fn_b), (0, fn_a))
        for which, fn in order:
            t0 = time.perf_counter()
            fn()
            dt = time.perf_counter() - t0
            if which == 0:
                best_a = min(best_a, dt)
            else:
                best_b = min(best_b, dt)
    return best_a, best_b


def bench_pipeline(frames: int, repeats: int) -> dict[str, float]:
    renderer = Renderer(
        W, H, landmarks=[Landmark(i, np.array(xy), 0.12, 0.3 * i) for i, xy in LANDMARKS]
    )
    rng = np.random.default_rng(0)
    p = _camera()
    images, robots = [], []
    for k in range(frames):
        n = 1 + k % 4
        images.append(renderer.render(p, _poses(k, n), ROBOT_IDS[:n], rng).image)
        robots.append(n)
    detector = MarkerDetector()
    cv_detector = detector.opencv_detector  # the very same ArucoDetector and parameters
    tracker = MarkerTracker(
        {i: f"r{i}" for i in ROBOT_IDS},
        image_size_px=(W, H),
        ignore_ids=[i for i, _ in LANDMARKS],
    )
    stab = Stabilizer.from_reference_frame(detector.detect(images[0]), [i for i, _ in LANDMARKS])
    base, full, track_only, stabilise, control = [], [], [], [], []
    found = 0
    for k, img in enumerate(images):

        def pipeline(img: np.ndarray = img, k: int = k) -> None:
            tracker.update(detector.detect(img), k / 30.0)

        t_a, t_b = _time_pair(lambda img=img: cv_detector.detectMarkers(img), pipeline, repeats)
        base.append(t_a)
        full.append(t_b)
        c_a, c_b = _time_pair(
            lambda img=img: cv_detector.detectMarkers(img),
            lambda img=img: cv_detector.detectMarkers(img),
            repeats,
        )
        control.append(c_b / c_a)
        det = detector.detect(img)
        found += len(tracker.update(det, k / 30.0).measurements)
        track_only.append(_time(lambda det=det, k=k: tracker.update(det, k / 30.0), repeats))
        stabilise.append(_time(lambda det=det: stab.estimate(det), repeats))
    med_base = statistics.median(base)
    med_full = statistics.median(full)
    ratios = [b / a for a, b in zip(base, full, strict=True)]
    return {
        "frames": float(frames),
        "robots_per_frame_mean": float(np.mean(robots)),
        "measurements_per_frame_mean": found / frames,
        "detect_markers_ms": 1e3 * med_base,
        "detect_track_ms": 1e3 * med_full,
        "overhead_pct": 100.0 * (med_full / med_base - 1.0),
        "overhead_pct_median_of_ratios": 100.0 * (statistics.median(ratios) - 1.0),
        "control_pct_median_of_ratios": 100.0 * (statistics.median(control) - 1.0),
        "track_only_ms": 1e3 * statistics.median(track_only),
        "stabilize_ms": 1e3 * statistics.median(stabilise),
    }


def bench_render(frames: int) -> dict[str, float]:
    renderer = Renderer(
        W, H, landmarks=[Landmark(i, np.array(xy), 0.12, 0.3 * i) for i, xy in LANDMARKS]
    )
    rng = np.random.default_rng(1)
    out: dict[str, float] = {}
    for moving in (False, True):
        for n in (1, 4):
            renderer.render(_camera(0, moving), _poses(0, n), ROBOT_IDS[:n], rng)  # warm up
            times = []
            for k in range(frames):
                p = _camera(k + 1, moving)
                t0 = time.perf_counter()
                renderer.render(p, _poses(k, n), ROBOT_IDS[:n], rng)
                times.append(time.perf_counter() - t0)
            key = f"render_{'moving' if moving else 'static'}_{n}robot"
            out[f"{key}_ms"] = 1e3 * statistics.median(times)
            out[f"{key}_fps"] = 1.0 / statistics.median(times)
    return out


def _loop_scenario(mode: str, moving: bool) -> Any:
    """The demo camera with five floor landmarks, optionally swaying 3° (roll 1°, 8 s period)."""
    from pixelpath.scenario import parse_scenario

    corners = [[170, 150], [1110, 150], [1110, 610], [170, 610], [640, 110]]
    camera: dict[str, Any] = {"tilt_deg": 20.0, "yaw_deg": 5.0, "roll_deg": 1.0}
    if moving:
        camera["motion"] = {"sway_amplitude_deg": 3.0, "roll_amplitude_deg": 1.0, "period_s": 8.0}
    return parse_scenario(
        {
            "camera": camera,
            "robot": {"start_px": [640, 360]},
            "reference": {"kind": "circle", "radius_px": 150.0},
            "sensing": {"mode": mode},
            "landmarks": [
                {"id": 10 + i, "center_px": c, "size_m": 0.12} for i, c in enumerate(corners)
            ],
        },
        source="bench",
    )


def bench_loop(frames: int) -> dict[str, float]:
    """Per-frame cost and accuracy of the closed-loop sensors (sim.vision_sensing).

    The robot drives round a 150 px circle; each frame is measured with the true position as the
    observer's prediction, and the error is the distance to the true marker centre in the
    reference image.
    """
    from pixelpath.sim.vision_sensing import MovingAnalyticSensor, RenderedSensor

    out: dict[str, float] = {}
    for moving in (False, True):
        s = _loop_scenario("rendered", moving)
        sensor = RenderedSensor.from_scenario(s, reference_rng=np.random.default_rng(7))
        rng = np.random.default_rng(2)
        centre = s.tracked_to_image.inverse.apply(np.array([640.0, 360.0]))
        times, errors, misses = [], [], 0
        for k in range(frames + 1):
            t = k / 30.0
            a = 2.0 * np.pi * t / 30.0
            xy = centre + 0.35 * np.array([np.cos(a), np.sin(a)])
            pose = np.array([xy[0], xy[1], a + np.pi / 2])
            truth = s.tracked_to_image.apply(xy)
            t0 = time.perf_counter()
            meas = sensor.measure(t, pose, rng, predicted_px=truth)
            if k == 0:
                continue  # warm-up
            times.append(time.perf_counter() - t0)
            if np.isfinite(meas[0]):
                errors.append(float(np.hypot(*(meas - truth))))
            else:
                misses += 1
        key = f"loop_rendered_{'moving' if moving else 'static'}"
        out[f"{key}_ms"] = 1e3 * statistics.median(times)
        out[f"{key}_error_mean_px"] = float(np.mean(errors))
        out[f"{key}_error_p95_px"] = float(np.percentile(errors, 95))
        out[f"{key}_missed"] = float(misses)
    s = _loop_scenario("analytic", True)
    analytic = MovingAnalyticSensor.from_scenario(s)
    rng = np.random.default_rng(3)
    times = []
    for k in range(frames):
        t0 = time.perf_counter()
        analytic.measure(k / 30.0, np.array([0.1, 0.2, 0.0]), rng)
        times.append(time.perf_counter() - t0)
    out["loop_analytic_moving_ms"] = 1e3 * statistics.median(times)
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--frames", type=int, default=100)
    parser.add_argument("--repeats", type=int, default=6)
    parser.add_argument("--json", type=str, default=None, help="also write the numbers here")
    args = parser.parse_args()
    res = bench_pipeline(args.frames, args.repeats)
    res.update(bench_render(args.frames))
    res.update(bench_loop(args.frames))
    print(
        f"vision at {W}x{H}, {args.frames} frames, {res['robots_per_frame_mean']:.1f} robots/frame"
    )
    print(f"{'stage':34s} {'median':>10s}  target")
    print(f"{'cv2 detectMarkers (SUBPIX)':34s} {res['detect_markers_ms']:8.2f}ms  baseline")
    print(
        f"{'detect + track (pixelpath)':34s} {res['detect_track_ms']:8.2f}ms  "
        f"overhead {res['overhead_pct_median_of_ratios']:+.1f} % (median of per-frame ratios; "
        f"ratio of medians {res['overhead_pct']:+.1f} %) <= 15 %"
    )
    print(
        f"{'  control: detectMarkers vs itself':34s} {'':10s}  "
        f"{res['control_pct_median_of_ratios']:+.1f} % (the harness's own bias and noise)"
    )
    print(f"{'  of which MarkerTracker.update':34s} {res['track_only_ms']:8.2f}ms")
    print(f"{'stabilise (4 landmarks, RANSAC)':34s} {res['stabilize_ms']:8.2f}ms")
    for moving in ("static", "moving"):
        for n in (1, 4):
            key = f"render_{moving}_{n}robot"
            print(
                f"{f'render, {moving} camera, {n} robot(s)':34s} {res[key + '_ms']:8.2f}ms  "
                f"{res[key + '_fps']:6.1f} fps (>= 30 fps, < 33 ms)"
            )
    for moving in ("static", "moving"):
        key = f"loop_rendered_{moving}"
        what = "fixed" if moving == "static" else "swaying"
        print(
            f"{f'sensor in the loop, {what} camera':34s} {res[key + '_ms']:8.2f}ms  < 33 ms; error "
            f"{res[key + '_error_mean_px']:.3f} px mean, {res[key + '_error_p95_px']:.3f} px p95, "
            f"{res[key + '_missed']:.0f} missed"
        )
    print(
        f"{'analytic moving-camera sensor':34s} {res['loop_analytic_moving_ms']:8.3f}ms  "
        "(5 landmarks, DLT)"
    )
    if args.json:
        with open(args.json, "w", encoding="utf-8") as fh:
            json.dump(res, fh, indent=2)


if __name__ == "__main__":
    main()
