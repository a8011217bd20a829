"""Stabilisation: register a swaying camera's frames to the reference image through landmarks."""

from __future__ import annotations

import numpy as np
import pytest

cv2 = pytest.importorskip("cv2")

from pixelpath.errors import ConfigError  # noqa: E402
from pixelpath.sim.render import Landmark, Renderer, project_points  # noqa: E402
from pixelpath.vision.detect import Detections, MarkerDetector  # noqa: E402
from pixelpath.vision.markers import marker_center_px  # noqa: E402
from pixelpath.vision.stabilize import Stabilizer, map_headings, map_points  # noqa: E402
from pixelpath.vision.track import MarkerTracker  # noqa: E402

LANDMARK_IDS = [40, 41, 42, 43, 44, 45]
LANDMARK_XY = [(-1.1, -0.45), (1.1, -0.4), (1.1, 0.7), (-1.0, 0.75), (0.35, 0.9), (-0.1, -0.55)]
ROBOT_IDS = [1, 2, 3]


def rotation(rx: float, ry: float, rz: float) -> np.ndarray:
    cx, sx, cy, sy, cz, sz = np.cos(rx), np.sin(rx), np.cos(ry), np.sin(ry), np.cos(rz), np.sin(rz)
    a = np.array([[1, 0, 0], [0, cx, -sx], [0, sx, cx]])
    b = np.array([[cy, 0, sy], [0, 1, 0], [-sy, 0, cy]])
    c = np.array([[cz, -sz, 0], [sz, cz, 0], [0, 0, 1]])
    return a @ b @ c


def swayed(world_to_image: np.ndarray, k_mat: np.ndarray, angles_rad, shift_m) -> np.ndarray:
    """The camera turned about its optical centre by small angles and moved by ``shift_m``."""
    rt = np.linalg.inv(k_mat) @ world_to_image
    r, t = rt[:, :3], rt[:, 3]
    centre = -r.T @ t
    r_k = rotation(*angles_rad) @ r
    c_k = centre + np.asarray(shift_m)
    return k_mat @ np.column_stack([r_k, -r_k @ c_k])


def make_renderer(synth, height_m: float = 0.0) -> Renderer:
    landmarks = [
        Landmark(i, np.array(xy), 0.12, yaw_rad=0.4 * k, height_m=height_m)
        for k, (i, xy) in enumerate(zip(LANDMARK_IDS, LANDMARK_XY, strict=True))
    ]
    return Renderer(synth.width, synth.height, landmarks=landmarks)


def run_sequence(synth, *, landmark_height_m=0.0, sway_deg=3.0, shift_m=0.02, n=20, centres=False):
    """Errors [px] of stabilised robot positions against the reference camera's projection."""
    camera = synth.cameras()["tilt30"]
    p0 = camera.world_to_image
    renderer = make_renderer(synth, landmark_height_m)
    detector = MarkerDetector()
    rng = np.random.default_rng(9)
    ref = renderer.render(p0, np.zeros((0, 3)), [], rng)
    ref_det = detector.detect(ref.image)
    stab = Stabilizer.from_reference_frame(ref_det, LANDMARK_IDS)
    if centres:  # one correspondence per landmark: its centre (the diagonal intersection)
        stab = Stabilizer(stab.landmark_ids, marker_center_px(stab.reference_px))
    tracker = MarkerTracker(
        dict(zip(ROBOT_IDS, "abc", strict=True)),
        image_size_px=(synth.width, synth.height),
        ignore_ids=LANDMARK_IDS,
    )
    errors, raw_errors = [], []
    for k in range(n):
        a = np.deg2rad(sway_deg) * np.sin(np.array([0.9, 1.3, 0.7]) * k + np.array([0.0, 1.0, 2.0]))
        d = shift_m * np.sin(np.array([0.5, 0.8, 1.1]) * k)
        pk = swayed(p0, camera.intrinsics, a, d)
        t = k / 30.0
        poses = np.array(
            [[-0.5, 0.3 + 0.2 * t, 0.5], [0.3 + 0.1 * t, 0.55, 2.0], [0.2, 0.1 - 0.2 * t, -1.0]]
        )
        frame = renderer.render(pk, poses, ROBOT_IDS, rng)
        det = detector.detect(frame.image)
        s = stab.estimate(det)
        assert s is not None
        update = tracker.update(det, t, frame_to_reference=s)
        assert len(update.measurements) == 3
        truth = project_points(p0, np.column_stack([poses[:, :2], np.full(3, 0.05)]))
        for m in update.measurements:
            r = "abc".index(str(m.robot))
            errors.append(np.linalg.norm(m.position_px - truth[r]))
            raw_errors.append(np.linalg.norm(frame.marker_center_px[r] - truth[r]))
    return np.array(errors), np.array(raw_errors)


def test_swaying_camera_maps_robots_into_the_reference_image(synth) -> None:
    errors, raw = run_sequence(synth)
    print(
        f"stabilised: mean {errors.mean():.3f} px max {errors.max():.3f} px; "
        f"unstabilised displacement mean {raw.mean():.1f} px"
    )
    assert raw.mean() > 20.0  # the sway really moves the image
    assert errors.max() < 1.0
    assert errors.mean() < 0.4


def test_landmark_centres_only(synth) -> None:
    errors, _ = run_sequence(synth, centres=True, n=8)
    print(f"centres only: mean {errors.mean():.3f} px max {errors.max():.3f} px")
    assert errors.max() < 1.0


