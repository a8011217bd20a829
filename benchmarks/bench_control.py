"""Cost of one control update (observer + reference + flatness controller), and simulator speed.

    python benchmarks/bench_control.py [--repeats N] [--json out.json]

Prints medians over repeated runs (the machines are shared and noisy) next to the targets of the
core issue: one update <= 50 us for a single robot, <= 2 us per robot at 1000 robots (batched).
"""

from __future__ import annotations

import argparse
import json
import statistics
import time

import numpy as np

from pixelpath.control import FlatnessController, Gains, ProbeConfig, RobotLimits
from pixelpath.estimation import ImageObserver, ObserverGains
from pixelpath.geometry import ImageModel, PinholeCamera
from pixelpath.path.references import CircleReference
from pixelpath.scenario import load_example
from pixelpath.sim.world import simulate


def _setup(
    n: int, seed: int = 0
) -> tuple[ImageObserver, FlatnessController, CircleReference, np.ndarray]:
    cam = PinholeCamera(1280, 720, 1000.0, 3.0, 20.0, 10.0, 2.0)
    model = ImageModel.from_ground_to_image(cam.ground_to_image, cam.principal)
    dt = 1.0 / 30.0
    observer = ImageObserver(ObserverGains.steady_state_kalman(dt, 10.0, 0.5), n_robots=n)
    controller = FlatnessController(
        model,
        Gains.from_natural_frequency(1.5),
        RobotLimits(),
        dt,
        n_robots=n,
        probe=ProbeConfig(duration_s=0.0),
    )
    ref = CircleReference((640.0, 360.0), 30.0, radius_px=150.0)
    rng = np.random.default_rng(seed)
    start = ref.at(0.0).position_px + rng.normal(0, 5, (n, 2))
    observer.step(0.0, start)
    controller.speed_mps[:] = 0.1
    return observer, controller, ref, rng.normal(0, 0.5, (256, n, 2))


def time_update(n: int, steps: int) -> float:
    """Median seconds per update over ``steps`` updates for ``n`` robots (batched)."""
    observer, controller, ref, noise = _setup(n)
    dt = controller.dt_s
    times = []
    pos = ref.at(0.0).position_px
    for k in range(1, steps + 1):
        t = k * dt
        meas = pos + noise[k % noise.shape[0]]
        t0 = time.perf_counter()
        est = observer.step(t, meas)
        r = ref.at(t)
        out = controller.step(t, est, r, tracked=observer.tracked)
        observer.push_input(t, out.flat_accel_px_s2)
        times.append(time.perf_counter() - t0)
        pos = r.position_px
    return statistics.median(times)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[1])
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--json", metavar="FILE")
    args = ap.parse_args()
    rows = []
    for n, target_us in ((1, 50.0), (100, 2.0), (1000, 2.0)):
        steps = 2000 if n < 1000 else 500
        med = statistics.median(time_update(n, steps) for _ in range(args.repeats))
        per_robot = med / n * 1e6
        rows.append(
            {
                "robots": n,
                "update_us": med * 1e6,
                "per_robot_us": per_robot,
                "target_per_robot_us": target_us if n > 1 else None,
                "target_update_us": target_us if n == 1 else None,
            }
        )
    sim_rates = []
    scenario = load_example("circle")
    for _ in range(max(1, args.repeats // 2)):
        r = simulate(scenario)
        sim_rates.append(scenario.config.run.duration_s / r.wall_time_s)
    print("one control update = observer + reference + flatness controller (median)")
    print(f"{'robots':>7} | {'update [us]':>12} | {'per robot [us]':>15} | target")
    print("-" * 60)
    for row in rows:
        target = (
            f"<= {row['target_update_us']:g} us/update"
            if row["robots"] == 1
            else f"<= {row['target_per_robot_us']:g} us/robot"
        )
        ok = (row["update_us"] <= 50.0) if row["robots"] == 1 else (row["per_robot_us"] <= 2.0)
        print(
            f"{row['robots']:>7} | {row['update_us']:>12.1f} | {row['per_robot_us']:>15.3f} | "
            f"{target} {'(met)' if ok else '(MISSED)'}"
        )
    print()
    print(
        f"simulator (circle example, 30 Hz, 1 robot, with logging): "
        f"{statistics.median(sim_rates):.0f}x real time (median of {len(sim_rates)})"
    )
    if args.json:
        with open(args.json, "w") as fh:
            json.dump(
                {"updates": rows, "sim_realtime_factor": statistics.median(sim_rates)}, fh, indent=2
            )


if __name__ == "__main__":
    main()
