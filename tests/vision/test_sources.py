"""Frame sources (video, folder, image) and ``run_track`` end to end on rendered footage."""

from __future__ import annotations

import csv
from pathlib import Path

import numpy as np
import pytest

cv2 = pytest.importorskip("cv2")

from pixelpath.errors import ConfigError, VisionError  # noqa: E402
from pixelpath.io.detections_csv import CSV_HEADER  # noqa: E402
from pixelpath.sim.render import Renderer  # noqa: E402
from pixelpath.vision.sources import open_source  # noqa: E402
from pixelpath.vision.track_run import run_track  # noqa: E402

N_FRAMES = 24
FPS = 30.0
IDS = [3, 17]


@pytest.fixture(scope="module")
def footage(synth):
    """Rendered frames of two robots driving arcs under the tilted camera, with ground truth."""
    camera = synth.cameras()["tilt30"]
    renderer = Renderer(synth.width, synth.height)
    rng = np.random.default_rng(5)
    frames = []
    for k in range(N_FRAMES):
        t = k / FPS
        poses = np.array(
            [
                [-0.5 + 0.3 * np.cos(t), 0.3 + 0.3 * np.sin(t), t + np.pi / 2],
                [0.6 - 0.4 * t, 0.8, np.pi],
            ]
        )
        frames.append(renderer.render(camera.world_to_image, poses, IDS, rng))
    return frames


@pytest.fixture(scope="module")
def video_path(footage, tmp_path_factory):
    path = tmp_path_factory.mktemp("video") / "robots.mp4"
    h, w = footage[0].image.shape
    writer = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"mp4v"), FPS, (w, h), True)
    assert writer.isOpened()
    for f in footage:
        writer.write(cv2.cvtColor(f.image, cv2.COLOR_GRAY2BGR))
    writer.release()
    return path


@pytest.fixture(scope="module")
def image_folder(footage, tmp_path_factory):
    folder = tmp_path_factory.mktemp("frames")
    order = np.random.default_rng(0).permutation(len(footage))  # written out of order
    for k in order:
        cv2.imwrite(str(folder / f"frame_{k:04d}.png"), footage[k].image)
    (folder / "notes.txt").write_text("not an image")
    (folder / "sub.png").mkdir()  # a folder with an image suffix is skipped too
    return folder


def test_video_frames_and_timestamps(video_path, footage):
    with open_source(str(video_path)) as src:
        assert src.frame_count == N_FRAMES
        assert src.nominal_fps == pytest.approx(FPS)
        frames = list(src)
    assert [f.frame_index for f in frames] == list(range(N_FRAMES))
    np.testing.assert_allclose([f.t_s for f in frames], np.arange(N_FRAMES) / FPS, atol=1e-6)
    assert frames[0].image.shape == (*footage[0].image.shape, 3)
    assert frames[0].image.dtype == np.uint8
    # mp4v is lossy, but the frame is recognisably the rendered one
    err = np.abs(frames[5].image[..., 0].astype(float) - footage[5].image).mean()
    assert err < 6.0


def test_fps_option_overrides_timestamps(video_path):
    with open_source(video_path, fps=10.0) as src:
        ts = [f.t_s for f in src]
    np.testing.assert_allclose(ts, np.arange(N_FRAMES) / 10.0)


def test_folder_in_file_name_order(image_folder, footage):
    with open_source(str(image_folder)) as src:
        assert src.frame_count == N_FRAMES
        frames = list(src)
    assert len(frames) == N_FRAMES
    for k, f in enumerate(frames):
        assert f.frame_index == k
        assert f.t_s == pytest.approx(k / 30.0)
        np.testing.assert_array_equal(f.image[..., 1], footage[k].image)  # PNG is lossless
    with open_source(str(image_folder), fps=4.0) as src:
        assert [f.t_s for f in src][:3] == [0.0, 0.25, 0.5]


