"""MarkerTracker: ids to robots, rejections (unknown, border, gate, duplicates), stabilised frames."""

from __future__ import annotations

import numpy as np
import pytest

from pixelpath.errors import ConfigError
from pixelpath.vision.detect import Detections
from pixelpath.vision.markers import marker_center_px, marker_heading_img_rad
from pixelpath.vision.track import MarkerTracker, Measurement, RejectionCounts

SIZE = (640, 480)


def square(center: tuple[float, float], side: float = 30.0, heading: float = -np.pi / 2):
    """Corners TL, TR, BR, BL of a marker whose up axis points along ``heading`` in the image."""
    up = np.array([np.cos(heading), np.sin(heading)])
    right = np.array([-up[1], up[0]])  # 90° clockwise on screen (v down)
    c = np.asarray(center, dtype=float)
    h = side / 2
    return np.array(
        [c + h * (up - right), c + h * (up + right), c + h * (-up + right), c + h * (-up - right)]
    )


def dets(*items: tuple[int, np.ndarray]) -> Detections:
    if not items:
        return Detections.empty()
    return Detections(np.array([i for i, _ in items]), np.stack([c for _, c in items]))


@pytest.fixture
def tracker() -> MarkerTracker:
    return MarkerTracker({1: "a", 2: "b", 5: "b"}, image_size_px=SIZE, ignore_ids=[40, 41])


def test_square_helper_heading() -> None:
    np.testing.assert_allclose(marker_heading_img_rad(square((100, 100), heading=0.3)), 0.3)


def test_measurements_are_marker_centre_and_heading(tracker: MarkerTracker) -> None:
    c1 = square((100.0, 120.0), heading=0.4)
    c2 = square((300.0, 200.0), heading=-2.0)
    up = tracker.update(dets((2, c2), (1, c1)), 1.5)
    assert [m.robot for m in up.measurements] == ["a", "b"]  # order of id_to_robot
    a, b = up.measurements
    assert isinstance(a, Measurement)
    np.testing.assert_allclose(a.position_px, marker_center_px(c1))
    assert a.heading_img_rad == pytest.approx(0.4)
    assert b.heading_img_rad == pytest.approx(-2.0)
    assert a.t_s == 1.5
    assert up.rejected == RejectionCounts()
    assert up.missing == ()
    assert not a.position_px.flags.writeable


def test_unknown_ids_are_rejected_and_counted(tracker: MarkerTracker) -> None:
    up = tracker.update(dets((9, square((100, 100))), (1, square((300, 300)))), 0.0)
    assert [m.robot for m in up.measurements] == ["a"]
    assert up.rejected.unknown_id == 1
    assert up.missing == ("b",)
    # landmarks listed in ignore_ids are dropped silently
    up = tracker.update(dets((40, square((100, 100))), (41, square((200, 100)))), 0.1)
    assert up.rejected.total == 0
    assert up.measurements == ()
    assert tracker.totals.unknown_id == 1


def test_markers_touching_the_border_are_rejected(tracker: MarkerTracker) -> None:
    near_left = square((15.0, 200.0))  # corners at u = 0: within 2 px of the edge (-0.5)
    near_bottom = square((400.0, 465.0))  # corners at v = 480: outside
    ok = square((18.0, 300.0))  # corners at u = 3.0, clear of the 2 px margin
    up = tracker.update(dets((1, near_left), (2, near_bottom)), 0.0)
    assert up.measurements == ()
    assert up.rejected.border == 2
    up = tracker.update(dets((1, ok)), 0.1)
    assert [m.robot for m in up.measurements] == ["a"]
    wide = MarkerTracker({1: "a"}, image_size_px=SIZE, border_margin_px=5.0)
    assert wide.update(dets((1, ok)), 0.0).rejected.border == 1


def test_gate_rejects_detections_far_from_the_prediction(tracker: MarkerTracker) -> None:
    d = dets((1, square((100.0, 100.0))))
    up = tracker.update(d, 0.0, predicted_px={"a": [100.0, 160.0]})  # 60 px > default 50
    assert up.measurements == ()
    assert up.rejected.gated == 1
    up = tracker.update(d, 0.1, predicted_px={"a": [100.0, 140.0]})  # 40 px: inside
    assert len(up.measurements) == 1
    up = tracker.update(d, 0.2, predicted_px={"a": [100.0, 140.0]}, gate_px=30.0)
    assert up.rejected.gated == 1
    up = tracker.update(d, 0.3, predicted_px={"a": [500.0, 400.0]}, gate_px=None)
    assert len(up.measurements) == 1  # gating off for this frame
    up = tracker.update(d, 0.4)  # no prediction: no gating
    assert len(up.measurements) == 1
    assert tracker.totals.gated == 2


