"""The compiled kernels (``pixelpath._ckernel``) against the Python forms they compile.

Each stage (the flatness law, the path reference, the speed profiles, the EKF, the supervisor's
clamp) is run on the same inputs by both backends (:func:`pixelpath._kernels.use_backend`) and must
agree to 1e-12 px (bit for bit where the Python form is the float one: the same libm), and whole
loops must give the same commands. In CI (``PIXELPATH_NO_SKIP=1``) the extension must be built:
the benchmarks there must never measure the Python forms by accident.
"""

from __future__ import annotations

import math
import os
import subprocess
import sys
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from pixelpath import _kernels
from pixelpath._kernels import kernel_backend, use_backend
from pixelpath.control import FlatnessController, Gains, RobotLimits
from pixelpath.control._kernel import flatness_update1, projected_update1
from pixelpath.estimation import EkfObserver, EkfParams
from pixelpath.estimation._ekf_c import CEkfObserver
from pixelpath.geometry import ImageModel, PinholeCamera
from pixelpath.path import QuadraticPath
from pixelpath.path.follow import BatchFollower, PathFollower
from pixelpath.records import FlatReference, FlatState, Measurement, MeasurementBatch
from pixelpath.runtime import (
    ControllerSpec,
    Loop,
    ObserverSpec,
    PathTask,
    RobotSpec,
    Supervisor,
    SupervisorConfig,
)
from pixelpath.runtime.tasks import make_follower

BUILT = _kernels._MODULE is not None
needs_c = pytest.mark.skipif(not BUILT, reason="the C extension is not built (pip install -e .)")
ROOT = Path(__file__).resolve().parents[1]

CAM = PinholeCamera(1280, 720, focal_px=1000, height_m=3.0, tilt_deg=20, yaw_deg=5, roll_deg=1)
MODEL = ImageModel.from_ground_to_image(CAM.ground_to_image, CAM.principal)


def test_ci_measures_the_compiled_kernels() -> None:
    """Under CI the extension is built and in use (pip install -e . builds it)."""
    if os.environ.get("PIXELPATH_NO_SKIP") == "1":
        assert kernel_backend() == "c"
    assert kernel_backend() == ("c" if BUILT else "python")


def test_the_environment_forces_the_python_forms() -> None:
    code = "from pixelpath.runtime import kernel_backend; print(kernel_backend())"
    env = {**os.environ, "PIXELPATH_KERNEL": "python"}
    out = subprocess.run(
        [sys.executable, "-c", code], env=env, capture_output=True, text=True, check=True
    )
    assert out.stdout.strip() == "python"
    with use_backend("python"):
        assert kernel_backend() == "python"
        assert type(EkfObserver(MODEL, dt_s=1 / 30)) is EkfObserver
    with pytest.raises(ValueError, match="backend"), use_backend("fortran"):  # type: ignore[arg-type]
        pass


@needs_c
def test_the_objects_pick_their_backend_when_built() -> None:
    with use_backend("c"):
        assert type(EkfObserver(MODEL, dt_s=1 / 30)) is CEkfObserver
        ctrl = FlatnessController(MODEL, Gains.from_natural_frequency(1.5), RobotLimits(), 1 / 30)
        assert ctrl._ck is not None
    with use_backend("python"):
        ctrl = FlatnessController(MODEL, Gains.from_natural_frequency(1.5), RobotLimits(), 1 / 30)
        assert ctrl._ck is None


@needs_c
def test_the_generated_c_is_up_to_date_and_the_constants_agree() -> None:
    out = subprocess.run(
        [sys.executable, str(ROOT / "tools" / "gen_ekf_kernel.py"), "--c"],
        capture_output=True,
        text=True,
        check=True,
    )
    header = ROOT / "src" / "ckernel" / "ekf_gen.h"
    assert out.stdout == header.read_text(encoding="utf-8")
    from pixelpath.control import _kernel as ck
    from pixelpath.estimation import ekf, observer

    layout = _kernels._MODULE.layout()  # type: ignore[union-attr]
    assert layout["ekf_max_measurement_px"] == observer.MAX_MEASUREMENT_PX
    assert layout["ekf_max_command_mps"] == ekf.MAX_COMMAND_MPS
    assert layout["ekf_max_variance"] == ekf.MAX_VARIANCE
    assert layout["flat_max_position_px"] == ck.MAX_POSITION_PX
    assert layout["flat_max_velocity_px_s"] == ck.MAX_VELOCITY_PX_S
    assert layout["flat_max_accel_px_s2"] == ck.MAX_ACCEL_PX_S2


