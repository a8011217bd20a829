"""False marker detections per dictionary on frames with no markers (random textures and clutter).

    python benchmarks/bench_false_ids.py [--frames N] [--seed S] [--json out.json]

Renders ``N`` frames (default 40) of each clutter kind of :func:`pixelpath.sim.render.render_clutter`
at 1280x720 — smooth noise, random blocks, printed-symbol-like glyphs (a black border around a random
3-7 cell grid), checkerboards, text and blobs — and runs OpenCV's ArUco detector with pixelpath's
settings (:class:`~pixelpath.vision.detect.DetectorConfig` defaults) for each dictionary on the
same frames. Every detection is false. The table gives false detections per 100 frames for each
kind, the total, and the total when only ids 0-9 are allowed (a 10-robot whitelist). The evidence for
the default dictionary in docs/vision.md.
"""

from __future__ import annotations

import argparse
import json

import numpy as np

from pixelpath.sim.render import CLUTTER_KINDS, render_clutter
from pixelpath.vision.detect import DetectorConfig, MarkerDetector

W, H = 1280, 720
DICTIONARIES = (
    "DICT_4X4_50",
    "DICT_4X4_1000",
    "DICT_5X5_50",
    "DICT_5X5_100",
    "DICT_6X6_50",
    "DICT_7X7_50",
    "DICT_ARUCO_ORIGINAL",
    "DICT_APRILTAG_16h5",
    "DICT_APRILTAG_25h9",
    "DICT_APRILTAG_36h11",
    "DICT_ARUCO_MIP_36h12",
)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--frames", type=int, default=40, help="frames per clutter kind")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--json", type=str, default=None, help="also write the numbers here")
    args = parser.parse_args()
    rng = np.random.default_rng(args.seed)
    frames = {k: [render_clutter(W, H, k, rng) for _ in range(args.frames)] for k in CLUTTER_KINDS}
    res: dict[str, dict[str, float]] = {}
    head = f"{'dictionary':22s}" + "".join(f"{k:>10s}" for k in CLUTTER_KINDS)
    print(f"false detections per 100 frames ({args.frames} frames per kind, {W}x{H})")
    print(head + f"{'all':>10s}{'ids 0-9':>10s}")
    for name in DICTIONARIES:
        detector = MarkerDetector.from_config(DetectorConfig(dictionary=name, refine="none"))
        row: dict[str, float] = {}
        total = allowed = 0
        for kind, images in frames.items():
            ids = np.concatenate([detector.detect(im).ids for im in images])
            row[kind] = 100.0 * len(ids) / len(images)
            total += len(ids)
            allowed += int(np.sum(ids < 10))
        n = sum(len(v) for v in frames.values())
        row["all"] = 100.0 * total / n
        row["ids_0_9"] = 100.0 * allowed / n
        res[name] = row
        cells = "".join(f"{row[k]:10.1f}" for k in CLUTTER_KINDS)
        print(f"{name:22s}{cells}{row['all']:10.1f}{row['ids_0_9']:10.1f}")
    if args.json:
        with open(args.json, "w", encoding="utf-8") as fh:
            json.dump(
                {"frames_per_kind": args.frames, "seed": args.seed, "rates": res}, fh, indent=2
            )


if __name__ == "__main__":
    main()
