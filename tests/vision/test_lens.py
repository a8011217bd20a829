"""Lens model and ChArUco lens calibration on rendered views through a known distorted camera."""

from __future__ import annotations

import json

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from pixelpath.errors import CalibrationError, ConfigError
from pixelpath.vision.lens import BoardSpec, LensModel, lens_from_dict, lens_to_dict

W, H = 1280, 720
WIDE = LensModel.from_parameters(
    fx_px=900.0,
    fy_px=905.0,
    cx_px=645.0,
    cy_px=355.0,
    image_size_px=(W, H),
    k1=-0.28,
    k2=0.09,
    p1=0.0008,
    p2=-0.0005,
    k3=-0.01,
)


def test_lens_model_validates_and_is_read_only() -> None:
    assert WIDE.camera_matrix.flags.writeable is False
    with pytest.raises(ConfigError, match="camera_matrix"):
        LensModel(np.eye(2), np.zeros(5), (W, H))
    with pytest.raises(ConfigError, match="dist_coeffs"):
        LensModel(np.eye(3), np.zeros(4), (W, H))
    with pytest.raises(ConfigError, match="image_size_px"):
        LensModel(np.eye(3), np.zeros(5), (0, H))


def test_distort_matches_opencv() -> None:
    cv2 = pytest.importorskip("cv2")
    rng = np.random.default_rng(0)
    pts = rng.uniform([0, 0], [W, H], (200, 2))
    k = WIDE.camera_matrix
    norm = (pts - k[:2, 2]) / np.diag(k)[:2]
    obj = np.column_stack([norm, np.ones(len(pts))])
    expected, _ = cv2.projectPoints(obj, np.zeros(3), np.zeros(3), k, WIDE.dist_coeffs)
    np.testing.assert_allclose(WIDE.distort_points(pts), expected.reshape(-1, 2), atol=1e-9)


@settings(max_examples=30, deadline=None)
@given(
    u=st.floats(0, W - 1),
    v=st.floats(0, H - 1),
)
def test_undistort_inverts_distort(u: float, v: float) -> None:
    pytest.importorskip("cv2")
    observed = np.array([u, v])
    ideal = WIDE.undistort_points(observed)
    np.testing.assert_allclose(WIDE.distort_points(ideal), observed, atol=1e-6)


def test_undistort_keeps_shape_and_nan() -> None:
    pytest.importorskip("cv2")
    pts = np.full((3, 4, 2), 100.0)
    pts[1, 2] = np.nan
    out = WIDE.undistort_points(pts)
    assert out.shape == (3, 4, 2)
    assert np.isnan(out[1, 2]).all() and np.isfinite(out[0]).all()
    no_lens = LensModel(WIDE.camera_matrix, np.zeros(5), (W, H))
    np.testing.assert_array_equal(no_lens.undistort_points(pts[0]), pts[0])


def test_lens_dict_round_trip_and_strict_errors() -> None:
    doc = json.loads(json.dumps(lens_to_dict(WIDE)))
    back = lens_from_dict(doc)
    np.testing.assert_array_equal(back.camera_matrix, WIDE.camera_matrix)
    np.testing.assert_array_equal(back.dist_coeffs, WIDE.dist_coeffs)
    assert back.image_size_px == (W, H)
    bad = dict(doc, distortion=dict(doc["distortion"], k1="x"))
    with pytest.raises(ConfigError, match=r"lens\.distortion\.k1: must be a finite number"):
        lens_from_dict(bad)
    with pytest.raises(ConfigError, match=r"lens: unknown key\(s\) extra"):
        lens_from_dict(dict(doc, extra=1))
    with pytest.raises(ConfigError, match=r"lens: missing key\(s\) views"):
        lens_from_dict({k: v for k, v in doc.items() if k != "views"})
    with pytest.raises(ConfigError, match=r"lens\.image_size_px"):
        lens_from_dict(dict(doc, image_size_px=[W]))
    with pytest.raises(ConfigError, match=r"lens\.camera_matrix"):
        lens_from_dict(dict(doc, camera_matrix=[[1, 0, 0], [0, 1, 0]]))
    for err in (ConfigError,):
        with pytest.raises(err) as info:
            lens_from_dict(dict(doc, rms_px=-1.0))
        assert "\n" not in str(info.value)


def test_board_spec_parse() -> None:
    b = BoardSpec.parse("charuco:9x6:0.06:0.045")
    assert (b.cols, b.rows, b.square_m, b.marker_m) == (9, 6, 0.06, 0.045)
    for bad in ("charuco:9x6:0.06", "chess:9x6:0.06:0.04", "charuco:9by6:0.06:0.04"):
        with pytest.raises(ConfigError, match="--board must be charuco:COLSxROWS"):
            BoardSpec.parse(bad)
    with pytest.raises(ConfigError, match="marker_m"):
        BoardSpec.parse("charuco:9x6:0.06:0.07")


