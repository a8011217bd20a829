"""calibration.json and the CSV inputs: round trips, atomic writes, strict reading."""

from __future__ import annotations

import copy
import json
import os
from pathlib import Path
from typing import Any

import numpy as np
import pytest

import pixelpath
from pixelpath.calibration import (
    Calibration,
    MotionTrack,
    calibrate_motion,
    calibrate_points,
)
from pixelpath.errors import ConfigError, OutputError
from pixelpath.io import (
    calibration_from_dict,
    calibration_to_dict,
    read_calibration,
    read_motion_track,
    read_point_pairs,
    write_calibration,
    write_motion_track,
    write_point_pairs,
)

from ._sim import CENTER, SIZE, excite, random_camera


@pytest.fixture(scope="module")
def motion_cal() -> Calibration:
    rng = np.random.default_rng(0)
    d = excite(random_camera(rng), rng, px_noise=0.5, speed_noise=0.01)
    return calibrate_motion(d.track, center_px=CENTER)


@pytest.fixture(scope="module")
def points_cal() -> Calibration:
    cam = random_camera(np.random.default_rng(1))
    image = np.random.default_rng(2).uniform([0.0, 0.0], SIZE, (10, 2))
    ground = cam.ground_to_image.inverse.apply(image)
    return calibrate_points(image + 0.3, ground, center_px=CENTER)


def _assert_same(a: Calibration, b: Calibration) -> None:
    assert np.array_equal(a.theta, b.theta)
    assert np.array_equal(a.center_px, b.center_px)
    assert a.scale_px == b.scale_px
    assert np.array_equal(a.image_to_ground, b.image_to_ground)
    assert np.array_equal(a.covariance, b.covariance)
    assert a.residual_rms == b.residual_rms
    assert a.speed_map_error == b.speed_map_error
    assert (a.samples, a.valid_samples, a.duration_s) == (b.samples, b.valid_samples, b.duration_s)
    assert (a.method, a.image_size_px, a.mirror_source) == (
        b.method,
        b.image_size_px,
        b.mirror_source,
    )


# --------------------------------------------------------------------------- calibration.json
@pytest.mark.parametrize("which", ["motion_cal", "points_cal"])
def test_round_trip(which: str, tmp_path: Path, request: pytest.FixtureRequest) -> None:
    cal: Calibration = request.getfixturevalue(which)
    path = tmp_path / "calibration.json"
    write_calibration(path, cal)
    back = read_calibration(path)
    _assert_same(cal, back)
    doc = json.loads(path.read_text())
    assert doc["format_version"] == 1
    assert doc["created_by"] == f"pixelpath {pixelpath.__version__}"
    assert list(doc["limited_parameters"]) == ["l11", "l12", "l22", "p1", "p2"]
    assert doc["normalization"] == {"center_px": list(CENTER), "scale_px": 500.0}
    assert doc["data"]["duration_s"] == (None if which == "points_cal" else cal.duration_s)


