"""calibration.json: writing and strict reading of a :class:`~pixelpath.calibration.Calibration`.

``calibration.json`` (format_version 1; documented in docs/calibration.md)::

    {
      "format_version": 1,
      "method": "motion" | "points",
      "image_to_ground": [[...], [...], [...]],          # 3x3, pixels -> metres
      "limited_parameters": {"l11": ..., "l12": ..., "l22": ..., "p1": ..., "p2": ...},
      "normalization": {"center_px": [u, v], "scale_px": s},
      "covariance": [[...] x 5],                          # 5x5, of (l11, l12, l22, p1, p2)
      "residual_rms": ...,                                # metres
      "speed_map_error": {"work_area": ..., "full_image": ...},
      "mirror_source": "turns" | "convention" | "points",
      "data": {"samples": n, "valid_samples": n, "duration_s": t | null},
      "image_size_px": [width, height],
      "created_by": "pixelpath 0.1.0"
    }

**format_version 2** is the same document with a ``lens`` object (the camera's intrinsics and
distortion from ``pixelpath calibrate lens``; :func:`pixelpath.vision.lens.lens_to_dict`), or a
document with only ``format_version``, ``lens`` and ``created_by`` when the lens was calibrated
before the ground. Files without a lens are still written as version 1, and version 1 files are
still read. :func:`read_lens` returns the lens (None for a file without one); :func:`write_lens`
adds or replaces the lens of an existing file, keeping the rest.

Writing is atomic (a temporary file in the same directory, then ``os.replace``). Reading is strict:
unknown or missing keys, wrong shapes or types, NaN/infinity, a wrong ``format_version`` or
``image_to_ground`` inconsistent with the limited parameters raise :class:`ConfigError` naming the
field, e.g. ``calibration.json: limited_parameters.l22: must be a nonzero number, got 0``.
"""

from __future__ import annotations

import json
import math
import os
import re
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from pixelpath import __version__
from pixelpath._types import FloatArray
from pixelpath.calibration.result import Calibration, SpeedMapError
from pixelpath.errors import ConfigError, PixelpathError
from pixelpath.geometry.image_model import ImageModel, canonicalize
from pixelpath.io.atomic import atomic_write_text

__all__ = [
    "FORMAT_VERSION",
    "LENS_FORMAT_VERSION",
    "calibration_from_dict",
    "calibration_to_dict",
    "read_calibration",
    "read_lens",
    "write_calibration",
    "write_lens",
]


FORMAT_VERSION = 1
LENS_FORMAT_VERSION = 2
_THETA_NAMES = ("l11", "l12", "l22", "p1", "p2")
_TOP_KEYS = (
    "format_version",
    "method",
    "image_to_ground",
    "limited_parameters",
    "normalization",
    "covariance",
    "residual_rms",
    "speed_map_error",
    "mirror_source",
    "data",
    "image_size_px",
    "created_by",
)


def calibration_to_dict(calibration: Calibration) -> dict[str, Any]:
    """The JSON document of a calibration (plain Python types)."""
    theta = calibration.theta
    return {
        "format_version": FORMAT_VERSION,
        "method": calibration.method,
        "image_to_ground": calibration.image_to_ground.tolist(),
        "limited_parameters": {k: float(v) for k, v in zip(_THETA_NAMES, theta, strict=True)},
        "normalization": {
            "center_px": [float(v) for v in calibration.center_px],
            "scale_px": float(calibration.scale_px),
        },
        "covariance": calibration.covariance.tolist(),
        "residual_rms": float(calibration.residual_rms),
        "speed_map_error": {
            "work_area": float(calibration.speed_map_error.work_area),
            "full_image": float(calibration.speed_map_error.full_image),
        },
        "mirror_source": calibration.mirror_source,
        "data": {
            "samples": int(calibration.samples),
            "valid_samples": int(calibration.valid_samples),
            "duration_s": None if calibration.duration_s is None else float(calibration.duration_s),
        },
        "image_size_px": [int(calibration.image_size_px[0]), int(calibration.image_size_px[1])],
        "created_by": f"pixelpath {__version__}",
    }


