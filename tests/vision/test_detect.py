"""ArUco detection on rendered frames: accuracy against the renderer's ground truth, no false ids."""

from __future__ import annotations

import numpy as np
import pytest

cv2 = pytest.importorskip("cv2")

from pixelpath.errors import ConfigError  # noqa: E402
from pixelpath.geometry.camera import PinholeCamera  # noqa: E402
from pixelpath.sim.render import Renderer  # noqa: E402
from pixelpath.vision.detect import Detections, MarkerDetector  # noqa: E402
from pixelpath.vision.markers import marker_center_px, marker_heading_img_rad  # noqa: E402

POSES_PER_CAMERA = 36
MIN_SIDE_PX = 30.0
SEEDS = {"down": 101, "tilt30": 202, "tilt30_yaw_roll": 303}


@pytest.fixture(scope="module")
def renderer() -> Renderer:
    # defaults: blur 0.6 px, noise sigma 2, JPEG quality 90
    return Renderer(1280, 720)


@pytest.fixture(scope="module")
def detector() -> MarkerDetector:
    return MarkerDetector()


def measure(renderer, detector, camera, rng, synth, *, n=POSES_PER_CAMERA, marker_id=7):
    """Render n frames with one robot (marker side >= 30 px) and compare detections to truth."""
    pos, head, missed = [], [], 0
    while len(pos) + missed < n:
        pose = synth.random_poses(camera, 1, rng)
        frame = renderer.render(camera.world_to_image, pose, [marker_id], rng)
        if not frame.visible[0] or synth.min_side_px(frame.marker_corners_px[0]) < MIN_SIDE_PX:
            continue
        det = detector.detect(frame.image)
        hits = np.flatnonzero(det.ids == marker_id)
        assert set(det.ids.tolist()) <= {marker_id}, f"false identity: {det.ids}"
        if len(hits) != 1:
            missed += 1
            continue
        corners = det.corners_px[hits[0]]
        pos.append(np.linalg.norm(marker_center_px(corners) - frame.marker_center_px[0]))
        head.append(
            synth.angle_diff_deg(marker_heading_img_rad(corners), frame.marker_heading_img_rad[0])
        )
    return synth.Accuracy(np.array(pos), np.array(head), missed)


@pytest.mark.parametrize("camera_name", ["down", "tilt30", "tilt30_yaw_roll"])
def test_accuracy_on_rendered_frames(renderer, detector, synth, camera_name, record_property):
    camera = synth.cameras()[camera_name]
    rng = np.random.default_rng(SEEDS[camera_name])
    acc = measure(renderer, detector, camera, rng, synth)
    print(acc.line(camera_name))
    record_property("accuracy", acc.line(camera_name))
    assert acc.missed == 0
    assert acc.position_px.mean() <= 0.5
    assert acc.heading_deg.mean() <= 1.0
    # and no single marker is far off (measured worst cases are ~0.15 px and ~0.4°)
    assert acc.position_px.max() <= 0.5
    assert acc.heading_deg.max() <= 1.5


def test_refinement_matters(renderer, synth):
    """Without sub-pixel refinement the tracked point is several times worse (so SUBPIX is on)."""
    camera = synth.cameras()["down"]
    sub = measure(renderer, MarkerDetector(), camera, np.random.default_rng(3), synth, n=12)
    raw = measure(
        renderer, MarkerDetector(refine="none"), camera, np.random.default_rng(3), synth, n=12
    )
    assert raw.position_px.mean() > 2 * sub.position_px.mean()


def test_several_robots_and_ids(renderer, detector, synth):
    camera = synth.cameras()["tilt30"]
    poses = np.array([[-0.8, 0.2, 0.0], [0.0, 0.4, 1.0], [0.7, 0.1, -2.0], [0.2, 1.0, 3.0]])
    ids = [3, 11, 25, 49]
    frame = renderer.render(camera.world_to_image, poses, ids, np.random.default_rng(1))
    assert frame.visible.all()
    det = detector.detect(frame.image)
    assert sorted(det.ids.tolist()) == ids
    for k, marker_id in enumerate(ids):
        (hit,) = np.flatnonzero(det.ids == marker_id)
        err = np.abs(det.corners_px[hit] - frame.marker_corners_px[k])
        assert err.max() < 1.0  # corner order TL, TR, BR, BL matches OpenCV's


