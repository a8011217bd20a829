"""ROS 2 over DDS with Cyclone DDS: ``geometry_msgs/msg/Twist`` on ``<namespace>/cmd_vel``.

No ROS installation is needed: the messages are IDL structs with ROS 2's DDS names
(``geometry_msgs::msg::dds_::Twist_``, topic ``rt/<namespace>/cmd_vel``), serialized as CDR (XCDR1),
with the QoS of rclcpp's default subscriber (``rmw_qos_profile_default``: reliable, volatile,
keep-last 10) — a reliable, volatile writer matches both reliable and best-effort subscribers, so a
TurtleBot's ``/cmd_vel`` (diff_drive_controller, turtlebot3_node) just works. Each robot's state
goes out on ``rt/<namespace>/pixelpath/state`` (``pixelpath_msgs::msg::dds_::RobotState_``, IDL
in ``docs/live.md``).

Every participant gets an explicit domain id and an explicit configuration built from the link's
table (by default unicast on 127.0.0.1, no multicast), never Cyclone's default of the first
non-loopback interface with multicast. Links of one process share one participant per domain.

``cyclonedds`` is imported when a link is made; without it the error names
``pip install "pixelpath[dds]"``.
"""

from __future__ import annotations

import contextlib
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any
from xml.sax.saxutils import quoteattr

from pixelpath.errors import ConfigError, TransportError
from pixelpath.links.base import RobotStatus, SubscriberWatch
from pixelpath.records import Command

if TYPE_CHECKING:
    from pixelpath.live.config import DdsLinkConfig

__all__ = [
    "STATE_TYPE_NAME",
    "TWIST_STAMPED_TYPE_NAME",
    "TWIST_TYPE_NAME",
    "DdsCommandListener",
    "DdsLink",
    "dds_config_xml",
    "require_cyclonedds",
]

TWIST_TYPE_NAME = "geometry_msgs::msg::dds_::Twist_"
TWIST_STAMPED_TYPE_NAME = "geometry_msgs::msg::dds_::TwistStamped_"
STATE_TYPE_NAME = "pixelpath_msgs::msg::dds_::RobotState_"


def require_cyclonedds() -> Any:
    """The ``cyclonedds`` module, or :class:`ConfigError` naming the extra to install."""
    try:
        import cyclonedds
        import cyclonedds.domain
    except ImportError:
        raise ConfigError(
            'link.kind = "dds" needs Cyclone DDS: pip install "pixelpath[dds]"'
        ) from None
    return cyclonedds


def dds_config_xml(interface: str = "127.0.0.1", peers: list[str] | None = None) -> str:
    """A Cyclone DDS configuration: one interface, unicast discovery of ``peers``, no multicast.

    >>> "AllowMulticast>false" in dds_config_xml()
    True
    """
    peer_xml = "".join(f"<Peer address={quoteattr(p)}/>" for p in (peers or [interface]))
    return (
        '<CycloneDDS><Domain id="any"><General><Interfaces>'
        f'<NetworkInterface address={quoteattr(interface)} multicast="false"/>'
        "</Interfaces><AllowMulticast>false</AllowMulticast></General>"
        "<Discovery><ParticipantIndex>auto</ParticipantIndex>"
        "<MaxAutoParticipantIndex>100</MaxAutoParticipantIndex>"
        f"<Peers>{peer_xml}</Peers></Discovery></Domain></CycloneDDS>"
    )


def _config_of(cfg: DdsLinkConfig) -> str:
    return (
        cfg.config if cfg.config is not None else dds_config_xml(cfg.interface, cfg.peers or None)
    )


# ---------------------------------------------------------------------- IDL types (made lazily)
_TYPES: dict[str, Any] = {}


def _types() -> dict[str, Any]:
    """The IDL classes, defined on first use (``cyclonedds`` is optional)."""
    if _TYPES:
        return _TYPES
    require_cyclonedds()
    from pixelpath.links import _dds_types as m

    _TYPES.update(
        Vector3=m.Vector3_,
        Twist=m.Twist_,
        Time=m.Time_,
        Header=m.Header_,
        TwistStamped=m.TwistStamped_,
        RobotState=m.RobotState_,
    )
    return _TYPES


def _stamp(t_s: float) -> Any:
    sec = int(t_s)
    return _types()["Time"](sec, min(round((t_s - sec) * 1e9), 999_999_999))


# ---------------------------------------------------------------------- shared participants
@dataclass
class _Participant:
    domain: Any
    participant: Any
    config: str
    users: int = 0


