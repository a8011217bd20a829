"""Time-parameterised image trajectories: circle, ellipse and figure eight.

Each reference gives the desired image point and its first two time derivatives at any time,
vectorised over ``t_s``. Angles follow the screen: with ``clockwise = False`` the point moves
counter-clockwise *as seen on the screen* (v points down), starting at angle ``phase_deg`` measured
from the +u axis towards the top of the screen.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from pixelpath._types import FloatArray
from pixelpath.errors import ConfigError
from pixelpath.records import FlatReference

__all__ = ["CircleReference", "CurveSet", "EllipseReference", "Figure8Reference", "TimedReference"]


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

    def _shape(self, theta: Any, trig: Any) -> tuple[Any, Any, Any, Any, Any, Any]:
        """(s0, s1, s0', s1', s0'', s1'') of the unrotated shape at angle theta (floats or arrays)."""
        raise NotImplementedError

    def at(self, t_s: ArrayLike) -> FlatReference:
        """Desired position (px), velocity (px/s) and acceleration (px/s²), shape ``t.shape + (2,)``."""
        w = 2.0 * math.pi / self.period_s
        scalar = isinstance(t_s, float | int)
        if scalar:
            theta: Any = math.radians(self.phase_deg) + w * float(t_s)  # type: ignore[arg-type]
        else:
            theta = math.radians(self.phase_deg) + w * np.asarray(t_s, dtype=np.float64)
        s0, s1, d0, d1, a0, a1 = self._shape(theta, math if scalar else np)
        # screen-counter-clockwise: v is down, so the second shape coordinate is flipped and the
        # rotation by rotation_deg on the screen is a rotation by -rotation_deg in (u, v)
        a = -math.radians(self.rotation_deg)
        ca, sa = math.cos(a), math.sin(a)
        f = 1.0 if self.clockwise else -1.0
        r00, r01, r10, r11 = ca, -sa * f, sa, ca * f
        cu, cv = self.center_px
        w2 = w * w
        pu, pv = cu + r00 * s0 + r01 * s1, cv + r10 * s0 + r11 * s1
        vu, vv = (r00 * d0 + r01 * d1) * w, (r10 * d0 + r11 * d1) * w
        au, av = (r00 * a0 + r01 * a1) * w2, (r10 * a0 + r11 * a1) * w2
        if scalar:
            return FlatReference(np.array([pu, pv]), np.array([vu, vv]), np.array([au, av]))
        return FlatReference(np.stack([pu, pv], -1), np.stack([vu, vv], -1), np.stack([au, av], -1))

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

    def _shape(self, theta: Any, trig: Any) -> tuple[Any, Any, Any, Any, Any, Any]:
        r = self.radius_px
        c, s = trig.cos(theta), trig.sin(theta)
        return r * c, r * s, -r * s, r * c, -r * c, -r * s


@dataclass(frozen=True, slots=True)
class EllipseReference(TimedReference):
    semi_axes_px: tuple[float, float] = (200.0, 120.0)

    def __post_init__(self) -> None:
        TimedReference.__post_init__(self)
        a, b = self.semi_axes_px
        if not (a > 0 and b > 0):
            raise ConfigError(f"reference.semi_axes_px: must both be > 0, got {[a, b]}")

    def _shape(self, theta: Any, trig: Any) -> tuple[Any, Any, Any, Any, Any, Any]:
        a, b = self.semi_axes_px
        c, s = trig.cos(theta), trig.sin(theta)
        return a * c, b * s, -a * s, b * c, -a * c, -b * s


@dataclass(frozen=True, slots=True)
class Figure8Reference(TimedReference):
    """Lemniscate of Gerono: ``(w/2 sin theta, h/2 sin 2 theta)``; never stops (speed > 0)."""

    size_px: tuple[float, float] = (400.0, 200.0)

    def __post_init__(self) -> None:
        TimedReference.__post_init__(self)
        w, h = self.size_px
        if not (w > 0 and h > 0):
            raise ConfigError(f"reference.size_px: must both be > 0, got {[w, h]}")

    def _shape(self, theta: Any, trig: Any) -> tuple[Any, Any, Any, Any, Any, Any]:
        a, b = self.size_px[0] / 2.0, self.size_px[1] / 2.0
        s, c = trig.sin(theta), trig.cos(theta)
        s2, c2 = trig.sin(2 * theta), trig.cos(2 * theta)
        return a * s, b * s2, a * c, 2 * b * c2, -a * s, -4 * b * s2


class CurveSet:
    """Many timed curves evaluated at once (one per robot), for the loop's batched step.

    Each curve keeps its own kind, centre, period, rotation, phase and direction; :meth:`at`
    evaluates every curve at its own time with the same chain rule as
    :meth:`TimedReference.at`, vectorised over the curves (equal to the one-curve form to rounding,
    ~1e-12 px).

    Parameters
    ----------
    curves : sequence of TimedReference
    """

    def __init__(self, curves: list[TimedReference]) -> None:
        if not curves:
            raise ConfigError("curves: need at least one curve")
        self.curves = list(curves)
        n = len(self.curves)
        self.omega_radps = np.array([2.0 * math.pi / c.period_s for c in curves])
        self.phase_rad = np.array([math.radians(c.phase_deg) for c in curves])
        a = np.array([-math.radians(c.rotation_deg) for c in curves])
        f = np.array([1.0 if c.clockwise else -1.0 for c in curves])
        ca, sa = np.cos(a), np.sin(a)
        self._rot = (ca, -sa * f, sa, ca * f)
        self.center_px = np.array([c.center_px for c in curves], dtype=np.float64).reshape(n, 2)
        # one group per curve class: the indices and a namespace of parameter arrays for _shape
        groups: dict[type[TimedReference], list[int]] = {}
        for i, c in enumerate(curves):
            groups.setdefault(type(c), []).append(i)
        self._groups: list[tuple[type[TimedReference], NDArray[np.intp], Any]] = []
        for cls, index in groups.items():
            members = [curves[i] for i in index]
            params: dict[str, Any] = {}
            for name in ("radius_px", "semi_axes_px", "size_px"):
                if hasattr(members[0], name):
                    params[name] = np.array([getattr(m, name) for m in members], dtype=np.float64).T
            self._groups.append((cls, np.array(index, dtype=np.intp), _Params(**params)))

    def __len__(self) -> int:
        return len(self.curves)

    def at(self, t_s: ArrayLike) -> FlatReference:
        """Position, velocity and acceleration of curve ``i`` at ``t_s[i]``, each ``(n, 2)``."""
        t = np.asarray(t_s, dtype=np.float64)
        w = self.omega_radps
        theta = self.phase_rad + w * t
        n = len(self.curves)
        if len(self._groups) == 1:  # one kind of curve: its shape is every curve's, in order
            cls, _, params = self._groups[0]
            s0, s1, d0, d1, a0, a1 = cls._shape(params, theta, np)
        else:
            s0, s1, d0, d1, a0, a1 = (np.empty(n) for _ in range(6))
            for cls, index, params in self._groups:
                out = cls._shape(params, theta[index], np)
                for dst, src in zip((s0, s1, d0, d1, a0, a1), out, strict=True):
                    dst[index] = src
        r00, r01, r10, r11 = self._rot
        cu, cv = self.center_px[:, 0], self.center_px[:, 1]
        w2 = w * w
        pos, vel, acc = np.empty((n, 2)), np.empty((n, 2)), np.empty((n, 2))
        pos[:, 0] = cu + r00 * s0 + r01 * s1
        pos[:, 1] = cv + r10 * s0 + r11 * s1
        vel[:, 0] = (r00 * d0 + r01 * d1) * w
        vel[:, 1] = (r10 * d0 + r11 * d1) * w
        acc[:, 0] = (r00 * a0 + r01 * a1) * w2
        acc[:, 1] = (r10 * a0 + r11 * a1) * w2
        return FlatReference(pos, vel, acc)


class _Params:
    """Parameter arrays standing in for a curve's fields in its ``_shape``."""

    def __init__(self, **params: Any) -> None:
        self.__dict__.update(params)
