"""The synthetic overhead renderer: geometry of the ground truth, determinism, drawing, speed."""

from __future__ import annotations

import time

import numpy as np
import pytest

from pixelpath.geometry.camera import PinholeCamera
from pixelpath.sim.render import plane_to_image, project_points

W, H = 1280, 720
DOWN = PinholeCamera(W, H, focal_px=1000.0, height_m=2.5)
TILTED = PinholeCamera(W, H, focal_px=1000.0, height_m=2.2, tilt_deg=30.0, yaw_deg=25.0)


def test_plane_to_image_matches_the_projection() -> None:
    rng = np.random.default_rng(0)
    p = TILTED.world_to_image
    for h in (0.0, 0.05, 0.3):
        xy = rng.uniform(-1, 1, (10, 2))
        m = plane_to_image(p, h)
        q = np.column_stack([xy, np.ones(10)]) @ m.T
        expected = project_points(p, np.column_stack([xy, np.full(10, h)]))
        np.testing.assert_allclose(q[:, :2] / q[:, 2:], expected, rtol=1e-12)
        np.testing.assert_allclose(m, TILTED.plane_to_image(h).matrix)


cv2 = pytest.importorskip("cv2")

from pixelpath.errors import ConfigError  # noqa: E402
from pixelpath.sim.render import Landmark, Renderer  # noqa: E402
from pixelpath.vision.detect import MarkerDetector  # noqa: E402
from pixelpath.vision.markers import marker_center_px, marker_heading_img_rad  # noqa: E402


@pytest.fixture(scope="module")
def renderer() -> Renderer:
    return Renderer(W, H)


def test_ground_truth_geometry(renderer: Renderer) -> None:
    poses = np.array([[0.2, -0.1, 0.7], [-0.6, 0.4, -2.5], [0.8, 0.5, 3.0]])
    f = renderer.render(TILTED.world_to_image, poses, [1, 2, 3], np.random.default_rng(0))
    z = renderer.config.marker_height_m
    np.testing.assert_allclose(
        f.marker_center_px, TILTED.project(np.column_stack([poses[:, :2], np.full(3, z)]))
    )
    # the centre is the diagonal intersection of the corners, and the heading is the corners'
    np.testing.assert_allclose(marker_center_px(f.marker_corners_px), f.marker_center_px, atol=1e-9)
    np.testing.assert_allclose(
        marker_heading_img_rad(f.marker_corners_px), f.marker_heading_img_rad, atol=1e-9
    )
    # the corner TL sits front-left of the centre: forward is (cos, sin), left is (-sin, cos)
    s = renderer.config.marker_size_m / 2
    x, y, th = poses[0]
    tl = (
        np.array([x, y])
        + s * np.array([np.cos(th), np.sin(th)])
        + s * np.array([-np.sin(th), np.cos(th)])
    )
    np.testing.assert_allclose(f.marker_corners_px[0, 0], TILTED.project(np.array([*tl, z])))
    np.testing.assert_allclose(f.marker_plane_to_image, plane_to_image(TILTED.world_to_image, z))
    assert f.visible.all()
    assert f.image.shape == (H, W)
    assert f.image.dtype == np.uint8
    assert not f.image.flags.writeable


def test_heading_on_a_straight_down_camera(renderer: Renderer) -> None:
    """Ground +y is image up for this camera: a robot heading 90° points to -v (atan2 = -90°)."""
    f = renderer.render(DOWN.world_to_image, [[0.0, 0.0, np.pi / 2]], [4], np.random.default_rng(0))
    assert f.marker_heading_img_rad[0] == pytest.approx(-np.pi / 2)
    det = MarkerDetector().detect(f.image)
    assert det.ids.tolist() == [4]
    assert marker_heading_img_rad(det.corners_px[0]) == pytest.approx(-np.pi / 2, abs=0.01)


def test_deterministic_for_a_given_rng(renderer: Renderer) -> None:
    poses = [[0.1, 0.2, 0.3]]
    a = renderer.render(DOWN.world_to_image, poses, [1], np.random.default_rng(7)).image
    b = renderer.render(DOWN.world_to_image, poses, [1], np.random.default_rng(7)).image
    c = renderer.render(DOWN.world_to_image, poses, [1], np.random.default_rng(8)).image
    np.testing.assert_array_equal(a, b)
    assert np.abs(a.astype(int) - c).mean() > 0.5  # sensor noise differs
    clean = Renderer(W, H, noise_sigma=0.0, jpeg_quality=100)
    d = clean.render(DOWN.world_to_image, poses, [1], np.random.default_rng(1)).image
    e = clean.render(DOWN.world_to_image, poses, [1], np.random.default_rng(2)).image
    np.testing.assert_array_equal(d, e)  # nothing random left


