"""The ``pixelpath`` command line: outputs of ``sim``, exit codes, one-line errors."""

from __future__ import annotations

import csv
import json
import os
import struct
import subprocess
import sys
import zlib
from pathlib import Path

import numpy as np
import pytest

from pixelpath.cli import main
from pixelpath.io.outputs import MARKER

METRIC_KEYS = {
    "status",
    "duration_s",
    "rms_error_px",
    "max_error_px",
    "convergence_time_s",
    "rms_error_after_convergence_px",
    "max_error_after_convergence_px",
    "final_error_px",
    "saturated_fraction",
    "max_speed_mps",
    "max_turn_radps",
    "format_version",
    # documented in docs/outputs.md as well
    "frames",
    "measurement_fraction",
}
TRACE_HEADER = [
    "t_s",
    "robot",
    "x_m",
    "y_m",
    "heading_rad",
    "u_px",
    "v_px",
    "u_meas_px",
    "v_meas_px",
    "u_ref_px",
    "v_ref_px",
    "speed_mps",
    "turn_radps",
    "error_px",
]

SHORT = """
[reference]
kind = "circle"
radius_px = 120

[sensing]
dropout = 0.3
lost_after_s = 0.5

[run]
duration_s = 4
seed = 3
"""


def _check_png(path: Path) -> tuple[int, int]:
    """A structurally valid PNG: signature, chunks with correct CRCs, IHDR first, IEND last."""
    data = path.read_bytes()
    assert data[:8] == b"\x89PNG\r\n\x1a\n"
    pos, chunks = 8, []
    while pos < len(data):
        (length,) = struct.unpack(">I", data[pos : pos + 4])
        kind = data[pos + 4 : pos + 8]
        body = data[pos + 8 : pos + 8 + length]
        (crc,) = struct.unpack(">I", data[pos + 8 + length : pos + 12 + length])
        assert zlib.crc32(kind + body) == crc, kind
        chunks.append((kind, body))
        pos += 12 + length
    assert pos == len(data)
    assert chunks[0][0] == b"IHDR" and chunks[-1][0] == b"IEND"
    assert any(k == b"IDAT" for k, _ in chunks)
    width, height = struct.unpack(">II", chunks[0][1][:8])
    return width, height


def _one_line_error(err: str) -> str:
    lines = err.strip().splitlines()
    assert len(lines) == 1, err
    assert "Traceback" not in err
    assert lines[0].startswith("pixelpath: error: "), err
    return lines[0]


@pytest.fixture(scope="module")
def circle_run(tmp_path_factory: pytest.TempPathFactory) -> tuple[int, Path, str]:
    out = tmp_path_factory.mktemp("circle") / "out"
    import contextlib
    import io

    buf = io.StringIO()
    with contextlib.redirect_stdout(buf):
        code = main(["sim", "--example", "circle", "--out", str(out)])
    return code, out, buf.getvalue()


def test_sim_example_writes_the_documented_files(circle_run: tuple[int, Path, str]) -> None:
    code, out, stdout = circle_run
    assert code == 0
    assert sorted(p.name for p in out.iterdir() if p.name != MARKER) == sorted(
        ["metrics.json", "trace.csv", "camera.json", "path.png", "speeds.png", "error.png"]
    )
    assert "RMS error after convergence" in stdout and "wrote" in stdout
    metrics = json.loads((out / "metrics.json").read_text())
    assert set(metrics) >= METRIC_KEYS
    assert metrics["format_version"] == 1 and metrics["status"] == "completed"
    assert metrics["duration_s"] == pytest.approx(60.0)
    assert metrics["frames"] == 1800
    assert metrics["convergence_time_s"] < 15.0 and metrics["rms_error_after_convergence_px"] <= 0.4
    with (out / "trace.csv").open(newline="") as fh:
        rows = list(csv.reader(fh))
    assert rows[0] == TRACE_HEADER
    assert len(rows) == 1 + metrics["frames"]
    assert {r[1] for r in rows[1:]} == {"robot"}
    body = np.array([r[:1] + r[2:] for r in rows[1:]], dtype=float)  # no empty cells: no dropout
    assert body[-1, 0] == pytest.approx(60.0 - 1 / 30)
    assert np.sqrt(np.mean(body[:, -1] ** 2)) == pytest.approx(metrics["rms_error_px"], rel=1e-12)
    camera = json.loads((out / "camera.json").read_text())
    assert camera["format_version"] == 1
    assert (camera["width_px"], camera["height_px"]) == (1280, 720)
    assert np.array(camera["ground_to_image"]).shape == (3, 3)
    assert camera["pinhole"] == {
        "focal_px": 1000.0,
        "height_m": 3.0,
        "tilt_deg": 20.0,
        "yaw_deg": 10.0,
        "roll_deg": 2.0,
    }
    for name in ("path.png", "speeds.png", "error.png"):
        w, h = _check_png(out / name)
        assert w > 200 and h > 200
    assert not [
        p for p in out.iterdir() if p.name.startswith(".") and p.name != MARKER
    ]  # no temporary files left


