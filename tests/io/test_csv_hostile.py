"""Issue 9 §2/§5: hostile CSV inputs give one ConfigError line (never a traceback), and numbers are
plain ASCII decimals."""

from __future__ import annotations

import os
from pathlib import Path

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from pixelpath.errors import ConfigError
from pixelpath.io.track_csv import read_motion_track, read_point_pairs

HEADER = "t_s,u_px,v_px,speed_mps,turn_radps\n"
GOOD = HEADER + "0,1,2,0.3,0\n0.5,1.5,2,0.3,0\n"


@pytest.mark.parametrize(
    ("cell", "message"),
    [
        ("1_0", "not a plain decimal number: '1_0'"),
        ("１２", "not a plain decimal number"),
        ("+7", r"not a plain decimal number: '\+7'"),
        ("0x10", "not a plain decimal number"),
        ("inf", "not a plain decimal number"),
        ("1e300", r"out of range \(\|value\| <= 1e\+12\)"),
        ("-1e13", "out of range"),
    ],
)
def test_strict_number_syntax(tmp_path: Path, cell: str, message: str) -> None:
    """Issue 9: ``1_0``, full-width digits and ``+7`` were read as numbers; 1e300 crashed later."""
    path = tmp_path / "t.csv"
    path.write_text(HEADER + f"0,1,2,0.3,0\n0.5,{cell},2,0.3,0\n", encoding="utf-8")
    with pytest.raises(ConfigError, match=f"t.csv: line 3, column u_px: {message}"):
        read_motion_track(path)


@pytest.mark.parametrize("text", ["-1.5", "2.", ".5", "1e-3", "3E+2", "007"])
def test_plain_numbers_are_read(tmp_path: Path, text: str) -> None:
    path = tmp_path / "t.csv"
    path.write_text(HEADER + f"0,1,2,0.3,0\n0.5,{text},2,0.3,0\n")
    assert read_motion_track(path).position_px[1, 0] == float(text)


@pytest.mark.parametrize(
    ("data", "message"),
    [
        (GOOD.encode("utf-16"), r"line 1: not UTF-8 text \(UTF-16\?\)"),
        (GOOD.encode() + b"1,\xff,2,0.3,0\n", "not UTF-8 text"),
        (GOOD.encode() + b"1,1,2,0.3,0\x00\n", "line 4, column turn_radps: not a plain decimal"),
        (
            GOOD.encode() + b"1," + b"9" * 200_000 + b",2,0.3,0\n",
            "line 4: not a valid CSV row .field larger",
        ),
        (b"t_s," + b"x" * 100_000 + b"\n", "a cell of 100000 characters"),
    ],
)
def test_bad_bytes_are_one_line_errors(tmp_path: Path, data: bytes, message: str) -> None:
    path = tmp_path / "t.csv"
    path.write_bytes(data)
    with pytest.raises(ConfigError, match=message) as info:
        read_motion_track(path)
    assert "\n" not in str(info.value) and len(str(info.value)) < 200


def test_only_regular_files_are_read(tmp_path: Path) -> None:
    with pytest.raises(ConfigError, match="not a regular file"):
        read_motion_track(tmp_path)
    fifo = tmp_path / "fifo.csv"
    os.mkfifo(fifo)
    with pytest.raises(ConfigError, match="not a regular file"):
        read_point_pairs(fifo)  # would block forever if opened
    with pytest.raises(ConfigError, match="not a regular file"):
        read_motion_track("/dev/zero")


@settings(
    max_examples=300, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture]
)
@given(
    st.one_of(
        st.binary(max_size=300),
        st.lists(
            st.one_of(
                st.sampled_from(["0", "1.5", "-2", "", "nan", "1e300", "１", "+1", "1_0", "x"]),
                st.text(max_size=8),
            ),
            min_size=5,
            max_size=25,
        ).map(
            lambda cells: (
                HEADER + "\n".join(",".join(cells[i : i + 5]) for i in range(0, len(cells), 5))
            ).encode("utf-8", "surrogatepass")
        ),
    )
)
def test_csv_byte_fuzz_never_raises_anything_but_config_errors(tmp_path: Path, data: bytes) -> None:
    """CSV bytes: every outcome is a value or a ConfigError of one short line."""
    path = tmp_path / "fuzz.csv"
    path.write_bytes(data)
    for reader in (read_motion_track, read_point_pairs):
        try:
            reader(path)
        except ConfigError as exc:
            assert "\n" not in str(exc) and len(str(exc)) < 300


@pytest.mark.parametrize("target", ["/proc/pixelpath-test.json", "/sys/pixelpath-test.json"])
def test_unwritable_outputs_are_one_line_exit_2(
    tmp_path: Path, target: str, capsys: pytest.CaptureFixture[str]
) -> None:
    """Issue 9 §2: a missing or permission-denied output folder gave a traceback (exit 1)."""
    from pixelpath.cli import main

    pts = tmp_path / "p.csv"
    pts.write_text("u_px,v_px,x_m,y_m\n100,100,0,0\n1000,100,3,0\n1000,600,3,2\n100,600,0,2\n")
    assert main(["calibrate", "points", str(pts), "--out", target, "--quiet"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "cannot write" in err[0] and "Traceback" not in err[0]
    assert main(["calibrate", "points", str(pts), "--out", str(tmp_path), "--quiet"]) == 2
    assert "is a directory" in capsys.readouterr().err


@pytest.mark.parametrize(
    ("argv", "message"),
    [
        (["calibrate", "motion", "t.csv", "--window-s", "1e308"], "--window-s: must be in"),
        (["calibrate", "points", "t.csv", "--scale-px", "1e-300"], "--scale-px: must be in"),
        (["calibrate", "points", "t.csv", "--image-size", "100000x100001"], "--image-size"),
        (["track", "12345678901234567890", "--out", "o"], "camera index: must be an integer"),
        (["track", "x", "--fps", "1e308"], "--fps: must be > 0 and <= 1e6"),
        (["track", "x", "--max-frames", "１２"], "--max-frames: must be an integer"),
    ],
)
def test_absurd_flags_are_one_line_exit_2(
    argv: list[str], message: str, capsys: pytest.CaptureFixture[str]
) -> None:
    from pixelpath.cli import main

    try:
        code = main(argv)
    except SystemExit as exc:
        code = int(exc.code or 0)
    assert code == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and message in err[0] and len(err[0]) < 300


def test_image_header_claiming_10_gigapixels_is_refused(tmp_path: Path) -> None:
    """Issue 9 §4: a 2.7 MB PNG claiming 30000x30000 took 6.5 GB to decode."""
    import struct
    import zlib

    from pixelpath.errors import VisionError
    from pixelpath.vision.sources import _check_image_header

    def chunk(kind: bytes, data: bytes) -> bytes:
        crc = zlib.crc32(kind + data) & 0xFFFFFFFF
        return struct.pack(">I", len(data)) + kind + data + struct.pack(">I", crc)

    png = b"\x89PNG\r\n\x1a\n" + chunk(
        b"IHDR", struct.pack(">IIBBBBB", 100_000, 100_000, 8, 0, 0, 0, 0)
    )
    png += chunk(b"IDAT", zlib.compress(b"\x00" * 10)) + chunk(b"IEND", b"")
    path = tmp_path / "huge.png"
    path.write_bytes(png)
    with pytest.raises(VisionError, match="image too large"):
        _check_image_header(path)
