"""The DDS link on loopback: a plain ROS 2-style subscriber (its own IDL classes, not pixelpath's)
receives the Twist values exactly, on ROS 2's topic and type names."""

# (no `from __future__ import annotations`: Cyclone DDS reads the IDL fields from the annotations)

import random
import threading
import time
from dataclasses import dataclass
from typing import Any

import pytest

cyclonedds = pytest.importorskip("cyclonedds")

from cyclonedds.core import DDSException, Listener, Policy, Qos  # noqa: E402
from cyclonedds.domain import Domain, DomainParticipant  # noqa: E402
from cyclonedds.idl import IdlStruct  # noqa: E402
from cyclonedds.idl.types import float64, int32, uint32  # noqa: E402
from cyclonedds.sub import DataReader  # noqa: E402
from cyclonedds.topic import Topic  # noqa: E402
from cyclonedds.util import duration  # noqa: E402

from pixelpath.links import LinkActuator, LinkTiming, RobotStatus, scalar_command  # noqa: E402
from pixelpath.links.cdr import twist_cdr, twist_stamped_cdr  # noqa: E402
from pixelpath.links.dds import DdsCommandListener, DdsLink, dds_config_xml  # noqa: E402
from pixelpath.live.config import DdsLinkConfig  # noqa: E402

LOOPBACK = dds_config_xml("127.0.0.1")


# A ROS 2 subscriber's view of the wire, written here independently of pixelpath.links.dds.
@dataclass
class Vector3(IdlStruct, typename="geometry_msgs::msg::dds_::Vector3_"):
    x: float64
    y: float64
    z: float64


@dataclass
class Twist(IdlStruct, typename="geometry_msgs::msg::dds_::Twist_"):
    linear: Vector3
    angular: Vector3


@dataclass
class Time(IdlStruct, typename="builtin_interfaces::msg::dds_::Time_"):
    sec: int32
    nanosec: uint32


@dataclass
class Header(IdlStruct, typename="std_msgs::msg::dds_::Header_"):
    stamp: Time
    frame_id: str


@dataclass
class TwistStamped(IdlStruct, typename="geometry_msgs::msg::dds_::TwistStamped_"):
    header: Header
    twist: Twist


@dataclass
class RobotState(IdlStruct, typename="pixelpath_msgs::msg::dds_::RobotState_"):
    header: Header
    name: str
    u_px: float64
    v_px: float64
    heading_img_rad: float64
    state: str
    speed_mps: float64
    turn_radps: float64


def domain_id() -> int:
    return random.randint(1, 200)


class Subscriber:
    """rclcpp's default subscription QoS: reliable, volatile, keep-last 10."""

    def __init__(self, domain: int, topic: str, kind: Any) -> None:
        try:
            self._domain: Any = Domain(domain, LOOPBACK)
        except DDSException:  # already made in this process (by the other subscriber)
            self._domain = None
        self.participant = DomainParticipant(domain)
        qos = Qos(
            Policy.Reliability.Reliable(duration(milliseconds=100)),
            Policy.Durability.Volatile,
            Policy.History.KeepLast(10),
        )
        self.topic = Topic(self.participant, topic, kind, qos=qos)
        self.samples: list[Any] = []
        self._lock = threading.Lock()

        def on_data(reader: Any) -> None:
            with self._lock:
                self.samples.extend(s for s in reader.take(N=100) if isinstance(s, kind))

        self.reader = DataReader(
            self.participant, self.topic, qos=qos, listener=Listener(on_data_available=on_data)
        )

    def wait(self, n: int, timeout_s: float = 5.0) -> list[Any]:
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            with self._lock:
                if len(self.samples) >= n:
                    return list(self.samples)
            time.sleep(0.01)
        with self._lock:
            return list(self.samples)


def wait_matched(link: DdsLink, timeout_s: float = 5.0) -> None:
    deadline = time.monotonic() + timeout_s
    while link.matched_subscribers() < 1 and time.monotonic() < deadline:
        time.sleep(0.01)
    assert link.matched_subscribers() >= 1


