"""Marker geometry: exact centre and heading under perspective, batched (no OpenCV needed)."""

from __future__ import annotations

import subprocess
import sys

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from pixelpath.errors import ConfigError
from pixelpath.geometry.camera import PinholeCamera
from pixelpath.vision.markers import (
    marker_center_and_heading,
    marker_center_px,
    marker_heading_img_rad,
    marker_to_image,
    pushforward_heading_rad,
    touches_border,
)

# canonical corners in the marker frame (a right, b up), TL, TR, BR, BL
SQUARE = np.array([[-0.5, 0.5], [0.5, 0.5], [0.5, -0.5], [-0.5, -0.5]])


def apply(m: np.ndarray, p: np.ndarray) -> np.ndarray:
    q = np.concatenate([p, np.ones((*p.shape[:-1], 1))], axis=-1) @ m.T
    return q[..., :2] / q[..., 2:3]


def numeric_heading(m: np.ndarray, point: np.ndarray, direction: np.ndarray) -> float:
    """Central finite difference of pi(M [p + t d; 1]) at t = 0, independent of the closed form."""
    eps = 1e-6
    d = (apply(m, point + eps * direction) - apply(m, point - eps * direction)) / (2 * eps)
    return float(np.arctan2(d[1], d[0]))


def angle_err(a: float, b: float) -> float:
    return abs((a - b + np.pi) % (2 * np.pi) - np.pi)


@st.composite
def homographies(draw: st.DrawFn) -> np.ndarray:
    """Random marker-to-image maps: a marker of 20-200 px anywhere, rotated, in strong perspective."""
    size = draw(st.floats(20.0, 200.0))
    angle = draw(st.floats(-np.pi, np.pi))
    skew = draw(st.floats(-0.3, 0.3))
    aspect = draw(st.floats(0.6, 1.4))
    c, s = np.cos(angle), np.sin(angle)
    linear = size * np.array([[c, -s], [s, c]]) @ np.array([[1.0, skew], [0.0, aspect]])
    u0 = draw(st.floats(0.0, 1280.0))
    v0 = draw(st.floats(0.0, 720.0))
    g1 = draw(st.floats(-0.25, 0.25))
    g2 = draw(st.floats(-0.25, 0.25))
    m = np.array(
        [[linear[0, 0], linear[0, 1], u0], [linear[1, 0], linear[1, 1], v0], [g1, g2, 1.0]]
    )
    scale = draw(st.sampled_from([1.0, -2.5, 1e-3]))  # the result must not depend on the scale
    return scale * m


@settings(max_examples=200, deadline=None)
@given(homographies())
def test_center_is_the_image_of_the_square_centre(m: np.ndarray) -> None:
    corners = apply(m, SQUARE)
    expected = apply(m, np.zeros(2))
    np.testing.assert_allclose(marker_center_px(corners), expected, rtol=0, atol=1e-8)


@settings(max_examples=200, deadline=None)
@given(homographies())
def test_marker_to_image_recovers_the_homography(m: np.ndarray) -> None:
    corners = apply(m, SQUARE)
    got = marker_to_image(corners)
    a = got / np.linalg.norm(got)
    b = m / np.linalg.norm(m)
    if np.sum(a * b) < 0:
        b = -b
    np.testing.assert_allclose(a, b, atol=1e-9)


@settings(max_examples=200, deadline=None)
@given(homographies())
def test_heading_is_the_derivative_along_the_up_axis(m: np.ndarray) -> None:
    corners = apply(m, SQUARE)
    expected = numeric_heading(m, np.zeros(2), np.array([0.0, 1.0]))
    assert angle_err(float(marker_heading_img_rad(corners)), expected) < 1e-7


@settings(max_examples=100, deadline=None)
@given(
    tilt=st.floats(0.0, 45.0),
    yaw=st.floats(0.0, 360.0),
    roll=st.floats(-10.0, 10.0),
    height_m=st.floats(1.0, 4.0),
    x=st.floats(-0.8, 0.8),
    y=st.floats(-0.4, 0.4),
    heading=st.floats(-np.pi, np.pi),
    marker_z=st.floats(0.0, 0.2),
)
def test_exact_on_a_perspective_camera(
    tilt: float,
    yaw: float,
    roll: float,
    height_m: float,
    x: float,
    y: float,
    heading: float,
    marker_z: float,
) -> None:
    """A marker on a robot seen by a pinhole camera: centre = projected 3-D centre, heading exact."""
    cam = PinholeCamera(1280, 720, 1000.0, height_m, tilt_deg=tilt, yaw_deg=yaw, roll_deg=roll)
    side = 0.08
    fwd = np.array([np.cos(heading), np.sin(heading)])
    right = np.array([np.sin(heading), -np.cos(heading)])
    ground = np.array([x, y]) + 0.5 * side * (SQUARE[:, :1] * right + SQUARE[:, 1:] * fwd)
    corners = cam.project(np.column_stack([ground, np.full(4, marker_z)]))
    centre = cam.project(np.array([x, y, marker_z]))
    np.testing.assert_allclose(marker_center_px(corners), centre, rtol=0, atol=1e-8)
    plane = cam.plane_to_image(marker_z).matrix
    expected = numeric_heading(plane, np.array([x, y]), fwd)
    assert angle_err(float(marker_heading_img_rad(corners)), expected) < 1e-7
    got = pushforward_heading_rad(plane, np.array([x, y]), fwd)
    assert angle_err(float(got), expected) < 1e-7


