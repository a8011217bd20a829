"""`pixelpath calibrate motion|points` and `pixelpath sim --track-out` composing with it."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from pixelpath.calibration import MotionTrack, excitation_manoeuvre
from pixelpath.cli import main
from pixelpath.geometry import ImageModel, PinholeCamera
from pixelpath.io import read_calibration, write_motion_track, write_point_pairs
from pixelpath.kinematics import integrate_commands

CAM = PinholeCamera(1280, 720, 1000.0, 3.0, 25.0, 10.0, 2.0)
EXACT = ImageModel.from_ground_to_image(CAM.ground_to_image, CAM.principal)


def _track(tmp_path: Path, *, straight: bool = False, noise_px: float = 0.5) -> Path:
    rng = np.random.default_rng(3)
    if straight:
        n = 600
        t = np.arange(n) / 30.0
        speed, turn = np.full(n, 0.1), np.zeros(n)
    else:
        m = excitation_manoeuvre(
            free_radius_m=1.0, max_speed_mps=0.5, max_turn_radps=2.0, max_accel_mps2=1.0
        )
        t, speed, turn = m.t_s, m.speed_mps, m.turn_radps
    poses = integrate_commands([0.1, -0.2, 0.4], speed[:-1], turn[:-1], np.diff(t))
    px = CAM.ground_to_image.apply(poses[:, :2]) + rng.normal(0, noise_px, (len(t), 2))
    path = tmp_path / ("straight.csv" if straight else "track.csv")
    write_motion_track(path, MotionTrack(t, px, speed, turn))
    return path


def test_calibrate_motion_writes_a_file_the_controller_loads(tmp_path: Path) -> None:
    out = tmp_path / "cal.json"
    code = main(
        [
            "calibrate",
            "motion",
            str(_track(tmp_path)),
            "--out",
            str(out),
            "--image-size",
            "1280x720",
            "--quiet",
        ]
    )
    assert code == 0
    cal = read_calibration(out)
    assert cal.method == "motion"
    rel = np.abs(cal.theta - EXACT.theta) / np.abs(EXACT.theta).max()
    assert rel.max() < 0.01
    doc = json.loads(out.read_text())
    assert doc["format_version"] == 1 and "covariance" in doc


def test_calibrate_points(tmp_path: Path) -> None:
    rng = np.random.default_rng(1)
    ground = rng.uniform(-1.2, 1.2, (10, 2))
    image = CAM.ground_to_image.apply(ground) + rng.normal(0, 0.3, (10, 2))
    pts = tmp_path / "points.csv"
    write_point_pairs(pts, image, ground)
    out = tmp_path / "cal.json"
    assert main(["calibrate", "points", str(pts), "--out", str(out), "--quiet"]) == 0
    cal = read_calibration(out)
    assert cal.method == "points"
    assert np.abs(cal.theta - EXACT.theta).max() < 0.02


@pytest.mark.parametrize(
    ("args", "needle"),
    [
        (["calibrate", "motion", "missing.csv"], "missing.csv"),
        (["calibrate", "motion", "STRAIGHT"], "straight line"),
        (["calibrate", "points", "FEW"], "4"),
        (["calibrate", "motion", "TRACK", "--image-size", "12x"], "WIDTHxHEIGHT"),
        (["calibrate"], "KIND"),
    ],
)
def test_calibrate_refuses_with_one_line(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], args: list[str], needle: str
) -> None:
    repl = {
        "STRAIGHT": str(_track(tmp_path, straight=True)),
        "TRACK": str(_track(tmp_path)),
        "missing.csv": str(tmp_path / "missing.csv"),
    }
    if "FEW" in args:
        few = tmp_path / "few.csv"
        write_point_pairs(
            few,
            np.array([[1.0, 2.0], [300, 40], [500, 600]]),
            np.array([[0.0, 0.0], [1.0, 0.0], [0.0, 1.0]]),
        )
        repl["FEW"] = str(few)
    argv = [repl.get(a, a) for a in args] + ["--out", str(tmp_path / "c.json")] * (len(args) > 1)
    with pytest.raises(SystemExit) if args == ["calibrate"] or "12x" in args else _nullcontext():
        code = main(argv)
        assert code == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and needle in err[0] and "Traceback" not in err[0]
    assert not (tmp_path / "c.json").exists()


class _nullcontext:
    def __enter__(self) -> None:
        return None

    def __exit__(self, *exc: object) -> None:
        return None


def test_sim_track_out_composes_with_calibrate(tmp_path: Path) -> None:
    """sim --track-out writes TRACK.csv; calibrate motion turns it into a calibration the sim loads."""
    track = tmp_path / "track.csv"
    out = tmp_path / "run"
    assert (
        main(
            ["sim", "--example", "circle", "--out", str(out), "--track-out", str(track), "--quiet"]
        )
        == 0
    )
    header = track.read_text().splitlines()[0]
    assert header == "t_s,u_px,v_px,speed_mps,turn_radps"
    cal = tmp_path / "cal.json"
    assert (
        main(
            [
                "calibrate",
                "motion",
                str(track),
                "--out",
                str(cal),
                "--quiet",
                "--image-size",
                "1280x720",
            ]
        )
        == 0
    )
    scen = tmp_path / "s.toml"
    scen.write_text(
        '[reference]\nkind = "circle"\n[calibration]\nsource = "file"\npath = "cal.json"\n'
        "[run]\nduration_s = 30\n"
    )
    assert main(["sim", str(scen), "--out", str(tmp_path / "run2"), "--quiet"]) == 0
    m = json.loads((tmp_path / "run2" / "metrics.json").read_text())
    assert m["status"] == "completed"
    assert m["calibration_method"] == "motion"
    assert m["calibration_speed_error"] < 0.03
    assert m["rms_error_after_convergence_px"] < 0.5
    # the same calibration mirrored (the ground frame's y flipped: l22 changes sign) is refused:
    # the simulator knows the camera, and a mirrored model reverses every turn (issue 9 §5)
    doc = json.loads(cal.read_text())
    doc["limited_parameters"]["l22"] *= -1
    doc["image_to_ground"][1] = [-x for x in doc["image_to_ground"][1]]
    cal.write_text(json.dumps(doc))
    assert main(["sim", str(scen), "--out", str(tmp_path / "run3"), "--quiet"]) == 2
    assert not (tmp_path / "run3").exists()


def test_calibrate_console_script(tmp_path: Path) -> None:
    proc = subprocess.run(
        [sys.executable, "-m", "pixelpath.cli", "calibrate", "motion", str(tmp_path / "nope.csv")],
        capture_output=True,
        text=True,
        check=False,
    )
    assert proc.returncode == 2
    assert len(proc.stderr.strip().splitlines()) == 1 and "Traceback" not in proc.stderr


def test_track_out_into_a_missing_folder_is_refused_before_running(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    code = main(
        [
            "sim",
            "--example",
            "circle",
            "--out",
            str(tmp_path / "run"),
            "--track-out",
            str(tmp_path / "no" / "such" / "t.csv"),
        ]
    )
    assert code == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "--track-out" in err[0]
    assert not (tmp_path / "run").exists()  # refused before anything was created