def _same(a: Any, b: Any) -> bool:
    """Equal floats (NaN equal to NaN), bools equal."""
    return all(
        (x == y) or (isinstance(x, float) and math.isnan(x) and math.isnan(y))
        for x, y in zip(a, b, strict=True)
    )


# ----------------------------------------------------------------------------- the flatness law
wild = st.one_of(
    st.floats(-1e3, 1e3),
    st.sampled_from([0.0, -0.0, math.nan, math.inf, -math.inf, 1e-300, 1e9]),
)


@needs_c
@settings(max_examples=400, deadline=None)
@given(
    state=st.tuples(wild, wild, wild, wild),
    ref=st.tuples(wild, wild, wild, wild, wild, wild),
    prev=wild,
    probing=st.booleans(),
    tracked=st.booleans(),
)
def test_flat_update1_is_the_float_form_bit_for_bit(
    state: tuple[float, ...], ref: tuple[float, ...], prev: float, probing: bool, tracked: bool
) -> None:
    with use_backend("c"):
        ctrl = FlatnessController(
            MODEL, Gains.from_natural_frequency(1.5), RobotLimits(), 1 / 30, saturation="curvature"
        )
    want = flatness_update1(
        ctrl._theta, ctrl._gains, ctrl._limits, ctrl.dt_s, state, ref, prev, probing, tracked
    )
    got = ctrl._ck.flat_update1(ctrl._cprm, state, ref, prev, probing, tracked)
    assert _same(want, got)


@needs_c
@settings(max_examples=400, deadline=None)
@given(
    state=st.tuples(wild, wild, wild, wild),
    ref=st.tuples(wild, wild, wild, wild, wild, wild),
    prev=wild,
    probing=st.booleans(),
    tracked=st.booleans(),
)
def test_flat_update1_projected_is_the_float_form_bit_for_bit(
    state: tuple[float, ...], ref: tuple[float, ...], prev: float, probing: bool, tracked: bool
) -> None:
    """The projection in C: flat.h with ``project`` set."""
    with use_backend("c"):
        ctrl = FlatnessController(
            MODEL, Gains.from_natural_frequency(1.5), RobotLimits(), 1 / 30, saturation="project"
        )
    want = projected_update1(
        ctrl._theta, ctrl._gains, ctrl._limits, ctrl.dt_s, state, ref, prev, probing, tracked
    )
    got = ctrl._ck.flat_update1(ctrl._cprm, state, ref, prev, probing, tracked)
    assert _same(want, got)


@needs_c
@pytest.mark.parametrize("saturation", ["project", "curvature"])
def test_the_c_parameters_follow_the_saturation_and_the_gains(saturation: str) -> None:
    """Over the turn-rate limit the two laws differ, and C gives each its own law's floats; the
    sampled design's gains (set_lead) reach the compiled parameters."""
    with use_backend("c"):
        ctrl = FlatnessController(
            MODEL, Gains.from_natural_frequency(3.0), RobotLimits(), 1 / 30, saturation=saturation
        )
    state, ref = (600.0, 400.0, 20.0, 0.0), (600.0, 380.0, 20.0, 0.0, 0.0, -400.0)
    curv = flatness_update1(ctrl._theta, ctrl._gains, ctrl._limits, ctrl.dt_s, state, ref, 0.1,
                            False, True)  # fmt: skip
    proj = projected_update1(ctrl._theta, ctrl._gains, ctrl._limits, ctrl.dt_s, state, ref, 0.1,
                             False, True)  # fmt: skip
    assert curv[0] != proj[0]  # the curvature law slowed down for the turn
    got = ctrl._ck.flat_update1(ctrl._cprm, state, ref, 0.1, False, True)
    assert got == (proj if saturation == "project" else curv)
    for design in ("continuous", "sampled"):
        with use_backend("c"):
            c = FlatnessController(MODEL, Gains.from_natural_frequency(3.0), RobotLimits(), 1 / 30,
                                   saturation=saturation, design=design)  # fmt: skip
        c.set_lead(0.5 / 30)
        prm = np.frombuffer(c._cprm)
        assert prm[8:10].tolist() == list(c._gains)
        assert prm[16] == (saturation == "project")


