"""The loop's per-robot step: observer + reference (closest point) + controller + supervisor.

    python benchmarks/bench_step.py [--repeats 5] [--baseline-python OLD/bin/python] [--json out.json]

Cases (the runtime issue's targets):

* one robot on the demo's waypoint path (target <= 20 us per step);
* 100 robots, each on its own waypoint path (target <= 3 us per robot);
* 1000 robots on timed curves (target <= 0.5 us per robot);
* the one-robot step with each observer (``[observer] kind``: the EKF, the default, and the linear
  ``kalman``), and the EKF alone on one robot (its step, command correction and command push).

The kernels in use are reported: ``c`` (the compiled extension, ``pip install .``) or ``python``
(the reference forms; forced with ``PIXELPATH_KERNEL=python``, or what a source tree without the
built extension runs).

Each case replays realistic measurements (the robots' true positions along their paths with 0.5 px
noise) through ``Loop.step`` and takes the median over frames of the wall time of one step, then
the median over repeats. ``--baseline-python`` runs the same one-robot case on an older pixelpath
(e.g. commit ba8244a installed in a virtualenv), where the loop was written inline in the
simulator: there the step is the same composition of the observer, ``PathFollower.at`` and
``FlatnessController.step`` that the old simulator made each frame; it alternates with the current
one-robot case, repeat by repeat. The machine is shared: quote medians, ratios and the load (the
table's last line).

Measured with the compiled kernels (2-core machine shared by several sessions, ``--repeats 2``, see
``docs/architecture.md`` for the runs and their loads): one robot ~12 us, 100 robots on their own
paths ~2 us per robot, 1000 robots on curves ~0.46 us per robot, all with the default EKF.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import time
from typing import Any

import numpy as np


def _demo_waypoints() -> list[list[float]]:
    """The built-in demo's waypoints (the same path as ``pixelpath demo``)."""
    import tomllib

    from pixelpath.scenario import example_text

    return list(tomllib.loads(example_text("demo"))["reference"]["waypoints_px"])


DEMO = _demo_waypoints()
FRAMES = 400


def _camera() -> Any:
    from pixelpath.geometry import ImageModel, PinholeCamera

    cam = PinholeCamera(1280, 720, focal_px=1000, height_m=3.0, tilt_deg=20, yaw_deg=5, roll_deg=1)
    return cam, ImageModel.from_ground_to_image(cam.ground_to_image, cam.principal)


def _track(path: Any, n: int, speed_px_s: float, rng: np.random.Generator) -> np.ndarray:
    """Positions along ``path`` at constant image speed, with 0.5 px noise, (n, 2)."""
    arc = np.minimum(np.arange(n) * speed_px_s / 30.0, path.length_px)
    return np.asarray(path.point(path.s_at_arc_length(arc))) + 0.5 * rng.standard_normal((n, 2))


def _median_step(step: Any, frames: int) -> float:
    times = []
    for k in range(frames):
        t0 = time.perf_counter()
        step(k)
        times.append(time.perf_counter() - t0)
    return statistics.median(times[20:])


def one_robot_new(repeats: int, observer: str | None = None) -> float:
    from pixelpath.control import RobotLimits
    from pixelpath.path import QuadraticPath
    from pixelpath.records import Measurement
    from pixelpath.runtime import Loop, ObserverSpec, PathTask, RobotSpec

    _, model = _camera()
    path = QuadraticPath.from_waypoints(DEMO)
    spec = ObserverSpec() if observer is None else ObserverSpec(kind=observer)  # type: ignore[arg-type]
    out = []
    for r in range(repeats):
        track = _track(path, FRAMES, 30.0, np.random.default_rng(r))
        loop = Loop(
            [RobotSpec("a", RobotLimits(), task=PathTask(path, 30.0))],
            model,
            dt_s=1 / 30,
            observer=spec,
        )
        meas = [[Measurement(k / 30, "a", track[k])] for k in range(FRAMES)]
        out.append(_median_step(lambda k, loop=loop, meas=meas: loop.step(k / 30, meas[k]), FRAMES))
    return statistics.median(out)


