"""Tests of pixelpath.path.quadratic: interpolation, end conditions, arc length, closest point."""

from __future__ import annotations

import dataclasses
import itertools

import numpy as np
import pytest
from hypothesis import assume, given, settings
from hypothesis import strategies as st
from numpy.typing import NDArray
from scipy.integrate import quad
from scipy.optimize import minimize_scalar

from pixelpath.errors import PathError, PixelpathError
from pixelpath.path import quadratic
from pixelpath.path.quadratic import END_CONDITIONS, Closest, EndCondition, QuadraticPath

FloatArray = NDArray[np.float64]
WIDTH, HEIGHT = 1280, 720

# ----------------------------------------------------------------------------- helpers


def make_path(points: FloatArray, end: EndCondition, tangent: FloatArray) -> QuadraticPath:
    """Build a path; ``tangent`` is used only where ``end`` needs it."""
    if end == "tangent":
        return QuadraticPath.from_waypoints(points, end=end, initial_tangent=tangent)
    return QuadraticPath.from_waypoints(points, end=end)


def coordinate_range(path: QuadraticPath, axis: int) -> tuple[float, float]:
    """Exact min and max of one image coordinate over the curve (vertex of each parabola)."""
    lo, hi = np.inf, -np.inf
    coefficients = (path.a2[:, axis], path.a1[:, axis], path.a0[:, axis], path.h)
    for a2, a1, a0, h in zip(*coefficients, strict=True):
        candidates = [0.0, h]
        if a2 != 0.0 and 0.0 < -a1 / (2.0 * a2) < h:
            candidates.append(-a1 / (2.0 * a2))
        for x in candidates:
            value = (a2 * x + a1) * x + a0
            lo, hi = min(lo, value), max(hi, value)
    return lo, hi


def zigzag(n_waypoints: int, spacing_px: float = 40.0) -> FloatArray:
    """Waypoints at u = 0, 40, 80, ... alternating v = 100, 140 (docs/math.md §5 table)."""
    i = np.arange(n_waypoints)
    return np.stack([spacing_px * i, np.where(i % 2 == 0, 100.0, 140.0)], axis=-1)


def refined_brute_distance(path: QuadraticPath, queries: FloatArray, n: int = 20001) -> FloatArray:
    """Distance to the path by dense sampling, each sampled local minimum refined by Brent."""
    s = np.linspace(0.0, path.s_max, n)
    samples = path.point(s)
    out = np.empty(len(queries))
    for i, q in enumerate(queries):
        d2 = np.sum((samples - q) ** 2, axis=-1)
        interior = np.flatnonzero((d2[1:-1] <= d2[:-2]) & (d2[1:-1] <= d2[2:])) + 1
        best = float(np.sqrt(d2.min()))
        for j in interior:

            def dist2(x: float, q: FloatArray = q) -> float:
                return float(np.sum((path.point(x) - q) ** 2))

            res = minimize_scalar(
                dist2, bounds=(s[j - 1], s[j + 1]), method="bounded", options={"xatol": 1e-10}
            )
            best = min(best, float(np.sqrt(res.fun)))
        out[i] = best
    return out


KINDS = ("random", "nearly_straight", "reversing")


def random_path(rng: np.random.Generator, kind: str, end: EndCondition) -> QuadraticPath:
    n = int(rng.integers(3, 10))
    if kind == "random":
        points = rng.uniform([0, 0], [WIDTH - 1, HEIGHT - 1], (n, 2))
    elif kind == "nearly_straight":  # exercises the near-linear cubic and Gauss–Legendre arcs
        direction = rng.normal(size=2)
        direction /= np.linalg.norm(direction)
        t = np.cumsum(rng.uniform(10.0, 150.0, n))
        points = 50.0 + t[:, None] * direction + rng.normal(scale=1e-6, size=(n, 2))
    elif kind == "reversing":  # waypoints that double back: cusps, a1 ∥ a2
        points = np.array([[100.0, 100.0], [300.0, 100.0], [100.0, 100.0], [200.0, 250.0]])
        points = points + rng.normal(scale=1e-9, size=points.shape)
    else:  # pragma: no cover - test bug
        raise AssertionError(kind)
    return make_path(points, end, rng.normal(size=2))


coordinate = st.tuples(
    st.floats(0.0, WIDTH - 1.0, allow_nan=False), st.floats(0.0, HEIGHT - 1.0, allow_nan=False)
)
waypoint_lists = (
    st.lists(coordinate, min_size=2, max_size=9)
    .map(lambda pts: np.array(pts, dtype=np.float64))
    .filter(lambda p: bool(np.all(np.hypot(*np.diff(p, axis=0).T) > 1.0)))
)
ends = st.sampled_from(END_CONDITIONS)
directions = (
    st.tuples(st.floats(-1.0, 1.0), st.floats(-1.0, 1.0))
    .map(lambda t: np.array(t, dtype=np.float64))
    .filter(lambda t: bool(np.hypot(*t) > 0.1))
)
fractions = st.floats(0.0, 1.0, allow_nan=False)
SETTINGS = settings(max_examples=60, deadline=None)


