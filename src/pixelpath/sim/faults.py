"""Fault injection between a measurement source and the loop, for fault campaigns and tests.

:class:`FaultySource` wraps any :class:`~pixelpath.runtime.MeasurementSource` and, drawing from its
own random generator, drops detections, delays them (late frames), adds bursts of large noise,
jumps, NaN positions (a broken sensor), and stalls the whole stream (no frame at all). It records
what it delivered, so a checker knows when each robot was last really seen.
"""

from __future__ import annotations

import math
from collections import deque
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np

from pixelpath._types import FloatArray
from pixelpath.errors import ConfigError
from pixelpath.records import Measurement, RobotId
from pixelpath.runtime import MeasurementSource

__all__ = ["FaultConfig", "FaultySource", "SafetyCampaignCounts", "run_safety_campaign"]


@dataclass(frozen=True, slots=True)
class FaultConfig:
    """Probabilities per frame (per robot where it applies) and the sizes of the faults.

    Attributes
    ----------
    dropout : float
        A detection is dropped.
    delay_frames : int
        Every delivered frame is this many frames late (its measurements keep their capture time).
    burst : float
        A burst of extra noise starts (lasting ``burst_s``, of ``burst_px`` standard deviation).
    jump : float
        A detection is offset by ``jump_px`` in a random direction, for one frame.
    nan : float
        A detection's position is NaN (a broken sensor: the supervisor latches a fault).
    stall : float
        The whole stream stalls (no frame) for ``stall_s``.
    """

    dropout: float = 0.0
    delay_frames: int = 0
    burst: float = 0.0
    burst_s: float = 0.5
    burst_px: float = 5.0
    jump: float = 0.0
    jump_px: float = 80.0
    nan: float = 0.0
    stall: float = 0.0
    stall_s: float = 0.5

    def __post_init__(self) -> None:
        for name in ("dropout", "burst", "jump", "nan", "stall"):
            p = getattr(self, name)
            if not 0.0 <= p <= 1.0:
                raise ConfigError(f"faults.{name}: must be a probability in [0, 1], got {p!r}")
        if not 0 <= self.delay_frames <= 30:
            raise ConfigError(f"faults.delay_frames: must be in [0, 30], got {self.delay_frames}")
        for name in ("burst_s", "burst_px", "jump_px", "stall_s"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v >= 0.0):
                raise ConfigError(f"faults.{name}: must be a finite number >= 0, got {v!r}")


@dataclass(slots=True)
class _Log:
    """What was delivered: per tick, the robots with a finite measurement, and stalled ticks."""

    seen: list[tuple[float, frozenset[RobotId]]] = field(default_factory=list)
    stalled: list[float] = field(default_factory=list)


class FaultySource:
    """A measurement source that misbehaves as configured (see :class:`FaultConfig`)."""

    def __init__(
        self, source: MeasurementSource, config: FaultConfig, rng: np.random.Generator
    ) -> None:
        self.source = source
        self.config = config
        self.rng = rng
        self.log = _Log()
        self._queue: deque[Sequence[Measurement] | None] = deque()
        self._burst_until: dict[RobotId, float] = {}
        self._stall_until = -math.inf

    def read(self, t_s: float, predicted_px: FloatArray) -> Sequence[Measurement] | None:
        cfg, rng = self.config, self.rng
        frame = self.source.read(t_s, predicted_px)
        out: list[Measurement] | None = None
        if frame is not None:
            out = []
            for m in frame:
                if rng.random() < cfg.dropout:
                    continue
                p = np.array(m.position_px, dtype=np.float64)
                if rng.random() < cfg.burst:
                    self._burst_until[m.robot] = t_s + cfg.burst_s
                if t_s < self._burst_until.get(m.robot, -math.inf):
                    p = p + cfg.burst_px * rng.standard_normal(2)
                if rng.random() < cfg.jump:
                    a = rng.uniform(0.0, 2.0 * math.pi)
                    p = p + cfg.jump_px * np.array([math.cos(a), math.sin(a)])
                if rng.random() < cfg.nan:
                    p = np.array([math.nan, p[1]])
                out.append(Measurement(m.t_s, m.robot, p, m.heading_img_rad))
        if rng.random() < cfg.stall:
            self._stall_until = t_s + cfg.stall_s
        self._queue.append(out)
        delivered = self._queue.popleft() if len(self._queue) > cfg.delay_frames else None
        if t_s < self._stall_until:
            delivered = None
        if delivered is None:
            self.log.stalled.append(t_s)
            return None
        seen = frozenset(m.robot for m in delivered if np.all(np.isfinite(m.position_px)))
        self.log.seen.append((t_s, seen))
        return delivered


