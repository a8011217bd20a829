"""The ``pixelpath`` command line.

Exit codes: 0 success, 2 bad input (one clear line on stderr, no traceback), 1 internal error.
"""

from __future__ import annotations

import argparse
import sys
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

from pixelpath import __version__
from pixelpath.errors import ConfigError, PixelpathError

__all__ = ["main"]

EXIT_OK, EXIT_INTERNAL, EXIT_BAD_INPUT = 0, 1, 2


class _Parser(argparse.ArgumentParser):
    """argparse that reports errors in pixelpath's one-line style (exit code 2)."""

    def error(self, message: str) -> None:  # type: ignore[override]
        self.exit(EXIT_BAD_INPUT, f"pixelpath: error: {message} (see '{self.prog} --help')\n")


class _LazyProgress:
    """A progress bar that only appears once a run has taken more than a second."""

    def __init__(self, description: str, enabled: bool) -> None:
        self.description = description
        self.enabled = enabled
        self.started = time.perf_counter()
        self._progress: Any = None
        self._task: Any = None

    def __call__(self, fraction: float) -> None:
        if not self.enabled:
            return
        if self._progress is None:
            if time.perf_counter() - self.started < 1.0 or fraction >= 1.0:
                return
            from rich.progress import BarColumn, Progress, TimeRemainingColumn

            self._progress = Progress(
                "[progress.description]{task.description}",
                BarColumn(),
                "[progress.percentage]{task.percentage:>3.0f}%",
                TimeRemainingColumn(),
                transient=True,
            )
            self._progress.start()
            self._task = self._progress.add_task(self.description, total=1.0)
        self._progress.update(self._task, completed=fraction)

    def close(self) -> None:
        if self._progress is not None:
            self._progress.stop()


def _summary(title: str, rows: list[tuple[str, str]]) -> None:
    from rich.console import Console
    from rich.table import Table

    table = Table(title=title, show_header=False, title_justify="left")
    table.add_column("metric", style="bold")
    table.add_column("value", justify="right")
    for k, v in rows:
        table.add_row(k, v)
    Console().print(table)


def _fmt(value: Any, unit: str = "", digits: int = 3) -> str:
    if value is None:
        return "—"
    if isinstance(value, float):
        return f"{value:.{digits}f}{unit}"
    return f"{value}{unit}"


def metrics_rows(metrics: dict[str, Any]) -> list[tuple[str, str]]:
    rows = [
        ("status", str(metrics["status"])),
        ("duration", _fmt(metrics["duration_s"], " s", 2)),
        ("convergence time (< 2 px)", _fmt(metrics["convergence_time_s"], " s", 2)),
        ("RMS error after convergence", _fmt(metrics["rms_error_after_convergence_px"], " px")),
        ("max error after convergence", _fmt(metrics["max_error_after_convergence_px"], " px")),
        ("final error", _fmt(metrics["final_error_px"], " px")),
        ("RMS error (whole run)", _fmt(metrics["rms_error_px"], " px", 2)),
        ("saturated fraction", _fmt(metrics["saturated_fraction"], "", 3)),
        ("max speed", _fmt(metrics["max_speed_mps"], " m/s")),
        ("max turn rate", _fmt(metrics["max_turn_radps"], " rad/s")),
    ]
    if "arrival_time_s" in metrics:
        rows[2:2] = [
            ("arrival time", _fmt(metrics["arrival_time_s"], " s", 2)),
            ("distance to goal at the end", _fmt(metrics["final_goal_distance_px"], " px")),
        ]
        rows[4:4] = [("(errors are cross-track distances to the path)", "")]
    if "min_obstacle_clearance_px" in metrics:
        rows.append(
            ("min obstacle clearance", _fmt(metrics["min_obstacle_clearance_px"], " px", 1))
        )
    if "calibration_speed_error" in metrics:
        rows.append(
            (
                f"calibration ({metrics['calibration_method']}): speed error",
                f"{100 * metrics['calibration_speed_error']:.2f} % (predicted "
                f"{100 * metrics['calibration_predicted_speed_error']:.2f} %)",
            )
        )
    return rows


# ---------------------------------------------------------------------- sim
def _cmd_sim(args: argparse.Namespace) -> int:
    from pixelpath.report.figures import write_figures
    from pixelpath.report.files import ensure_out_dir, write_run_files
    from pixelpath.scenario import load_example, load_scenario
    from pixelpath.sim.world import simulate

    if (args.scenario is None) == (args.example is None):
        raise ConfigError("sim: give a SCENARIO.toml or --example NAME (exactly one)")
    scenario = load_example(args.example) if args.example else load_scenario(args.scenario)
    name = args.example if args.example else Path(args.scenario).stem
    track_arg = getattr(args, "track_out", None)
    if track_arg and (Path(track_arg).is_dir() or not Path(track_arg).parent.exists()):
        raise ConfigError(
            f"--track-out: cannot write {track_arg} (a folder, or its folder is missing)"
        )
    out_dir = ensure_out_dir(args.out if args.out else Path("pixelpath-out") / name)
    bar = _LazyProgress(f"simulating {name}", enabled=not args.quiet and sys.stderr.isatty())
    try:
        video = getattr(args, "video", None)
        result = simulate(scenario, progress=bar, video=Path(video) if video else None)
    finally:
        bar.close()
    files = write_run_files(result, out_dir)
    files += write_figures(result, out_dir)
    track_out = getattr(args, "track_out", None)
    if track_out:
        from pixelpath.calibration import write_motion_track

        write_motion_track(Path(track_out), result.motion_track())
    if not args.quiet:
        _summary(f"pixelpath sim {name}", metrics_rows(result.metrics))
        print(f"wrote {', '.join(p.name for p in files)} to {out_dir}/")
        if getattr(args, "video", None):
            print(f"wrote the camera view to {args.video}")
        if track_out:
            what = "the calibration drive" if result.excitation is not None else "the run"
            print(f"wrote the track of {what} to {track_out}")
    return EXIT_OK