def ekf_alone(repeats: int) -> float:
    """The EKF of one robot: step1, correct1 and push_command1 per frame (a robot in a turn)."""
    from pixelpath.estimation import EkfObserver
    from pixelpath.kinematics import step_unicycle

    cam, model = _camera()
    g = cam.ground_to_image
    out = []
    for r in range(repeats):
        rng = np.random.default_rng(300 + r)
        pose = np.array([*g.inverse.apply(np.array([400.0, 400.0])), 0.3])
        meas = []
        for _ in range(FRAMES):
            meas.append((g.apply(pose[:2]) + 0.5 * rng.standard_normal(2)).tolist())
            pose = step_unicycle(pose, 0.15, 0.2, 1 / 30)
        ekf = EkfObserver(model, dt_s=1 / 30)

        def step(k: int, ekf: Any = ekf, meas: Any = meas) -> None:
            t = k / 30
            ekf.step1(t, meas[k][0], meas[k][1])
            s, w = ekf.correct1(0.15, 0.2)
            ekf.push_command1(t, s, w)

        out.append(_median_step(step, FRAMES))
    return statistics.median(out)


def one_robot_old(repeats: int) -> float:
    """The same frame on the pre-runtime code: observer, PathFollower.at, controller, as the old
    simulator's inline loop composed them (no supervisor existed)."""
    from pixelpath.control import FlatnessController, Gains, RobotLimits
    from pixelpath.estimation.observer import ImageObserver, ObserverGains
    from pixelpath.path import QuadraticPath
    from pixelpath.path.follow import PathFollower

    _, model = _camera()
    path = QuadraticPath.from_waypoints(DEMO)
    out = []
    for r in range(repeats):
        track = _track(path, FRAMES, 30.0, np.random.default_rng(r))
        obs = ImageObserver(ObserverGains.steady_state_kalman(1 / 30, 10.0, 0.5))
        fol = PathFollower(path, speed_px_s=30.0, dt_s=1 / 30, window_forward_px=20.0)
        ctl = FlatnessController(model, Gains.from_natural_frequency(1.5), RobotLimits(), 1 / 30)

        def step(
            k: int, obs: Any = obs, fol: Any = fol, ctl: Any = ctl, track: Any = track
        ) -> None:
            t = k / 30
            est = obs.step(t, track[k][None])
            ref = fol.at(t, est.position_px)
            o = ctl.step(t, est, ref, tracked=obs.tracked)
            obs.push_input(t, o.flat_accel_px_s2)

        out.append(_median_step(step, FRAMES))
    return statistics.median(out)


def _observer(kind: str | None) -> Any:
    from pixelpath.runtime import ObserverSpec

    return ObserverSpec() if kind is None else ObserverSpec(kind=kind)  # type: ignore[arg-type]


def many_paths(repeats: int, n: int = 100, observer: str | None = None) -> float:
    from pixelpath.control import RobotLimits
    from pixelpath.path import QuadraticPath
    from pixelpath.records import MeasurementBatch
    from pixelpath.runtime import Loop, PathTask, RobotSpec

    _, model = _camera()
    out = []
    for r in range(repeats):
        rng = np.random.default_rng(100 + r)
        paths, tracks = [], []
        for _ in range(n):
            start = rng.uniform([150, 150], [600, 550])
            pts = [start]
            heading = rng.uniform(-0.5, 0.5)
            for _ in range(5):
                heading += rng.uniform(-0.8, 0.8)
                pts.append(
                    pts[-1] + rng.uniform(60, 110) * np.array([np.cos(heading), np.sin(heading)])
                )
            p = QuadraticPath.from_waypoints(np.clip(pts, 20, [1260, 700]))
            paths.append(p)
            tracks.append(_track(p, FRAMES, 30.0, rng))
        specs = [RobotSpec(i, RobotLimits(), task=PathTask(p, 30.0)) for i, p in enumerate(paths)]
        loop = Loop(specs, model, dt_s=1 / 30, observer=_observer(observer))
        pos = np.stack(tracks, axis=1)  # (frames, n, 2)
        names = loop.robots
        batches = [MeasurementBatch(k / 30, names, pos[k]) for k in range(FRAMES)]
        out.append(_median_step(lambda k, loop=loop, b=batches: loop.step(k / 30, b[k]), FRAMES))
    return statistics.median(out) / n


def many_curves(repeats: int, n: int = 1000, observer: str | None = None) -> float:
    from pixelpath.control import RobotLimits
    from pixelpath.path.references import CircleReference
    from pixelpath.records import MeasurementBatch
    from pixelpath.runtime import CurveTask, Loop, RobotSpec

    _, model = _camera()
    out = []
    for r in range(repeats):
        rng = np.random.default_rng(200 + r)
        centers = rng.uniform([300, 250], [900, 450], (n, 2))
        refs = [CircleReference((float(c[0]), float(c[1])), 30.0, radius_px=100.0) for c in centers]
        loop = Loop(
            [RobotSpec(i, RobotLimits(), task=CurveTask(c)) for i, c in enumerate(refs)],
            model,
            dt_s=1 / 30,
            observer=_observer(observer),
        )
        t = np.arange(FRAMES) / 30
        pos = np.stack([np.asarray(c.at(t).position_px) for c in refs], axis=1)
        pos = pos + 0.5 * rng.standard_normal(pos.shape)
        names = loop.robots
        batches = [MeasurementBatch(k / 30, names, pos[k]) for k in range(FRAMES)]
        out.append(_median_step(lambda k, loop=loop, b=batches: loop.step(k / 30, b[k]), FRAMES))
    return statistics.median(out) / n


