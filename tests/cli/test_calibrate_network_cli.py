"""`pixelpath calibrate network`: network.json from shared floor points and from two cameras' tracks."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from pixelpath.cli import main
from pixelpath.geometry import PinholeCamera
from pixelpath.io.detections_csv import CSV_HEADER, detection_rows
from pixelpath.io.network_json import (
    Detections,
    match_detections,
    read_detections,
    read_network,
)

CAMS = {
    name: PinholeCamera(1280, 720, 900.0, 3.0, tilt, yaw, 0.0, origin_m=(x, 0.0))
    for name, x, tilt, yaw in (
        ("left", 0.0, 12.0, 3.0),
        ("middle", 3.5, 8.0, -2.0),
        ("right", 7.0, 15.0, 1.0),
    )
}


def _pairs_csv(tmp_path: Path, a: str, b: str, n: int = 12) -> Path:
    rng = np.random.default_rng(1)
    x0 = 0.5 * (CAMS[a].origin_m[0] + CAMS[b].origin_m[0])
    floor = np.stack([rng.uniform(x0 - 0.3, x0 + 0.3, n), rng.uniform(-1, 1, n)], axis=-1)
    pa, pb = CAMS[a].ground_to_image.apply(floor), CAMS[b].ground_to_image.apply(floor)
    path = tmp_path / f"{a}_{b}.csv"
    lines = ["u_a_px,v_a_px,u_b_px,v_b_px"]
    lines += [",".join(f"{x:.4f}" for x in (*p, *q)) for p, q in zip(pa, pb, strict=True)]
    path.write_text("\n".join(lines) + "\n")
    return path


def _detections_csv(tmp_path: Path, cam: str, t_offset_s: float) -> Path:
    """A robot driving along the corridor, seen by ``cam`` at 30 Hz, clock offset ``t_offset_s``."""
    rng = np.random.default_rng(sorted(CAMS).index(cam))
    t = np.arange(0, 20, 1 / 30) + t_offset_s
    floor = np.stack([5.25 + 0.3 * np.sin(0.3 * t), 0.8 * np.cos(0.5 * t)], axis=-1)  # the overlap
    px = CAMS[cam].ground_to_image.apply(floor) + rng.normal(0, 0.3, (len(t), 2))
    inside = (px[:, 0] > 0) & (px[:, 0] < 1279) & (px[:, 1] > 0) & (px[:, 1] < 719)
    path = tmp_path / f"det_{cam}.csv"
    rows = [",".join(CSV_HEADER)]
    for k in np.flatnonzero(inside):
        ids = np.array([7])
        corners = np.repeat(px[k][None, None], 4, axis=1)
        for row in detection_rows(int(k), t[k], ids, corners, px[k][None], np.zeros(1)):
            rows.append(",".join(row))
    path.write_text("\n".join(rows) + "\n")
    return path


def test_network_from_points_and_tracks(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    pairs = _pairs_csv(tmp_path, "left", "middle")
    det_m, det_r = (
        _detections_csv(tmp_path, "middle", 0.0),
        _detections_csv(tmp_path, "right", 0.002),
    )
    out = tmp_path / "network.json"
    code = main(
        [
            "calibrate",
            "network",
            "--pairs",
            f"left:middle:{pairs}",
            "--tracks",
            f"middle:right:{det_m}:{det_r}",
            "--out",
            str(out),
        ]
    )
    assert code == 0
    printed = capsys.readouterr().out
    assert "left → middle" in printed and "middle → right" in printed
    doc = json.loads(out.read_text())
    assert doc["kind"] == "pixelpath.camera_network"
    by_pair = {(x["a"], x["b"]): x for x in doc["links"]}
    assert by_pair[("left", "middle")]["rms_px"] < 0.01  # exact points, 4 decimals
    tracks = by_pair[("middle", "right")]
    assert tracks["source"] == "tracks" and tracks["pairs"] > 100
    assert 0.2 < tracks["rms_px"] < 0.8  # the two cameras' 0.3 px noise
    links = read_network(out)
    probe = np.array([[5.2, 0.1], [5.4, -0.5]])
    np.testing.assert_allclose(
        links[("middle", "right")].position(CAMS["middle"].ground_to_image.apply(probe)),
        CAMS["right"].ground_to_image.apply(probe),
        atol=0.3,
    )


def test_match_pairs_the_nearest_detection_of_the_same_marker() -> None:
    a = Detections(
        np.array([0.0, 0.1, 0.2]), np.array([1, 1, 2]), np.array([[0, 0], [1, 1], [2, 2.0]])
    )
    b = Detections(
        np.array([0.19, 0.101, 0.0, 0.5]),
        np.array([2, 1, 3, 1]),
        np.array([[20, 20], [10, 10], [99, 99], [50, 50.0]]),
    )
    pa, pb = match_detections(a, b, max_dt_s=0.02)
    assert pa.tolist() == [[1, 1], [2, 2]] and pb.tolist() == [[10, 10], [20, 20]]
    pa, _ = match_detections(a, b, max_dt_s=0.02, marker_id=2)
    assert pa.tolist() == [[2, 2]]


def test_refusals_write_nothing(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "network.json"
    lm = _pairs_csv(tmp_path, "left", "middle")
    cases = [
        (["--pairs", f"left:middle:{lm}", "--pairs", f"middle:left:{lm}"], "given twice"),
        (["--pairs", f"left:left:{lm}"], "itself"),
        (["--pairs", f"left:middle:{tmp_path / 'nope.csv'}"], "cannot read"),
        ([], "at least one --pairs or --tracks"),
    ]
    for extra, message in cases:
        assert main(["calibrate", "network", *extra, "--out", str(out)]) == 2
        err = capsys.readouterr().err
        assert message in err and len(err.strip().splitlines()) == 1, err
        assert not out.exists()
    bad = tmp_path / "bad.csv"
    bad.write_text("u_a_px,v_a_px,u_b_px,v_b_px\n1,2,3,nan\n")
    assert main(["calibrate", "network", "--pairs", f"a:b:{bad}", "--out", str(out)]) == 2
    assert "line 2, column v_b_px" in capsys.readouterr().err
    det = _detections_csv(tmp_path, "middle", 0.0)
    far = _detections_csv(tmp_path, "right", 100.0)  # no common time
    assert (
        main(["calibrate", "network", "--tracks", f"middle:right:{det}:{far}", "--out", str(out)])
        == 2
    )
    assert "need at least 4" in capsys.readouterr().err
    assert not out.exists()


def test_read_network_refuses_bad_files(tmp_path: Path) -> None:
    from pixelpath.errors import ConfigError

    p = tmp_path / "n.json"
    for text, message in [
        ("{", "not valid JSON"),
        ('{"kind": "x"}', "kind: expected"),
        ('{"kind": "pixelpath.camera_network", "format_version": 1, "links": []}', "non-empty"),
        (
            '{"kind": "pixelpath.camera_network", "format_version": 1, "links": '
            '[{"a": "x", "b": "y", "image_to_image": [[1, 0], [0, 1]]}]}',
            r"links\[0\]: image_to_image",
        ),
    ]:
        p.write_text(text)
        with pytest.raises(ConfigError, match=message):
            read_network(p)
    assert read_detections  # the reader is exercised through the CLI test above


def test_a_malformed_spec_is_a_usage_error(capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(SystemExit) as info:
        main(["calibrate", "network", "--pairs", "left:middle"])
    assert info.value.code == 2
    assert "expected A:B:FILE.csv" in capsys.readouterr().err
