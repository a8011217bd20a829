"""The safety filter against the Robotarium's barrier certificates, in the same harness, on the same states.

    python benchmarks/bench_safety.py [--sizes 10 40 100] [--closed-loop 10 40] [--sim 16 40]
                                      [--json out.json]

Baseline: the QP of ``rps.utilities.barrier_certificates.create_unicycle_barrier_certificate_with_boundary``
from the Robotarium's Python simulator (robotarium/robotarium_python_simulator), reimplemented here
from its published equations (not vendored): each unicycle is replaced by a single integrator at a
point ``l`` ahead of it; one QP over all robots, ``min |u - u_nom|^2`` subject to
``-2 (x_i - x_j) . (u_i - u_j) <= gamma h_ij^3`` with ``h_ij = |x_i - x_j|^2 - (r + l)^2`` for every pair
and ``+-u <= 0.4 gamma (bound -+ x - (r + l) / 2)^3`` for the four sides of a rectangular arena, solved
with cvxopt's ``qp`` at the simulator's settings (reltol = feastol = 1e-2, at most 50 iterations);
the safe single-integrator velocity is mapped back to ``(v, omega)``. Defaults as published:
gamma = 100, l = 0.03 m, |u_nom| <= 0.2 m/s. It needs ``pip install -e ".[bench]"`` (cvxopt).

1. Time per step on the same states: a swap run of N robots with pixelpath's filter is recorded
   (observer estimates, applied speeds, nominal commands) and both filters are timed on those inputs.
2. Closed loop: the swap in the harness of ``tests/control/test_safety.py`` (0.5 px noise, 2 frames of
   latency, exact unicycles) with each filter: minimum true separation / radius, arrivals, run time.
3. ``--sim``: the ``swap`` example of N robots through the simulator and the shared loop, with and
   without the filter.
"""

from __future__ import annotations

import argparse
import importlib.util
import json
import sys
import time
from pathlib import Path
from types import ModuleType
from typing import Any

import numpy as np

from pixelpath.control import RobotLimits, SafetyConfig, SafetyFilter
from pixelpath.control.safety import estimate_margin_px
from pixelpath.records import Command

try:
    from cvxopt import matrix, solvers
except ImportError as exc:  # pragma: no cover - the benchmark's own extra
    raise SystemExit('bench_safety.py needs cvxopt: pip install -e ".[bench]"') from exc

solvers.options["show_progress"] = False
solvers.options["reltol"] = 1e-2  # the Robotarium simulator's settings
solvers.options["feastol"] = 1e-2
solvers.options["maxiters"] = 50

TARGET_MS = {40: 3.0, 100: 15.0}


def _config(radius: float) -> SafetyConfig:
    """The harness's configuration (the estimate margin of its sensing)."""
    margin = estimate_margin_px(H.DT_S, H.ACCEL_NOISE_PX_S2, H.NOISE_PX, H.LATENCY_FRAMES * H.DT_S)
    return SafetyConfig(radius_m=radius, range_m=radius + 0.6, estimate_margin_px=margin)


def _harness() -> ModuleType:
    path = Path(__file__).resolve().parents[1] / "tests" / "control" / "safety_harness.py"
    spec = importlib.util.spec_from_file_location("safety_harness", path)
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    sys.modules["safety_harness"] = module
    spec.loader.exec_module(module)
    return module


H = _harness()
LIMITS = RobotLimits(max_speed_mps=0.4, max_turn_radps=2.5)


