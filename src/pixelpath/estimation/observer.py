"""A linear observer of the flat state in the image (docs/math.md §4).

Each image axis is a double integrator ``(u, u_dot)`` driven by the known flat input (the image
acceleration implied by the applied command, held over the period). The gain is the steady-state
Kalman gain for white-noise acceleration (closed form), or one with both poles at ``exp(-w_o dt)``.

Latency: a measurement captured at ``t - latency_s`` arrives at ``t``. The observer keeps its
filtered state at the capture time (the *delayed* state), updates it there, and predicts forward over
the latency with the inputs applied since, which it remembers. Missing measurements are simply not
used: the state is predicted.

Hostile input (issue 9): a row with NaN, ±inf or a coordinate sum ``|u| + |v| > 1e6`` px is a missing
detection; a finite row whose innovation exceeds the *gate* (``gate_px`` plus the distance the
estimated velocity covers since the last fused measurement, in the L1 norm) is rejected as an outlier
(``gated``), and after ``reacquire_frames`` consecutive rejections the track restarts at the
measurement (a robot that really jumped, e.g. picked up and put down). A non-finite or absurd flat
input (``push_input``, beyond 1e8 px/s²) is read as zero, and a state that leaves ``|u| + |v| <= 1e6`` px or
``|u_dot| + |v_dot| <= 1e6`` px/s (a long prediction) drops the track. So the state is always finite.

Many robots run on arrays (:func:`_fuse`); one robot (``n_robots == 1``) on Python floats, in the
same update written out with branches (about ten times faster on one robot); a test checks that the
two give identical results, hostile inputs included.
"""

from __future__ import annotations

import math
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from pixelpath._types import BoolArray, FloatArray
from pixelpath.control._kernel import MAX_VELOCITY_PX_S
from pixelpath.errors import ConfigError
from pixelpath.records import FlatState

__all__ = ["ImageObserver", "ObserverGains"]

_F64 = np.dtype(np.float64)
_State = tuple[Any, Any, Any, Any]  # (u, v, u_dot, v_dot): floats (one robot) or (n,) arrays
#: ``(position, velocity, accel or None) -> the same in another image`` (the camera hand-off).
StateMap = Callable[
    [FloatArray, FloatArray, FloatArray | None], tuple[FloatArray, FloatArray, FloatArray | None]
]

#: Measurements (and states) with ``|u| + |v|`` above this are absurd [px].
MAX_MEASUREMENT_PX = 1e6
#: Flat inputs with ``|a_u| + |a_v|`` above this are read as zero [px/s²].
MAX_FLAT_ACCEL_PX_S2 = 1e8
#: Accepted ranges of the configuration (generous; they catch nonsense such as 1e308 or 1e-300).
MAX_DT_S = 10.0
MAX_LATENCY_S = 10.0
MAX_NOISE_PX = 1e4
MAX_ACCEL_NOISE_PX_S2 = 1e12
MAX_BANDWIDTH_RADPS = 1e4


def _positive(name: str, value: object, hi: float, unit: str) -> float:
    try:
        x = float(value)  # type: ignore[arg-type]
    except (TypeError, ValueError):
        x = math.nan
    if not (math.isfinite(x) and 0.0 < x <= hi):
        raise ConfigError(f"{name}: must be in (0, {hi:g}] {unit}, got {value!r:.40}")
    return x


