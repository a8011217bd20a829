"""Numbers in the recordings' JSON: every float64 exactly, non-finite ones as strings."""

from __future__ import annotations

import math

__all__ = ["jnum", "num"]


def num(x: float) -> float | str:
    """A float for JSON: itself when finite (exact with Python's repr), else a string.

    >>> num(0.1), num(float("nan")), num(-math.inf)
    (0.1, 'NaN', '-Infinity')
    """
    x = float(x)
    if math.isfinite(x):
        return x
    return "NaN" if x != x else ("Infinity" if x > 0 else "-Infinity")


def jnum(x: float | str) -> float:
    """The float of :func:`num` back.

    >>> jnum("NaN") != jnum("NaN"), jnum(2.5)
    (True, 2.5)
    """
    return float(x)  # float("NaN"), float("Infinity") parse