# ---------------------------------------------------------------------- the campaign
@dataclass(slots=True)
class CampaignCounts:
    """What a fault campaign saw (every count over all runs)."""

    runs: int = 0
    steps: int = 0
    nonfinite_commands: int = 0
    limit_violations: int = 0
    late_loss_stops: int = 0  # a robot moving more than one period after lost_after_s
    late_stall_stops: int = 0  # a robot moving more than one period after frame_timeout_s
    losses: int = 0
    stalls: int = 0
    faults_latched: int = 0
    arrived: int = 0
    exceptions: int = 0

    def failures(self) -> int:
        """Violations of the guarantees (must be 0)."""
        return (
            self.nonfinite_commands
            + self.limit_violations
            + self.late_loss_stops
            + self.late_stall_stops
            + self.exceptions
        )


def _campaign_scenario(rng: np.random.Generator, duration_s: float) -> dict[str, object]:
    """A short random path task with random sensing, as a scenario document."""
    start = np.array([rng.uniform(200, 500), rng.uniform(200, 520)])
    heading = rng.uniform(-math.pi, math.pi)
    pts = [start + 40.0 * np.array([math.cos(heading), math.sin(heading)])]
    for _ in range(3):
        heading += rng.uniform(-1.0, 1.0)
        pts.append(
            pts[-1] + rng.uniform(60, 120) * np.array([math.cos(heading), math.sin(heading)])
        )
    pts_arr = np.clip(np.array(pts), 40, [1240, 680])
    return {
        "robot": {
            "start_px": [float(start[0]), float(start[1])],
            "heading_deg": float(np.degrees(heading)),
        },
        "reference": {
            "kind": "waypoints",
            "waypoints_px": pts_arr.tolist(),
            "speed_px_s": float(rng.uniform(35, 70)),
        },
        "sensing": {
            "noise_px": float(rng.uniform(0.1, 2.0)),
            "latency_s": float(rng.uniform(0.0, 0.1)),
            "lost_after_s": float(rng.uniform(0.1, 0.5)),
        },
        "run": {"duration_s": duration_s, "seed": int(rng.integers(0, 2**31))},
    }


def _campaign_faults(rng: np.random.Generator) -> FaultConfig:
    return FaultConfig(
        dropout=float(rng.uniform(0.0, 0.5)),
        delay_frames=int(rng.integers(0, 4)),
        burst=float(rng.uniform(0.0, 0.05)),
        burst_px=float(rng.uniform(2.0, 30.0)),
        jump=float(rng.uniform(0.0, 0.05)),
        jump_px=float(rng.uniform(10.0, 300.0)),
        nan=float(rng.uniform(0.0, 0.01)),
        stall=float(rng.uniform(0.0, 0.02)),
        stall_s=float(rng.uniform(0.1, 1.0)),
    )


