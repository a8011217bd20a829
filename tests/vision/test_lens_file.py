"""The lens in calibration.json: format_version 2, old files still read, strict errors."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from pixelpath.calibration import calibrate_points
from pixelpath.errors import ConfigError
from pixelpath.io.calibration_json import (
    read_calibration,
    read_lens,
    write_calibration,
    write_lens,
)
from pixelpath.vision.lens import LensModel

LENS = LensModel.from_parameters(
    fx_px=900.0, fy_px=902.0, cx_px=640.0, cy_px=360.0, image_size_px=(1280, 720), k1=-0.2
)


@pytest.fixture
def ground():
    rng = np.random.default_rng(0)
    ground_m = rng.uniform(-1, 1, (20, 2))
    h = np.array([[300.0, 20.0, 640.0], [-10.0, 290.0, 360.0], [0.01, 0.02, 1.0]])
    q = np.column_stack([ground_m, np.ones(20)]) @ h.T
    return calibrate_points(
        q[:, :2] / q[:, 2:], ground_m, center_px=(639.5, 359.5), image_size_px=(1280, 720)
    )


def test_version_1_files_are_read_and_have_no_lens(tmp_path: Path, ground) -> None:
    path = tmp_path / "calibration.json"
    write_calibration(path, ground)
    assert json.loads(path.read_text())["format_version"] == 1
    assert read_lens(path) is None
    read_calibration(path)


def test_lens_is_added_and_the_ground_kept(tmp_path: Path, ground) -> None:
    path = tmp_path / "calibration.json"
    write_calibration(path, ground)
    write_lens(path, LENS)
    doc = json.loads(path.read_text())
    assert doc["format_version"] == 2 and "lens" in doc
    lens = read_lens(path)
    np.testing.assert_array_equal(lens.camera_matrix, LENS.camera_matrix)
    np.testing.assert_array_equal(read_calibration(path).image_to_ground, ground.image_to_ground)
    # rewriting the ground with the lens keeps version 2
    write_calibration(path, ground, lens=lens)
    assert read_lens(path) is not None


def test_lens_only_file(tmp_path: Path, ground) -> None:
    path = tmp_path / "calibration.json"
    write_lens(path, LENS)
    doc = json.loads(path.read_text())
    assert sorted(doc) == ["created_by", "format_version", "lens"]
    assert read_lens(path).image_size_px == (1280, 720)
    with pytest.raises(ConfigError, match="holds only a lens") as info:
        read_calibration(path)
    assert "\n" not in str(info.value)
    write_lens(path, LENS)  # replacing the lens of a lens-only file works too


def test_bad_lens_fields_are_named(tmp_path: Path) -> None:
    path = tmp_path / "calibration.json"
    write_lens(path, LENS)
    doc = json.loads(path.read_text())
    doc["lens"]["distortion"]["k2"] = None
    path.write_text(json.dumps(doc))
    with pytest.raises(ConfigError, match=r"calibration\.json: lens\.distortion\.k2: must be"):
        read_lens(path)
    doc["lens"]["distortion"]["k2"] = 0.0
    doc["extra"] = 1
    path.write_text(json.dumps(doc))
    with pytest.raises(ConfigError, match=r"unknown key\(s\) extra"):
        read_lens(path)
    path.write_text(json.dumps({"format_version": 3, "lens": {}}))
    with pytest.raises(ConfigError, match="format_version: must be 1 or 2"):
        read_lens(path)
