"""A linear observer of the flat state in the image (MATH.md §4).

Each image axis is a double integrator ``(u, u_dot)`` driven by the known flat input (the image
acceleration implied by the applied command, held over the period). The gain is the steady-state
Kalman gain for white-noise acceleration (closed form), or one with both poles at ``exp(-w_o dt)``.

Latency: a measurement captured at ``t - latency_s`` arrives at ``t``. The observer keeps its
filtered state at the capture time (the *delayed* state), updates it there, and predicts forward over
the latency with the inputs applied since, which it remembers. Missing measurements (NaN rows) are
simply not used: the state is predicted.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from pixelpath.errors import ConfigError
from pixelpath.records import FlatState

__all__ = ["ImageObserver", "ObserverGains"]

FloatArray = NDArray[np.float64]


@dataclass(frozen=True, slots=True)
class ObserverGains:
    """alpha-beta gains of the filter form ``x = x^- + (alpha, beta / dt) (y - u^-)``."""

    alpha: float
    beta: float
    dt_s: float

    def __post_init__(self) -> None:
        if not (0 < self.alpha <= 1 and 0 < self.beta < 2 and self.dt_s > 0):
            raise ConfigError(
                f"observer gains: need 0 < alpha <= 1, 0 < beta < 2, dt > 0; got "
                f"alpha={self.alpha}, beta={self.beta}, dt={self.dt_s}"
            )

    @classmethod
    def steady_state_kalman(
        cls, dt_s: float, accel_noise_px_s2: float, meas_noise_px: float
    ) -> ObserverGains:
        """Closed-form steady-state Kalman gain for white-noise acceleration (MATH.md §4).

        ``lambda = sigma_a dt^2 / sigma_px``; ``alpha = -(l^2 + 8 l - (l + 4) sqrt(l^2 + 8 l)) / 8``,
        ``beta = (l^2 + 4 l - l sqrt(l^2 + 8 l)) / 4``.
        """
        if not accel_noise_px_s2 > 0:
            raise ConfigError(f"observer.accel_noise_px_s2: must be > 0, got {accel_noise_px_s2}")
        if not meas_noise_px > 0:
            raise ConfigError(f"observer: measurement noise must be > 0 px, got {meas_noise_px}")
        lam = accel_noise_px_s2 * dt_s**2 / meas_noise_px
        root = math.sqrt(lam * lam + 8.0 * lam)
        # the same expressions without the cancellation at large lambda: (l + 4)^2 - root^2 = 16
        den = lam + 4.0 + root
        alpha = 2.0 * root / den
        beta = 4.0 * lam / den
        return cls(alpha, beta, dt_s)

    @classmethod
    def from_poles(cls, dt_s: float, bandwidth_radps: float) -> ObserverGains:
        """Both poles at ``rho = exp(-bandwidth dt)``: ``alpha = 1 - rho^2``, ``beta = (1 - rho)^2``."""
        rho = math.exp(-bandwidth_radps * dt_s)
        return cls(1.0 - rho * rho, (1.0 - rho) ** 2, dt_s)


def _advance(
    p: FloatArray, v: FloatArray, a: FloatArray, tau: float
) -> tuple[FloatArray, FloatArray]:
    return p + v * tau + 0.5 * a * (tau * tau), v + a * tau


class ImageObserver:
    """Batched observer of ``n_robots`` image positions and velocities.

    Usage per camera frame at time ``t_s`` (the controller's clock):
    ``estimate = observer.step(t_s, measured_px)`` then, once the command is chosen,
    ``observer.push_input(t_s, flat_accel_px_s2)``.
    """

    def __init__(self, gains: ObserverGains, *, n_robots: int = 1, latency_s: float = 0.0) -> None:
        if not latency_s >= 0:
            raise ConfigError(f"sensing.latency_s: must be >= 0, got {latency_s}")
        self.gains = gains
        self.n_robots = int(n_robots)
        self.latency_s = float(latency_s)
        self.position_px: FloatArray = np.zeros((self.n_robots, 2))  # at capture time
        self.velocity_px_s: FloatArray = np.zeros((self.n_robots, 2))
        self.tracked = np.zeros(self.n_robots, dtype=bool)
        self.last_measurement_t_s: FloatArray = np.full(self.n_robots, -np.inf)
        self._t_delayed: float | None = None
        self._inputs: deque[tuple[float, FloatArray]] = deque()  # (t_start, accel (R, 2))

    # ------------------------------------------------------------------ input history
    def push_input(self, t_s: float, flat_accel_px_s2: ArrayLike) -> None:
        """The flat input applied from ``t_s`` until the next push."""
        a = np.asarray(flat_accel_px_s2, dtype=np.float64)
        self._inputs.append((float(t_s), a))
        horizon = t_s - self.latency_s - 2.0 * self.gains.dt_s
        while len(self._inputs) > 1 and self._inputs[1][0] <= horizon:
            self._inputs.popleft()

    def _propagate(
        self, p: FloatArray, v: FloatArray, t0: float, t1: float
    ) -> tuple[FloatArray, FloatArray]:
        """Advance (p, v) from t0 to t1 through the remembered piecewise-constant inputs."""
        if t1 <= t0:
            return p, v
        inputs = self._inputs
        if not inputs or inputs[0][0] >= t1:
            return p + v * (t1 - t0), v
        if inputs[-1][0] <= t0:  # the common case: one input covers the whole interval
            return _advance(p, v, inputs[-1][1], t1 - t0)
        t = t0
        if inputs[0][0] > t:  # before the first input the robot was at rest
            p, v = p + v * (inputs[0][0] - t), v
            t = inputs[0][0]
        for i, (start, a) in enumerate(inputs):
            end = inputs[i + 1][0] if i + 1 < len(inputs) else math.inf
            lo, hi = max(start, t), min(end, t1)
            if hi > lo:
                p, v = _advance(p, v, a, hi - lo)
                t = hi
            if t >= t1:
                break
        return p, v

    # ------------------------------------------------------------------ update
    def step(self, t_s: float, measured_px: ArrayLike) -> FlatState:
        """Fuse the measurement that arrived at ``t_s`` and return the state at ``t_s``.

        Parameters
        ----------
        t_s : float
            Arrival time (the controller's clock).
        measured_px : array_like, shape (n_robots, 2)
            Captured at ``t_s - latency_s``; NaN rows are missing detections.
        """
        y = np.asarray(measured_px, dtype=np.float64)
        t_cap = t_s - self.latency_s
        p, v = self.position_px, self.velocity_px_s
        if self._t_delayed is not None:
            p, v = self._propagate(p, v, self._t_delayed, t_cap)
        self._t_delayed = t_cap
        have = ~np.isnan(y[..., 0]) & ~np.isnan(y[..., 1])
        new = have & ~self.tracked
        old = have & self.tracked
        g = self.gains
        innov = np.where(old[..., None], y - p, 0.0)
        p = p + g.alpha * innov
        v = v + (g.beta / g.dt_s) * innov
        p = np.where(new[..., None], y, p)
        v = np.where(new[..., None], 0.0, v)
        self.tracked = self.tracked | have
        self.last_measurement_t_s = np.where(have, t_s, self.last_measurement_t_s)
        self.position_px, self.velocity_px_s = p, v
        if self.latency_s > 0:
            p, v = self._propagate(p, v, t_cap, t_s)
        return FlatState(p, v)

    def predicted(self) -> FlatState:
        """The current state without a new measurement (for gating detections)."""
        return FlatState(self.position_px, self.velocity_px_s)