def test_ros2_subscriber_receives_twist_exactly() -> None:
    d = domain_id()
    sub = Subscriber(d, "rt/cmd_vel", Twist)
    assert sub.topic.typename == "geometry_msgs::msg::dds_::Twist_"
    link = DdsLink.from_config(DdsLinkConfig.model_validate({"kind": "dds", "domain_id": d}), "ada")
    try:
        assert link.topic == "rt/cmd_vel"
        wait_matched(link)
        values = [(0.1, 0.0), (0.123456789, -1.25), (0.0, 2.0)]
        for v, w in values:
            link.send(scalar_command(v, w))
        got = sub.wait(3)
    finally:
        link.close()
    assert [(s.linear.x, s.angular.z) for s in got] == values
    assert all((s.linear.y, s.linear.z, s.angular.x, s.angular.y) == (0, 0, 0, 0) for s in got)
    # the bytes on the wire are what pixelpath's own CDR writer produces (Zenoh sends these)
    assert got[1].serialize() == twist_cdr(0.123456789, -1.25)


def test_namespace_twist_stamped_and_state() -> None:
    d = domain_id()
    sub = Subscriber(d, "rt/tb3_0/cmd_vel", TwistStamped)
    states = Subscriber(d, "rt/tb3_0/pixelpath/state", RobotState)
    cfg = DdsLinkConfig.model_validate(
        {
            "kind": "dds",
            "domain_id": d,
            "namespace": "/tb3_0",
            "twist_stamped": True,
            "frame_id": "base_link",
        }
    )
    link = DdsLink.from_config(cfg, "tb3")
    try:
        wait_matched(link)
        t0 = time.time()
        link.send(scalar_command(0.3, 0.5))
        link.publish_state(RobotStatus(1.0, (320.0, 240.0), 0.5, "running", 0.3, 0.5))
        (msg,) = sub.wait(1)
        (state,) = states.wait(1)
    finally:
        link.close()
    assert (msg.twist.linear.x, msg.twist.angular.z, msg.header.frame_id) == (0.3, 0.5, "base_link")
    stamp = msg.header.stamp.sec + msg.header.stamp.nanosec * 1e-9
    assert abs(stamp - t0) < 1.0
    assert msg.serialize() == twist_stamped_cdr(0.3, 0.5, stamp, "base_link")
    assert (state.name, state.u_px, state.v_px, state.state) == ("tb3", 320.0, 240.0, "running")


def test_keep_alive_through_the_actuator_and_the_lab_listener() -> None:
    d = domain_id()
    heard: list[tuple[float, float]] = []
    listener = DdsCommandListener(
        "rt/ada/cmd_vel", lambda v, w: heard.append((v, w)), domain_id=d, config=LOOPBACK
    )
    link = DdsLink("rt/ada/cmd_vel", domain_id=d, config=LOOPBACK)
    act = LinkActuator({"ada": link}, LinkTiming(rate_hz=50.0, stop_repeat_s=0.2))
    try:
        wait_matched(link)
        act.stop_all()
        time.sleep(0.1)
    finally:
        act.close()
        listener.close()
    assert len(heard) >= 10 and set(heard) == {(0.0, 0.0)}


def test_other_configuration_for_the_same_domain_is_refused() -> None:
    from pixelpath.errors import ConfigError

    d = domain_id()
    link = DdsLink("rt/a/cmd_vel", domain_id=d, config=LOOPBACK)
    try:
        with pytest.raises(ConfigError, match=f"domain {d} is already used"):
            DdsLink("rt/b/cmd_vel", domain_id=d, config=dds_config_xml("127.0.0.1", ["127.0.0.2"]))
    finally:
        link.close()


def test_state_bytes_match_cyclone() -> None:
    from pixelpath.links.cdr import robot_state_cdr

    msg = RobotState(
        Header(Time(1, 500_000_000), "image"), "ada", 10.0, 20.0, 0.5, "running", 0.2, 0.1
    )
    assert msg.serialize() == robot_state_cdr(1.5, "ada", (10.0, 20.0), 0.5, "running", 0.2, 0.1)


def test_require_subscriber_fails_the_link_when_the_robot_goes_away() -> None:
    d = domain_id()
    cfg = DdsLinkConfig.model_validate(
        {"kind": "dds", "domain_id": d, "require_subscriber": True, "robot_timeout_s": 0.2}
    )
    link = DdsLink.from_config(cfg)
    listener = DdsCommandListener("rt/cmd_vel", lambda v, w: None, domain_id=d, config=LOOPBACK)
    try:
        assert link.healthy() == (True, "")  # nothing matched yet: the robot may come later
        wait_matched(link)
        assert link.healthy() == (True, "")
        listener.close()
        deadline = time.monotonic() + 3.0
        while link.healthy()[0] and time.monotonic() < deadline:
            time.sleep(0.02)
        ok, reason = link.healthy()
    finally:
        listener.close()
        link.close()
    assert not ok and reason.startswith("rt/cmd_vel: no subscriber for 0.2")
