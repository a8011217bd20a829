"""The camera bus: the frame message's format, its rejection of bad samples, and a loopback
publisher/subscriber pair over Zenoh (free port, scouting off)."""

from __future__ import annotations

import json
import math
import socket
import threading
import time

import pytest
from hypothesis import given
from hypothesis import strategies as st

from pixelpath.errors import TransportError
from pixelpath.links.camera_bus import (
    FORMAT,
    CameraFrameMessage,
    ClockOffset,
    MeasuredMarker,
    decode_frame,
    encode_frame,
    frames_key,
)

finite = st.floats(allow_nan=False, allow_infinity=False, width=64)


def _msg(**kw: object) -> CameraFrameMessage:
    base: dict[str, object] = dict(
        camera="left",
        node="abc",
        seq=3,
        t_capture_s=12.5,
        t_sent_s=12.51,
        image_size_px=(640, 360),
        measurements=(MeasuredMarker("ada", 320.25, 180.5, 0.5),),
        processing_s=0.002,
    )
    base.update(kw)
    return CameraFrameMessage(**base)  # type: ignore[arg-type]


@given(u=finite, v=finite, t=finite, heading=finite | st.just(math.nan))
def test_a_message_reads_back_exactly(u: float, v: float, t: float, heading: float) -> None:
    m = _msg(t_capture_s=t, measurements=(MeasuredMarker("ada", u, v, heading),))
    back = decode_frame(encode_frame(m), camera="left")
    assert back.t_capture_s == t
    (mk,) = back.measurements
    assert (mk.u_px, mk.v_px) == (u, v)
    assert mk.heading_img_rad == heading or (math.isnan(heading) and math.isnan(mk.heading_img_rad))


def test_non_finite_positions_are_never_sent() -> None:
    m = _msg(measurements=(MeasuredMarker("ada", math.nan, 1.0), MeasuredMarker("bob", 1.0, 2.0)))
    doc = json.loads(encode_frame(m))
    assert [x["robot"] for x in doc["measurements"]] == ["bob"]


def _doc(**kw: object) -> bytes:
    d = json.loads(encode_frame(_msg()))
    for k, v in kw.items():
        if v is ...:
            d.pop(k)
        else:
            d[k] = v
    return json.dumps(d).encode()


@pytest.mark.parametrize(
    ("payload", "says"),
    [
        (b"\xff\xfe", "not JSON"),
        (b"{not json", "not JSON"),
        (b"[1, 2]", "expected a JSON object"),
        (b'{"format": "other"}', "format: expected"),
        (_doc(version=2), "version: expected 1, got 2"),
        (_doc(camera="right"), "'right' on the key of camera 'left'"),
        (_doc(camera=""), "camera: expected a name"),
        (_doc(seq=-1), "seq: expected an integer >= 0"),
        (_doc(seq=True), "seq: expected an integer"),
        (_doc(t_capture_s="1.0"), "t_capture_s: expected a finite number"),
        (_doc(t_sent_s=...), "t_sent_s: expected a finite number"),
        (_doc(image_size_px=[640]), "image_size_px: expected two integers"),
        (_doc(measurements={}), "measurements: expected a list"),
        (_doc(measurements=[1]), "measurements[0]: expected an object"),
        (
            _doc(measurements=[{"robot": "ada", "u_px": 1e999, "v_px": 1}]),
            "u_px: expected a finite",
        ),
        (_doc(measurements=[{"robot": "ada", "u_px": 1, "v_px": None}]), "v_px: expected a finite"),
        (_doc(measurements=[{"u_px": 1, "v_px": 2}]), "measurements[0].robot: expected a name"),
        (b"[" * 100_000 + b"]" * 100_000, "not JSON"),
        (b" " * 1_000_001, "more than"),
    ],
)
def test_a_bad_sample_is_a_one_line_transport_error(payload: bytes, says: str) -> None:
    with pytest.raises(TransportError) as e:
        decode_frame(payload, camera="left")
    assert says in str(e.value)
    assert "\n" not in str(e.value) and len(str(e.value)) <= 300


