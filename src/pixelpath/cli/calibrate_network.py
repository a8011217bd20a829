"""``pixelpath calibrate network``: the floor homographies between overlapping cameras' images.

    pixelpath calibrate network --pairs left:middle:landmarks.csv \\
        --tracks middle:right:det_middle.csv:det_right.csv --out network.json

Each ``--pairs A:B:FILE`` reads shared floor points (``u_a_px, v_a_px, u_b_px, v_b_px``); each
``--tracks A:B:DET_A:DET_B`` joins two ``detections.csv`` of the same markers on marker id and time.
Every link is fitted (RANSAC over four-point DLT, then DLT on the inliers) and reported with its
RMS transfer error; the cameras must form one connected network.
"""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any

from pixelpath.cli._console import EXIT_OK, bounded_float, summary
from pixelpath.errors import ConfigError

__all__ = ["add_network_parser"]


def _spec(n: int, what: str) -> Any:
    def parse(text: str) -> list[str]:
        parts = text.split(":")
        if len(parts) != n or not all(parts):
            raise argparse.ArgumentTypeError(f"expected {what}, got {text!r}")
        return parts

    return parse


def _cmd_network(args: argparse.Namespace) -> int:
    from pixelpath.geometry.transfer import ImageTransfer, fit_image_transfer
    from pixelpath.io.network_json import (
        NetworkLink,
        match_detections,
        read_detections,
        read_image_pairs,
        write_network,
    )

    if not (args.pairs or args.tracks):
        raise ConfigError("calibrate network: give at least one --pairs or --tracks")
    out = Path(args.out)
    if out.is_dir():
        raise ConfigError(f"--out: {out} is a directory")
    inputs: list[tuple[str, str, Any, Any, str]] = []
    for a, b, path in args.pairs or []:
        pa, pb = read_image_pairs(path)
        inputs.append((a, b, pa, pb, "points"))
    for a, b, path_a, path_b in args.tracks or []:
        pa, pb = match_detections(
            read_detections(path_a), read_detections(path_b), max_dt_s=args.max_dt_s
        )
        if len(pa) < 4:
            raise ConfigError(
                f"--tracks {a}:{b}: only {len(pa)} detections of the same marker within "
                f"{args.max_dt_s} s in both files (need at least 4)"
            )
        inputs.append((a, b, pa, pb, "tracks"))
    links: list[NetworkLink] = []
    seen: set[frozenset[str]] = set()
    for a, b, pa, pb, kind in inputs:
        if a == b:
            raise ConfigError(f"calibrate network: link {a}:{b} joins a camera to itself")
        if frozenset((a, b)) in seen:
            raise ConfigError(f"calibrate network: the pair {a}:{b} is given twice")
        seen.add(frozenset((a, b)))
        fit = fit_image_transfer(pa, pb, threshold_px=args.threshold_px)
        links.append(NetworkLink(a, b, fit, len(pa), kind))
    # the cameras must form one network (checked before anything is written)
    names = sorted({n for link in links for n in (link.a, link.b)})
    graph: dict[tuple[str, str], ImageTransfer] = {(x.a, x.b): x.fit.transfer for x in links}
    _check_connected(names, graph)
    write_network(out, links)
    if not args.quiet:
        rows = [
            (
                f"{x.a} → {x.b}",
                f"{x.fit.rms_px:.3f} px RMS, max {x.fit.max_px:.3f} px, "
                f"{int(x.fit.inliers.sum())}/{x.pairs} inliers ({x.source})",
            )
            for x in links
        ]
        rows.append(("written", str(out)))
        summary("camera network", rows)
    return EXIT_OK


def _check_connected(names: list[str], graph: dict[tuple[str, str], Any]) -> None:
    reach = {names[0]}
    changed = True
    while changed:
        changed = False
        for a, b in graph:
            if (a in reach) != (b in reach):
                reach |= {a, b}
                changed = True
    missing = [n for n in names if n not in reach]
    if missing:
        raise ConfigError(
            f"calibrate network: {', '.join(missing)} share no overlap with {names[0]} "
            "(directly or through other cameras)"
        )


def add_network_parser(kinds: Any) -> None:
    """Add ``calibrate network`` to the ``calibrate`` subparsers."""
    net = kinds.add_parser(
        "network", help="the homographies between overlapping cameras' images (network.json)"
    )
    net.add_argument(
        "--pairs",
        metavar="A:B:FILE.csv",
        action="append",
        type=_spec(3, "A:B:FILE.csv"),
        help="shared floor points u_a_px,v_a_px,u_b_px,v_b_px of cameras A and B (repeatable)",
    )
    net.add_argument(
        "--tracks",
        metavar="A:B:DET_A.csv:DET_B.csv",
        action="append",
        type=_spec(4, "A:B:DET_A.csv:DET_B.csv"),
        help="two detections.csv of the same markers seen by A and B (repeatable)",
    )
    net.add_argument(
        "--max-dt-s",
        metavar="S",
        type=bounded_float(1e-6, 10.0),
        default=0.015,
        help="detections at most this far apart in time are paired (default 0.015 s)",
    )
    net.add_argument(
        "--threshold-px",
        metavar="PX",
        type=bounded_float(1e-3, 1e3),
        default=3.0,
        help="RANSAC inlier threshold on the transfer error (default 3 px)",
    )
    net.add_argument("--out", metavar="FILE", default="network.json")
    net.add_argument("--quiet", action="store_true", help="print nothing on success")
    net.set_defaults(func=_cmd_network)
