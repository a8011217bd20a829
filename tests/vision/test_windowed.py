"""Windowed detection gives the full frame's detections (within 0.01 px) at a fraction of the cost."""

from __future__ import annotations

import numpy as np
import pytest

cv2 = pytest.importorskip("cv2")

from pixelpath.errors import ConfigError  # noqa: E402
from pixelpath.sim.render import Renderer  # noqa: E402
from pixelpath.vision.detect import DetectorConfig, MarkerDetector  # noqa: E402
from pixelpath.vision.windowed import WindowedDetector  # noqa: E402


def drive(synth, camera_name: str, n: int, frames: int, seed: int, *, speed_m: float = 0.012):
    """Frames of n robots driving on arcs (they stay in view: start 200 px inside)."""
    cam = synth.cameras()[camera_name]
    rng = np.random.default_rng(seed)
    poses = synth.random_poses(cam, n, rng, margin_px=200.0)
    r = Renderer(synth.width, synth.height)
    turn = rng.uniform(-0.08, 0.08, n)
    out = []
    for _ in range(frames):
        poses = poses + np.column_stack(
            [speed_m * np.cos(poses[:, 2]), speed_m * np.sin(poses[:, 2]), turn]
        )
        out.append(r.render(cam.world_to_image, poses, list(range(n)), rng).image)
    return out


def same(a, b) -> float:
    """Largest corner difference between two detections of the same ids [px]."""
    oa, ob = np.argsort(a.ids, kind="stable"), np.argsort(b.ids, kind="stable")
    assert a.ids[oa].tolist() == b.ids[ob].tolist()
    if len(a) == 0:
        return 0.0
    return float(np.abs(a.corners_px[oa] - b.corners_px[ob]).max())


@pytest.mark.parametrize(("camera_name", "n"), [("down", 1), ("tilt30", 5), ("tilt30_yaw_roll", 3)])
def test_windows_match_the_full_frame(synth, camera_name: str, n: int) -> None:
    frames = drive(synth, camera_name, n, 30, seed=10 + n)
    full = MarkerDetector()
    win = WindowedDetector(full, full_every=10, expected=range(n))
    worst = max(same(full.detect(im), win.detect(im)) for im in frames)
    assert worst <= 0.01
    st = win.stats
    assert st.windowed_frames >= 20  # the windows did the work on most frames
    assert st.full_frames + st.windowed_frames == 30


def test_windows_with_allowed_ids_and_tuned_thresholds(synth) -> None:
    frames = drive(synth, "tilt30", 4, 15, seed=7)
    cfg = DetectorConfig(allowed_ids=[0, 2], adaptive_window_max_px=33, error_correction_rate=0.4)
    full = MarkerDetector.from_config(cfg)
    win = WindowedDetector(full, full_every=100)
    for im in frames:
        a, b = full.detect(im), win.detect(im)
        assert same(a, b) <= 0.01
        assert set(b.ids.tolist()) <= {0, 2}
    assert win.margin_px == 33 // 2 + 5 + 4
    assert win.stats.windowed_frames == 14


def test_a_lost_marker_triggers_a_full_pass(synth) -> None:
    frames = drive(synth, "down", 2, 3, seed=3)
    full = MarkerDetector()
    win = WindowedDetector(full, full_every=100)
    win.detect(frames[0])
    assert win.stats.full_frames == 1
    # robot 1 jumps far away: its window is empty, so the frame is redone in full
    cam = synth.cameras()["down"]
    r = Renderer(synth.width, synth.height)
    rng = np.random.default_rng(0)
    poses = synth.random_poses(cam, 2, rng, margin_px=200.0)
    jumped = r.render(cam.world_to_image, poses, [0, 1], rng).image
    a, b = full.detect(jumped), win.detect(jumped)
    assert same(a, b) <= 0.01
    assert win.stats.full_frames == 2
    # a new marker appears only at a full pass when it is not expected
    win2 = WindowedDetector(full, full_every=5)
    one = r.render(cam.world_to_image, poses[:1], [0], rng).image
    two = r.render(cam.world_to_image, poses, [0, 1], rng).image
    win2.detect(one)
    assert win2.detect(two).ids.tolist() == [0]
    win3 = WindowedDetector(full, full_every=5, expected=[0, 1])
    win3.detect(one)
    assert sorted(win3.detect(two).ids.tolist()) == [0, 1]


def test_windowed_errors() -> None:
    with pytest.raises(ConfigError, match="full_every must be an integer >= 1"):
        WindowedDetector(MarkerDetector(), full_every=0)
    with pytest.raises(ConfigError, match="base_uncertainty_px must be >= 0"):
        WindowedDetector(MarkerDetector(), base_uncertainty_px=-1.0)
