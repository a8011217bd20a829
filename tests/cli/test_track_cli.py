"""``pixelpath track``: detections from a video the test renders, against the renderer's ground truth.

Observed when written: 30 mp4v frames of two robots (1280x720, tilted camera), 60 of 60 markers
found, tracked point 0.09 px mean (0.23 px worst), heading 0.19° mean (0.55° worst).
"""

from __future__ import annotations

import csv
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from pixelpath.cli import main
from pixelpath.geometry import PinholeCamera
from pixelpath.io.detections_csv import CSV_HEADER
from pixelpath.sim.render import RenderedFrame, Renderer

cv2 = pytest.importorskip("cv2")

FRAMES = 30
IDS = [3, 7]


@pytest.fixture(scope="module")
def rendered_video(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, list[RenderedFrame]]:
    """30 frames of two moving robots written as mp4v, with the renderer's ground truth."""
    cam = PinholeCamera(1280, 720, 1000.0, 2.5, tilt_deg=20.0, yaw_deg=10.0)
    renderer = Renderer(1280, 720)
    rng = np.random.default_rng(1)
    path = tmp_path_factory.mktemp("video") / "robots.mp4"
    writer = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"mp4v"), 30.0, (1280, 720), True)
    assert writer.isOpened()
    truth = []
    for k in range(FRAMES):
        t = k / 30.0
        poses = np.array(
            [[0.3 * np.cos(t), 0.3 * np.sin(t), t + 1.0], [-0.5, 0.2 + 0.1 * t, -0.7 * t]]
        )
        frame = renderer.render(cam.world_to_image, poses, IDS, rng)
        assert frame.visible.all()
        truth.append(frame)
        writer.write(cv2.cvtColor(frame.image, cv2.COLOR_GRAY2BGR))
    writer.release()
    return path, truth


def _rows(csv_path: Path) -> list[dict[str, str]]:
    with csv_path.open(newline="") as fh:
        reader = csv.DictReader(fh)
        assert tuple(reader.fieldnames or ()) == CSV_HEADER
        return list(reader)


def test_detections_match_the_ground_truth(
    rendered_video: tuple[Path, list[RenderedFrame]],
    tmp_path: Path,
    capsys: pytest.CaptureFixture[str],
) -> None:
    video, truth = rendered_video
    out = tmp_path / "out"
    assert main(["track", str(video), "--out", str(out)]) == 0
    stdout = capsys.readouterr().out
    assert f"frames: {FRAMES}" in stdout and f"detections: {2 * FRAMES}" in stdout
    rows = _rows(out / "detections.csv")
    assert len(rows) == 2 * FRAMES
    pos_err, head_err = [], []
    for row in rows:
        frame = truth[int(row["frame"])]
        i = IDS.index(int(row["marker_id"]))
        du = float(row["u_px"]) - frame.marker_center_px[i, 0]
        dv = float(row["v_px"]) - frame.marker_center_px[i, 1]
        pos_err.append(np.hypot(du, dv))
        d = float(row["heading_rad"]) - frame.marker_heading_img_rad[i]
        head_err.append(abs(np.degrees((d + np.pi) % (2 * np.pi) - np.pi)))
        corners = np.array([float(row[k]) for k in CSV_HEADER[6:14]]).reshape(4, 2)
        assert np.abs(corners - frame.marker_corners_px[i]).max() < 1.5
        assert float(row["t_s"]) == pytest.approx(int(row["frame"]) / 30.0, abs=2e-3)
    assert sorted({int(r["frame"]) for r in rows}) == list(range(FRAMES))
    assert np.mean(pos_err) <= 0.5
    assert np.max(head_err) <= 1.0


