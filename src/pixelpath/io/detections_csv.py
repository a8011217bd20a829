"""``detections.csv``: the raw marker detections of ``pixelpath track``, one row per marker per frame::

    frame,t_s,marker_id,u_px,v_px,heading_rad,c0_u_px,c0_v_px,c1_u_px,c1_v_px,c2_u_px,c2_v_px,c3_u_px,c3_v_px,t_source

``u_px, v_px`` is the image of the marker centre (the intersection of the diagonals),
``heading_rad`` the image heading of the marker's up axis at that point (``atan2(dv, du)``, v down,
so positive is clockwise on screen), ``c0 .. c3`` the corners TL, TR, BR, BL; pixel origin at the
centre of the top-left pixel. ``t_source`` says where ``t_s`` came from: ``timestamps`` (the
video's own), ``frame_rate`` (frame index / the declared or default rate), ``forced_fps`` (``--fps``)
or ``clock`` (a live camera). Rows are sorted by ``(frame, marker_id)``.
"""

from __future__ import annotations

import contextlib
import csv
from collections.abc import Iterator
from pathlib import Path
from typing import TextIO

import numpy as np
from numpy.typing import NDArray

__all__ = ["CSV_HEADER", "DetectionsWriter", "detection_rows", "open_detections_csv"]

CSV_HEADER = (
    "frame",
    "t_s",
    "marker_id",
    "u_px",
    "v_px",
    "heading_rad",
    "c0_u_px",
    "c0_v_px",
    "c1_u_px",
    "c1_v_px",
    "c2_u_px",
    "c2_v_px",
    "c3_u_px",
    "c3_v_px",
    "t_source",
)


def detection_rows(
    frame: int,
    t_s: float,
    ids: NDArray[np.int_],
    corners_px: NDArray[np.float64],
    centers_px: NDArray[np.float64],
    headings_rad: NDArray[np.float64],
    *,
    t_source: str = "",
) -> Iterator[list[str]]:
    """The CSV rows of one frame: ``ids`` (N,), ``corners_px`` (N, 4, 2), ``centers_px`` (N, 2),
    ``headings_rad`` (N,), in the given order."""
    for marker_id, corners, c, h in zip(ids, corners_px, centers_px, headings_rad, strict=True):
        row = [
            str(frame),
            f"{t_s:.6f}",
            str(int(marker_id)),
            f"{c[0]:.4f}",
            f"{c[1]:.4f}",
            f"{h:.6f}",
        ]
        row.extend(f"{x:.4f}" for x in corners.reshape(-1))
        row.append(t_source)
        yield row


class DetectionsWriter:
    """Writes the rows of :data:`CSV_HEADER` to an open text file (see :func:`open_detections_csv`)."""

    def __init__(self, fh: TextIO) -> None:
        self._writer = csv.writer(fh, lineterminator="\n")

    def header(self) -> None:
        """Write the header row."""
        self._writer.writerow(CSV_HEADER)

    def write(
        self,
        frame: int,
        t_s: float,
        ids: NDArray[np.int_],
        corners_px: NDArray[np.float64],
        centers_px: NDArray[np.float64],
        headings_rad: NDArray[np.float64],
        *,
        t_source: str = "",
    ) -> None:
        """Write the detections of one frame (shapes as in :func:`detection_rows`)."""
        self._writer.writerows(
            detection_rows(frame, t_s, ids, corners_px, centers_px, headings_rad, t_source=t_source)
        )


@contextlib.contextmanager
def open_detections_csv(path: Path) -> Iterator[DetectionsWriter]:
    """Open ``path`` for writing, write the header, and yield a :class:`DetectionsWriter`."""
    with path.open("w", newline="", encoding="utf-8") as fh:
        writer = DetectionsWriter(fh)
        writer.header()
        yield writer
