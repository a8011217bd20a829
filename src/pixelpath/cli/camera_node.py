"""``pixelpath camera-node LIVE.toml --camera NAME``: one camera of a network, in its own process.

Reads the camera of the ``[[cameras]]`` entry NAME, detects and tracks the markers, and publishes
each frame's measurements on the camera bus (``[network]``, Zenoh) for the controller, ``pixelpath
run LIVE.toml`` (:mod:`pixelpath.live.camera_node`). Runs until Ctrl-C, SIGTERM or
``--duration``; a camera that cannot be opened is one line and exit 2.
"""

from __future__ import annotations

import argparse
import os
import sys
from typing import Any

from pixelpath.cli._console import EXIT_OK, positive_float

__all__ = ["add_camera_node_parser"]


def add_camera_node_parser(sub: Any) -> None:
    p = sub.add_parser(
        "camera-node",
        help="read one camera of a network and publish its measurements (Zenoh)",
        description=(
            "Read the camera NAME of the [[cameras]] of LIVE.toml, detect and track the robots' "
            "markers, and publish every frame's measurements on the camera bus ([network]) for "
            "'pixelpath run LIVE.toml', the controller (docs/live.md, 'Several cameras, several "
            "processes'). Runs until Ctrl-C or SIGTERM. Exit codes: 0 --duration or the end of a "
            "video file, 2 bad input, 130 SIGINT, 143 SIGTERM."
        ),
    )
    p.add_argument("config", metavar="LIVE.toml", help="the live config file (with [[cameras]])")
    p.add_argument("--camera", required=True, metavar="NAME", help="the [[cameras]] entry to read")
    p.add_argument("--duration", type=positive_float, metavar="S", help="stop after S seconds")
    p.add_argument("--quiet", action="store_true", help="no start and end lines")
    p.set_defaults(func=_cmd_camera_node)


def _cmd_camera_node(args: argparse.Namespace) -> int:
    from pixelpath.io.live_config import load_live_config
    from pixelpath.links.camera_bus import frames_key
    from pixelpath.live.camera_node import CameraNode

    os.environ.setdefault("OPENCV_FFMPEG_LOGLEVEL", "-8")
    setup = load_live_config(args.config)
    node = CameraNode(setup, args.camera)
    net = setup.config.network
    assert net is not None  # CameraNode checked it
    try:
        node.open()
        if not args.quiet:
            print(
                f"pixelpath camera-node: camera {args.camera} ({node.entry.source}) -> "
                f"{frames_key(net.key_prefix, args.camera)} via {net.endpoint}",
                flush=True,
            )
        node.run(args.duration)
    finally:
        node_stats = node.stats
        camera = node.camera
        dropped = camera.stats.dropped if camera is not None else 0
        node.close()
        if not args.quiet:
            print(
                f"pixelpath camera-node {args.camera}: {node_stats.published} frames published, "
                f"{dropped} dropped, {node_stats.empty_ticks} frame-less ticks, processing median "
                f"{node_stats.median_ms():.1f} ms",
                file=sys.stderr,
                flush=True,
            )
    return EXIT_OK
