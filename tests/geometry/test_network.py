"""Camera networks: chained transfers and the hand-off rule (no flapping)."""

from __future__ import annotations

import numpy as np
import pytest

from pixelpath.errors import ConfigError
from pixelpath.geometry import PinholeCamera
from pixelpath.geometry.homography import Homography
from pixelpath.geometry.image_model import ImageModel
from pixelpath.geometry.network import CameraNetwork, CameraView, HandoffRule
from pixelpath.geometry.transfer import ImageTransfer


def _corridor() -> tuple[CameraNetwork, list[PinholeCamera]]:
    """Three cameras in a row along x, 3.5 m apart, each seeing about 4.3 m of floor across."""
    cams = [
        PinholeCamera(1280, 720, focal_px=900, height_m=3.0, tilt_deg=t, yaw_deg=y, origin_m=(x, 0))
        for x, t, y in ((0.0, 12.0, 3.0), (3.5, 8.0, -2.0), (7.0, 15.0, 1.0))
    ]
    views = [
        CameraView(n, 1280, 720, ImageModel.from_ground_to_image(c.ground_to_image, c.principal))
        for n, c in zip("abc", cams, strict=True)
    ]

    def link(i: int, j: int) -> ImageTransfer:
        m = cams[j].ground_to_image.matrix @ cams[i].ground_to_image.inverse.matrix
        return ImageTransfer(Homography(m))

    return CameraNetwork(tuple(views), {("a", "b"): link(0, 1), ("b", "c"): link(1, 2)}), cams


def test_chained_transfer_equals_the_direct_homography() -> None:
    net, cams = _corridor()
    floor = np.array([[3.0, 0.1], [3.6, -0.2]])
    in_a, in_c = cams[0].ground_to_image.apply(floor), cams[2].ground_to_image.apply(floor)
    np.testing.assert_allclose(net.transfer("a", "c").position(in_a), in_c, atol=1e-8)
    np.testing.assert_allclose(net.transfer("c", "a").position(in_c), in_a, atol=1e-8)
    np.testing.assert_allclose(net.transfer("b", "b").position(in_a), in_a)


def test_a_robot_crossing_the_corridor_is_handed_off_once_per_boundary() -> None:
    net, cams = _corridor()
    rule = HandoffRule()
    rng = np.random.default_rng(3)
    current, switches = "a", []
    for x in np.linspace(-1.0, 8.0, 900):
        # noisy detections, and a robot that wobbles back and forth across each boundary
        floor = np.array([x + 0.05 * np.sin(40 * x), 0.05 * np.cos(9 * x)])
        seen = cams[net.names.index(current)].ground_to_image.apply(floor)
        seen = seen + rng.normal(0, 0.5, 2)
        new = net.choose_view(current, seen, error_px=0.5, rule=rule)
        if new != current:
            switches.append((current, new))
            current = new
    assert switches == [("a", "b"), ("b", "c")]


def test_no_handoff_while_the_error_is_large_unless_the_robot_left_the_image() -> None:
    net, cams = _corridor()
    rule = HandoffRule(max_error_px=5.0)
    xs = np.linspace(1.0, 2.5, 301)
    along = net.margins("a", cams[0].ground_to_image.apply(np.stack([xs, 0 * xs], axis=-1)))["a"]
    near_edge = cams[0].ground_to_image.apply(np.array([xs[np.argmin(abs(along - 60))], 0.0]))
    margins = net.margins("a", near_edge)
    assert 0 < margins["a"] < rule.handoff_margin_px and margins["b"] > margins["a"]
    assert net.choose_view("a", near_edge, error_px=1.0, rule=rule) == "b"
    assert net.choose_view("a", near_edge, error_px=20.0, rule=rule) == "a"
    assert net.choose_view("a", near_edge, error_px=float("nan"), rule=rule) == "a"
    gone = cams[0].ground_to_image.apply(np.array([xs[-1], 0.0]))
    assert net.margins("a", gone)["a"] < 0
    assert net.choose_view("a", gone, error_px=50.0, rule=rule) == "b"


def test_bad_networks_are_refused() -> None:
    net, _ = _corridor()
    a, b, c = net.views
    t = net.transfer("a", "b")
    with pytest.raises(ConfigError, match="distinct"):
        CameraNetwork((a, a), {})
    with pytest.raises(ConfigError, match="unknown camera 'z'"):
        CameraNetwork((a, b), {("a", "z"): t})
    with pytest.raises(ConfigError, match="share no overlap"):
        CameraNetwork((a, b, c), {("a", "b"): t})
    with pytest.raises(ConfigError, match="no camera named"):
        net.transfer("a", "q")
    with pytest.raises(ConfigError, match="max_error_px"):
        HandoffRule(max_error_px=0.0)