# --------------------------------------------------------------------------- calibration
cv2 = pytest.importorskip("cv2")

from pixelpath.sim.render import Renderer  # noqa: E402
from pixelpath.vision.lens import CharucoView, calibrate_lens, detect_charuco  # noqa: E402

BOARD = BoardSpec(9, 6, 0.06, 0.045)
CENTRE = np.array([0.27, -0.18, 0.0])  # the board's centre on the floor (see render_board)


def look_at(k: np.ndarray, eye: np.ndarray, target: np.ndarray, up: np.ndarray) -> np.ndarray:
    """3x4 projection of a camera at ``eye`` looking at ``target``, image up along ``up``."""
    z = (target - eye) / np.linalg.norm(target - eye)
    x = np.cross(z, up)
    x /= np.linalg.norm(x)
    y = np.cross(z, x)
    r = np.stack([x, y, z])
    return k @ np.column_stack([r, -r @ eye])


def board_views(
    n: int, seed: int, *, tilt_deg: tuple[float, float] = (10.0, 45.0), aim_m: float = 0.15
) -> list[tuple[np.ndarray, np.ndarray, np.ndarray]]:
    """Rendered (image, true corners, visible) views of BOARD through the WIDE lens."""
    rng = np.random.default_rng(seed)
    renderer = Renderer(W, H, lens=WIDE, jpeg_quality=100)
    out = []
    for _ in range(n):
        tilt = np.deg2rad(rng.uniform(*tilt_deg))
        az = rng.uniform(0, 2 * np.pi)
        dist = rng.uniform(0.55, 0.8)
        eye = CENTRE + dist * np.array(
            [np.sin(tilt) * np.cos(az), np.sin(tilt) * np.sin(az), np.cos(tilt)]
        )
        target = CENTRE + np.array([rng.uniform(-aim_m, aim_m), rng.uniform(-aim_m, aim_m), 0])
        roll = rng.uniform(0, 2 * np.pi)
        p = look_at(WIDE.camera_matrix, eye, target, np.array([np.cos(roll), np.sin(roll), 0.3]))
        out.append(renderer.render_board(p, BOARD, rng))
    return out


@pytest.fixture(scope="module")
def views() -> list[CharucoView]:
    return [
        detect_charuco(img, BOARD, name=f"view{i}")
        for i, (img, _, _) in enumerate(board_views(18, seed=1))
    ]


def test_rendered_board_corners_are_where_the_detector_finds_them() -> None:
    ((img, truth, visible),) = board_views(1, seed=5)
    v = detect_charuco(img, BOARD)
    assert len(v.ids) >= 20
    assert visible[v.ids].all()
    err = np.linalg.norm(v.corners_px - truth[v.ids], axis=1)
    assert err.mean() < 0.1 and err.max() < 0.3


def test_calibration_recovers_the_distorted_camera(views: list[CharucoView]) -> None:
    cal = calibrate_lens(views, BOARD, (W, H))
    k = cal.lens.camera_matrix
    truth = WIDE.camera_matrix
    for i, j in ((0, 0), (1, 1), (0, 2), (1, 2)):
        assert abs(k[i, j] - truth[i, j]) <= 0.01 * truth[i, j], (i, j, k[i, j])
    assert cal.lens.rms_px is not None and cal.lens.rms_px <= 0.3
    assert cal.coverage == 1.0 and cal.lens.views == len(cal.used_views)
    # the recovered model undistorts like the true one inside the image's inner 80 % (the far
    # corners are extrapolated: no board corner was seen there)
    rng = np.random.default_rng(3)
    pts = rng.uniform([0.1 * W, 0.1 * H], [0.9 * W, 0.9 * H], (300, 2))
    np.testing.assert_allclose(cal.lens.undistort_points(pts), WIDE.undistort_points(pts), atol=0.5)


def test_refuses_too_few_views(views: list[CharucoView]) -> None:
    with pytest.raises(CalibrationError, match=r"5 usable view\(s\).*add 3 more view"):
        calibrate_lens(views[:5], BOARD, (W, H))


def test_refuses_poor_coverage(views: list[CharucoView]) -> None:
    # keep only the corners in the left half of the image
    left = []
    for v in views:
        keep = v.corners_px[:, 0] < W / 3 - 1
        left.append(CharucoView(v.name, v.ids[keep], v.corners_px[keep]))
    with pytest.raises(CalibrationError, match=r"cover 3 of 9 image regions.*top-centre"):
        calibrate_lens(left, BOARD, (W, H), min_corners_per_view=1, min_views=1)


def test_refuses_views_without_tilt() -> None:
    flat = [
        detect_charuco(img, BOARD, name=str(i))
        for i, (img, _, _) in enumerate(board_views(10, seed=2, tilt_deg=(0.0, 4.0), aim_m=0.02))
    ]
    with pytest.raises(CalibrationError, match="tilted"):
        calibrate_lens(flat, BOARD, (W, H), min_coverage=0.0)
