"""The live camera: newest frame only, dropped frames counted, clear errors, the frame clock."""

from __future__ import annotations

import socket
import time
from pathlib import Path

import numpy as np
import pytest

from pixelpath.errors import VisionError
from pixelpath.live.camera import CameraStream
from pixelpath.live.sensing import LiveSource
from pixelpath.runtime.clocks import FrameClock, ReplayClock
from pixelpath.scenario.schema import DetectorOptionsConfig

cv2 = pytest.importorskip("cv2")


def _frames(folder: Path, n: int, *, marker_id: int = 3) -> list[tuple[float, float]]:
    """``n`` 640x360 frames with one marker moving right 4 px a frame; its true centres."""
    d = cv2.aruco.getPredefinedDictionary(cv2.aruco.DICT_4X4_50)
    m = cv2.aruco.generateImageMarker(d, marker_id, 80)
    truth = []
    for k in range(n):
        img = np.full((360, 640, 3), 255, np.uint8)
        u = 100 + 4 * k
        img[150:230, u : u + 80] = m[:, :, None]
        cv2.imwrite(str(folder / f"f{k:03d}.png"), img)
        truth.append((u + 39.5, 189.5))  # centre of pixels u .. u + 79
    return truth


def test_folder_played_in_real_time_through_the_clock(tmp_path: Path) -> None:
    truth = _frames(tmp_path, 12)
    cam = CameraStream(str(tmp_path), size_px=(640, 360), rate_hz=40.0)
    clock = FrameClock(cam, deadline_s=0.1)
    source = LiveSource.build(
        clock,
        marker_ids={"ada": 3},
        detector_options=DetectorOptionsConfig(),
        dictionary="DICT_4X4_50",
        image_size_px=(640, 360),
    )
    with cam:
        seen: list[tuple[float, list[float]]] = []
        times = []
        for t in clock.ticks():
            times.append(t)
            reading = source.read(t, np.full((1, 2), np.nan))
            if reading is None:
                break
            (m,) = reading
            assert m.robot == "ada"
            assert m.t_s == pytest.approx(t)  # no latency configured: the loop time is capture time
            seen.append((t, m.position_px.tolist()))
    assert len(seen) == 12
    assert np.allclose([p for _, p in seen], truth, atol=0.5)
    gaps = np.diff([t for t, _ in seen])
    assert np.all(gaps > 0)
    assert float(np.median(gaps)) == pytest.approx(1 / 40, abs=0.006)
    assert cam.stats.dropped == 0
    assert clock.empty_ticks == 1 and times[-1] - times[-2] >= 0.09  # the deadline tick


def test_a_slow_reader_gets_the_newest_frame_and_the_others_count_as_dropped(
    tmp_path: Path,
) -> None:
    _frames(tmp_path, 10)
    with CameraStream(str(tmp_path), rate_hz=100.0) as cam:
        first = cam.wait_newer(-1, 1.0)
        assert first is not None and first.seq == 0
        time.sleep(0.2)  # the whole folder is read meanwhile
        newest = cam.wait_newer(first.seq, 1.0)
        assert newest is not None and newest.seq == 9
        assert cam.wait_newer(newest.seq, 0.05) is None
        assert cam.stats.frames == 10
        assert cam.stats.dropped == 8  # frames 1..8 were replaced unread


def test_the_wrong_size_is_refused(tmp_path: Path) -> None:
    _frames(tmp_path, 1)
    with pytest.raises(VisionError, match=r"size_px is 1280x720, the source delivers 640x360"):
        CameraStream(str(tmp_path), size_px=(1280, 720)).start()


def _closed_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


@pytest.mark.parametrize("source", ["99", "url"])
def test_an_unreachable_camera_fails_at_once_with_one_line(source: str) -> None:
    target = f"http://127.0.0.1:{_closed_port()}/stream.mjpg" if source == "url" else source
    started = time.monotonic()
    with pytest.raises(VisionError, match="cannot open the camera") as info:
        CameraStream(target, read_timeout_s=1.0).start()
    assert "\n" not in str(info.value)
    assert time.monotonic() - started < 3.0


def test_clocks_tick_strictly_and_replay_the_recorded_times() -> None:
    class Feed:
        def __init__(self) -> None:
            self.k = 0

        def wait_newer(self, seq: int, timeout_s: float) -> object:
            self.k += 1
            if self.k % 3 == 0:
                return None

            class F:
                pass

            f = F()
            f.seq, f.t_capture_s = self.k, 100.0  # a frame captured before the previous tick
            return f

    now = iter(np.arange(100.0, 200.0, 0.5).tolist())
    clock = FrameClock(Feed(), deadline_s=0.1, monotonic=lambda: next(now))
    times = []
    for t in clock.ticks():
        times.append(t)
        if len(times) == 7:
            break
    assert np.all(np.diff(times) > 0)
    seen: list[int] = []
    assert list(ReplayClock([0.5, 1.0], on_tick=seen.append).ticks()) == [0.5, 1.0]
    assert seen == [0, 1]


def test_a_frame_overdue_after_its_capture_time_gives_a_frameless_tick_at_the_deadline() -> None:
    """The deadline runs from the previous frame's capture, not from when the loop asked."""
    from types import SimpleNamespace

    fake = {"now": 10.0}
    frames = {0: 10.0, 1: 10.033}  # seq -> capture time; then the camera goes quiet until 10.3
    asked: list[tuple[float, float]] = []

    class Feed:
        def wait_newer(self, seq: int, timeout_s: float) -> object:
            asked.append((fake["now"], timeout_s))
            nxt = seq + 1
            if nxt in frames and frames[nxt] <= fake["now"] + timeout_s:
                fake["now"] = max(fake["now"], frames[nxt]) + 0.004  # 4 ms of processing
                return SimpleNamespace(seq=nxt, t_capture_s=frames[nxt])
            fake["now"] += timeout_s  # waited in vain
            if fake["now"] >= 10.3:
                frames[nxt] = fake["now"]
            return None

    clock = FrameClock(Feed(), deadline_s=0.063, every_s=1 / 30, monotonic=lambda: fake["now"])
    ticks = clock.ticks()
    times = [next(ticks) for _ in range(3)]
    assert times[:2] == pytest.approx([0.0, 0.033])
    # the frame-less tick is at the last capture + the deadline, though the loop asked 4 ms later
    assert times[2] == pytest.approx(0.033 + 0.063) and times[2] - times[1] >= 0.063 - 1e-9
    assert asked[2][1] == pytest.approx(0.063 - 0.004)
    assert clock.frame is None and clock.overdue == 1
    more = [next(ticks) for _ in range(8)]
    assert np.diff([times[2], *more])[:5] == pytest.approx([1 / 30] * 5)  # every period
    assert clock.overdue == 1 and clock.frame is not None  # one episode; the camera came back
    assert clock.gaps_s[0] == pytest.approx(0.033)
