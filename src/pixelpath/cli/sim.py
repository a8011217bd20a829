"""``pixelpath sim`` and ``pixelpath demo``: run a scenario in closed loop and write its outputs."""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path
from typing import Any

from pixelpath.cli._console import EXIT_OK, LazyProgress, metrics_rows, summary
from pixelpath.errors import ConfigError

__all__ = ["add_demo_parser", "add_sim_parser"]


def _cmd_sim(args: argparse.Namespace) -> int:
    from pixelpath.io.run_files import ensure_out_dir, write_run_files
    from pixelpath.report.figures import write_figures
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
    bar = LazyProgress(f"simulating {name}", enabled=not args.quiet and sys.stderr.isatty())
    try:
        video = getattr(args, "video", None)
        result = simulate(scenario, progress=bar, video=Path(video) if video else None)
    finally:
        bar.close()
    files = write_run_files(result, out_dir)
    files += write_figures(result, out_dir)
    track_out = getattr(args, "track_out", None)
    if track_out:
        from pixelpath.io.track_csv import write_motion_track

        write_motion_track(Path(track_out), result.motion_track())
    if not args.quiet:
        summary(f"pixelpath sim {name}", metrics_rows(result.metrics))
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


def add_sim_parser(sub: Any) -> None:
    """Add ``sim`` to the CLI's subparsers."""
    from pixelpath.scenario import EXAMPLES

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


def add_demo_parser(sub: Any) -> None:
    """Add ``demo`` to the CLI's subparsers."""

    demo = sub.add_parser(
        "demo", help="the showcase on the built-in simulator: waypoints around obstacles"
    )
    demo.add_argument("--out", metavar="DIR", help="output directory (default pixelpath-out/demo)")
    demo.add_argument("--quiet", action="store_true", help="print nothing on success")
    demo.add_argument("--video", metavar="FILE.mp4", help="also write the camera view as an mp4")
    demo.set_defaults(func=_cmd_demo)
