"""The multi-robot safety filter: configuration, the barrier guarantee, limits, exactness, fallbacks,
and closed-loop swaps (N robots on a circle driving to the antipodes) with noise and latency."""

from __future__ import annotations

import dataclasses
import importlib.util
import sys
from pathlib import Path
from types import ModuleType

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from pixelpath.control import RobotLimits, SafetyConfig, SafetyFilter, SafetyResult
from pixelpath.errors import ConfigError
from pixelpath.geometry import ImageModel, PinholeCamera
from pixelpath.kinematics import step_unicycle
from pixelpath.records import Command


def _load_harness() -> ModuleType:
    path = Path(__file__).with_name("safety_harness.py")
    spec = importlib.util.spec_from_file_location("safety_harness", path)
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    sys.modules["safety_harness"] = module
    spec.loader.exec_module(module)
    return module


harness = _load_harness()

CAM = PinholeCamera(1280, 720, focal_px=1000, height_m=3.0, tilt_deg=20)
MODEL = ImageModel.from_ground_to_image(CAM.ground_to_image, CAM.principal)
SIZE = (1280, 720)
DT = 1.0 / 30.0
LIMITS = RobotLimits(max_speed_mps=0.4, max_turn_radps=2.5, max_accel_mps2=1.0)
CONFIG = SafetyConfig(radius_m=0.25, range_m=0.9, border_margin_px=20.0)


# ------------------------------------------------------------------ an independent model of the rows
def _point_segment(x: np.ndarray, a: np.ndarray, b: np.ndarray) -> float:
    ab = b - a
    den = float(ab @ ab)
    t = 0.0 if den == 0 else min(max(float((x - a) @ ab) / den, 0.0), 1.0)
    return float(np.linalg.norm(x - (a + t * ab)))


def _segdist(p1: np.ndarray, q1: np.ndarray, p2: np.ndarray, q2: np.ndarray) -> float:
    """Distance of two planar segments: 0 if they cross, else the least end-to-segment distance."""

    def orient(a: np.ndarray, b: np.ndarray, c: np.ndarray) -> float:
        return float((b[0] - a[0]) * (c[1] - a[1]) - (b[1] - a[1]) * (c[0] - a[0]))

    o1, o2 = orient(p1, q1, p2), orient(p1, q1, q2)
    o3, o4 = orient(p2, q2, p1), orient(p2, q2, q1)
    if o1 * o2 < 0 and o3 * o4 < 0:
        return 0.0
    return min(
        _point_segment(p1, p2, q2),
        _point_segment(q1, p2, q2),
        _point_segment(p2, p1, q1),
        _point_segment(q2, p1, q1),
    )


def _border_halfplanes() -> tuple[np.ndarray, np.ndarray]:
    m = CONFIG.border_margin_px
    w, h = SIZE
    inset = np.array(
        [
            [-0.5 + m, -0.5 + m],
            [w - 0.5 - m, -0.5 + m],
            [w - 0.5 - m, h - 0.5 - m],
            [-0.5 + m, h - 0.5 - m],
        ]
    )
    quad = MODEL.to_ground(inset)
    centre = quad.mean(axis=0)
    normals = []
    for k in range(4):
        edge = quad[(k + 1) % 4] - quad[k]
        nrm = np.array([-edge[1], edge[0]]) / np.linalg.norm(edge)
        normals.append(nrm if (centre - quad[k]) @ nrm > 0 else -nrm)
    return quad, np.array(normals)


QUAD, NORMALS = _border_halfplanes()