def run_fault_campaign(n_runs: int, *, seed: int = 0, duration_s: float = 8.0) -> CampaignCounts:
    """``n_runs`` short closed-loop runs, each with random sensing and random faults.

    Each step of each run is checked against the supervisor's guarantees: finite commands within the
    speed, turn-rate and acceleration limits (a stop to zero is always allowed); zero command once a
    robot has had no delivered measurement for more than ``lost_after_s`` plus one period, and once
    no frame has arrived for more than ``frame_timeout_s`` plus one period.
    """
    from pixelpath.runtime import run
    from pixelpath.scenario import parse_scenario
    from pixelpath.sim.world import prepare

    counts = CampaignCounts()
    rng = np.random.default_rng(seed)
    for _ in range(n_runs):
        counts.runs += 1
        try:
            scenario = parse_scenario(_campaign_scenario(rng, duration_s), "campaign")
        except ConfigError:
            counts.runs -= 1  # an infeasible random path: draw another next time
            continue
        sim = prepare(scenario, end_on_loss=False)
        loop, world = sim.loop, sim.world
        faulty = FaultySource(
            world, _campaign_faults(rng), np.random.default_rng(rng.integers(2**31))
        )
        outputs: list[tuple[float, float, float]] = []
        events: list[str] = []

        def on_step(
            out: object,
            outputs: list[tuple[float, float, float]] = outputs,
            events: list[str] = events,
        ) -> None:
            from pixelpath.records import LoopOutput

            assert isinstance(out, LoopOutput)
            outputs.append(
                (out.t_s, float(out.command.speed_mps[0]), float(out.command.turn_radps[0]))
            )
            events.extend(e.kind for e in out.events)

        try:
            run(loop, faulty, world, sim.clock, until=world.done, on_step=on_step)
        except Exception:  # the guarantee is also: never an exception out of the loop
            counts.exceptions += 1
            continue
        _check_run(counts, loop, faulty.log, outputs, scenario)
        counts.losses += events.count("lost")
        counts.stalls += events.count("stalled")
        counts.faults_latched += events.count("nonfinite_measurement") + events.count(
            "nonfinite_state"
        )
        counts.arrived += int(loop.state[0] == "arrived")  # stopped at the goal
    return counts


def _check_run(
    counts: CampaignCounts,
    loop: object,
    log: _Log,
    outputs: list[tuple[float, float, float]],
    scenario: object,
) -> None:
    from pixelpath.runtime import Loop
    from pixelpath.scenario import Scenario

    assert isinstance(loop, Loop) and isinstance(scenario, Scenario)
    spec = loop.specs[0]
    lim = spec.limits
    dt = loop.dt_s
    cfg = loop.supervisor.config
    robot = loop.robots[0]
    seen_at = {t: robot in seen for t, seen in log.seen}
    last_seen = -math.inf
    last_frame = -math.inf
    prev = 0.0
    started = False
    for t, speed, turn in outputs:
        counts.steps += 1
        if t in seen_at:
            last_frame = t
            if seen_at[t]:
                last_seen = t
                started = True
        if not (math.isfinite(speed) and math.isfinite(turn)):
            counts.nonfinite_commands += 1
            continue
        if not (0.0 <= speed <= lim.max_speed_mps and abs(turn) <= lim.max_turn_radps):
            counts.limit_violations += 1
        if speed != 0.0 and abs(speed - prev) > lim.max_accel_mps2 * dt * (1 + 1e-9):
            counts.limit_violations += 1
        # a robot that has not yet been seen is not moving (its task starts from rest)
        reference = last_seen if started else 0.0
        if speed != 0.0 and t - reference > cfg.lost_after_s + dt + 1e-9:
            counts.late_loss_stops += 1
        if speed != 0.0 and t - max(last_frame, 0.0) > cfg.frame_timeout_s + dt + 1e-9:
            counts.late_stall_stops += 1
        prev = speed


# ---------------------------------------------------------------------- the safety campaign
@dataclass(slots=True)
class SafetyCampaignCounts:
    """What :func:`run_safety_campaign` counted (sums over runs; the minimum over runs)."""

    runs: int = 0
    robots: int = 0
    collisions: int = 0  # robots whose body touched another's (the simulator's collision check)
    runs_below_radius: int = 0  # runs in which a true separation fell below the safety radius
    frames_below_radius: int = 0
    min_separation_over_radius: float = math.inf
    infeasible_frames: int = 0
    interventions: int = 0
    arrived: int = 0  # robots that arrived within the (short) run
    exceptions: int = 0

    def failures(self) -> int:
        """Collisions, runs below the safety radius and exceptions: must be 0."""
        return self.collisions + self.runs_below_radius + self.exceptions