def test_single_image_file(image_folder):
    with open_source(image_folder / "frame_0003.png") as src:
        frames = list(src)
    assert len(frames) == 1
    assert frames[0].frame_index == 0


def test_errors_name_the_path(tmp_path: Path) -> None:
    missing = tmp_path / "nothing.mp4"
    with pytest.raises(VisionError, match=r"nothing\.mp4: no such file or folder"):
        open_source(str(missing))
    empty = tmp_path / "empty"
    empty.mkdir()
    (empty / "readme.md").write_text("x")
    with pytest.raises(VisionError, match=r"empty: folder has no images \(\.bmp"):
        open_source(empty)
    not_video = tmp_path / "clip.mp4"
    not_video.write_text("this is not a video\n" * 100)
    with pytest.raises(VisionError, match=r"clip\.mp4: cannot open this file as a video"):
        open_source(not_video)
    bad_png = tmp_path / "broken.png"
    bad_png.write_bytes(b"\x89PNG not really")
    with pytest.raises(VisionError, match=r"broken\.png: cannot read this file as an image"):
        open_source(bad_png)
    with pytest.raises(ConfigError, match="fps must be > 0, got 0"):
        open_source(empty, fps=0)


def test_error_messages_are_one_line(tmp_path: Path) -> None:
    with pytest.raises(VisionError) as info:
        open_source(tmp_path / "x.avi")
    assert "\n" not in str(info.value)


def read_csv(path: Path) -> tuple[list[str], list[dict[str, str]]]:
    with path.open(newline="") as fh:
        reader = csv.DictReader(fh)
        rows = list(reader)
        return list(reader.fieldnames or []), rows


def test_run_track_on_video_matches_ground_truth(video_path, footage, tmp_path, synth):
    out = tmp_path / "out"
    video_out = tmp_path / "annotated" / "robots_annotated.mp4"
    summary = run_track(
        str(video_path),
        out_dir=out,
        dictionary="DICT_5X5_50",
        fps=None,
        video_out=video_out,
        max_frames=None,
        progress=False,
    )
    assert summary.frames == N_FRAMES
    assert summary.frames_with_detections == N_FRAMES
    assert summary.detections == 2 * N_FRAMES
    assert summary.detection_rate == 1.0
    assert summary.processing_fps > 0
    header, rows = read_csv(out / "detections.csv")
    assert header == list(CSV_HEADER)
    assert ",".join(header) == (
        "frame,t_s,marker_id,u_px,v_px,heading_rad,c0_u_px,c0_v_px,c1_u_px,c1_v_px,"
        "c2_u_px,c2_v_px,c3_u_px,c3_v_px,t_source"
    )
    pos, head = [], []
    for row in rows:
        k, marker_id = int(row["frame"]), int(row["marker_id"])
        assert float(row["t_s"]) == pytest.approx(k / FPS, abs=1e-6)
        truth = footage[k]
        r = IDS.index(marker_id)
        uv = np.array([float(row["u_px"]), float(row["v_px"])])
        pos.append(np.linalg.norm(uv - truth.marker_center_px[r]))
        head.append(
            synth.angle_diff_deg(float(row["heading_rad"]), truth.marker_heading_img_rad[r])
        )
        corners = np.array([float(row[f"c{i}_{a}_px"]) for i in range(4) for a in "uv"])
        assert np.abs(corners.reshape(4, 2) - truth.marker_corners_px[r]).max() < 1.5
    acc = synth.Accuracy(np.array(pos), np.array(head), 0)
    print(acc.line("run_track on mp4v"))
    assert acc.position_px.mean() <= 0.5
    assert acc.heading_deg.mean() <= 1.0
    # the annotated video is complete and readable
    with open_source(video_out) as src:
        assert sum(1 for _ in src) == N_FRAMES
    assert sorted(p.name for p in out.iterdir()) == ["detections.csv"]
    assert sorted(p.name for p in video_out.parent.iterdir()) == [video_out.name]
    assert "frames: 24" in summary.to_text()


