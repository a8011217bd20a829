"""Issue 9 §1: whatever floats reach a controller, the command is finite and within the limits.

Every controller (flatness, on the scalar and the array path; pure pursuit; Stanley; ``brake``;
``saturate``) is driven with estimates and references drawn from arbitrary floats — NaN, ±inf,
subnormals, ±1e308 — mixed with plausible values, over many steps. The invariants: speed in
``[0, max_speed]``, ``|turn| <= max_turn``, ``|speed - prev| <= max_accel dt`` while tracked, the flat
input finite, the integrated speed state finite; unusable inputs are flagged ``invalid``.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from numpy.typing import NDArray

from pixelpath.control import (
    FlatnessController,
    Gains,
    LqrController,
    ProbeConfig,
    PurePursuitController,
    RearWheelController,
    RobotLimits,
    StanleyController,
    saturate,
)
from pixelpath.control._kernel import (
    ARRAY,
    SCALAR,
    flatness_update,
    flatness_update1,
    projected_update,
    projected_update1,
)
from pixelpath.control.base import ControllerBase, ControlOutput
from pixelpath.errors import ConfigError
from pixelpath.geometry import ImageModel, PinholeCamera
from pixelpath.path.follow import PathFollower, PathFrame
from pixelpath.path.quadratic import QuadraticPath
from pixelpath.records import FlatReference, FlatState

W, H = 1280, 720
CENTER = ((W - 1) / 2.0, (H - 1) / 2.0)
CAM = PinholeCamera(W, H, 1000.0, 3.0, tilt_deg=20.0, yaw_deg=10.0, roll_deg=2.0)
MODEL = ImageModel.from_ground_to_image(CAM.ground_to_image, CENTER)
DT = 1.0 / 30.0
LIMITS = RobotLimits(max_speed_mps=0.5, max_turn_radps=2.0, max_accel_mps2=1.0)
PATH = QuadraticPath.from_waypoints([[300.0, 300.0], [600.0, 250.0], [900.0, 400.0]])
SPECIAL = [math.nan, math.inf, -math.inf, 5e-324, -5e-324, 2.2e-308, 1e308, -1e308, 1e100, 0.0]

#: one float: mostly plausible image values, often hostile ones
hostile = st.one_of(
    st.floats(-1500.0, 1500.0),
    st.sampled_from(SPECIAL),
    st.floats(allow_nan=True, allow_infinity=True),
)


def _arrays(n: int, k: int) -> st.SearchStrategy[NDArray[np.float64]]:
    return st.lists(hostile, min_size=n * k * 2, max_size=n * k * 2).map(
        lambda xs: np.array(xs, dtype=np.float64).reshape(k, n, 2)
    )


def _make(kind: str, n: int) -> ControllerBase:
    probe = ProbeConfig(speed_mps=0.1, duration_s=0.1)
    if kind in ("flatness", "flatness_curvature"):
        saturation = "curvature" if kind == "flatness_curvature" else "project"
        return FlatnessController(
            MODEL,
            Gains.from_natural_frequency(1.5),
            LIMITS,
            DT,
            n_robots=n,
            probe=probe,
            saturation=saturation,
        )
    cls = {
        "pure_pursuit": PurePursuitController,
        "stanley": StanleyController,
        "rear_wheel": RearWheelController,
        "lqr": LqrController,
    }[kind]
    return cls(MODEL, LIMITS, DT, PATH, n_robots=n, probe=probe)


def _reference(kind: str, pos: np.ndarray, vel: np.ndarray, acc: np.ndarray) -> FlatReference:
    if kind in ("flatness", "flatness_curvature"):
        return FlatReference(pos, vel, acc)
    n = pos.shape[0]
    with np.errstate(all="ignore"):  # the hostile tangent is whatever this gives
        tangent = vel / np.maximum(np.linalg.norm(vel, axis=-1, keepdims=True), 1.0)
    return PathFrame(
        pos, vel, acc, acc[:, 0], acc[:, 1], np.full(n, 100.0), tangent, np.zeros(n, dtype=bool)
    )


def _check(out: ControlOutput, prev: np.ndarray, tracked: np.ndarray, ctl: ControllerBase) -> None:
    speed, turn = out.command.speed_mps, out.command.turn_radps
    lim = ctl.limits
    assert np.all(np.isfinite(speed)) and np.all(np.isfinite(turn))
    assert np.all((speed >= 0.0) & (speed <= lim.max_speed_mps))
    assert np.all(np.abs(turn) <= lim.max_turn_radps)
    jump = np.abs(speed - prev)[tracked]
    assert np.all(jump <= lim.max_accel_mps2 * ctl.dt_s * (1 + 1e-12) + 1e-15), jump
    assert np.all(np.isfinite(out.flat_accel_px_s2))
    assert np.all(np.isfinite(ctl.speed_mps))
    assert np.array_equal(ctl.speed_mps, speed)
    assert not np.any(out.invalid & ~tracked)
    assert not np.any(out.saturated & out.invalid)


@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(
    kind=st.sampled_from(
        ["flatness", "flatness_curvature", "pure_pursuit", "stanley", "rear_wheel", "lqr"]
    ),
    n=st.sampled_from([1, 3]),
    data=st.data(),
)
def test_arbitrary_floats_give_finite_commands_within_the_limits(
    kind: str, n: int, data: st.DataObject
) -> None:
    steps = 12
    ctl = _make(kind, n)
    fields = [data.draw(_arrays(n, steps)) for _ in range(5)]
    tracked = data.draw(
        st.lists(st.booleans(), min_size=n * steps, max_size=n * steps).map(
            lambda b: np.array(b).reshape(steps, n)
        )
    )
    for k in range(steps):
        est = FlatState(fields[0][k], fields[1][k])
        ref = _reference(kind, fields[2][k], fields[3][k], fields[4][k])
        prev = ctl.speed_mps.copy()
        out = ctl.step(k * DT, est, ref, tracked=tracked[k])
        _check(out, prev, tracked[k], ctl)
        usable = np.all(np.isfinite(fields[0][k]), axis=-1) & np.all(
            np.isfinite(fields[1][k]), axis=-1
        )
        assert not np.any(out.invalid & usable & ~tracked[k])
    brake = ctl.brake(FlatState(fields[0][0], fields[1][0]))
    assert np.all(np.isfinite(brake.flat_accel_px_s2)) and np.all(np.isfinite(ctl.speed_mps))


def _plausible(rng: np.random.Generator, n: int) -> tuple[FlatState, FlatReference]:
    c = rng.uniform([200, 200], [1000, 500], size=(n, 2))
    cd = rng.normal(0.0, 30.0, size=(n, 2))
    ref = FlatReference(c + rng.normal(0, 5, (n, 2)), cd.copy(), rng.normal(0, 10, (n, 2)))
    return FlatState(c, cd), ref


@settings(max_examples=40, deadline=None)
@given(st.lists(st.tuples(st.integers(0, 9), st.sampled_from(SPECIAL[:9])), max_size=6))
def test_hostile_values_in_one_field_flag_only_that_robot(corrupt: list[tuple[int, float]]) -> None:
    """Plausible inputs for three robots, hostile values poked into robot 1's fields."""
    rng = np.random.default_rng(0)
    ctl = _make("flatness", 3)
    for k in range(20):
        est, ref = _plausible(rng, 3)
        flat = [est.position_px, est.velocity_px_s, ref.position_px, ref.velocity_px_s]
        flat.append(ref.accel_px_s2)
        for index, value in corrupt:
            flat[index // 2][1, index % 2] = value
        prev = ctl.speed_mps.copy()
        out = ctl.step(k * DT, FlatState(flat[0], flat[1]), FlatReference(*flat[2:]))
        _check(out, prev, np.ones(3, dtype=bool), ctl)
        assert not out.invalid[0] and not out.invalid[2]
        final = dict(corrupt)  # a later poke of the same field overwrites an earlier one
        bad = any(not math.isfinite(v) or abs(v) >= 1e100 for v in final.values())
        if bad:
            assert out.invalid[1]


@pytest.mark.parametrize("n", [1, 2])
def test_nan_estimate_for_300_steps_then_recovery(n: int) -> None:
    """Issue 9: a NaN estimate made the command NaN and the speed state NaN for 300 of 300 steps."""
    rng = np.random.default_rng(1)
    ctl = _make("flatness", n)
    est, ref = _plausible(rng, n)
    for k in range(30):  # drive: probe, then the law
        ctl.step(k * DT, est, ref)
    assert np.all(ctl.speed_mps > 0)
    nan = FlatState(np.full((n, 2), np.nan), np.full((n, 2), np.nan))
    speeds = []
    for k in range(300):
        prev = ctl.speed_mps.copy()
        out = ctl.step((30 + k) * DT, nan, ref)
        _check(out, prev, np.ones(n, dtype=bool), ctl)
        assert out.invalid.all() and not out.probing.any()
        assert np.all(out.command.turn_radps == 0.0)
        speeds.append(out.command.speed_mps.copy())
    # brakes at the acceleration limit, then stands still
    assert np.all(speeds[-1] == 0.0)
    assert np.isnan(ctl.probe_left_s).all()  # the probe is re-armed
    out = ctl.step(330 * DT, est, ref)
    assert out.probing.all() and not out.invalid.any()
    assert np.all(out.command.speed_mps > 0)


@pytest.mark.parametrize("kind", ["pure_pursuit", "stanley"])
def test_baselines_with_a_nan_velocity_estimate(kind: str) -> None:
    """Issue 9: pure pursuit and Stanley returned a NaN turn from a NaN velocity estimate."""
    ctl = _make(kind, 1)
    follower = PathFollower(PATH, speed_px_s=60.0, dt_s=DT, window_forward_px=10.0)
    c = np.array([[300.0, 300.0]])
    for k in range(10):
        ref = follower.at(k * DT, c)
        ctl.step(k * DT, FlatState(c, np.array([[40.0, -5.0]])), ref)
    prev = ctl.speed_mps.copy()
    out = ctl.step(10 * DT, FlatState(c, np.array([[np.nan, 0.0]])), ref)
    _check(out, prev, np.ones(1, dtype=bool), ctl)
    assert out.invalid[0] and out.command.turn_radps[0] == 0.0


def test_nan_safe_clamps_in_both_namespaces() -> None:
    """Issue 9: ``minimum(NaN, limit)`` bypassed the limit."""
    nan = math.nan
    for ops in (SCALAR, ARRAY):
        assert float(ops.minimum(nan, 1.0)) == 1.0
        assert float(ops.minimum(1.0, nan)) == 1.0
        assert float(ops.maximum(nan, -1.0)) == -1.0
        assert float(ops.maximum(-1.0, nan)) == -1.0
        assert float(ops.clip(nan, -2.0, 2.0)) == 0.0
        assert float(ops.clip(nan, 0.3, 2.0)) == 0.3
        assert float(ops.clip(math.inf, -2.0, 2.0)) == 2.0
    # and the array versions agree elementwise with the scalar ones
    xs = np.array([nan, -math.inf, -3.0, 0.5, math.inf])
    got = ARRAY.clip(xs, -1.0, 1.0)
    assert got.tolist() == [SCALAR.clip(float(x), -1.0, 1.0) for x in xs]


@settings(max_examples=200, deadline=None)
@given(hostile, hostile, hostile, st.sampled_from([None, 0.0, 0.02, math.nan]))
def test_saturate_is_finite_and_within_limits(
    prev: float, accel: float, turn: float, floor: float | None
) -> None:
    speed, w, _ = saturate(LIMITS, prev, accel, turn, DT, min_speed_mps=floor)
    assert math.isfinite(float(speed)) and math.isfinite(float(w))
    assert 0.0 <= float(speed) <= LIMITS.max_speed_mps
    assert abs(float(w)) <= LIMITS.max_turn_radps
    if 0.0 <= prev <= LIMITS.max_speed_mps:
        assert abs(float(speed) - prev) <= LIMITS.max_accel_mps2 * DT * (1 + 1e-12)


def test_brake_from_a_corrupted_speed_state() -> None:
    ctl = _make("flatness", 2)
    ctl.speed_mps = np.array([np.nan, np.inf])
    out = ctl.brake(FlatState(np.full((2, 2), np.inf), np.zeros((2, 2))))
    assert np.all(np.isfinite(out.command.speed_mps)) and out.invalid.all()
    assert np.all(out.flat_accel_px_s2 == 0.0)


@pytest.mark.parametrize(
    ("call", "field"),
    [
        (lambda: Gains.from_natural_frequency(1.5, 1e308), "controller.damping"),
        (lambda: Gains.from_natural_frequency(1.5, math.inf), "controller.damping"),
        (lambda: Gains.from_natural_frequency(1.5, 11.0), "controller.damping"),
        (lambda: Gains.from_natural_frequency(1e308), "controller.natural_freq_radps"),
        (lambda: Gains.from_natural_frequency(101.0), "controller.natural_freq_radps"),
        (lambda: Gains(math.inf, 1.0), "gains"),
        (lambda: Gains(1.0, 1e308), "gains"),
        (lambda: RobotLimits(max_speed_mps=math.inf), "robot.max_speed_mps"),
        (lambda: RobotLimits(max_speed_mps=21.0), "robot.max_speed_mps"),
        (lambda: RobotLimits(max_turn_radps=1e308), "robot.max_turn_radps"),
        (lambda: RobotLimits(max_accel_mps2=math.inf), "robot.max_accel_mps2"),
        (lambda: ProbeConfig(speed_mps=math.inf), "controller.probe_speed_mps"),
        (lambda: ProbeConfig(duration_s=math.inf), "controller.probe_duration_s"),
        (lambda: ProbeConfig(duration_s=math.nan), "controller.probe_duration_s"),
        (
            lambda: FlatnessController(MODEL, Gains.from_natural_frequency(40.0), LIMITS, DT),
            "natural_freq_radps",
        ),
        (
            lambda: FlatnessController(MODEL, Gains.from_natural_frequency(1.0), LIMITS, math.inf),
            "dt_s",
        ),
    ],
)
def test_physical_bounds_on_the_configuration(call: object, field: str) -> None:
    """Issue 9 §1/§5: damping = 1e308 gave speed_mps = 2e12; inf limits were accepted."""
    with pytest.raises(ConfigError, match=field.replace(".", r"\.")):
        call()  # type: ignore[operator]


def test_bounds_accept_what_users_use() -> None:
    Gains.from_natural_frequency(100.0, 10.0)
    RobotLimits(max_speed_mps=20.0, max_turn_radps=100.0, max_accel_mps2=100.0)
    ProbeConfig(speed_mps=20.0, duration_s=60.0)
    FlatnessController(MODEL, Gains.from_natural_frequency(30.0), LIMITS, DT)


@settings(max_examples=60, deadline=None)
@given(
    limits=st.sampled_from(
        [
            RobotLimits(1e-3, 1e-3, 1e-3, 1e-4),
            RobotLimits(20.0, 100.0, 100.0, 19.99),
            RobotLimits(20.0, 1e-3, 100.0, 1e-4),
            RobotLimits(1e-3, 100.0, 1e-3, 9e-4),
        ]
    ),
    dt=st.sampled_from([1e-4, 1.0 / 30.0, 1.0, 10.0]),
    kind=st.sampled_from(
        ["flatness", "flatness_curvature", "pure_pursuit", "stanley", "rear_wheel", "lqr"]
    ),
    data=st.data(),
)
def test_extreme_accepted_configurations_stay_safe(
    limits: RobotLimits, dt: float, kind: str, data: st.DataObject
) -> None:
    """The fuzzer found a max_accel of 5e-324 (speed 0, then a division by it) and a speed floor of
    1e-300 (its square is 0); those are refused now, and every accepted extreme is safe."""
    wn = min(1.5, 0.9 / dt)
    probe = ProbeConfig(speed_mps=data.draw(st.sampled_from([1e-3, 0.1, 20.0])), duration_s=0.0)
    ctl: ControllerBase
    if kind in ("flatness", "flatness_curvature"):
        sat = "curvature" if kind == "flatness_curvature" else "project"
        gains = Gains.from_natural_frequency(wn)
        ctl = FlatnessController(MODEL, gains, limits, dt, probe=probe, saturation=sat)
    else:
        cls = PurePursuitController if kind == "pure_pursuit" else StanleyController
        ctl = cls(MODEL, limits, dt, PATH, probe=probe)
    fields = [data.draw(_arrays(1, 6)) for _ in range(5)]
    for k in range(6):
        prev = ctl.speed_mps.copy()
        est = FlatState(fields[0][k], fields[1][k])
        ref = _reference(kind, fields[2][k], fields[3][k], fields[4][k])
        out = ctl.step(k * dt, est, ref)
        _check(out, prev, np.ones(1, dtype=bool), ctl)


@pytest.mark.parametrize(
    ("kwargs", "field"),
    [
        ({"max_accel_mps2": 5e-324}, "robot.max_accel_mps2"),
        ({"max_speed_mps": 1e-300}, "robot.max_speed_mps"),
        ({"min_speed_mps": 1e-300}, "controller.min_speed_mps"),
    ],
)
def test_limits_too_small_to_move_are_refused(kwargs: dict[str, float], field: str) -> None:
    with pytest.raises(ConfigError, match=field.replace(".", r"\.")):
        RobotLimits(**kwargs)


def _same(a: object, b: object) -> bool:
    """Equal floats, or both NaN (bit for bit up to the sign of zero and the NaN payload)."""
    if isinstance(a, float) and isinstance(b, float) and a != a:
        return b != b
    return a == b and type(a) is type(b)


@settings(max_examples=300, deadline=None)
@given(
    state=st.lists(hostile, min_size=4, max_size=4),
    ref=st.lists(hostile, min_size=6, max_size=6),
    prev=st.one_of(st.floats(0.0, 0.6), st.sampled_from(SPECIAL)),
    probing=st.booleans(),
    tracked=st.booleans(),
)
def test_inline_scalar_kernel_equals_the_ops_kernel(
    state: list[float], ref: list[float], prev: float, probing: bool, tracked: bool
) -> None:
    ctl = _make("flatness", 1)
    assert isinstance(ctl, FlatnessController)
    args = (ctl._theta, ctl._gains, ctl._limits, DT, tuple(state), tuple(ref), prev, probing)
    for ops_form, inline in (
        (flatness_update, flatness_update1),
        (projected_update, projected_update1),
    ):
        want = ops_form(SCALAR, *args, tracked)
        got = inline(*args, tracked)  # type: ignore[arg-type]
        assert all(_same(a, b) for a, b in zip(got, want, strict=True)), (got, want)
        assert all(
            math.copysign(1.0, a) == math.copysign(1.0, b)
            for a, b in zip(got[:4], want[:4], strict=True)
        )
