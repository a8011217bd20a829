"""``pixelpath demo --console`` and ``pixelpath sim SCENARIO --console``: the scenario's world in
real time, with the operator console in the browser (``docs/console.md``)."""

from __future__ import annotations

import argparse
import math
import sys
from typing import Any

from pixelpath.cli._console import EXIT_OK
from pixelpath.errors import ConfigError

__all__ = ["DEFAULT_PORT", "add_console_options", "run_console"]

#: The console's default port (8765 is Foxglove's).
DEFAULT_PORT = 8780


#: ``--console``'s help per command.
CONSOLE_HELP = {
    "sim": "run in real time with the operator console in the browser, until Ctrl-C "
    "(robots start idle: click waypoints, press Go)",
    "run": "serve the operator console in the browser: the camera image, click waypoints, "
    "Go, Pause, Stop (docs/console.md)",
    "replay": "open the recording in the console in the browser (a time slider; read-only) "
    "instead of re-running it",
}


def add_console_options(parser: Any, *, kind: str = "sim") -> None:
    """Add ``--console`` and its options to a ``sim``/``demo``, ``run`` or ``replay`` parser
    (``kind``; ``--speed`` is the simulator's and the replay's)."""
    title = "console (instead of a batch run)" if kind == "sim" else "console"
    group = parser.add_argument_group(title)
    group.add_argument("--console", action="store_true", help=CONSOLE_HELP[kind])
    group.add_argument(
        "--host",
        default="127.0.0.1",
        help="address to listen on (default 127.0.0.1; any other address requires a token)",
    )
    group.add_argument(
        "--port", type=int, default=DEFAULT_PORT, help=f"port (default {DEFAULT_PORT}; 0: any)"
    )
    group.add_argument(
        "--token", help="the access token (default: generated when --host is not loopback)"
    )
    if kind == "run":
        return
    group.add_argument(
        "--speed",
        type=float,
        default=1.0,
        metavar="X",
        help="simulated seconds per wall second (default 1: real time)"
        if kind == "sim"
        else "playback: recorded seconds per wall second (default 1)",
    )


def run_console(args: argparse.Namespace) -> int:
    """Serve the console on the scenario named by ``args`` until Ctrl-C."""
    from pixelpath.scenario import load_example, load_scenario

    if not (math.isfinite(args.speed) and 0.0 < args.speed <= 100.0):
        raise ConfigError(f"--speed: must be in (0, 100], got {args.speed:g}")
    for flag in ("video", "track_out", "out"):
        if getattr(args, flag, None):
            raise ConfigError(f"--{flag.replace('_', '-')}: not available with --console")
    if (args.scenario is None) == (args.example is None):
        raise ConfigError("sim: give a SCENARIO.toml or --example NAME (exactly one)")
    from pixelpath.console.sim import SimConsole

    scenario = load_example(args.example) if args.example else load_scenario(args.scenario)
    console = SimConsole(
        scenario, host=args.host, port=args.port, token=args.token, speed=args.speed
    )
    try:
        console.start()
        print(f"pixelpath console: {console.url}  (Ctrl-C to stop)", flush=True)
        if console.server.security.token is not None and args.token is None:
            print("  the token was generated for this run; open the address above", flush=True)
        console.run()
    except KeyboardInterrupt as exc:
        if type(exc) is not KeyboardInterrupt:  # SIGTERM (the CLI's Terminated): exit 143
            raise
        if not args.quiet:
            print(f"console stopped after {console.steps} steps", file=sys.stderr)
    finally:
        console.close()
    return EXIT_OK
