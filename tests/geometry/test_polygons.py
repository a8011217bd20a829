"""Tests of pixelpath.geometry.polygons against independent references (no shapely).

Containment is checked against the winding number (the sum of the angles the edges subtend, a
different algorithm from the even-odd ray test), the distance against a plain per-edge loop, and the
rectangle against its closed form.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from numpy.typing import NDArray

from pixelpath.geometry.polygons import polygon_contains, polygon_signed_distance

FloatArray = NDArray[np.float64]

RECT = (320.0, 170.0, 470.0, 420.0)  # u0, v0, u1, v1 (the demo's "crate")
RECT_POLY = np.array([[320, 170], [470, 170], [470, 420], [320, 420]], dtype=float)
# concave: a "C" opening to the right, with horizontal and vertical edges and a notch
C_SHAPE = np.array(
    [
        [100, 100],
        [400, 100],
        [400, 180],
        [200, 180],
        [200, 320],
        [400, 320],
        [400, 400],
        [100, 400],
    ],
    dtype=float,
)
# concave with slanted edges: an irregular 5-pointed star (vertices at many different heights)
STAR = np.array(
    [
        [500 + r * math.cos(a), 300 + r * math.sin(a)]
        for a, r in zip(
            np.linspace(0.0, 2 * math.pi, 10, endpoint=False) + 0.3,
            [200, 80, 180, 70, 210, 90, 170, 60, 190, 85],
            strict=True,
        )
    ]
)
POLYGONS = {"rect": RECT_POLY, "c_shape": C_SHAPE, "star": STAR}


def winding_inside(poly: FloatArray, p: FloatArray) -> bool:
    """Winding number != 0, by summing the signed angles subtended by the edges."""
    total = 0.0
    for i in range(len(poly)):
        a = poly[i] - p
        b = poly[(i + 1) % len(poly)] - p
        total += math.atan2(a[0] * b[1] - a[1] * b[0], a[0] * b[0] + a[1] * b[1])
    return abs(total) > math.pi  # ±2π inside, 0 outside


def boundary_distance(poly: FloatArray, p: FloatArray) -> float:
    """Distance to the nearest edge, one edge at a time."""
    best = math.inf
    for i in range(len(poly)):
        a, b = poly[i], poly[(i + 1) % len(poly)]
        ab, ap = b - a, p - a
        t = min(max(float(ap @ ab) / float(ab @ ab), 0.0), 1.0)
        best = min(best, math.dist(p, a + t * ab))
    return best


def random_points(rng: np.random.Generator, poly: FloatArray, n: int) -> FloatArray:
    lo, hi = poly.min(axis=0) - 40.0, poly.max(axis=0) + 40.0
    return rng.uniform(lo, hi, (n, 2))


@pytest.mark.parametrize("name", list(POLYGONS))
@pytest.mark.parametrize("reverse", [False, True], ids=["ccw-as-given", "reversed"])
def test_contains_and_signed_distance_match_the_references(name: str, reverse: bool) -> None:
    poly = POLYGONS[name][::-1] if reverse else POLYGONS[name]
    rng = np.random.default_rng(0)
    pts = random_points(rng, poly, 3000)
    inside = polygon_contains(poly, pts)
    dist = polygon_signed_distance(poly, pts)
    assert inside.shape == dist.shape == (3000,)
    assert inside.dtype == np.bool_
    ref_inside = np.array([winding_inside(poly, p) for p in pts])
    ref_dist = np.array([boundary_distance(poly, p) for p in pts])
    assert 0.1 < ref_inside.mean() < 0.9  # both kinds of points are well represented
    np.testing.assert_array_equal(inside, ref_inside)
    np.testing.assert_allclose(np.abs(dist), ref_dist, rtol=0, atol=1e-9)
    # negative exactly inside, positive outside
    np.testing.assert_array_equal(dist < 0, ref_inside)
    assert np.all(dist[~ref_inside] > 0)


def test_rectangle_matches_its_closed_form() -> None:
    u0, v0, u1, v1 = RECT
    rng = np.random.default_rng(1)
    pts = rng.uniform([u0 - 100, v0 - 100], [u1 + 100, v1 + 100], (5000, 2))
    x, y = pts[:, 0], pts[:, 1]
    outside = np.hypot(
        np.maximum.reduce([u0 - x, np.zeros_like(x), x - u1]),
        np.maximum.reduce([v0 - y, np.zeros_like(y), y - v1]),
    )
    depth = np.minimum.reduce([x - u0, u1 - x, y - v0, v1 - y])
    inside = (x > u0) & (x < u1) & (y > v0) & (y < v1)
    expected = np.where(inside, -depth, outside)
    np.testing.assert_array_equal(polygon_contains(RECT_POLY, pts), inside)
    np.testing.assert_allclose(polygon_signed_distance(RECT_POLY, pts), expected, atol=1e-9)


@pytest.mark.parametrize("name", list(POLYGONS))
def test_points_level_with_vertices_and_on_a_grid(name: str) -> None:
    """Rays through vertices and along horizontal edges are where even-odd tests go wrong."""
    poly = POLYGONS[name]
    lo, hi = poly.min(axis=0) - 10.0, poly.max(axis=0) + 10.0
    xs = np.linspace(lo[0], hi[0], 37) + 0.25  # off the vertical edges
    ys = np.concatenate([np.unique(poly[:, 1]), np.linspace(lo[1], hi[1], 23)])
    grid = np.stack(np.meshgrid(xs, ys), axis=-1).reshape(-1, 2)
    grid = grid[np.array([boundary_distance(poly, p) for p in grid]) > 1e-6]
    ref = np.array([winding_inside(poly, p) for p in grid])
    np.testing.assert_array_equal(polygon_contains(poly, grid), ref)
    np.testing.assert_array_equal(polygon_signed_distance(poly, grid) < 0, ref)


def test_points_on_the_boundary_are_at_distance_zero() -> None:
    for poly in POLYGONS.values():
        nxt = np.roll(poly, -1, axis=0)
        t = np.linspace(0.0, 1.0, 7)[:, None, None]
        on_edges = (poly + t * (nxt - poly)).reshape(-1, 2)
        np.testing.assert_allclose(polygon_signed_distance(poly, on_edges), 0.0, atol=1e-9)


def test_depth_of_the_c_shape_is_measured_to_the_nearest_edge_not_the_hull() -> None:
    # in the notch (outside, inside the convex hull) and in the arms (inside)
    assert polygon_signed_distance(C_SHAPE, [300.0, 250.0]) == pytest.approx(70.0)
    assert not polygon_contains(C_SHAPE, [300.0, 250.0])
    assert polygon_signed_distance(C_SHAPE, [150.0, 250.0]) == pytest.approx(-50.0)
    assert polygon_signed_distance(C_SHAPE, [300.0, 140.0]) == pytest.approx(-40.0)
    assert polygon_signed_distance(C_SHAPE, [500.0, 250.0]) == pytest.approx(math.hypot(100, 70))


def test_batching_and_scalars() -> None:
    rng = np.random.default_rng(2)
    pts = random_points(rng, STAR, 60).reshape(3, 4, 5, 2)
    inside = polygon_contains(STAR, pts)
    dist = polygon_signed_distance(STAR, pts)
    assert inside.shape == dist.shape == (3, 4, 5)
    flat = pts.reshape(-1, 2)
    np.testing.assert_array_equal(inside.reshape(-1), polygon_contains(STAR, flat))
    np.testing.assert_array_equal(dist.reshape(-1), polygon_signed_distance(STAR, flat))
    for p, c, d in zip(flat, inside.reshape(-1), dist.reshape(-1), strict=True):
        one_c, one_d = polygon_contains(STAR, p), polygon_signed_distance(STAR, p)
        assert np.shape(one_c) == np.shape(one_d) == ()
        assert bool(one_c) == bool(c)
        assert float(one_d) == pytest.approx(float(d), abs=1e-12)
    # plain lists work, and an empty batch gives an empty answer
    assert polygon_contains(RECT_POLY.tolist(), [[400.0, 300.0], [0.0, 0.0]]).tolist() == [
        True,
        False,
    ]
    assert polygon_signed_distance(RECT_POLY, np.zeros((0, 2))).shape == (0,)


def test_a_repeated_closing_vertex_changes_nothing() -> None:
    rng = np.random.default_rng(3)
    pts = random_points(rng, C_SHAPE, 1000)
    closed = np.vstack([C_SHAPE, C_SHAPE[:1]])
    np.testing.assert_array_equal(polygon_contains(closed, pts), polygon_contains(C_SHAPE, pts))
    np.testing.assert_allclose(
        polygon_signed_distance(closed, pts), polygon_signed_distance(C_SHAPE, pts), atol=1e-12
    )
