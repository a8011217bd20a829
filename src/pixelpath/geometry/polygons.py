"""Polygons in the image (obstacles): containment and signed distance, batched over points."""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

from pixelpath._types import FloatArray

__all__ = ["polygon_contains", "polygon_signed_distance"]


def polygon_contains(polygon_px: ArrayLike, points_px: ArrayLike) -> NDArray[np.bool_]:
    """Even-odd test: which points lie inside a simple polygon ``(K, 2)``. Returns shape (...)."""
    poly = np.asarray(polygon_px, dtype=np.float64)
    p = np.asarray(points_px, dtype=np.float64)
    a, b = poly, np.roll(poly, -1, axis=0)
    x, y = p[..., 0, None], p[..., 1, None]
    crosses = (a[:, 1] > y) != (b[:, 1] > y)
    with np.errstate(divide="ignore", invalid="ignore"):
        x_at = a[:, 0] + (y - a[:, 1]) * (b[:, 0] - a[:, 0]) / (b[:, 1] - a[:, 1])
    hits = crosses & (x < x_at)
    return np.asarray(np.count_nonzero(hits, axis=-1) % 2 == 1)


def polygon_signed_distance(polygon_px: ArrayLike, points_px: ArrayLike) -> FloatArray:
    """Distance from points to a polygon's boundary, negative inside. Shape (...)."""
    poly = np.asarray(polygon_px, dtype=np.float64)
    p = np.asarray(points_px, dtype=np.float64)
    a, b = poly, np.roll(poly, -1, axis=0)
    ab = b - a
    ap = p[..., None, :] - a
    t = np.clip(np.sum(ap * ab, axis=-1) / np.maximum(np.sum(ab * ab, axis=-1), 1e-300), 0.0, 1.0)
    nearest = a + t[..., None] * ab
    dist = np.min(np.linalg.norm(p[..., None, :] - nearest, axis=-1), axis=-1)
    return np.asarray(np.where(polygon_contains(poly, p), -dist, dist), dtype=np.float64)
