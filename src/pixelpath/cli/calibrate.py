"""``pixelpath calibrate motion|points|lens|drive``: write calibration.json from a track, from floor
points, (the lens) from ChArUco views, or by driving a live robot (``drive``,
:mod:`pixelpath.live.calibrate`).

``calibrate motion`` and ``calibrate points`` keep a lens already in ``--out``; ``calibrate lens``
keeps the ground calibration already there (run it first: the tracks and points the ground
calibration uses should be undistorted by the lens).
"""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from pixelpath.cli._console import EXIT_OK, bounded_float, positive_int, summary
from pixelpath.errors import ConfigError

if TYPE_CHECKING:
    from pixelpath.calibration import Calibration

__all__ = ["add_calibrate_parser", "calibration_rows"]


def _image_size(text: str) -> tuple[int, int]:
    parts = text.lower().split("x")
    if len(parts) != 2 or not all(p.isascii() and p.isdigit() and len(p) <= 6 for p in parts):
        raise argparse.ArgumentTypeError(f"must be WIDTHxHEIGHT, e.g. 1280x720, got {text[:40]!r}")
    w, h = int(parts[0]), int(parts[1])
    if not (1 <= w <= 100_000 and 1 <= h <= 100_000):
        raise argparse.ArgumentTypeError(f"each side must be 1..100000 px, got {text!r}")
    return w, h


def calibration_rows(cal: Calibration) -> list[tuple[str, str]]:
    """The quality summary of a :class:`~pixelpath.calibration.Calibration`."""
    names = ("l11", "l12", "l22", "p1", "p2")
    rows: list[tuple[str, str]] = [("method", cal.method)]
    if cal.duration_s is not None:
        rows.append(
            ("data", f"{cal.valid_samples} of {cal.samples} rows detected, {cal.duration_s:.1f} s")
        )
    else:
        rows.append(("data", f"{cal.valid_samples} of {cal.samples} point pairs used"))
    for name, value, std in zip(names, cal.theta, cal.theta_std, strict=True):
        rows.append((name, f"{value:+.5f} ± {std:.5f}"))
    rows.append(("normalisation", f"centre {cal.center_px.tolist()} px, scale {cal.scale_px:g} px"))
    rows.append(("residual RMS", f"{cal.residual_rms * 1000:.2f} mm"))
    err = cal.speed_map_error
    rows.append(
        (
            "predicted speed-map error (1σ)",
            f"{100 * err.work_area:.2f} % work area, {100 * err.full_image:.2f} % whole image",
        )
    )
    rows.append(("handedness from", cal.mirror_source))
    w, h = cal.image_size_px
    rows.append(("image size", f"{w}x{h}"))
    return rows


def _print(cal: Calibration, out: Path, quiet: bool, assumed_size: bool) -> None:
    if quiet:
        return
    rows = calibration_rows(cal)
    if assumed_size:
        rows[-1] = (rows[-1][0], rows[-1][1] + " (assumed: pass --image-size)")
    summary(f"pixelpath calibrate {cal.method}", rows)
    print(f"wrote {out}")


def _cmd_motion(args: argparse.Namespace) -> int:
    from pixelpath.calibration import calibrate_motion
    from pixelpath.io import read_motion_track, write_calibration

    out = Path(args.out)
    _check_out(out)
    track = read_motion_track(args.track)
    w, h = args.image_size or (1280, 720)
    cal = calibrate_motion(
        track,
        center_px=((w - 1) / 2.0, (h - 1) / 2.0),
        scale_px=args.scale_px,
        image_size_px=(w, h),
        window_s=args.window_s,
    )
    write_calibration(out, cal, lens=_existing_lens(out))
    _print(cal, out, args.quiet, args.image_size is None)
    return EXIT_OK


def _cmd_points(args: argparse.Namespace) -> int:
    from pixelpath.calibration import calibrate_points
    from pixelpath.io import read_point_pairs, write_calibration

    out = Path(args.out)
    _check_out(out)
    image_px, ground_m = read_point_pairs(args.points)
    w, h = args.image_size or (1280, 720)
    cal = calibrate_points(
        image_px,
        ground_m,
        center_px=((w - 1) / 2.0, (h - 1) / 2.0),
        scale_px=args.scale_px,
        ransac=args.ransac,
        ransac_px=args.ransac_px,
        image_size_px=(w, h),
    )
    write_calibration(out, cal, lens=_existing_lens(out))
    _print(cal, out, args.quiet, args.image_size is None)
    return EXIT_OK


def _existing_lens(out: Path) -> Any:
    """The lens of an existing ``--out`` (kept when the ground calibration is rewritten)."""
    if not out.is_file():
        return None
    from pixelpath.io.calibration_json import read_lens

    try:
        return read_lens(out)
    except ConfigError:
        return None  # an unreadable old file is replaced, as before


