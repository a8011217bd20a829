"""ROS 2 commands over Zenoh: the CDR ``Twist`` on the key expressions ROS 2's Zenoh users read.

Two key formats (``docs/live.md`` has the mapping):

* ``bridge`` — what ``zenoh-bridge-ros2dds`` routes: the ROS name without its leading slash,
  ``cmd_vel`` or ``<namespace>/cmd_vel``, prefixed by the robot bridge's own ``namespace`` option
  when it has one (``key_prefix``). The payload is the raw CDR message (header and body), which the
  bridge writes on the robot's DDS ``rt/<...>/cmd_vel`` unchanged;
* ``rmw_zenoh`` — what ROS 2 nodes using ``rmw_zenoh_cpp`` subscribe to:
  ``<domain_id>/<namespace>/cmd_vel/geometry_msgs::msg::dds_::Twist_/RIHS01_<type hash>``, the same
  CDR payload, and the 33-byte attachment rmw_zenoh writes (sequence number, source timestamp and a
  16-byte publisher gid).

Sessions are explicit: peer (or client) mode, multicast and gossip scouting off unless asked, the
link's ``connect``/``listen`` endpoints. Links of one process with the same session settings share
one session. ``eclipse-zenoh`` is imported when a link is made; without it the error names
``pip install "pixelpath[zenoh]"``.
"""

from __future__ import annotations

import contextlib
import json
import os
import struct
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

from pixelpath.errors import ConfigError, TransportError
from pixelpath.links.base import RobotStatus, SubscriberWatch
from pixelpath.links.cdr import (
    parse_twist_cdr,
    parse_twist_stamped_cdr,
    robot_state_cdr,
    twist_cdr,
    twist_stamped_cdr,
)
from pixelpath.live.config import ros_name
from pixelpath.records import Command

if TYPE_CHECKING:
    from pixelpath.live.config import ZenohLinkConfig

__all__ = [
    "TYPE_HASHES",
    "ZenohCommandListener",
    "ZenohLink",
    "key_expression",
    "require_zenoh",
    "rmw_zenoh_attachment",
    "session_config",
]

#: The RIHS01 type hashes (REP 2011) of the messages, as rmw_zenoh puts them in key expressions.
TYPE_HASHES = {
    "geometry_msgs::msg::dds_::Twist_": (
        "RIHS01_9c45bf16fe0983d80e3cfe750d6835843d265a9a6c46bd2e609fcddde6fb8d2a"
    ),
    "geometry_msgs::msg::dds_::TwistStamped_": (
        "RIHS01_5f0fcd4f81d5d06ad9b4c4c63e3ea51b82d6ae4d0558f1d475229b1121db6f64"
    ),
}


def require_zenoh() -> Any:
    """The ``zenoh`` module, or :class:`ConfigError` naming the extra to install."""
    try:
        import zenoh
    except ImportError:
        raise ConfigError(
            'link.kind = "zenoh" needs Eclipse Zenoh: pip install "pixelpath[zenoh]"'
        ) from None
    return zenoh


def key_expression(cfg: ZenohLinkConfig, name: str | None = None) -> str:
    """The key expression of the link's topic (or of ``name`` under its namespace).

    >>> from pixelpath.live.config import ZenohLinkConfig
    >>> cfg = ZenohLinkConfig(kind="zenoh", namespace="tb3_0", listen=["tcp/127.0.0.1:7447"])
    >>> key_expression(cfg)
    'tb3_0/cmd_vel'
    >>> key_expression(cfg.model_copy(update={"key_format": "rmw_zenoh"}))[:60]
    '0/tb3_0/cmd_vel/geometry_msgs::msg::dds_::Twist_/RIHS01_9c45'
    """
    topic = ros_name(cfg.namespace, cfg.topic if name is None else name)
    if cfg.key_format == "bridge":
        return ros_name(cfg.key_prefix, topic)
    kind = (
        "geometry_msgs::msg::dds_::TwistStamped_"
        if cfg.twist_stamped
        else "geometry_msgs::msg::dds_::Twist_"
    )
    return f"{cfg.domain_id}/{topic}/{kind}/{TYPE_HASHES[kind]}"


