"""CDR encoding of the ROS 2 messages: round trips, alignment, malformed input refused."""

from __future__ import annotations

import struct

import pytest
from hypothesis import given
from hypothesis import strategies as st

from pixelpath.errors import TransportError
from pixelpath.links.cdr import (
    parse_twist_cdr,
    parse_twist_stamped_cdr,
    robot_state_cdr,
    twist_cdr,
    twist_stamped_cdr,
)

finite = st.floats(allow_nan=False, allow_infinity=False)


@given(finite, finite)
def test_twist_round_trip(v: float, w: float) -> None:
    data = twist_cdr(v, w)
    assert data[:4] == b"\x00\x01\x00\x00" and len(data) == 52
    assert parse_twist_cdr(data) == (v, w)


@given(finite, finite, st.floats(0, 2e9), st.text(max_size=20))
def test_twist_stamped_round_trip(v: float, w: float, stamp: float, frame: str) -> None:
    data = twist_stamped_cdr(v, w, stamp, frame)
    got = parse_twist_stamped_cdr(data)
    assert got[:2] == (v, w) and got[3] == frame
    assert got[2] == pytest.approx(stamp, abs=1e-6)
    assert (len(data) - 4) % 8 == 0  # the doubles are 8-aligned after the header


def test_malformed_is_refused() -> None:
    with pytest.raises(TransportError, match="not little-endian CDR"):
        parse_twist_cdr(b"\x00\x00\x00\x00" + bytes(48))
    with pytest.raises(TransportError, match="must be 52 bytes, got 20"):
        parse_twist_cdr(twist_cdr(1, 2)[:20])
    with pytest.raises(TransportError, match="TwistStamped"):
        parse_twist_stamped_cdr(twist_cdr(1, 2))


def test_state_layout() -> None:
    data = robot_state_cdr(1.5, "ada", (10.0, 20.0), 0.5, "running", 0.2, 0.1)
    # header: sec, nanosec, "image\0" (len 6) -> 18 bytes; name "ada\0" at 20 -> 28; doubles at 32
    assert struct.unpack_from("<iI", data, 4) == (1, 500_000_000)
    assert struct.unpack_from("<3d", data, 4 + 32) == (10.0, 20.0, 0.5)
