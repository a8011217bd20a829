"""Time-parameterised image trajectories: circle, ellipse and figure eight.

Each reference gives the desired image point and its first two time derivatives at any time,
vectorised over ``t_s``. Angles follow the screen: with ``clockwise = False`` the point moves
counter-clockwise *as seen on the screen* (v points down), starting at angle ``phase_deg`` measured
from the +u axis towards the top of the screen.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from pixelpath.errors import ConfigError
from pixelpath.records import FlatReference

__all__ = ["CircleReference", "EllipseReference", "Figure8Reference", "TimedReference"]

FloatArray = NDArray[np.float64]


def _rotation(deg: float) -> FloatArray:
    a = math.radians(deg)
    return np.array([[math.cos(a), -math.sin(a)], [math.sin(a), math.cos(a)]])


@dataclass(frozen=True, slots=True)
class TimedReference:
    """A closed curve ``c(t) = center + R(rotation) shape(theta(t))``, ``theta = theta0 + w t``.

    Subclasses define ``shape`` and its theta-derivatives; this class does the chain rule.
    """

    center_px: tuple[float, float]
    period_s: float
    rotation_deg: float = 0.0
    phase_deg: float = 0.0
    clockwise: bool = False

    def __post_init__(self) -> None:
        if not (math.isfinite(self.period_s) and self.period_s > 0):
            raise ConfigError(f"reference.period_s: must be > 0, got {self.period_s}")

    @property
    def rate_radps(self) -> float:
        return 2.0 * math.pi / self.period_s

    def _shape(self, theta: FloatArray) -> tuple[FloatArray, FloatArray, FloatArray]:
        raise NotImplementedError

    def at(self, t_s: ArrayLike) -> FlatReference:
        """Desired position (px), velocity (px/s) and acceleration (px/s²), shape ``t.shape + (2,)``."""
        t = np.asarray(t_s, dtype=np.float64)
        w = self.rate_radps
        theta = math.radians(self.phase_deg) + w * t
        s, ds, dds = self._shape(theta)
        # screen-counter-clockwise: v is down, so flip the second shape coordinate
        flip = np.array([1.0, 1.0]) if self.clockwise else np.array([1.0, -1.0])
        rot = _rotation(self.rotation_deg) * flip
        center = np.asarray(self.center_px, dtype=np.float64)
        return FlatReference(
            center + s @ rot.T, (ds @ rot.T) * w, (dds @ rot.T) * (w * w)
        )

    def sample(self, n: int = 721) -> FloatArray:
        """``n`` points over one period, ``(n, 2)`` (for drawing and view checks)."""
        return self.at(np.linspace(0.0, self.period_s, n)).position_px


@dataclass(frozen=True, slots=True)
class CircleReference(TimedReference):
    radius_px: float = 150.0

    def __post_init__(self) -> None:
        TimedReference.__post_init__(self)
        if not (math.isfinite(self.radius_px) and self.radius_px > 0):
            raise ConfigError(f"reference.radius_px: must be > 0, got {self.radius_px}")

    def _shape(self, theta: FloatArray) -> tuple[FloatArray, FloatArray, FloatArray]:
        r = self.radius_px
        c, s = np.cos(theta), np.sin(theta)
        return (
            np.stack([r * c, r * s], -1),
            np.stack([-r * s, r * c], -1),
            np.stack([-r * c, -r * s], -1),
        )


@dataclass(frozen=True, slots=True)
class EllipseReference(TimedReference):
    semi_axes_px: tuple[float, float] = (200.0, 120.0)

    def __post_init__(self) -> None:
        TimedReference.__post_init__(self)
        a, b = self.semi_axes_px
        if not (a > 0 and b > 0):
            raise ConfigError(f"reference.semi_axes_px: must both be > 0, got {[a, b]}")

    def _shape(self, theta: FloatArray) -> tuple[FloatArray, FloatArray, FloatArray]:
        a, b = self.semi_axes_px
        c, s = np.cos(theta), np.sin(theta)
        return (
            np.stack([a * c, b * s], -1),
            np.stack([-a * s, b * c], -1),
            np.stack([-a * c, -b * s], -1),
        )


@dataclass(frozen=True, slots=True)
class Figure8Reference(TimedReference):
    """Lemniscate of Gerono: ``(w/2 sin theta, h/2 sin 2 theta)``; never stops (speed > 0)."""

    size_px: tuple[float, float] = (400.0, 200.0)

    def __post_init__(self) -> None:
        TimedReference.__post_init__(self)
        w, h = self.size_px
        if not (w > 0 and h > 0):
            raise ConfigError(f"reference.size_px: must both be > 0, got {[w, h]}")

    def _shape(self, theta: FloatArray) -> tuple[FloatArray, FloatArray, FloatArray]:
        a, b = self.size_px[0] / 2.0, self.size_px[1] / 2.0
        s, c = np.sin(theta), np.cos(theta)
        s2, c2 = np.sin(2 * theta), np.cos(2 * theta)
        return (
            np.stack([a * s, b * s2], -1),
            np.stack([a * c, 2 * b * c2], -1),
            np.stack([-a * s, -4 * b * s2], -1),
        )
