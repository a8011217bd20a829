"""The Zenoh link on loopback (peer mode, scouting off): the CDR Twist on the bridge's and on
rmw_zenoh's key expressions, received by a plain Zenoh subscriber written here."""

from __future__ import annotations

import json
import socket
import struct
import threading
import time
from typing import Any

import pytest

zenoh = pytest.importorskip("zenoh")

from pixelpath.links import LinkActuator, LinkTiming, make_link, scalar_command  # noqa: E402
from pixelpath.links.cdr import parse_twist_cdr, twist_cdr  # noqa: E402
from pixelpath.links.zenoh import ZenohCommandListener, ZenohLink  # noqa: E402
from pixelpath.live.config import ZenohLinkConfig  # noqa: E402


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


class Subscriber:
    """A bare Zenoh peer listening on loopback, recording (key, payload, attachment)."""

    def __init__(self, port: int, key: str) -> None:
        conf = zenoh.Config()
        conf.insert_json5("mode", '"peer"')
        conf.insert_json5("scouting/multicast/enabled", "false")
        conf.insert_json5("scouting/gossip/enabled", "false")
        conf.insert_json5("listen/endpoints", json.dumps([f"tcp/127.0.0.1:{port}"]))
        self.session = zenoh.open(conf)
        self.samples: list[tuple[str, bytes, bytes | None]] = []
        self._lock = threading.Lock()

        def on(sample: Any) -> None:
            att = sample.attachment
            with self._lock:
                self.samples.append(
                    (
                        str(sample.key_expr),
                        sample.payload.to_bytes(),
                        None if att is None else att.to_bytes(),
                    )
                )

        self.sub = self.session.declare_subscriber(key, on)

    def wait(self, n: int, timeout_s: float = 5.0) -> list[tuple[str, bytes, bytes | None]]:
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            with self._lock:
                if len(self.samples) >= n:
                    break
            time.sleep(0.01)
        with self._lock:
            return list(self.samples)

    def close(self) -> None:
        self.sub.undeclare()
        self.session.close()


def wait_matched(link: ZenohLink) -> None:
    deadline = time.monotonic() + 5.0
    while not link.matched() and time.monotonic() < deadline:
        time.sleep(0.01)
    assert link.matched()


def config(port: int, **extra: Any) -> ZenohLinkConfig:
    return ZenohLinkConfig.model_validate(
        {"kind": "zenoh", "connect": [f"tcp/127.0.0.1:{port}"], **extra}
    )


def test_bridge_key_and_raw_cdr() -> None:
    port = free_port()
    sub = Subscriber(port, "**")
    link = make_link("ada", config(port))
    assert isinstance(link, ZenohLink) and link.key == "cmd_vel"
    try:
        wait_matched(link)
        link.send(scalar_command(0.123456789, -1.25))
        got = sub.wait(1)
    finally:
        link.close()
        sub.close()
    key, payload, attachment = got[0]
    assert key == "cmd_vel" and attachment is None
    assert payload == twist_cdr(0.123456789, -1.25)
    assert parse_twist_cdr(payload) == (0.123456789, -1.25)


def test_rmw_zenoh_key_and_attachment() -> None:
    port = free_port()
    sub = Subscriber(port, "**")
    link = ZenohLink(config(port, key_format="rmw_zenoh", namespace="tb3_0", domain_id=3))
    try:
        wait_matched(link)
        t0 = time.time_ns()
        link.send(scalar_command(0.2, 0.0))
        link.send(scalar_command(0.3, 0.0))
        got = [s for s in sub.wait(2) if "cmd_vel" in s[0]]
    finally:
        link.close()
        sub.close()
    assert got[0][0] == (
        "3/tb3_0/cmd_vel/geometry_msgs::msg::dds_::Twist_/"
        "RIHS01_9c45bf16fe0983d80e3cfe750d6835843d265a9a6c46bd2e609fcddde6fb8d2a"
    )
    assert [parse_twist_cdr(s[1]) for s in got] == [(0.2, 0.0), (0.3, 0.0)]
    atts = [s[2] for s in got]
    assert all(a is not None and len(a) == 33 and a[16] == 0x10 for a in atts)
    seqs = [struct.unpack_from("<q", a)[0] for a in atts if a is not None]
    stamps = [struct.unpack_from("<q", a, 8)[0] for a in atts if a is not None]
    assert seqs == [1, 2]
    assert all(abs(s - t0) < 5e9 for s in stamps)
    assert atts[0] is not None and atts[1] is not None and atts[0][17:] == atts[1][17:]  # one gid


def test_lab_listener_hears_the_keep_alive() -> None:
    port = free_port()
    cfg = config(port, namespace="ada")
    heard: list[tuple[float, float]] = []
    listener = ZenohCommandListener(cfg, lambda v, w: heard.append((v, w)))
    link = ZenohLink(cfg)
    act = LinkActuator({"ada": link}, LinkTiming(rate_hz=50.0, stop_repeat_s=0.2))
    try:
        wait_matched(link)
        act.stop_all()
        time.sleep(0.1)
    finally:
        act.close()
        listener.close()
    assert len(heard) >= 10 and set(heard) == {(0.0, 0.0)}
    assert listener.rejected == 0


def test_require_subscriber_fails_the_link_when_the_robot_goes_away() -> None:
    port = free_port()
    cfg = config(port, require_subscriber=True, robot_timeout_s=0.2)
    listener = ZenohCommandListener(cfg, lambda v, w: None)
    link = ZenohLink(cfg)
    try:
        wait_matched(link)
        assert link.healthy() == (True, "")
        listener.close()
        deadline = time.monotonic() + 5.0
        while link.healthy()[0] and time.monotonic() < deadline:
            time.sleep(0.02)
        ok, reason = link.healthy()
    finally:
        listener.close()
        link.close()
    assert not ok and "cmd_vel: no subscriber for" in reason
