"""Pure geometry of square fiducial markers seen in an image (numpy only, batched, no OpenCV).

A detected marker is four image corners ``corners_px`` of shape ``(..., 4, 2)`` in OpenCV's order
TL, TR, BR, BL: the corners of the outer black square, clockwise in the image as the marker is
printed, ``TL -> TR`` along the marker's top edge. Pixel coordinates have their origin at the centre
of the top-left pixel, u to the right and v down.

The marker's own frame used here, in units of its side, is centred on the marker: ``a`` points from
the left edge to the right edge (along ``TL -> TR``) and ``b`` points from the bottom edge to the
top edge (the marker's *up* axis, the robot's forward direction in pixelpath). The corners are
``TL = (-1/2, 1/2)``, ``TR = (1/2, 1/2)``, ``BR = (1/2, -1/2)``, ``BL = (-1/2, -1/2)``; the four
corners fix the marker-to-image homography exactly (:func:`marker_to_image`).

Two consequences of perspective are handled exactly rather than approximately:

* the image of the marker's centre is the intersection of the image diagonals, not the mean of the
  corners (a projective map keeps incidence, not midpoints); they differ by tenths of a pixel on a
  tilted camera;
* the image heading is the direction of the derivative of the marker-to-image map at the centre
  along the up axis, ``d/db pi(H [0, b, 1])`` at ``b = 0``; the direction from the bottom-edge
  midpoint to the top-edge midpoint is only an approximation of it.

Headings in the image are ``atan2(dv, du)`` in radians: with v pointing down, a positive angle turns
clockwise on the screen.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike

from pixelpath._types import BoolArray, FloatArray
from pixelpath.errors import ConfigError
from pixelpath.geometry.camera import in_image

__all__ = [
    "marker_center_and_heading",
    "marker_center_px",
    "marker_heading_img_rad",
    "marker_to_image",
    "pushforward_heading_rad",
    "touches_border",
]


def _corners(corners_px: ArrayLike) -> FloatArray:
    c = np.asarray(corners_px, dtype=np.float64)
    if c.ndim < 2 or c.shape[-2:] != (4, 2):
        raise ConfigError(f"corners_px must have shape (..., 4, 2), got {c.shape}")
    return c


def marker_center_px(corners_px: ArrayLike) -> FloatArray:
    """Image of the marker's centre: the intersection of the diagonals TL-BR and TR-BL.

    Computed with homogeneous lines, ``(TL x BR) x (TR x BL)``, which is exact for any perspective
    view of a square (indeed of any planar quadrilateral's diagonal crossing).

    Parameters
    ----------
    corners_px : array_like, shape (..., 4, 2)
        Corners TL, TR, BR, BL [px].

    Returns
    -------
    ndarray, shape (..., 2)
        Centre [px]; NaN where the diagonals are parallel (a degenerate quadrilateral).
    """
    c = _corners(corners_px)
    x, y = c[..., 0], c[..., 1]
    # homogeneous lines through TL-BR and TR-BL (cross products written out: np.cross is slow)
    ax, ay, az = (
        y[..., 0] - y[..., 2],
        x[..., 2] - x[..., 0],
        x[..., 0] * y[..., 2] - x[..., 2] * y[..., 0],
    )
    bx, by, bz = (
        y[..., 1] - y[..., 3],
        x[..., 3] - x[..., 1],
        x[..., 1] * y[..., 3] - x[..., 3] * y[..., 1],
    )
    w = ax * by - ay * bx
    with np.errstate(divide="ignore", invalid="ignore"):
        out: FloatArray = np.stack([(ay * bz - az * by) / w, (az * bx - ax * bz) / w], axis=-1)
    out[~np.isfinite(out)] = np.nan
    return out


def marker_to_image(corners_px: ArrayLike) -> FloatArray:
    """Homography from the marker's centred frame (side 1, see the module docstring) to the image.

    Closed form (Heckbert's square-to-quadrilateral map) scaled to avoid any division, so a
    degenerate quadrilateral gives a singular matrix rather than infinities.

    Parameters
    ----------
    corners_px : array_like, shape (..., 4, 2)
        Corners TL, TR, BR, BL [px].

    Returns
    -------
    ndarray, shape (..., 3, 3)
        ``marker_to_image`` with ``[u, v, 1] ~ M @ [a, b, 1]``, ``(a, b)`` in marker sides; defined
        up to scale (and sign).
    """
    c = _corners(corners_px)
    x0, x1, x2, x3 = (c[..., i, 0] for i in range(4))
    y0, y1, y2, y3 = (c[..., i, 1] for i in range(4))
    dx1, dx2, dx3 = x1 - x2, x3 - x2, x0 - x1 + x2 - x3
    dy1, dy2, dy3 = y1 - y2, y3 - y2, y0 - y1 + y2 - y3
    den = dx1 * dy2 - dx2 * dy1
    g = dx3 * dy2 - dx2 * dy3
    h = dx1 * dy3 - dx3 * dy1
    # unit square (0,0),(1,0),(1,1),(0,1) -> TL, TR, BR, BL, multiplied through by `den`
    unit = np.empty((*den.shape, 3, 3))
    unit[..., 0, 0] = (x1 - x0) * den + g * x1
    unit[..., 0, 1] = (x3 - x0) * den + h * x3
    unit[..., 0, 2] = x0 * den
    unit[..., 1, 0] = (y1 - y0) * den + g * y1
    unit[..., 1, 1] = (y3 - y0) * den + h * y3
    unit[..., 1, 2] = y0 * den
    unit[..., 2, 0] = g
    unit[..., 2, 1] = h
    unit[..., 2, 2] = den
    # centred frame (a right, b up) -> unit square (s right, t down): s = a + 1/2, t = 1/2 - b
    centred_to_unit = np.array([[1.0, 0.0, 0.5], [0.0, -1.0, 0.5], [0.0, 0.0, 1.0]])
    out: FloatArray = unit @ centred_to_unit
    return out


def pushforward_heading_rad(
    plane_to_image: ArrayLike, points: ArrayLike, directions: ArrayLike
) -> FloatArray:
    """Image direction of the derivative of a plane-to-image homography along a plane direction.

    For ``c(t) = pi(M [p + t d; 1])`` this returns ``atan2(dv, du)`` of ``c'(0)``, which is
    ``M12 d * q3 - q12 * (M3 . d)`` with ``q = M [p; 1]`` (divided by ``q3^2 > 0``, which does not
    change the direction). The result does not depend on the scale or sign of ``M``.

    Parameters
    ----------
    plane_to_image : array_like, shape (..., 3, 3)
        Homography from plane coordinates to pixels (broadcast against the points).
    points : array_like, shape (..., 2)
        Where the derivative is taken, in plane coordinates.
    directions : array_like, shape (..., 2)
        Plane directions (need not be unit vectors).

    Returns
    -------
    ndarray, shape (...)
        Image heading [rad] in (-pi, pi].
    """
    m = np.asarray(plane_to_image, dtype=np.float64)
    p = np.asarray(points, dtype=np.float64)
    d = np.asarray(directions, dtype=np.float64)
    q = m[..., :, 0] * p[..., 0:1] + m[..., :, 1] * p[..., 1:2] + m[..., :, 2]
    dq = m[..., :, 0] * d[..., 0:1] + m[..., :, 1] * d[..., 1:2]
    du = dq[..., 0] * q[..., 2] - q[..., 0] * dq[..., 2]
    dv = dq[..., 1] * q[..., 2] - q[..., 1] * dq[..., 2]
    out: FloatArray = np.arctan2(dv, du)
    return out


def marker_heading_img_rad(corners_px: ArrayLike) -> FloatArray:
    """Image heading of the marker's up axis (TL-BL edge direction, bottom to top) at its centre.

    The derivative at the marker centre of the marker-to-image homography defined by the four
    corners (:func:`marker_to_image`), along the marker's up axis ``(a, b) = (0, 1)``. For a robot
    whose marker's top edge faces forward this is the image direction of the robot's heading at the
    tracked point.

    Parameters
    ----------
    corners_px : array_like, shape (..., 4, 2)
        Corners TL, TR, BR, BL [px].

    Returns
    -------
    ndarray, shape (...)
        ``atan2(dv, du)`` [rad] in (-pi, pi]; v points down, so positive angles turn clockwise.
    """
    m = marker_to_image(corners_px)
    zero = np.zeros((*m.shape[:-2], 2))
    up = np.broadcast_to(np.array([0.0, 1.0]), zero.shape)
    return pushforward_heading_rad(m, zero, up)


def marker_center_and_heading(corners_px: ArrayLike) -> tuple[FloatArray, FloatArray]:
    """Centre and image heading together, from one marker-to-image homography (faster).

    The centre is ``pi(M [0, 0, 1])``, which is the diagonal intersection of
    :func:`marker_center_px`; the heading is :func:`marker_heading_img_rad`.

    Parameters
    ----------
    corners_px : array_like, shape (..., 4, 2)
        Corners TL, TR, BR, BL [px].

    Returns
    -------
    centers_px : ndarray, shape (..., 2)
    headings_rad : ndarray, shape (...)
    """
    m = marker_to_image(corners_px)
    q = m[..., :, 2]  # image of the centre (0, 0)
    dq = m[..., :, 1]  # derivative along the up axis (0, 1)
    with np.errstate(divide="ignore", invalid="ignore"):
        centers: FloatArray = q[..., :2] / q[..., 2:3]
    du = dq[..., 0] * q[..., 2] - q[..., 0] * dq[..., 2]
    dv = dq[..., 1] * q[..., 2] - q[..., 1] * dq[..., 2]
    headings: FloatArray = np.arctan2(dv, du)
    return centers, headings


def touches_border(
    corners_px: ArrayLike, width_px: int, height_px: int, margin_px: float = 2.0
) -> BoolArray:
    """Whether any corner lies within ``margin_px`` of the image's outer edge (or outside it).

    The image covers ``[-0.5, width_px - 0.5] x [-0.5, height_px - 0.5]`` (pixel centres at
    integers). A marker cut by the border has displaced corners (OpenCV closes the contour along the
    edge), so such detections should not be trusted. Non-finite corners count as touching.

    Parameters
    ----------
    corners_px : array_like, shape (..., 4, 2)
        Corners [px].
    width_px, height_px : int
        Image size [px].
    margin_px : float
        Required clearance from the image edge [px], >= 0.

    Returns
    -------
    ndarray of bool, shape (...)
    """
    if width_px <= 0 or height_px <= 0:
        raise ConfigError(f"image size must be positive, got {width_px}x{height_px}")
    if not margin_px >= 0:
        raise ConfigError(f"margin_px must be >= 0, got {margin_px}")
    inside = np.all(
        in_image(_corners(corners_px), width_px, height_px, margin_px=margin_px), axis=-1
    )
    out: BoolArray = ~inside  # NaN compares False, so non-finite corners count as touching
    return out
