"""Tests of pixelpath.path._kernel: the fused path reference equals the numpy reference implementation.

The reference is ``QuadraticPath.closest(q, near_s=s_prev, window_px=(0, f))``, then
``max(s, s_prev)``, then ``PathFollower.frame``. The one-robot float kernel (``advance1``) and the
batched kernel (``BatchFollower``, robots on different paths) must give every output of it to
1e-12 px (plus a few float64 spacings of the arc length on paths longer than 1000 px, and of the
value itself, see ``_tolerance``): the float kernel uses :mod:`math`'s transcendentals, which may
differ from numpy's SIMD ones in the last bit. Where the two answers differ by more, the closest point must be ill-conditioned — two (nearly)
equally close points, or a flat minimum whose root the cubic only fixes to ~1e-9 — with both
answers equally close to the query to 1e-9 px, never a wrong one.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from numpy.typing import NDArray

from pixelpath.errors import ConfigError, PathError
from pixelpath.path import _kernel
from pixelpath.path.follow import (
    FRAME1_FIELDS,
    BatchFollower,
    PathFollower,
    PathFrame,
    PathSet,
)
from pixelpath.path.quadratic import QuadraticPath

FloatArray = NDArray[np.float64]
DT = 1.0 / 30.0
DEMO = [
    [150, 560],
    [270, 500],
    [420, 520],
    [560, 430],
    [610, 260],
    [760, 190],
    [920, 280],
    [950, 470],
    [1060, 580],
    [1170, 560],
]
TOL = 1e-12


def _follower(path: QuadraticPath, **kwargs: Any) -> PathFollower:
    options: dict[str, Any] = {"speed_px_s": 30.0, "dt_s": DT, "window_forward_px": 19.0}
    options.update(kwargs)
    return PathFollower(path, **options)


def _reference(follower: PathFollower, q: FloatArray, s_prev: float) -> tuple[float, ...]:
    """The reference implementation's step, as the 12 values of FRAME1_FIELDS."""
    path = follower.path
    s = path.closest(q, near_s=s_prev, window_px=(0.0, follower.window_forward_px)).s
    with np.errstate(all="ignore"):  # at a cusp (|c'| = 0) it divides by zero
        frame = follower.frame(np.maximum(s, s_prev))
    return _flatten(frame)


def _flatten(frame: PathFrame) -> tuple[float, ...]:
    def f(x: Any) -> float:
        return float(np.asarray(x).reshape(-1)[0])

    def pair(x: Any) -> tuple[float, float]:
        flat = np.asarray(x).reshape(-1)
        return float(flat[0]), float(flat[1])

    return (
        *pair(frame.position_px),
        *pair(frame.velocity_px_s),
        *pair(frame.accel_px_s2),
        f(frame.s_px),
        f(frame.arc_px),
        f(frame.remaining_px),
        *pair(frame.tangent),
        float(bool(np.asarray(frame.done).reshape(-1)[0])),
    )


def _float_step(follower: PathFollower, q: FloatArray, s_prev: float) -> tuple[float, ...]:
    """``advance1`` from an arbitrary progress ``s_prev`` (its segment cursor from 0)."""
    follower._s1, follower._first1 = s_prev, 0
    with np.errstate(all="ignore"):
        return tuple(float(x) for x in follower.advance1(float(q[0]), float(q[1])))


def _tolerance(path: QuadraticPath, want: FloatArray) -> FloatArray:
    """1e-12 px, plus a few float64 spacings of the arc length and of each value.

    ``remaining = length - arc`` carries the last-bit error of the arc length (its spacing is
    9.1e-13 px at 4096 px), and the stopping ramp's speed inherits it times ``decel / speed``;
    large accelerations (tight turns) carry a few spacings of their own.
    """
    with np.errstate(invalid="ignore"):
        return TOL * max(1.0, path.length_px / 1000.0) + 1e-13 * np.nan_to_num(np.abs(want))


def _assert_agree(
    path: QuadraticPath, q: FloatArray, got: tuple[float, ...], want: tuple[float, ...]
) -> None:
    a, b = np.array(got), np.array(want)
    with np.errstate(all="ignore"):  # inf - inf
        diff = np.where(a == b, 0.0, np.abs(a - b))
    diff = np.where(np.isnan(a) & np.isnan(b), 0.0, diff)
    if np.all(diff <= _tolerance(path, b)):
        return
    # only an exact tie may pick another closest point: both as close to the query
    d_got = math.dist(path.point(got[6]), q)
    d_want = math.dist(path.point(want[6]), q)
    worst = FRAME1_FIELDS[int(np.argmax(diff))]
    assert abs(d_got - d_want) <= 1e-9, f"{worst} differs by {diff.max():.3g}: {got} vs {want}"