def rmw_zenoh_attachment(sequence_number: int, timestamp_ns: int, gid: bytes) -> bytes:
    """rmw_zenoh's attachment: int64 sequence number, int64 source timestamp [ns since the epoch],
    then the 16-byte gid as a length-prefixed sequence (``0x10`` + 16 bytes); 33 bytes.

    >>> len(rmw_zenoh_attachment(1, 0, bytes(16)))
    33
    """
    if len(gid) != 16:
        raise ConfigError(f"gid: must be 16 bytes, got {len(gid)}")
    return struct.pack("<qq", sequence_number, timestamp_ns) + b"\x10" + gid


def session_config(
    mode: str = "peer",
    *,
    connect: list[str] | tuple[str, ...] = (),
    listen: list[str] | tuple[str, ...] = (),
    scouting: bool = False,
) -> Any:
    """A ``zenoh.Config`` with exactly these settings (nothing left to Zenoh's defaults that reaches
    the network: scouting off unless asked, only the given endpoints)."""
    zenoh = require_zenoh()
    conf = zenoh.Config()
    flag = "true" if scouting else "false"
    try:
        conf.insert_json5("mode", json.dumps(mode))
        conf.insert_json5("scouting/multicast/enabled", flag)
        conf.insert_json5("scouting/gossip/enabled", flag)
        conf.insert_json5("connect/endpoints", json.dumps(list(connect)))
        conf.insert_json5("listen/endpoints", json.dumps(list(listen)))
    except Exception as exc:
        raise ConfigError(f"zenoh: invalid session settings: {exc}"[:300]) from None
    return conf


# ---------------------------------------------------------------------- shared sessions
@dataclass
class _Session:
    session: Any
    users: int = 0


_SESSIONS: dict[str, _Session] = {}
_SLOCK = threading.Lock()


def _acquire(mode: str, connect: list[str], listen: list[str], scouting: bool) -> tuple[str, Any]:
    zenoh = require_zenoh()
    key = json.dumps([mode, sorted(connect), sorted(listen), scouting])
    with _SLOCK:
        entry = _SESSIONS.get(key)
        if entry is None:
            conf = session_config(mode, connect=connect, listen=listen, scouting=scouting)
            try:
                entry = _SESSIONS[key] = _Session(zenoh.open(conf))
            except Exception as exc:
                where = ", ".join([*listen, *connect]) or "scouting"
                raise TransportError(
                    f"zenoh: cannot open a {mode} session on {where}: {exc}"[:300].replace(
                        "\n", " "
                    )
                ) from None
        entry.users += 1
        return key, entry.session


def _release(key: str) -> None:
    with _SLOCK:
        entry = _SESSIONS.get(key)
        if entry is None:
            return
        entry.users -= 1
        if entry.users <= 0:
            del _SESSIONS[key]
            with contextlib.suppress(Exception):  # closed all the same
                entry.session.close()


