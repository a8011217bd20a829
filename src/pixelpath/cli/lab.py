"""``pixelpath lab LIVE.toml``: the virtual lab (simulated robots on real links, a video stream).

The work is :class:`pixelpath.lab.app.Lab`; this module parses the arguments, prints where the
stream and the robots are, and runs until Ctrl-C, SIGTERM or ``--duration``. Both signals are the
lab's normal way to end: it closes every listener and the stream and exits 0. SIGUSR1 cuts every
link (the robots hear nothing, so they stop on their own timeout) and restores them on the next
SIGUSR1: the "link dropped" case of the kill tests.
"""

from __future__ import annotations

import argparse
import contextlib
import signal
import sys
from pathlib import Path
from typing import Any

from pixelpath.cli._console import EXIT_OK, positive_float

__all__ = ["add_lab_parser"]


def _port(text: str) -> int:
    from pixelpath.errors import ConfigError

    try:
        value = int(text)
    except ValueError:
        value = -1
    if not 0 <= value <= 65535:
        raise ConfigError(f"--port must be an integer in [0, 65535], got {text!r}")
    return value


def _toggle(lab: Any) -> None:
    lab.world.deaf = not lab.world.deaf
    state = "cut: the robots hear nothing" if lab.world.deaf else "restored"
    print(f"pixelpath lab: links {state}", file=sys.stderr, flush=True)


def add_lab_parser(sub: Any) -> None:
    p = sub.add_parser(
        "lab",
        help="run the virtual lab: simulated robots listening on the config's links, a camera stream",
        description=(
            "Simulated robots that listen on the same DDS, Zenoh and serial links as the real ones, "
            "and a virtual overhead camera served as an MJPEG stream on 127.0.0.1, so that "
            "'pixelpath run LIVE.toml' can drive them. Runs until Ctrl-C or SIGTERM (exit 0)."
        ),
    )
    p.add_argument("config", type=Path, help="the live config file with a [lab] table")
    p.add_argument("--port", type=_port, help="the stream's TCP port (0: a free one)")
    p.add_argument("--ready-file", help="write the ready JSON here (default [lab] ready_file)")
    p.add_argument("--truth", help="write the ground-truth CSV here (default [lab] truth_path)")
    p.add_argument(
        "--commands", help="write every received command to this CSV (default [lab] commands_path)"
    )
    p.add_argument("--duration", type=positive_float, help="stop after this many seconds")
    p.set_defaults(func=_run_lab)


def _run_lab(args: argparse.Namespace) -> int:
    from pixelpath.io.live_config import read_live_config
    from pixelpath.lab.app import Lab

    config = read_live_config(args.config)
    lab = Lab(
        config,
        base_dir=args.config.parent,
        port=args.port,
        ready_file=args.ready_file,
        truth_path=args.truth,
        commands_path=args.commands,
    )
    previous = previous_int = None
    try:
        # before the ready file exists: whoever reads it may signal at once. SIGINT too: a process
        # started in the background by a shell inherits SIGINT ignored, and the lab must stop on it
        with contextlib.suppress(ValueError, AttributeError):  # not the main thread; no SIGUSR1
            previous = signal.signal(signal.SIGUSR1, lambda signum, frame: _toggle(lab))
            previous_int = signal.signal(signal.SIGINT, signal.default_int_handler)
        ready = lab.start()
        print(f"pixelpath lab: camera stream {ready.stream_url}", flush=True)
        for name, info in ready.robots.items():
            where = info.get("topic") or info.get("key") or info.get("port") or "-"
            print(f"  {name}: {info['kind']} {where}", flush=True)
        lab.run(args.duration)
    except KeyboardInterrupt:  # Ctrl-C and SIGTERM (cli.Terminated) end the lab normally
        print("pixelpath lab: stopped", file=sys.stderr)
    finally:
        if previous is not None:
            signal.signal(signal.SIGUSR1, previous)
        if previous_int is not None:
            signal.signal(signal.SIGINT, previous_int)
        lab.close()
    print(
        f"pixelpath lab: {lab.frames_rendered} frames ({lab.frames_late} late), "
        f"{lab.world.timeouts} robot-side timeouts",
        flush=True,
    )
    return EXIT_OK