@dataclass(frozen=True, slots=True)
class ObserverGains:
    """alpha-beta gains of the filter form ``x = x^- + (alpha, beta / dt) (y - u^-)``.

    Parameters
    ----------
    alpha : float
        Position gain, in ``(0, 1]``.
    beta : float
        Velocity gain (times ``dt``), in ``(0, 2)``.
    dt_s : float
        Camera period [s], in ``(0, 10]``.
    """

    alpha: float
    beta: float
    dt_s: float

    def __post_init__(self) -> None:
        try:
            a, b, dt = float(self.alpha), float(self.beta), float(self.dt_s)
        except (TypeError, ValueError):
            a = b = dt = math.nan
        if not (0 < a <= 1 and 0 < b < 2 and 0 < dt <= MAX_DT_S):
            raise ConfigError(
                f"observer gains: need 0 < alpha <= 1, 0 < beta < 2, 0 < dt <= {MAX_DT_S:g} s; got "
                f"alpha={self.alpha!r:.30}, beta={self.beta!r:.30}, dt={self.dt_s!r:.30}"
            )
        object.__setattr__(self, "alpha", a)
        object.__setattr__(self, "beta", b)
        object.__setattr__(self, "dt_s", dt)

    @classmethod
    def steady_state_kalman(
        cls, dt_s: float, accel_noise_px_s2: float, meas_noise_px: float
    ) -> ObserverGains:
        """Closed-form steady-state Kalman gain for white-noise acceleration (docs/math.md §4).

        ``lambda = sigma_a dt^2 / sigma_px``; ``alpha = -(l^2 + 8 l - (l + 4) sqrt(l^2 + 8 l)) / 8``,
        ``beta = (l^2 + 4 l - l sqrt(l^2 + 8 l)) / 4``.

        ``dt_s`` in ``(0, 10]`` s, ``accel_noise_px_s2`` in ``(0, 1e12]`` px/s², ``meas_noise_px`` in
        ``(0, 1e4]`` px.
        """
        dt_s = _positive("observer: dt_s", dt_s, MAX_DT_S, "s")
        accel_noise_px_s2 = _positive(
            "observer.accel_noise_px_s2", accel_noise_px_s2, MAX_ACCEL_NOISE_PX_S2, "px/s^2"
        )
        meas_noise_px = _positive(
            "observer: measurement noise (sensing.noise_px)", meas_noise_px, MAX_NOISE_PX, "px"
        )
        lam = accel_noise_px_s2 * dt_s**2 / meas_noise_px
        root = math.sqrt(lam * lam + 8.0 * lam)
        # the same expressions without the cancellation at large lambda: (l + 4)^2 - root^2 = 16
        den = lam + 4.0 + root
        alpha = 2.0 * root / den
        beta = 4.0 * lam / den
        return cls(alpha, beta, dt_s)

    @classmethod
    def from_poles(cls, dt_s: float, bandwidth_radps: float) -> ObserverGains:
        """Both poles at ``rho = exp(-bandwidth dt)``: ``alpha = 1 - rho^2``, ``beta = (1 - rho)^2``.

        ``bandwidth_radps`` in ``(0, 1e4]`` rad/s, ``dt_s`` in ``(0, 10]`` s.
        """
        dt_s = _positive("observer: dt_s", dt_s, MAX_DT_S, "s")
        bw = _positive("observer.bandwidth_radps", bandwidth_radps, MAX_BANDWIDTH_RADPS, "rad/s")
        x = bw * dt_s
        # 1 - rho^2 and (1 - rho)^2 without the cancellation at small bandwidth * dt
        return cls(-math.expm1(-2.0 * x), math.expm1(-x) ** 2, dt_s)


def _advance(pu: Any, pv: Any, vu: Any, vv: Any, au: Any, av: Any, tau: float) -> _State:
    """Constant acceleration over ``tau`` (floats, or the array path's layout)."""
    tt = tau * tau
    return (
        pu + vu * tau + 0.5 * au * tt,
        pv + vv * tau + 0.5 * av * tt,
        vu + au * tau,
        vv + av * tau,
    )


def _l1(a: FloatArray) -> FloatArray:
    """``|a_u| + |a_v|`` of each row of ``a`` (n, 2): ``np.abs(a).sum(axis=-1)`` bit for bit (a sum
    of two is one addition) without numpy's reduction over a length-2 axis, ~15x slower."""
    b = np.abs(a)
    return np.asarray(b[:, 0] + b[:, 1])


