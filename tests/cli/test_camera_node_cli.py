"""``pixelpath camera-node`` and ``pixelpath run`` on a camera network: bad input is one line and
exit 2, with nothing opened that would need closing."""

from __future__ import annotations

import socket
from pathlib import Path

import pytest

from pixelpath.cli import main

EXAMPLE = Path(__file__).resolve().parents[2] / "examples" / "lab" / "lab_network.toml"


def _closed_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def _one_line(capsys: pytest.CaptureFixture[str]) -> str:
    err = capsys.readouterr().err.strip()
    assert err.startswith("pixelpath: error: ") and "\n" not in err, err
    return err


def test_an_unknown_camera_is_refused(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["camera-node", str(EXAMPLE), "--camera", "top"]) == 2
    assert "--camera: must be one of left, middle, right, got 'top'" in _one_line(capsys)


def test_a_config_without_cameras_is_refused(capsys: pytest.CaptureFixture[str]) -> None:
    single = EXAMPLE.parent / "lab_zenoh.toml"
    assert main(["camera-node", str(single), "--camera", "left"]) == 2
    assert "the config has no camera network" in _one_line(capsys)


def test_a_camera_that_cannot_be_opened_is_one_line(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    pytest.importorskip("cv2")
    port = _closed_port()
    config = tmp_path / "net.toml"
    config.write_text(EXAMPLE.read_text().replace("8093", str(port)))
    assert main(["camera-node", str(config), "--camera", "middle", "--quiet"]) == 2
    assert f"127.0.0.1:{port}/middle/stream.mjpg" in _one_line(capsys)


def test_recording_a_network_is_refused_before_anything_opens(
    capsys: pytest.CaptureFixture[str], tmp_path: Path
) -> None:
    assert main(["run", str(EXAMPLE), "--record", str(tmp_path / "x.mcap")]) == 2
    assert "recording a camera network is not supported yet" in _one_line(capsys)


def test_the_help_names_the_controller(capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(SystemExit) as e:
        main(["camera-node", "--help"])
    assert e.value.code == 0
    text = " ".join(capsys.readouterr().out.split())
    assert "'pixelpath run LIVE.toml', the controller" in text and "--camera NAME" in text
