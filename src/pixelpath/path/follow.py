"""Path following: the reference point, velocity and acceleration along a waypoint path.

MATH.md §5–6. The desired point is the closest point of the path to the robot's estimated image
position, searched once globally at start-up and afterwards inside a *monotone progress window*
``[s_prev, s_prev + window_forward_px]`` so that the reference never jumps back across a
self-intersection. Its velocity and acceleration follow by the chain rule with a progress rate
``s_dot`` chosen for

* ``timing = "arc_length"`` (default): constant image speed ``V`` along the true arc length,
  ``s_dot = V / |c'|`` and ``s_ddot = dV/dt / |c'| - V^2 (c' . c'') / |c'|^4``;
* ``timing = "parameter"``: the paper's constant parameter rate ``s_dot = kappa`` (``V`` is then
  read as ``kappa`` in px of chord parameter per second), so the image speed varies with ``|c'|``.

Near the goal ``V`` ramps down as ``sqrt(V_end^2 + 2 a l_rem)`` (``l_rem`` the remaining arc length,
``a = decel_px_s2``) to ``end_speed_px_s``, and once ``l_rem`` is within one frame of travel the frame
is marked ``done``: the caller switches to its stopping law (the flat map is singular at zero speed).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Literal

import numpy as np
from numpy.typing import ArrayLike, NDArray

from pixelpath.errors import ConfigError
from pixelpath.path.quadratic import QuadraticPath
from pixelpath.records import FlatReference

__all__ = ["PathFollower", "PathFrame", "Timing"]

FloatArray = NDArray[np.float64]
Timing = Literal["arc_length", "parameter"]


@dataclass(frozen=True, slots=True)
class PathFrame(FlatReference):
    """A :class:`FlatReference` with the path progress that produced it.

    s_px (...): path parameter of the reference point; arc_px (...): arc length to it;
    remaining_px (...): arc length left to the goal; tangent (..., 2): unit tangent there;
    done (...): within one frame of the goal (switch to the stopping law).
    """

    s_px: FloatArray
    arc_px: FloatArray
    remaining_px: FloatArray
    tangent: FloatArray
    done: NDArray[np.bool_]


class PathFollower:
    """Progress along ``path`` for ``n_robots`` robots, and their flat references.

    Parameters
    ----------
    path : QuadraticPath
    speed_px_s : float
        Image speed V along the path (or the parameter rate with ``timing="parameter"``).
    dt_s : float
        Control period, for the "done" test.
    window_forward_px : float
        Forward extent of the progress window [px of parameter] (>= the farthest a robot can move
        along the path in one period, with margin).
    timing : {"arc_length", "parameter"}
    decel_px_s2 : float
        Image deceleration of the stopping ramp before the goal.
    end_speed_px_s : float
        Image speed at the goal, where the stopping law takes over (keep it above the image speed of
        the controller's speed floor).
    """

    def __init__(
        self,
        path: QuadraticPath,
        *,
        speed_px_s: float,
        dt_s: float,
        window_forward_px: float,
        timing: Timing = "arc_length",
        decel_px_s2: float = 20.0,
        end_speed_px_s: float = 10.0,
        n_robots: int = 1,
    ) -> None:
        if not (speed_px_s > 0 and math.isfinite(speed_px_s)):
            raise ConfigError(
                f"reference.speed_px_s: must be a finite number > 0, got {speed_px_s}"
            )
        if not (decel_px_s2 > 0 and math.isfinite(decel_px_s2)):
            raise ConfigError(
                f"reference.decel_px_s2: must be a finite number > 0, got {decel_px_s2}"
            )
        if not (dt_s > 0 and math.isfinite(dt_s)):
            raise ConfigError(f"path follower: dt_s must be a finite number > 0, got {dt_s}")
        if not (window_forward_px > 0 and math.isfinite(window_forward_px)):
            raise ConfigError(
                "path follower: window_forward_px must be a finite number > 0, "
                f"got {window_forward_px}"
            )
        if not n_robots >= 1:
            raise ConfigError(f"path follower: n_robots must be >= 1, got {n_robots}")
        if not 0 < end_speed_px_s <= speed_px_s:
            raise ConfigError(
                f"reference: end speed must be in (0, speed_px_s = {speed_px_s:g}], "
                f"got {end_speed_px_s:g}"
            )
        if timing not in ("arc_length", "parameter"):
            raise ConfigError(f"reference.timing: must be arc_length or parameter, got {timing!r}")
        self.path = path
        self.speed_px_s = float(speed_px_s)
        self.dt_s = float(dt_s)
        self.window_forward_px = float(window_forward_px)
        self.timing: Timing = timing
        self.decel_px_s2 = float(decel_px_s2)
        self.end_speed_px_s = float(end_speed_px_s)
        self.n_robots = int(n_robots)
        self.s_px: FloatArray | None = None

    def reset(self) -> None:
        self.s_px = None

    def speed_profile(self, remaining_px: ArrayLike) -> tuple[FloatArray, FloatArray]:
        """Image speed V and its time derivative dV/dt at the given remaining arc length."""
        rem = np.maximum(np.asarray(remaining_px, dtype=np.float64), 0.0)
        ramp = np.sqrt(self.end_speed_px_s**2 + 2.0 * self.decel_px_s2 * rem)
        braking = ramp < self.speed_px_s
        speed = np.where(braking, ramp, self.speed_px_s)
        return speed, np.where(braking, -self.decel_px_s2, 0.0)

    def frame(self, s_px: ArrayLike) -> PathFrame:
        """The reference at path parameters ``s_px`` (no progress update)."""
        path = self.path
        s = np.asarray(s_px, dtype=np.float64)
        point = path.point(s)
        d1 = path.tangent(s)
        d2 = path.second_derivative(s)
        norm2 = d1[..., 0] ** 2 + d1[..., 1] ** 2
        norm = np.sqrt(norm2)
        arc = path.arc_length(s)
        remaining = path.length_px - arc
        speed, dspeed = self.speed_profile(remaining)
        if self.timing == "arc_length":
            s_dot = speed / norm
            s_ddot = dspeed / norm - speed * speed * (
                d1[..., 0] * d2[..., 0] + d1[..., 1] * d2[..., 1]
            ) / (norm2 * norm2)
        else:
            # kappa, scaled down by the stopping ramp V(l_rem): dV/dt = dV/dl_rem * (-|c'| s_dot)
            # = -decel |c'| (speed_profile's dV/dt = -decel assumes the image speed is V)
            s_dot = speed
            s_ddot = dspeed * norm
        vel = d1 * s_dot[..., None]
        acc = d2 * (s_dot * s_dot)[..., None] + d1 * s_ddot[..., None]
        travel = speed * self.dt_s if self.timing == "arc_length" else speed * norm * self.dt_s
        done = (remaining <= travel) | (s >= path.s_max)
        return PathFrame(point, vel, acc, s, arc, remaining, d1 / norm[..., None], np.asarray(done))

    def at(self, t_s: float, position_px: ArrayLike) -> PathFrame:
        """Advance each robot's progress to its closest point and return the references.

        Parameters
        ----------
        t_s : float
            Unused (path references are time-free); kept for the common reference interface.
        position_px : array_like, shape (n_robots, 2)
            Estimated image positions.
        """
        del t_s
        p = np.asarray(position_px, dtype=np.float64)
        if self.s_px is None:
            s = self.path.closest(p).s
        else:
            s = self.path.closest(p, near_s=self.s_px, window_px=(0.0, self.window_forward_px)).s
            s = np.maximum(s, self.s_px)
        self.s_px = np.array(s, dtype=np.float64)
        return self.frame(self.s_px)