def _safety_faults(rng: np.random.Generator) -> FaultConfig:
    """Dropout, extra latency and noise bursts (no jumps, NaNs or stalls: the supervisor's part)."""
    return FaultConfig(
        dropout=float(rng.uniform(0.0, 0.3)),
        delay_frames=int(rng.integers(0, 3)),
        burst=float(rng.uniform(0.0, 0.05)),
        burst_s=float(rng.uniform(0.1, 1.0)),
        burst_px=float(rng.uniform(0.5, 3.0)),
    )


def run_safety_campaign(
    n_runs: int, *, seed: int = 0, n_robots: int = 8, duration_s: float = 15.0
) -> SafetyCampaignCounts:
    """``n_runs`` swaps of ``n_robots`` with the safety filter on and random faults.

    Each run: the swap example (``pixelpath.scenarios.make.swap_toml``) with random sensing noise
    (0.2-1 px) and latency (0-3 frames), for ``duration_s`` (the robots meet in the middle after
    about 6 s), behind a :class:`FaultySource` with random dropout (0-30 %), extra delivery delay
    (0-2 frames, not known to the observer) and noise bursts (0.5-3 px for 0.1-1 s). A robot that
    is lost is stopped by the supervisor and stays an obstacle for the filter. The filter's estimate
    margins are set for the sensing of the run (its latency plus the extra delay, the larger of the
    noise and the bursts). The true poses are judged every frame.
    """
    import tomllib

    from pixelpath.control.safety import estimate_margin_px, startup_margin_m
    from pixelpath.runtime import run
    from pixelpath.scenario import parse_scenario
    from pixelpath.scenarios.make import swap_toml
    from pixelpath.sim.world import prepare

    counts = SafetyCampaignCounts()
    rng = np.random.default_rng(seed)
    for _ in range(n_runs):
        doc = tomllib.loads(
            swap_toml(
                n_robots,
                seed=int(rng.integers(0, 2**31)),
                noise_px=round(float(rng.uniform(0.2, 1.0)), 3),
                latency_frames=int(rng.integers(0, 4)),
                duration_s=duration_s,
            )
        )
        faults = _safety_faults(rng)
        # the margin for the sensing this run really has: the extra delay and the bursts are known
        # bounds of it (docs/math.md section 10); the dropout is not in the margin
        sens, dt = doc["sensing"], 1.0 / doc["sensing"]["rate_hz"]
        latency = sens["latency_s"] + faults.delay_frames * dt
        doc["safety"]["estimate_margin_px"] = estimate_margin_px(
            dt,
            doc["observer"]["accel_noise_px_s2"],
            max(sens["noise_px"], faults.burst_px if faults.burst > 0 else 0.0),
            latency,
        )
        doc["safety"]["estimate_margin_m"] = startup_margin_m(
            max(r["max_accel_mps2"] for r in doc["robots"]), latency, dt
        )
        scenario = parse_scenario(doc, "safety campaign")
        sim = prepare(scenario, end_on_loss=False)
        world = sim.world
        faulty = FaultySource(world, faults, np.random.default_rng(rng.integers(2**31)))
        loop = sim.loop
        counts.runs += 1
        counts.robots += n_robots
        infeasible = 0
        interventions = 0

        def on_step(out: object) -> None:
            nonlocal infeasible, interventions
            res = loop.safety_result  # noqa: B023 - run() calls it within this iteration
            if res is not None:
                infeasible += int(res.infeasible.sum())
                interventions += int(res.intervened.sum())

        try:
            run(loop, faulty, world, sim.clock, until=world.done, on_step=on_step)
        except Exception:  # the guarantee is also: never an exception out of the loop
            counts.exceptions += 1
            continue
        radius = world.safety_radius_m
        below = sum(r.below_radius_frames for r in world.robots)
        counts.frames_below_radius += below
        counts.runs_below_radius += int(below > 0)
        counts.collisions += sum(r.status == "collided" for r in world.robots)
        counts.arrived += sum(r.status == "arrived" for r in world.robots)
        sep = min(r.min_separation_m for r in world.robots)
        counts.min_separation_over_radius = min(counts.min_separation_over_radius, sep / radius)
        counts.infeasible_frames += infeasible
        counts.interventions += interventions
    return counts