@needs_c
@pytest.mark.parametrize(
    ("saturation", "design"),
    [("project", "continuous"), ("curvature", "continuous"), ("project", "sampled")],
)
def test_flat_update_batch_is_the_array_form(saturation: str, design: str) -> None:
    rng = np.random.default_rng(3)
    n = 500
    pos = rng.uniform(0, 1200, (n, 2))
    vel = rng.normal(0, 40, (n, 2))
    refp = pos + rng.normal(0, 5, (n, 2))
    refv = vel + rng.normal(0, 5, (n, 2))
    refa = rng.normal(0, 30, (n, 2))
    pos[::37] = np.nan  # invalid inputs
    refa[::41] = 1e9
    speed = rng.uniform(0, 0.3, n)
    tracked = rng.random(n) > 0.05
    probe_left = np.where(rng.random(n) > 0.5, 0.0, np.nan)
    out = {}
    for backend in ("python", "c"):
        with use_backend(backend):  # type: ignore[arg-type]
            ctrl = FlatnessController(
                MODEL,
                Gains.from_natural_frequency(1.5),
                RobotLimits(max_turn_radps=0.5),
                1 / 30,
                n_robots=n,
                saturation=saturation,
                design=design,
            )
        ctrl.set_lead(0.5 / 30)  # the sampled design's carry is 0 at lead 0
        ctrl.speed_mps = speed.copy()
        ctrl.probe_left_s = probe_left.copy()
        for k in range(3):  # the sampled design carries the previous input
            o = ctrl.step(
                0.0, FlatState(pos, vel + k), FlatReference(refp, refv, refa), tracked=tracked
            )
            out[backend, k] = o, ctrl._w_old.copy()
    for k in range(3):
        (a, wa), (b, wb) = out["python", k], out["c", k]
        assert a.saturated.any() and (design == "continuous" or wa.any())
        np.testing.assert_allclose(wa, wb, rtol=0, atol=1e-9)
        _same_outputs(a, b)


def _same_outputs(a: Any, b: Any) -> None:
    np.testing.assert_allclose(a.command.speed_mps, b.command.speed_mps, rtol=0, atol=1e-12)
    np.testing.assert_allclose(a.command.turn_radps, b.command.turn_radps, rtol=0, atol=1e-12)
    np.testing.assert_allclose(a.flat_accel_px_s2, b.flat_accel_px_s2, rtol=0, atol=1e-9)
    for name in ("saturated", "probing", "invalid"):
        assert getattr(a, name).tolist() == getattr(b, name).tolist()


# ----------------------------------------------------------------------------- the path reference
def _random_path(rng: np.random.Generator) -> QuadraticPath:
    start = rng.uniform([150, 150], [600, 550])
    pts = [start]
    heading = rng.uniform(-np.pi, np.pi)
    for _ in range(int(rng.integers(2, 8))):
        heading += rng.uniform(-1.5, 1.5)
        pts.append(pts[-1] + rng.uniform(20, 140) * np.array([np.cos(heading), np.sin(heading)]))
    end = ("midpoint", "linear", "min_energy")[int(rng.integers(0, 3))]
    return QuadraticPath.from_waypoints(np.clip(pts, 20, [1260, 700]), end=end)


def _walk(path: QuadraticPath, rng: np.random.Generator, n: int) -> np.ndarray:
    """Noisy positions that go along the path, sometimes back, sometimes far off."""
    arc = np.clip(np.cumsum(rng.uniform(-0.5, 2.5, n)), 0.0, path.length_px)
    q = np.asarray(path.point(path.s_at_arc_length(arc)))
    q = q + rng.normal(0, 2.0, q.shape)
    q[rng.random(n) < 0.03] += rng.normal(0, 40, 2)
    return q