# ----------------------------------------------------------------------------- construction


@SETTINGS
@given(points=waypoint_lists, end=ends, tangent=directions)
def test_interpolates_every_waypoint(
    points: FloatArray, end: EndCondition, tangent: FloatArray
) -> None:
    path = make_path(points, end, tangent)
    np.testing.assert_array_equal(path.waypoints_px, points)
    chords = np.hypot(*np.diff(points, axis=0).T)
    np.testing.assert_allclose(path.waypoint_s, np.concatenate([[0.0], np.cumsum(chords)]))
    np.testing.assert_allclose(path.point(path.waypoint_s), points, rtol=0, atol=1e-9)
    assert path.s_max == pytest.approx(float(chords.sum()), rel=1e-14)


@SETTINGS
@given(points=waypoint_lists, end=ends, tangent=directions)
def test_c1_at_every_knot(points: FloatArray, end: EndCondition, tangent: FloatArray) -> None:
    path = make_path(points, end, tangent)
    h = path.h[:-1, None]
    end_point = (path.a2[:-1] * h + path.a1[:-1]) * h + path.a0[:-1]
    end_slope = 2.0 * path.a2[:-1] * h + path.a1[:-1]
    np.testing.assert_allclose(end_point, path.a0[1:], rtol=0, atol=1e-9)
    scale = 1.0 + np.abs(path.a1[1:])
    np.testing.assert_array_less(np.abs(end_slope - path.a1[1:]), 1e-9 * scale)
    np.testing.assert_allclose(path.s0[1:], path.s0[:-1] + path.h[:-1], rtol=1e-14)
    # the public evaluators agree with the coefficients just before and at each knot
    knots = path.s0[1:]
    np.testing.assert_allclose(path.point(knots), end_point, rtol=0, atol=1e-9)
    np.testing.assert_allclose(path.tangent(knots - 1e-7), end_slope, rtol=0, atol=1e-5)


@SETTINGS
@given(points=waypoint_lists, end=ends, tangent=directions, u=fractions)
def test_derivatives_match_finite_differences(
    points: FloatArray, end: EndCondition, tangent: FloatArray, u: float
) -> None:
    path = make_path(points, end, tangent)
    j = min(int(u * path.n_segments), path.n_segments - 1)
    s = path.s0[j] + (0.25 + 0.5 * u) * path.h[j]  # strictly inside segment j
    eps = 0.2 * path.h[j]  # central differences are exact on a quadratic: only rounding remains
    fd1 = (path.point(s + eps) - path.point(s - eps)) / (2 * eps)
    fd2 = (path.point(s + eps) - 2 * path.point(s) + path.point(s - eps)) / eps**2
    np.testing.assert_allclose(path.tangent(s), fd1, rtol=0, atol=1e-9)
    np.testing.assert_allclose(path.second_derivative(s), fd2, rtol=0, atol=1e-9)
    t = path.tangent(s)
    if np.linalg.norm(t) > 1e-9:  # (waypoints that double back can put a cusp exactly here)
        np.testing.assert_allclose(path.unit_tangent(s), t / np.linalg.norm(t), atol=1e-12)


def test_evaluators_vectorise_and_clip() -> None:
    path = QuadraticPath.from_waypoints([[10, 10], [100, 40], [200, 10], [250, 90]])
    s = np.linspace(-5.0, path.s_max + 5.0, 24).reshape(2, 3, 4)
    for method in (path.point, path.tangent, path.unit_tangent, path.second_derivative):
        out = method(s)
        assert out.shape == (2, 3, 4, 2)
        assert out.dtype == np.float64
        np.testing.assert_array_equal(out.reshape(-1, 2)[0], method(0.0))
        np.testing.assert_array_equal(out.reshape(-1, 2)[-1], method(path.s_max))
    assert path.point(0.5).shape == (2,)
    np.testing.assert_allclose(path.point(-1.0), [10, 10])
    np.testing.assert_allclose(path.point(1e9), [250, 90], atol=1e-9)
    assert path.arc_length(s).shape == (2, 3, 4)
    assert path.s_at_arc_length(s).shape == (2, 3, 4)


def test_two_waypoints_give_one_straight_segment_in_every_mode() -> None:
    for end in END_CONDITIONS:
        path = make_path(np.array([[10.0, 20.0], [40.0, 60.0]]), end, np.array([0.0, 1.0]))
        assert path.n_segments == 1
        np.testing.assert_array_equal(path.a2, 0.0)
        np.testing.assert_allclose(path.a1, [[0.6, 0.8]])
        assert path.length_px == pytest.approx(50.0, rel=1e-14)
        assert path.s_max == pytest.approx(50.0, rel=1e-14)