def write_calibration(
    path: str | os.PathLike[str], calibration: Calibration, *, lens: Any = None
) -> None:
    """Write calibration.json atomically (temporary file in the same directory + ``os.replace``).

    With ``lens`` (a :class:`~pixelpath.vision.lens.LensModel`) the file is format_version 2.
    """
    doc = calibration_to_dict(calibration)
    if lens is not None:
        from pixelpath.vision.lens import lens_to_dict

        doc["format_version"] = LENS_FORMAT_VERSION
        doc["lens"] = lens_to_dict(lens)
    _write_doc(path, doc)


def _write_doc(path: str | os.PathLike[str], doc: Mapping[str, Any]) -> None:
    text = json.dumps(doc, indent=2, allow_nan=False)
    # one line per innermost list of numbers (matrix rows, vectors)
    text = re.sub(
        r"\[\s+([-+0-9.eE,\s]+?)\s+\]",
        lambda m: "[" + ", ".join(x.strip() for x in m.group(1).split(",")) + "]",
        text,
    )
    atomic_write_text(path, text + "\n")


class _Reader:
    """Strict field access with messages ``<file>: <field>: <problem>``."""

    def __init__(self, source: str) -> None:
        self.source = source

    def fail(self, field: str, message: str) -> ConfigError:
        return ConfigError(f"{self.source}: {field}: {message}")

    def obj(self, value: Any, field: str, keys: Sequence[str]) -> Mapping[str, Any]:
        if not isinstance(value, dict):
            raise self.fail(field, f"must be an object, got {_kind(value)}")
        prefix = f"{field}." if field else ""
        unknown = sorted(set(value) - set(keys))
        if unknown:
            raise self.fail(
                f"{prefix}{unknown[0]}", f"unknown key (expected one of {', '.join(keys)})"
            )
        for key in keys:
            if key not in value:
                raise self.fail(f"{prefix}{key}", "missing")
        return value

    def number(self, value: Any, field: str) -> float:
        if isinstance(value, bool) or not isinstance(value, int | float):
            raise self.fail(field, f"must be a number, got {_kind(value)}")
        if not math.isfinite(value):
            raise self.fail(field, f"must be a finite number, got {value}")
        return float(value)

    def integer(self, value: Any, field: str, minimum: int = 0) -> int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise self.fail(field, f"must be an integer, got {_kind(value)}")
        if value < minimum:
            raise self.fail(field, f"must be >= {minimum}, got {value}")
        return int(value)

    def matrix(self, value: Any, field: str, shape: tuple[int, int]) -> FloatArray:
        rows, cols = shape
        if not isinstance(value, list) or len(value) != rows:
            got = f"{len(value)} rows" if isinstance(value, list) else _kind(value)
            raise self.fail(field, f"must be a {rows}x{cols} array, got {got}")
        out = np.empty(shape)
        for i, row in enumerate(value):
            if not isinstance(row, list) or len(row) != cols:
                got = f"{len(row)} entries" if isinstance(row, list) else _kind(row)
                raise self.fail(f"{field}[{i}]", f"must be a row of {cols} numbers, got {got}")
            for j, item in enumerate(row):
                out[i, j] = self.number(item, f"{field}[{i}][{j}]")
        return out

    def vector(self, value: Any, field: str, n: int) -> list[Any]:
        if not isinstance(value, list) or len(value) != n:
            got = f"{len(value)} entries" if isinstance(value, list) else _kind(value)
            raise self.fail(field, f"must be a list of {n}, got {got}")
        return value


def _kind(value: Any) -> str:
    if value is None:
        return "null"
    if isinstance(value, bool):
        return f"boolean {str(value).lower()}"
    if isinstance(value, str):
        return f"string {value!r}"
    if isinstance(value, list):
        return "a list"
    if isinstance(value, dict):
        return "an object"
    return repr(value)


