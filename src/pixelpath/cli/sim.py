"""``pixelpath sim`` and ``pixelpath demo``: run a scenario in closed loop and write its outputs."""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path
from typing import Any

from pixelpath.cli._console import EXIT_OK, LazyProgress, metrics_rows, robots_table, summary
from pixelpath.cli.console import add_console_options
from pixelpath.errors import ConfigError

__all__ = ["add_demo_parser", "add_sim_parser"]


def _cmd_sim(args: argparse.Namespace) -> int:
    if getattr(args, "console", False):
        from pixelpath.cli.console import run_console

        return run_console(args)
    from pixelpath.io.outputs import check_output_dir, check_output_file
    from pixelpath.report.figures import FigureWorker

    if (args.scenario is None) == (args.example is None):
        raise ConfigError("sim: give a SCENARIO.toml or --example NAME (exactly one)")
    name = args.example if args.example else Path(args.scenario).stem
    # every output is checked before the run: a bad path fails at once, not after a long run
    out_dir = check_output_dir(args.out if args.out else Path("pixelpath-out") / name, "--out")
    video = getattr(args, "video", None)
    video_path = check_output_file(video, "--video") if video else None
    track_out = getattr(args, "track_out", None)
    track_path = check_output_file(track_out, "--track-out") if track_out else None
    figures = FigureWorker()  # starts importing matplotlib now, beside the simulation
    try:
        return _sim(args, name, out_dir, video_path, track_path, figures)
    finally:
        figures.close()


def _sim(
    args: argparse.Namespace,
    name: str,
    out_dir: Path,
    video_path: Path | None,
    track_path: Path | None,
    figures: Any,
) -> int:
    from pixelpath.io.outputs import staged_output_dir
    from pixelpath.io.run_files import write_run_files
    from pixelpath.scenario import load_example, load_scenario
    from pixelpath.sim.world import simulate

    scenario = load_example(args.example) if args.example else load_scenario(args.scenario)
    bar = LazyProgress(f"simulating {name}", enabled=not args.quiet and sys.stderr.isatty())
    try:
        result = simulate(scenario, progress=bar, video=video_path)
    finally:
        bar.close()
    with staged_output_dir(out_dir, "--out") as staging:
        figures.start(result, staging)
        files = write_run_files(result, staging)
        files += figures.finish()
    if track_path is not None:
        from pixelpath.io.track_csv import write_motion_track

        write_motion_track(track_path, result.motion_track())
    if not args.quiet:
        summary(f"pixelpath sim {name}", metrics_rows(result.metrics))
        if len(result.metrics["robots"]) > 1:
            robots_table("per robot", result.metrics["robots"])
        print(f"wrote {', '.join(p.name for p in files)} to {out_dir}/")
        if video_path is not None:
            print(f"wrote the camera view to {video_path}")
        if track_path is not None:
            what = "the calibration drive" if result.excitation is not None else "the run"
            print(f"wrote the track of {what} to {track_path}")
    return EXIT_OK


def _cmd_demo(args: argparse.Namespace) -> int:
    args.scenario, args.example = None, "demo"
    if args.console:
        return _cmd_sim(args)
    started = time.perf_counter()
    code = _cmd_sim(args)
    if not args.quiet:
        print(f"demo finished in {time.perf_counter() - started:.1f} s; open path.png first")
    return code


def add_sim_parser(sub: Any) -> None:
    """Add ``sim`` to the CLI's subparsers."""
    from pixelpath.scenarios import EXAMPLES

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
    add_console_options(sim)
    sim.set_defaults(func=_cmd_sim)


def add_demo_parser(sub: Any) -> None:
    """Add ``demo`` to the CLI's subparsers."""

    demo = sub.add_parser(
        "demo", help="the showcase on the built-in simulator: waypoints around obstacles"
    )
    demo.add_argument("--out", metavar="DIR", help="output directory (default pixelpath-out/demo)")
    demo.add_argument("--quiet", action="store_true", help="print nothing on success")
    demo.add_argument("--video", metavar="FILE.mp4", help="also write the camera view as an mp4")
    add_console_options(demo)
    demo.set_defaults(func=_cmd_demo)