def test_windowed_detection_gives_the_full_frame_detections(
    rendered_video: tuple[Path, list[RenderedFrame]], tmp_path: Path
) -> None:
    video, _ = rendered_video
    ids = ",".join(str(i) for i in IDS)
    assert (
        main(["track", str(video), "--out", str(tmp_path / "full"), "--ids", ids, "--quiet"]) == 0
    )
    argv = ["track", str(video), "--out", str(tmp_path / "win"), "--ids", ids, "--windowed", "10"]
    assert main([*argv, "--quiet"]) == 0
    full, win = (
        _rows(tmp_path / "full" / "detections.csv"),
        _rows(tmp_path / "win" / "detections.csv"),
    )
    assert len(full) == len(win) == 2 * FRAMES
    for a, b in zip(full, win, strict=True):
        assert (a["frame"], a["marker_id"]) == (b["frame"], b["marker_id"])
        for key in CSV_HEADER[6:14]:
            assert abs(float(a[key]) - float(b[key])) <= 0.01


def test_annotated_video_max_frames_and_default_out_dir(
    rendered_video: tuple[Path, list[RenderedFrame]],
    tmp_path: Path,
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    video, _ = rendered_video
    monkeypatch.chdir(tmp_path)
    annotated = tmp_path / "annotated.mp4"
    code = main(
        ["track", str(video), "--max-frames", "10", "--video", str(annotated), "--fps", "10"]
    )
    assert code == 0
    rows = _rows(tmp_path / "track_out" / "detections.csv")
    assert {int(r["frame"]) for r in rows} == set(range(10))
    assert float(rows[-1]["t_s"]) == pytest.approx(0.9)  # --fps forces t = frame / fps
    cap = cv2.VideoCapture(str(annotated))
    n = 0
    while cap.read()[0]:
        n += 1
    assert n == 10
    assert int(cap.get(cv2.CAP_PROP_FRAME_WIDTH)) == 1280


def _one_line_error(capsys: pytest.CaptureFixture[str]) -> str:
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and err.startswith("pixelpath: error: "), err
    assert "Traceback" not in err
    return err


def test_a_missing_file_is_one_line_and_exit_2(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    missing = tmp_path / "nope.mp4"
    assert main(["track", str(missing), "--out", str(tmp_path / "o")]) == 2
    assert str(missing) in _one_line_error(capsys)
    assert not (tmp_path / "o").exists()


def test_a_file_that_is_not_a_video_is_exit_2(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    bogus = tmp_path / "notes.mp4"
    bogus.write_text("not a video\n")
    assert main(["track", str(bogus), "--out", str(tmp_path / "o")]) == 2
    assert "cannot open" in _one_line_error(capsys)
    assert not (tmp_path / "o" / "detections.csv").exists()


@pytest.mark.parametrize(
    ("flags", "expected"),
    [
        (["--fps", "0"], "argument --fps: must be > 0"),
        (["--max-frames", "0"], "argument --max-frames: must be >= 1"),
        (["--dictionary", "DICT_NOPE"], "dictionary must be one of"),
    ],
)
def test_bad_flags_are_exit_2(
    rendered_video: tuple[Path, list[RenderedFrame]],
    tmp_path: Path,
    capsys: pytest.CaptureFixture[str],
    flags: list[str],
    expected: str,
) -> None:
    video, _ = rendered_video
    with pytest.raises(SystemExit) as info:
        code = main(["track", str(video), "--out", str(tmp_path / "o"), *flags])
        raise SystemExit(code)
    assert info.value.code == 2
    assert expected in _one_line_error(capsys)


def test_the_console_script_prints_no_traceback(tmp_path: Path) -> None:
    res = subprocess.run(
        [sys.executable, "-m", "pixelpath.cli", "track", str(tmp_path / "missing.avi")],
        capture_output=True,
        text=True,
        timeout=120,
        cwd=tmp_path,
    )
    assert res.returncode == 2
    lines = res.stderr.strip().splitlines()
    assert len(lines) == 1 and "no such file" in lines[0], res.stderr
    assert not (tmp_path / "track_out").exists()
