"""``pixelpath calibrate lens`` on rendered ChArUco views, and the tracker's options on the CLI."""

from __future__ import annotations

import csv
import json
from pathlib import Path

import numpy as np
import pytest

from pixelpath.cli import main

cv2 = pytest.importorskip("cv2")

from pixelpath.geometry import PinholeCamera  # noqa: E402
from pixelpath.sim.render import Renderer  # noqa: E402
from pixelpath.vision.lens import BoardSpec, LensModel  # noqa: E402

W, H = 1280, 720
LENS = LensModel.from_parameters(
    fx_px=880.0, fy_px=884.0, cx_px=642.0, cy_px=357.0, image_size_px=(W, H), k1=-0.25, k2=0.07
)
BOARD = "charuco:9x6:0.06:0.045"


def _look_at(eye: np.ndarray, target: np.ndarray, up: np.ndarray) -> np.ndarray:
    z = (target - eye) / np.linalg.norm(target - eye)
    x = np.cross(z, up)
    x /= np.linalg.norm(x)
    y = np.cross(z, x)
    r = np.stack([x, y, z])
    return LENS.camera_matrix @ np.column_stack([r, -r @ eye])


def _board_folder(folder: Path, n: int, seed: int, tilt_deg: tuple[float, float]) -> Path:
    folder.mkdir()
    board = BoardSpec.parse(BOARD, dictionary="DICT_5X5_100")
    renderer = Renderer(W, H, lens=LENS, jpeg_quality=100)
    rng = np.random.default_rng(seed)
    centre = np.array([0.27, -0.18, 0.0])
    for k in range(n):
        tilt = np.deg2rad(rng.uniform(*tilt_deg))
        az = rng.uniform(0, 2 * np.pi)
        eye = centre + rng.uniform(0.55, 0.8) * np.array(
            [np.sin(tilt) * np.cos(az), np.sin(tilt) * np.sin(az), np.cos(tilt)]
        )
        target = centre + np.array([*rng.uniform(-0.15, 0.15, 2), 0.0])
        roll = rng.uniform(0, 2 * np.pi)
        p = _look_at(eye, target, np.array([np.cos(roll), np.sin(roll), 0.3]))
        image, _, _ = renderer.render_board(p, board, rng)
        cv2.imwrite(str(folder / f"view_{k:02d}.png"), image)
    return folder


def _one_line_error(capsys: pytest.CaptureFixture[str]) -> str:
    err = capsys.readouterr().err.strip()
    assert "\n" not in err and err.startswith("pixelpath: error: ")
    return err


def test_calibrate_lens_then_track_undistorted(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    views = _board_folder(tmp_path / "views", 16, seed=1, tilt_deg=(10.0, 45.0))
    out = tmp_path / "calibration.json"
    assert main(["calibrate", "lens", str(views), "--board", BOARD, "--out", str(out)]) == 0
    text = capsys.readouterr().out
    assert "reprojection RMS" in text and f"wrote {out}" in text
    doc = json.loads(out.read_text())
    assert doc["format_version"] == 2
    k = np.array(doc["lens"]["camera_matrix"])
    np.testing.assert_allclose(np.diag(k)[:2], [880.0, 884.0], rtol=0.01)
    assert doc["lens"]["rms_px"] <= 0.3

    # track robots seen through the same lens, with the lens from the file and a whitelist
    cam = PinholeCamera(W, H, focal_px=880.0, height_m=2.4, principal_px=(642.0, 357.0))
    rng = np.random.default_rng(3)
    poses = np.array([[-0.7, 0.3, 0.2], [0.6, -0.2, 1.0], [0.1, 0.4, -2.0]])
    frames = tmp_path / "frames"
    frames.mkdir()
    bent = Renderer(W, H, lens=LENS).render(cam.world_to_image, poses, [1, 2, 3], rng)
    cv2.imwrite(str(frames / "f.png"), bent.image)
    truth = Renderer(W, H).render(cam.world_to_image, poses, [1, 2, 3], rng).marker_center_px
    args = ["track", str(frames), "--out", str(tmp_path / "t"), "--quiet"]
    assert (
        main([*args, "--calibration", str(out), "--ids", "1,3", "--dictionary", "dict_5x5_50"]) == 0
    )
    with (tmp_path / "t" / "detections.csv").open(newline="") as fh:
        rows = list(csv.DictReader(fh))
    assert [r["marker_id"] for r in rows] == ["1", "3"]
    got = np.array([[float(r["u_px"]), float(r["v_px"])] for r in rows])
    np.testing.assert_allclose(got, truth[[0, 2]], atol=1.0)


def test_calibrate_lens_refusals_are_one_line(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    few = _board_folder(tmp_path / "few", 3, seed=2, tilt_deg=(10.0, 40.0))
    out = tmp_path / "c.json"
    assert main(["calibrate", "lens", str(few), "--board", BOARD, "--out", str(out)]) == 2
    assert "add 5 more view(s)" in _one_line_error(capsys)
    assert not out.exists()
    assert main(["calibrate", "lens", str(few), "--board", "charuco:9x6", "--out", str(out)]) == 2
    assert "--board must be charuco:COLSxROWS:SQUARE_M:MARKER_M" in _one_line_error(capsys)
    bad_dict = ["--board", BOARD, "--dictionary", "DICT_9X9", "--out", str(out)]
    assert main(["calibrate", "lens", str(few), *bad_dict]) == 2
    assert "dictionary must be one of" in _one_line_error(capsys)


@pytest.mark.parametrize(
    ("flags", "message"),
    [
        (["--ids", "1,x"], "--ids must be ids >= 0"),
        (["--refine-window-px", "0"], "--refine-window-px must be an integer >= 1"),
        (["--adaptive-window-max-px", "4"], "--adaptive-window-max-px must be an odd integer"),
        (["--error-correction-rate", "2"], r"--error-correction-rate must be in [0, 1]"),
        (["--dictionary-file", "nope.json"], "--dictionary-file nope.json: no such file"),
        (["--dictionary", "dict_nope"], "dictionary must be one of"),
    ],
)
def test_track_option_errors(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], flags: list[str], message: str
) -> None:
    img = tmp_path / "f.png"
    cv2.imwrite(str(img), np.full((60, 80), 128, np.uint8))
    assert main(["track", str(img), "--out", str(tmp_path / "o"), *flags]) == 2
    assert message in _one_line_error(capsys)


def test_track_calibration_without_lens_is_refused(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    img = tmp_path / "f.png"
    cv2.imwrite(str(img), np.full((60, 80), 128, np.uint8))
    pts = tmp_path / "pts.csv"
    rng = np.random.default_rng(0)
    g = rng.uniform(-1, 1, (12, 2))
    uv = 300 * g + [640, 360]
    pts.write_text(
        "u_px,v_px,x_m,y_m\n"
        + "".join(f"{a},{b},{c},{d}\n" for (a, b), (c, d) in zip(uv, g, strict=True))
    )
    cal = tmp_path / "calibration.json"
    assert main(["calibrate", "points", str(pts), "--out", str(cal), "--quiet"]) == 0
    assert main(["track", str(img), "--out", str(tmp_path / "o"), "--calibration", str(cal)]) == 2
    assert "has no lens; run pixelpath calibrate lens first" in _one_line_error(capsys)
