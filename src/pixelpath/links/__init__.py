"""Robot links: where the loop's commands go (``docs/live.md``).

An edge package (threads and sockets). :class:`LinkActuator` is the loop's actuator port over one
:class:`Link` per robot; :func:`make_link` builds a robot's link from its ``[robots.link]`` table:
ROS 2 over DDS (:mod:`~pixelpath.links.dds`, needs ``pixelpath[dds]``), Zenoh
(:mod:`~pixelpath.links.zenoh`, ``pixelpath[zenoh]``), a serial line protocol
(:mod:`~pixelpath.links.serial`, ``pixelpath[serial]``), or nothing / a log.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from pixelpath.links.actuator import LinkActuator, LinkStats, LinkTiming
from pixelpath.links.base import (
    FakeLink,
    Link,
    LogLink,
    NullLink,
    RobotStatus,
    SentCommand,
    scalar_command,
)
from pixelpath.live.config import DdsLinkConfig, SerialLinkConfig, ZenohLinkConfig

if TYPE_CHECKING:
    from pixelpath.live.config import LinkConfig, LiveConfig

__all__ = [
    "FakeLink",
    "Link",
    "LinkActuator",
    "LinkStats",
    "LinkTiming",
    "LogLink",
    "NullLink",
    "RobotStatus",
    "SentCommand",
    "actuator_from_config",
    "make_link",
    "scalar_command",
    "timing_of",
]


def timing_of(config: LinkConfig) -> LinkTiming:
    """The :class:`LinkTiming` of a ``[robots.link]`` table."""
    return LinkTiming(config.rate_hz, config.stale_after_s, config.stop_repeat_s)


def make_link(name: str, config: LinkConfig) -> Link:
    """The link of robot ``name`` described by its ``[robots.link]`` table.

    Raises
    ------
    TransportError
        The channel cannot be opened (a serial port that does not exist, a DDS domain that cannot
        be created): one line, nothing sent.
    ConfigError
        The optional dependency of that kind is missing (the message names the ``pip install``).
    """
    from pixelpath.errors import ConfigError

    kind = config.kind
    if kind == "none":
        return NullLink()
    if kind == "log":
        return LogLink(name)
    if isinstance(config, DdsLinkConfig):
        from pixelpath.links.dds import DdsLink

        return DdsLink.from_config(config, name)
    if isinstance(config, ZenohLinkConfig):
        from pixelpath.links.zenoh import ZenohLink

        return ZenohLink.from_config(config, name)
    if isinstance(config, SerialLinkConfig):
        from pixelpath.links.serial import SerialLink

        return SerialLink.from_config(config, name)
    raise ConfigError(f"link.kind: must be one of dds, zenoh, serial, none, log, got {kind!r}")


def actuator_from_config(config: LiveConfig) -> LinkActuator:
    """One link per ``[[robots]]`` entry, opened now, behind a :class:`LinkActuator`.

    If one link cannot be opened, those already opened are closed (nothing is sent) and the error
    propagates with the robot named.
    """
    from pixelpath.errors import PixelpathError

    links: dict[str | int, Link] = {}
    try:
        for r in config.robots:
            try:
                links[r.name] = make_link(r.name, r.link)
            except PixelpathError as exc:
                raise type(exc)(f"robots.{r.name}.link: {exc}") from None
    except BaseException:
        for link in links.values():
            link.close()
        raise
    return LinkActuator(links, {r.name: timing_of(r.link) for r in config.robots})