def test_no_false_identities_on_textures(detector):
    """50 frames without markers: floors, tiles, obstacles, blocky and smooth random textures."""
    rng = np.random.default_rng(11)
    found: list[int] = []
    for k in range(50):
        kind = k % 3
        if kind == 0:
            r = Renderer(1280, 720, floor_texture_seed=k, obstacles=[rng.uniform(-1, 1, (5, 2))])
            cam = PinholeCamera(
                1280,
                720,
                focal_px=rng.uniform(700, 1300),
                height_m=rng.uniform(1.5, 3.0),
                tilt_deg=rng.uniform(0, 40),
                yaw_deg=rng.uniform(0, 360),
            )
            image = r.render(cam.world_to_image, np.zeros((0, 3)), [], rng).image
        elif kind == 1:  # random black/white blocks, warped and blurred: many square contours
            cell = int(rng.integers(8, 80))
            blocks = (rng.random((720 // cell + 2, 1280 // cell + 2)) > 0.5) * 200 + 25
            image = np.kron(blocks, np.ones((cell, cell)))[:720, :1280].astype(np.uint8)
            m = np.eye(3)
            m[:2] += rng.normal(0, 0.05, (2, 3))
            m[2, :2] = rng.normal(0, 1e-4, 2)
            image = cv2.warpPerspective(image, m, (1280, 720), borderMode=cv2.BORDER_REFLECT)
            image = cv2.GaussianBlur(image, (0, 0), 0.8)
        else:  # smooth noise at a random scale
            noise = rng.normal(128, 60, (720, 1280)).astype(np.float32)
            noise = cv2.GaussianBlur(noise, (0, 0), rng.uniform(1, 30))
            image = cv2.normalize(noise, None, 0, 255, cv2.NORM_MINMAX).astype(np.uint8)
        found.extend(detector.detect(image).ids.tolist())
    assert found == []


def test_bgr_and_gray_give_the_same_detections(renderer, detector, synth):
    camera = synth.cameras()["down"]
    frame = renderer.render(camera.world_to_image, [[0.1, 0.2, 0.3]], [5], np.random.default_rng(2))
    gray = detector.detect(frame.image)
    bgr = detector.detect(cv2.cvtColor(frame.image, cv2.COLOR_GRAY2BGR))
    np.testing.assert_array_equal(gray.ids, bgr.ids)
    np.testing.assert_allclose(gray.corners_px, bgr.corners_px)
    assert gray.corners_px.dtype == np.float64
    assert gray.corners_px.shape == (1, 4, 2)
    assert not gray.corners_px.flags.writeable


def test_empty_image_gives_empty_detections(detector):
    det = detector.detect(np.full((120, 160), 128, np.uint8))
    assert len(det) == 0
    assert det.ids.shape == (0,)
    assert det.corners_px.shape == (0, 4, 2)


def test_detector_argument_errors() -> None:
    with pytest.raises(
        ConfigError, match=r"dictionary must be one of .*DICT_4X4_50.*got 'DICT_9X9'"
    ):
        MarkerDetector("DICT_9X9")
    with pytest.raises(ConfigError, match="refine must be one of none, subpix"):
        MarkerDetector(refine="best")  # type: ignore[arg-type]
    with pytest.raises(ConfigError, match="subpix_window_px must be an integer >= 1"):
        MarkerDetector(subpix_window_px=0)
    det = MarkerDetector()
    with pytest.raises(ConfigError, match="image must be uint8"):
        det.detect(np.zeros((10, 10), np.float32))
    with pytest.raises(ConfigError, match="image must have shape"):
        det.detect(np.zeros((10, 10, 4), np.uint8))


def test_detections_validate_shapes() -> None:
    with pytest.raises(ConfigError, match=r"corners_px must have shape \(2, 4, 2\)"):
        Detections(np.array([1, 2]), np.zeros((1, 4, 2)))