def _cmd_lens(args: argparse.Namespace) -> int:
    import os

    os.environ.setdefault("OPENCV_FFMPEG_LOGLEVEL", "-8")
    from pixelpath.io.calibration_json import write_lens
    from pixelpath.vision.lens import BoardSpec, calibrate_lens, detect_charuco
    from pixelpath.vision.sources import open_source

    out = Path(args.out)
    _check_out(out)
    board = BoardSpec.parse(args.board, dictionary=args.dictionary)
    board.opencv_board()  # a bad dictionary fails before the source is read
    views = []
    size: tuple[int, int] | None = None
    with open_source(args.source) as frames:
        step = args.step or max(1, (frames.frame_count or 0) // 100)
        for frame in frames:
            if frame.frame_index % step:
                continue
            h, w = frame.image.shape[:2]
            if size is None:
                size = (w, h)
            elif size != (w, h):
                raise ConfigError(
                    f"{args.source}: frame {frame.frame_index} is {w}x{h}, the first was "
                    f"{size[0]}x{size[1]}; all views need one size"
                )
            views.append(detect_charuco(frame.image, board, name=f"frame {frame.frame_index}"))
    assert size is not None
    usable = [v for v in views if len(v.ids) >= 8]
    if len(usable) > args.max_views:  # evenly spread over the source
        keep = np.linspace(0, len(usable) - 1, args.max_views).round().astype(int)
        usable = [usable[i] for i in sorted(set(keep.tolist()))]
    result = calibrate_lens(usable or views, board, size)
    write_lens(out, result.lens)
    if not args.quiet:
        lens = result.lens
        k = lens.camera_matrix
        d = lens.dist_coeffs
        summary(
            "pixelpath calibrate lens",
            [
                ("views", f"{len(result.used_views)} used of {len(views)} read"),
                ("reprojection RMS", f"{lens.rms_px:.3f} px"),
                ("focal", f"fx {k[0, 0]:.2f} px, fy {k[1, 1]:.2f} px"),
                ("principal point", f"({k[0, 2]:.2f}, {k[1, 2]:.2f}) px"),
                (
                    "distortion",
                    ", ".join(
                        f"{n} {v:+.5f}"
                        for n, v in zip(("k1", "k2", "p1", "p2", "k3"), d, strict=True)
                    ),
                ),
                ("coverage", f"{100 * result.coverage:.0f} % of the image regions"),
                ("board tilt", f"{min(result.tilts_deg):.0f}° to {max(result.tilts_deg):.0f}°"),
                ("image size", f"{size[0]}x{size[1]}"),
            ],
        )
        print(f"wrote {out}")
    return EXIT_OK


def _check_out(out: Path) -> None:
    if out.is_dir():
        raise ConfigError(f"--out: {out} is a directory; give a file name such as calibration.json")
    if not out.parent.exists():
        raise ConfigError(f"--out: folder {out.parent} does not exist")


def add_calibrate_parser(sub: Any) -> None:
    """Add ``calibrate motion``, ``calibrate points`` and ``calibrate lens`` to the subparsers."""
    cal = sub.add_parser("calibrate", help="estimate the camera's limited parameters")
    kinds = cal.add_subparsers(dest="calibrate_kind", metavar="KIND", parser_class=type(cal))
    kinds.required = True

    def common(p: argparse.ArgumentParser) -> None:
        p.add_argument(
            "--out",
            metavar="FILE",
            default="calibration.json",
            help="where to write the calibration (default calibration.json)",
        )
        p.add_argument(
            "--image-size",
            metavar="WxH",
            type=_image_size,
            help="image size in px (default 1280x720); sets the normalisation centre",
        )
        p.add_argument(
            "--scale-px",
            metavar="PX",
            type=bounded_float(1.0, 1e6),
            default=500.0,
            help="normalisation scale (default 500)",
        )
        p.add_argument("--quiet", action="store_true", help="print nothing on success")

    motion = kinds.add_parser(
        "motion",
        help="from an image track and the commanded speeds (t_s,u_px,v_px,speed_mps,turn_radps)",
    )
    motion.add_argument("track", metavar="TRACK.csv")
    motion.add_argument(
        "--window-s",
        metavar="S",
        type=bounded_float(1e-3, 60.0),
        default=1.5,
        help="pairs of samples at most this far apart are compared (default 1.5)",
    )
    common(motion)
    motion.set_defaults(func=_cmd_motion)

    points = kinds.add_parser("points", help="from measured floor points (u_px,v_px,x_m,y_m)")
    points.add_argument("points", metavar="POINTS.csv")
    points.add_argument(
        "--ransac", action="store_true", help="reject outliers with OpenCV's RANSAC"
    )
    points.add_argument(
        "--ransac-px",
        metavar="PX",
        type=bounded_float(1e-3, 1e4),
        default=3.0,
        help="RANSAC reprojection threshold (default 3 px)",
    )
    common(points)
    points.set_defaults(func=_cmd_points)

    from pixelpath.cli.calibrate_network import add_network_parser

    add_network_parser(kinds)
    add_drive_parser(kinds)

    lens = kinds.add_parser(
        "lens", help="intrinsics and lens distortion from ChArUco views (images, a folder, a video)"
    )
    lens.add_argument("source", metavar="SOURCE", help="image folder, one image, or a video")
    lens.add_argument(
        "--board",
        metavar="SPEC",
        required=True,
        help="charuco:COLSxROWS:SQUARE_M:MARKER_M, e.g. charuco:9x6:0.04:0.03",
    )
    lens.add_argument(
        "--dictionary",
        metavar="D",
        default="DICT_5X5_100",
        help="the board's ArUco dictionary, case-insensitive (default DICT_5X5_100)",
    )
    lens.add_argument(
        "--step",
        metavar="N",
        type=positive_int,
        default=None,
        help="use every N-th frame (default: about 100 frames of a video, every image)",
    )
    lens.add_argument(
        "--max-views",
        metavar="N",
        type=positive_int,
        default=40,
        help="calibrate from at most N views, spread over the source (default 40)",
    )
    lens.add_argument(
        "--out",
        metavar="FILE",
        default="calibration.json",
        help="calibration.json to write or update (default calibration.json)",
    )
    lens.add_argument("--quiet", action="store_true", help="print nothing on success")
    lens.set_defaults(func=_cmd_lens)


def add_drive_parser(kinds: Any) -> None:
    """``calibrate drive LIVE.toml --robot NAME``: drive the excitation manoeuvre and calibrate."""
    p = kinds.add_parser(
        "drive",
        help="drive a live (or lab) robot through the excitation manoeuvre and calibrate",
        description="Drive the robot NAME of LIVE.toml through the excitation manoeuvre around "
        "where it stands, record the camera's track joined with the commands, and write "
        "calibration.json (docs/live.md). Exit codes as pixelpath run.",
    )
    p.add_argument("config", metavar="LIVE.toml")
    p.add_argument("--robot", required=True, metavar="NAME", help="the [[robots]] entry to drive")
    p.add_argument("--out", metavar="FILE", default="calibration.json")
    p.add_argument("--track-out", metavar="FILE", help="also write the track (track.csv format)")
    p.add_argument(
        "--radius-m",
        type=bounded_float(0.05, 100.0),
        default=0.5,
        help="free floor around the robot [m] (default 0.5): the manoeuvre stays inside it",
    )
    p.add_argument(
        "--duration",
        type=bounded_float(1.0, 3600.0),
        default=30.0,
        metavar="S",
        help="manoeuvre duration [s] (default 30; lengthened if too short to excite everything)",
    )
    p.add_argument(
        "--px-per-m",
        type=bounded_float(1.0, 1e6),
        default=300.0,
        help="rough image scale for the observer while no calibration exists (default 300)",
    )
    p.add_argument("--quiet", action="store_true")
    p.set_defaults(func=_cmd_drive)


def _cmd_drive(args: argparse.Namespace) -> int:
    from pixelpath.cli.run import open_camera
    from pixelpath.io import write_calibration
    from pixelpath.io.live_config import load_live_config, read_live_config
    from pixelpath.links import actuator_from_config
    from pixelpath.live.build import live_rate_hz
    from pixelpath.live.calibrate import drive_excitation, nominal_model
    from pixelpath.live.sensing import LiveSource

    out = Path(args.out)
    _check_out(out)
    track_out = Path(args.track_out) if args.track_out else None
    if track_out is not None:
        _check_out(track_out)
    config = read_live_config(args.config)
    robot = config.robot(args.robot)
    model: Any = None
    lens: Any = None
    try:  # the config's calibration, if it has one yet: only the observer uses it
        setup = load_live_config(args.config)
        model, lens = setup.image_model, setup.lens
    except ConfigError:  # no calibration yet (the usual case)
        if config.camera.lens_path is not None:
            from pixelpath.io.calibration_json import read_lens

            lens_path = Path(config.camera.lens_path).expanduser()
            if not lens_path.is_absolute():
                lens_path = Path(args.config).parent / lens_path
            lens = read_lens(lens_path)
    camera = open_camera(config, Path(args.config).parent)
    try:
        h, w = camera.first_shape[:2]
        size = (int(w), int(h))
        if model is None:
            model = nominal_model(size, args.px_per_m)
        one = config.model_copy(update={"robots": [robot]})

        def source(clock: Any) -> LiveSource:
            return LiveSource.build(
                clock,
                marker_ids={robot.name: robot.marker_id},
                detector_options=config.detector,
                dictionary=config.markers.dictionary,
                image_size_px=size,
                lens=lens,
            )

        actuator = actuator_from_config(one)
        try:
            result = drive_excitation(
                robot=robot,
                camera=camera,
                source_factory=source,
                actuator=actuator,
                model=model,
                image_size_px=size,
                rate_hz=live_rate_hz(config),
                free_radius_m=args.radius_m,
                duration_s=args.duration,
                supervisor=config.supervisor,
            )
        finally:
            actuator.close()
    finally:
        camera.close()
    if track_out is not None:
        from pixelpath.io import write_motion_track

        write_motion_track(track_out, result.track)
    write_calibration(out, result.calibration)
    _print(result.calibration, out, args.quiet, assumed_size=False)
    return EXIT_OK