def test_dropped_frames_are_empty_cells_and_default_out_dir(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    (tmp_path / "short.toml").write_text(SHORT)
    monkeypatch.chdir(tmp_path)
    assert main(["sim", "short.toml", "--quiet"]) == 0
    assert capsys.readouterr().out == ""  # --quiet
    out = tmp_path / "pixelpath-out" / "short"  # the default output directory
    with (out / "trace.csv").open(newline="") as fh:
        rows = list(csv.reader(fh))
    header, body = rows[0], rows[1:]
    assert header == TRACE_HEADER
    iu, iv = header.index("u_meas_px"), header.index("v_meas_px")
    dropped = [r for r in body if r[iu] == ""]
    assert 0.15 * len(body) < len(dropped) < 0.45 * len(body)
    assert all(r[iv] == "" for r in dropped)
    for r in body:  # only the measurement cells are ever empty
        assert all(cell != "" for i, cell in enumerate(r) if i not in (iu, iv))
    metrics = json.loads((out / "metrics.json").read_text())
    assert metrics["measurement_fraction"] == pytest.approx(1 - len(dropped) / len(body))
    assert metrics["duration_s"] == pytest.approx(4.0)


@pytest.mark.parametrize(
    ("args_fn", "expected"),
    [
        (
            lambda d: ["sim", str(d / "bad.toml"), "--out", str(d / "o")],
            "reference.radius_px: must be > 0, got -3",
        ),
        (lambda d: ["sim", "--out", str(d / "o")], "give a SCENARIO.toml or --example NAME"),
        (
            lambda d: ["sim", str(d / "bad.toml"), "--example", "circle", "--out", str(d / "o")],
            "exactly one",
        ),
        (
            lambda d: ["sim", str(d / "missing.toml"), "--out", str(d / "o")],
            "no such scenario file",
        ),
        (
            lambda d: ["sim", str(d / "nan.toml"), "--out", str(d / "o")],
            "sensing.noise_px: must be a finite number",
        ),
        (lambda d: ["sim", str(d / "broken.toml"), "--out", str(d / "o")], "invalid TOML"),
    ],
    ids=["negative-radius", "neither", "both", "missing-file", "nan", "malformed"],
)
def test_bad_inputs_exit_2_with_one_line(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], args_fn: object, expected: str
) -> None:
    (tmp_path / "bad.toml").write_text('[reference]\nkind = "circle"\nradius_px = -3\n')
    (tmp_path / "nan.toml").write_text('[reference]\nkind = "circle"\n[sensing]\nnoise_px = nan\n')
    (tmp_path / "broken.toml").write_text("[reference\n")
    code = main(args_fn(tmp_path))  # type: ignore[operator]
    captured = capsys.readouterr()
    assert code == 2
    line = _one_line_error(captured.err)
    assert expected in line
    assert not (tmp_path / "o").exists()  # nothing written on bad input


def test_out_pointing_at_a_file_is_refused_and_the_file_kept(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    target = tmp_path / "results"
    target.write_bytes(b"precious\n")
    before = target.stat()
    assert main(["sim", "--example", "circle", "--out", str(target)]) == 2
    line = _one_line_error(capsys.readouterr().err)
    assert "--out" in line and "not a directory" in line
    assert target.read_bytes() == b"precious\n"
    assert target.stat().st_mtime_ns == before.st_mtime_ns
    assert sorted(p.name for p in tmp_path.iterdir()) == ["results"]


def test_argparse_errors_exit_2(capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(SystemExit) as info:
        main(["sim", "--example", "nope"])
    assert info.value.code == 2
    _one_line_error(capsys.readouterr().err)
    with pytest.raises(SystemExit) as info:
        main(["sim", "--frobnicate"])
    assert info.value.code == 2
    _one_line_error(capsys.readouterr().err)
    assert main([]) == 2  # no command: help, exit 2
    assert "usage" in capsys.readouterr().out.lower()


def _run(args: list[str], cwd: Path) -> subprocess.CompletedProcess[str]:
    env = {**os.environ, "PYTHONWARNINGS": "error"}
    return subprocess.run(
        [sys.executable, "-m", "pixelpath.cli", *args],
        cwd=cwd,
        capture_output=True,
        text=True,
        timeout=120,
        env=env,
    )


def test_subprocess_exit_codes_and_stderr(tmp_path: Path) -> None:
    (tmp_path / "bad.toml").write_text('[reference]\nkind = "circle"\nradius_px = -3\n')
    bad = _run(["sim", "bad.toml", "--out", "o"], tmp_path)
    assert bad.returncode == 2
    line = _one_line_error(bad.stderr)
    assert line == "pixelpath: error: bad.toml: reference.radius_px: must be > 0, got -3"
    assert bad.stdout == ""
    nothing = _run(["sim"], tmp_path)
    assert nothing.returncode == 2
    _one_line_error(nothing.stderr)
    unknown = _run(["sim", "--example", "nope"], tmp_path)
    assert unknown.returncode == 2
    _one_line_error(unknown.stderr)
    assert not (tmp_path / "o").exists()