def test_parallax_of_a_translating_camera(synth) -> None:
    """Floor landmarks map the raised marker plane with parallax; landmarks at its height do not."""
    floor, _ = run_sequence(synth, sway_deg=1.0, shift_m=0.25, n=10)
    raised, _ = run_sequence(synth, landmark_height_m=0.05, sway_deg=1.0, shift_m=0.25, n=10)
    print(f"25 cm sway: floor landmarks {floor.mean():.2f} px, raised {raised.mean():.2f} px")
    assert raised.max() < 1.0
    assert floor.mean() > 2 * raised.mean()


def test_fewer_than_four_landmarks_gives_none(synth) -> None:
    camera = synth.cameras()["tilt30"]
    frame = make_renderer(synth).render(camera.world_to_image, [], [], np.random.default_rng(0))
    det = MarkerDetector().detect(frame.image)
    stab = Stabilizer.from_reference_frame(det, LANDMARK_IDS)
    s = stab.estimate(det)
    assert s is not None
    np.testing.assert_allclose(s, np.eye(3), atol=1e-6)
    keep = np.isin(det.ids, LANDMARK_IDS[:3])
    three = Detections(det.ids[keep], det.corners_px[keep])
    assert stab.estimate(three) is None
    assert stab.estimate(Detections.empty()) is None
    # a landmark seen twice is ambiguous and not used
    dup = Detections(
        np.concatenate([three.ids, [LANDMARK_IDS[3]] * 2]),
        np.concatenate([three.corners_px, det.corners_px[det.ids == LANDMARK_IDS[3]][[0, 0]]]),
    )
    assert stab.estimate(dup) is None
    with pytest.raises(ConfigError, match="reference frame shows 3 of the landmarks"):
        Stabilizer.from_reference_frame(three, LANDMARK_IDS)


@pytest.mark.parametrize("method", ["ransac", "magsac", "lstsq"])
def test_recovers_a_known_homography(method: str) -> None:
    rng = np.random.default_rng(1)
    s_true = np.array([[0.98, 0.04, 12.0], [-0.03, 1.01, -8.0], [1e-5, -2e-5, 1.0]])
    ref = rng.uniform(50, 600, size=(5, 1, 2)) + np.array([[0, 0], [30, 0], [30, 30], [0, 30]])
    frame = map_points(np.linalg.inv(s_true), ref)
    stab = Stabilizer(range(5), ref, method=method)  # type: ignore[arg-type]
    s = stab.estimate(Detections(np.arange(5), frame))
    assert s is not None
    probe = np.random.default_rng(3).uniform(0, 700, size=(50, 2))
    np.testing.assert_allclose(map_points(s, probe), map_points(s_true, probe), atol=1e-3)


def test_outlier_corner_is_rejected_by_ransac() -> None:
    rng = np.random.default_rng(2)
    ref = rng.uniform(50, 600, size=(5, 1, 2)) + np.array([[0, 0], [30, 0], [30, 30], [0, 30]])
    frame = ref.copy()
    frame[2, 1] += [25.0, -10.0]  # one wildly wrong corner
    s = Stabilizer(range(5), ref).estimate(Detections(np.arange(5), frame))
    assert s is not None
    np.testing.assert_allclose(map_points(s, ref), ref, atol=1e-3)
    s_ls = Stabilizer(range(5), ref, method="lstsq").estimate(Detections(np.arange(5), frame))
    assert s_ls is not None
    assert np.abs(s_ls - np.eye(3)).max() > 1e-3


def test_map_points_and_headings() -> None:
    s = np.array([[1.1, 0.2, 5.0], [-0.1, 0.9, 3.0], [1e-4, 2e-4, 1.0]])
    p = np.array([[100.0, 50.0], [300.0, 200.0]])
    q = np.column_stack([p, np.ones(2)]) @ s.T
    np.testing.assert_allclose(map_points(s, p), q[:, :2] / q[:, 2:])
    h = np.array([0.3, -2.0])
    eps = 1e-5
    d = np.stack([np.cos(h), np.sin(h)], axis=-1)
    fd = (map_points(s, p + eps * d) - map_points(s, p - eps * d)) / (2 * eps)
    np.testing.assert_allclose(map_headings(s, p, h), np.arctan2(fd[:, 1], fd[:, 0]), atol=1e-8)
    np.testing.assert_allclose(map_headings(np.eye(3), p, h), h)


def test_config_errors() -> None:
    ref = np.zeros((4, 4, 2))
    with pytest.raises(ConfigError, match="at least 4 landmarks, got 3"):
        Stabilizer([1, 2, 3], ref[:3])
    with pytest.raises(ConfigError, match=r"landmark_ids must be distinct, got \[1, 1, 2, 3\]"):
        Stabilizer([1, 1, 2, 3], ref)
    with pytest.raises(ConfigError, match=r"reference_px must have shape \(4, 4, 2\) or \(4, 2\)"):
        Stabilizer([1, 2, 3, 4], np.zeros((4, 3)))
    with pytest.raises(ConfigError, match="method must be one of ransac, magsac, lstsq"):
        Stabilizer([1, 2, 3, 4], ref, method="svd")  # type: ignore[arg-type]
    with pytest.raises(ConfigError, match="reproj_px must be > 0"):
        Stabilizer([1, 2, 3, 4], ref, reproj_px=0.0)
