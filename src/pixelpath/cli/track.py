"""``pixelpath track``: detect markers in a video, camera or image folder and write them to CSV.

The work is :func:`pixelpath.vision.run_track`; this module parses the arguments and prints its
summary.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import Any

from pixelpath.cli._console import EXIT_OK, positive_float, positive_int

__all__ = ["add_track_parser"]


def _cmd_track(args: argparse.Namespace) -> int:
    import os

    # FFmpeg prints its own complaints ("moov atom not found") on stderr; the error pixelpath
    # raises says the same in one line. Set OPENCV_FFMPEG_LOGLEVEL yourself to see them.
    os.environ.setdefault("OPENCV_FFMPEG_LOGLEVEL", "-8")
    from pixelpath.vision.track_run import run_track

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


def add_track_parser(sub: Any) -> None:
    """Add ``track`` to the CLI's subparsers."""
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
        type=positive_float,
        help="force t_s = frame / F (default: the video's timestamps, 30 fps for images)",
    )
    track.add_argument("--video", metavar="FILE.mp4", help="also write an annotated video")
    track.add_argument("--max-frames", metavar="N", type=positive_int, help="stop after N frames")
    track.add_argument("--quiet", action="store_true", help="print nothing on success")
    track.set_defaults(func=_cmd_track)