@needs_c
@pytest.mark.parametrize("seed", range(6))
def test_advance1_is_the_float_form(seed: int) -> None:
    rng = np.random.default_rng(seed)
    path = _random_path(rng)
    timing = "parameter" if seed % 3 == 2 else "arc_length"
    kw: dict[str, Any] = {"speed_px_s": 30.0, "dt_s": 1 / 30, "window_forward_px": 8.0}
    with use_backend("python"):
        slow = PathFollower(path, timing=timing, **kw)  # type: ignore[arg-type]
    with use_backend("c"):
        fast = PathFollower(path, timing=timing, **kw)  # type: ignore[arg-type]
    for u, v in _walk(path, rng, 400).tolist():
        a, b = slow.advance1(u, v), fast.advance1(u, v)
        assert a[11] == b[11]
        np.testing.assert_allclose(a[:11], b[:11], rtol=0, atol=1e-12)
        assert slow._first1 == fast._first1


@needs_c
@pytest.mark.parametrize("seed", range(3))
def test_the_batch_follower_with_profiles_and_subsets_is_the_array_form(seed: int) -> None:
    rng = np.random.default_rng(10 + seed)
    limits = RobotLimits(max_speed_mps=0.25, max_turn_radps=0.8)
    paths = [_random_path(rng) for _ in range(25)]
    followers = {}
    for backend in ("python", "c"):
        with use_backend(backend):  # type: ignore[arg-type]
            one = [make_follower(PathTask(p, 40.0), MODEL, limits, 1 / 30) for p in paths]
            followers[backend] = BatchFollower.from_followers(one)
    assert followers["c"]._profiles is not None  # some robots slow down for their limits
    walks = np.stack([_walk(p, rng, 300) for p in paths], axis=1)  # (frames, robots, 2)
    for k, q in enumerate(walks):
        sel = None if k % 4 else np.flatnonzero(rng.random(len(paths)) > 0.5)
        qq = q if sel is None else q[sel]
        a = followers["python"].advance(qq[:, 0], qq[:, 1], sel)
        b = followers["c"].advance(qq[:, 0], qq[:, 1], sel)
        assert a[11].tolist() == b[11].tolist()
        np.testing.assert_allclose(np.stack(a[:11]), np.stack(b[:11]), rtol=0, atol=1e-10)
        np.testing.assert_allclose(np.stack(a[:2]), np.stack(b[:2]), rtol=0, atol=1e-12)


# ----------------------------------------------------------------------------- the EKF
def _ekf_pair(n: int, **kw: Any) -> tuple[EkfObserver, EkfObserver]:
    with use_backend("python"):
        slow = EkfObserver(MODEL, n_robots=n, **kw)
    with use_backend("c"):
        fast = EkfObserver(MODEL, n_robots=n, **kw)
    assert type(fast) is CEkfObserver and type(slow) is EkfObserver
    return slow, fast