def _cmd_demo(args: argparse.Namespace) -> int:
    args.scenario, args.example = None, "demo"
    started = time.perf_counter()
    code = _cmd_sim(args)
    if not args.quiet:
        print(f"demo finished in {time.perf_counter() - started:.1f} s; open path.png first")
    return code


# ---------------------------------------------------------------------- track
def _cmd_track(args: argparse.Namespace) -> int:
    import os

    # FFmpeg prints its own complaints ("moov atom not found") on stderr; the error pixelpath
    # raises says the same in one line. Set OPENCV_FFMPEG_LOGLEVEL yourself to see them.
    os.environ.setdefault("OPENCV_FFMPEG_LOGLEVEL", "-8")
    from pixelpath.vision.track_cli import run_track

    summary = run_track(
        args.source,
        out_dir=Path(args.out),
        dictionary=args.dictionary,
        fps=args.fps,
        video_out=Path(args.video) if args.video else None,
        max_frames=args.max_frames,
        progress=not args.quiet and sys.stderr.isatty(),
    )
    if not args.quiet:
        print(summary.to_text())
    return EXIT_OK


def _positive_float(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"must be a number, got {text!r}") from None
    if not (value > 0 and value < float("inf")):
        raise argparse.ArgumentTypeError(f"must be > 0, got {text}")
    return value


def _positive_int(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"must be an integer, got {text!r}") from None
    if value < 1:
        raise argparse.ArgumentTypeError(f"must be >= 1, got {value}")
    return value


def build_parser() -> argparse.ArgumentParser:
    from pixelpath.scenario import EXAMPLES

    parser = _Parser(
        prog="pixelpath",
        description="Plan and control ground robots in the image of an overhead camera.",
    )
    parser.add_argument("--version", action="version", version=f"pixelpath {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", parser_class=_Parser)

    sim = sub.add_parser("sim", help="run a closed-loop simulation of a scenario")
    sim.add_argument("scenario", nargs="?", metavar="SCENARIO.toml", help="scenario file")
    sim.add_argument(
        "--example", choices=EXAMPLES, help="run a built-in scenario instead of a file"
    )
    sim.add_argument("--out", metavar="DIR", help="output directory (default pixelpath-out/NAME)")
    sim.add_argument("--quiet", action="store_true", help="print nothing on success")
    sim.add_argument(
        "--video",
        metavar="FILE.mp4",
        help="also write the camera view with overlays (path, reference, trail) as an mp4",
    )
    sim.add_argument(
        "--track-out",
        metavar="TRACK.csv",
        help="also write what the camera saw and what was commanded (t_s,u_px,v_px,speed_mps,"
        "turn_radps): the input of 'pixelpath calibrate motion'",
    )
    sim.set_defaults(func=_cmd_sim)

    demo = sub.add_parser(
        "demo", help="the showcase on the built-in simulator: waypoints around obstacles"
    )
    demo.add_argument("--out", metavar="DIR", help="output directory (default pixelpath-out/demo)")
    demo.add_argument("--quiet", action="store_true", help="print nothing on success")
    demo.add_argument("--video", metavar="FILE.mp4", help="also write the camera view as an mp4")
    demo.set_defaults(func=_cmd_demo)

    track = sub.add_parser(
        "track", help="detect ArUco markers in a video, camera or image folder; write a CSV"
    )
    track.add_argument(
        "source",
        metavar="SOURCE",
        help="video file, image folder, single image, or camera index (e.g. 0)",
    )
    track.add_argument(
        "--out",
        metavar="DIR",
        default="track_out",
        help="output folder for detections.csv (default track_out)",
    )
    track.add_argument(
        "--dictionary",
        metavar="D",
        default="DICT_4X4_50",
        help="ArUco dictionary (default DICT_4X4_50)",
    )
    track.add_argument(
        "--fps",
        metavar="F",
        type=_positive_float,
        help="force t_s = frame / F (default: the video's timestamps, 30 fps for images)",
    )
    track.add_argument("--video", metavar="FILE.mp4", help="also write an annotated video")
    track.add_argument("--max-frames", metavar="N", type=_positive_int, help="stop after N frames")
    track.add_argument("--quiet", action="store_true", help="print nothing on success")
    track.set_defaults(func=_cmd_track)

    from pixelpath.cli_calibrate import add_calibrate_parser

    add_calibrate_parser(sub)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the ``pixelpath`` console script; returns the exit code."""
    parser = build_parser()
    args = parser.parse_args(argv)
    func: Callable[[argparse.Namespace], int] | None = getattr(args, "func", None)
    if func is None:
        parser.print_help()
        return EXIT_BAD_INPUT
    try:
        return func(args)
    except PixelpathError as exc:
        print(f"pixelpath: error: {exc}", file=sys.stderr)
        return EXIT_BAD_INPUT
    except KeyboardInterrupt:
        print("pixelpath: interrupted", file=sys.stderr)
        return 130
    except Exception as exc:  # a bug: say so, with the traceback for the report
        import traceback

        traceback.print_exc()
        print(f"pixelpath: internal error: {type(exc).__name__}: {exc}", file=sys.stderr)
        return EXIT_INTERNAL


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