@pytest.mark.parametrize("end", END_CONDITIONS)
def test_collinear_uneven_waypoints_give_a_straight_monotone_line(end: EndCondition) -> None:
    direction = np.array([3.0, -4.0]) / 5.0
    t = np.array([0.0, 5.0, 7.0, 80.0, 81.0, 200.0, 420.0])
    points = np.array([100.0, 600.0]) + t[:, None] * direction
    path = make_path(points, end, direction)
    s = np.linspace(0.0, path.s_max, 5001)
    offset = path.point(s) - points[0]
    cross = offset[:, 0] * direction[1] - offset[:, 1] * direction[0]
    along = offset @ direction
    np.testing.assert_allclose(cross, 0.0, atol=1e-9)
    assert np.all(np.diff(along) > 0.0)
    np.testing.assert_allclose(along, s, atol=1e-9)  # chord length is arc length on a line
    np.testing.assert_allclose(path.unit_tangent(s), np.broadcast_to(direction, (5001, 2)))
    assert path.length_px == pytest.approx(420.0, rel=1e-12)


# ----------------------------------------------------------------------------- end conditions


def test_default_end_is_midpoint() -> None:
    assert QuadraticPath.from_waypoints(zigzag(5)).end == "midpoint"
    assert END_CONDITIONS[0] == "midpoint"


@SETTINGS
@given(points=waypoint_lists)
def test_linear_end_has_a_straight_last_segment(points: FloatArray) -> None:
    path = QuadraticPath.from_waypoints(points, end="linear")
    assert path.n_segments == len(points) - 1
    np.testing.assert_array_equal(path.a2[-1], 0.0)
    np.testing.assert_allclose(
        path.unit_tangent(path.s_max),
        np.diff(points[-2:], axis=0)[0] / np.linalg.norm(np.diff(points[-2:], axis=0)),
        atol=1e-12,
    )


@SETTINGS
@given(points=waypoint_lists, tangent=directions)
def test_tangent_end_starts_along_the_initial_tangent(
    points: FloatArray, tangent: FloatArray
) -> None:
    assume(len(points) >= 3)
    path = QuadraticPath.from_waypoints(points, end="tangent", initial_tangent=3.0 * tangent)
    unit = tangent / np.linalg.norm(tangent)
    np.testing.assert_allclose(path.tangent(0.0), unit, atol=1e-12)  # unit, not scaled
    np.testing.assert_allclose(path.unit_tangent(0.0), unit, atol=1e-12)


def test_midpoint_accepts_an_initial_tangent() -> None:
    points = zigzag(6)
    path = QuadraticPath.from_waypoints(points, initial_tangent=[0.0, -2.0])
    np.testing.assert_allclose(path.tangent(0.0), [0.0, -1.0], atol=1e-15)
    np.testing.assert_allclose(path.point(path.waypoint_s), points, atol=1e-9)


@SETTINGS
@given(points=waypoint_lists, tangent=directions)
def test_min_energy_is_not_beaten_by_linear_or_any_tangent(
    points: FloatArray, tangent: FloatArray
) -> None:
    best = QuadraticPath.from_waypoints(points, end="min_energy").bending_energy()
    for other in (
        QuadraticPath.from_waypoints(points, end="linear"),
        QuadraticPath.from_waypoints(points, end="tangent", initial_tangent=tangent),
    ):
        assert best <= other.bending_energy() * (1 + 1e-9) + 1e-12


def test_min_energy_is_stationary_in_the_free_slope() -> None:
    """Rebuilding with m0 ± δ (through the tangent family scaled back) raises the energy."""
    rng = np.random.default_rng(7)
    points = rng.uniform(0, 500, (7, 2))
    path = QuadraticPath.from_waypoints(points, end="min_energy")
    m0 = path.a1[0]
    delta = np.diff(points, axis=0)
    delta /= np.linalg.norm(delta, axis=1)[:, None]
    h = np.linalg.norm(np.diff(points, axis=0), axis=1)

    def energy(first: FloatArray) -> float:
        m = [first]
        for d in delta:
            m.append(2 * d - m[-1])
        slopes = np.array(m)
        a2 = np.diff(slopes, axis=0) / (2 * h[:, None])
        return float(np.sum(h * np.sum(a2**2, axis=1)))

    assert energy(m0) == pytest.approx(path.bending_energy(), rel=1e-12)
    for step in ([1e-3, 0], [0, 1e-3], [-1e-3, 0], [0, -1e-3]):
        assert energy(m0 + np.array(step)) > energy(m0)


