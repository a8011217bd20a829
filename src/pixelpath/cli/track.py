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
from pixelpath.errors import ConfigError

__all__ = ["add_track_parser", "detector_config_from_args", "parse_ids"]


def parse_ids(text: str) -> frozenset[int]:
    """``"1,2,5-8"`` -> {1, 2, 5, 6, 7, 8}; a ConfigError naming ``--ids`` otherwise."""
    ids: set[int] = set()
    for part in str(text).split(","):
        part = part.strip()
        try:
            if "-" in part:
                lo_s, hi_s = part.split("-")
                lo, hi = int(lo_s), int(hi_s)
                if lo > hi or lo < 0:
                    raise ValueError
                ids.update(range(lo, hi + 1))
            else:
                v = int(part)
                if v < 0:
                    raise ValueError
                ids.add(v)
        except ValueError:
            raise ConfigError(
                f"--ids must be ids >= 0 and ranges separated by commas (e.g. 1,2,5-8), got {text!r}"
            ) from None
    return frozenset(ids)


_PARAM_FLAGS = {
    "refine_window_px": "--refine-window-px",
    "refine_window_cells": "--refine-window-cells",
    "refine_accuracy_px": "--refine-accuracy-px",
    "refine_iterations": "--refine-iterations",
    "adaptive_window_min_px": "--adaptive-window-min-px",
    "adaptive_window_max_px": "--adaptive-window-max-px",
    "adaptive_window_step_px": "--adaptive-window-step-px",
    "min_marker_perimeter_rate": "--min-perimeter-rate",
    "max_marker_perimeter_rate": "--max-perimeter-rate",
    "error_correction_rate": "--error-correction-rate",
}


def detector_config_from_args(args: argparse.Namespace) -> Any:
    """The :class:`~pixelpath.vision.detect.DetectorConfig` of the ``track`` flags.

    Errors name the flag (``--refine-window-px must be an integer >= 1, got 0``).
    """
    from pixelpath.vision.detect import DetectorConfig

    kwargs: dict[str, Any] = {
        "dictionary": args.dictionary,
        "dictionary_file": Path(args.dictionary_file) if args.dictionary_file else None,
        "allowed_ids": parse_ids(args.ids) if args.ids is not None else None,
        "marker_size_m": args.marker_size_m,
        "refine": args.refine,
    }
    for name in _PARAM_FLAGS:
        value = getattr(args, name)
        if value is not None:
            kwargs[name] = value
    try:
        return DetectorConfig(**kwargs)
    except ConfigError as exc:
        msg = str(exc)
        for name, flag in {
            **_PARAM_FLAGS,
            "allowed_ids": "--ids",
            "marker_size_m": "--marker-size-m",
            "refine": "--refine",
            "dictionary": "--dictionary",
        }.items():
            if msg.startswith(name + " ") or msg.startswith(name + ":"):
                msg = flag + msg[len(name) :]
                break
        raise ConfigError(msg) from None


def _cmd_track(args: argparse.Namespace) -> int:
    import os

    # FFmpeg prints its own complaints ("moov atom not found") on stderr; the error pixelpath
    # raises says the same in one line. Set OPENCV_FFMPEG_LOGLEVEL yourself to see them.
    os.environ.setdefault("OPENCV_FFMPEG_LOGLEVEL", "-8")
    from pixelpath.vision.track_run import run_track

    config = detector_config_from_args(args)
    lens = None
    if args.calibration is not None:
        from pixelpath.io.calibration_json import read_lens

        lens = read_lens(args.calibration)
        if lens is None:
            raise ConfigError(
                f"--calibration {args.calibration}: has no lens; run pixelpath calibrate lens "
                "first (or leave --calibration out)"
            )
    summary = run_track(
        args.source,
        out_dir=Path(args.out),
        detector_config=config,
        lens=lens,
        fps=args.fps,
        video_out=Path(args.video) if args.video else None,
        max_frames=args.max_frames,
        progress=not args.quiet and sys.stderr.isatty(),
        windowed_every=args.windowed,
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
    from pixelpath.vision.detect import DEFAULT_DICTIONARY

    track.add_argument(
        "--dictionary",
        metavar="D",
        default=DEFAULT_DICTIONARY,
        help=f"OpenCV ArUco dictionary, case-insensitive (default {DEFAULT_DICTIONARY})",
    )
    track.add_argument(
        "--dictionary-file",
        metavar="FILE",
        help="custom dictionary in OpenCV's YAML/JSON format (replaces --dictionary)",
    )
    track.add_argument(
        "--ids", metavar="LIST", help="allowed marker ids, e.g. 1,2,5-8 (others ignored, counted)"
    )
    track.add_argument(
        "--marker-size-m", metavar="M", type=positive_float, help="side of the markers [m]"
    )
    track.add_argument(
        "--refine",
        choices=("subpix", "none", "contour", "apriltag"),
        default="subpix",
        help="corner refinement (default subpix)",
    )
    for name, flag in _PARAM_FLAGS.items():
        kind = (
            int
            if name.endswith(("window_px", "_min_px", "_max_px", "_step_px", "iterations"))
            else float
        )
        track.add_argument(
            flag,
            dest=name,
            metavar="N" if kind is int else "X",
            type=kind,
            help=f"detector parameter {name} (see docs/vision.md)",
        )
    track.add_argument(
        "--calibration",
        metavar="FILE",
        help="calibration.json with a lens (pixelpath calibrate lens): undistort the detections",
    )
    track.add_argument(
        "--fps",
        metavar="F",
        type=positive_float,
        help="force t_s = frame / F (default: the video's timestamps, 30 fps for images)",
    )
    track.add_argument("--video", metavar="FILE.mp4", help="also write an annotated video")
    track.add_argument("--max-frames", metavar="N", type=positive_int, help="stop after N frames")
    track.add_argument(
        "--windowed",
        metavar="N",
        type=positive_int,
        help="detect in windows around the tracked markers, a full frame at least every N frames "
        "(faster; new markers are found at the next full frame)",
    )
    track.add_argument("--quiet", action="store_true", help="print nothing on success")
    track.set_defaults(func=_cmd_track)
