"""Pydantic's ``ValidationError`` as one ``ConfigError`` line that names the field."""

from __future__ import annotations

from typing import Any

from pydantic import ValidationError

from pixelpath.errors import ConfigError

__all__ = ["config_error", "describe", "short"]

_KINDS = {"circle", "ellipse", "figure8", "waypoints"}


def _field_name(loc: tuple[Any, ...]) -> str:
    parts: list[str] = []
    for i, item in enumerate(loc):
        if i >= 1 and loc[i - 1] == "reference" and isinstance(item, str) and item in _KINDS:
            continue  # the discriminated union's tag
        if isinstance(item, int):
            parts[-1:] = [f"{parts[-1]}[{item}]"] if parts else [f"[{item}]"]
        else:
            parts.append(str(item))
    return ".".join(parts) if parts else "scenario"


#: Longest echo of a bad value in an error line [characters].
MAX_ECHO = 60


def _short(value: Any) -> str:
    """``repr(value)``, cut to :data:`MAX_ECHO` characters (a 100,000-character string stays one
    short line)."""
    text = repr(value)
    if len(text) <= MAX_ECHO:
        return text
    return f"{text[: MAX_ECHO - 15]}... ({len(text)} chars)"


def _describe(err: Any) -> str:
    kind = err["type"]
    ctx = err.get("ctx", {})
    got = err.get("input")
    bounds = {
        "greater_than": ">",
        "greater_than_equal": ">=",
        "less_than": "<",
        "less_than_equal": "<=",
    }
    if kind in bounds:
        (limit,) = ctx.values()
        return f"must be {bounds[kind]} {limit:g}, got {_short(got)}"
    if kind == "finite_number":
        return f"must be a finite number, got {_short(got)}"
    if kind == "extra_forbidden":
        return "unknown key"
    if kind == "missing":
        return "required, but missing"
    if kind == "union_tag_invalid":
        return f"must be one of {ctx.get('expected_tags')}, got {_short(ctx.get('tag'))}"
    if kind == "union_tag_not_found":
        return "missing 'kind' (one of circle, ellipse, figure8, waypoints)"
    if kind in {"float_type", "float_parsing", "int_type", "int_parsing", "int_from_float"}:
        what = "an integer" if kind.startswith("int") else "a number"
        return f"must be {what}, got {_short(got)}"
    if kind in {"bool_type", "bool_parsing"}:
        return f"must be true or false, got {_short(got)}"
    if kind in {"string_type"}:
        return f"must be a string, got {_short(got)}"
    if kind == "literal_error":
        return f"must be one of {ctx.get('expected')}, got {_short(got)}"
    if kind in {"tuple_type", "list_type"}:
        return f"must be a list, got {_short(got)}"
    if kind == "too_short":
        return f"must have at least {ctx.get('min_length')} items, got {_short(got)}"
    if kind == "too_long":
        return f"must have at most {ctx.get('max_length')} items, got {_short(got)}"
    if kind in {"model_type", "dict_type", "model_attributes_type"}:
        return f"must be a table, got {_short(got)}"
    msg = str(err["msg"]).removeprefix("Value error, ")
    return msg if len(msg) <= 4 * MAX_ECHO else f"{msg[: 4 * MAX_ECHO]}..."


def _config_error(exc: ValidationError, source: str) -> ConfigError:
    errors = exc.errors()
    first = errors[0]
    more = f" (and {len(errors) - 1} more)" if len(errors) > 1 else ""
    loc = tuple(first["loc"])
    if not loc:  # a check of the whole scenario: its message names the fields itself
        return ConfigError(f"{source}: {_describe(first)}{more}")
    return ConfigError(f"{source}: {_field_name(loc)}: {_describe(first)}{more}")


# The same helpers for the other config files that follow the scenario's rules (the live config,
# the console's waypoint checks): one wording of every error.
short = _short
describe = _describe
config_error = _config_error
