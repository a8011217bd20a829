"""``network.json``: the floor homographies between overlapping cameras' images, and its inputs.

Written by ``pixelpath calibrate network``::

    {
      "kind": "pixelpath.camera_network",
      "format_version": 1,
      "links": [
        {"a": "left", "b": "middle", "image_to_image": [[...], [...], [...]],
         "pairs": 240, "inliers": 236, "rms_px": 0.11, "max_px": 0.42, "source": "tracks"}
      ],
      "created_by": "pixelpath 0.1.0"
    }

``image_to_image`` maps image ``a`` pixels to image ``b`` pixels for floor points. The inputs are a
CSV of shared floor points (``u_a_px, v_a_px, u_b_px, v_b_px``: landmarks, tape marks) or two
``detections.csv`` files of the same markers seen by both cameras, joined on marker id and time.
"""

from __future__ import annotations

import json
import math
import os
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from pixelpath import __version__
from pixelpath._types import FloatArray, IntArray
from pixelpath.errors import ConfigError
from pixelpath.geometry.homography import Homography
from pixelpath.geometry.transfer import ImageTransfer, TransferFit
from pixelpath.io.atomic import atomic_write_text
from pixelpath.io.detections_csv import CSV_HEADER
from pixelpath.io.track_csv import csv_number, csv_rows

__all__ = [
    "NETWORK_KIND",
    "PAIR_COLUMNS",
    "Detections",
    "NetworkLink",
    "match_detections",
    "read_detections",
    "read_image_pairs",
    "read_network",
    "write_network",
]

NETWORK_KIND = "pixelpath.camera_network"
FORMAT_VERSION = 1
PAIR_COLUMNS = ("u_a_px", "v_a_px", "u_b_px", "v_b_px")


def read_image_pairs(path: str | os.PathLike[str]) -> tuple[FloatArray, FloatArray]:
    """Shared floor points from a CSV with columns ``u_a_px, v_a_px, u_b_px, v_b_px``.

    Returns ``(points_a_px, points_b_px)``, each ``(n, 2)``; errors name the file, line, column.
    """
    source = Path(path).name
    rows = [
        [csv_number(source, line, c, row[c]) for c in PAIR_COLUMNS]
        for line, row in csv_rows(path, PAIR_COLUMNS)
    ]
    if not rows:
        raise ConfigError(f"{source}: no data rows")
    a = np.array(rows, dtype=np.float64)
    return a[:, :2].copy(), a[:, 2:].copy()


@dataclass(frozen=True, slots=True)
class Detections:
    """The rows of a ``detections.csv``: time [s] ``(n,)``, marker id ``(n,)``, centre ``(n, 2)``."""

    t_s: FloatArray
    marker_id: IntArray
    position_px: FloatArray


def read_detections(path: str | os.PathLike[str]) -> Detections:
    """Read ``pixelpath track``'s ``detections.csv`` (see :mod:`pixelpath.io.detections_csv`)."""
    source = Path(path).name
    t, ids, pos = [], [], []
    for line, row in csv_rows(path, CSV_HEADER):
        t.append(csv_number(source, line, "t_s", row["t_s"]))
        mid = csv_number(source, line, "marker_id", row["marker_id"])
        if mid != int(mid) or mid < 0:
            raise ConfigError(
                f"{source}: line {line}, column marker_id: must be an integer >= 0, got "
                f"{row['marker_id']!r}"
            )
        ids.append(int(mid))
        pos.append([csv_number(source, line, c, row[c]) for c in ("u_px", "v_px")])
    if not t:
        raise ConfigError(f"{source}: no data rows")
    return Detections(
        np.array(t, dtype=np.float64), np.array(ids, dtype=np.intp), np.array(pos, dtype=np.float64)
    )