@pytest.mark.parametrize("n_waypoints", [4, 5, 8, 9, 16, 17])
def test_midpoint_does_not_overshoot_zigzag_but_linear_does(n_waypoints: int) -> None:
    points = zigzag(n_waypoints)
    midpoint = QuadraticPath.from_waypoints(points)
    lo, hi = coordinate_range(midpoint, axis=1)
    assert lo >= 100.0 - 1e-9
    assert hi <= 140.0 + 1e-9
    u_lo, u_hi = coordinate_range(midpoint, axis=0)
    assert u_lo == pytest.approx(0.0, abs=1e-9)  # and u stays monotone-bounded too
    assert u_hi == pytest.approx(points[-1, 0])
    np.testing.assert_allclose(midpoint.point(midpoint.waypoint_s), points, atol=1e-9)
    linear = QuadraticPath.from_waypoints(points, end="linear")
    lin_lo, lin_hi = coordinate_range(linear, axis=1)
    assert lin_lo < 100.0 - 4.0 or lin_hi > 140.0 + 4.0


@pytest.mark.parametrize(
    ("n_segments", "linear_range", "linear_max_slope", "tangent_max_slope", "energy_max_slope"),
    [
        (4, (77.5, 181.67), 5.0, 5.74, 2.92),
        (8, (-0.83, 260.71), 10.63, 11.36, 5.70),
        (16, (-160.36, 420.33), 21.93, 22.65, 11.34),
    ],
)
def test_zigzag_overshoot_reproduces_the_math_note_table(
    n_segments: int,
    linear_range: tuple[float, float],
    linear_max_slope: float,
    tangent_max_slope: float,
    energy_max_slope: float,
) -> None:
    """docs/math.md §5 table: n segments (n + 1 waypoints) 40 px apart, v alternating 100, 140."""
    points = zigzag(n_segments + 1)

    def max_slope(path: QuadraticPath) -> float:
        slopes = np.vstack([path.a1, path.a1[-1] + 2 * path.a2[-1] * path.h[-1]])
        return float(np.hypot(*slopes.T).max())

    linear = QuadraticPath.from_waypoints(points, end="linear")
    assert coordinate_range(linear, 1) == pytest.approx(linear_range, abs=0.01)
    assert max_slope(linear) == pytest.approx(linear_max_slope, abs=0.01)
    tangent = QuadraticPath.from_waypoints(points, end="tangent", initial_tangent=[1, 0])
    assert max_slope(tangent) == pytest.approx(tangent_max_slope, abs=0.01)
    energy = QuadraticPath.from_waypoints(points, end="min_energy")
    assert max_slope(energy) == pytest.approx(energy_max_slope, abs=0.01)
    assert max_slope(energy) < 0.6 * max_slope(linear)  # "halves the overshoot"
    if n_segments == 4:
        assert coordinate_range(energy, 1) == pytest.approx((100.0, 153.33), abs=0.01)


def test_consecutive_duplicates_are_merged() -> None:
    points = np.array([[0, 0], [0, 0], [10, 0], [10, 5e-7], [10, 2e-6], [20, 5], [0, 0]])
    path = QuadraticPath.from_waypoints(points)
    np.testing.assert_array_equal(path.waypoints_px, [[0, 0], [10, 0], [10, 2e-6], [20, 5], [0, 0]])
    coarse = QuadraticPath.from_waypoints(points, merge_tol_px=1e-3)
    np.testing.assert_array_equal(coarse.waypoints_px, [[0, 0], [10, 0], [20, 5], [0, 0]])
    exact = QuadraticPath.from_waypoints([[0, 0], [0, 0], [1, 1]], merge_tol_px=0.0)
    assert len(exact.waypoints_px) == 2


# ----------------------------------------------------------------------------- arc length


@pytest.mark.parametrize("kind", KINDS)
@pytest.mark.parametrize("end", END_CONDITIONS)
def test_arc_length_matches_numerical_integration(kind: str, end: EndCondition) -> None:
    rng = np.random.default_rng([KINDS.index(kind), END_CONDITIONS.index(end)])
    for _ in range(3):
        path = random_path(rng, kind, end)
        s = np.sort(rng.uniform(0.0, path.s_max, 12))

        def speed(x: float, path: QuadraticPath = path) -> float:
            return float(np.linalg.norm(path.tangent(x)))

        got = path.arc_length(s)
        for si, gi in zip(s, got, strict=True):
            breaks = [0.0, *[k for k in path.s0[1:] if k < si], si]
            want = sum(
                quad(
                    speed,
                    a,
                    b,
                    epsabs=1e-13,
                    epsrel=1e-13,
                    limit=200,
                )[0]
                for a, b in itertools.pairwise(breaks)
            )
            assert gi == pytest.approx(want, rel=1e-9, abs=1e-9)
        assert path.arc_length(path.s_max) == pytest.approx(path.length_px, rel=1e-15)
        assert path.length_px >= np.sum(np.hypot(*np.diff(path.waypoints_px, axis=0).T)) - 1e-9


