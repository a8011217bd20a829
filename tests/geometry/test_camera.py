"""PinholeCamera: frame conventions, projection consistency, horizon check, validation."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from pixelpath.errors import ConfigError
from pixelpath.geometry import PinholeCamera, image_corners_px, sees_ground_everywhere


@st.composite
def cameras(draw: st.DrawFn, max_tilt: float = 45.0) -> PinholeCamera:
    width = draw(st.sampled_from([640, 1280, 1920]))
    height = draw(st.sampled_from([480, 720, 1080]))
    # focal length from 0.9 to 2 times the longer side: half-diagonal field of view <= ~40 deg, so
    # that a tilt of 45 deg still sees only ground (a wider lens at that tilt sees the horizon)
    return PinholeCamera(
        width_px=width,
        height_px=height,
        focal_px=draw(st.floats(0.9, 2.0)) * max(width, height),
        height_m=draw(st.floats(1.5, 6.0)),
        tilt_deg=draw(st.floats(0.0, max_tilt)),
        yaw_deg=draw(st.floats(-180.0, 180.0)),
        roll_deg=draw(st.floats(-30.0, 30.0)),
    )


def test_straight_down_conventions() -> None:
    cam = PinholeCamera(1280, 720, 1000.0, 2.5)
    g = cam.ground_to_image
    np.testing.assert_allclose(cam.principal, [639.5, 359.5])
    np.testing.assert_allclose(g.apply([0.0, 0.0]), cam.principal, atol=1e-12)
    px_per_m = 1000.0 / 2.5
    # ground +x -> image right, ground +y -> image up (v decreases), scale f / h
    np.testing.assert_allclose(
        g.apply([1.0, 0.0]), cam.principal + np.array([px_per_m, 0.0]), atol=1e-9
    )
    np.testing.assert_allclose(
        g.apply([0.0, 1.0]), cam.principal + np.array([0.0, -px_per_m]), atol=1e-9
    )
    # an explicit principal point is honoured
    cam2 = PinholeCamera(1280, 720, 1000.0, 2.5, principal_px=(600.0, 300.0))
    np.testing.assert_allclose(cam2.ground_to_image.apply([0.0, 0.0]), [600.0, 300.0], atol=1e-12)


def test_yaw_turns_the_ground_frame_counter_clockwise_on_the_floor() -> None:
    """With yaw 90°, the camera's right is ground +y: ground +y maps to image right."""
    cam = PinholeCamera(1280, 720, 1000.0, 2.0, yaw_deg=90.0)
    u, v = cam.ground_to_image.apply([0.0, 1.0]) - cam.principal
    assert u == pytest.approx(500.0) and v == pytest.approx(0.0, abs=1e-9)


def test_roll_rotates_the_image_about_the_principal_point() -> None:
    base = PinholeCamera(1280, 720, 1000.0, 2.0)
    rolled = PinholeCamera(1280, 720, 1000.0, 2.0, roll_deg=30.0)
    ground = np.array([[0.3, 0.1], [-0.2, 0.4], [0.0, 0.0]])
    a = base.ground_to_image.apply(ground) - base.principal
    b = rolled.ground_to_image.apply(ground) - rolled.principal
    np.testing.assert_allclose(np.linalg.norm(a, axis=1), np.linalg.norm(b, axis=1), atol=1e-9)
    ang = np.arctan2(b[:2, 1], b[:2, 0]) - np.arctan2(a[:2, 1], a[:2, 0])
    ang = (ang + np.pi) % (2 * np.pi) - np.pi
    np.testing.assert_allclose(np.abs(ang), math.radians(30.0), atol=1e-12)
    assert np.isclose(ang[0], ang[1])


@pytest.mark.parametrize("tilt", [10.0, 30.0, 45.0])
def test_tilt_top_of_image_sees_farther(tilt: float) -> None:
    cam = PinholeCamera(1280, 720, 1000.0, 3.0, tilt_deg=tilt)
    h = cam.ground_to_image.inverse
    # the optical axis still meets the floor at the origin
    np.testing.assert_allclose(h.apply(cam.principal), [0.0, 0.0], atol=1e-9)
    top, mid, bottom = h.apply([[639.5, 0.0], [639.5, 359.5], [639.5, 719.0]])
    foot = cam.center_m[:2]
    d = [np.linalg.norm(p - foot) for p in (top, mid, bottom)]
    assert d[0] > d[1] > d[2]
    assert top[1] > mid[1] > bottom[1]  # farther along +y
    # the ground footprint is wider at the top (perspective)
    tl, tr, br, bl = h.apply(image_corners_px(1280, 720))
    assert np.linalg.norm(tr - tl) > np.linalg.norm(br - bl) * (
        1 + 0.2 * math.sin(math.radians(tilt))
    )
    # the camera's centre is at height_m above the floor, behind the origin
    np.testing.assert_allclose(cam.center_m, [0.0, -3.0 * math.tan(math.radians(tilt)), 3.0])