class RobotariumBarrier:
    """The Robotarium's unicycle barrier certificate with a rectangular boundary (reimplemented).

    Parameters mirror ``create_unicycle_barrier_certificate_with_boundary``: ``barrier_gain``,
    ``safety_radius`` [m], ``projection_distance`` [m], ``magnitude_limit`` [m/s] and
    ``boundary = (x_min, x_max, y_min, y_max)`` [m].
    """

    def __init__(
        self,
        *,
        safety_radius: float,
        boundary: tuple[float, float, float, float],
        barrier_gain: float = 100.0,
        projection_distance: float = 0.03,
        magnitude_limit: float = 0.2,
    ) -> None:
        self.gain = barrier_gain
        self.radius = safety_radius + projection_distance  # between the projected points
        self.l = projection_distance
        self.limit = magnitude_limit
        self.boundary = boundary

    def __call__(
        self, speed: np.ndarray, turn: np.ndarray, pose: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray]:
        n = pose.shape[0]
        cs, sn = np.cos(pose[:, 2]), np.sin(pose[:, 2])
        x = pose[:, :2] + self.l * np.stack([cs, sn], axis=-1)
        # unicycle -> single integrator at the projected point
        u_nom = np.stack(
            [cs * speed - self.l * sn * turn, sn * speed + self.l * cs * turn], axis=-1
        )
        norms = np.linalg.norm(u_nom, axis=1)
        big = norms > self.limit
        u_nom[big] *= (self.limit / norms[big])[:, None]
        i, j = np.triu_indices(n, 1)
        err = x[i] - x[j]
        h = np.sum(err * err, axis=1) - self.radius**2
        rows = len(i) + 4 * n
        a = np.zeros((rows, 2 * n))
        b = np.zeros(rows)
        k = np.arange(len(i))
        a[k, 2 * i], a[k, 2 * i + 1] = -2 * err[:, 0], -2 * err[:, 1]
        a[k, 2 * j], a[k, 2 * j + 1] = 2 * err[:, 0], 2 * err[:, 1]
        b[: len(i)] = self.gain * h**3
        x_min, x_max, y_min, y_max = self.boundary
        r2 = self.radius / 2
        base = len(i)
        for side, (col, sign, dist) in enumerate(
            [
                (1, 1.0, y_max - r2 - x[:, 1]),
                (1, -1.0, -y_min - r2 + x[:, 1]),
                (0, 1.0, x_max - r2 - x[:, 0]),
                (0, -1.0, -x_min - r2 + x[:, 0]),
            ]
        ):
            r = base + 4 * np.arange(n) + side
            a[r, 2 * np.arange(n) + col] = sign
            b[r] = 0.4 * self.gain * dist**3
        p = matrix(2.0 * np.eye(2 * n))
        q = matrix(-2.0 * u_nom.reshape(-1))
        sol = solvers.qp(p, q, matrix(a), matrix(b))
        u = np.array(sol["x"]).reshape(n, 2)
        resid = a @ u.reshape(-1) - b
        self.last_residual = float(max(resid.max(), 0.0))
        self.last_violated = int(np.count_nonzero(resid > 1e-6 * (1.0 + np.abs(b))))
        self.last_rows = rows
        # single integrator -> unicycle
        v = cs * u[:, 0] + sn * u[:, 1]
        w = (-sn * u[:, 0] + cs * u[:, 1]) / self.l
        return v, w


def _boundary_m() -> tuple[float, float, float, float]:
    """The largest axis-aligned rectangle of the (true) floor inside the image inset by 20 px."""
    w, h = H.IMAGE_SIZE
    m = 20.0
    inset = np.array(
        [
            [-0.5 + m, -0.5 + m],
            [w - 0.5 - m, -0.5 + m],
            [w - 0.5 - m, h - 0.5 - m],
            [-0.5 + m, h - 0.5 - m],
        ]
    )
    g = H.CAMERA.ground_to_image.inverse.apply(inset)  # TL, TR, BR, BL
    return (
        max(g[0, 0], g[3, 0]),
        min(g[1, 0], g[2, 0]),
        max(g[2, 1], g[3, 1]),
        min(g[0, 1], g[1, 1]),
    )


