"""Detect markers in a video, camera or image folder and write them to CSV (``pixelpath track``).

:func:`run_track` is the whole command minus argument parsing. It writes ``out_dir/detections.csv``,
one row per detected marker per frame (the format: :mod:`pixelpath.io.detections_csv`). Every
detection is written (no id filtering, no border test): this is the raw detector output for offline
analysis. The CSV (and the optional annotated video) are written to a temporary file in the same
folder and moved into place only when the run succeeds, so an error never leaves a half-written file
behind.
"""

from __future__ import annotations

import contextlib
import sys
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from pixelpath.errors import ConfigError, VisionError
from pixelpath.io.atomic import atomic_path
from pixelpath.io.detections_csv import open_detections_csv
from pixelpath.vision._cv import require_cv2
from pixelpath.vision.detect import DEFAULT_DICTIONARY, Detections, MarkerDetector
from pixelpath.vision.markers import marker_center_px, marker_heading_img_rad
from pixelpath.vision.sources import DEFAULT_FPS, open_source

__all__ = ["TrackSummary", "annotate", "run_track"]


@dataclass(frozen=True, slots=True)
class TrackSummary:
    """What :func:`run_track` did.

    Attributes
    ----------
    frames : int
        Frames processed.
    frames_with_detections : int
        Frames with at least one marker.
    detections : int
        Markers detected, summed over frames (rows of the CSV).
    detection_rate : float
        ``frames_with_detections / frames`` (0 for no frames).
    processing_fps : float
        Frames per second of wall time for the whole loop (reading, detecting, writing).
    csv_path : Path
    video_path : Path or None
    interrupted : bool
        The run was stopped with Ctrl-C; the files hold every frame processed until then.
    """

    frames: int
    frames_with_detections: int
    detections: int
    detection_rate: float
    processing_fps: float
    csv_path: Path
    video_path: Path | None
    interrupted: bool = False

    def to_text(self) -> str:
        """A few human-readable lines for the CLI."""
        lines = [
            f"frames: {self.frames}",
            f"frames with detections: {self.frames_with_detections} "
            f"({100.0 * self.detection_rate:.1f} %)",
            f"detections: {self.detections}",
            f"processing: {self.processing_fps:.1f} frames/s",
            f"csv: {self.csv_path}",
        ]
        if self.video_path is not None:
            lines.append(f"video: {self.video_path}")
        if self.interrupted:
            lines.append("stopped by Ctrl-C; the output covers the frames up to then")
        return "\n".join(lines)


def annotate(image: NDArray[np.uint8], detections: Detections) -> NDArray[np.uint8]:
    """A BGR copy of ``image`` with marker outlines, ids and heading arrows drawn on it."""
    cv2 = require_cv2()
    out = cv2.cvtColor(image, cv2.COLOR_GRAY2BGR) if image.ndim == 2 else image.copy()
    if len(detections) == 0:
        result: NDArray[np.uint8] = out
        return result
    centers = marker_center_px(detections.corners_px)
    headings = marker_heading_img_rad(detections.corners_px)
    shift = 4
    scale = 1 << shift
    for marker_id, corners, c, h in zip(
        detections.ids, detections.corners_px, centers, headings, strict=True
    ):
        pts = np.rint(corners * scale).astype(np.int32).reshape(-1, 1, 2)
        cv2.polylines(out, [pts], True, (0, 220, 0), 1, cv2.LINE_AA, shift)
        tl = np.rint(corners[0] * scale).astype(np.int32)
        cv2.circle(out, (int(tl[0]), int(tl[1])), 3 * scale, (0, 0, 255), 1, cv2.LINE_AA, shift)
        side = float(np.mean(np.linalg.norm(corners - np.roll(corners, 1, axis=0), axis=1)))
        tip = c + 0.9 * side * np.array([np.cos(h), np.sin(h)])
        a = np.rint(c * scale).astype(np.int32)
        b = np.rint(tip * scale).astype(np.int32)
        cv2.arrowedLine(
            out,
            (int(a[0]), int(a[1])),
            (int(b[0]), int(b[1])),
            (255, 128, 0),
            2,
            cv2.LINE_AA,
            shift,
            0.25,
        )
        cv2.putText(
            out,
            str(int(marker_id)),
            (int(c[0] + 0.6 * side), int(c[1] - 0.6 * side)),
            cv2.FONT_HERSHEY_SIMPLEX,
            0.5,
            (0, 255, 255),
            1,
            cv2.LINE_AA,
        )
    result = out
    return result


