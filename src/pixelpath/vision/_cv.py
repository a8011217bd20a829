"""The one place that imports OpenCV, lazily, so ``import pixelpath.vision`` works without it.

OpenCV ships without type information; modules call :func:`require_cv2` inside the functions that
need it and keep what they get back (``Any``) confined to a few lines, converting OpenCV's arrays
(``(N, 1, 2)`` float32 and the like) to pixelpath's ``(..., 2)`` float64 right there.
"""

from __future__ import annotations

import importlib
from typing import Any

from pixelpath.errors import ConfigError

__all__ = ["MissingDependencyError", "aruco_dictionary", "require_cv2"]

INSTALL_HINT = 'OpenCV is required for this: pip install "pixelpath[vision]"'


class MissingDependencyError(ConfigError, ImportError):
    """An optional dependency (OpenCV) is not installed.

    It is a :class:`~pixelpath.errors.ConfigError` (the CLI reports it in one line and exits 2) and
    an :class:`ImportError` (code that already handles missing imports keeps working).
    """


def require_cv2() -> Any:
    """Import and return the ``cv2`` module.

    Raises
    ------
    MissingDependencyError
        When OpenCV is not installed; the message says how to install it.
    """
    try:
        return importlib.import_module("cv2")
    except ImportError as exc:
        raise MissingDependencyError(INSTALL_HINT) from exc


def aruco_dictionary(name: str) -> Any:
    """The predefined ArUco dictionary called ``name`` (e.g. ``"DICT_4X4_50"``).

    Raises
    ------
    ConfigError
        When ``name`` is not one of OpenCV's predefined dictionaries; the message lists them.
    """
    cv2 = require_cv2()
    names = sorted(n for n in dir(cv2.aruco) if n.startswith("DICT_"))
    if not isinstance(name, str) or name not in names:
        raise ConfigError(f"dictionary must be one of {', '.join(names)}; got {name!r}")
    return cv2.aruco.getPredefinedDictionary(getattr(cv2.aruco, name))