_PARTICIPANTS: dict[int, _Participant] = {}
_PLOCK = threading.Lock()


def _acquire(domain_id: int, config: str) -> Any:
    require_cyclonedds()
    from cyclonedds.core import DDSException
    from cyclonedds.domain import Domain, DomainParticipant

    with _PLOCK:
        entry = _PARTICIPANTS.get(domain_id)
        if entry is None:
            try:
                try:
                    domain: Any = Domain(domain_id, config)
                except DDSException:
                    # the domain already exists in this process (made outside pixelpath, e.g. a
                    # test's own subscriber): join it with its configuration
                    domain = None
                participant = DomainParticipant(domain_id)
            except DDSException as exc:
                raise TransportError(
                    f"dds: cannot create domain {domain_id}: {exc}"[:300].replace("\n", " ")
                ) from None
            entry = _PARTICIPANTS[domain_id] = _Participant(domain, participant, config)
        elif entry.config != config:
            raise ConfigError(
                f"domain_id: domain {domain_id} is already used in this process with another "
                "configuration (give every link of one domain the same interface/peers/config)"
            )
        entry.users += 1
        return entry.participant


def _delete(entity: Any) -> None:
    """Delete a Cyclone DDS entity now (not whenever the garbage collector gets to it), so that
    its peers see it go at once."""
    if entity is not None:
        with contextlib.suppress(Exception):
            entity.__del__()


def _release(domain_id: int) -> None:
    with _PLOCK:
        entry = _PARTICIPANTS.get(domain_id)
        if entry is None:
            return
        entry.users -= 1
        if entry.users <= 0:
            del _PARTICIPANTS[domain_id]
            _delete(entry.participant)


def _ros_qos() -> Any:
    from cyclonedds.core import Policy, Qos
    from cyclonedds.util import duration

    return Qos(
        Policy.Reliability.Reliable(duration(milliseconds=100)),
        Policy.Durability.Volatile,
        Policy.History.KeepLast(10),
    )


# ---------------------------------------------------------------------- the link
class DdsLink:
    """One robot's ``cmd_vel`` writer (and state writer) on a DDS domain.

    Parameters
    ----------
    topic : str
        DDS topic of the commands, e.g. ``rt/cmd_vel`` or ``rt/tb3_0/cmd_vel``.
    domain_id : int
    config : str
        Cyclone DDS XML configuration (or URI) of the domain.
    stamped : bool
        Send ``TwistStamped`` (``header.stamp`` the wall clock, ``header.frame_id``) instead of
        ``Twist``.
    state_topic : str or None
        Where the robot's :class:`~pixelpath.links.base.RobotStatus` goes; None: not published.
    name : str
        The robot's name (in the state messages).
    """

    def __init__(
        self,
        topic: str,
        *,
        domain_id: int,
        config: str,
        stamped: bool = False,
        frame_id: str = "",
        state_topic: str | None = None,
        name: str = "",
        require_subscriber_s: float | None = None,
    ) -> None:
        types = _types()
        from cyclonedds.pub import DataWriter
        from cyclonedds.topic import Topic

        self.topic = topic
        self.domain_id = domain_id
        self.stamped = stamped
        self.frame_id = frame_id
        self.name = name
        self._failure: str | None = None
        self._closed = False
        self._lock = threading.Lock()
        self._watch = (
            None if require_subscriber_s is None else SubscriberWatch(require_subscriber_s, topic)
        )
        participant = _acquire(domain_id, config)
        try:
            qos = _ros_qos()
            kind = types["TwistStamped"] if stamped else types["Twist"]
            self._writer: Any = DataWriter(
                participant, Topic(participant, topic, kind, qos=qos), qos=qos
            )
            self._state_writer: Any = None
            if state_topic is not None:
                st = Topic(participant, state_topic, types["RobotState"], qos=qos)
                self._state_writer = DataWriter(participant, st, qos=qos)
        except Exception as exc:
            _release(domain_id)
            raise TransportError(f"dds: cannot create the writer of {topic}: {exc}"[:300]) from None

    @classmethod
    def from_config(cls, cfg: DdsLinkConfig, name: str = "") -> DdsLink:
        """The link of a ``kind = "dds"`` table."""
        from pixelpath.live.config import dds_topic

        return cls(
            dds_topic(cfg),
            domain_id=cfg.domain_id,
            config=_config_of(cfg),
            stamped=cfg.twist_stamped,
            frame_id=cfg.frame_id,
            state_topic=dds_topic(cfg, "pixelpath/state") if cfg.publish_state else None,
            name=name,
            require_subscriber_s=cfg.robot_timeout_s if cfg.require_subscriber else None,
        )

    def message(self, speed_mps: float, turn_radps: float) -> Any:
        """The IDL value sent for a command."""
        t = _types()
        twist = t["Twist"](t["Vector3"](speed_mps, 0.0, 0.0), t["Vector3"](0.0, 0.0, turn_radps))
        if not self.stamped:
            return twist
        return t["TwistStamped"](t["Header"](_stamp(time.time()), self.frame_id), twist)

    def send(self, command: Command) -> None:
        msg = self.message(float(command.speed_mps), float(command.turn_radps))
        with self._lock:
            if self._closed:
                raise TransportError(f"dds: {self.topic}: link closed")
            try:
                self._writer.write(msg)
            except Exception as exc:
                self._failure = f"dds: {self.topic}: write failed: {exc}"[:200]
                raise TransportError(self._failure) from None

    def matched_subscribers(self) -> int:
        """How many readers currently match the command writer."""
        with self._lock:
            if self._closed:
                return 0
            status: Any = self._writer.get_publication_matched_status  # untyped in cyclonedds
            return int(status().current_count)

    def healthy(self) -> tuple[bool, str]:
        if self._failure is None and self._watch is not None:
            self._failure = self._watch.check(self.matched_subscribers() > 0, time.monotonic())
        return (False, self._failure) if self._failure is not None else (True, "")

    def publish_state(self, status: RobotStatus) -> None:
        if self._state_writer is None:
            return
        t = _types()
        msg = t["RobotState"](
            t["Header"](_stamp(time.time()), "image"),
            self.name,
            status.position_px[0],
            status.position_px[1],
            status.heading_img_rad,
            status.state,
            status.speed_mps,
            status.turn_radps,
        )
        with self._lock:
            if not self._closed:
                self._state_writer.write(msg)

    def close(self) -> None:
        with self._lock:
            if self._closed:
                return
            self._closed = True
            _delete(self._writer)
            _delete(self._state_writer)
            self._writer = None
            self._state_writer = None
        _release(self.domain_id)


