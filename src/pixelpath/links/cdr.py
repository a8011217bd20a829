"""CDR bytes of the ROS 2 messages pixelpath sends, without any middleware library.

ROS 2 puts messages on the wire as OMG CDR (XCDR1, little endian): a 4-byte encapsulation header
``00 01 00 00`` and the fields in order, each aligned to its own size counted from the end of the
header. ``geometry_msgs/msg/Twist`` is six float64 (``linear.x, y, z, angular.x, y, z``); a
``TwistStamped`` puts a ``std_msgs/msg/Header`` (``int32 sec, uint32 nanosec, string frame_id``)
first. The DDS link gets the same bytes from Cyclone DDS; the Zenoh link (whose peers, the
zenoh-bridge-ros2dds and rmw_zenoh, carry raw CDR) and the lab use these functions. A test checks
them against Cyclone DDS's serializer.

Examples
--------
>>> data = twist_cdr(0.25, -1.5)
>>> data[:4].hex(), len(data)
('00010000', 52)
>>> parse_twist_cdr(data)
(0.25, -1.5)
"""

from __future__ import annotations

import math
import struct

from pixelpath.errors import TransportError

__all__ = [
    "CDR_LE_HEADER",
    "parse_twist_cdr",
    "parse_twist_stamped_cdr",
    "robot_state_cdr",
    "twist_cdr",
    "twist_stamped_cdr",
]

#: The XCDR1 little-endian encapsulation header.
CDR_LE_HEADER = b"\x00\x01\x00\x00"
_TWIST = struct.Struct("<6d")


def _string(buf: bytearray, text: str) -> None:
    raw = text.encode("utf-8") + b"\x00"
    _align(buf, 4)
    buf += struct.pack("<I", len(raw))
    buf += raw


def _align(buf: bytearray, n: int) -> None:
    body = len(buf) - 4
    buf += b"\x00" * (-body % n)


def twist_cdr(speed_mps: float, turn_radps: float) -> bytes:
    """``geometry_msgs/msg/Twist`` with ``linear.x = speed_mps``, ``angular.z = turn_radps``."""
    return CDR_LE_HEADER + _TWIST.pack(float(speed_mps), 0.0, 0.0, 0.0, 0.0, float(turn_radps))


def _header(buf: bytearray, stamp_s: float, frame_id: str) -> None:
    sec = math.floor(stamp_s)
    nanosec = min(round((stamp_s - sec) * 1e9), 999_999_999)
    buf += struct.pack("<iI", sec, nanosec)
    _string(buf, frame_id)


def twist_stamped_cdr(
    speed_mps: float, turn_radps: float, stamp_s: float, frame_id: str = ""
) -> bytes:
    """``geometry_msgs/msg/TwistStamped`` (``header.stamp`` from ``stamp_s``, seconds since the epoch)."""
    buf = bytearray(CDR_LE_HEADER)
    _header(buf, stamp_s, frame_id)
    _align(buf, 8)
    buf += _TWIST.pack(float(speed_mps), 0.0, 0.0, 0.0, 0.0, float(turn_radps))
    return bytes(buf)


def robot_state_cdr(
    stamp_s: float,
    name: str,
    position_px: tuple[float, float],
    heading_img_rad: float,
    state: str,
    speed_mps: float,
    turn_radps: float,
) -> bytes:
    """``pixelpath_msgs::msg::dds_::RobotState_`` (the IDL is in ``docs/live.md``)."""
    buf = bytearray(CDR_LE_HEADER)
    _header(buf, stamp_s, "image")
    _string(buf, name)
    _align(buf, 8)
    buf += struct.pack("<3d", float(position_px[0]), float(position_px[1]), float(heading_img_rad))
    _string(buf, state)
    _align(buf, 8)
    buf += struct.pack("<2d", float(speed_mps), float(turn_radps))
    return bytes(buf)


def _check_header(data: bytes, what: str) -> None:
    if len(data) < 4 or data[:2] != b"\x00\x01":
        raise TransportError(f"{what}: not little-endian CDR (header {data[:4].hex() or 'empty'})")


def parse_twist_cdr(data: bytes) -> tuple[float, float]:
    """``(linear.x, angular.z)`` of a CDR ``Twist``; :class:`TransportError` if malformed."""
    _check_header(data, "Twist")
    if len(data) != 4 + _TWIST.size:
        raise TransportError(f"Twist: must be {4 + _TWIST.size} bytes, got {len(data)}")
    v = _TWIST.unpack_from(data, 4)
    return v[0], v[5]


def parse_twist_stamped_cdr(data: bytes) -> tuple[float, float, float, str]:
    """``(linear.x, angular.z, stamp_s, frame_id)`` of a CDR ``TwistStamped``."""
    _check_header(data, "TwistStamped")
    try:
        sec, nanosec, n = struct.unpack_from("<iII", data, 4)
        frame = data[16 : 16 + n - 1].decode("utf-8")
        off = 16 + n
        off += -(off - 4) % 8
        if len(data) != off + _TWIST.size:
            raise TransportError(
                f"TwistStamped: must be {off + _TWIST.size} bytes, got {len(data)}"
            )
        v = _TWIST.unpack_from(data, off)
    except (struct.error, UnicodeDecodeError) as exc:
        raise TransportError(f"TwistStamped: malformed ({exc})") from None
    return v[0], v[5], sec + nanosec * 1e-9, frame
