"""Tracker options: DetectorConfig validation, case-insensitive and custom dictionaries, allowed ids,
and no false identities on cluttered frames with a whitelist."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

cv2 = pytest.importorskip("cv2")

from pixelpath.errors import ConfigError  # noqa: E402
from pixelpath.geometry.camera import PinholeCamera  # noqa: E402
from pixelpath.sim.render import CLUTTER_KINDS, Renderer, render_clutter  # noqa: E402
from pixelpath.vision.detect import (  # noqa: E402
    DEFAULT_DICTIONARY,
    DetectorConfig,
    MarkerDetector,
    load_dictionary_file,
)

CAM = PinholeCamera(1280, 720, focal_px=1000.0, height_m=2.5)
POSES = np.array([[-0.6, 0.2, 0.3], [0.0, -0.3, 1.2], [0.5, 0.3, -2.0]])


def test_dictionary_names_are_case_insensitive() -> None:
    for name in ("dict_5x5_50", "DICT_5X5_50", "5x5_50", " Dict_5x5_50 "):
        assert DetectorConfig(dictionary=name).dictionary == "DICT_5X5_50"
    assert DetectorConfig(dictionary="dict_apriltag_36H11").dictionary == "DICT_APRILTAG_36h11"
    assert MarkerDetector("dict_4x4_50").dictionary_name == "DICT_4X4_50"
    with pytest.raises(ConfigError, match=r"dictionary must be one of .*got 'dict_9x9'"):
        DetectorConfig(dictionary="dict_9x9")


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"allowed_ids": [-1]}, "allowed_ids: must be integers >= 0"),
        ({"allowed_ids": []}, "allowed_ids: must list at least one id"),
        ({"marker_size_m": 0.0}, "marker_size_m must be > 0"),
        ({"refine": "best"}, "refine must be one of"),
        ({"refine_window_px": 0}, "refine_window_px must be an integer >= 1"),
        ({"refine_window_cells": 3.0}, r"refine_window_cells must be in \(0, 2\]"),
        ({"adaptive_window_min_px": 4}, "adaptive_window_min_px must be an odd integer >= 3"),
        ({"adaptive_window_max_px": 3, "adaptive_window_min_px": 5}, "adaptive_window_max_px"),
        ({"adaptive_window_step_px": 0}, "adaptive_window_step_px must be an integer >= 1"),
        ({"min_marker_perimeter_rate": 0.0}, "min_marker_perimeter_rate must be > 0"),
        ({"max_marker_perimeter_rate": 0.01}, "max_marker_perimeter_rate must be >"),
        ({"error_correction_rate": 1.5}, r"error_correction_rate must be in \[0, 1\]"),
    ],
)
def test_config_errors(kwargs: dict[str, object], message: str) -> None:
    with pytest.raises(ConfigError, match=message) as info:
        DetectorConfig(**kwargs)  # type: ignore[arg-type]
    assert "\n" not in str(info.value)


def test_config_is_frozen_and_applied() -> None:
    cfg = DetectorConfig(
        allowed_ids=[3, 1],
        adaptive_window_max_px=33,
        min_marker_perimeter_rate=0.05,
        error_correction_rate=0.3,
    )
    assert cfg.allowed_ids == frozenset({1, 3})
    with pytest.raises(AttributeError):
        cfg.refine = "none"  # type: ignore[misc]
    det = MarkerDetector.from_config(cfg)
    p = det._params
    assert (p.adaptiveThreshWinSizeMax, p.errorCorrectionRate) == (33, pytest.approx(0.3))
    assert p.minMarkerPerimeterRate == pytest.approx(0.05)
    with pytest.raises(ConfigError, match=r"allowed_ids: ids \[50\] are not in DICT_5X5_50"):
        MarkerDetector.from_config(DetectorConfig(allowed_ids=[1, 50]))


def test_allowed_ids_drop_and_count_the_others() -> None:
    r = Renderer(1280, 720, noise_sigma=0.0)
    frame = r.render(CAM.world_to_image, POSES, [1, 2, 3], np.random.default_rng(0))
    everything = MarkerDetector().detect(frame.image)
    assert sorted(everything.ids.tolist()) == [1, 2, 3] and everything.not_allowed == 0
    only = MarkerDetector.from_config(DetectorConfig(allowed_ids=[2])).detect(frame.image)
    assert only.ids.tolist() == [2] and only.not_allowed == 2
    (k,) = np.flatnonzero(everything.ids == 2)
    np.testing.assert_array_equal(only.corners_px[0], everything.corners_px[k])


def _write_dictionary(path: Path, name: str, n: int) -> None:
    d = cv2.aruco.getPredefinedDictionary(getattr(cv2.aruco, name))
    bits = [
        "".join(
            str(int(b)) for b in d.getBitsFromByteList(d.bytesList[i : i + 1], d.markerSize).ravel()
        )
        for i in range(n)
    ]
    doc = {"nmarkers": n, "markersize": int(d.markerSize), "maxCorrectionBits": 1}
    doc.update({f"marker_{i}": b for i, b in enumerate(bits)})
    path.write_text(json.dumps(doc))


def test_custom_dictionary_file(tmp_path: Path) -> None:
    f = tmp_path / "mine.json"
    _write_dictionary(f, "DICT_5X5_50", 10)
    d = load_dictionary_file(f)
    assert d.bytesList.shape[0] == 10 and d.markerSize == 5
    r = Renderer(1280, 720, noise_sigma=0.0, marker_dictionary="DICT_5X5_50")
    frame = r.render(CAM.world_to_image, POSES, [1, 4, 12], np.random.default_rng(0))
    det = MarkerDetector.from_config(DetectorConfig(dictionary_file=f))
    assert det.dictionary_size == 10
    assert sorted(det.detect(frame.image).ids.tolist()) == [1, 4]  # id 12 is not in the file
    # OpenCV's own YAML writer gives a file that reads too
    y = tmp_path / "cv.yml"
    fs = cv2.FileStorage(str(y), cv2.FILE_STORAGE_WRITE)
    cv2.aruco.getPredefinedDictionary(cv2.aruco.DICT_4X4_50).writeDictionary(fs)
    fs.release()
    assert load_dictionary_file(y).bytesList.shape[0] == 50


def test_custom_dictionary_errors(tmp_path: Path) -> None:
    with pytest.raises(ConfigError, match=r"must be \.yml, \.yaml or \.json"):
        load_dictionary_file(tmp_path / "d.txt")
    with pytest.raises(ConfigError, match="no such file"):
        load_dictionary_file(tmp_path / "d.json")
    bad = tmp_path / "bad.json"
    bad.write_text(
        json.dumps({"nmarkers": 1, "markersize": 4, "maxCorrectionBits": 1, "marker_0": "0101"})
    )
    with pytest.raises(ConfigError, match="marker_0: must be a string of 16 characters 0/1"):
        load_dictionary_file(bad)
    bad.write_text(json.dumps({"nmarkers": 1, "markersize": 4, "marker_0": "0" * 16}))
    with pytest.raises(ConfigError, match="maxCorrectionBits: must be an integer"):
        load_dictionary_file(bad)
    bad.write_text(
        json.dumps(
            {"nmarkers": 1, "markersize": 4, "maxCorrectionBits": 1, "marker_0": "0" * 16, "x": 1}
        )
    )
    with pytest.raises(ConfigError, match=r"unknown key\(s\) x"):
        load_dictionary_file(bad)


def test_no_non_allowed_detections_on_clutter_with_a_whitelist() -> None:
    """Clutter frames (textures, glyphs, checkers, text) with 3 robots: only allowed ids come out.

    The markers are 4x4 (the dictionary most prone to false ids, 4X4_1000), so that clutter does
    produce false ids without the whitelist and the whitelist is what removes them.
    """
    name = "DICT_4X4_1000"
    allowed = [1, 2, 3]
    r = Renderer(1280, 720, marker_dictionary=name)
    rng = np.random.default_rng(4)
    free = MarkerDetector.from_config(DetectorConfig(dictionary=name))
    white = MarkerDetector.from_config(DetectorConfig(dictionary=name, allowed_ids=allowed))
    false_free = 0
    found: list[int] = []
    dropped = 0
    for k in range(30):
        clutter = render_clutter(1280, 720, CLUTTER_KINDS[k % len(CLUTTER_KINDS)], rng)
        if k % 2:  # robots on top of half of the frames
            frame = r.render(CAM.world_to_image, POSES, allowed, rng).image
            image = np.where(frame < 100, frame, np.minimum(frame, clutter))
        else:
            image = clutter
        a = free.detect(image)
        false_free += int(np.sum(~np.isin(a.ids, allowed)))
        b = white.detect(image)
        found.extend(b.ids.tolist())
        dropped += b.not_allowed
    assert false_free > 0  # the clutter does fool the bare dictionary...
    assert set(found) <= set(allowed)  # ...and the whitelist lets none of it through
    assert dropped == false_free


def test_default_dictionary_has_no_false_ids_on_clutter() -> None:
    rng = np.random.default_rng(9)
    det = MarkerDetector()
    assert det.dictionary_name == DEFAULT_DICTIONARY
    ids = [
        det.detect(render_clutter(1280, 720, kind, rng)).ids
        for _ in range(4)
        for kind in CLUTTER_KINDS
    ]
    assert np.concatenate(ids).size == 0