def test_both_arc_length_formulas_are_exercised() -> None:
    rng = np.random.default_rng(3)
    straight = random_path(rng, "nearly_straight", "midpoint")
    curved = random_path(rng, "random", "midpoint")
    assert not straight._closed_form.any()
    assert curved._closed_form.all()


def test_arc_length_through_a_cusp() -> None:
    """Reversing waypoints: the 'linear' slopes make c' pass through 0 with a1 ∥ a2 (e = 0)."""
    path = QuadraticPath.from_waypoints([[0, 0], [100, 0], [0, 0]], end="linear")
    # m = (3, 0), (-1, 0), (-1, 0): first segment runs out to u = 112.5 and back to 100
    assert coordinate_range(path, 0) == pytest.approx((0.0, 112.5))
    assert path.length_px == pytest.approx(112.5 + 12.5 + 100.0, rel=1e-13)
    assert path.arc_length(100.0) == pytest.approx(125.0, rel=1e-13)


@SETTINGS
@given(
    points=waypoint_lists,
    end=ends,
    tangent=directions,
    u=st.lists(fractions, min_size=1, max_size=8),
)
def test_s_at_arc_length_inverts_arc_length(
    points: FloatArray, end: EndCondition, tangent: FloatArray, u: list[float]
) -> None:
    path = make_path(points, end, tangent)
    s = np.array(u) * path.s_max
    back = path.s_at_arc_length(path.arc_length(s))
    np.testing.assert_allclose(path.point(back), path.point(s), rtol=0, atol=1e-8)
    speed = np.linalg.norm(path.tangent(s), axis=-1)
    np.testing.assert_array_less(np.abs(back - s), 1e-9 + 1e-10 / np.maximum(speed, 1e-6))
    arc = np.array(u) * path.length_px
    np.testing.assert_allclose(path.arc_length(path.s_at_arc_length(arc)), arc, rtol=0, atol=1e-8)
    assert np.all(np.diff(path.arc_length(np.linspace(0, path.s_max, 257))) > 0)


def test_s_at_arc_length_clips_and_propagates_nan() -> None:
    path = QuadraticPath.from_waypoints(zigzag(5))
    out = path.s_at_arc_length([-3.0, 0.0, path.length_px, 1e6, np.nan])
    assert out[0] == 0.0
    assert out[1] == 0.0
    assert out[2] == pytest.approx(path.s_max, abs=1e-9)
    assert out[3] == pytest.approx(path.s_max, abs=1e-9)
    assert np.isnan(out[4])


# ----------------------------------------------------------------------------- closest point


@pytest.mark.parametrize("kind", KINDS)
@pytest.mark.parametrize("end", END_CONDITIONS)
def test_closest_equals_refined_brute_force(kind: str, end: EndCondition) -> None:
    rng = np.random.default_rng([99, KINDS.index(kind), END_CONDITIONS.index(end)])
    for _ in range(3):
        path = random_path(rng, kind, end)
        on_path = path.point(rng.uniform(0, path.s_max, 10)) + rng.normal(scale=0.5, size=(10, 2))
        far = rng.uniform(-1e5, 1e5, (3, 2))
        queries = np.concatenate(
            [rng.uniform([-200, -200], [WIDTH + 200, HEIGHT + 200], (20, 2)), on_path, far]
        )
        got = path.closest(queries)
        want = refined_brute_distance(path, queries)
        assert np.all(got.distance_px <= want + 1e-9)
        np.testing.assert_allclose(got.distance_px, want, rtol=0, atol=1e-6)
        # the result is self-consistent
        np.testing.assert_allclose(path.point(got.s), got.point_px, rtol=0, atol=1e-9)
        np.testing.assert_allclose(
            np.linalg.norm(got.point_px - queries, axis=-1), got.distance_px, atol=1e-12
        )


def test_closest_at_a_centre_of_curvature() -> None:
    """A triple root of the cubic: the query sits at the centre of curvature of a parabola's vertex."""
    # one segment c(σ) = (σ − 50, 0.01 (σ − 50)²), σ ∈ [0, 100]: vertex (0, 0), radius 50
    path = QuadraticPath(
        waypoints_px=np.array([[-50.0, 25.0], [50.0, 25.0]]),
        waypoint_s=np.array([0.0, 100.0]),
        end="linear",
        a2=np.array([[0.0, 0.01]]),
        a1=np.array([[1.0, -1.0]]),
        a0=np.array([[-50.0, 25.0]]),
        h=np.array([100.0]),
        s0=np.array([0.0]),
    )
    at_centre = path.closest([0.0, 50.0])  # D = 2500 + 1e-4 t⁴: a flat quartic minimum
    assert float(at_centre.distance_px) == pytest.approx(50.0, abs=1e-12)
    assert float(at_centre.s) == pytest.approx(50.0, abs=1e-3)
    queries = np.array([[0.0, 60.0], [0.0, 50.0 + 1e-9], [0.0, 40.0]])
    beyond = path.closest(queries)
    # D = 1e-4 t⁴ + (1 − 0.02 y) t² + y²: beyond the centre (y > 50) two minima at t² = (y − 50)/0.01
    assert abs(beyond.s[0] - 50.0) == pytest.approx(np.sqrt(1000.0), rel=1e-9)
    assert beyond.s[2] == pytest.approx(50.0, abs=1e-9)
    np.testing.assert_allclose(beyond.distance_px, refined_brute_distance(path, queries), atol=1e-6)


