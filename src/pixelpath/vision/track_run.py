"""Detect markers in a video, camera or image folder and write them to CSV (``pixelpath track``).

:func:`run_track` is the whole command minus argument parsing. It writes ``out_dir/detections.csv``,
one row per detected marker per frame, sorted by ``(frame, marker_id)`` (the format:
:mod:`pixelpath.io.detections_csv`). Every detection of an allowed id is written (no border test, no
tracking): this is the raw detector output for offline analysis. With a lens model the corners are
undistorted (:meth:`~pixelpath.vision.lens.LensModel.undistort_points`) before the centre and heading
are computed, so every number in the CSV is in the ideal (undistorted) image; the annotated video
shows the frames as the camera saw them, with the detections drawn where they were found. The video
is H.264 MP4 (:class:`~pixelpath.vision.h264.H264Writer`) at the source's timing: each frame is shown
at its ``t_s``. The CSV (and the optional annotated video) are written to a temporary file in the same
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

from pixelpath.errors import ConfigError
from pixelpath.io.atomic import atomic_path
from pixelpath.io.detections_csv import open_detections_csv
from pixelpath.vision._cv import require_cv2
from pixelpath.vision.detect import DEFAULT_DICTIONARY, Detections, DetectorConfig, MarkerDetector
from pixelpath.vision.h264 import H264Writer
from pixelpath.vision.lens import LensModel, undistort_detections
from pixelpath.vision.markers import marker_center_px, marker_heading_img_rad
from pixelpath.vision.sources import DEFAULT_FPS, open_source
from pixelpath.vision.windowed import WindowedDetector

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
    time_source : str
        Where ``t_s`` came from (:attr:`~pixelpath.vision.sources.FrameSource.time_source`), e.g.
        ``"timestamps"``, or ``"timestamps, then frame_rate from frame 57"``.
    not_allowed : int
        Detections dropped because their id is not allowed.
    undistorted : bool
        A lens model undistorted the detections.
    """

    frames: int
    frames_with_detections: int
    detections: int
    detection_rate: float
    processing_fps: float
    csv_path: Path
    video_path: Path | None
    interrupted: bool = False
    time_source: str = "frame_rate"
    not_allowed: int = 0
    undistorted: bool = False

    def to_text(self) -> str:
        """A few human-readable lines for the CLI."""
        lines = [
            f"frames: {self.frames}",
            f"frames with detections: {self.frames_with_detections} "
            f"({100.0 * self.detection_rate:.1f} %)",
            f"detections: {self.detections}",
        ]
        if self.not_allowed:
            lines.append(f"ignored (id not allowed): {self.not_allowed}")
        lines += [
            f"t_s from: {self.time_source}",
            f"undistorted by the lens model: {'yes' if self.undistorted else 'no'}",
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


def run_track(
    source: str,
    *,
    out_dir: Path,
    dictionary: str = DEFAULT_DICTIONARY,
    detector_config: DetectorConfig | None = None,
    lens: LensModel | None = None,
    fps: float | None = None,
    video_out: Path | None = None,
    max_frames: int | None = None,
    progress: bool = False,
    windowed_every: int | None = None,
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
        ArUco dictionary name (case-insensitive); ignored when ``detector_config`` is given.
    detector_config : DetectorConfig, optional
        The full detector configuration (dictionary or dictionary file, allowed ids, thresholds).
    lens : LensModel, optional
        Undistort every detection with this lens (its image size must be the frames').
    fps : float, optional
        Force ``t_s = frame / fps`` (otherwise the video's timestamps, or 30 fps for images).
    video_out : Path, optional
        Also write an annotated H.264 MP4 here: outlines, ids, heading arrows, TL corner circled.
    max_frames : int, optional
        Stop after this many frames. A camera runs until Ctrl-C otherwise, which ends the run
        normally (``TrackSummary.interrupted``) with the output complete up to that frame.
    windowed_every : int, optional
        Detect in windows around the tracked markers, with a full-frame pass at least every this
        many frames (and, with ``allowed_ids``, whenever one of them is not tracked). Faster where
        few markers are in a large frame; a marker that enters the view outside a window is found
        by the next full pass. Default: full frames only.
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
    config = (
        detector_config if detector_config is not None else DetectorConfig(dictionary=dictionary)
    )
    full = MarkerDetector.from_config(config)
    detector: MarkerDetector | WindowedDetector = full
    if windowed_every is not None:  # windows around tracked markers, a full pass every N frames
        detector = WindowedDetector(full, full_every=windowed_every, expected=config.allowed_ids)
    if video_out is not None:
        from pixelpath.vision.h264 import require_av

        require_av()  # before any output exists
    sources_used: list[tuple[int, str]] = []
    not_allowed = 0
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
        video: H264Writer | None = None
        if video_out is not None:
            video_out = Path(video_out)
            video_out.parent.mkdir(parents=True, exist_ok=True)
            tmp_video = stack.enter_context(atomic_path(video_out, ".mp4"))
            video = H264Writer(tmp_video, fps=frames_in.nominal_fps or DEFAULT_FPS)
            stack.callback(video.close)  # closed before the file is moved into place
        bar = _progress_bar(stack, total) if progress else None
        with open_detections_csv(tmp_csv) as writer:
            try:
                for frame in frames_in:
                    det = _sorted(detector.detect(frame.image))
                    not_allowed += det.not_allowed
                    src = frames_in.time_source
                    if not sources_used or sources_used[-1][1] != src:
                        sources_used.append((frame.frame_index, src))
                    corners = det.corners_px
                    if lens is not None and len(det):
                        _check_lens(lens, frame.image, source)
                        corners = undistort_detections(det, lens).corners_px
                    writer.write(
                        frame.frame_index,
                        frame.t_s,
                        det.ids,
                        corners,
                        marker_center_px(corners),
                        marker_heading_img_rad(corners),
                        t_source=src,
                    )
                    frames += 1
                    n_det += len(det)
                    with_det += int(len(det) > 0)
                    if video is not None:
                        where = f"{source} frame {frame.frame_index}"
                        video.write(annotate(frame.image, det), frame.t_s, where=where)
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
        time_source=", then ".join(
            src if k == 0 else f"{src} from frame {i}" for k, (i, src) in enumerate(sources_used)
        )
        or "none (no frames)",
        not_allowed=not_allowed,
        undistorted=lens is not None,
    )


def _sorted(det: Detections) -> Detections:
    """Detections in the CSV's order: by marker id, then by position (u, v) for repeated ids."""
    if len(det) < 2:
        return det
    c = det.corners_px.mean(axis=1)
    order = np.lexsort((c[:, 1], c[:, 0], det.ids))
    return Detections(det.ids[order], det.corners_px[order], det.not_allowed)


def _check_lens(lens: LensModel, image: NDArray[np.uint8], source: str) -> None:
    size = (int(image.shape[1]), int(image.shape[0]))
    if size != lens.image_size_px:
        w, h = lens.image_size_px
        raise ConfigError(
            f"--calibration: the lens was calibrated for {w}x{h} images, {source} has "
            f"{size[0]}x{size[1]}"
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
