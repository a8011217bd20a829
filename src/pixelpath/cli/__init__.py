"""The ``pixelpath`` command line.

Exit codes: 0 success, 2 bad input (one clear line on stderr, no traceback) including a file that
cannot be read or written, 1 internal error.

One module per command (:mod:`~pixelpath.cli.sim` for ``sim`` and ``demo``,
:mod:`~pixelpath.cli.track`, :mod:`~pixelpath.cli.calibrate`); what they share (the summary table,
the progress bar, argparse types) is in :mod:`~pixelpath.cli._console`.
"""

from __future__ import annotations

import argparse
import signal
import sys
from collections.abc import Callable, Sequence

from pixelpath import __version__
from pixelpath.cli._console import EXIT_BAD_INPUT, EXIT_INTERNAL, EXIT_OK
from pixelpath.cli.calibrate import add_calibrate_parser
from pixelpath.cli.camera_node import add_camera_node_parser
from pixelpath.cli.export import add_export_parser
from pixelpath.cli.lab import add_lab_parser
from pixelpath.cli.replay import add_replay_parser
from pixelpath.cli.run import add_run_parser
from pixelpath.cli.sim import add_demo_parser, add_sim_parser
from pixelpath.cli.track import add_track_parser
from pixelpath.errors import PixelpathError

__all__ = ["EXIT_BAD_INPUT", "EXIT_INTERNAL", "EXIT_OK", "build_parser", "main"]


class _Parser(argparse.ArgumentParser):
    """argparse that reports errors in pixelpath's one-line style (exit code 2)."""

    def error(self, message: str) -> None:  # type: ignore[override]
        self.exit(EXIT_BAD_INPUT, f"pixelpath: error: {message} (see '{self.prog} --help')\n")


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(
        prog="pixelpath",
        description="Plan and control ground robots in the image of an overhead camera.",
    )
    parser.add_argument("--version", action="version", version=f"pixelpath {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", parser_class=_Parser)
    add_sim_parser(sub)
    add_demo_parser(sub)
    add_track_parser(sub)
    add_calibrate_parser(sub)
    add_lab_parser(sub)
    add_run_parser(sub)
    add_camera_node_parser(sub)
    add_replay_parser(sub)
    add_export_parser(sub)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the ``pixelpath`` console script; returns the exit code."""
    parser = build_parser()
    args = parser.parse_args(argv)
    func: Callable[[argparse.Namespace], int] | None = getattr(args, "func", None)
    if func is None:
        parser.print_help()
        return EXIT_BAD_INPUT
    try:  # SIGTERM is handled like Ctrl-C (only the main thread may set a handler)
        previous = signal.signal(signal.SIGTERM, _terminate)
    except ValueError:
        previous = None
    try:
        return func(args)
    except Terminated:
        print("pixelpath: terminated", file=sys.stderr)
        return 143
    except PixelpathError as exc:
        print(f"pixelpath: error: {exc}", file=sys.stderr)
        return EXIT_BAD_INPUT
    except KeyboardInterrupt:
        print("pixelpath: interrupted", file=sys.stderr)
        return 130
    except OSError as exc:  # a file that cannot be read or written: the user's input, not a bug
        where = f"{exc.filename}: " if exc.filename else ""
        print(f"pixelpath: error: {where}{exc.strerror or exc}"[:300], file=sys.stderr)
        return EXIT_BAD_INPUT
    except Exception as exc:  # a bug: say so, with the traceback for the report
        import traceback

        traceback.print_exc()
        print(f"pixelpath: internal error: {type(exc).__name__}: {exc}", file=sys.stderr)
        return EXIT_INTERNAL
    finally:
        if previous is not None:
            signal.signal(signal.SIGTERM, previous)


class Terminated(KeyboardInterrupt):
    """SIGTERM arrived: unwinds like Ctrl-C, so every cleanup runs (temporary files, robots)."""


def _terminate(signum: int, frame: object) -> None:
    raise Terminated