def test_closest_is_stationary_point_with_normal_error() -> None:
    """At an interior answer the error is normal to the path (the §6 Lagrangian condition)."""
    rng = np.random.default_rng(11)
    path = QuadraticPath.from_waypoints(rng.uniform(0, 700, (8, 2)), end="linear")
    queries = rng.uniform(0, 700, (200, 2))
    got = path.closest(queries)
    interior = (got.s > 1e-6) & (got.s < path.s_max - 1e-6)
    t = path.unit_tangent(got.s[interior])
    along = np.sum((queries[interior] - got.point_px[interior]) * t, axis=-1)
    np.testing.assert_allclose(along, 0.0, atol=1e-7)


def test_closest_handles_straight_segments_exactly() -> None:
    """The paper's last segment is straight (a2 = 0): the linear solution is used there."""
    path = QuadraticPath.from_waypoints([[0, 0], [100, 50], [200, 0]], end="linear")
    assert np.all(path.a2[-1] == 0)
    got = path.closest([[150.0, 80.0], [300.0, -100.0]])
    d = np.array([1.0, -0.5]) / np.sqrt(1.25)
    foot = np.array([100.0, 50.0]) + (np.array([50.0, 30.0]) @ d) * d
    np.testing.assert_allclose(got.point_px[0], foot, atol=1e-10)
    np.testing.assert_allclose(got.point_px[1], [200.0, 0.0], atol=1e-10)
    assert got.s[1] == pytest.approx(path.s_max)


@settings(max_examples=80, deadline=None)
@given(points=waypoint_lists, end=ends, tangent=directions, u=fractions)
def test_closest_of_a_path_point_is_itself(
    points: FloatArray, end: EndCondition, tangent: FloatArray, u: float
) -> None:
    path = make_path(points, end, tangent)
    s_star = u * path.s_max
    c = path.point(s_star)
    speed = float(np.linalg.norm(path.tangent(s_star)))
    assume(speed > 1e-3)
    # away from self-intersections (and from a path retracing itself after a cusp): every sample
    # more than 0.5 px of parameter away keeps a distance of at least 0.2 |c'| from c
    s = np.linspace(0.0, path.s_max, int(path.s_max / 0.05) + 2)
    far = np.abs(s - s_star) > 0.5
    assume(not far.any() or np.min(np.linalg.norm(path.point(s[far]) - c, axis=-1)) > 0.2 * speed)
    got = path.closest(c)
    assert got.s.shape == ()
    assert float(got.s) == pytest.approx(s_star, abs=1e-6)
    assert float(got.distance_px) <= 1e-8


@SETTINGS
@given(
    points=waypoint_lists,
    end=ends,
    tangent=directions,
    queries=st.lists(coordinate, min_size=1, max_size=12).map(np.array),
)
def test_batched_closest_equals_single_queries(
    points: FloatArray, end: EndCondition, tangent: FloatArray, queries: FloatArray
) -> None:
    path = make_path(points, end, tangent)
    batch = path.closest(queries)
    for i, q in enumerate(queries):
        single = path.closest(q)
        assert single.s.shape == ()
        # bitwise: a robot's answer must not depend on which other queries share the call
        assert float(single.s) == batch.s[i]
        assert float(single.distance_px) == batch.distance_px[i]
        np.testing.assert_array_equal(single.point_px, batch.point_px[i])
    near = np.linspace(0.0, path.s_max, len(queries))
    windowed = path.closest(queries, near_s=near, window_px=(10.0, 50.0))
    for i, q in enumerate(queries):
        single = path.closest(q, near_s=near[i], window_px=(10.0, 50.0))
        assert float(single.s) == windowed.s[i]
        assert float(single.distance_px) == windowed.distance_px[i]
    grid = path.closest(queries.reshape(1, -1, 1, 2))
    assert grid.s.shape == (1, len(queries), 1)
    assert grid.point_px.shape == (1, len(queries), 1, 2)
    np.testing.assert_allclose(grid.distance_px.reshape(-1), batch.distance_px, atol=1e-9)


def test_large_batch_spans_several_blocks() -> None:
    rng = np.random.default_rng(5)
    path = QuadraticPath.from_waypoints(rng.uniform([0, 0], [WIDTH, HEIGHT], (8, 2)))
    queries = rng.uniform([0, 0], [WIDTH, HEIGHT], (20000, 2))
    batch = path.closest(queries)
    pick = rng.choice(len(queries), 50, replace=False)
    for i in pick:
        assert float(path.closest(queries[i]).s) == batch.s[i]


