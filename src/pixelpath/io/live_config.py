"""Reading the live config file (``pixelpath run``/``lab``/``calibrate drive``) and what it names.

The schema is :mod:`pixelpath.live.config`; this module does the file I/O: the TOML text, the
calibration.json of ``[calibration] path`` and the lens of ``[camera] lens_path``, with relative
paths resolved against the config file's folder.
"""

from __future__ import annotations

import os
import tomllib
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from pixelpath.calibration.result import Calibration
from pixelpath.errors import ConfigError
from pixelpath.geometry.image_model import ImageModel
from pixelpath.live.config import LiveConfig, lab_image_model, parse_live_config

__all__ = ["LiveSetup", "load_live_config", "read_live_config"]

#: Largest live config file accepted [bytes].
MAX_CONFIG_BYTES = 4_000_000


@dataclass(frozen=True, slots=True)
class LiveSetup:
    """A validated live config with the files it names read.

    Attributes
    ----------
    config : LiveConfig
    source : str
        The file's name (how errors name it).
    base_dir : Path
        The config file's folder (relative paths in it are relative to this).
    image_model : ImageModel
        From calibration.json, or the lab camera's exact model (``calibration.source = "lab"``).
    calibration : Calibration or None
        The calibration file's content (None with ``source = "lab"``).
    lens : LensModel or None
        ``[camera] lens_path``'s lens.
    """

    config: LiveConfig
    source: str
    base_dir: Path
    image_model: ImageModel
    calibration: Calibration | None
    lens: Any

    def resolve(self, path: str) -> Path:
        """A path of the config, relative to its folder (absolute paths unchanged)."""
        p = Path(path).expanduser()
        return p if p.is_absolute() else self.base_dir / p


def read_live_config(path: str | os.PathLike[str]) -> LiveConfig:
    """Read and validate the TOML file only (no calibration); raises :class:`ConfigError`."""
    config, _ = _read(Path(path))
    return config


def _read(p: Path) -> tuple[LiveConfig, str]:
    source = p.name
    try:
        if p.exists() and not p.is_dir() and not p.is_file():
            raise ConfigError(f"{p}: not a regular file (a device, FIFO or socket)")
        with p.open("rb") as fh:
            raw = fh.read(MAX_CONFIG_BYTES + 1)
    except FileNotFoundError:
        raise ConfigError(f"{p}: no such config file") from None
    except IsADirectoryError:
        raise ConfigError(f"{p}: is a directory, not a config file") from None
    except OSError as exc:
        raise ConfigError(f"{p}: cannot read: {exc.strerror or exc}") from None
    if len(raw) > MAX_CONFIG_BYTES:
        raise ConfigError(f"{p}: too large for a config file (more than {MAX_CONFIG_BYTES} bytes)")
    try:
        data = tomllib.loads(raw.decode("utf-8"))
    except UnicodeDecodeError as exc:
        raise ConfigError(f"{p}: not UTF-8 text (byte {exc.start}: {exc.reason})") from None
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"{source}: invalid TOML: {str(exc)[:200]}") from None
    except RecursionError:
        raise ConfigError(f"{source}: invalid TOML: nested too deeply") from None
    return parse_live_config(data, source), source


def load_live_config(path: str | os.PathLike[str]) -> LiveSetup:
    """Read the config file, its calibration and its lens; raises :class:`ConfigError` (one line)."""
    from pixelpath.io.calibration_json import read_calibration, read_lens

    p = Path(path)
    config, source = _read(p)
    base = p.parent
    calibration: Calibration | None = None
    if config.calibration.source == "file":
        assert config.calibration.path is not None  # the schema requires it
        cal_path = _rel(base, config.calibration.path)
        try:
            calibration = read_calibration(cal_path)
        except ConfigError as exc:
            raise ConfigError(f"{source}: calibration.path: {exc}") from None
        model = calibration.model
    else:
        try:
            model = lab_image_model(config)
        except ConfigError as exc:
            raise ConfigError(f"{source}: {exc}") from None
    lens = None
    if config.camera.lens_path is not None:
        try:
            lens = read_lens(_rel(base, config.camera.lens_path))
        except ConfigError as exc:
            raise ConfigError(f"{source}: camera.lens_path: {exc}") from None
        if lens is None:
            raise ConfigError(f"{source}: camera.lens_path: the file has no lens")
    return LiveSetup(config, source, base, model, calibration, lens)


def _rel(base: Path, path: str) -> Path:
    q = Path(path).expanduser()
    return q if q.is_absolute() else base / q
