"""Homography value type: round trips, composition order, scale invariance, errors, batching."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import assume, given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from pixelpath.errors import ConfigError
from pixelpath.geometry import Homography, apply_homography, dehomogenize, homogenize

FINITE = st.floats(-2.0, 2.0, allow_nan=False, allow_infinity=False)


@st.composite
def homographies(draw: st.DrawFn) -> np.ndarray:
    """Well-conditioned 3x3 matrices: identity plus a bounded perturbation, cond < 100."""
    m = np.eye(3) + 0.5 * draw(arrays(np.float64, (3, 3), elements=FINITE))
    assume(np.linalg.cond(m) < 100.0)
    return m


points = arrays(np.float64, (2,), elements=st.floats(-3.0, 3.0))


def _denominator_ok(m: np.ndarray, p: np.ndarray) -> bool:
    """The point is not near the line that m sends to infinity."""
    return abs(m[2, 0] * p[0] + m[2, 1] * p[1] + m[2, 2]) > 0.05 * np.linalg.norm(m[2])


@settings(max_examples=60, deadline=None)
@given(homographies(), points)
def test_inverse_round_trip(m: np.ndarray, p: np.ndarray) -> None:
    assume(_denominator_ok(m, p))
    h = Homography(m)
    q = h.apply(p)
    assume(np.all(np.abs(q) < 1e4))
    back = h.inverse.apply(q)
    np.testing.assert_allclose(back, p, rtol=0, atol=1e-9 * (1 + np.abs(q).max()))
    # and the other way round, through the inverse first
    assume(_denominator_ok(np.linalg.inv(m), p))
    np.testing.assert_allclose(h.apply(h.inverse.apply(p)), p, rtol=0, atol=1e-8)


@settings(max_examples=60, deadline=None)
@given(homographies(), homographies(), points)
def test_composition_order(a_m: np.ndarray, b_m: np.ndarray, p: np.ndarray) -> None:
    a, b = Homography(a_m), Homography(b_m)
    assume(_denominator_ok(b_m, p))
    bp = b.apply(p)
    assume(_denominator_ok(a_m, bp) and np.all(np.abs(bp) < 1e3))
    expected = a.apply(bp)  # b first, then a
    assume(np.all(np.abs(expected) < 1e3))
    np.testing.assert_allclose((a @ b).apply(p), expected, atol=1e-8 * (1 + np.abs(expected).max()))
    np.testing.assert_allclose(
        b.then(a).apply(p), expected, atol=1e-8 * (1 + np.abs(expected).max())
    )
    np.testing.assert_array_equal((a @ b).matrix, a_m @ b_m)
    np.testing.assert_array_equal(b.then(a).matrix, a_m @ b_m)


def test_composition_is_not_commutative_for_a_concrete_pair() -> None:
    """Guards the order itself: translate-then-scale differs from scale-then-translate."""
    translate = Homography(np.array([[1.0, 0.0, 1.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]]))
    scale = Homography(np.diag([2.0, 2.0, 1.0]))
    p = np.array([1.0, 1.0])
    np.testing.assert_allclose((scale @ translate).apply(p), [4.0, 2.0])  # translate first
    np.testing.assert_allclose(translate.then(scale).apply(p), [4.0, 2.0])
    np.testing.assert_allclose((translate @ scale).apply(p), [3.0, 2.0])  # scale first


@settings(max_examples=60, deadline=None)
@given(
    homographies(),
    st.floats(1e-6, 1e6) | st.floats(-1e6, -1e-6),
    arrays(np.float64, (7, 2), elements=st.floats(-3.0, 3.0)),
)
def test_scale_invariance(m: np.ndarray, k: float, pts: np.ndarray) -> None:
    assume(all(_denominator_ok(m, p) for p in pts))
    a, b = Homography(m), Homography(k * m)
    pa, pb = a.apply(pts), b.apply(pts)
    np.testing.assert_allclose(pb, pa, rtol=1e-12, atol=1e-12 * (1 + np.abs(pa).max()))
    assert a.approx_equal(b)
    assert not a.approx_equal(Homography(m @ np.diag([1.0, 1.0, 1.5])))
    np.testing.assert_allclose(np.linalg.det(b.normalized_det().matrix), 1.0, rtol=1e-12)
    np.testing.assert_allclose(b.normalized_det().apply(pts), pa, rtol=1e-12, atol=1e-12)


@pytest.mark.parametrize(
    "bad",
    [
        np.zeros((3, 3)),
        np.ones((3, 3)),  # rank 1
        np.array([[1.0, 2.0, 3.0], [2.0, 4.0, 6.0], [0.0, 0.0, 1.0]]),  # rank 2
        np.array([[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, np.nan]]),
        np.array([[1.0, 0.0, np.inf], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]]),
        np.eye(2),
        np.eye(4),
        np.ones((3, 4)),
        np.ones(9),
    ],
    ids=["zeros", "rank1", "rank2", "nan", "inf", "2x2", "4x4", "3x4", "flat9"],
)
def test_invalid_matrices_are_config_errors(bad: np.ndarray) -> None:
    with pytest.raises(ConfigError, match=r"^homography: "):
        Homography(bad)


def test_matrix_is_copied_and_read_only() -> None:
    m = np.eye(3)
    h = Homography(m)
    m[0, 0] = 5.0
    assert h.matrix[0, 0] == 1.0
    with pytest.raises(ValueError):
        h.matrix[0, 0] = 2.0
    assert h == Homography(np.eye(3)) and hash(h) == hash(Homography(np.eye(3)))
    assert h != Homography(2 * np.eye(3))


def test_batching_over_leading_axes_equals_a_loop() -> None:
    rng = np.random.default_rng(7)
    m = np.eye(3) + 0.2 * rng.normal(size=(3, 3))
    h = Homography(m)
    pts = rng.uniform(-1, 1, size=(4, 5, 2))
    batched = h.apply(pts)
    assert batched.shape == (4, 5, 2)
    looped = np.array([[h.apply(pts[i, j]) for j in range(5)] for i in range(4)])
    np.testing.assert_allclose(batched, looped, rtol=0, atol=0)
    # the homogeneous definition, written out
    np.testing.assert_allclose(batched, dehomogenize(homogenize(pts) @ m.T), rtol=1e-14, atol=1e-14)
    # a stack of matrices broadcasts against the points' leading axis
    ms = np.eye(3) + 0.2 * rng.normal(size=(6, 3, 3))
    p6 = rng.uniform(-1, 1, size=(6, 2))
    stacked = apply_homography(ms, p6)
    assert stacked.shape == (6, 2)
    np.testing.assert_allclose(stacked, [apply_homography(ms[i], p6[i]) for i in range(6)], atol=0)


def test_homogenize_dehomogenize() -> None:
    p = np.arange(12.0).reshape(2, 3, 2)
    q = homogenize(p)
    assert q.shape == (2, 3, 3) and np.all(q[..., 2] == 1.0)
    np.testing.assert_array_equal(dehomogenize(3.0 * q), p)