def calibration_from_dict(doc: Any, *, source: str = "calibration.json") -> Calibration:
    """Validate a parsed calibration.json document and build the :class:`Calibration`.

    Raises
    ------
    ConfigError
        Naming the field, e.g. ``calibration.json: covariance[2]: must be a row of 5 numbers``.
    """
    rd = _Reader(source)
    if isinstance(doc, Mapping) and doc.get("format_version") == LENS_FORMAT_VERSION:
        if "lens" in doc and "method" not in doc:
            raise ConfigError(
                f"{source}: holds only a lens (from pixelpath calibrate lens), no ground "
                "calibration: run pixelpath calibrate motion or points with --out to this file"
            )
        if "lens" not in doc:
            raise ConfigError(f"{source}: lens: missing (format_version 2 needs the lens object)")
        doc = {k: v for k, v in doc.items() if k != "lens"}
        doc["format_version"] = FORMAT_VERSION
    top = rd.obj(doc, "", _TOP_KEYS)
    version = top["format_version"]
    if isinstance(version, bool) or version != FORMAT_VERSION:
        raise rd.fail(
            "format_version",
            f"must be {FORMAT_VERSION} or {LENS_FORMAT_VERSION}, got {_kind(version)}",
        )
    method = top["method"]
    if method not in ("motion", "points"):
        raise rd.fail("method", f"must be 'motion' or 'points', got {_kind(method)}")
    mirror = top["mirror_source"]
    allowed_mirror = ("points",) if method == "points" else ("turns", "convention")
    if mirror not in allowed_mirror:
        raise rd.fail(
            "mirror_source",
            f"must be {' or '.join(repr(m) for m in allowed_mirror)} for method {method!r}, "
            f"got {_kind(mirror)}",
        )

    lp = rd.obj(top["limited_parameters"], "limited_parameters", _THETA_NAMES)
    theta = np.array([rd.number(lp[k], f"limited_parameters.{k}") for k in _THETA_NAMES])
    if theta[0] <= 0:
        raise rd.fail("limited_parameters.l11", f"must be a positive number, got {lp['l11']}")
    if theta[2] == 0:
        raise rd.fail("limited_parameters.l22", f"must be a nonzero number, got {lp['l22']}")

    norm = rd.obj(top["normalization"], "normalization", ("center_px", "scale_px"))
    center_raw = rd.vector(norm["center_px"], "normalization.center_px", 2)
    center = np.array(
        [rd.number(v, f"normalization.center_px[{i}]") for i, v in enumerate(center_raw)]
    )
    scale = rd.number(norm["scale_px"], "normalization.scale_px")
    if scale <= 0:
        raise rd.fail("normalization.scale_px", f"must be > 0, got {norm['scale_px']}")

    h = rd.matrix(top["image_to_ground"], "image_to_ground", (3, 3))
    peak = float(np.abs(h).max())
    if peak == 0.0 or abs(np.linalg.det(h / peak)) < 1e-12:
        raise rd.fail("image_to_ground", "must be an invertible matrix")
    s = np.array([[scale, 0.0, center[0]], [0.0, scale, center[1]], [0.0, 0.0, 1.0]])
    try:
        theta_h, _, _ = canonicalize(h @ s)
    except PixelpathError as exc:
        raise rd.fail("image_to_ground", str(exc)) from exc
    if not np.allclose(theta_h, theta, rtol=1e-6, atol=1e-9 * float(np.abs(theta).max())):
        raise rd.fail(
            "image_to_ground",
            "does not match limited_parameters (its canonical form is "
            f"{[float(f'{v:.6g}') for v in theta_h]})",
        )

    cov = rd.matrix(top["covariance"], "covariance", (5, 5))
    if not np.allclose(cov, cov.T, rtol=1e-9, atol=1e-12 * max(float(np.abs(cov).max()), 1e-300)):
        raise rd.fail("covariance", "must be symmetric")
    if np.any(np.diag(cov) < 0):
        raise rd.fail("covariance", "diagonal (variances) must be >= 0")

    rms = rd.number(top["residual_rms"], "residual_rms")
    if rms < 0:
        raise rd.fail("residual_rms", f"must be >= 0, got {rms}")
    sme = rd.obj(top["speed_map_error"], "speed_map_error", ("work_area", "full_image"))
    errs = []
    for key in ("work_area", "full_image"):
        e = rd.number(sme[key], f"speed_map_error.{key}")
        if e < 0:
            raise rd.fail(f"speed_map_error.{key}", f"must be >= 0, got {e}")
        errs.append(e)

    data = rd.obj(top["data"], "data", ("samples", "valid_samples", "duration_s"))
    samples = rd.integer(data["samples"], "data.samples")
    valid = rd.integer(data["valid_samples"], "data.valid_samples")
    if valid > samples:
        raise rd.fail("data.valid_samples", f"must be <= data.samples ({samples}), got {valid}")
    duration: float | None
    if data["duration_s"] is None:
        if method == "motion":
            raise rd.fail("data.duration_s", "must be a number for method 'motion', got null")
        duration = None
    else:
        duration = rd.number(data["duration_s"], "data.duration_s")
        if duration < 0:
            raise rd.fail("data.duration_s", f"must be >= 0, got {duration}")

    size_raw = rd.vector(top["image_size_px"], "image_size_px", 2)
    size = tuple(rd.integer(v, f"image_size_px[{i}]", minimum=1) for i, v in enumerate(size_raw))
    created = top["created_by"]
    if not isinstance(created, str) or not created:
        raise rd.fail("created_by", f"must be a non-empty string, got {_kind(created)}")

    return Calibration(
        model=ImageModel(theta, center, scale),
        image_to_ground=h,
        covariance=cov,
        residual_rms=rms,
        speed_map_error=SpeedMapError(work_area=errs[0], full_image=errs[1]),
        samples=samples,
        valid_samples=valid,
        duration_s=duration,
        method=method,
        image_size_px=(size[0], size[1]),
        mirror_source=mirror,
    )