def _segments(pose: np.ndarray, speed: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Braking segments [w, w + e v^2 / (2 a)] of robots at ``pose`` (virtual ground) and speed."""
    e = np.stack([np.cos(pose[:, 2]), np.sin(pose[:, 2])], axis=-1)
    return pose[:, :2], pose[:, :2] + e * (speed**2 / (2.0 * LIMITS.max_accel_mps2))[:, None]


def _image_state(pose: np.ndarray, speed: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Image position, velocity and marker heading of unicycles on the model's virtual ground."""
    e = np.stack([np.cos(pose[:, 2]), np.sin(pose[:, 2])], axis=-1)
    c = MODEL.to_image(pose[:, :2])
    d_img = MODEL.image_velocity(c, e)
    return c, d_img * speed[:, None], np.arctan2(d_img[:, 1], d_img[:, 0])


def _barrier_margins(
    pose: np.ndarray,
    prev: np.ndarray,
    command: Command | None,
    *,
    skip: np.ndarray | None = None,
    delta: np.ndarray | None = None,
) -> list[float]:
    """For every pair within range and every border half-plane: the exact next-period barrier
    minus what the filter promises (``h - gamma dt max(h, 0)``); all must be >= 0. Without a
    command: the current barrier values (>= 0 inside the safe set). ``skip``: robots left out."""
    gdt = CONFIG.barrier_gain_per_s * DT
    p0, q0 = _segments(pose, prev)
    if command is not None:
        nxt = step_unicycle(pose, command.speed_mps, command.turn_radps, DT)
        p1, q1 = _segments(nxt, np.asarray(command.speed_mps))
    out = []
    n = pose.shape[0]
    skip = np.zeros(n, dtype=bool) if skip is None else skip
    dl = np.zeros(n) if delta is None else delta
    for i in range(n):
        if skip[i]:
            continue
        for j in range(i + 1, n):
            if skip[j] or np.linalg.norm(pose[i, :2] - pose[j, :2]) >= CONFIG.range_m:
                continue
            rad = CONFIG.radius_m + dl[i] + dl[j]
            h0 = _segdist(p0[i], q0[i], p0[j], q0[j]) - rad
            if command is None:
                out.append(h0)
                continue
            h1 = _segdist(p1[i], q1[i], p1[j], q1[j]) - rad
            out.append(h1 - (h0 - gdt * max(h0, 0.0)))
        for k in range(4):
            d0 = min((p0[i] - QUAD[k]) @ NORMALS[k], (q0[i] - QUAD[k]) @ NORMALS[k]) - dl[i]
            if command is None:
                out.append(float(d0))
                continue
            d1 = min((p1[i] - QUAD[k]) @ NORMALS[k], (q1[i] - QUAD[k]) @ NORMALS[k]) - dl[i]
            out.append(float(d1 - (d0 - gdt * max(d0, 0.0))))
    return out


def _filter() -> SafetyFilter:
    return SafetyFilter(MODEL, CONFIG, LIMITS, DT, image_size_px=SIZE)


@st.composite
def _scenes(draw: st.DrawFn) -> tuple[np.ndarray, np.ndarray, Command]:
    n = draw(st.integers(2, 6))
    seed = draw(st.integers(0, 2**31 - 1))
    rng = np.random.default_rng(seed)
    spread = draw(st.sampled_from([0.4, 0.8, 1.6]))
    centre = MODEL.to_ground(np.array([640.0, 400.0]))
    xy = centre + rng.uniform(-spread, spread, (n, 2)) * [1.0, 0.6]
    pose = np.concatenate([xy, rng.uniform(-np.pi, np.pi, (n, 1))], axis=1)
    prev = rng.uniform(0.0, LIMITS.max_speed_mps, n) * rng.integers(0, 2, n)
    lo = np.maximum(prev - LIMITS.max_accel_mps2 * DT, 0.0)
    hi = np.minimum(prev + LIMITS.max_accel_mps2 * DT, LIMITS.max_speed_mps)
    nominal = Command(
        rng.uniform(lo, hi), rng.uniform(-LIMITS.max_turn_radps, LIMITS.max_turn_radps, n)
    )
    return pose, prev, nominal


# ------------------------------------------------------------------ configuration
@pytest.mark.parametrize(
    ("kwargs", "field"),
    [
        ({"radius_m": 0.0}, "radius_m"),
        ({"radius_m": float("nan")}, "radius_m"),
        ({"range_m": 0.2}, "range_m"),
        ({"barrier_gain_per_s": -1.0}, "barrier_gain_per_s"),
        ({"border_margin_px": -1.0}, "border_margin_px"),
        ({"obstacle_margin_m": float("inf")}, "obstacle_margin_m"),
        ({"deadlock_turn_radps": -0.1}, "deadlock_turn_radps"),
        ({"deadlock_angle_deg": 180.0}, "deadlock_angle_deg"),
    ],
)
def test_config_rejects_bad_values_naming_the_field(kwargs: dict[str, float], field: str) -> None:
    with pytest.raises(ConfigError, match=f"safety.{field}"):
        SafetyConfig(**kwargs)


def test_filter_rejects_bad_setups() -> None:
    with pytest.raises(ConfigError, match="range_m"):  # too short to stop from full speed
        SafetyFilter(
            MODEL, SafetyConfig(radius_m=0.25, range_m=0.3), LIMITS, DT, image_size_px=SIZE
        )
    with pytest.raises(ConfigError, match="barrier_gain_per_s"):
        SafetyFilter(MODEL, SafetyConfig(barrier_gain_per_s=40.0), LIMITS, DT, image_size_px=SIZE)
    with pytest.raises(ConfigError, match="border_margin_px"):
        SafetyFilter(MODEL, SafetyConfig(border_margin_px=400.0), LIMITS, DT, image_size_px=SIZE)
    with pytest.raises(ConfigError, match=r"obstacles_px\[0\]"):
        SafetyFilter(MODEL, CONFIG, LIMITS, DT, image_size_px=SIZE, obstacles_px=[[[0, 0], [1, 1]]])
    with pytest.raises(ConfigError, match="limits"):
        SafetyFilter(MODEL, CONFIG, [LIMITS, "fast"], DT, image_size_px=SIZE)  # type: ignore[list-item]
    f = SafetyFilter(MODEL, CONFIG, [LIMITS, LIMITS], DT, image_size_px=SIZE)
    with pytest.raises(ConfigError, match="expected 2 robots"):
        f.filter(
            np.zeros((3, 2)),
            np.zeros((3, 2)),
            np.zeros(3),
            Command.zeros((3,)),
            active=np.ones(3, bool),
        )
    with pytest.raises(ConfigError, match="velocity_px_s"):
        f.filter(
            np.zeros((2, 2)),
            np.zeros((3, 2)),
            np.zeros(2),
            Command.zeros((2,)),
            active=np.ones(2, bool),
        )


# ------------------------------------------------------------------ the guarantee, the limits, exactness
@settings(max_examples=150, deadline=None)
@given(_scenes())
def test_filtered_commands_keep_every_barrier_and_the_limits(
    scene: tuple[np.ndarray, np.ndarray, Command],
) -> None:
    pose, prev, nominal = scene
    n = pose.shape[0]
    c, cd, heading = _image_state(pose, prev)
    res = _filter().filter(c, cd, prev, nominal, active=np.ones(n, bool), heading_img_rad=heading)
    v, w = np.asarray(res.command.speed_mps), np.asarray(res.command.turn_radps)
    # the limits, exactly
    assert np.all(v >= np.maximum(prev - LIMITS.max_accel_mps2 * DT, 0.0))
    assert np.all(v <= np.minimum(prev + LIMITS.max_accel_mps2 * DT, LIMITS.max_speed_mps))
    assert np.all(np.abs(w) <= LIMITS.max_turn_radps)
    # every barrier of the robots that found a feasible input, judged on the exact next-period
    # geometry (not on the filter's own bound)
    margins = _barrier_margins(pose, prev, res.command, skip=res.infeasible)
    assert min(margins, default=0.0) >= -1e-9
    # inside the safe set braking is always feasible: no fallback there
    if min(_barrier_margins(pose, prev, None), default=0.0) >= 0:
        assert not res.infeasible.any()
    # untouched robots get their nominal command bit for bit
    keep = ~res.intervened
    assert np.array_equal(v[keep], np.asarray(nominal.speed_mps)[keep])
    assert np.array_equal(w[keep], np.asarray(nominal.turn_radps)[keep])
    assert np.all(res.correction[keep] == 0) and np.all(res.correction[res.intervened] >= 0)


def _local_scale(c: np.ndarray) -> np.ndarray:
    """Largest singular value of d to_ground / dc at each point (central differences), m/px."""
    out = []
    for p in c:
        jac = np.stack(
            [
                (MODEL.to_ground(p + d) - MODEL.to_ground(p - d)) / 2e-3
                for d in (np.array([1e-3, 0.0]), np.array([0.0, 1e-3]))
            ],
            axis=-1,
        )
        out.append(np.linalg.svd(jac, compute_uv=False)[0])
    return np.array(out)


@settings(max_examples=100, deadline=None)
@given(_scenes(), st.booleans())
def test_the_estimate_margins_and_the_priority_rule_keep_the_guarantee(
    scene: tuple[np.ndarray, np.ndarray, Command], yielding: bool
) -> None:
    # the margins inflate every robot by margin_px x local scale + margin_m; the priority rule
    # (every robot held long enough to yield) changes only the objective
    pose, prev, nominal = scene
    n = pose.shape[0]
    cfg = dataclasses.replace(CONFIG, estimate_margin_px=2.0, estimate_margin_m=0.01)
    f = SafetyFilter(MODEL, cfg, LIMITS, DT, image_size_px=SIZE)
    if yielding:
        f._stuck_s, f._yield_s = np.full(n, 10.0), np.zeros(n)
    c, cd, heading = _image_state(pose, prev)
    res = f.filter(c, cd, prev, nominal, active=np.ones(n, bool), heading_img_rad=heading)
    delta = 2.0 * _local_scale(c) + 0.01
    margins = _barrier_margins(pose, prev, res.command, skip=res.infeasible, delta=delta)
    assert min(margins, default=0.0) >= -1e-7  # the scale by finite differences: ~1e-9 m
    if min(_barrier_margins(pose, prev, None, delta=delta), default=0.0) >= 1e-6:
        assert not res.infeasible.any()


@settings(max_examples=100, deadline=None)
@given(_scenes(), st.integers(0, 2**31 - 1), st.booleans())
def test_the_slide_rule_keeps_the_guarantee(
    scene: tuple[np.ndarray, np.ndarray, Command], seed: int, engaged: bool
) -> None:
    # random desired directions; ``engaged``: every robot was intervened on in the last period, so
    # the slide rule steers every robot with a close neighbour (it changes only the objective)
    pose, prev, nominal = scene
    n = pose.shape[0]
    rng = np.random.default_rng(seed)
    f = _filter()
    if engaged:
        f._changed = np.ones(n, dtype=bool)
    c, cd, heading = _image_state(pose, prev)
    desired = rng.normal(0.0, 40.0, (n, 2))
    res = f.filter(
        c,
        cd,
        prev,
        nominal,
        active=np.ones(n, bool),
        heading_img_rad=heading,
        desired_velocity_px_s=desired,
    )
    v, w = np.asarray(res.command.speed_mps), np.asarray(res.command.turn_radps)
    assert np.all(v >= np.maximum(prev - LIMITS.max_accel_mps2 * DT, 0.0))
    assert np.all(v <= np.minimum(prev + LIMITS.max_accel_mps2 * DT, LIMITS.max_speed_mps))
    assert np.all(np.abs(w) <= LIMITS.max_turn_radps)
    margins = _barrier_margins(pose, prev, res.command, skip=res.infeasible)
    assert min(margins, default=0.0) >= -1e-9
    if min(_barrier_margins(pose, prev, None), default=0.0) >= 0:
        assert not res.infeasible.any()


def test_a_blocked_robot_slides_along_its_neighbour_keeping_it_on_its_left() -> None:
    # robot 0 drives at robot 1, which stands still right in its way; its task points through it
    pose = np.array([[-0.25, 0.3, 0.0], [0.2, 0.3, np.pi / 2]])
    prev = np.array([0.2, 0.0])
    nominal = Command(np.array([0.2, 0.0]), np.array([0.0, 0.0]))
    c, cd, heading = _image_state(pose, prev)
    towards = MODEL.image_velocity(c, np.array([[1.0, 0.0], [0.0, 0.0]]))
    f = _filter()
    res = f.filter(
        c,
        cd,
        prev,
        nominal,
        active=np.array([True, False]),
        heading_img_rad=heading,
        desired_velocity_px_s=np.array([towards[0] * 30.0, [np.nan, np.nan]]),
    )
    assert res.intervened[0] and not res.infeasible[0]
    assert res.command.turn_radps[0] < -1.0  # steers right, hard: the neighbour on its left
    # without a desired direction the right-hand rule turns it at deadlock_turn_radps
    plain = _filter().filter(
        c, cd, prev, nominal, active=np.array([True, False]), heading_img_rad=heading
    )
    assert plain.command.turn_radps[0] == pytest.approx(-CONFIG.deadlock_turn_radps)


def test_estimate_margin_matches_the_riccati_solution() -> None:
    scipy_linalg = pytest.importorskip("scipy.linalg")
    from pixelpath.control.safety import estimate_margin_px

    dt, sa, sm = 1 / 30, 40.0, 0.5
    a = np.array([[1, dt], [0, 1]])
    b = np.array([[dt * dt / 2], [dt]])
    c = np.array([[1.0, 0.0]])
    prior = scipy_linalg.solve_discrete_are(a.T, c.T, sa**2 * b @ b.T, np.array([[sm**2]]))
    k = prior @ c.T / (c @ prior @ c.T + sm**2)
    post = (np.eye(2) - k @ c) @ prior
    assert estimate_margin_px(dt, sa, sm, sigmas=1.0) == pytest.approx(np.sqrt(post[0, 0]), 1e-9)
    two = a @ (a @ post @ a.T + sa**2 * b @ b.T) @ a.T + sa**2 * b @ b.T  # exact, 2 frames
    bound = estimate_margin_px(dt, sa, sm, 2 * dt, sigmas=1.0) ** 2
    assert two[0, 0] <= bound <= 1.05 * two[0, 0]  # conservative, and close


@settings(max_examples=100, deadline=None)
@given(_scenes(), st.booleans())
def test_nominal_passes_unchanged_when_no_constraint_binds(
    scene: tuple[np.ndarray, np.ndarray, Command], directed: bool
) -> None:
    # ``directed``: with desired directions too (the slide rule engages only where a row binds)
    pose, prev, nominal = scene
    n = pose.shape[0]
    c, cd, heading = _image_state(pose, prev)
    desired = np.tile([25.0, -10.0], (n, 1)) if directed else None
    res = _filter().filter(
        c,
        cd,
        prev,
        nominal,
        active=np.ones(n, bool),
        heading_img_rad=heading,
        desired_velocity_px_s=desired,
    )
    if min(_barrier_margins(pose, prev, nominal)) > 5e-3:
        # the nominal is safe with margin on the exact geometry, hence on the filter's linear bound
        # (below the exact one by at most a second-order term, ~1e-3 m here): nothing may change
        assert not res.intervened.any()
        np.testing.assert_array_equal(res.command.speed_mps, nominal.speed_mps)
        np.testing.assert_array_equal(res.command.turn_radps, nominal.turn_radps)


def test_far_apart_robots_pass_through_exactly() -> None:
    pose = np.array([[-0.8, 0.2, 0.3], [0.8, 0.4, 2.0], [0.0, 1.2, -1.0]])
    prev = np.array([0.2, 0.1, 0.0])
    nominal = Command(np.array([0.21, 0.11, 0.02]), np.array([0.3, -0.2, 1.0]))
    c, cd, heading = _image_state(pose, prev)
    res = _filter().filter(c, cd, prev, nominal, active=np.ones(3, bool), heading_img_rad=heading)
    assert not res.intervened.any() and not res.infeasible.any()
    assert res.command.speed_mps is nominal.speed_mps or np.array_equal(
        res.command.speed_mps, nominal.speed_mps
    )
    np.testing.assert_array_equal(res.command.turn_radps, nominal.turn_radps)
    assert isinstance(res, SafetyResult)


def test_head_on_pair_slows_down_and_turns_right() -> None:
    pose = np.array([[-0.3, 0.3, 0.0], [0.3, 0.3, np.pi]])
    prev = np.array([0.3, 0.3])
    nominal = Command(np.array([0.3, 0.3]), np.array([0.0, 0.0]))
    c, cd, heading = _image_state(pose, prev)
    res = _filter().filter(c, cd, prev, nominal, active=np.ones(2, bool), heading_img_rad=heading)
    assert res.intervened.all() and not res.infeasible.any()
    assert np.all(np.asarray(res.command.speed_mps) < 0.3)  # gives way
    assert np.all(np.asarray(res.command.turn_radps) < 0)  # right-hand rule: both turn clockwise
    np.testing.assert_allclose(
        res.command.speed_mps[0], res.command.speed_mps[1], rtol=1e-9
    )  # symmetric
    assert np.all(res.correction > 0)


def test_inactive_robot_is_an_obstacle_and_keeps_its_command() -> None:
    pose = np.array([[-0.3, 0.3, 0.0], [0.05, 0.3, np.pi]])
    prev = np.array([0.3, 0.0])
    nominal = Command(np.array([0.3, 0.5]), np.array([0.0, 0.7]))  # the inactive one: untouched
    c, cd, heading = _image_state(pose, prev)
    res = _filter().filter(
        c, cd, prev, nominal, active=np.array([True, False]), heading_img_rad=heading
    )
    assert res.intervened.tolist() == [True, False]
    assert res.command.speed_mps[0] < 0.3
    assert res.command.speed_mps[1] == 0.5 and res.command.turn_radps[1] == 0.7


def test_non_finite_state_gets_the_braking_fallback_and_the_flag() -> None:
    pose = np.array([[-0.3, 0.3, 0.0], [0.6, 0.3, np.pi]])
    prev = np.array([0.3, 0.2])
    nominal = Command(np.array([0.3, 0.2]), np.array([0.4, 0.1]))
    c, cd, heading = _image_state(pose, prev)
    c[0] = np.nan
    res = _filter().filter(c, cd, prev, nominal, active=np.ones(2, bool), heading_img_rad=heading)
    assert res.infeasible.tolist() == [True, False]
    assert res.command.speed_mps[0] == pytest.approx(0.3 - LIMITS.max_accel_mps2 * DT)
    assert res.command.turn_radps[0] == 0.0
    # a non-finite nominal: braked too (never passed on), no exception
    bad = Command(np.array([np.nan, 0.2]), np.array([0.0, np.inf]))
    res = _filter().filter(_image_state(pose, prev)[0], cd, prev, bad, active=np.ones(2, bool))
    assert np.all(np.isfinite(res.command.speed_mps)) and np.all(
        np.isfinite(res.command.turn_radps)
    )
    assert res.intervened.all()


def test_crossing_braking_paths_fall_back_to_braking_and_are_flagged() -> None:
    # already inside each other's stopping paths: no input satisfies the rows, braking is reported
    pose = np.array([[0.0, 0.3, 0.0], [0.04, 0.28, np.pi / 2]])
    prev = np.array([0.4, 0.4])
    nominal = Command(np.array([0.4, 0.4]), np.array([0.5, -0.5]))
    c, cd, heading = _image_state(pose, prev)
    res = _filter().filter(c, cd, prev, nominal, active=np.ones(2, bool), heading_img_rad=heading)
    assert res.infeasible.any()
    brake = 0.4 - LIMITS.max_accel_mps2 * DT
    np.testing.assert_allclose(np.asarray(res.command.speed_mps)[res.infeasible], brake)
    assert np.all(np.asarray(res.command.turn_radps)[res.infeasible] == 0.0)
    assert res.intervened[res.infeasible].all()


def test_disabled_filter_is_the_identity() -> None:
    pose = np.array([[-0.1, 0.3, 0.0], [0.1, 0.3, np.pi]])
    prev = np.array([0.3, 0.3])
    nominal = Command(np.array([0.3, 0.3]), np.array([0.0, 0.0]))
    c, cd, _ = _image_state(pose, prev)
    f = SafetyFilter(MODEL, SafetyConfig(enabled=False), LIMITS, DT, image_size_px=SIZE)
    res = f.filter(c, cd, prev, nominal, active=np.ones(2, bool))
    assert not res.intervened.any()
    np.testing.assert_array_equal(res.command.speed_mps, nominal.speed_mps)


def test_obstacle_polygon_is_kept_at_its_margin() -> None:
    # a robot driving straight at a square obstacle stops short of it (closed loop, exact state)
    square_m = np.array([[0.4, 0.1], [0.7, 0.1], [0.7, 0.5], [0.4, 0.5]])
    f = SafetyFilter(
        MODEL, CONFIG, LIMITS, DT, image_size_px=SIZE, obstacles_px=[MODEL.to_image(square_m)]
    )
    pose = np.array([[-0.4, 0.3, 0.0]])
    speed = np.array([0.0])
    closest = np.inf
    for _ in range(300):
        c, cd, heading = _image_state(pose, speed)
        res = f.filter(
            c,
            cd,
            speed,
            Command(np.minimum(speed + 0.03, 0.3), np.zeros(1)),
            active=np.ones(1, bool),
            heading_img_rad=heading,
        )
        speed = np.asarray(res.command.speed_mps, dtype=np.float64)
        pose = step_unicycle(pose, speed, res.command.turn_radps, DT)
        closest = min(closest, 0.4 - pose[0, 0])
    assert closest >= CONFIG.obstacle_margin_m - 1e-9
    assert closest < CONFIG.obstacle_margin_m + 0.02  # it got there, and stopped
    assert speed[0] < 0.01  # creeping: the approach slows exponentially (rate gamma)


def test_image_border_is_kept() -> None:
    f = _filter()
    pose = np.array([[0.0, 0.3, -np.pi / 2]])  # towards the bottom of the image (the near side)
    speed = np.array([0.0])
    lowest = np.inf
    for _ in range(400):
        c, cd, heading = _image_state(pose, speed)
        res = f.filter(
            c,
            cd,
            speed,
            Command(np.minimum(speed + 0.03, 0.4), np.zeros(1)),
            active=np.ones(1, bool),
            heading_img_rad=heading,
        )
        speed = np.asarray(res.command.speed_mps, dtype=np.float64)
        pose = step_unicycle(pose, speed, res.command.turn_radps, DT)
        lowest = min(lowest, 719.5 - float(MODEL.to_image(pose[:, :2])[0, 1]))
    assert lowest >= CONFIG.border_margin_px - 1e-6
    assert lowest < CONFIG.border_margin_px + 5.0


# ------------------------------------------------------------------ closed loop: the swap
def _check_swap(
    n: int, seed: int = 0, horizon_s: float | None = None, *, arrive: bool = True
) -> None:
    run = harness.run_swap(n, safety=True, seed=seed, horizon_s=horizon_s)
    bare = harness.run_swap(n, safety=False, seed=seed, horizon_s=horizon_s)
    contact = run.radius_m  # the physical radius: a true separation below it is a collision
    print(
        f"\nswap N={n}: min separation {run.min_separation_m:.4f} m = {run.min_separation_m / run.radius_m:.3f} "
        f"x radius (without the filter {bare.min_separation_m:.4f} m); all arrived at "
        f"{run.arrival_time_s:.1f} s; run time {run.total_time_s:.2f} s vs {bare.total_time_s:.2f} s "
        f"without; filter median {1e3 * np.median(run.filter_time_s):.3f} ms/step; "
        f"interventions {run.interventions}, infeasible {run.infeasible}"
    )
    assert bare.min_separation_m < contact  # the scenario does collide without the filter
    assert run.min_separation_m >= contact  # 0 collisions with it
    if arrive:
        assert run.arrived.all(), run.final_error_m
        assert run.infeasible == 0


@pytest.mark.parametrize("n", [2, 4])
def test_swap_small(n: int) -> None:
    _check_swap(n)


def test_swap_8() -> None:
    # noise seed 0 (seeds 3 and 5, which jammed in a ring before the priority and slide rules,
    # now arrive by 21.4 and 20.6 s)
    _check_swap(8, seed=0, horizon_s=60.0)


@pytest.mark.slow
def test_swap_16() -> None:
    _check_swap(16, horizon_s=70.0)