def test_noise_level(renderer: Renderer) -> None:
    clean = Renderer(W, H, noise_sigma=0.0, jpeg_quality=100)
    noisy = Renderer(W, H, noise_sigma=2.0, jpeg_quality=100)
    a = clean.render(DOWN.world_to_image, [], [], np.random.default_rng(0)).image.astype(float)
    b = noisy.render(DOWN.world_to_image, [], [], np.random.default_rng(0)).image.astype(float)
    assert np.std(b - a) == pytest.approx(2.0, rel=0.1)


def test_visibility(renderer: Renderer) -> None:
    poses = np.array(
        [[0.0, 0.0, 0.0], [5.0, 0.0, 0.0], [1.6, 0.0, 0.0]]
    )  # centre, far off, on the edge
    f = renderer.render(DOWN.world_to_image, poses, [1, 2, 3], np.random.default_rng(0))
    assert f.visible.tolist() == [True, False, False]
    assert (f.marker_corners_px[2, :, 0] > W - 0.5).any()


def test_obstacles_are_darker_floor() -> None:
    square = np.array([[0.2, 0.2], [0.7, 0.2], [0.7, 0.6], [0.2, 0.6]])
    plain = Renderer(W, H, noise_sigma=0.0, jpeg_quality=100)
    with_obstacle = Renderer(W, H, noise_sigma=0.0, jpeg_quality=100, obstacles=[square])
    a = plain.render(DOWN.world_to_image, [], [], np.random.default_rng(0)).image.astype(float)
    b = with_obstacle.render(DOWN.world_to_image, [], [], np.random.default_rng(0)).image.astype(
        float
    )
    inside = DOWN.project(np.array([[0.45, 0.4, 0.0]]))[0].round().astype(int)
    outside = DOWN.project(np.array([[-0.45, -0.4, 0.0]]))[0].round().astype(int)
    u, v = inside
    assert b[v - 5 : v + 5, u - 5 : u + 5].mean() < 0.6 * a[v - 5 : v + 5, u - 5 : u + 5].mean()
    u, v = outside
    np.testing.assert_array_equal(b[v - 5 : v + 5, u - 5 : u + 5], a[v - 5 : v + 5, u - 5 : u + 5])


def test_obstacle_reaching_behind_the_camera_is_clipped() -> None:
    """A polygon partly behind a steep camera still draws (near-plane clipping), no exception."""
    cam = PinholeCamera(W, H, focal_px=800.0, height_m=1.0, tilt_deg=70.0)
    big = np.array([[-3.0, -10.0], [3.0, -10.0], [3.0, 10.0], [-3.0, 10.0]])
    r = Renderer(W, H, obstacles=[big], noise_sigma=0.0, jpeg_quality=100)
    img = r.render(cam.world_to_image, [], [], np.random.default_rng(0)).image
    assert img.shape == (H, W)
    # the horizon is in view at 70° tilt with this field of view: the sky is flat grey (90)
    assert np.all(img[:5] == 90)


def test_landmarks_are_detected_where_the_truth_says() -> None:
    landmarks = [Landmark(40, np.array([-0.8, 0.3]), 0.12, 0.5), (41, [0.9, -0.2], 0.1, -1.0)]
    r = Renderer(W, H, landmarks=landmarks)
    f = r.render(TILTED.world_to_image, [], [], np.random.default_rng(0))
    assert f.landmark_ids.tolist() == [40, 41]
    assert f.landmark_visible.all()
    det = MarkerDetector().detect(f.image)
    assert sorted(det.ids.tolist()) == [40, 41]
    for k, marker_id in enumerate(f.landmark_ids):
        (hit,) = np.flatnonzero(det.ids == marker_id)
        assert np.abs(det.corners_px[hit] - f.landmark_corners_px[k]).max() < 0.6


def test_moving_camera_changes_the_floor(renderer: Renderer) -> None:
    a = renderer.render(DOWN.world_to_image, [], [], np.random.default_rng(0)).image
    p = DOWN.world_to_image.copy()
    p[0] += 37.0 * p[2]  # shift the image 37 px to the right
    b = renderer.render(p, [], [], np.random.default_rng(0)).image
    diff = np.abs(b[:, 37:].astype(int) - a[:, :-37]).mean()
    assert diff < 2.5  # the same floor, moved (noise and JPEG differ)
    assert np.abs(b.astype(int) - a).mean() > diff


