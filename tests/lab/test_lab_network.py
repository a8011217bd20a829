"""The lab with a camera network: one stream per camera, each rendered from its own pose."""

from __future__ import annotations

import socket
import time
import tomllib
import urllib.request
from pathlib import Path

import numpy as np
import pytest

from pixelpath.live.config import parse_live_config

cv2 = pytest.importorskip("cv2")
pytest.importorskip("zenoh")

EXAMPLE = Path(__file__).resolve().parents[2] / "examples" / "lab" / "lab_network.toml"


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def test_every_camera_has_its_own_stream_and_sees_the_robot_where_its_pose_says() -> None:
    from pixelpath.lab.app import Lab
    from pixelpath.live.network import lab_network
    from pixelpath.vision.detect import DetectorConfig, MarkerDetector

    doc = tomllib.loads(EXAMPLE.read_text())
    doc["lab"]["port"] = 0
    doc["robots"][0]["link"]["connect"] = [f"tcp/127.0.0.1:{_free_port()}"]
    config = parse_live_config(doc)
    net = lab_network(config)  # the markers' plane
    detector = MarkerDetector.from_config(
        DetectorConfig(dictionary=config.markers.dictionary, allowed_ids=frozenset({1}))
    )
    with Lab(config) as lab:
        assert lab.ready is not None
        streams = lab.ready.streams
        assert list(streams) == ["left", "middle", "right"]
        time.sleep(0.2)
        xy = lab.world.state("ada").pose[:2]
        for name, url in streams.items():
            assert url.endswith(f"/{name}/stream.mjpg")
            jpeg = urllib.request.urlopen(url.replace("stream.mjpg", "frame.jpg"), timeout=5).read()
            image = cv2.imdecode(np.frombuffer(jpeg, np.uint8), cv2.IMREAD_GRAYSCALE)
            assert image.shape == (360, 640)
            det = detector.detect(image)
            cam = net.camera(name)
            if cam.sees(np.array(xy)):  # the robot starts in the left camera's view only
                assert det.ids.tolist() == [1]
                centre = det.corners_px[0].mean(axis=0)
                assert np.hypot(*(centre - cam.ground_to_image.apply(np.array(xy)))) < 1.5
            else:
                assert det.ids.size == 0
        assert [n for n in streams if net.camera(n).sees(np.array(xy))] == ["left"]
        # the plain stream is the first camera's
        plain = urllib.request.urlopen(lab.ready.frame_url, timeout=5).read()
        assert cv2.imdecode(np.frombuffer(plain, np.uint8), cv2.IMREAD_GRAYSCALE).shape == (
            360,
            640,
        )