def test_run_track_max_frames_and_folder(image_folder, tmp_path):
    summary = run_track(
        str(image_folder), out_dir=tmp_path, dictionary="DICT_5X5_50", fps=15.0, max_frames=5
    )
    assert summary.frames == 5
    _, rows = read_csv(tmp_path / "detections.csv")
    assert {int(r["frame"]) for r in rows} == set(range(5))
    assert {round(float(r["t_s"]), 6) for r in rows} == {round(k / 15.0, 6) for k in range(5)}


def test_run_track_leaves_nothing_behind_on_error(footage, tmp_path):
    folder = tmp_path / "frames"
    folder.mkdir()
    for k in range(3):
        cv2.imwrite(str(folder / f"f{k}.png"), footage[k].image)
    (folder / "f3.png").write_bytes(b"corrupt")  # fails mid-run, after rows were written
    out = tmp_path / "out"
    with pytest.raises(VisionError, match=r"f3\.png: cannot read this file as an image"):
        run_track(str(folder), out_dir=out, video_out=out / "v.mp4")
    assert list(out.iterdir()) == []
    # a source that cannot be opened fails before anything is written
    with pytest.raises(VisionError, match="no such file"):
        run_track(str(tmp_path / "missing.mp4"), out_dir=out)
    assert list(out.iterdir()) == []


def test_run_track_argument_errors(image_folder, tmp_path):
    with pytest.raises(ConfigError, match="max_frames must be an integer >= 1, got 0"):
        run_track(str(image_folder), out_dir=tmp_path, max_frames=0)
    with pytest.raises(ConfigError, match="dictionary must be one of"):
        run_track(str(image_folder), out_dir=tmp_path, dictionary="APRIL")
    assert not (tmp_path / "detections.csv").exists()


def test_run_track_missing_source_creates_nothing(tmp_path):
    out = tmp_path / "never"
    with pytest.raises(VisionError, match="no such file"):
        run_track(str(tmp_path / "missing.mp4"), out_dir=out)
    assert not out.exists()


def test_run_track_with_progress_bar(image_folder, tmp_path, capsys):
    summary = run_track(str(image_folder), out_dir=tmp_path, max_frames=3, progress=True)
    assert summary.frames == 3
    assert capsys.readouterr().out == ""  # the bar goes to stderr only


def test_ctrl_c_keeps_the_rows_so_far(image_folder, tmp_path, monkeypatch):
    from pixelpath.vision import track_run

    real = track_run.MarkerDetector.detect
    calls = {"n": 0}

    def detect(self, image):  # type: ignore[no-untyped-def]
        calls["n"] += 1
        if calls["n"] == 4:
            raise KeyboardInterrupt
        return real(self, image)

    monkeypatch.setattr(track_run.MarkerDetector, "detect", detect)
    summary = run_track(str(image_folder), out_dir=tmp_path)
    assert summary.interrupted
    assert summary.frames == 3
    _, rows = read_csv(tmp_path / "detections.csv")
    assert {int(r["frame"]) for r in rows} == {0, 1, 2}
    assert "Ctrl-C" in summary.to_text()


def test_time_source_is_stated(video_path, image_folder):
    with open_source(str(video_path)) as src:
        list(src)
        assert src.time_source == "timestamps"
    with open_source(str(video_path), fps=10.0) as src:
        list(src)
        assert src.time_source == "forced_fps"
    with open_source(str(image_folder)) as src:
        assert src.time_source == "frame_rate"


def test_untrustworthy_timestamps_fall_back_to_the_frame_rate(video_path, monkeypatch):
    from pixelpath.vision import sources

    real = sources._Capture._time
    calls = {"n": 0}

    def jumpy(self, index, msec, previous):  # type: ignore[no-untyped-def]
        calls["n"] += 1
        if index == 5:
            msec = msec + 10_000.0  # a 10 s jump: not this video's timing
        return real(self, index, msec, previous)

    monkeypatch.setattr(sources._Capture, "_time", jumpy)
    with open_source(str(video_path)) as src:
        frames = list(src)
        assert src.time_source == "frame_rate"
    t = np.array([f.t_s for f in frames])
    np.testing.assert_allclose(np.diff(t), 1.0 / FPS, atol=1e-6)  # even, and never backwards