def _drive(n: int, frames: int, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """Measurements (frames, n, 2) of robots driving curves, with dropouts, outliers, NaNs, and
    marker headings (frames, n) now and then."""
    g = CAM.ground_to_image
    pose = np.stack([*g.inverse.apply(rng.uniform([300, 250], [900, 450], (n, 2))).T,
                     rng.uniform(-np.pi, np.pi, n)], axis=-1)  # fmt: skip
    y = np.empty((frames, n, 2))
    h = np.full((frames, n), np.nan)
    for k in range(frames):
        y[k] = g.apply(pose[:, :2]) + rng.normal(0, 0.5, (n, 2))
        nu, om = 0.15 + 0.05 * np.sin(0.1 * k), 0.3 * np.cos(0.05 * k)
        pose = (
            pose
            + np.stack([nu * np.cos(pose[:, 2]), nu * np.sin(pose[:, 2]), np.full(n, om)], axis=-1)
            / 30
        )
        h[k] = np.where(
            rng.random(n) < 0.1, np.arctan2(*np.sin([pose[:, 2] + 0.3, pose[:, 2]])), h[k]
        )
    y[rng.random((frames, n)) < 0.1] = np.nan
    out = rng.random((frames, n)) < 0.03
    y[out] += rng.normal(0, 60, (int(out.sum()), 2))
    return y, h


@needs_c
@pytest.mark.parametrize(
    "kw",
    [
        {},
        {"latency_s": 0.05},
        {"params": EkfParams(lag_s=0.1, lead_periods=0.0)},
        {"latency_s": 0.11, "params": EkfParams(lag_s=0.05), "reacquire_frames": 2},
    ],
    ids=["default", "latency", "lag, no lead", "latency, lag, reacquire"],
)
def test_the_compiled_ekf_is_the_python_one(kw: dict[str, Any]) -> None:
    rng = np.random.default_rng(7)
    n, frames = 12, 240
    y, h = _drive(n, frames, rng)
    many = _ekf_pair(n, dt_s=1 / 30, **kw)
    ones = [_ekf_pair(1, dt_s=1 / 30, **kw) for _ in range(3)]
    for k in range(frames):
        t = k / 30
        cmd_s = np.where(rng.random(n) < 0.05, 0.0, 0.15 + 0.02 * rng.standard_normal(n))
        cmd_w = np.where(cmd_s == 0.0, 0.0, 0.3 * rng.standard_normal(n))
        if k == 100:
            cmd_s[0] = np.nan  # read as a stop
        a = many[0].step(t, y[k], h[k])
        b = many[1].step(t, y[k], h[k])
        np.testing.assert_allclose(a.position_px, b.position_px, rtol=0, atol=1e-9)
        np.testing.assert_allclose(a.velocity_px_s, b.velocity_px_s, rtol=0, atol=1e-9)
        np.testing.assert_allclose(
            many[0].ahead.position_px, many[1].ahead.position_px, rtol=0, atol=1e-9
        )
        assert many[0].tracked.tolist() == many[1].tracked.tolist()
        assert many[0].gated.tolist() == many[1].gated.tolist()
        np.testing.assert_array_equal(many[0].last_measurement_t_s, many[1].last_measurement_t_s)
        for r, (slow, fast) in enumerate(ones):  # one robot: floats, bit for bit
            u, v = y[k, r].tolist()
            want = slow.step1(t, u, v, float(h[k, r]))
            got = fast.step1(t, u, v, float(h[k, r]))
            assert _same(want, got)
            assert _same(slow.ahead1(), fast.ahead1())
            assert slow.state1() == fast.state1()
            sw = slow.correct1(float(cmd_s[r]), float(cmd_w[r]))
            assert _same(sw, fast.correct1(float(cmd_s[r]), float(cmd_w[r])))
            slow.push_command1(t, *sw)
            fast.push_command1(t, *sw)
        ca = many[0].correct(cmd_s, cmd_w)
        cb = many[1].correct(cmd_s, cmd_w)
        np.testing.assert_allclose(np.stack(ca), np.stack(cb), rtol=0, atol=1e-12)
        if k % 50 != 7:  # now and then no command at all in a period
            many[0].push_command(t, *ca)
            many[1].push_command(t, *cb)
    np.testing.assert_allclose(many[0].covariance, many[1].covariance, rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(many[0].speed_scale, many[1].speed_scale, rtol=0, atol=1e-12)


@needs_c
def test_the_compiled_ekf_grows_its_command_table() -> None:
    """More commands within the latency than the table was made for: it grows, same results."""
    slow, fast = _ekf_pair(2, dt_s=1 / 30, latency_s=0.05)
    k0 = fast._K
    y = np.array([[400.0, 300.0], [500.0, 350.0]])
    for k in range(60):
        t = k / 30
        a, b = slow.step(t, y + k), fast.step(t, y + k)
        np.testing.assert_allclose(a.position_px, b.position_px, rtol=0, atol=1e-9)
        for j in range(3 * k0 if k == 30 else 1):  # a burst of commands in one period
            cmd = np.array([0.1 + 1e-3 * j, 0.12]), np.array([0.2, -0.1])
            slow.push_command(t + 1e-4 * j, *cmd)
            fast.push_command(t + 1e-4 * j, *cmd)
    assert k0 < fast._K


# ----------------------------------------------------------------------------- the supervisor
@needs_c
@settings(max_examples=200, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(
    speed=st.lists(wild, min_size=6, max_size=6),
    turn=st.lists(wild, min_size=6, max_size=6),
    lost=st.lists(st.booleans(), min_size=6, max_size=6),
)
def test_the_compiled_clamp_is_the_array_form(
    speed: list[float], turn: list[float], lost: list[bool]
) -> None:
    names = [f"r{i}" for i in range(6)]
    limits = [RobotLimits(max_speed_mps=0.1 + 0.05 * i) for i in range(6)]
    out = {}
    for backend in ("python", "c"):
        with use_backend(backend):  # type: ignore[arg-type]
            sup = Supervisor(names, limits, SupervisorConfig(), 1 / 30)
        sup.applied_speed_mps = np.linspace(0.0, 0.2, 6)
        sup.lost = np.array(lost)
        v = sup.check(1.0, np.array(speed), np.array(turn))
        out[backend] = (v, sup.clamp_count.tolist(), sup.halt_count.tolist(), sup.fault)
    (a, *ra), (b, *rb) = out["python"], out["c"]
    assert a.speed_mps.tolist() == b.speed_mps.tolist()
    assert a.turn_radps.tolist() == b.turn_radps.tolist()
    assert a.clamped.tolist() == b.clamped.tolist() and a.halted.tolist() == b.halted.tolist()
    assert ra == rb


# ----------------------------------------------------------------------------- whole loops
def _loop_runs(
    backend: str,
    n: int,
    observer: str,
    controller: ControllerSpec | None = None,
    limits: RobotLimits | None = None,
) -> np.ndarray:
    rng = np.random.default_rng(100 + n)
    paths = [_random_path(rng) for _ in range(n)]
    spec = ControllerSpec() if controller is None else controller
    lim = RobotLimits() if limits is None else limits
    with use_backend(backend):  # type: ignore[arg-type]
        loop = Loop(
            [
                RobotSpec(i, lim, task=PathTask(p, 30.0), controller=spec)
                for i, p in enumerate(paths)
            ],
            MODEL,
            dt_s=1 / 30,
            observer=ObserverSpec(kind=observer),  # type: ignore[arg-type]
        )
    walks = np.stack([_walk(p, np.random.default_rng(i), 300) for i, p in enumerate(paths)], 1)
    rows = []
    for k in range(300):
        t = k / 30
        if n > 1 and k == 90:
            loop.pause(0)
        if n > 1 and k == 150:
            loop.go(0)
        if n == 1:
            out = loop.step(t, [Measurement(t, 0, walks[k, 0])])
        else:
            out = loop.step(t, MeasurementBatch(t, loop.robots, walks[k]))
        rows.append(out.values)
    return np.array(rows)


@needs_c
@pytest.mark.parametrize("n", [1, 8])
@pytest.mark.parametrize("observer", ["ekf", "kalman"])
def test_whole_loops_give_the_same_commands(n: int, observer: str) -> None:
    a, b = _loop_runs("python", n, observer), _loop_runs("c", n, observer)
    assert np.array_equal(np.isnan(a), np.isnan(b))
    np.testing.assert_allclose(a[..., :2], b[..., :2], rtol=0, atol=1e-12)  # speed, turn
    np.testing.assert_allclose(a, b, rtol=0, atol=1e-9)  # positions, references, progress


@needs_c
@pytest.mark.parametrize("n", [1, 8])
@pytest.mark.parametrize(
    "controller",
    [
        ControllerSpec(saturation="project"),
        ControllerSpec(),
        ControllerSpec(saturation="project", design="sampled"),
    ],
    ids=["project", "curvature (default)", "sampled"],
)
def test_whole_loops_at_the_limits_give_the_same_commands(
    n: int, controller: ControllerSpec
) -> None:
    """Tight limits (the saturations act) with the projection, the default (curvature) law and
    the sampled design: the compiled and the Python forms give the same commands."""
    lim = RobotLimits(max_turn_radps=0.25, max_accel_mps2=0.1)
    a = _loop_runs("python", n, "ekf", controller, lim)
    b = _loop_runs("c", n, "ekf", controller, lim)
    assert np.array_equal(np.isnan(a), np.isnan(b))
    assert np.nanmax(np.abs(a[..., 1])) == 0.25  # the turn-rate limit is reached
    np.testing.assert_allclose(a[..., :2], b[..., :2], rtol=0, atol=1e-12)  # speed, turn
    np.testing.assert_allclose(a, b, rtol=0, atol=1e-9)


@needs_c
def test_the_projection_loop_is_not_the_curvature_loop() -> None:
    """At the limits the two laws give different loops (so the comparisons above would see a C
    kernel that ignored the flag)."""
    lim = RobotLimits(max_turn_radps=0.25, max_accel_mps2=0.1)
    a = _loop_runs("c", 1, "ekf", ControllerSpec(saturation="project"), lim)
    b = _loop_runs("c", 1, "ekf", ControllerSpec(saturation="curvature"), lim)
    assert not np.allclose(a[..., :2], b[..., :2], equal_nan=True)