# ----------------------------------------------------------------------------- strategies
coordinate = st.floats(0.0, 1000.0, allow_nan=False)


@st.composite
def waypoint_paths(draw: st.DrawFn) -> QuadraticPath:
    kind = draw(st.sampled_from(["random", "nearly_straight", "two_points", "zigzag"]))
    if kind == "two_points":
        pts = np.array(draw(st.lists(st.tuples(coordinate, coordinate), min_size=2, max_size=2)))
    elif kind == "nearly_straight":
        n = draw(st.integers(3, 7))
        start = np.array(draw(st.tuples(coordinate, coordinate)))
        angle = draw(st.floats(0.0, 2.0 * math.pi))
        steps = np.cumsum(draw(st.lists(st.floats(5.0, 200.0), min_size=n, max_size=n)))
        wiggle = draw(st.lists(st.floats(-1e-3, 1e-3), min_size=n, max_size=n))
        direction = np.array([math.cos(angle), math.sin(angle)])
        normal = np.array([-direction[1], direction[0]])
        pts = start + steps[:, None] * direction + np.array(wiggle)[:, None] * normal
    elif kind == "zigzag":  # self-crossing loops come out of random draws too; this one folds back
        n = draw(st.integers(3, 8))
        pts = np.array(
            [[100.0 * i % 500.0, 300.0 + (-1) ** i * 150.0 + 37.0 * i] for i in range(n)]
        )
    else:
        pts = np.array(draw(st.lists(st.tuples(coordinate, coordinate), min_size=3, max_size=8)))
    end = draw(st.sampled_from(["midpoint", "linear", "min_energy"]))
    try:
        return QuadraticPath.from_waypoints(pts, end=end, merge_tol_px=1.0)
    except PathError:
        return QuadraticPath.from_waypoints([[10.0, 10.0], [500.0, 300.0]])


@st.composite
def queries(draw: st.DrawFn, path: QuadraticPath) -> tuple[float, FloatArray]:
    """``(s_prev, q)``: a progress near a knot, an end or anywhere, and a query near the path."""
    where = draw(st.sampled_from(["knot", "start", "end", "any"]))
    if where == "knot":
        s_prev = float(path.s0[draw(st.integers(0, path.n_segments - 1))])
        s_prev += draw(st.sampled_from([0.0, 1e-9, -1e-9, 0.5, -0.5, -10.0]))
    elif where == "start":
        s_prev = draw(st.sampled_from([0.0, 1e-12, 0.3]))
    elif where == "end":
        s_prev = path.s_max - draw(st.sampled_from([0.0, 1e-9, 0.5, 5.0, 18.0]))
    else:
        s_prev = draw(st.floats(0.0, path.s_max))
    s_prev = min(max(s_prev, 0.0), path.s_max)
    ahead = draw(st.floats(-5.0, 30.0))
    side = draw(st.floats(-20.0, 20.0))
    s_q = min(max(s_prev + ahead, 0.0), path.s_max)
    n = path.unit_tangent(s_q)
    q = path.point(s_q) + side * np.array([-n[1], n[0]])
    return s_prev, q


timings = st.sampled_from(["arc_length", "parameter"])