@SETTINGS
@given(
    points=waypoint_lists,
    end=ends,
    tangent=directions,
    query=coordinate,
    centre=fractions,
    back=st.floats(0.0, 300.0),
    forward=st.floats(0.0, 300.0),
)
def test_window_restricts_the_answer(
    points: FloatArray,
    end: EndCondition,
    tangent: FloatArray,
    query: tuple[float, float],
    centre: float,
    back: float,
    forward: float,
) -> None:
    path = make_path(points, end, tangent)
    near = centre * path.s_max
    got = path.closest(query, near_s=near, window_px=(back, forward))
    lo, hi = max(near - back, 0.0), min(near + forward, path.s_max)
    assert lo - 1e-9 <= float(got.s) <= hi + 1e-9
    s = np.linspace(lo, hi, 4001)
    brute = np.min(np.linalg.norm(path.point(s) - np.array(query), axis=-1))
    assert float(got.distance_px) <= brute + 1e-9
    global_ = path.closest(query)
    assert float(got.distance_px) >= float(global_.distance_px) - 1e-9
    whole = path.closest(query, near_s=near, window_px=np.inf)
    assert float(whole.distance_px) == pytest.approx(float(global_.distance_px), abs=1e-9)


def test_window_does_not_jump_across_a_self_intersection() -> None:
    """A loop whose last leg crosses the first: the window keeps to the first pass (docs/math.md §6)."""
    points = np.array([[100, 300], [300, 300], [400, 200], [300, 100], [200, 200], [200, 400]])
    path = QuadraticPath.from_waypoints(points)
    crossing = path.point(88.534)  # found numerically; the last leg passes here near s = 735.7
    query = crossing + np.array([0.0, 3.0])  # off the first (horizontal) pass, on the second
    global_ = path.closest(query)
    assert float(global_.s) > 700.0
    assert float(global_.distance_px) < 0.5
    windowed = path.closest(query, near_s=80.0, window_px=(0.0, 30.0))
    assert 80.0 <= float(windowed.s) <= 110.0
    s = np.linspace(80.0, 110.0, 30001)
    brute = np.min(np.linalg.norm(path.point(s) - query, axis=-1))
    assert float(windowed.distance_px) == pytest.approx(brute, abs=1e-6)
    assert float(windowed.distance_px) > 2.5


def test_window_edges_and_near_s_clipping() -> None:
    path = QuadraticPath.from_waypoints([[0, 0], [100, 0], [200, 0]])
    got = path.closest([[150.0, 10.0], [-50.0, 0.0]], near_s=[20.0, 1e6], window_px=(5.0, 10.0))
    np.testing.assert_allclose(got.s, [30.0, 195.0], atol=1e-12)  # forward edge; near_s -> S
    scalar = path.closest([[150.0, 10.0]], near_s=20.0, window_px=0.0)
    np.testing.assert_allclose(scalar.s, [20.0], atol=1e-12)


# ----------------------------------------------------------------------------- values are immutable


def test_path_and_result_are_immutable() -> None:
    path = QuadraticPath.from_waypoints(zigzag(4))
    with pytest.raises(dataclasses.FrozenInstanceError):
        path.end = "linear"  # type: ignore[misc]
    for name in ("waypoints_px", "waypoint_s", "a2", "a1", "a0", "h", "s0"):
        array = getattr(path, name)
        assert array.dtype == np.float64
        with pytest.raises(ValueError, match="read-only"):
            array[0] = 0.0
    result = path.closest([[1.0, 2.0]])
    assert isinstance(result, Closest)
    with pytest.raises(ValueError, match="read-only"):
        result.s[0] = 0.0
    source = np.array([[0.0, 0.0], [10.0, 0.0]])
    built = QuadraticPath.from_waypoints(source)
    source[1, 0] = 99.0
    assert built.waypoints_px[1, 0] == 10.0
    assert repr(path).startswith("QuadraticPath(n_waypoints=4, n_segments=6, end='midpoint'")


def test_replace_revalidates() -> None:
    path = QuadraticPath.from_waypoints(zigzag(4))
    with pytest.raises(PathError, match=r"a2: must have shape \(6, 2\), got \(2, 2\)"):
        dataclasses.replace(path, a2=np.zeros((2, 2)))


def test_public_names() -> None:
    assert quadratic.__all__ == ["END_CONDITIONS", "Closest", "EndCondition", "QuadraticPath"]
    assert set(END_CONDITIONS) == {"midpoint", "linear", "tangent", "min_energy"}


# ----------------------------------------------------------------------------- errors


