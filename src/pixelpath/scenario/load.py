"""Reading scenarios: TOML text or files, and the built-in examples (``pixelpath/scenarios/``)."""

from __future__ import annotations

import tomllib
from importlib import resources
from pathlib import Path
from typing import Any

from pydantic import ValidationError

from pixelpath.errors import ConfigError
from pixelpath.scenario.messages import _config_error
from pixelpath.scenario.resolve import Scenario, _attach_calibration, _resolve
from pixelpath.scenario.schema import ScenarioConfig

__all__ = ["EXAMPLES", "example_text", "load_example", "load_scenario", "parse_scenario"]

from pixelpath.scenarios import EXAMPLES

#: Largest scenario file accepted [characters] (the examples are about 2,000).
MAX_SCENARIO_CHARS = 1_000_000


def parse_scenario(
    data: dict[str, Any], source: str = "scenario", *, base_dir: Path | None = None
) -> Scenario:
    """Validate a parsed TOML document and resolve it; raises :class:`ConfigError`.

    ``base_dir`` is where relative paths in the scenario (``calibration.path``) are found; by default
    the current directory.
    """
    try:
        config = ScenarioConfig.model_validate(data)
    except ValidationError as exc:
        raise _config_error(exc, source) from None
    except RecursionError:
        raise ConfigError(f"{source}: nested too deeply") from None
    return _attach_calibration(_resolve(config, source), base_dir)


def _parse_toml(text: str, source: str) -> dict[str, Any]:
    if len(text) > MAX_SCENARIO_CHARS:
        raise ConfigError(
            f"{source}: too large for a scenario ({len(text)} characters, at most "
            f"{MAX_SCENARIO_CHARS})"
        )
    try:
        return tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"{source}: invalid TOML: {str(exc)[:200]}") from None
    except RecursionError:
        raise ConfigError(f"{source}: invalid TOML: nested too deeply") from None


def load_scenario(path: str | Path) -> Scenario:
    """Read and validate a scenario TOML file."""
    p = Path(path)
    try:
        if p.exists() and not p.is_dir() and not p.is_file():
            raise ConfigError(f"{p}: not a regular file (a device, FIFO or socket)")
        with p.open("rb") as fh:
            raw = fh.read(MAX_SCENARIO_CHARS * 4 + 1)
        text = raw.decode("utf-8")
    except FileNotFoundError:
        raise ConfigError(f"{p}: no such scenario file") from None
    except IsADirectoryError:
        raise ConfigError(f"{p}: is a directory, not a scenario file") from None
    except UnicodeDecodeError as exc:
        raise ConfigError(
            f"{p}: not UTF-8 text (byte {exc.start}: {exc.reason}); save the scenario as UTF-8"
        ) from None
    except OSError as exc:
        raise ConfigError(f"{p}: cannot read: {exc.strerror or exc}") from None
    return parse_scenario(_parse_toml(text, p.name), source=p.name, base_dir=p.parent)


def example_text(name: str) -> str:
    """The TOML text of a built-in example."""
    if name not in EXAMPLES:
        raise ConfigError(f"example: must be one of {', '.join(EXAMPLES)}, got {name!r}")
    return resources.files("pixelpath.scenarios").joinpath(f"{name}.toml").read_text("utf-8")


def load_example(name: str) -> Scenario:
    """A built-in example scenario by name (``circle``, ``ellipse``, ``figure8``, ...)."""
    return parse_scenario(_parse_toml(example_text(name), name), source=f"example {name}")