class _VideoOut:
    def __init__(self, path: Path, fps: float) -> None:
        self._cv2 = require_cv2()
        self._path = path
        self._fps = fps
        self._writer: Any = None
        self._size: tuple[int, int] | None = None

    def write(self, image: NDArray[np.uint8], where: str) -> None:
        size = (int(image.shape[1]), int(image.shape[0]))
        if self._writer is None:
            fourcc = self._cv2.VideoWriter_fourcc(*"mp4v")
            self._writer = self._cv2.VideoWriter(str(self._path), fourcc, self._fps, size, True)
            if not self._writer.isOpened():
                raise VisionError(f"{self._path}: cannot open a video writer (mp4v)")
            self._size = size
        elif self._size is not None and size != self._size:
            raise VisionError(
                f"{where}: frame size {size[0]}x{size[1]} differs from the first frame's "
                f"{self._size[0]}x{self._size[1]}; the annotated video needs one size"
            )
        self._writer.write(image)

    def close(self) -> None:
        if self._writer is not None:
            self._writer.release()
            self._writer = None


def run_track(
    source: str,
    *,
    out_dir: Path,
    dictionary: str = DEFAULT_DICTIONARY,
    fps: float | None = None,
    video_out: Path | None = None,
    max_frames: int | None = None,
    progress: bool = False,
) -> TrackSummary:
    """Detect markers in every frame of ``source`` and write ``out_dir/detections.csv``.

    Parameters
    ----------
    source : str
        Video file, camera index (all digits), folder of images, or one image
        (see :func:`~pixelpath.vision.sources.open_source`).
    out_dir : Path
        Output folder, created if missing.
    dictionary : str
        ArUco dictionary name.
    fps : float, optional
        Force ``t_s = frame / fps`` (otherwise the video's timestamps, or 30 fps for images).
    video_out : Path, optional
        Also write an annotated mp4 (mp4v) here: outlines, ids, heading arrows, TL corner circled.
    max_frames : int, optional
        Stop after this many frames. A camera runs until Ctrl-C otherwise, which ends the run
        normally (``TrackSummary.interrupted``) with the output complete up to that frame.
    progress : bool
        Show a progress bar on stderr.

    Returns
    -------
    TrackSummary

    Raises
    ------
    VisionError
        The source cannot be opened or read, or the video cannot be written.
    ConfigError
        A bad dictionary name, ``fps`` or ``max_frames``.
    """
    if max_frames is not None and (int(max_frames) != max_frames or max_frames < 1):
        raise ConfigError(f"max_frames must be an integer >= 1, got {max_frames}")
    detector = MarkerDetector(dictionary)
    out_dir = Path(out_dir)
    csv_path = out_dir / "detections.csv"
    frames = with_det = n_det = 0
    interrupted = False
    t_start = time.perf_counter()
    with open_source(source, fps=fps) as frames_in, contextlib.ExitStack() as stack:
        try:
            out_dir.mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            raise ConfigError(
                f"{out_dir}: cannot create the output folder ({exc.strerror})"
            ) from exc
        total = frames_in.frame_count
        if max_frames is not None:
            total = max_frames if total is None else min(total, max_frames)
        tmp_csv = stack.enter_context(atomic_path(csv_path, ".csv"))
        video: _VideoOut | None = None
        if video_out is not None:
            video_out = Path(video_out)
            video_out.parent.mkdir(parents=True, exist_ok=True)
            tmp_video = stack.enter_context(atomic_path(video_out, video_out.suffix or ".mp4"))
            video = _VideoOut(tmp_video, frames_in.nominal_fps or DEFAULT_FPS)
            stack.callback(video.close)  # released before the file is moved into place
        bar = _progress_bar(stack, total) if progress else None
        with open_detections_csv(tmp_csv) as writer:
            try:
                for frame in frames_in:
                    det = detector.detect(frame.image)
                    writer.write(
                        frame.frame_index,
                        frame.t_s,
                        det.ids,
                        det.corners_px,
                        marker_center_px(det.corners_px),
                        marker_heading_img_rad(det.corners_px),
                    )
                    frames += 1
                    n_det += len(det)
                    with_det += int(len(det) > 0)
                    if video is not None:
                        where = f"{source} frame {frame.frame_index}"
                        video.write(annotate(frame.image, det), where)
                    if bar is not None:
                        bar()
                    if max_frames is not None and frames >= max_frames:
                        break
            except KeyboardInterrupt:  # Ctrl-C ends a camera run: keep the complete rows so far
                interrupted = True
    elapsed = time.perf_counter() - t_start
    return TrackSummary(
        frames=frames,
        frames_with_detections=with_det,
        detections=n_det,
        detection_rate=with_det / frames if frames else 0.0,
        processing_fps=frames / elapsed if elapsed > 0 else float("inf"),
        csv_path=csv_path,
        video_path=video_out,
        interrupted=interrupted,
    )


def _progress_bar(stack: contextlib.ExitStack, total: int | None) -> Any:
    """Start a rich progress bar on stderr; returns a callable that advances it by one frame."""
    from rich.console import Console
    from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn

    bar = Progress(
        TextColumn("tracking"),
        BarColumn(),
        MofNCompleteColumn(),
        TimeElapsedColumn(),
        console=Console(file=sys.stderr),
        transient=True,
    )
    stack.enter_context(bar)
    task = bar.add_task("frames", total=total)
    return lambda: bar.advance(task)