def _old_one_robot(python: str) -> float:
    """One repeat of the one-robot case on the baseline install [s]."""
    res = subprocess.run(
        [python, __file__, "--old-only", "--repeats", "1"],
        capture_output=True,
        text=True,
        check=True,
    )
    return float(json.loads(res.stdout.strip().splitlines()[-1])["one_robot_old_us"]) * 1e-6


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--baseline-python", metavar="PYTHON", help="an older install to compare with")
    ap.add_argument("--json", metavar="FILE")
    ap.add_argument("--old-only", action="store_true", help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.old_only:
        print(json.dumps({"one_robot_old_us": 1e6 * one_robot_old(args.repeats)}))
        return
    from pixelpath.runtime import kernel_backend

    backend = kernel_backend()
    load_before = os.getloadavg()[0]
    # the one-robot case alternates with the baseline, repeat by repeat (a change in the machine's
    # load hits both)
    new_one, old_one = [], []
    for _ in range(args.repeats):
        new_one.append(one_robot_new(1))
        if args.baseline_python:
            old_one.append(_old_one_robot(args.baseline_python))
    rows: dict[str, float] = {}
    rows["one_robot_us"] = 1e6 * statistics.median(new_one)
    rows["one_robot_kalman_us"] = 1e6 * one_robot_new(args.repeats, "kalman")
    rows["ekf_alone_us"] = 1e6 * ekf_alone(args.repeats)
    rows["paths_100_us_per_robot"] = 1e6 * many_paths(args.repeats)
    rows["curves_1000_us_per_robot"] = 1e6 * many_curves(args.repeats)
    rows["paths_100_kalman_us_per_robot"] = 1e6 * many_paths(args.repeats, observer="kalman")
    rows["curves_1000_kalman_us_per_robot"] = 1e6 * many_curves(args.repeats, observer="kalman")
    old = None
    if old_one:
        old = 1e6 * statistics.median(old_one)
        rows["one_robot_baseline_us"] = old
    rows["load_1min"] = max(load_before, os.getloadavg()[0])
    print(f"kernels: {backend} (PIXELPATH_KERNEL=python forces the Python forms)")
    print(f"{'case':<42} {'median':>12} {'target':>10} {'baseline':>12}")
    print(
        f"{'one robot, demo path (per step)':<42} {rows['one_robot_us']:>9.1f} us {'<= 20 us':>10} "
        f"{(f'{old:.1f} us' if old else '-'):>12}"
    )
    print(
        f"{'one robot, linear observer (kalman)':<42} {rows['one_robot_kalman_us']:>9.1f} us "
        f"{'<= 20 us':>10} {'-':>12}"
    )
    print(
        f"{'the EKF alone, one robot (per step)':<42} {rows['ekf_alone_us']:>9.1f} us {'-':>10} {'-':>12}"
    )
    print(
        f"{'100 robots, own paths (per robot)':<42} {rows['paths_100_us_per_robot']:>9.2f} us {'<= 3 us':>10} {'-':>12}"
    )
    print(
        f"{'1000 robots, curves (per robot)':<42} {rows['curves_1000_us_per_robot']:>9.3f} us {'<= 0.5 us':>10} {'-':>12}"
    )
    print(
        f"{'100 robots, own paths, linear observer':<42} {rows['paths_100_kalman_us_per_robot']:>9.2f} us {'<= 3 us':>10} {'-':>12}"
    )
    print(
        f"{'1000 robots, curves, linear observer':<42} {rows['curves_1000_kalman_us_per_robot']:>9.3f} us {'<= 0.5 us':>10} {'-':>12}"
    )
    if old:
        print(f"one robot: {old / rows['one_robot_us']:.1f}x faster than the baseline")
    print(f"machine load (1 min average, the higher of before and after): {rows['load_1min']:.2f}")
    if args.json:
        with open(args.json, "w", encoding="utf-8") as fh:
            json.dump({**rows, "backend": backend}, fh, indent=2)


if __name__ == "__main__":
    sys.exit(main())