def _fuse(
    gains: tuple[float, float, float, int],
    y: FloatArray,
    p: FloatArray,
    v: FloatArray,
    tracked: BoolArray,
    misses: NDArray[np.int64],
    since: FloatArray,
) -> tuple[FloatArray, FloatArray, BoolArray, NDArray[np.int64], BoolArray, BoolArray]:
    """One measurement update of many robots (the module docstring says what it does).

    ``y``, ``p``, ``v`` are ``(n, 2)``; returns the new ``p``, ``v``, tracked, consecutive rejections,
    used (fused or (re)started) and gated. Run under ``np.errstate(all="ignore")``: missing rows
    compute NaNs that are then discarded. :meth:`ImageObserver._step_one` is the same for one robot.
    """
    alpha, beta_dt, gate_px, reacquire = gains
    have = _l1(y) <= MAX_MEASUREMENT_PX  # False for NaN and inf
    innov = y - p
    inside = _l1(innov) <= gate_px + _l1(v) * since
    fuse = have & tracked & inside
    if fuse.all():  # the common case: every robot seen, tracked and within the gate
        p = p + alpha * innov
        v = v + beta_dt * innov
        misses = np.zeros_like(misses)
        new = gated = np.zeros_like(fuse)
    else:
        outlier = have & tracked & ~inside
        misses = np.where(outlier, misses + 1, np.where(have, 0, misses))
        new = have & (~tracked | (misses >= reacquire))
        gated = outlier & ~new
        innov = np.where(fuse[:, None], innov, 0.0)
        p = np.where(new[:, None], y, p + alpha * innov)
        v = np.where(new[:, None], 0.0, v + beta_dt * innov)
        misses = np.where(new, 0, misses)
    # a state beyond the bounds (or non-finite, e.g. after a long prediction) drops the track
    sane = (_l1(p) <= MAX_MEASUREMENT_PX) & (_l1(v) <= MAX_VELOCITY_PX_S)
    tracked = (tracked | have) & sane
    if not tracked.all():
        keep = tracked[:, None]
        p, v = np.where(keep, p, 0.0), np.where(keep, v, 0.0)
    return p, v, tracked, misses, (fuse | new) & tracked, gated


def _finite_time(name: str, t_s: float) -> float:
    try:
        t = float(t_s)
    except (TypeError, ValueError):
        t = math.nan
    if not math.isfinite(t):
        raise ConfigError(f"observer.{name}: t_s must be a finite time [s], got {t_s!r:.40}")
    return t


