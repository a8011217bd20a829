"""``pixelpath calibrate drive`` against the virtual lab (DDS): the excitation manoeuvre goes through
the runtime (the command schedule), the robot ends at rest, and the calibration is close to the lab
camera's exact model. Also: an unreachable serial port at start is one line, exit 2, nothing sent."""

from __future__ import annotations

import os
import random
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("cv2")
pytest.importorskip("cyclonedds")

from tests.live.test_e2e import CAMERA, _env, _free_port, _lab_here, _truth, _zero_heard

SRC = str(Path(__file__).resolve().parents[2] / "src")


@pytest.mark.slow
def test_calibrate_drive_on_the_lab_recovers_the_camera(tmp_path: Path) -> None:
    from pixelpath.calibration import speed_map_error
    from pixelpath.io.calibration_json import read_calibration
    from pixelpath.io.live_config import read_live_config
    from pixelpath.live.config import lab_image_model

    port = _free_port()
    config = tmp_path / "lab.toml"
    config.write_text(
        f'[camera]\nsource = "http://127.0.0.1:{port}/stream.mjpg"\nfps = 30.0\n'
        '[calibration]\npath = "calibration.json"\n'  # not there yet: what drive writes
        "[markers]\nsize_m = 0.12\nbody_radius_m = 0.12\n"
        '[[robots]]\nname = "ada"\nmarker_id = 1\n'
        f'link = {{ kind = "dds", namespace = "ada", domain_id = {random.randint(1, 200)} }}\n'
        f"[lab]\nfps = 30.0\n[lab.camera]\n{CAMERA.replace('tilt_deg = 0.0', 'tilt_deg = 10.0')}"
    )
    with _lab_here(config, port):
        proc = subprocess.run(
            [
                sys.executable,
                "-m",
                "pixelpath.cli",
                "calibrate",
                "drive",
                str(config),
                "--robot",
                "ada",
                "--radius-m",
                "0.5",
                "--duration",
                "5",
                "--out",
                str(tmp_path / "calibration.json"),
                "--track-out",
                str(tmp_path / "track.csv"),
                "--quiet",
            ],
            capture_output=True,
            text=True,
            env=_env(),
            timeout=90,
        )
    assert proc.returncode == 0, proc.stderr
    assert _zero_heard(_truth(tmp_path / "truth.csv"))  # ended by zero, not by silence
    cal = read_calibration(tmp_path / "calibration.json")
    exact = lab_image_model(read_live_config(config))
    err = speed_map_error(cal.model, exact, (640, 480))
    print(
        f"calibrate drive: true speed-map error {100 * err.work_area:.2f} % work area, "
        f"{100 * err.full_image:.2f} % whole image; {cal.valid_samples} of {cal.samples} rows"
    )
    assert err.work_area < 0.03 and err.full_image < 0.05
    rows = (tmp_path / "track.csv").read_text().splitlines()
    assert rows[0] == "t_s,u_px,v_px,speed_mps,turn_radps" and len(rows) > 100
    speeds = np.array([float(r.split(",")[3]) for r in rows[1:]])
    assert speeds.max() > 0.05 and speeds[-1] == 0.0


def test_an_unreachable_serial_port_is_exit_2_one_line_nothing_sent(tmp_path: Path) -> None:
    pytest.importorskip("serial")
    import cv2

    frames = tmp_path / "frames"
    frames.mkdir()
    cv2.imwrite(str(frames / "f000.png"), np.full((48, 64, 3), 255, np.uint8))
    (tmp_path / "live.toml").write_text(
        '[camera]\nsource = "frames"\n[calibration]\nsource = "lab"\n'
        '[[robots]]\nname = "ada"\nmarker_id = 1\n'
        f'link = {{ kind = "serial", port = "{tmp_path / "no-such-tty"}" }}\n'
        '[[robots]]\nname = "bob"\nmarker_id = 2\nlink = { kind = "log" }\n[lab]\n'
    )
    proc = subprocess.run(
        [sys.executable, "-m", "pixelpath.cli", "run", str(tmp_path / "live.toml")],
        capture_output=True,
        text=True,
        env={**os.environ, "PYTHONPATH": SRC},
        timeout=60,
    )
    assert proc.returncode == 2
    assert proc.stderr.count("\n") == 1, proc.stderr
    assert "robots.ada.link" in proc.stderr and "no-such-tty" in proc.stderr
    assert "bob v=" not in proc.stderr  # nothing sent, not even on the links that did open
    assert not (tmp_path / "run.mcap").exists()