def test_duplicates_keep_the_nearest_or_drop_all(tracker: MarkerTracker) -> None:
    near = square((100.0, 100.0))
    far = square((130.0, 100.0))
    both = dets((1, far), (1, near))
    up = tracker.update(both, 0.0, predicted_px={"a": [102.0, 100.0]})
    (m,) = up.measurements
    np.testing.assert_allclose(m.position_px, [100.0, 100.0])
    assert up.rejected.duplicate == 1
    up = tracker.update(both, 0.1)  # no prediction: ambiguous, drop both
    assert up.measurements == ()
    assert up.rejected.duplicate == 2
    # two different ids of one robot are duplicates too
    up = tracker.update(dets((2, square((300, 300))), (5, square((340, 300)))), 0.2)
    assert up.measurements == ()
    assert up.rejected.duplicate == 2
    # the gate is applied first: a far copy is gated, the near one kept without a duplicate count
    up = tracker.update(
        dets((1, near), (1, square((400.0, 300.0)))), 0.3, predicted_px={"a": [100.0, 100.0]}
    )
    assert len(up.measurements) == 1
    assert up.rejected == RejectionCounts(gated=1)


def test_frames_since_seen(tracker: MarkerTracker) -> None:
    assert tracker.frames_since_seen("a") is None
    tracker.update(dets((1, square((100, 100)))), 0.0)
    tracker.update(dets(), 0.1)
    tracker.update(dets(), 0.2)
    assert tracker.frames_since_seen("a") == 2
    assert tracker.last_seen_t_s("a") == 0.0
    assert tracker.frames_since_seen("b") is None


def test_frame_to_reference_maps_position_and_heading() -> None:
    tracker = MarkerTracker({1: 0}, image_size_px=SIZE)
    s = np.array([[1.02, 0.05, -42.0], [-0.04, 0.98, 27.0], [2e-5, -3e-5, 1.0]])
    c = square((200.0, 150.0), heading=0.7)
    (m,) = tracker.update(dets((1, c)), 0.0, frame_to_reference=s).measurements
    q = np.column_stack([c, np.ones(4)]) @ s.T
    mapped = q[:, :2] / q[:, 2:]
    # the homography maps the marker's corners, so the mapped marker's centre and heading are exact
    np.testing.assert_allclose(m.position_px, marker_center_px(mapped), atol=1e-9)
    assert m.heading_img_rad == pytest.approx(float(marker_heading_img_rad(mapped)), abs=1e-9)
    # gating happens in the reference image
    up = tracker.update(
        dets((1, c)), 0.1, frame_to_reference=s, predicted_px={0: marker_center_px(c)}, gate_px=5.0
    )
    assert up.rejected.gated == 1


def test_empty_detections(tracker: MarkerTracker) -> None:
    up = tracker.update(Detections.empty(), 0.0)
    assert up.measurements == ()
    assert up.missing == ("a", "b")


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"id_to_robot": {}}, "must map at least one marker id"),
        ({"id_to_robot": {-1: "a"}}, "marker ids must be integers >= 0, got -1"),
        ({"id_to_robot": {1: 2.5}}, r"id_to_robot\[1\]: robot must be an int or str, got 2.5"),
        ({"image_size_px": (0, 10)}, "image_size_px must be positive"),
        ({"gate_px": -1.0}, "gate_px must be > 0 or None, got -1.0"),
        ({"border_margin_px": -1.0}, "border_margin_px must be >= 0"),
        ({"ignore_ids": [1]}, r"ignore_ids: ids \[1\] also belong to robots"),
    ],
)
def test_config_errors(kwargs: dict[str, object], message: str) -> None:
    args: dict[str, object] = {"id_to_robot": {1: "a"}, "image_size_px": SIZE}
    args.update(kwargs)
    with pytest.raises(ConfigError, match=message):
        MarkerTracker(**args)  # type: ignore[arg-type]


def test_update_errors(tracker: MarkerTracker) -> None:
    d = dets((1, square((100, 100))))
    with pytest.raises(ConfigError, match="predicted_px: unknown robot 'z'"):
        tracker.update(d, 0.0, predicted_px={"z": [0.0, 0.0]})
    with pytest.raises(ConfigError, match=r"predicted_px\['a'\] must be 2 finite numbers"):
        tracker.update(d, 0.0, predicted_px={"a": [0.0, np.nan]})
    with pytest.raises(ConfigError, match="t_s must be finite"):
        tracker.update(d, float("nan"))
    with pytest.raises(ConfigError, match="frame_to_reference must be a finite 3x3 matrix"):
        tracker.update(d, 0.0, frame_to_reference=np.eye(2))


def test_duplicates_are_reported_and_not_allowed_counted(tracker: MarkerTracker) -> None:
    near = square((100.0, 100.0))
    far = square((130.0, 100.0))
    up = tracker.update(dets((1, far), (1, near)), 0.0, predicted_px={"a": [102.0, 100.0]})
    (kept,) = up.measurements
    (dup,) = up.duplicates
    np.testing.assert_allclose(kept.position_px, [100.0, 100.0])
    np.testing.assert_allclose(dup.position_px, [130.0, 100.0])
    assert dup.robot == "a" and dup.t_s == 0.0
    up = tracker.update(dets((1, far), (1, near)), 0.1)  # no prediction: both reported
    assert len(up.duplicates) == 2 and up.measurements == ()
    with_dropped = Detections(np.array([1]), near[None], not_allowed=3)
    up = tracker.update(with_dropped, 0.2)
    assert up.rejected == RejectionCounts(not_allowed=3)
    assert tracker.totals.not_allowed == 3
    assert tracker.totals.total == tracker.totals.duplicate + 3