class RobotariumInHarness:
    """The harness's filter signature around :class:`RobotariumBarrier`: poses on the camera's floor
    from the same estimates (heading from the estimated velocity, remembered at low speed)."""

    def __init__(self, radius_m: float) -> None:
        self.barrier = RobotariumBarrier(safety_radius=radius_m, boundary=_boundary_m())
        self.heading: np.ndarray | None = None
        self.times: list[float] = []
        self.cpu: list[float] = []
        self.residuals: list[float] = []
        self.violated: list[int] = []
        self.rows: list[int] = []

    def poses(self, c: np.ndarray, cd: np.ndarray) -> np.ndarray:
        i2g = H.CAMERA.ground_to_image.inverse
        w = i2g.apply(c)
        vel = (i2g.apply(c + 1e-3 * cd) - w) / 1e-3
        ang = np.arctan2(vel[:, 1], vel[:, 0])
        fresh = np.hypot(vel[:, 0], vel[:, 1]) > 0.03
        if self.heading is None:
            self.heading = ang
        self.heading = np.where(fresh, ang, self.heading)
        return np.concatenate([w, self.heading[:, None]], axis=1)

    def __call__(
        self, c: np.ndarray, cd: np.ndarray, prev: np.ndarray, nom: Command, act: np.ndarray
    ) -> Command:
        pose = self.poses(c, cd)
        t0, c0 = time.perf_counter(), time.thread_time()
        v, w = self.barrier(np.asarray(nom.speed_mps), np.asarray(nom.turn_radps), pose)
        self.times.append(time.perf_counter() - t0)
        self.cpu.append(time.thread_time() - c0)
        self.residuals.append(self.barrier.last_residual)
        self.violated.append(self.barrier.last_violated)
        self.rows.append(self.barrier.last_rows)
        v = np.where(act, v, nom.speed_mps)
        w = np.where(act, w, nom.turn_radps)
        self.heading = (
            self.heading + np.clip(w, -LIMITS.max_turn_radps, LIMITS.max_turn_radps) * H.DT_S
        )
        return Command(v, w)


def record_states(n: int, steps: int, every: int) -> list[tuple[Any, ...]]:
    """Inputs the filter saw in a swap run with pixelpath's filter (every ``every``-th step)."""
    states: list[tuple[Any, ...]] = []
    _, _, radius = H.swap_setup(n)
    sf = SafetyFilter(
        H.camera_model(),
        _config(radius),
        LIMITS,
        H.DT_S,
        image_size_px=H.IMAGE_SIZE,
    )
    count = [0]

    def rec(
        c: np.ndarray, cd: np.ndarray, prev: np.ndarray, nom: Command, act: np.ndarray
    ) -> Command:
        desired = H.DESIRED[0].copy()
        if count[0] % every == 0:
            states.append((c.copy(), cd.copy(), prev.copy(), nom, act.copy(), desired))
        count[0] += 1
        return sf.filter(c, cd, prev, nom, active=act, desired_velocity_px_s=desired).command

    H.run_swap(n, safety=rec, horizon_s=steps * H.DT_S)
    return states