def test_mean_of_corners_is_not_the_centre_under_perspective() -> None:
    """Why the diagonal intersection: on a tilted camera the corner mean is off by > 0.01 px."""
    cam = PinholeCamera(1280, 720, 1000.0, 1.5, tilt_deg=40.0)
    ground = np.array([0.5, 1.0]) + 0.1 * SQUARE
    corners = cam.project(np.column_stack([ground, np.zeros(4)]))
    centre = cam.project(np.array([0.5, 1.0, 0.0]))
    assert np.linalg.norm(corners.mean(axis=0) - centre) > 0.01
    assert np.linalg.norm(marker_center_px(corners) - centre) < 1e-9


def test_batched_equals_stacked_singles() -> None:
    rng = np.random.default_rng(0)
    corners = SQUARE * 40 + rng.normal(0, 3, size=(5, 3, 4, 2)) + rng.uniform(0, 600, (5, 3, 1, 2))
    centers = marker_center_px(corners)
    headings = marker_heading_img_rad(corners)
    homs = marker_to_image(corners)
    assert centers.shape == (5, 3, 2)
    assert headings.shape == (5, 3)
    assert homs.shape == (5, 3, 3, 3)
    for i in range(5):
        for j in range(3):
            np.testing.assert_allclose(centers[i, j], marker_center_px(corners[i, j]))
            np.testing.assert_allclose(headings[i, j], marker_heading_img_rad(corners[i, j]))
    c2, h2 = marker_center_and_heading(corners)
    np.testing.assert_allclose(c2, centers, rtol=1e-12)
    np.testing.assert_allclose(h2, headings, rtol=1e-12)
    assert marker_center_px(np.zeros((0, 4, 2))).shape == (0, 2)
    assert marker_heading_img_rad(np.zeros((0, 4, 2))).shape == (0,)


def test_upright_marker_points_up_the_image() -> None:
    """TL, TR on top in the image: the up axis is -v, i.e. heading -90°."""
    corners = np.array([[10.0, 10.0], [50.0, 10.0], [50.0, 50.0], [10.0, 50.0]])
    assert np.isclose(marker_heading_img_rad(corners), -np.pi / 2)
    np.testing.assert_allclose(marker_center_px(corners), [30.0, 30.0])
    # relabelling the corners one step turns the marker by 90°: its top edge is now the right side
    assert np.isclose(marker_heading_img_rad(np.roll(corners, -1, axis=0)), 0.0)
    assert np.isclose(abs(marker_heading_img_rad(np.roll(corners, 1, axis=0))), np.pi)


def test_degenerate_quadrilateral_gives_nan_centre() -> None:
    collinear = np.array([[0.0, 0.0], [1.0, 0.0], [2.0, 0.0], [3.0, 0.0]])
    assert np.all(np.isnan(marker_center_px(collinear)))


def test_touches_border() -> None:
    inside = np.array([[10.0, 10.0], [50.0, 10.0], [50.0, 50.0], [10.0, 50.0]])
    assert not touches_border(inside, 100, 100, 2.0)
    assert touches_border(inside - [9.0, 0.0], 100, 100, 2.0)  # u = 1.0 < -0.5 + 2
    assert not touches_border(inside - [8.4, 0.0], 100, 100, 2.0)  # u = 1.6 >= 1.5
    low = inside + np.array([0.0, 48.0])  # v reaches 98
    assert touches_border(low, 100, 100, 2.0)  # 98 > 99.5 - 2
    assert not touches_border(low, 100, 100, 0.0)
    nan = inside.copy()
    nan[2, 0] = np.nan
    assert touches_border(nan, 100, 100, 0.0)
    batch = np.stack([inside, inside - [9.0, 0.0]])
    np.testing.assert_array_equal(touches_border(batch, 100, 100, 2.0), [False, True])


@pytest.mark.parametrize(
    "bad",
    [np.zeros((4,)), np.zeros((3, 2)), np.zeros((2, 4, 3))],
)
def test_shape_errors(bad: np.ndarray) -> None:
    with pytest.raises(ConfigError, match=r"corners_px must have shape \(\.\.\., 4, 2\)"):
        marker_center_px(bad)


def test_border_argument_errors() -> None:
    sq = SQUARE + 5
    with pytest.raises(ConfigError, match="image size must be positive"):
        touches_border(sq, 0, 10)
    with pytest.raises(ConfigError, match="margin_px must be >= 0"):
        touches_border(sq, 10, 10, -1.0)


def test_pure_modules_do_not_import_opencv() -> None:
    code = (
        "import sys; import pixelpath.vision, pixelpath.vision.markers, pixelpath.vision.track; "
        "assert 'cv2' not in sys.modules, 'cv2 imported'"
    )
    subprocess.run([sys.executable, "-c", code], check=True)


def test_missing_opencv_is_a_one_line_config_error(monkeypatch: pytest.MonkeyPatch) -> None:
    from pixelpath.vision import _cv

    def no_cv2(name: str) -> object:
        raise ImportError(f"No module named {name!r}")

    monkeypatch.setattr(_cv.importlib, "import_module", no_cv2)
    with pytest.raises(
        ConfigError, match=r'OpenCV is required for this: pip install "pixelpath\[vision\]"'
    ):
        _cv.require_cv2()
    with pytest.raises(ImportError):
        _cv.require_cv2()