def match_detections(
    a: Detections, b: Detections, *, max_dt_s: float, marker_id: int | None = None
) -> tuple[FloatArray, FloatArray]:
    """Pair the detections of the same marker in two cameras taken within ``max_dt_s`` of each other.

    Each detection in ``a`` is paired with the nearest-in-time detection of the same marker in
    ``b``; pairs further apart than ``max_dt_s`` are dropped. The cameras' clocks must agree (the
    live system stamps frames on one monotonic clock).

    Returns
    -------
    points_a_px, points_b_px : ndarray, shape (n, 2)
    """
    if not (math.isfinite(max_dt_s) and max_dt_s > 0):
        raise ConfigError(f"max_dt_s: must be a finite number > 0, got {max_dt_s!r}")
    ids = np.intersect1d(a.marker_id, b.marker_id)
    if marker_id is not None:
        ids = ids[ids == marker_id]
    out_a: list[FloatArray] = []
    out_b: list[FloatArray] = []
    for m in ids:
        ia, ib = np.flatnonzero(a.marker_id == m), np.flatnonzero(b.marker_id == m)
        ib = ib[np.argsort(b.t_s[ib], kind="stable")]
        tb = b.t_s[ib]
        k = np.clip(np.searchsorted(tb, a.t_s[ia]), 1, max(1, len(tb) - 1))
        lo = np.maximum(k - 1, 0)
        hi = np.minimum(k, len(tb) - 1)
        pick = np.where(np.abs(tb[lo] - a.t_s[ia]) <= np.abs(tb[hi] - a.t_s[ia]), lo, hi)
        ok = np.abs(tb[pick] - a.t_s[ia]) <= max_dt_s
        out_a.append(a.position_px[ia[ok]])
        out_b.append(b.position_px[ib[pick[ok]]])
    if not out_a:
        return np.zeros((0, 2)), np.zeros((0, 2))
    return np.concatenate(out_a), np.concatenate(out_b)


@dataclass(frozen=True, slots=True)
class NetworkLink:
    """One overlapping pair of ``network.json``."""

    a: str
    b: str
    fit: TransferFit
    pairs: int
    source: str


def write_network(path: str | os.PathLike[str], links: Sequence[NetworkLink]) -> None:
    """Write ``network.json`` atomically."""
    doc = {
        "kind": NETWORK_KIND,
        "format_version": FORMAT_VERSION,
        "links": [
            {
                "a": link.a,
                "b": link.b,
                "image_to_image": link.fit.transfer.image_to_image.matrix.tolist(),
                "pairs": int(link.pairs),
                "inliers": int(np.count_nonzero(link.fit.inliers)),
                "rms_px": float(link.fit.rms_px),
                "max_px": float(link.fit.max_px),
                "source": link.source,
            }
            for link in links
        ],
        "created_by": f"pixelpath {__version__}",
    }
    atomic_write_text(path, json.dumps(doc, indent=2, allow_nan=False) + "\n")


def read_network(path: str | os.PathLike[str]) -> dict[tuple[str, str], ImageTransfer]:
    """The links of a ``network.json``: ``{(a, b): ImageTransfer}`` (image a -> image b)."""
    source = Path(path).name
    try:
        doc: Any = json.loads(Path(path).read_text(encoding="utf-8"), parse_constant=float)
    except OSError as exc:
        raise ConfigError(f"{source}: cannot read: {exc.strerror or exc}") from exc
    except ValueError as exc:
        raise ConfigError(f"{source}: not valid JSON: {exc}") from exc
    if not isinstance(doc, dict) or doc.get("kind") != NETWORK_KIND:
        raise ConfigError(f"{source}: kind: expected {NETWORK_KIND!r}, got {_kind(doc)}")
    if doc.get("format_version") != FORMAT_VERSION:
        raise ConfigError(
            f"{source}: format_version: expected {FORMAT_VERSION}, got {doc.get('format_version')!r}"
        )
    links = doc.get("links")
    if not isinstance(links, list) or not links:
        raise ConfigError(f"{source}: links: expected a non-empty list")
    out: dict[tuple[str, str], ImageTransfer] = {}
    for k, link in enumerate(links):
        where = f"{source}: links[{k}]"
        if not isinstance(link, dict):
            raise ConfigError(f"{where}: expected a table")
        a, b = link.get("a"), link.get("b")
        if not (isinstance(a, str) and a and isinstance(b, str) and b):
            raise ConfigError(f"{where}: a, b: expected two camera names, got {a!r}, {b!r}")
        if (a, b) in out or (b, a) in out:
            raise ConfigError(f"{where}: the pair ({a!r}, {b!r}) is given twice")
        try:
            out[(a, b)] = ImageTransfer(Homography(np.array(link.get("image_to_image"), float)))
        except (ConfigError, TypeError, ValueError) as exc:
            raise ConfigError(f"{where}: image_to_image: {exc}") from None
    return out


def _kind(doc: Any) -> str:
    if isinstance(doc, dict):
        return repr(doc.get("kind"))
    return f"a JSON {type(doc).__name__}"