def test_atomic_write_leaves_old_file_on_failure(
    motion_cal: Calibration,
    points_cal: Calibration,
    tmp_path: Path,
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    path = tmp_path / "calibration.json"
    write_calibration(path, motion_cal)
    before = path.read_text()

    def fail(src: Any, dst: Any) -> None:
        raise OSError("disk full")

    monkeypatch.setattr(os, "replace", fail)
    with pytest.raises(OutputError, match=r"calibration\.json: cannot write: disk full"):
        write_calibration(path, points_cal)
    assert path.read_text() == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["calibration.json"]  # no temp file left
    monkeypatch.undo()
    write_calibration(path, points_cal)  # overwrite
    assert read_calibration(path).method == "points"


def _mutate(doc: dict[str, Any], dotted: str, value: Any) -> dict[str, Any]:
    out = copy.deepcopy(doc)
    *parents, last = dotted.split(".")
    node: Any = out
    for key in parents:
        node = node[int(key)] if isinstance(node, list) else node[key]
    if value is _DELETE:
        del node[last]
    elif isinstance(node, list):
        node[int(last)] = value
    else:
        node[last] = value
    return out


_DELETE = object()


@pytest.mark.parametrize(
    ("field", "value", "message"),
    [
        ("format_version", 3, "format_version: must be 1 or 2, got 3"),
        ("format_version", 2, r"lens: missing \(format_version 2 needs the lens object\)"),
        ("format_version", True, "format_version: must be 1"),
        ("method", "magic", "method: must be 'motion' or 'points'"),
        ("limited_parameters.l22", 0, "limited_parameters.l22: must be a nonzero number, got 0"),
        ("limited_parameters.l11", -1.0, "limited_parameters.l11: must be a positive number"),
        ("limited_parameters.p1", "0.1", "limited_parameters.p1: must be a number, got string"),
        ("limited_parameters.p3", 0.0, "limited_parameters.p3: unknown key"),
        ("limited_parameters.p2", _DELETE, "limited_parameters.p2: missing"),
        ("covariance.2", [0.0] * 4, r"covariance\[2\]: must be a row of 5 numbers, got 4 entries"),
        ("covariance", [[0.0] * 5] * 4, "covariance: must be a 5x5 array, got 4 rows"),
        ("image_to_ground.0.0", None, r"image_to_ground\[0\]\[0\]: must be a number, got null"),
        (
            "image_to_ground",
            [[1, 0, 0], [0, 1, 0], [0, 0, 1]],
            "image_to_ground: does not match limited_parameters",
        ),
        ("normalization.scale_px", 0, "normalization.scale_px: must be > 0"),
        ("normalization.center_px", [1.0], r"normalization.center_px: must be a list of 2"),
        ("residual_rms", -1.0, "residual_rms: must be >= 0"),
        ("speed_map_error.work_area", _DELETE, "speed_map_error.work_area: missing"),
        ("data.valid_samples", 10**9, "data.valid_samples: must be <= data.samples"),
        ("data.samples", 1.5, "data.samples: must be an integer"),
        ("data.duration_s", None, "data.duration_s: must be a number for method 'motion'"),
        ("image_size_px", [1280, 0], r"image_size_px\[1\]: must be >= 1"),
        ("mirror_source", "points", "mirror_source: must be 'turns' or 'convention'"),
        ("created_by", "", "created_by: must be a non-empty string"),
        ("extra", 1, "extra: unknown key"),
        ("created_by", _DELETE, "created_by: missing"),
    ],
)
def test_strict_reading_names_the_field(
    motion_cal: Calibration, tmp_path: Path, field: str, value: Any, message: str
) -> None:
    doc = _mutate(calibration_to_dict(motion_cal), field, value)
    path = tmp_path / "calibration.json"
    path.write_text(json.dumps(doc))
    with pytest.raises(ConfigError, match=f"^calibration.json: {message}"):
        read_calibration(path)


def test_nan_and_bad_json_are_refused(motion_cal: Calibration, tmp_path: Path) -> None:
    path = tmp_path / "calibration.json"
    text = json.dumps(calibration_to_dict(motion_cal))
    cov = json.dumps(motion_cal.covariance.tolist()[0][1])
    path.write_text(text.replace(cov, "NaN", 1))
    with pytest.raises(
        ConfigError, match=r"covariance\[0\]\[1\]: must be a finite number, got nan"
    ):
        read_calibration(path)
    path.write_text(text[:-10])
    with pytest.raises(ConfigError, match="not valid JSON"):
        read_calibration(path)
    with pytest.raises(ConfigError, match="cannot read"):
        read_calibration(tmp_path / "missing.json")
    with pytest.raises(ConfigError, match="must be an object"):
        calibration_from_dict([1, 2])


def test_asymmetric_covariance_is_refused(motion_cal: Calibration) -> None:
    doc = calibration_to_dict(motion_cal)
    doc["covariance"][0][1] += 1.0
    with pytest.raises(ConfigError, match="covariance: must be symmetric"):
        calibration_from_dict(doc)


# --------------------------------------------------------------------------- CSV
def test_motion_track_round_trip_and_calibrate(tmp_path: Path) -> None:
    rng = np.random.default_rng(3)
    d = excite(random_camera(rng), rng, px_noise=0.5)
    pos = np.array(d.track.position_px)
    pos[10:20] = np.nan
    track = MotionTrack(d.track.t_s, pos, d.track.speed_mps, d.track.turn_radps)
    path = tmp_path / "track.csv"
    write_motion_track(path, track)
    back = read_motion_track(path)
    for name in ("t_s", "position_px", "speed_mps", "turn_radps"):
        assert np.array_equal(getattr(back, name), getattr(track, name), equal_nan=True)
    assert path.read_text().splitlines()[11].split(",")[1:3] == ["", ""]
    a = calibrate_motion(track, center_px=CENTER)
    b = calibrate_motion(back, center_px=CENTER)
    assert np.array_equal(a.theta, b.theta)


_HEADER = "t_s,u_px,v_px,speed_mps,turn_radps"


@pytest.mark.parametrize(
    ("text", "message"),
    [
        ("t_s,u_px,v_px,speed_mps\n0,1,2,3\n", "line 1: missing column 'turn_radps'"),
        (_HEADER + ",extra\n0,1,2,3,4,5\n", "line 1: unknown column 'extra'"),
        (
            _HEADER + "\n0,1,2,0.3,0\n1,1,x,0.3,0\n",
            "line 3, column v_px: not a plain decimal number: 'x'",
        ),
        (
            _HEADER + "\n0,1,2,0.3,0\n1,1,2,nan,0\n",
            "line 3, column speed_mps: not a plain decimal number: 'nan'",
        ),
        (_HEADER + "\n0,1,2,0.3,0\n1,1,2,0.3,\n", "line 3, column turn_radps: empty cell"),
        (
            _HEADER + "\n0,1,2,0.3,0\n1,NaN,2,0.3,0\n",
            "line 3, column u_px: not a plain decimal number: 'NaN'",
        ),
        (_HEADER + "\n0,1,2,0.3,0\n1,,2,0.3,0\n", "line 3, column u_px: empty cell"),
        (_HEADER + "\n0,1,2,0.3,0\n0,1,2,0.3,0\n", "line 3, column t_s: time must increase"),
        (_HEADER + "\n0,1,2,0.3\n", "line 2: expected 5 cells, got 4"),
        ("", "empty file"),
        (_HEADER + "\n", "no data rows"),
    ],
)
def test_motion_csv_errors_name_line_and_column(tmp_path: Path, text: str, message: str) -> None:
    path = tmp_path / "track.csv"
    path.write_text(text)
    with pytest.raises(ConfigError, match=f"^track.csv: {message}"):
        read_motion_track(path)


def test_motion_csv_columns_in_any_order_and_missing_detections(tmp_path: Path) -> None:
    path = tmp_path / "track.csv"
    path.write_text("turn_radps,t_s,v_px,u_px,speed_mps\n0.1,0,2,1,0.3\n0.1,0.5,,,0.3\n\n")
    track = read_motion_track(path)
    assert np.array_equal(track.t_s, [0.0, 0.5])
    assert np.array_equal(track.position_px[0], [1.0, 2.0])
    assert np.all(np.isnan(track.position_px[1]))
    assert not track.valid[1]


def test_point_pairs_round_trip_and_errors(tmp_path: Path) -> None:
    image = np.array([[1.5, 2.25], [300.0, 40.0], [10.0, 700.0], [1200.0, 650.0]])
    ground = np.array([[0.1, -0.2], [1.0, 0.5], [-0.75, 2.0], [3.0, 1.0]])
    path = tmp_path / "points.csv"
    write_point_pairs(path, image, ground)
    img, gr = read_point_pairs(path)
    assert np.array_equal(img, image) and np.array_equal(gr, ground)
    path.write_text("u_px,v_px,x_m,y_m\n1,2,3,4\n1,2,,4\n")
    with pytest.raises(ConfigError, match=r"^points\.csv: line 3, column x_m: empty cell"):
        read_point_pairs(path)
    path.write_text("u_px,v_px,x_m\n1,2,3\n")
    with pytest.raises(ConfigError, match="missing column 'y_m'"):
        read_point_pairs(path)
    with pytest.raises(ConfigError, match="two"):
        write_point_pairs(path, image, ground[:3])
