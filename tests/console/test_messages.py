"""The console's messages: strict commands, one typed error for anything else."""

from __future__ import annotations

import json
import math

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from pixelpath.console.messages import (
    FRAME_HEADER,
    EmergencyStop,
    MessageError,
    SetPath,
    frame_header,
    parse_command,
)


def test_valid_commands() -> None:
    cmd = parse_command('{"type": "set_path", "robot": "ada", "waypoints_px": [[1, 2.5]], "id": 3}')
    assert isinstance(cmd, SetPath) and cmd.waypoints_px == [(1.0, 2.5)] and cmd.id == 3
    assert isinstance(parse_command('{"type": "emergency_stop"}'), EmergencyStop)
    assert parse_command('{"type": "go", "robot": 2}').robot == 2  # type: ignore[union-attr]


@pytest.mark.parametrize(
    "text",
    [
        '{"type": "go", "robot": true}',
        '{"type": "stop"}',
        '{"type": "ack", "frame_id": -1}',
        '{"type": "preview", "robot": "a", "waypoints_px": []}',
        '{"type": "preview", "robot": "a", "waypoints_px": [[1, 2, 3]]}',
        '{"type": "go", "robot": "' + "x" * 65 + '"}',
        '{"type": "go", "id": "7"}',
        '"go"',
        "",
    ],
)
def test_invalid_commands(text: str) -> None:
    with pytest.raises(MessageError) as exc:
        parse_command(text)
    assert exc.value.code == "bad_message"
    reply = exc.value.reply()
    assert reply["type"] == "error" and "\n" not in reply["message"]


json_values = st.recursive(
    st.none() | st.booleans() | st.floats() | st.integers() | st.text(max_size=20),
    lambda inner: (
        st.lists(inner, max_size=4) | st.dictionaries(st.text(max_size=12), inner, max_size=4)
    ),
    max_leaves=20,
)


@settings(max_examples=100, deadline=None)
@given(
    st.dictionaries(
        st.sampled_from(["type", "robot", "waypoints_px", "id", "start", "frame_id", "x"]),
        json_values | st.sampled_from(["go", "preview", "set_path", "ack", "reset"]),
    )
)
def test_any_object_is_a_command_or_one_typed_error(data: dict[str, object]) -> None:
    try:
        text = json.dumps(data)
    except ValueError:
        return
    try:
        parse_command(text)
    except MessageError as exc:
        assert exc.code == "bad_message" and exc.message and len(exc.message) <= 300


def test_frame_header() -> None:
    head = frame_header(2**32 + 5, 1.5, 1e12, 1e12 + 1, 1e12 + 7.5, 1e12 + 8)
    assert len(head) == FRAME_HEADER.size == 48
    assert FRAME_HEADER.unpack(head) == (b"PPF2", 5, 1.5, 1e12, 1e12 + 1, 1e12 + 7.5, 1e12 + 8)
    unknown = FRAME_HEADER.unpack(frame_header(1, 0.0, 5.0))
    assert unknown[3] == 5.0 and all(math.isnan(x) for x in unknown[4:])


def test_compressed_image_reads_foxglove_messages() -> None:
    foxglove = pytest.importorskip("foxglove")
    from foxglove.messages import CompressedImage, Timestamp

    from pixelpath.console.replay import compressed_image

    msg = CompressedImage(
        timestamp=Timestamp(sec=12, nsec=345_000_000),
        frame_id="camera",
        data=b"\xff\xd8jpeg",
        format="jpeg",
    )
    t, data = compressed_image(msg.encode())
    assert t == pytest.approx(12.345) and data == b"\xff\xd8jpeg"
    assert foxglove is not None
    from pixelpath.errors import ConfigError

    with pytest.raises(ConfigError, match="truncated"):
        compressed_image(msg.encode()[:-3])