@settings(max_examples=40, deadline=None)
@given(cameras(), arrays(np.float64, (6, 2), elements=st.floats(-1.0, 1.0)), st.floats(0.0, 1.0))
def test_project_matches_plane_homographies(cam: PinholeCamera, xy: np.ndarray, z: float) -> None:
    ground = np.concatenate([xy, np.zeros((6, 1))], axis=1)
    np.testing.assert_allclose(cam.project(ground), cam.ground_to_image.apply(xy), atol=1e-8)
    lifted = np.concatenate([xy, np.full((6, 1), z)], axis=1)
    np.testing.assert_allclose(cam.project(lifted), cam.plane_to_image(z).apply(xy), atol=1e-8)
    # the rotation is orthonormal and right-handed, the optical centre projects nowhere (depth 0)
    r = cam.camera_to_world_rotation()
    np.testing.assert_allclose(r.T @ r, np.eye(3), atol=1e-12)
    assert np.linalg.det(r) == pytest.approx(1.0)
    q = cam.world_to_image @ np.append(cam.center_m, 1.0)
    np.testing.assert_allclose(q, 0.0, atol=1e-9 * np.abs(cam.world_to_image).max())


@settings(max_examples=40, deadline=None)
@given(cameras())
def test_cameras_up_to_45_degrees_see_the_ground(cam: PinholeCamera) -> None:
    assert cam.sees_ground_everywhere()
    assert sees_ground_everywhere(cam.ground_to_image, cam.width_px, cam.height_px)


def test_horizon_in_the_image_is_detected() -> None:
    # 1280x720, f = 1000: the top edge is 360 px above the centre, so the top rays reach the
    # horizon at tilt = atan(1000 / 360) = 70.2 degrees
    limit = math.degrees(math.atan2(1000.0, 360.0))
    below = PinholeCamera(1280, 720, 1000.0, 3.0, tilt_deg=limit - 0.5)
    above = PinholeCamera(1280, 720, 1000.0, 3.0, tilt_deg=limit + 0.5)
    assert below.sees_ground_everywhere()
    assert not above.sees_ground_everywhere()
    assert not sees_ground_everywhere(above.ground_to_image, 1280, 720)
    tilted80 = PinholeCamera(1280, 720, 1000.0, 3.0, tilt_deg=80.0, yaw_deg=25.0, roll_deg=3.0)
    assert not tilted80.sees_ground_everywhere()
    assert not sees_ground_everywhere(tilted80.ground_to_image, 1280, 720)


@pytest.mark.parametrize(
    "kwargs",
    [
        {"width_px": 0},
        {"height_px": -5},
        {"focal_px": 0.0},
        {"focal_px": -10.0},
        {"focal_px": float("nan")},
        {"focal_px": float("inf")},
        {"height_m": 0.0},
        {"height_m": float("nan")},
        {"height_m": float("inf")},
        {"tilt_deg": 89.0},
        {"tilt_deg": -90.0},
        {"tilt_deg": float("nan")},
        {"yaw_deg": float("nan")},
        {"roll_deg": float("inf")},
        {"principal_px": (float("nan"), 10.0)},
        {"principal_px": (1.0, 2.0, 3.0)},
    ],
    ids=lambda kw: "-".join(f"{k}={v}" for k, v in kw.items()),
)
def test_invalid_parameters_are_config_errors(kwargs: dict[str, object]) -> None:
    args: dict[str, object] = {
        "width_px": 1280,
        "height_px": 720,
        "focal_px": 1000.0,
        "height_m": 3.0,
    }
    args.update(kwargs)
    field = next(iter(kwargs))
    with pytest.raises(ConfigError, match="camera"):
        PinholeCamera(**args)  # type: ignore[arg-type]
    if field not in ("width_px", "height_px"):
        with pytest.raises(ConfigError, match=f"camera.{field}"):
            PinholeCamera(**args)  # type: ignore[arg-type]


def test_image_corners() -> None:
    np.testing.assert_array_equal(
        image_corners_px(4, 3), [[-0.5, -0.5], [3.5, -0.5], [3.5, 2.5], [-0.5, 2.5]]
    )


def test_in_image_bounds_margin_and_nan() -> None:
    from pixelpath.geometry import in_image

    pts = np.array([[-0.5, -0.5], [1279.5, 719.5], [-0.6, 10.0], [10.0, 719.6], [np.nan, 5.0]])
    assert in_image(pts, 1280, 720).tolist() == [True, True, False, False, False]
    assert in_image(pts, 1280, 720, margin_px=1.0).tolist() == [False] * 5
    assert in_image([[1.0, 1.0]], 1280, 720, margin_px=1.0).tolist() == [True]
