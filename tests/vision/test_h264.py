"""Written videos are H.264 in MP4 (what browsers play), decode, and keep the frames' own times."""

from __future__ import annotations

import importlib
from pathlib import Path

import numpy as np
import pytest

av = pytest.importorskip("av")

from pixelpath.errors import ConfigError, VisionError  # noqa: E402
from pixelpath.vision._cv import MissingDependencyError  # noqa: E402
from pixelpath.vision.h264 import H264Writer  # noqa: E402


def inspect(path: Path) -> tuple[str, str, int, int, list[float], int]:
    """(codec, pix_fmt, width, height, frame times [s], frames decoded) of a video file."""
    with av.open(str(path)) as c:
        s = c.streams.video[0]
        name, fmt, w, h = s.codec_context.name, s.codec_context.pix_fmt, s.width, s.height
        times = [float(f.time) for f in c.decode(video=0)]
    return name, fmt, w, h, times, len(times)


def test_h264_mp4_with_uneven_times_and_odd_size(tmp_path: Path) -> None:
    path = tmp_path / "v.mp4"
    steps = [0.03, 0.06, 0.09]
    t, times = 5.0, []
    rng = np.random.default_rng(0)
    with H264Writer(path, fps=21.0) as w:
        for k in range(15):
            w.write(rng.integers(0, 255, (121, 161, 3), dtype=np.uint8), t)
            times.append(t - 5.0)
            t += steps[k % 3]
    name, fmt, width, height, got, n = inspect(path)
    assert (name, fmt) == ("h264", "yuv420p")
    assert (width, height) == (162, 122)  # padded to even dimensions
    assert n == 15
    np.testing.assert_allclose(got, times, atol=1e-4)  # played at the source's timing
    head = path.read_bytes()[:4096]
    assert head.find(b"moov") != -1 and head.find(b"moov") < max(head.find(b"mdat"), 4096)


def test_gray_frames_default_times_and_non_increasing_times(tmp_path: Path) -> None:
    path = tmp_path / "g.mp4"
    with H264Writer(path, fps=10.0) as w:
        for k in range(4):
            w.write(np.full((40, 60), 30 * k, np.uint8), 1.0 if k < 2 else None)
    _, _, width, height, times, n = inspect(path)
    assert (width, height, n) == (60, 40, 4)
    assert np.all(np.diff(times) > 0)


def test_writer_errors(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    with pytest.raises(ConfigError, match="video fps must be > 0"):
        H264Writer(tmp_path / "x.mp4", fps=0.0)
    with pytest.raises(VisionError, match="cannot create the video"):
        H264Writer(tmp_path / "missing" / "x.mp4", fps=10.0)
    with H264Writer(tmp_path / "s.mp4", fps=10.0) as w:
        w.write(np.zeros((20, 20, 3), np.uint8))
        with pytest.raises(VisionError, match="differs from the first frame"):
            w.write(np.zeros((30, 20, 3), np.uint8))
    real = importlib.import_module

    def fake(name: str, *args: object) -> object:
        if name == "av":
            raise ImportError("no av")
        return real(name, *args)  # type: ignore[arg-type]

    monkeypatch.setattr(importlib, "import_module", fake)
    with pytest.raises(MissingDependencyError, match=r'pip install "pixelpath\[vision\]"'):
        H264Writer(tmp_path / "y.mp4", fps=10.0)