def time_on_states(n: int, states: list[tuple[Any, ...]], robotarium_states: int) -> dict[str, Any]:
    _, _, radius = H.swap_setup(n)
    ours = SafetyFilter(
        H.camera_model(),
        _config(radius),
        LIMITS,
        H.DT_S,
        image_size_px=H.IMAGE_SIZE,
    )
    t_ours: list[float] = []
    cpu_ours: list[float] = []
    infeasible = 0
    for c, cd, prev, nom, act, desired in states:
        t0, c0 = time.perf_counter(), time.thread_time()
        res = ours.filter(c, cd, prev, nom, active=act, desired_velocity_px_s=desired)
        t_ours.append(time.perf_counter() - t0)
        cpu_ours.append(time.thread_time() - c0)
        infeasible += int(res.infeasible.sum())
    rob = RobotariumInHarness(radius)
    pick = np.linspace(0, len(states) - 1, min(robotarium_states, len(states))).round().astype(int)
    for k in pick:
        c, cd, prev, nom, act, _ = states[k]
        rob(c, cd, prev, nom, act)
    return {
        "n": n,
        "ours_median_ms": 1e3 * float(np.median(t_ours)),
        "ours_p90_ms": 1e3 * float(np.percentile(t_ours, 90)),
        "ours_states": len(t_ours),
        # CPU time of the calling thread: what the step costs, less the descheduling of a loaded
        # machine (wall time is what a loop would see)
        "ours_cpu_median_ms": 1e3 * float(np.median(cpu_ours)),
        "ours_cpu_p90_ms": 1e3 * float(np.percentile(cpu_ours, 90)),
        "robotarium_cpu_median_ms": 1e3 * float(np.median(rob.cpu)),
        "robotarium_median_ms": 1e3 * float(np.median(rob.times)),
        "robotarium_p90_ms": 1e3 * float(np.percentile(rob.times, 90)),
        "robotarium_states": len(rob.times),
        # ours: robots that got the braking fallback (every other robot satisfies every row to
        # 1e-9 on the exact geometry: property-tested); the QP: its own rows' residuals
        "ours_infeasible_robots": infeasible,
        "robotarium_max_residual": float(max(rob.residuals, default=0.0)),
        "robotarium_rows_violated": int(sum(rob.violated)),
        "robotarium_rows": int(sum(rob.rows)),
    }


def closed_loop(n: int, horizon_s: float) -> dict[str, Any]:
    out: dict[str, Any] = {"n": n, "horizon_s": horizon_s}
    _, _, radius = H.swap_setup(n)
    for name, safety in (
        ("none", False),
        ("ours", True),
        ("robotarium", RobotariumInHarness(radius)),
    ):
        run = H.run_swap(n, safety=safety, horizon_s=horizon_s)
        out[name] = {
            "min_separation_over_radius": run.min_separation_m / run.radius_m,
            "collided": bool(run.min_separation_m < run.radius_m),
            "arrived": int(run.arrived.sum()),
            "run_time_s": run.total_time_s,
        }
    return out


