"""The exceptions pixelpath raises.

Every error a user can cause (a file, a flag, a waypoint list, a calibration, a message) is a subclass of
:class:`PixelpathError` whose message is one line that names what is wrong, with expected versus got.
The CLI prints that line and exits with code 2; anything else is a bug (exit code 1).
"""

from __future__ import annotations

__all__ = [
    "CalibrationError",
    "ConfigError",
    "OutputError",
    "PathError",
    "PixelpathError",
    "TrackingLost",
    "TransportError",
    "VisionError",
]


class PixelpathError(Exception):
    """Base class of every error that pixelpath raises on purpose."""


class ConfigError(PixelpathError, ValueError):
    """A scenario, flag or other user input is invalid; the message names the field."""


class PathError(PixelpathError, ValueError):
    """Waypoints from which no path can be built (too few, NaN, outside the image)."""


class CalibrationError(PixelpathError):
    """Calibration data is insufficient or degenerate; the message says what motion or data to add."""


class TrackingLost(PixelpathError):
    """No measurement of a robot arrived for longer than the allowed time."""


class TransportError(PixelpathError):
    """A link to a robot or a camera failed."""


class VisionError(PixelpathError):
    """A video source cannot be opened or read."""


class OutputError(PixelpathError):
    """An output cannot be written (a folder, a link, no permission, a full disk); nothing partial
    is left behind."""