def test_the_clock_offset_is_the_smallest_delay_of_the_recent_samples() -> None:
    c = ClockOffset(window=3)
    for sent, arrival in ((0.0, 100.003), (1.0, 101.001), (2.0, 102.002), (3.0, 103.004)):
        c.add(sent_s=sent, arrival_s=arrival)
    assert c.offset_s == pytest.approx(100.001)
    c.add(sent_s=4.0, arrival_s=104.005)  # the 1 ms sample left the window
    assert c.offset_s == pytest.approx(100.002)
    c.reset()
    assert math.isnan(c.offset_s)


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def test_frames_cross_loopback_and_a_bad_sample_is_counted_not_fatal() -> None:
    zenoh = pytest.importorskip("zenoh")
    from pixelpath.links.camera_bus import FramePublisher, FrameSubscriber
    from pixelpath.links.zenoh import session_config

    endpoint = f"tcp/127.0.0.1:{_free_port()}"
    got: list[tuple[CameraFrameMessage, float]] = []
    arrived = threading.Event()

    def on_frame(msg: CameraFrameMessage, arrival_s: float) -> None:
        got.append((msg, arrival_s))
        if len(got) >= 3:
            arrived.set()

    sub = FrameSubscriber(endpoint, "test", ["left"], on_frame)
    pub = FramePublisher(endpoint, "test", "left")
    rogue = zenoh.open(session_config("peer", connect=[endpoint]))
    try:
        deadline = time.monotonic() + 10
        while not pub.matched():
            assert time.monotonic() < deadline, "the publisher never matched"
            time.sleep(0.02)
        rogue_pub = rogue.declare_publisher(frames_key("test", "left"))
        time.sleep(0.2)
        rogue_pub.put(b'{"format": "%s", "version": 9}' % FORMAT.encode())
        rogue_pub.put(b"garbage")
        for k in range(3):
            pub.publish(10.0 + k, (640, 360), (MeasuredMarker("ada", 1.0 + k, 2.0),))
        assert arrived.wait(10)
        deadline = time.monotonic() + 5
        while sub.rejected < 2 and time.monotonic() < deadline:
            time.sleep(0.02)
    finally:
        rogue.close()
        pub.close()
        sub.close()
    assert [m.seq for m, _ in got] == [0, 1, 2]
    assert [m.measurements[0].u_px for m, _ in got] == [1.0, 2.0, 3.0]
    assert all(m.node == got[0][0].node and m.camera == "left" for m, _ in got)
    assert all(arr >= m.t_sent_s for m, arr in got)  # one machine: one monotonic clock
    assert sub.rejected == 2 and sub.last_error is not None


def test_a_node_started_before_the_controller_joins_it_and_rejoins_a_restarted_one() -> None:
    pytest.importorskip("zenoh")
    from pixelpath.links.camera_bus import FramePublisher, FrameSubscriber

    endpoint = f"tcp/127.0.0.1:{_free_port()}"
    pub = FramePublisher(endpoint, "test", "left")  # nobody listens yet: Zenoh keeps trying
    stop = threading.Event()

    def frames() -> None:
        while not stop.is_set():
            pub.publish(time.monotonic(), (640, 360), ())
            time.sleep(0.02)

    thread = threading.Thread(target=frames, daemon=True)
    thread.start()
    waits = []
    try:
        for _ in range(2):  # the controller starts, then restarts
            got = threading.Event()
            sub = FrameSubscriber(endpoint, "test", ["left"], lambda m, a, e=got: e.set())
            started = time.monotonic()
            try:
                assert got.wait(20), "no frame reached the controller"
                waits.append(time.monotonic() - started)
            finally:
                sub.close()
            time.sleep(0.3)
    finally:
        stop.set()
        thread.join(timeout=2)
        pub.close()
    print(
        f"first frame after the controller started: {waits[0]:.2f} s, restarted: {waits[1]:.2f} s"
    )