# ----------------------------------------------------------------------------- agreement
@settings(max_examples=300, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(data=st.data(), path=waypoint_paths(), timing=timings)
def test_float_kernel_equals_the_reference(
    data: st.DataObject, path: QuadraticPath, timing: str
) -> None:
    follower = _follower(
        path, timing=timing, window_forward_px=data.draw(st.sampled_from([3.0, 19.0, 80.0]))
    )
    s_prev, q = data.draw(queries(path))
    want = _reference(follower, q, s_prev)
    _assert_agree(path, q, _float_step(follower, q, s_prev), want)


@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(
    data=st.data(),
    paths=st.lists(waypoint_paths(), min_size=1, max_size=4),
    timing=timings,
)
def test_batched_kernel_equals_the_reference_robot_by_robot(
    data: st.DataObject, paths: list[QuadraticPath], timing: str
) -> None:
    packed = PathSet.from_paths(paths)
    n = data.draw(st.integers(1, 6))
    pid = np.array(data.draw(st.lists(st.integers(0, len(paths) - 1), min_size=n, max_size=n)))
    followers = [_follower(paths[p], timing=timing) for p in pid]
    drawn = [data.draw(queries(paths[p])) for p in pid]
    s_prev = np.array([d[0] for d in drawn])
    q = np.array([d[1] for d in drawn])
    opt = followers[0]._opt
    robots = _kernel.Robots.of(packed, pid, opt.window_px)
    # the window cursor: exact, a segment behind, or far behind (the look-ahead falls short)
    exact = robots.first_segment(packed, s_prev)
    lag = data.draw(st.sampled_from([0, 1, 1000]))
    cursor = np.maximum(exact - lag, packed.start[pid])
    s, seg, first = _kernel.step_batch(packed, opt, robots, cursor, s_prev, q[:, 0], q[:, 1])
    np.testing.assert_array_equal(first, exact)
    with np.errstate(all="ignore"):  # at a cusp, as the reference
        out = _kernel.frame_batch(packed, opt, robots, s, seg)
    for r in range(n):
        got = tuple(float(x[r]) for x in out)
        _assert_agree(paths[pid[r]], q[r], got, _reference(followers[r], q[r], float(s_prev[r])))


def _walk(path: QuadraticPath, seed: int, n: int = 120) -> FloatArray:
    """Noisy positions of a robot moving along ``path`` (about 1 px per frame, sometimes back)."""
    rng = np.random.default_rng(seed)
    s = np.clip(np.cumsum(rng.normal(1.0, 0.8, n)), 0.0, path.s_max)
    return path.point(s) + rng.normal(0.0, 1.5, (n, 2))


@pytest.mark.parametrize("timing", ["arc_length", "parameter"])
def test_advance1_follows_the_reference_along_a_walk(timing: str) -> None:
    path = QuadraticPath.from_waypoints(DEMO)
    follower = _follower(path, timing=timing, window_forward_px=5.0)
    s_ref: float | None = None
    for q in _walk(path, 3, 400):
        got = follower.advance1(float(q[0]), float(q[1]))
        if s_ref is None:
            want = _flatten(follower.frame(path.closest(q).s))
        else:
            want = _reference(follower, q, s_ref)
        s_ref = want[6]
        np.testing.assert_allclose(got, want, rtol=0, atol=TOL)
        assert isinstance(got[11], bool) and all(isinstance(x, float) for x in got[:11])
    assert follower.s_px is not None and follower.s_px.shape == (1,)
    assert follower.s_px[0] == s_ref


def test_at_for_one_robot_wraps_advance1() -> None:
    path = QuadraticPath.from_waypoints(DEMO)
    a, b = _follower(path), _follower(path)
    for q in _walk(path, 4, 50):
        frame = a.at(0.0, q[None])
        assert frame.position_px.shape == (1, 2) and frame.done.shape == (1,)
        assert frame.done.dtype == bool
        assert _flatten(frame) == tuple(float(x) for x in b.advance1(*q))
    # a bare (2,) position gives scalar fields, as the numpy follower did
    c = _follower(path)
    frame = c.at(0.0, path.point(40.0))
    assert frame.s_px.shape == () and frame.position_px.shape == (2,)
    assert c.s_px is not None and c.s_px.shape == ()


def test_batch_follower_equals_one_path_follower_per_robot() -> None:
    """Robots on different paths, with different speeds, windows and timings."""
    paths = [
        QuadraticPath.from_waypoints(DEMO),
        QuadraticPath.from_waypoints([[100, 100], [600, 400]]),  # one straight segment
        QuadraticPath.from_waypoints(
            [[200, 500], [600, 300], [900, 200], [1050, 360], [900, 520], [600, 420], [400, 200]]
        ),  # crosses itself
    ]
    followers = [
        _follower(paths[0], speed_px_s=30.0, window_forward_px=6.0),
        _follower(paths[1], speed_px_s=20.0, end_speed_px_s=5.0, timing="parameter"),
        _follower(paths[2], speed_px_s=40.0, decel_px_s2=30.0, window_forward_px=4.0),
    ]
    batch = BatchFollower.from_followers(followers)
    assert batch.n_robots == 3 and not batch.started and np.isnan(batch.s_px).all()
    walks = [_walk(p, 10 + i, 700) for i, p in enumerate(paths)]
    refs: list[float | None] = [None] * 3
    for k in range(700):
        q = np.array([w[k] for w in walks])
        out = batch.advance(q[:, 0], q[:, 1])
        for r, f in enumerate(followers):
            s_prev = refs[r]
            if s_prev is None:
                want = _flatten(f.frame(f.path.closest(q[r]).s))
            else:
                want = _reference(f, q[r], s_prev)
            refs[r] = want[6]
            got = tuple(float(x[r]) for x in out)
            np.testing.assert_allclose(got, want, rtol=0, atol=TOL)
    assert batch.started and np.all(batch.s_px == np.array(refs))
    assert batch.at(0.0, q).s_px.shape == (3,)
    # some robot reached its goal on the way
    assert any(bool(x) for x in out[11])
    batch.reset()
    assert not batch.started


def test_a_cusp_gives_what_the_reference_gives() -> None:
    """|c'| = 0 at the turning waypoint: the float kernel falls back to the array form."""
    path = QuadraticPath.from_waypoints([[0.0, 0.0], [100.0, 0.0], [0.0, 0.0]])
    assert np.all(path.tangent(100.0) == 0.0)
    follower = _follower(path, window_forward_px=15.0)
    with pytest.raises(ZeroDivisionError):
        _kernel.frame1(_kernel.FloatPath(path), follower._opt, 100.0, 0)
    follower.advance1(98.0, 1.0)
    s_prev = float(follower.s_px[0])  # type: ignore[index]
    with np.errstate(all="ignore"):
        got = follower.advance1(100.0, 0.0)
        want = _reference(follower, np.array([100.0, 0.0]), s_prev)
    assert got[6] == 100.0
    assert not all(math.isfinite(x) for x in got[2:6])  # what the reference gives there
    np.testing.assert_array_equal(np.array(got, dtype=float), np.array(want))


def test_float_and_batched_kernels_agree_with_each_other_on_the_demo() -> None:
    path = QuadraticPath.from_waypoints(DEMO)
    one = _follower(path)
    many = _follower(path, n_robots=2)
    for q in _walk(path, 7, 300):
        a = one.at(0.0, q[None])
        b = many.at(0.0, np.stack([q, q]))
        np.testing.assert_allclose(np.array(_flatten(a)), _flatten(b), rtol=0, atol=TOL)


# ----------------------------------------------------------------------------- arguments
def test_bad_arguments() -> None:
    path = QuadraticPath.from_waypoints(DEMO)
    with pytest.raises(PathError, match="paths"):
        PathSet.from_paths([])
    packed = PathSet.from_paths([path])
    assert packed.n_paths == 1 and "n_segments=18" in repr(packed)
    kw: dict[str, Any] = {"speed_px_s": 30.0, "dt_s": DT, "window_forward_px": 5.0}
    with pytest.raises(ConfigError, match="path_index"):
        BatchFollower(packed, [1], **kw)
    with pytest.raises(ConfigError, match="path_index"):
        BatchFollower(packed, [[0]], **kw)
    with pytest.raises(ConfigError, match="speed_px_s"):
        BatchFollower(packed, [0, 0], **{**kw, "speed_px_s": [30.0, 30.0, 30.0]})
    with pytest.raises(ConfigError, match="end speed"):
        BatchFollower(packed, [0, 0], **{**kw, "end_speed_px_s": [10.0, 40.0]})
    with pytest.raises(ConfigError, match="timing"):
        BatchFollower(packed, [0, 0], **{**kw, "timing": ["arc_length"]})
    with pytest.raises(ConfigError, match="dt_s"):
        BatchFollower.from_followers([_follower(path), _follower(path, dt_s=0.1)])
    batch = BatchFollower(packed, [0, 0], **kw)
    with pytest.raises(PathError, match="position_px"):
        batch.advance([1.0], [2.0])
    with pytest.raises(PathError, match="finite"):
        batch.advance([1.0, math.nan], [2.0, 2.0])
    follower = _follower(path)
    with pytest.raises(PathError, match="finite"):
        follower.advance1(math.inf, 3.0)
    with pytest.raises(AttributeError, match="read-only"):
        follower.speed_px_s = 10.0
    follower.at(0.0, [[200.0, 520.0]])
    with pytest.raises(ConfigError, match="reset"):
        follower.at(0.0, [[200.0, 520.0], [300.0, 500.0]])
    follower.reset()
    follower.at(0.0, [[200.0, 520.0], [300.0, 500.0]])
    with pytest.raises(ConfigError, match="reset"):
        follower.advance1(200.0, 520.0)


def test_the_batched_cubic_solver_is_the_reference_one_lane_by_lane() -> None:
    """Lanes with one real root, three, a linear cubic and a straight segment (k3 = 0), mixed."""
    from pixelpath.path.quadratic import _real_stationary_points

    rng = np.random.default_rng(11)
    n = 4000
    k3 = rng.uniform(0.0, 10.0, n) ** 3
    k2 = rng.normal(0.0, 50.0, n)
    k1 = rng.normal(0.0, 300.0, n)
    k0 = rng.normal(0.0, 300.0, n)
    k3[::7], k2[::7] = 0.0, 0.0  # straight segments
    k3[1::11] *= 1e-15  # nearly linear
    k2[2::13] = 0.0
    want = _real_stationary_points(k3, k2, k1, k0)
    with np.errstate(all="ignore"):
        cubic = _kernel._cubic_constants(k3, k2)
        lanes = _kernel._stationary_points_batch(k3, k2, k1, k0, cubic)
        np.testing.assert_array_equal(lanes, want)
        # and where every lane takes the same branch (the others are then skipped)
        for mask in (want[1] == want[2], want[1] != want[2]):
            sub = [c[mask] for c in cubic]
            got = _kernel._stationary_points_batch(k3[mask], k2[mask], k1[mask], k0[mask], sub)
            np.testing.assert_array_equal(got, want[:, mask])


def test_a_subset_of_robots_steps_alone_and_a_reset_robot_searches_again() -> None:
    paths = [QuadraticPath.from_waypoints(DEMO), QuadraticPath.from_waypoints(DEMO[::-1])]
    followers = [_follower(paths[r % 2], window_forward_px=6.0 + r) for r in range(4)]
    batch = BatchFollower.from_followers(followers)
    walks = [_walk(f.path, 20 + r, 120) for r, f in enumerate(followers)]
    s_ref: list[float | None] = [None] * 4

    def check(r: int, got: tuple[float, ...], q: FloatArray) -> None:
        f, s_prev = followers[r], s_ref[r]
        want = (
            _flatten(f.frame(f.path.closest(q).s)) if s_prev is None else _reference(f, q, s_prev)
        )
        s_ref[r] = want[6]
        np.testing.assert_allclose(got, want, rtol=0, atol=TOL)

    for k in range(120):
        q = np.array([w[k] for w in walks])
        # robots 1 and 3 every step, 0 and 2 every third step (given by a mask, then indices)
        sel = np.array([1, 3]) if k % 3 else np.array([True] * 4)
        if k == 60:
            batch.reset([3])
            assert not batch.started and np.isnan(batch.s_px[3]) and not np.isnan(batch.s_px[1])
            s_ref[3] = None
        idx = np.flatnonzero(sel) if sel.dtype == bool else sel
        out = batch.advance(q[idx, 0], q[idx, 1], sel)
        for i, r in enumerate(idx):
            check(int(r), tuple(float(x[i]) for x in out), q[r])
        assert batch.started or k == 0
    assert batch.at(0.0, q[[0]], [0]).s_px.shape == (1,)
    assert all(len(x) == 0 for x in batch.advance([], [], np.array([], dtype=int)))
    with pytest.raises(ConfigError, match="robots"):
        batch.advance([1.0], [1.0], [4])
    with pytest.raises(ConfigError, match="robots"):
        batch.advance([1.0], [1.0], [[0]])


@pytest.mark.parametrize("timing", ["arc_length", "parameter"])
def test_frame1_inlines_the_scalar_chain_rule_exactly(timing: str) -> None:
    """frame1 writes chain_rule(SCALAR, ...) out inline: the same floats, bit for bit."""
    path = QuadraticPath.from_waypoints(DEMO)
    follower = _follower(path, timing=timing)
    fp = _kernel.FloatPath(path)
    opt = follower._opt
    for s in np.linspace(-5.0, path.s_max + 5.0, 997).tolist():
        j = fp.locate(min(max(s, 0.0), path.s_max), 0)
        got = _kernel.frame1(fp, opt, s, j)
        row = fp.frame_rows[j]
        sigma = min(max(s, 0.0), path.s_max) - row[0]
        d1u, d1v = 2.0 * row[1] * sigma + row[3], 2.0 * row[2] * sigma + row[4]
        want = _kernel.chain_rule(
            _kernel.SCALAR, opt, s, fp.s_max, got[8], d1u, d1v, 2.0 * row[1], 2.0 * row[2]
        )
        assert got[2:6] == want[:4] and got[9:11] == want[4:6] and got[11] == want[6]