@pytest.mark.parametrize(
    ("points", "kwargs", "message"),
    [
        ([[1.0, 2.0]], {}, r"points_px: need at least 2 distinct waypoints, got 1"),
        (
            [[1.0, 2.0], [1.0, 2.0 + 1e-9]],
            {},
            r"need at least 2 distinct waypoints, got 1 .*2 given",
        ),
        (np.zeros((0, 2)), {}, r"need at least 2 distinct waypoints, got 0"),
        ([[0, 0], [1, 1], [2, 2], [np.nan, 3]], {}, r"^points_px\[3\]: is NaN$"),
        ([[0, 0], [1, np.inf]], {}, r"^points_px\[1\]: is inf \(not finite\)$"),
        ([1.0, 2.0, 3.0], {}, r"points_px: must have shape \(n, 2\), got \(3,\)"),
        ([[1, 2, 3], [4, 5, 6]], {}, r"points_px: must have shape \(n, 2\), got \(2, 3\)"),
        (np.zeros((2, 2, 2)), {}, r"must have shape \(n, 2\), got \(2, 2, 2\)"),
        ([["a", "b"], ["c", "d"]], {}, r"points_px: must be a real numeric array"),
        ([[0, 0], [1]], {}, r"points_px: must be a numeric array"),
        (
            [[0, 0], [100, 50], [1280, 10]],
            {"image_size_px": (1280, 720)},
            r"^points_px\[2\]: \(1280, 10\) is outside the image "
            r"\[-0.5, 1279.5\] x \[-0.5, 719.5\]$",
        ),
        ([[0, 0], [10, -0.6]], {"image_size_px": (1280, 720)}, r"points_px\[1\]: .* outside"),
        (
            [[0, 0], [1, 1]],
            {"image_size_px": (0, 720)},
            r"image_size_px: must be \(width, height\) > 0",
        ),
        (
            [[0, 0], [1, 1]],
            {"end": "natural"},
            r"end: must be one of \['midpoint', .*got 'natural'",
        ),
        (
            [[0, 0], [1, 1], [2, 0]],
            {"end": "tangent"},
            r"initial_tangent: required with end='tangent'",
        ),
        (
            [[0, 0], [1, 1]],
            {"end": "tangent", "initial_tangent": [0, 0]},
            r"initial_tangent: must be a finite non-zero direction, got \[0.0, 0.0\]",
        ),
        (
            [[0, 0], [1, 1]],
            {"end": "tangent", "initial_tangent": [1, 0, 0]},
            r"initial_tangent: must have shape \(2,\), got \(3,\)",
        ),
        (
            [[0, 0], [1, 1]],
            {"end": "linear", "initial_tangent": [1, 0]},
            r"initial_tangent: only used with end='tangent' or 'midpoint', got end='linear'",
        ),
        ([[0, 0], [1, 1]], {"merge_tol_px": -1.0}, r"merge_tol_px: must be a finite number >= 0"),
    ],
)
def test_bad_waypoints_raise_path_error(
    points: object, kwargs: dict[str, object], message: str
) -> None:
    with pytest.raises(PathError, match=message) as info:
        QuadraticPath.from_waypoints(points, **kwargs)  # type: ignore[arg-type]
    assert isinstance(info.value, PixelpathError)
    assert isinstance(info.value, ValueError)
    assert "\n" not in str(info.value)


def test_waypoint_on_the_image_border_is_accepted() -> None:
    path = QuadraticPath.from_waypoints([[-0.5, -0.5], [1279.5, 719.5]], image_size_px=(1280, 720))
    assert path.n_segments == 1


@pytest.mark.parametrize(
    ("queries", "kwargs", "message"),
    [
        ([1.0, 2.0, 3.0], {}, r"points_px: must have shape \(\.\.\., 2\), got \(3,\)"),
        ([[1.0, 2.0], [np.nan, 0.0]], {}, r"^points_px\[1\]: is NaN$"),
        ([[1.0, 2.0]], {"near_s": 3.0}, r"near_s, window_px: give both or neither"),
        ([[1.0, 2.0]], {"window_px": 3.0}, r"near_s, window_px: give both or neither"),
        ([[1.0, 2.0]], {"near_s": 3.0, "window_px": -1.0}, r"window_px: must be >= 0, got -1.0"),
        ([[1.0, 2.0]], {"near_s": 3.0, "window_px": (1.0, np.nan)}, r"window_px: must be >= 0"),
        ([[1.0, 2.0]], {"near_s": np.nan, "window_px": 1.0}, r"near_s: contains NaN"),
        (
            [[1.0, 2.0]],
            {"near_s": [1.0, 2.0], "window_px": 1.0},
            r"near_s: must broadcast to .*\(1,\)",
        ),
    ],
)
def test_bad_queries_raise_path_error(
    queries: object, kwargs: dict[str, object], message: str
) -> None:
    path = QuadraticPath.from_waypoints(zigzag(4))
    with pytest.raises(PathError, match=message):
        path.closest(queries, **kwargs)  # type: ignore[arg-type]