def test_run_track_rows_sorted_with_time_source_and_h264_video(video_path, tmp_path):
    av = pytest.importorskip("av")
    video = tmp_path / "annotated.mp4"
    summary = run_track(str(video_path), out_dir=tmp_path / "o", video_out=video)
    header, rows = read_csv(summary.csv_path)
    assert header[: len(CSV_HEADER) - 1] == list(CSV_HEADER[:-1]) and header[-1] == "t_source"
    keys = [(int(r["frame"]), int(r["marker_id"])) for r in rows]
    assert keys == sorted(keys) and len(keys) == 2 * N_FRAMES
    assert {r["t_source"] for r in rows} == {"timestamps"}
    assert summary.time_source == "timestamps"
    assert "t_s from: timestamps" in summary.to_text()
    with av.open(str(video)) as c:
        s = c.streams.video[0]
        assert s.codec_context.name == "h264"
        decoded = [float(f.time) for f in c.decode(video=0)]
    t_csv = sorted({float(r["t_s"]) for r in rows})
    np.testing.assert_allclose(decoded, np.array(t_csv) - t_csv[0], atol=1e-3)


def test_run_track_allowed_ids(image_folder, tmp_path):
    from pixelpath.vision.detect import DetectorConfig

    summary = run_track(
        str(image_folder),
        out_dir=tmp_path,
        detector_config=DetectorConfig(dictionary="dict_5x5_50", allowed_ids=[17]),
    )
    _, rows = read_csv(summary.csv_path)
    assert {r["marker_id"] for r in rows} == {"17"}
    assert summary.not_allowed == N_FRAMES
    assert f"ignored (id not allowed): {N_FRAMES}" in summary.to_text()


def test_run_track_undistorts_with_the_lens(synth, tmp_path):
    from pixelpath.vision.lens import LensModel

    cam = synth.cameras()["down"]
    lens = LensModel.from_parameters(
        fx_px=1000.0,
        fy_px=1000.0,
        cx_px=639.5,
        cy_px=359.5,
        image_size_px=(1280, 720),
        k1=-0.3,
        k2=0.08,
    )
    ideal = Renderer(1280, 720)
    bent = Renderer(1280, 720, lens=lens)
    rng = np.random.default_rng(2)
    poses = synth.random_poses(cam, 3, rng, margin_px=150.0)
    folder = tmp_path / "frames"
    folder.mkdir()
    truth = ideal.render(cam.world_to_image, poses, [1, 2, 3], rng).marker_center_px
    cv2.imwrite(str(folder / "f.png"), bent.render(cam.world_to_image, poses, [1, 2, 3], rng).image)
    raw = run_track(str(folder), out_dir=tmp_path / "raw")
    fixed = run_track(str(folder), out_dir=tmp_path / "fixed", lens=lens)
    assert fixed.undistorted and not raw.undistorted

    def centres(path):
        _, rows = read_csv(path)
        return np.array([[float(r["u_px"]), float(r["v_px"])] for r in rows])

    err_fixed = np.linalg.norm(centres(fixed.csv_path) - truth, axis=1)
    err_raw = np.linalg.norm(centres(raw.csv_path) - truth, axis=1)
    assert err_fixed.max() < 0.5  # in the ideal camera's image
    assert err_raw.max() > 10.0  # the lens moved them by many pixels
    small = LensModel(lens.camera_matrix, lens.dist_coeffs, (640, 480))
    with pytest.raises(ConfigError, match="the lens was calibrated for 640x480 images"):
        run_track(str(folder), out_dir=tmp_path / "bad", lens=small)