# ---------------------------------------------------------------------- the link
class ZenohLink:
    """One robot's command publisher (and state publisher) on a Zenoh session."""

    def __init__(self, cfg: ZenohLinkConfig, name: str = "") -> None:
        self.cfg = cfg
        self.name = name
        self.key = key_expression(cfg)
        self._stamped = cfg.twist_stamped
        self._rmw = cfg.key_format == "rmw_zenoh"
        self._gid = os.urandom(16)
        self._seq = 0
        self._failure: str | None = None
        self._lock = threading.Lock()
        self._closed = False
        self._watch = (
            SubscriberWatch(cfg.robot_timeout_s, self.key) if cfg.require_subscriber else None
        )
        self._session_key, session = _acquire(cfg.mode, cfg.connect, cfg.listen, cfg.scouting)
        try:
            self._pub: Any = session.declare_publisher(self.key)
            self._state_pub: Any = None
            if cfg.publish_state:
                self._state_pub = session.declare_publisher(key_expression_state(cfg))
        except Exception as exc:
            _release(self._session_key)
            raise TransportError(
                f"zenoh: cannot declare a publisher on {self.key}: {exc}"[:300]
            ) from None

    @classmethod
    def from_config(cls, cfg: ZenohLinkConfig, name: str = "") -> ZenohLink:
        return cls(cfg, name)

    def payload(self, speed_mps: float, turn_radps: float) -> bytes:
        """The CDR bytes sent for a command."""
        if self._stamped:
            return twist_stamped_cdr(speed_mps, turn_radps, time.time(), self.cfg.frame_id)
        return twist_cdr(speed_mps, turn_radps)

    def send(self, command: Command) -> None:
        data = self.payload(float(command.speed_mps), float(command.turn_radps))
        with self._lock:
            if self._closed:
                raise TransportError(f"zenoh: {self.key}: link closed")
            try:
                if self._rmw:
                    self._seq += 1
                    att = rmw_zenoh_attachment(self._seq, time.time_ns(), self._gid)
                    self._pub.put(data, attachment=att)
                else:
                    self._pub.put(data)
            except Exception as exc:
                self._failure = f"zenoh: {self.key}: put failed: {exc}"[:200]
                raise TransportError(self._failure) from None

    def matched(self) -> bool:
        """Whether a subscriber currently matches the command key."""
        with self._lock:
            return (not self._closed) and bool(self._pub.matching_status.matching)

    def healthy(self) -> tuple[bool, str]:
        if self._failure is None and self._watch is not None:
            self._failure = self._watch.check(self.matched(), time.monotonic())
        return (False, self._failure) if self._failure is not None else (True, "")

    def publish_state(self, status: RobotStatus) -> None:
        if self._state_pub is None:
            return
        data = robot_state_cdr(
            time.time(),
            self.name,
            status.position_px,
            status.heading_img_rad,
            status.state,
            status.speed_mps,
            status.turn_radps,
        )
        with self._lock:
            if not self._closed:
                self._state_pub.put(data)

    def close(self) -> None:
        with self._lock:
            if self._closed:
                return
            self._closed = True
            for pub in (self._pub, self._state_pub):
                if pub is not None:
                    with contextlib.suppress(Exception):  # the session may already be gone
                        pub.undeclare()
        _release(self._session_key)


def key_expression_state(cfg: ZenohLinkConfig) -> str:
    """Where the robot's state goes: ``[key_prefix/]<namespace>/pixelpath/state`` (bridge form),
    or ``<domain>/<namespace>/pixelpath/state/pixelpath_msgs::msg::dds_::RobotState_/RIHS01_0``."""
    topic = ros_name(cfg.namespace, "pixelpath/state")
    if cfg.key_format == "bridge":
        return ros_name(cfg.key_prefix, topic)
    return f"{cfg.domain_id}/{topic}/pixelpath_msgs::msg::dds_::RobotState_/RIHS01_0"


# ---------------------------------------------------------------------- the far end (the lab)
class ZenohCommandListener:
    """A subscriber to a link's command key (the robot's side; the virtual lab uses it).

    The lab is the link's counterpart: in peer mode it *listens* where the link *connects* and
    connects where it listens; for a link in client mode it is the router the link connects to. Each valid command calls ``on_command(speed_mps, turn_radps)``; a malformed payload
    is counted in :attr:`rejected`.
    """

    def __init__(self, cfg: ZenohLinkConfig, on_command: Callable[[float, float], None]) -> None:
        self.key = key_expression(cfg)
        self.rejected = 0
        stamped = cfg.twist_stamped

        def on_sample(sample: Any) -> None:
            data = bytes(sample.payload.to_bytes())
            try:
                if stamped:
                    v, w, _, _ = parse_twist_stamped_cdr(data)
                else:
                    v, w = parse_twist_cdr(data)
            except TransportError:
                self.rejected += 1
                return
            on_command(v, w)

        if cfg.mode == "client":  # the link's client needs a router where it connects: be it
            self._session_key, session = _acquire("router", [], cfg.connect, cfg.scouting)
        else:
            self._session_key, session = _acquire("peer", cfg.listen, cfg.connect, cfg.scouting)
        try:
            self._sub: Any = session.declare_subscriber(self.key, on_sample)
        except Exception as exc:
            _release(self._session_key)
            raise TransportError(f"zenoh: cannot subscribe to {self.key}: {exc}"[:300]) from None
        self._closed = False

    @classmethod
    def from_config(
        cls, cfg: ZenohLinkConfig, on_command: Callable[[float, float], None]
    ) -> ZenohCommandListener:
        return cls(cfg, on_command)

    def close(self) -> None:
        if self._closed:
            return
        self._closed = True
        with contextlib.suppress(Exception):  # the session may already be gone
            self._sub.undeclare()
        _release(self._session_key)
