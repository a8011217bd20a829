"""The CSV inputs of calibration: the motion track and the image/ground point pairs.

``t_s, u_px, v_px, speed_mps, turn_radps`` (a :class:`~pixelpath.calibration.MotionTrack`; missing
detections as empty ``u_px, v_px``) and ``u_px, v_px, x_m, y_m``. Writing is atomic.

CSV files have a header row; columns may come in any order, unknown columns are an error. Errors name
the file, the line (1-based, the header is line 1) and the column.
"""

from __future__ import annotations

import csv
import math
import os
import re
import stat
from collections.abc import Iterator, Sequence
from pathlib import Path

import numpy as np
from numpy.typing import ArrayLike

from pixelpath._types import FloatArray
from pixelpath.calibration.motion import MotionTrack
from pixelpath.errors import ConfigError
from pixelpath.io.atomic import atomic_write_text

__all__ = [
    "MOTION_COLUMNS",
    "POINT_COLUMNS",
    "csv_number",
    "csv_rows",
    "read_motion_track",
    "read_point_pairs",
    "write_motion_track",
    "write_point_pairs",
]


MOTION_COLUMNS = ("t_s", "u_px", "v_px", "speed_mps", "turn_radps")
POINT_COLUMNS = ("u_px", "v_px", "x_m", "y_m")


#: Limits on a CSV input: file size [bytes], data rows, characters per cell, |number|.
MAX_CSV_BYTES = 200_000_000
MAX_CSV_ROWS = 2_000_000
MAX_CELL_CHARS = 64
MAX_ABS_VALUE = 1e12

# plain ASCII decimal numbers only: no "_", no "+" sign, no full-width digits, no nan/inf/hex
_NUMBER = re.compile(r"-?(?:[0-9]+(?:\.[0-9]*)?|\.[0-9]+)(?:[eE][-+]?[0-9]+)?")


def _short(text: str) -> str:
    return repr(text) if len(text) <= 40 else f"{text[:30]!r}... ({len(text)} chars)"


def _rows(
    path: str | os.PathLike[str], columns: Sequence[str]
) -> Iterator[tuple[int, dict[str, str]]]:
    """Yield (line number, {column: cell}) of a CSV with exactly ``columns`` (any order).

    Only regular UTF-8 files up to :data:`MAX_CSV_BYTES` with at most :data:`MAX_CSV_ROWS` rows of
    cells up to :data:`MAX_CELL_CHARS` characters; anything else is a ConfigError naming the line.
    """
    source = Path(path).name
    try:
        st = os.stat(path)
        if not stat.S_ISREG(st.st_mode):
            raise ConfigError(f"{source}: not a regular file (a directory, device, FIFO or socket)")
        if st.st_size > MAX_CSV_BYTES:
            raise ConfigError(f"{source}: too large ({st.st_size} bytes, at most {MAX_CSV_BYTES})")
        fh = open(path, encoding="utf-8-sig", newline="")  # noqa: SIM115 - closed below
    except OSError as exc:
        raise ConfigError(f"{source}: cannot read: {exc.strerror or exc}") from exc
    with fh:
        reader = csv.reader(fh)
        header: list[str] | None = None
        rows = 0
        while True:
            try:
                row = next(reader)
            except StopIteration:
                break
            except UnicodeDecodeError as exc:
                hint = " (UTF-16?)" if exc.object[:2] in (b"\xff\xfe", b"\xfe\xff") else ""
                raise ConfigError(
                    f"{source}: line {reader.line_num + 1}: not UTF-8 text{hint} "
                    f"({exc.reason}); save the file as UTF-8"
                ) from None
            except csv.Error as exc:
                raise ConfigError(
                    f"{source}: line {reader.line_num}: not a valid CSV row ({str(exc)[:80]})"
                ) from None
            line = reader.line_num
            if not row or all(not cell.strip() for cell in row):
                continue
            long = [cell for cell in row if len(cell) > MAX_CELL_CHARS]
            if long:
                raise ConfigError(
                    f"{source}: line {line}: a cell of {len(long[0])} characters (at most "
                    f"{MAX_CELL_CHARS}): {_short(long[0])}"
                )
            if header is None:
                header = [cell.strip() for cell in row]
                unknown = [c for c in header if c not in columns]
                if unknown:
                    raise ConfigError(
                        f"{source}: line {line}: unknown column {_short(unknown[0])} "
                        f"(expected {', '.join(columns)})"
                    )
                missing = [c for c in columns if c not in header]
                if missing:
                    raise ConfigError(f"{source}: line {line}: missing column {missing[0]!r}")
                dup = [c for c in header if header.count(c) > 1]
                if dup:
                    raise ConfigError(f"{source}: line {line}: duplicate column {dup[0]!r}")
                continue
            if len(row) != len(header):
                raise ConfigError(
                    f"{source}: line {line}: expected {len(header)} cells, got {len(row)}"
                )
            rows += 1
            if rows > MAX_CSV_ROWS:
                raise ConfigError(f"{source}: more than {MAX_CSV_ROWS} data rows")
            yield line, {name: cell.strip() for name, cell in zip(header, row, strict=True)}
        if header is None:
            raise ConfigError(f"{source}: empty file (expected a header {', '.join(columns)})")


def csv_rows(
    path: str | os.PathLike[str], columns: Sequence[str]
) -> Iterator[tuple[int, dict[str, str]]]:
    """The strict CSV reader of every pixelpath CSV input (see :func:`_rows`), for other formats."""
    return _rows(path, columns)