@pytest.mark.parametrize("moving", [False, True])
def test_fast_enough_for_30_hz(renderer: Renderer, moving: bool) -> None:
    """Well under 33 ms a frame at 1280x720 with one robot (measured 8-12 ms).

    CPU time of this process, not wall time, so that other jobs on a shared machine cannot make the
    test fail; the renderer is essentially single-threaded, so the two agree on an idle machine.
    """
    rng = np.random.default_rng(0)
    p = TILTED.world_to_image.copy()
    renderer.render(p, [[0.0, 0.0, 0.0]], [1], rng)
    times = []
    for k in range(15):
        if moving:
            p = TILTED.world_to_image.copy()
            p[0, 3] += k
        t0 = time.process_time()
        renderer.render(p, [[0.01 * k, 0.0, 0.1 * k]], [1], rng)
        times.append(time.process_time() - t0)
    assert np.median(times) < 0.030


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"jpeg_quality": 0}, r"renderer.jpeg_quality must be an integer in \[1, 100\], got 0"),
        ({"body_radius_m": 0.05}, "renderer.body_radius_m .* is too small for a 0.08 m marker"),
        ({"obstacles": [np.zeros((2, 2))]}, r"renderer.obstacles\[0\] must be a \(K, 2\) array"),
        ({"marker_dictionary": "DICT_X"}, "dictionary must be one of"),
        ({"landmarks": [(99, [0, 0], 0.1)]}, r"landmark marker id must be in \[0, 50\)"),
        ({"landmarks": [(1, [0, 0])]}, "landmark must be .* got 2 items"),
        ({"exposure": 0.0}, "renderer.exposure must be > 0"),
        ({"tile_m": 0.3}, "must be a multiple of renderer.tile_m"),
    ],
)
def test_config_errors(kwargs: dict[str, object], message: str) -> None:
    with pytest.raises(ConfigError, match=message):
        Renderer(W, H, **kwargs)  # type: ignore[arg-type]


def test_render_argument_errors(renderer: Renderer) -> None:
    rng = np.random.default_rng(0)
    with pytest.raises(ConfigError, match=r"world_to_image must have shape \(3, 4\)"):
        renderer.render(np.eye(3), [], [], rng)
    with pytest.raises(ConfigError, match="marker_ids must have one id per pose: got 1 ids for 2"):
        renderer.render(DOWN.world_to_image, np.zeros((2, 3)), [1], rng)
    with pytest.raises(
        ConfigError, match=r"robot marker id must be in \[0, 50\) for DICT_5X5_50, got 50"
    ):
        renderer.render(DOWN.world_to_image, np.zeros((1, 3)), [50], rng)


def test_lens_distortion_moves_markers_where_the_lens_model_says() -> None:
    from pixelpath.vision.lens import LensModel

    # DOWN's intrinsics: focal 1000 px, principal point at the image centre
    lens = LensModel.from_parameters(
        fx_px=1000.0,
        fy_px=1000.0,
        cx_px=639.5,
        cy_px=359.5,
        image_size_px=(W, H),
        k1=-0.25,
        k2=0.06,
    )
    ideal = Renderer(W, H, noise_sigma=0.0, jpeg_quality=100)
    bent = Renderer(W, H, noise_sigma=0.0, jpeg_quality=100, lens=lens)
    poses = np.array([[0.9, 0.5, 0.3], [-0.8, -0.3, 2.0], [0.0, 0.0, -1.0]])
    p = DOWN.world_to_image
    f0 = ideal.render(p, poses, [1, 2, 3], np.random.default_rng(0))
    f1 = bent.render(p, poses, [1, 2, 3], np.random.default_rng(0))
    np.testing.assert_allclose(f1.marker_corners_px, lens.distort_points(f0.marker_corners_px))
    np.testing.assert_allclose(f1.marker_center_px, lens.distort_points(f0.marker_center_px))
    moved = np.linalg.norm(f1.marker_center_px - f0.marker_center_px, axis=1)
    assert moved.max() > 10.0  # a wide-angle lens moves the off-centre markers by many pixels
    det = MarkerDetector().detect(f1.image)
    order = np.argsort(det.ids)
    assert det.ids[order].tolist() == [1, 2, 3]
    err = np.linalg.norm(det.corners_px[order] - f1.marker_corners_px, axis=-1)
    assert err.max() < 0.5, err
    # the heading through the lens is the direction of the distorted corners' up axis
    np.testing.assert_allclose(
        marker_heading_img_rad(f1.marker_corners_px), f1.marker_heading_img_rad, atol=0.02
    )
    with pytest.raises(ConfigError, match=r"lens\.image_size_px"):
        Renderer(640, 480, lens=lens)