# ---------------------------------------------------------------------- the far end (the lab)
class DdsCommandListener:
    """A ``cmd_vel`` subscriber (the robot's side; the virtual lab uses it).

    Each command received calls ``on_command(speed_mps, turn_radps)`` from Cyclone's listener
    thread. Subscribes with rclcpp's default QoS (reliable, volatile, keep-last 10).
    """

    def __init__(
        self,
        topic: str,
        on_command: Callable[[float, float], None],
        *,
        domain_id: int,
        config: str,
        stamped: bool = False,
    ) -> None:
        types = _types()
        from cyclonedds.core import Listener
        from cyclonedds.sub import DataReader
        from cyclonedds.topic import Topic

        self.topic = topic
        self.domain_id = domain_id
        self._stamped = stamped
        self._on_command = on_command
        participant = _acquire(domain_id, config)
        kind = types["TwistStamped"] if stamped else types["Twist"]
        qos = _ros_qos()

        def on_data_available(reader: Any) -> None:
            for sample in reader.take(N=100):
                if not isinstance(sample, kind):
                    continue  # an InvalidSample: the writer went away
                twist = sample.twist if self._stamped else sample
                self._on_command(float(twist.linear.x), float(twist.angular.z))

        try:
            self._reader: Any = DataReader(
                participant,
                Topic(participant, topic, kind, qos=qos),
                qos=qos,
                listener=Listener(on_data_available=on_data_available),  # type: ignore[no-untyped-call]
            )
        except Exception as exc:
            _release(domain_id)
            raise TransportError(f"dds: cannot subscribe to {topic}: {exc}"[:300]) from None
        self._closed = False

    @classmethod
    def from_config(
        cls, cfg: DdsLinkConfig, on_command: Callable[[float, float], None]
    ) -> DdsCommandListener:
        from pixelpath.live.config import dds_topic

        return cls(
            dds_topic(cfg),
            on_command,
            domain_id=cfg.domain_id,
            config=_config_of(cfg),
            stamped=cfg.twist_stamped,
        )

    def close(self) -> None:
        if self._closed:
            return
        self._closed = True
        with contextlib.suppress(Exception):
            self._reader.set_listener(None)
        _delete(self._reader)
        self._reader = None
        _release(self.domain_id)