def read_calibration(path: str | os.PathLike[str]) -> Calibration:
    """Read and validate calibration.json (see the module docstring for the format).

    Raises
    ------
    ConfigError
        Unreadable file, invalid JSON, or any invalid field (the message names it).
    """
    source, doc = _read_doc(path)
    return calibration_from_dict(doc, source=source)


def read_lens(path: str | os.PathLike[str]) -> Any:
    """The :class:`~pixelpath.vision.lens.LensModel` of calibration.json, or None if it has none.

    Raises
    ------
    ConfigError
        Unreadable file, invalid JSON, an invalid ``lens`` (the message names the field), or a
        version-2 document whose ground part is invalid.
    """
    from pixelpath.vision.lens import lens_from_dict

    source, doc = _read_doc(path)
    version = doc.get("format_version") if isinstance(doc, Mapping) else None
    if isinstance(version, bool) or version not in (FORMAT_VERSION, LENS_FORMAT_VERSION):
        raise ConfigError(
            f"{source}: format_version: must be {FORMAT_VERSION} or {LENS_FORMAT_VERSION}, "
            f"got {_kind(version)}"
        )
    if version != LENS_FORMAT_VERSION:
        calibration_from_dict(doc, source=source)  # a valid version-1 file has no lens
        return None
    if "lens" not in doc:
        raise ConfigError(f"{source}: lens: missing (format_version 2 needs it)")
    if "method" in doc:
        calibration_from_dict(doc, source=source)
    else:
        extra = sorted(set(doc) - {"format_version", "lens", "created_by"})
        if extra:
            raise ConfigError(f"{source}: unknown key(s) {', '.join(extra)} in a lens-only file")
    return lens_from_dict(doc["lens"], source=source)


def write_lens(path: str | os.PathLike[str], lens: Any) -> None:
    """Add (or replace) the lens of calibration.json at ``path``, keeping its ground calibration.

    A missing file becomes a lens-only document (format_version 2). An existing file must be a
    valid calibration.json (it is read strictly first).
    """
    from pixelpath.vision.lens import lens_to_dict

    if Path(path).exists():
        source, doc = _read_doc(path)
        if isinstance(doc, Mapping) and "method" in doc:
            cal = calibration_from_dict(doc, source=source)
            write_calibration(path, cal, lens=lens)
            return
        read_lens(path)  # a lens-only file: check it, then replace it
    _write_doc(
        path,
        {
            "format_version": LENS_FORMAT_VERSION,
            "lens": lens_to_dict(lens),
            "created_by": f"pixelpath {__version__}",
        },
    )


def _read_doc(path: str | os.PathLike[str]) -> tuple[str, Any]:
    source = Path(path).name
    try:
        text = Path(path).read_text(encoding="utf-8")
    except OSError as exc:
        raise ConfigError(f"{source}: cannot read: {exc.strerror or exc}") from exc
    try:
        # NaN / Infinity are parsed so that the field check can name the field
        doc = json.loads(text, parse_constant=float)
    except ValueError as exc:
        raise ConfigError(f"{source}: not valid JSON: {exc}") from exc
    return source, doc