class ImageObserver:
    """Batched observer of ``n_robots`` image positions and velocities.

    Usage per camera frame at time ``t_s`` (the controller's clock):
    ``estimate = observer.step(t_s, measured_px)`` then, once the command is chosen,
    ``observer.push_input(t_s, flat_accel_px_s2)``.

    Parameters
    ----------
    gains : ObserverGains
    n_robots : int
        Number of robots, >= 1.
    latency_s : float
        Capture-to-arrival delay of the measurements [s], in ``[0, 10]``.
    gate_px : float
        Innovation gate [px] (L1 norm), in ``(0, 1e6]``: a measurement farther than ``gate_px`` plus
        ``(|u_dot| + |v_dot|)`` times the time since the last fused measurement from the prediction
        is rejected as an outlier. Default 250 px (7500 px/s of unmodelled motion at 30 Hz).
    reacquire_frames : int
        After this many consecutive rejected measurements the track restarts at the measurement.

    Examples
    --------
    >>> obs = ImageObserver(ObserverGains.steady_state_kalman(1 / 30, 10.0, 0.5))
    >>> for k in range(90):  # a robot moving at 30 px/s along u, measured exactly
    ...     est = obs.step(k / 30, [[100.0 + k, 200.0]])
    ...     obs.push_input(k / 30, [[0.0, 0.0]])
    >>> est.velocity_px_s.round(1).tolist()
    [[30.0, 0.0]]
    """

    def __init__(
        self,
        gains: ObserverGains,
        *,
        n_robots: int = 1,
        latency_s: float = 0.0,
        gate_px: float = 250.0,
        reacquire_frames: int = 3,
    ) -> None:
        if not (isinstance(n_robots, int | np.integer) and 1 <= n_robots <= 1_000_000):
            raise ConfigError(f"observer: n_robots must be an integer >= 1, got {n_robots!r:.40}")
        if not 0 <= latency_s <= MAX_LATENCY_S:
            raise ConfigError(
                f"sensing.latency_s: must be in [0, {MAX_LATENCY_S:g}] s, got {latency_s!r:.40}"
            )
        gate = _positive("observer.gate_px", gate_px, MAX_MEASUREMENT_PX, "px")
        if not (isinstance(reacquire_frames, int | np.integer) and 1 <= reacquire_frames <= 10_000):
            raise ConfigError(
                f"observer.reacquire_frames: must be an integer in [1, 10000], got "
                f"{reacquire_frames!r:.40}"
            )
        self.gains = gains
        self.n_robots = int(n_robots)
        self.latency_s = float(latency_s)
        self.gate_px = gate
        self.reacquire_frames = int(reacquire_frames)
        self._g = (gains.alpha, gains.beta / gains.dt_s, gate, self.reacquire_frames)
        self._scalar = self.n_robots == 1
        self._t_delayed: float | None = None
        self._inputs: deque[tuple[float, Any, Any]] = deque()  # (t_start, a_u, a_v)
        self._reset_state()

    def _reset_state(self) -> None:
        n = self.n_robots
        # the delayed state (at capture time), per component: floats (one robot) or (n,) arrays
        self._x: _State
        if self._scalar:
            self._x = (0.0, 0.0, 0.0, 0.0)
            self._tracked: Any = False
            self._misses: Any = 0
            self._last_t: Any = -math.inf
            self._gated: Any = False
        else:
            # the array path keeps both axes in the first and third slots, (n, 2) arrays, and 0.0 in
            # the others (so that _propagate serves both paths with one array operation per term)
            self._x = (np.zeros((n, 2)), 0.0, np.zeros((n, 2)), 0.0)
            self._tracked = np.zeros(n, dtype=bool)
            self._misses = np.zeros(n, dtype=np.int64)
            self._last_t = np.full(n, -np.inf)
            self._gated = np.zeros(n, dtype=bool)

    # ------------------------------------------------------------------ state as arrays
    @property
    def position_px(self) -> FloatArray:
        """Filtered positions at the last capture time [px], ``(n_robots, 2)``."""
        pu, pv, _, _ = self._x
        return np.array([[pu, pv]]) if self._scalar else np.array(pu)

    @property
    def velocity_px_s(self) -> FloatArray:
        """Filtered velocities at the last capture time [px/s], ``(n_robots, 2)``."""
        _, _, vu, vv = self._x
        return np.array([[vu, vv]]) if self._scalar else np.array(vu)

    @property
    def tracked(self) -> BoolArray:
        """Whether each robot has a state (seen at least once, not dropped), ``(n_robots,)``."""
        return np.array([self._tracked]) if self._scalar else self._tracked.copy()

    @property
    def last_measurement_t_s(self) -> FloatArray:
        """Arrival time of each robot's last fused measurement (-inf: never), ``(n_robots,)``."""
        return np.array([self._last_t], dtype=np.float64) if self._scalar else self._last_t.copy()

    @property
    def gated(self) -> BoolArray:
        """Which robots' measurements the last step rejected as outliers, ``(n_robots,)``."""
        return np.array([self._gated]) if self._scalar else self._gated.copy()

    # ------------------------------------------------------------------ input history
    def push_input(self, t_s: float, flat_accel_px_s2: ArrayLike) -> None:
        """The flat input [px/s²], ``(n_robots, 2)``, applied from ``t_s`` until the next push.

        A robot's row with NaN, ±inf or a component beyond ``1e8`` px/s² is read as zero.
        """
        t = (
            t_s
            if type(t_s) is float and -math.inf < t_s < math.inf
            else _finite_time("push_input", t_s)
        )
        a = flat_accel_px_s2
        if self._scalar and type(a) is np.ndarray and a.shape == (1, 2) and a.dtype is _F64:
            ((au, av),) = a.tolist()
        else:
            au, av = self._read("push_input: flat_accel_px_s2", a)
        if self._scalar:
            if not (abs(au) <= MAX_FLAT_ACCEL_PX_S2 and abs(av) <= MAX_FLAT_ACCEL_PX_S2):
                au = av = 0.0
        else:
            a_abs = np.abs(au)
            ok = np.maximum(a_abs[:, 0], a_abs[:, 1]) <= MAX_FLAT_ACCEL_PX_S2  # False for NaN
            if not ok.all():
                au = np.where(ok[:, None], au, 0.0)
        self._inputs.append((t, au, av))
        horizon = t - self.latency_s - 2.0 * self.gains.dt_s
        while len(self._inputs) > 1 and self._inputs[1][0] <= horizon:
            self._inputs.popleft()

    def push_input1(self, t_s: float, au_px_s2: float, av_px_s2: float) -> None:
        """:meth:`push_input` for an observer of one robot, on Python floats."""
        if not (abs(au_px_s2) <= MAX_FLAT_ACCEL_PX_S2 and abs(av_px_s2) <= MAX_FLAT_ACCEL_PX_S2):
            au_px_s2 = av_px_s2 = 0.0
        self._inputs.append((t_s, au_px_s2, av_px_s2))
        horizon = t_s - self.latency_s - 2.0 * self.gains.dt_s
        while len(self._inputs) > 1 and self._inputs[1][0] <= horizon:
            self._inputs.popleft()

    def _read(self, name: str, values: ArrayLike) -> tuple[Any, Any]:
        """Two columns of an ``(n_robots, 2)`` array: floats for one robot, ``(n,)`` arrays else."""
        try:
            arr = np.asarray(values, dtype=np.float64)
        except (TypeError, ValueError):
            raise ConfigError(f"observer.{name}: must be numbers, got {values!r:.60}") from None
        if arr.shape != (self.n_robots, 2):
            raise ConfigError(
                f"observer.{name}: must have shape (n_robots, 2) = ({self.n_robots}, 2), got "
                f"{arr.shape}"
            )
        if self._scalar:
            ((a, b),) = arr.tolist()
            return a, b
        return arr, 0.0  # the array path's layout (see _reset_state)

    def _propagate(self, x: _State, t0: float, t1: float) -> _State:
        """Advance the state from t0 to t1 through the remembered piecewise-constant inputs."""
        if t1 <= t0:
            return x
        pu, pv, vu, vv = x
        inputs = self._inputs
        if not inputs or inputs[0][0] >= t1:
            tau = t1 - t0
            return pu + vu * tau, pv + vv * tau, vu, vv
        last = inputs[-1]
        if last[0] <= t0:  # the common case: one input covers the whole interval
            return _advance(pu, pv, vu, vv, last[1], last[2], t1 - t0)
        t = t0
        first = inputs[0][0]
        if first > t:  # before the first input the robot was at rest
            tau = first - t
            pu, pv = pu + vu * tau, pv + vv * tau
            t = first
        entry = None
        for nxt in inputs:
            if entry is not None and nxt[0] > t:
                # entry's input holds over [entry start, nxt start), and t lies inside it
                hi = nxt[0] if nxt[0] < t1 else t1
                tau = hi - t
                tt = tau * tau
                _, au, av = entry
                pu, pv = pu + vu * tau + 0.5 * au * tt, pv + vv * tau + 0.5 * av * tt
                vu, vv = vu + au * tau, vv + av * tau
                t = hi
                if t >= t1:
                    return pu, pv, vu, vv
            entry = nxt
        if entry is not None and t < t1:  # the last input holds until now
            tau = t1 - t
            tt = tau * tau
            _, au, av = entry
            pu, pv = pu + vu * tau + 0.5 * au * tt, pv + vv * tau + 0.5 * av * tt
            vu, vv = vu + au * tau, vv + av * tau
        return pu, pv, vu, vv

    # ------------------------------------------------------------------ update
    def step(self, t_s: float, measured_px: ArrayLike) -> FlatState:
        """Fuse the measurement that arrived at ``t_s`` and return the state at ``t_s``.

        Parameters
        ----------
        t_s : float
            Arrival time (the controller's clock), finite.
        measured_px : array_like, shape (n_robots, 2)
            Captured at ``t_s - latency_s``. Rows with NaN, ±inf or ``|u| + |v| > 1e6`` px are missing
            detections; rows outside the gate are rejected (see :attr:`gated`).

        Returns
        -------
        FlatState
            position_px, velocity_px_s ``(n_robots, 2)`` at ``t_s``; always finite (zero for robots
            without a track).
        """
        if self._scalar:
            return self._step_one(t_s, measured_px)
        t = _finite_time("step", t_s)
        y, _ = self._read("step: measured_px", measured_px)
        with np.errstate(all="ignore"):
            return self._update(t, y)

    def _step_one(self, t_s: float, measured_px: ArrayLike) -> FlatState:
        """:meth:`step` for one robot on Python floats (see :meth:`step1`)."""
        t = t_s if type(t_s) is float and -math.inf < t_s < math.inf else _finite_time("step", t_s)
        y = measured_px
        if type(y) is np.ndarray and y.shape == (1, 2) and y.dtype is _F64:
            ((yu, yv),) = y.tolist()
        else:
            yu, yv = self._read("step: measured_px", measured_px)
        pu, pv, vu, vv = self.step1(t, yu, yv)
        return FlatState(np.array([[pu, pv]]), np.array([[vu, vv]]))

    def step1(self, t_s: float, u_px: float, v_px: float) -> tuple[float, float, float, float]:
        """:meth:`step` for an observer of one robot, on Python floats (no arrays in or out).

        ``(u_px, v_px)`` is the measurement (NaN: none); returns ``(u, v, u_dot, v_dot)`` at
        ``t_s``. :func:`_fuse` written out with branches; a test checks that it gives exactly what
        the array path gives.
        """
        t = t_s
        yu, yv = u_px, v_px
        lat = self.latency_s
        t_cap = t - lat
        pu, pv, vu, vv = self._x
        td = self._t_delayed
        if td is not None and t_cap > td:
            inputs = self._inputs
            if inputs and inputs[-1][0] <= td:
                _, au, av = inputs[-1]
                tau = t_cap - td
                tt = tau * tau
                pu, pv = pu + vu * tau + 0.5 * au * tt, pv + vv * tau + 0.5 * av * tt
                vu, vv = vu + au * tau, vv + av * tau
            else:
                pu, pv, vu, vv = self._propagate((pu, pv, vu, vv), td, t_cap)
        self._t_delayed = t_cap
        alpha, beta_dt, gate, reacquire = self._g
        tracked = self._tracked
        used = gated = False
        if abs(yu) + abs(yv) <= MAX_MEASUREMENT_PX:
            new = not tracked
            if tracked:
                iu, iv = yu - pu, yv - pv
                if abs(iu) + abs(iv) <= gate + (abs(vu) + abs(vv)) * (t - self._last_t):
                    pu, pv = pu + alpha * iu, pv + alpha * iv
                    vu, vv = vu + beta_dt * iu, vv + beta_dt * iv
                    self._misses = 0
                    used = True
                else:
                    self._misses += 1
                    new = self._misses >= reacquire
                    gated = not new
            if new:
                pu, pv, vu, vv = yu, yv, 0.0, 0.0
                self._misses = 0
                used = tracked = True
        if tracked and not (
            abs(pu) + abs(pv) <= MAX_MEASUREMENT_PX and abs(vu) + abs(vv) <= MAX_VELOCITY_PX_S
        ):
            tracked = used = False
        if not tracked:
            pu = pv = vu = vv = 0.0
        self._tracked, self._gated = tracked, gated
        if used:
            self._last_t = t
        self._x = (pu, pv, vu, vv)
        if lat > 0:
            pu, pv, vu, vv = self._propagate(self._x, t_cap, t)
        return pu, pv, vu, vv

    def state1(self) -> tuple[bool, float, float, float, float, float]:
        """One robot's ``(tracked, last measurement time, u, v, u_dot, v_dot)`` at the last
        capture, as Python values (the loop's one-robot path)."""
        pu, pv, vu, vv = self._x
        return bool(self._tracked), float(self._last_t), pu, pv, vu, vv

    def _update(self, t: float, y: FloatArray) -> FlatState:
        t_cap = t - self.latency_s
        x = self._x
        if self._t_delayed is not None:
            x = self._propagate(x, self._t_delayed, t_cap)
        self._t_delayed = t_cap
        p, v, self._tracked, self._misses, used, self._gated = _fuse(
            self._g, y, x[0], x[2], self._tracked, self._misses, t - self._last_t
        )
        self._last_t = np.where(used, t, self._last_t)
        self._x = x = (p, 0.0, v, 0.0)
        if self.latency_s > 0:
            x = self._propagate(x, t_cap, t)
        return FlatState(x[0], x[2])

    def predicted(self) -> FlatState:
        """The current state without a new measurement (for gating detections)."""
        return FlatState(self.position_px, self.velocity_px_s)

    # ------------------------------------------------------------------ camera hand-off
    def transfer_robot(self, index: int, flat_state: StateMap) -> None:
        """Carry robot ``index``'s state into another camera's image (``docs/math.md`` §9).

        ``flat_state(position, velocity, accel)`` maps ``(1, 2)`` rows of this image into the new
        one, as :meth:`pixelpath.geometry.transfer.ImageTransfer.flat_state` does. The delayed
        state (at the last capture) moves exactly; each remembered flat input, replayed over the
        latency, is moved at the state it starts from (``J c'' - 2 r c'``). Gains, the track and
        its timers are unchanged.
        """
        i = int(index)
        if not 0 <= i < self.n_robots:
            raise ConfigError(
                f"observer.transfer_robot: index must be in [0, {self.n_robots}), got {i}"
            )
        x = self._x
        if self._scalar:
            p, v = np.array([[x[0], x[1]]]), np.array([[x[2], x[3]]])
        else:
            p, v = np.array(x[0][i : i + 1]), np.array(x[2][i : i + 1])
        t_d = -math.inf if self._t_delayed is None else self._t_delayed
        pc, vc, tc = p, v, t_d
        prev = np.zeros((1, 2))
        moved: list[tuple[float, Any, Any]] = []
        for tk, au, av in self._inputs:
            a = np.array([[au, av]]) if self._scalar else np.array(au[i : i + 1])
            start = max(tk, t_d)
            if start > tc and math.isfinite(tc):
                tau = start - tc
                pc, vc = pc + vc * tau + 0.5 * prev * tau * tau, vc + prev * tau
                tc = start
            a_new = flat_state(pc, vc, a)[2]
            assert a_new is not None
            if self._scalar:
                moved.append((tk, float(a_new[0, 0]), float(a_new[0, 1])))
            else:
                au = np.array(au, copy=True)
                au[i] = a_new[0]
                moved.append((tk, au, av))
            prev = a
        self._inputs = deque(moved)
        p_new, v_new, _ = flat_state(p, v, None)
        if self._scalar:
            self._x = (
                float(p_new[0, 0]),
                float(p_new[0, 1]),
                float(v_new[0, 0]),
                float(v_new[0, 1]),
            )
        else:
            pos, vel = np.array(x[0], copy=True), np.array(x[2], copy=True)
            pos[i], vel[i] = p_new[0], v_new[0]
            self._x = (pos, 0.0, vel, 0.0)