def csv_number(source: str, line: int, column: str, text: str) -> float:
    """A strict decimal cell (see :func:`_cell`): errors name the file, line and column."""
    return _cell(source, line, column, text)


def _cell(source: str, line: int, column: str, text: str) -> float:
    """A plain decimal number (``-1.5``, ``2e-3``; not ``+7``, ``1_0``, ``１２``, ``nan``, ``inf``)
    with ``|value| <= 1e12``."""
    if text == "":
        raise ConfigError(f"{source}: line {line}, column {column}: empty cell")
    if not _NUMBER.fullmatch(text):
        raise ConfigError(
            f"{source}: line {line}, column {column}: not a plain decimal number: {_short(text)}"
        )
    value = float(text)
    if not abs(value) <= MAX_ABS_VALUE:
        raise ConfigError(
            f"{source}: line {line}, column {column}: out of range (|value| <= "
            f"{MAX_ABS_VALUE:g}), got {_short(text)}"
        )
    return value


def read_motion_track(path: str | os.PathLike[str]) -> MotionTrack:
    """Read a motion track CSV with columns ``t_s, u_px, v_px, speed_mps, turn_radps``.

    Empty ``u_px`` and ``v_px`` (both) mark a row without a detection. Every other cell must be a
    finite number and ``t_s`` must increase strictly.

    Returns
    -------
    MotionTrack

    Raises
    ------
    ConfigError
        Naming the line and column.
    """
    source = Path(path).name
    t: list[float] = []
    pos: list[tuple[float, float]] = []
    v: list[float] = []
    w: list[float] = []
    for line, row in _rows(path, MOTION_COLUMNS):
        time = _cell(source, line, "t_s", row["t_s"])
        if t and time <= t[-1]:
            raise ConfigError(
                f"{source}: line {line}, column t_s: time must increase, got {time:g} after "
                f"{t[-1]:g}"
            )
        if row["u_px"] == "" and row["v_px"] == "":
            pos.append((math.nan, math.nan))
        elif row["u_px"] == "" or row["v_px"] == "":
            empty = "u_px" if row["u_px"] == "" else "v_px"
            raise ConfigError(
                f"{source}: line {line}, column {empty}: empty cell (leave both u_px and v_px "
                "empty for a missing detection)"
            )
        else:
            pos.append(
                (_cell(source, line, "u_px", row["u_px"]), _cell(source, line, "v_px", row["v_px"]))
            )
        t.append(time)
        v.append(_cell(source, line, "speed_mps", row["speed_mps"]))
        w.append(_cell(source, line, "turn_radps", row["turn_radps"]))
    if not t:
        raise ConfigError(f"{source}: no data rows")
    return MotionTrack(
        t_s=np.array(t),
        position_px=np.array(pos, dtype=np.float64).reshape(-1, 2),
        speed_mps=np.array(v),
        turn_radps=np.array(w),
    )


def _fmt(value: float) -> str:
    return "" if math.isnan(value) else repr(float(value))


def write_motion_track(path: str | os.PathLike[str], track: MotionTrack) -> None:
    """Write a motion track CSV (atomic; missing detections as empty ``u_px, v_px``)."""
    lines = [",".join(MOTION_COLUMNS)]
    for k in range(len(track)):
        u, v = track.position_px[k]
        lines.append(
            ",".join(
                [
                    repr(float(track.t_s[k])),
                    _fmt(u),
                    _fmt(v),
                    repr(float(track.speed_mps[k])),
                    repr(float(track.turn_radps[k])),
                ]
            )
        )
    atomic_write_text(path, "\n".join(lines) + "\n")


def read_point_pairs(path: str | os.PathLike[str]) -> tuple[FloatArray, FloatArray]:
    """Read image/ground point pairs from a CSV with columns ``u_px, v_px, x_m, y_m``.

    Returns
    -------
    image_px : ndarray, shape (N, 2)
    ground_m : ndarray, shape (N, 2)

    Raises
    ------
    ConfigError
        Naming the line and column of an empty, non-numeric or non-finite cell.
    """
    source = Path(path).name
    image: list[tuple[float, float]] = []
    ground: list[tuple[float, float]] = []
    for line, row in _rows(path, POINT_COLUMNS):
        u, v, x, y = (_cell(source, line, c, row[c]) for c in POINT_COLUMNS)
        image.append((u, v))
        ground.append((x, y))
    if not image:
        raise ConfigError(f"{source}: no data rows")
    return np.array(image, dtype=np.float64), np.array(ground, dtype=np.float64)


def write_point_pairs(
    path: str | os.PathLike[str], image_px: ArrayLike, ground_m: ArrayLike
) -> None:
    """Write image/ground point pairs as CSV (atomic)."""
    img = np.asarray(image_px, dtype=np.float64)
    gr = np.asarray(ground_m, dtype=np.float64)
    if img.ndim != 2 or img.shape[1] != 2 or gr.shape != img.shape:
        raise ConfigError(
            f"write_point_pairs: need two (N, 2) arrays, got {img.shape} and {gr.shape}"
        )
    lines = [",".join(POINT_COLUMNS)]
    for (u, v), (x, y) in zip(img, gr, strict=True):
        lines.append(",".join(repr(float(a)) for a in (u, v, x, y)))
    atomic_write_text(path, "\n".join(lines) + "\n")
