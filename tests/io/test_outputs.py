"""Whole outputs or none: staged output folders, checked output paths, SIGTERM."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

import pixelpath.cli.sim as cli_sim
from pixelpath.cli import main
from pixelpath.errors import OutputError
from pixelpath.io.outputs import MARKER, check_output_file, staged_output_dir

SHORT = """
[reference]
kind = "circle"
radius_px = 120
[run]
duration_s = 2
"""


def _scenario(tmp_path: Path, text: str = SHORT) -> Path:
    p = tmp_path / "s.toml"
    p.write_text(text)
    return p


def _leftovers(folder: Path) -> list[str]:
    return sorted(p.name for p in folder.iterdir() if ".partial" in p.name or ".old-" in p.name)


def test_a_failing_rerun_leaves_the_previous_outputs_whole(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "out"
    assert main(["sim", str(_scenario(tmp_path)), "--out", str(out), "--quiet"]) == 0
    before = {p.name: p.read_bytes() for p in out.iterdir()}
    assert MARKER in before and "trace.csv" in before

    def broken(result: object, out_dir: Path) -> list[Path]:
        (out_dir / "path.png").write_bytes(b"half")
        raise OSError(28, "No space left on device")

    monkeypatch.setattr("pixelpath.report.figures.write_figures", broken)
    code = main(["sim", str(_scenario(tmp_path)), "--out", str(out), "--quiet"])
    assert code == 2
    assert "No space left on device" in capsys.readouterr().err
    assert {p.name: p.read_bytes() for p in out.iterdir()} == before
    assert _leftovers(tmp_path) == []


def test_a_folder_of_someone_elses_files_is_refused_before_the_run(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "mine"
    out.mkdir()
    (out / "thesis.tex").write_text("precious")
    started = time.perf_counter()
    assert main(["sim", str(_scenario(tmp_path)), "--out", str(out)]) == 2
    assert time.perf_counter() - started < 5.0
    assert "did not write" in capsys.readouterr().err
    assert sorted(p.name for p in out.iterdir()) == ["thesis.tex"]


def test_a_refused_scenario_creates_no_output_folder(tmp_path: Path) -> None:
    out = tmp_path / "new" / "out"
    bad = _scenario(tmp_path, SHORT.replace("radius_px = 120", "radius_px = -3"))
    assert main(["sim", str(bad), "--out", str(out), "--quiet"]) == 2
    assert not (tmp_path / "new").exists()


@pytest.mark.parametrize("flag", ["--video", "--track-out"])
def test_output_files_are_checked_before_the_run(tmp_path: Path, flag: str) -> None:
    folder = tmp_path / "a_folder"
    folder.mkdir()
    link = tmp_path / "link.csv"
    link.symlink_to(tmp_path / "elsewhere.csv")
    for bad in (folder, link, tmp_path / "missing" / "x.mp4"):
        args = ["sim", str(_scenario(tmp_path)), "--out", str(tmp_path / "o"), flag, str(bad)]
        assert main([*args, "--quiet"]) == 2
    assert not (tmp_path / "o").exists()


def test_check_output_file_refuses_devices_and_links(tmp_path: Path) -> None:
    with pytest.raises(OutputError, match="not a regular file"):
        check_output_file("/dev/null", "--video")
    target = tmp_path / "t"
    target.write_text("x")
    (tmp_path / "l").symlink_to(target)
    with pytest.raises(OutputError, match="symbolic link"):
        check_output_file(tmp_path / "l", "--track-out")
    assert check_output_file(tmp_path / "new.csv", "--track-out") == tmp_path / "new.csv"


def test_staging_removes_everything_on_interrupt(tmp_path: Path) -> None:
    out = tmp_path / "out"
    with pytest.raises(KeyboardInterrupt), staged_output_dir(out) as staging:
        (staging / "a.txt").write_text("a")
        raise KeyboardInterrupt
    assert not out.exists() and list(tmp_path.iterdir()) == []


@pytest.mark.skipif(sys.platform == "win32", reason="POSIX signals")
def test_sigterm_is_handled_like_ctrl_c_and_leaves_nothing_partial(tmp_path: Path) -> None:
    long = _scenario(tmp_path, SHORT.replace("duration_s = 2", "duration_s = 3000"))
    out = tmp_path / "out"
    proc = subprocess.Popen(
        [sys.executable, "-m", "pixelpath.cli", "sim", str(long), "--out", str(out)],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        env={**os.environ, "PYTHONUNBUFFERED": "1"},
    )
    time.sleep(3.0)
    proc.send_signal(signal.SIGTERM)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 143, err
    assert err.strip().splitlines()[-1] == "pixelpath: terminated"
    assert not out.exists()
    assert _leftovers(tmp_path) == []


def test_the_cli_module_keeps_its_imports_lazy() -> None:
    # sim's heavy imports happen inside the command, so --help stays fast
    assert "pixelpath.sim.world" not in vars(cli_sim)