def sim_swap(n: int, *, seed: int = 0, duration_s: float | None = None) -> dict[str, Any]:
    """The swap example of n robots through the simulator (the shared loop): without the filter
    (the robots collide), with it, and without it as "ghosts" (bodies of 0.01 mm, so that the referee
    lets them drive through each other: the swap's run time and cost with nothing in the way)."""
    import tomllib

    from pixelpath.scenario import parse_scenario
    from pixelpath.scenarios.make import swap_toml
    from pixelpath.sim.world import simulate

    out: dict[str, Any] = {"n": n, "seed": seed}
    for name, on in (("none", False), ("ours", True), ("ghosts", False)):
        doc = tomllib.loads(swap_toml(n, seed=seed, duration_s=duration_s))
        doc["safety"]["enabled"] = on
        if name == "ghosts":
            doc["markers"] = {"size_m": 1e-5, "body_radius_m": 1e-5}
        t0, c0 = time.perf_counter(), time.process_time()
        res = simulate(parse_scenario(doc, f"swap {n}"))
        cpu = time.process_time() - c0
        m = res.metrics
        radius = parse_scenario(tomllib.loads(swap_toml(n))).safety_config()
        assert radius is not None
        arrivals = [r.get("arrival_time_s") for r in m["robots"].values()]
        out[name] = {
            "min_separation_over_radius": m["min_separation_m"] / radius.radius_m,
            "collided": len(m["collisions"]),
            "arrived": m["arrived"],
            "last_arrival_s": max(a for a in arrivals if a is not None) if any(arrivals) else None,
            "sim_duration_s": m["duration_s"],
            "wall_s": time.perf_counter() - t0,
            "cpu_s": cpu,  # the process's CPU time: robust to a loaded machine's descheduling
            "frames": round(m["duration_s"] * doc["sensing"]["rate_hz"]),
            "interventions": m.get("safety", {}).get("interventions"),
        }
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--sizes", type=int, nargs="*", default=[10, 40, 100])
    parser.add_argument("--closed-loop", type=int, nargs="*", default=[10, 40])
    parser.add_argument("--horizon", type=float, default=90.0, help="closed-loop run length [s]")
    parser.add_argument(
        "--sim", type=int, nargs="*", default=[], help="also the swap example through the simulator"
    )
    parser.add_argument(
        "--sim-duration", type=float, default=None, help="--sim run length [s] (travel + 90 s)"
    )
    parser.add_argument("--json", type=Path)
    args = parser.parse_args()
    report: dict[str, Any] = {"timing": [], "closed_loop": [], "sim": []}
    print("time per step on the same states (machine shared: medians)")
    print(
        f"{'N':>4} {'ours median':>12} {'ours p90':>9} {'Robotarium median':>18} {'p90':>9} {'speed-up':>9} {'goal':>6}"
    )
    for n in args.sizes:
        states = record_states(n, steps=450, every=3)
        row = time_on_states(n, states, robotarium_states=40 if n <= 40 else 12)
        report["timing"].append(row)
        goal = TARGET_MS.get(n)
        print(
            f"{n:>4} {row['ours_median_ms']:>10.2f}ms {row['ours_p90_ms']:>7.2f}ms {row['robotarium_median_ms']:>16.1f}ms "
            f"{row['robotarium_p90_ms']:>7.1f}ms {row['robotarium_median_ms'] / row['ours_median_ms']:>8.1f}x "
            f"{'' if goal is None else f'<={goal:g}ms':>6}",
            flush=True,
        )
        print(
            f"     CPU time: ours median {row['ours_cpu_median_ms']:.2f} ms, p90 "
            f"{row['ours_cpu_p90_ms']:.2f} ms; Robotarium median "
            f"{row['robotarium_cpu_median_ms']:.1f} ms",
            flush=True,
        )
        print(
            f"     violations: ours {row['ours_infeasible_robots']} fallback robots in "
            f"{row['ours_states']} states (all others: every row to 1e-9); Robotarium "
            f"{row['robotarium_rows_violated']} of {row['robotarium_rows']} rows violated, max "
            f"residual {row['robotarium_max_residual']:.2e}",
            flush=True,
        )
    if args.closed_loop:
        print(
            "\nclosed loop, the swap (0.5 px noise, 2 frames latency): min true separation / radius, arrived"
        )
        print(f"{'N':>4} {'no filter':>16} {'ours':>22} {'Robotarium':>22}")
    for n in args.closed_loop:
        row = closed_loop(n, horizon_s=args.horizon)
        report["closed_loop"].append(row)
        cells = [
            f"{d['min_separation_over_radius']:.3f} {d['arrived']}/{n} {d['run_time_s']:.1f}s"
            for d in (row["none"], row["ours"], row["robotarium"])
        ]
        print(f"{n:>4} {cells[0]:>16} {cells[1]:>22} {cells[2]:>22}", flush=True)
    if args.sim:
        print(
            "\nthe swap example through the simulator (0.5 px, 2 frames): min sep / radius, arrived"
        )
    for n in args.sim:
        row = sim_swap(n, duration_s=args.sim_duration)
        report["sim"].append(row)
        for name in ("none", "ours", "ghosts"):
            d = row[name]
            print(
                f"{n:>4} {name:>6}: {d['min_separation_over_radius']:.3f}, collided {d['collided']}, "
                f"arrived {d['arrived']}/{n}, last arrival {d['last_arrival_s']} s of "
                f"{d['sim_duration_s']:.0f} s, wall {d['wall_s']:.1f} s, CPU {d['cpu_s']:.1f} s "
                f"({1e3 * d['cpu_s'] / max(d['frames'], 1):.2f} ms CPU per frame)",
                flush=True,
            )
    if args.json:
        args.json.write_text(json.dumps(report, indent=2))


if __name__ == "__main__":
    main()
