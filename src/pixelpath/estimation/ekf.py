"""An extended Kalman filter of the unicycle seen through the image model (docs/math.md §11).

State per robot: image position ``(u, v)`` [px], heading ``phi`` [rad] in the model's virtual ground
frame (§1), the speed ``nu`` being applied [m/s], and two random-walk states of the actuator: the
speed scale ``k`` (the robot drives ``k`` times the speed it is sent) and the turn bias ``b`` [rad/s]
(it turns at the rate it is sent plus ``b``). The prediction steps the unicycle exactly in the
virtual ground frame under the commands actually sent and maps it back through the homography; the
measurements are the detected image position and, when the sensor gives it, the image heading of
the marker. Only the five limited parameters are used, as everywhere in the controller.

Latency, as :class:`~pixelpath.estimation.observer.ImageObserver`: a measurement that arrives at
``t`` was captured at ``t - latency_s``; the filter keeps its state at the capture time, updates it
there and predicts the mean forward over the latency through the commands sent since, which it
remembers. No measurement: the state is predicted (and the covariance grows).

Robustness: a detection whose squared Mahalanobis distance to the prediction exceeds ``gate_chi2``
is rejected (``gated``); after ``reacquire_frames`` consecutive rejections the track restarts at the
measurement, keeping the actuator estimates. A non-finite or absurd row is a missing detection; a
non-finite or absurd command is read as a stop; an innovation covariance that is not positive
definite refuses the update; a state or covariance that leaves its bounds (non-finite included)
drops the track. So the output is always finite.

The heading is unknown when a track starts: until the robot has moved ``align_px`` from where it was
first seen (or a marker heading arrives) the filter holds the position alone, then sets the heading
from the displacement and runs the full model.

One robot runs on Python floats; many on ``(R,)`` arrays through the same expressions (the kernel
in :mod:`pixelpath.estimation._ekf_kernel` uses only ``+ - * /``); a test checks the two agree.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass, fields
from typing import Any

import numpy as np
from numpy.typing import ArrayLike

from pixelpath._kernels import ckernel
from pixelpath._types import BoolArray, FloatArray
from pixelpath.errors import ConfigError
from pixelpath.estimation._ekf_kernel import predict_cov, update_heading, update_position
from pixelpath.estimation.observer import MAX_LATENCY_S, MAX_MEASUREMENT_PX
from pixelpath.geometry.image_model import ImageModel
from pixelpath.records import FlatState

__all__ = ["EkfObserver", "EkfParams"]

#: Bounds of the actuator estimates (a robot outside them is broken, not miscalibrated).
SCALE_MIN, SCALE_MAX = 0.5, 2.0
MAX_BIAS_RADPS = 1.0
#: Commands beyond these are read as a stop [m/s], [rad/s].
MAX_COMMAND_MPS = 100.0
MAX_COMMAND_RADPS = 1000.0
#: A covariance entry on the diagonal beyond this drops the track.
MAX_VARIANCE = 1e12
_TWO_PI = 2.0 * math.pi
#: A floor on the speed's process noise [m²/s³] (keeps its variance positive at a stop).
_SPEED_FLOOR2 = 1e-6
_NAN = math.nan


@dataclass(frozen=True, slots=True)
class EkfParams:
    """Noise model of :class:`EkfObserver` (``docs/scenario.md``, ``[observer]``).

    Attributes
    ----------
    meas_noise_px : float
        Detection noise, standard deviation per image axis [px].
    heading_noise_rad : float
        Noise of the marker's image heading [rad].
    speed_noise : float
        Per-frame speed noise as a fraction of the commanded speed.
    turn_noise_radps : float
        Per-frame turn-rate noise [rad/s].
    position_noise_px : float
        Unmodelled motion per frame [px] (model error).
    scale_walk_per_sqrt_s : float
        Random walk of the speed scale [1/sqrt(s)].
    bias_walk_radps_per_sqrt_s : float
        Random walk of the turn bias [rad/s/sqrt(s)].
    scale_sigma : float
        Prior standard deviation of the speed scale around 1.
    bias_sigma_radps : float
        Prior standard deviation of the turn bias around 0 [rad/s].
    lag_s : float
        Time constant of the modelled first-order response of the speed [s] (0: none).
    gate_chi2 : float
        Gate on the squared Mahalanobis distance of a detection.
    align_px : float
        Distance a new track must move before its heading is set from the motion [px].
    lead_periods : float
        :meth:`EkfObserver.ahead` predicts the state this many camera periods past the arrival
        time, under the command in force: the controller evaluates its law there, in the middle of
        the period its command will hold (0.5; docs/math.md §11).
    """

    meas_noise_px: float = 0.5
    heading_noise_rad: float = 0.05
    speed_noise: float = 0.02
    turn_noise_radps: float = 0.05
    position_noise_px: float = 0.01
    scale_walk_per_sqrt_s: float = 0.0002
    bias_walk_radps_per_sqrt_s: float = 0.0002
    scale_sigma: float = 0.1
    bias_sigma_radps: float = 0.1
    lag_s: float = 0.0
    gate_chi2: float = 25.0
    align_px: float = 8.0
    lead_periods: float = 0.5

    def __post_init__(self) -> None:
        bounds = {
            "meas_noise_px": (1e-6, 1e4, False),
            "heading_noise_rad": (1e-6, 10.0, False),
            "speed_noise": (0.0, 1.0, True),
            "turn_noise_radps": (0.0, 100.0, True),
            "position_noise_px": (0.0, 1e4, True),
            "scale_walk_per_sqrt_s": (0.0, 10.0, True),
            "bias_walk_radps_per_sqrt_s": (0.0, 10.0, True),
            "scale_sigma": (1e-6, 1.0, False),
            "bias_sigma_radps": (1e-6, 10.0, False),
            "lag_s": (0.0, 10.0, True),
            "gate_chi2": (1.0, 1e6, False),
            "align_px": (0.1, 1e4, False),
            "lead_periods": (0.0, 2.0, True),
        }
        for f in fields(self):
            lo, hi, zero_ok = bounds[f.name]
            value = getattr(self, f.name)
            try:
                x = float(value)
            except (TypeError, ValueError):
                x = math.nan
            if not (math.isfinite(x) and lo <= x <= hi and (zero_ok or x > 0.0)):
                raise ConfigError(
                    f"observer.{f.name}: must be in [{lo:g}, {hi:g}], got {value!r:.40}"
                )
            object.__setattr__(self, f.name, x)


class _Ops:
    """The elementwise functions of one form: Python floats (``math``) or arrays (``numpy``)."""

    cos: Any
    sin: Any
    atan2: Any
    sqrt: Any

    def __init__(self, scalar: bool) -> None:
        self.scalar = scalar
        if scalar:
            self.cos, self.sin, self.atan2, self.sqrt = math.cos, math.sin, math.atan2, math.sqrt
        else:
            self.cos, self.sin, self.atan2, self.sqrt = np.cos, np.sin, np.arctan2, np.sqrt

    def sinc(self, x: Any) -> Any:
        """sin(x) / x."""
        if self.scalar:
            return math.sin(x) / x if abs(x) > 1e-4 else 1.0 - x * x / 6.0
        return np.sinc(x / math.pi)

    def wrap(self, a: Any) -> Any:
        """Angle to [-pi, pi)."""
        if self.scalar:
            return (a + math.pi) % _TWO_PI - math.pi if not -math.pi <= a < math.pi else a
        return (a + math.pi) % _TWO_PI - math.pi


_SCALAR = _Ops(True)
_ARRAY = _Ops(False)


class _Geometry:
    """The image model's maps on floats or arrays (docs/math.md §1), elementwise."""

    __slots__ = ("cu", "cv", "l11", "l12", "l22", "p1", "p2", "s")

    def __init__(self, model: ImageModel) -> None:
        l11, l12, l22, p1, p2, cu, cv, s = model.coefficients
        self.l11, self.l12, self.l22, self.p1, self.p2 = l11, l12, l22, p1, p2
        self.cu, self.cv, self.s = cu, cv, s

    def to_ground(self, u: Any, v: Any) -> tuple[Any, Any]:
        un, vn = (u - self.cu) / self.s, (v - self.cv) / self.s
        d = 1.0 + self.p1 * un + self.p2 * vn
        return (self.l11 * un + self.l12 * vn) / d, self.l22 * vn / d

    def to_image(self, w0: Any, w1: Any) -> tuple[Any, Any]:
        z1 = w1 / self.l22
        z0 = (w0 - self.l12 * z1) / self.l11
        dd = self.s / (1.0 - self.p1 * z0 - self.p2 * z1)
        return self.cu + dd * z0, self.cv + dd * z1

    def jacobian(self, u: Any, v: Any) -> tuple[Any, Any, Any, Any]:
        """J(c) (ground velocity -> image velocity, px/m) as ``(j00, j01, j10, j11)``."""
        s = self.s
        un, vn = (u - self.cu) / s, (v - self.cv) / s
        ds = (1.0 + self.p1 * un + self.p2 * vn) * s
        # columns: image velocity of the ground unit vectors e0 and e1
        a0 = 1.0 / self.l11  # z for e0: (1/l11, 0)
        pz0 = self.p1 * a0
        z1 = 1.0 / self.l22  # z for e1: (-l12 z1 / l11, z1)
        z0 = -self.l12 * z1 / self.l11
        pz1 = self.p1 * z0 + self.p2 * z1
        return (
            ds * (a0 + un * pz0),
            ds * (z0 + un * pz1),
            ds * (vn * pz0),
            ds * (z1 + vn * pz1),
        )

    def ground_direction(self, u: Any, v: Any, du: Any, dv: Any, ops: _Ops) -> Any:
        """Heading [rad] in the virtual ground frame of the image direction (du, dv) at (u, v)."""
        s = self.s
        un, vn = (u - self.cu) / s, (v - self.cv) / s
        d = 1.0 + self.p1 * un + self.p2 * vn
        kk = (self.p1 * du + self.p2 * dv) / d
        y0, y1 = du - un * kk, dv - vn * kk
        return ops.atan2(self.l22 * y1, self.l11 * y0 + self.l12 * y1)


#: The compiled subclass, registered by ``pixelpath.estimation._ekf_c`` (imported with the package).
COMPILED: list[type[EkfObserver]] = []

# the prior covariance of a new track (diagonal entries' positions in the 21-tuple)
_DIAG = (0, 6, 11, 15, 18, 20)
_PHI_ROW = (2, 7, 11, 12, 13, 14)  # p02, p12, p22, p23, p24, p25
_ACT = (18, 19, 20)  # p44, p45, p55: the actuator block, kept across restarts


class EkfObserver:
    """Batched EKF of ``n_robots`` unicycles in the image (the module docstring says what it does).

    Usage per camera frame at time ``t_s`` (the controller's clock): ``est = ekf.step(t_s,
    measured_px)``; then, once the command is decided, ``ekf.push_command(t_s, speed, turn)`` with
    the command actually sent. :meth:`correct` turns the command the controller wants into the one
    to send, given the estimated speed scale and turn bias.

    Parameters
    ----------
    model : ImageModel
        The controller's camera model.
    params : EkfParams
    dt_s : float
        The camera (and command) period [s], in ``(0, 10]``.
    n_robots : int
    latency_s : float
        Capture-to-arrival delay of the measurements [s], in ``[0, 10]``.
    reacquire_frames : int
        After this many consecutive gated detections the track restarts at the detection.

    Examples
    --------
    >>> from pixelpath.geometry import PinholeCamera
    >>> cam = PinholeCamera(1280, 720, focal_px=1000, height_m=3.0, tilt_deg=20)
    >>> model = ImageModel.from_ground_to_image(cam.ground_to_image, cam.principal)
    >>> ekf = EkfObserver(model, EkfParams(), dt_s=1 / 30)
    >>> x0, y0 = cam.ground_to_image.inverse.apply([640.0, 360.0])
    >>> for k in range(60):  # a robot driving at 0.2 m/s along the ground x axis, measured exactly
    ...     uv = cam.ground_to_image.apply([x0 + 0.2 * k / 30, y0])
    ...     est = ekf.step(k / 30, [uv])
    ...     ekf.push_command(k / 30, [0.2], [0.0])
    >>> bool(ekf.tracked[0]), round(float(ekf.speed_mps[0]), 3)
    (True, 0.2)
    """

    def __new__(cls, *args: Any, **kwargs: Any) -> EkfObserver:
        """The compiled form (:class:`~pixelpath.estimation._ekf_c.CEkfObserver`, registered in
        :data:`COMPILED` when the package is imported) when the compiled kernels are in use
        (:mod:`pixelpath._kernels`), else this Python form."""
        if cls is EkfObserver and ckernel() is not None and COMPILED:
            cls = COMPILED[0]
        return super().__new__(cls)

    def __init__(
        self,
        model: ImageModel,
        params: EkfParams | None = None,
        *,
        dt_s: float,
        n_robots: int = 1,
        latency_s: float = 0.0,
        reacquire_frames: int = 3,
    ) -> None:
        if not (isinstance(n_robots, int | np.integer) and 1 <= n_robots <= 1_000_000):
            raise ConfigError(f"observer: n_robots must be an integer >= 1, got {n_robots!r:.40}")
        try:
            dt = float(dt_s)
            lat = float(latency_s)
        except (TypeError, ValueError):
            dt = lat = math.nan
        if not (math.isfinite(dt) and 0.0 < dt <= 10.0):
            raise ConfigError(f"observer: dt_s must be in (0, 10] s, got {dt_s!r:.40}")
        if not (math.isfinite(lat) and 0.0 <= lat <= MAX_LATENCY_S):
            raise ConfigError(
                f"sensing.latency_s: must be in [0, {MAX_LATENCY_S:g}] s, got {latency_s!r:.40}"
            )
        if not (isinstance(reacquire_frames, int | np.integer) and 1 <= reacquire_frames <= 10_000):
            raise ConfigError(
                f"observer.reacquire_frames: must be an integer in [1, 10000], got "
                f"{reacquire_frames!r:.40}"
            )
        prm = params if params is not None else EkfParams()
        self.model = model
        self.params = prm
        self.dt_s = dt
        self.n_robots = int(n_robots)
        self.latency_s = lat
        self.reacquire_frames = int(reacquire_frames)
        self._geo = _Geometry(model)
        self._scalar = self.n_robots == 1
        self._ops = _SCALAR if self._scalar else _ARRAY
        self._a = 1.0 if prm.lag_s == 0.0 else -math.expm1(-dt / prm.lag_s)
        self._r = prm.meas_noise_px**2
        self._rh = prm.heading_noise_rad**2
        self._qp = prm.position_noise_px**2 / dt  # per second
        self._qk = prm.scale_walk_per_sqrt_s**2
        self._qb = prm.bias_walk_radps_per_sqrt_s**2
        self._sn2 = prm.speed_noise**2
        self._tn2 = prm.turn_noise_radps**2
        self._align2 = prm.align_px**2
        self.lead_s = prm.lead_periods * dt
        self._commands: deque[tuple[float, int, Any, Any]] = deque()  # (t, seq, speed, turn)
        self._seq = 0
        self._t_delayed: float | None = None
        self._reset_state()

    # ------------------------------------------------------------------ state
    def _prior(self) -> tuple[Any, ...]:
        prm = self.params
        n = 1 if self._scalar else self.n_robots
        vals = [0.0] * 21
        vals[0] = vals[6] = self._r
        vals[11] = math.pi**2
        vals[15] = 1e-4
        vals[18] = prm.scale_sigma**2
        vals[20] = prm.bias_sigma_radps**2
        if self._scalar:
            return tuple(vals)
        return tuple(np.full(n, x) for x in vals)

    def _reset_state(self) -> None:
        n = self.n_robots
        self._P = self._prior()
        if self._scalar:
            self._x: tuple[Any, ...] = (0.0, 0.0, 0.0, 0.0, 1.0, 0.0)
            self._cmd: tuple[Any, Any] = (0.0, 0.0)
            self._tracked: Any = False
            self._aligned: Any = False
            self._anchor: tuple[Any, Any] = (0.0, 0.0)
            self._misses: Any = 0
            self._last_t: Any = -math.inf
            self._gated: Any = False
        else:
            z = np.zeros(n)
            self._x = (z, z, z, z, np.ones(n), z)
            self._cmd = (z, z)
            self._tracked = np.zeros(n, dtype=bool)
            self._aligned = np.zeros(n, dtype=bool)
            self._anchor = (z, z)
            self._misses = np.zeros(n, dtype=np.int64)
            self._last_t = np.full(n, -np.inf)
            self._gated = np.zeros(n, dtype=bool)
        self._applied = 0  # the sequence number of the last command the delayed state has taken
        self._ahead1: tuple[float, float, float, float] = (0.0, 0.0, 0.0, 0.0)
        self._ahead_n = FlatState(np.zeros((n, 2)), np.zeros((n, 2)))

    def _arr(self, value: Any) -> FloatArray:
        return np.array([value], dtype=np.float64) if self._scalar else np.array(value, float)

    @property
    def position_px(self) -> FloatArray:
        """Filtered positions at the last capture time [px], ``(n_robots, 2)``."""
        return np.stack([self._arr(self._x[0]), self._arr(self._x[1])], axis=-1)

    @property
    def velocity_px_s(self) -> FloatArray:
        """Filtered image velocities at the last capture time [px/s], ``(n_robots, 2)``."""
        vu, vv = self._velocity(self._x, self._aligned)
        return np.stack([self._arr(vu), self._arr(vv)], axis=-1)

    @property
    def heading_rad(self) -> FloatArray:
        """Heading in the model's virtual ground frame [rad], ``(n_robots,)`` (0 until aligned)."""
        return self._arr(self._x[2])

    @property
    def speed_mps(self) -> FloatArray:
        """The speed being applied [m/s], ``(n_robots,)``."""
        return self._arr(self._x[3])

    @property
    def speed_scale(self) -> FloatArray:
        """Estimated speed scale ``k`` (driven / sent), ``(n_robots,)``."""
        return self._arr(self._x[4])

    @property
    def turn_bias_radps(self) -> FloatArray:
        """Estimated turn bias ``b`` (driven - sent) [rad/s], ``(n_robots,)``."""
        return self._arr(self._x[5])

    @property
    def covariance(self) -> FloatArray:
        """The covariance at the last capture time, ``(n_robots, 6, 6)`` (symmetric)."""
        p = np.stack([self._arr(e) for e in self._P], axis=-1)  # (R, 21)
        iu, ju = np.triu_indices(6)
        out = np.zeros((self.n_robots, 6, 6))
        out[:, iu, ju] = p
        out[:, ju, iu] = p
        return out

    @property
    def tracked(self) -> BoolArray:
        """Whether each robot has a state (seen, not dropped), ``(n_robots,)``."""
        return np.array([self._tracked]) if self._scalar else self._tracked.copy()

    @property
    def aligned(self) -> BoolArray:
        """Whether each robot's heading is known (it moved, or its marker heading was seen)."""
        return np.array([self._aligned]) if self._scalar else self._aligned.copy()

    @property
    def last_measurement_t_s(self) -> FloatArray:
        """Arrival time of each robot's last fused measurement (-inf: never), ``(n_robots,)``."""
        return np.array([self._last_t], dtype=np.float64) if self._scalar else self._last_t.copy()

    @property
    def gated(self) -> BoolArray:
        """Which robots' detections the last step rejected as outliers, ``(n_robots,)``."""
        return np.array([self._gated]) if self._scalar else self._gated.copy()

    def predicted(self) -> FlatState:
        """The state at the last capture without a new measurement (for gating detections)."""
        return FlatState(self.position_px, self.velocity_px_s)

    def state1(self) -> tuple[bool, float, float, float, float, float]:
        """One robot's ``(tracked, last measurement time, u, v, u_dot, v_dot)`` at the last capture."""
        vu, vv = self._velocity(self._x, self._aligned)
        return bool(self._tracked), float(self._last_t), self._x[0], self._x[1], vu, vv

    def _velocity(self, x: tuple[Any, ...], aligned: Any) -> tuple[Any, Any]:
        u, v, phi, nu = x[0], x[1], x[2], x[3]
        ops = self._ops
        j00, j01, j10, j11 = self._geo.jacobian(u, v)
        c, s = ops.cos(phi), ops.sin(phi)
        if self._scalar:
            if not aligned:
                return 0.0, 0.0
            return nu * (j00 * c + j01 * s), nu * (j10 * c + j11 * s)
        al = aligned * nu
        return al * (j00 * c + j01 * s), al * (j10 * c + j11 * s)

    # ------------------------------------------------------------------ commands
    def correct(self, speed_mps: ArrayLike, turn_radps: ArrayLike) -> tuple[FloatArray, FloatArray]:
        """The command to send so that the robot does ``(speed, turn)``: ``(speed / k, turn - b)``.

        A stop ``(0, 0)`` is sent as it is. ``(n_robots,)`` arrays in and out.
        """
        s = np.asarray(speed_mps, dtype=np.float64)
        w = np.asarray(turn_radps, dtype=np.float64)
        k, b = self.speed_scale, self.turn_bias_radps
        stop = (s == 0.0) & (w == 0.0)
        return np.where(stop, 0.0, s / k), np.where(stop, 0.0, w - b)

    def correct1(self, speed_mps: float, turn_radps: float) -> tuple[float, float]:
        """:meth:`correct` for one robot, on Python floats."""
        if speed_mps == 0.0 and turn_radps == 0.0:
            return 0.0, 0.0
        return speed_mps / self._x[4], turn_radps - self._x[5]

    def scale1(self) -> float:
        """:attr:`speed_scale` of an observer of one robot, as a Python float."""
        return float(self._x[4])

    def push_command(self, t_s: float, speed_mps: ArrayLike, turn_radps: ArrayLike) -> None:
        """The command sent at ``t_s`` (``(n_robots,)`` speeds [m/s] and turn rates [rad/s]).

        It holds until the next push. A robot's non-finite or absurd command is read as a stop.
        """
        t = _finite_time("push_command", t_s)
        try:
            s = np.asarray(speed_mps, dtype=np.float64).reshape(-1)
            w = np.asarray(turn_radps, dtype=np.float64).reshape(-1)
        except (TypeError, ValueError):
            raise ConfigError("observer.push_command: speed and turn must be numbers") from None
        if s.shape != (self.n_robots,) or w.shape != (self.n_robots,):
            raise ConfigError(
                f"observer.push_command: speed and turn must have shape ({self.n_robots},), got "
                f"{s.shape} and {w.shape}"
            )
        if self._scalar:
            self.push_command1(t, float(s[0]), float(w[0]))
            return
        ok = (np.abs(s) <= MAX_COMMAND_MPS) & (np.abs(w) <= MAX_COMMAND_RADPS)
        if not ok.all():
            s, w = np.where(ok, s, 0.0), np.where(ok, w, 0.0)
        self._append(t, s, w)

    def push_command1(self, t_s: float, speed_mps: float, turn_radps: float) -> None:
        """:meth:`push_command` for an observer of one robot, on Python floats."""
        if not (abs(speed_mps) <= MAX_COMMAND_MPS and abs(turn_radps) <= MAX_COMMAND_RADPS):
            speed_mps = turn_radps = 0.0
        self._append(t_s, speed_mps, turn_radps)

    def _append(self, t: float, s: Any, w: Any) -> None:
        self._seq += 1
        cmds = self._commands
        cmds.append((t, self._seq, s, w))
        horizon = t - self.latency_s - 2.0 * self.dt_s
        while len(cmds) > 1 and cmds[1][0] <= horizon:
            cmds.popleft()

    # ------------------------------------------------------------------ prediction
    def _piece(
        self,
        x: tuple[Any, ...],
        P: tuple[Any, ...] | None,
        cmd: tuple[Any, Any],
        a: float,
        tau: float,
        aligned: Any,
    ) -> tuple[tuple[Any, ...], tuple[Any, ...] | None]:
        """One piece: a command boundary (lag factor ``a``; 0 for none), then ``tau`` s of motion."""
        ops, geo = self._ops, self._geo
        u, v, phi, nu, k, b = x
        nuc, omc = cmd
        if ops.scalar:
            on: Any = 1.0 if (nuc != 0.0 or omc != 0.0) else 0.0
            al: Any = 1.0 if aligned else 0.0
        else:
            on = ((nuc != 0.0) | (omc != 0.0)).astype(np.float64)
            al = aligned.astype(np.float64)
        nu1 = nu + a * (k * nuc - nu)
        om = omc + on * b
        half = 0.5 * om * tau
        mid = phi + half
        cm, sm = ops.cos(mid), ops.sin(mid)
        chord = al * nu1 * tau * ops.sinc(half)
        w0, w1 = geo.to_ground(u, v)
        u1, v1 = geo.to_image(w0 + chord * cm, w1 + chord * sm)
        x1 = (u1, v1, phi + om * tau, nu1, k, b)
        if P is None:
            return x1, None
        j00, j01, j10, j11 = geo.jacobian(u, v)
        jeu, jev = j00 * cm + j01 * sm, j10 * cm + j11 * sm
        jpu, jpv = j01 * cm - j00 * sm, j11 * cm - j10 * sm
        qp = self._qp * tau
        if ops.scalar:
            if not aligned:  # position alone: the motion is noise of its size
                step2 = (nu1 * tau) ** 2 * 0.5 * (jeu**2 + jev**2 + jpu**2 + jpv**2)
                qp += step2
                jeu = jev = jpu = jpv = 0.0
        else:
            step2 = (nu1 * tau) ** 2 * 0.5 * (jeu**2 + jev**2 + jpu**2 + jpv**2)
            qp = qp + (1.0 - al) * step2
            jeu, jev, jpu, jpv = al * jeu, al * jev, al * jpu, al * jpv
        an = a * nuc  # squared as a product, as numpy squares arrays (the same floats both forms)
        qn = self._sn2 * (an * an) + _SPEED_FLOOR2 * tau
        qw = on * self._tn2 * tau * tau
        P1 = predict_cov(
            P, jeu, jev, jpu, jpv, nu1, tau, a, nuc, al * on, qn, qw, qp, self._qk * tau,
            self._qb * tau,
        )  # fmt: skip
        return x1, P1

    def _propagate(
        self,
        x: tuple[Any, ...],
        P: tuple[Any, ...] | None,
        cmd: tuple[Any, Any],
        applied: int,
        t0: float,
        t1: float,
        aligned: Any,
    ) -> tuple[tuple[Any, ...], tuple[Any, ...] | None, tuple[Any, Any], int]:
        """From t0 to t1 through the commands sent in between (those after ``applied``)."""
        cmds = self._commands
        if cmds and t1 > t0:  # the common cases, without the general walk below
            tj, sj, s, w = cmds[-1]
            if sj <= applied:  # no new command: the one in force holds
                x, P = self._piece(x, P, cmd, 0.0, t1 - t0, aligned)
                return x, P, cmd, applied
            if sj == applied + 1 and t0 <= tj < t1:  # one new command, sent since t0
                if tj > t0:
                    x, P = self._piece(x, P, cmd, 0.0, tj - t0, aligned)
                x, P = self._piece(x, P, (s, w), self._a, t1 - tj, aligned)
                return x, P, (s, w), sj
        t = t0
        a = 0.0
        for tj, sj, s, w in self._commands:
            if sj <= applied:
                continue
            if tj >= t1:
                break
            if tj > t or a > 0.0:
                x, P = self._piece(x, P, cmd, a, max(tj - t, 0.0), aligned)
                t = max(t, tj)
            cmd, applied, a = (s, w), sj, self._a
        if t1 > t or a > 0.0:
            x, P = self._piece(x, P, cmd, a, max(t1 - t, 0.0), aligned)
        return x, P, cmd, applied

    # ------------------------------------------------------------------ update
    def step(
        self, t_s: float, measured_px: ArrayLike, heading_img_rad: ArrayLike | None = None
    ) -> FlatState:
        """Fuse the detections that arrived at ``t_s`` and return the flat state at ``t_s``.

        Parameters
        ----------
        t_s : float
            Arrival time (the controller's clock), finite.
        measured_px : array_like, shape (n_robots, 2)
            Captured at ``t_s - latency_s``; NaN rows (or absurd ones) are missing detections.
        heading_img_rad : array_like, shape (n_robots,), optional
            The markers' image headings [rad]; NaN where not measured.

        Returns
        -------
        FlatState
            position_px, velocity_px_s ``(n_robots, 2)`` at ``t_s``; always finite.
        """
        t = _finite_time("step", t_s)
        try:
            y = np.asarray(measured_px, dtype=np.float64)
            h = (
                np.full(self.n_robots, np.nan)
                if heading_img_rad is None
                else np.asarray(heading_img_rad, dtype=np.float64).reshape(-1)
            )
        except (TypeError, ValueError):
            raise ConfigError(f"observer.step: must be numbers, got {measured_px!r:.60}") from None
        if y.shape != (self.n_robots, 2) or h.shape != (self.n_robots,):
            raise ConfigError(
                f"observer.step: measured_px must have shape ({self.n_robots}, 2) and the headings "
                f"({self.n_robots},), got {y.shape} and {h.shape}"
            )
        if self._scalar:
            (yu, yv), yh = y[0].tolist(), float(h[0])
            u, v, vu, vv = self.step1(t, yu, yv, yh)
            return FlatState(np.array([[u, v]]), np.array([[vu, vv]]))
        with np.errstate(all="ignore"):
            return self._step_n(t, y, h)

    def step1(
        self, t_s: float, u_px: float, v_px: float, heading_img_rad: float = _NAN
    ) -> tuple[float, float, float, float]:
        """:meth:`step` for one robot on Python floats: ``(u, v, u_dot, v_dot)`` at ``t_s``."""
        t = t_s
        t_cap = t - self.latency_s
        x, P, cmd, applied = self._x, self._P, self._cmd, self._applied
        td = self._t_delayed
        aligned, tracked = self._aligned, self._tracked
        if td is not None and t_cap > td:
            x, P, cmd, applied = self._propagate(x, P, cmd, applied, td, t_cap, aligned)  # type: ignore[assignment]
        self._t_delayed = t_cap
        used = gated = False
        prm = self.params
        if abs(u_px) + abs(v_px) <= MAX_MEASUREMENT_PX:
            restart = not tracked
            if tracked:
                iu, iv = u_px - x[0], v_px - x[1]
                s00, s01, s11 = P[0] + self._r, P[1], P[6] + self._r
                det = s00 * s11 - s01 * s01
                if det > 0.0:
                    i00, i01, i11 = s11 / det, -s01 / det, s00 / det
                    d2 = iu * iu * i00 + 2.0 * iu * iv * i01 + iv * iv * i11
                    if d2 <= prm.gate_chi2:
                        out = update_position(P, i00, i01, i11, iu, iv)
                        x = (x[0] + out[0], x[1] + out[1], x[2] + out[2], x[3] + out[3],
                             x[4] + out[4], x[5] + out[5])  # fmt: skip
                        P = out[6:]
                        self._misses = 0
                        used = True
                    else:
                        self._misses += 1
                        restart = self._misses >= self.reacquire_frames
                        gated = not restart
            if restart:
                x, P = self._restart1(x, P, u_px, v_px)
                aligned = False
                self._anchor = (u_px, v_px)
                self._misses = 0
                used = tracked = True
            if tracked and not aligned:
                du, dv = x[0] - self._anchor[0], x[1] - self._anchor[1]
                if du * du + dv * dv >= self._align2:
                    phi = self._geo.ground_direction(x[0], x[1], du, dv, _SCALAR)
                    if x[3] < 0.0:
                        phi += math.pi
                    var = 4.0 * self._r / (du * du + dv * dv) + 0.0025
                    x, P = _set_heading(x, P, phi, var)
                    aligned = True
        yh = heading_img_rad
        if tracked and yh - yh == 0.0:  # a finite heading measurement
            x, P, aligned = self._heading1(x, P, yh, aligned)
        if tracked:
            x = (x[0], x[1], _SCALAR.wrap(x[2]), x[3], _clip(x[4], SCALE_MIN, SCALE_MAX),
                 _clip(x[5], -MAX_BIAS_RADPS, MAX_BIAS_RADPS))  # fmt: skip
            if not _sane1(x, P):
                tracked = used = aligned = False
        if not tracked:
            k, b = x[4], x[5]
            ok = math.isfinite(k) and math.isfinite(b)
            x = (0.0, 0.0, 0.0, 0.0, k if ok else 1.0, b if ok else 0.0)
            P = self._prior()
        self._x, self._P, self._cmd, self._applied = x, P, cmd, applied
        self._tracked, self._aligned, self._gated = tracked, aligned, gated
        if used:
            self._last_t = t
        if self.latency_s > 0.0 and tracked:
            x, _, cmd, _ = self._propagate(x, None, cmd, applied, t_cap, t, aligned)
        vu, vv = self._velocity(x, aligned)
        if self.lead_s > 0.0:
            xa, _ = self._piece(x, None, cmd, 0.0, self.lead_s, aligned) if tracked else (x, None)
            au, av = self._velocity(xa, aligned)
            self._ahead1 = (xa[0], xa[1], au, av)
        else:
            self._ahead1 = (x[0], x[1], vu, vv)
        return x[0], x[1], vu, vv

    def ahead1(self) -> tuple[float, float, float, float]:
        """One robot's ``(u, v, u_dot, v_dot)`` ``lead_s`` after the last :meth:`step1`."""
        return self._ahead1

    @property
    def ahead(self) -> FlatState:
        """The flat state ``lead_s`` after the last step's time, under the command in force
        (``(n_robots, 2)`` each; the controller's input, see :attr:`EkfParams.lead_periods`)."""
        if self._scalar:
            u, v, vu, vv = self._ahead1
            return FlatState(np.array([[u, v]]), np.array([[vu, vv]]))
        return self._ahead_n

    def _restart1(
        self, x: tuple[Any, ...], P: tuple[Any, ...], u: float, v: float
    ) -> tuple[tuple[Any, ...], tuple[Any, ...]]:
        """A new track at (u, v), heading unknown; the actuator estimates are kept."""
        prior = list(self._prior())
        for i in _ACT:
            prior[i] = P[i]
        return (u, v, 0.0, x[3] if self._tracked else 0.0, x[4], x[5]), tuple(prior)

    def _heading1(
        self, x: tuple[Any, ...], P: tuple[Any, ...], yh: float, aligned: bool
    ) -> tuple[tuple[Any, ...], tuple[Any, ...], bool]:
        geo = self._geo
        if not aligned:
            phi = geo.ground_direction(x[0], x[1], math.cos(yh), math.sin(yh), _SCALAR)
            x, P = _set_heading(x, P, phi, 4.0 * self._rh)
            return x, P, True
        j00, j01, j10, j11 = geo.jacobian(x[0], x[1])
        c, s = math.cos(x[2]), math.sin(x[2])
        jeu, jev = j00 * c + j01 * s, j10 * c + j11 * s
        n2 = jeu * jeu + jev * jev
        if not n2 > 0.0:
            return x, P, aligned
        hphi = (j00 * j11 - j01 * j10) / n2
        innov = _SCALAR.wrap(yh - math.atan2(jev, jeu))
        sv = hphi * hphi * P[11] + self._rh
        if not sv > 0.0 or innov * innov / sv > self.params.gate_chi2:
            return x, P, aligned
        out = update_heading(P, hphi, 1.0 / sv, innov)
        x = tuple(xi + di for xi, di in zip(x, out[:6], strict=True))
        return x, out[6:], aligned

    # ------------------------------------------------------------------ many robots
    def _step_n(self, t: float, y: FloatArray, yh: FloatArray) -> FlatState:
        t_cap = t - self.latency_s
        x, P, cmd, applied = self._x, self._P, self._cmd, self._applied
        td = self._t_delayed
        aligned, tracked = self._aligned, self._tracked
        if td is not None and t_cap > td:
            x, P, cmd, applied = self._propagate(x, P, cmd, applied, td, t_cap, aligned)  # type: ignore[assignment]
        self._t_delayed = t_cap
        assert P is not None
        prm = self.params
        yu, yv = y[:, 0], y[:, 1]
        have = np.abs(yu) + np.abs(yv) <= MAX_MEASUREMENT_PX
        iu, iv = yu - x[0], yv - x[1]
        s00, s01, s11 = P[0] + self._r, P[1], P[6] + self._r
        det = s00 * s11 - s01 * s01
        pd = det > 0.0
        i00, i01, i11 = s11 / det, -s01 / det, s00 / det
        d2 = iu * iu * i00 + 2.0 * iu * iv * i01 + iv * iv * i11
        inside = d2 <= prm.gate_chi2
        fuse = have & tracked & pd & inside
        outlier = have & tracked & pd & ~inside
        misses = np.where(outlier, self._misses + 1, np.where(fuse, 0, self._misses))
        restart = have & (~tracked | (misses >= self.reacquire_frames))
        gated = outlier & ~restart
        out = update_position(
            P, np.where(fuse, i00, 0.0), np.where(fuse, i01, 0.0), np.where(fuse, i11, 0.0),
            np.where(fuse, iu, 0.0), np.where(fuse, iv, 0.0),
        )  # fmt: skip
        x = tuple(xi + np.where(fuse, di, 0.0) for xi, di in zip(x, out[:6], strict=True))
        P = tuple(np.where(fuse, pn, po) for pn, po in zip(out[6:], P, strict=True))
        if restart.any():
            prior = self._prior()
            P = tuple(P[i] if i in _ACT else np.where(restart, prior[i], P[i]) for i in range(21))
            x = (
                np.where(restart, yu, x[0]),
                np.where(restart, yv, x[1]),
                np.where(restart, 0.0, x[2]),
                np.where(restart & ~tracked, 0.0, x[3]),
                x[4],
                x[5],
            )
            aligned = aligned & ~restart
            self._anchor = (np.where(restart, yu, self._anchor[0]),
                            np.where(restart, yv, self._anchor[1]))  # fmt: skip
            misses = np.where(restart, 0, misses)
        used = fuse | restart
        tracked = tracked | restart
        # heading from the motion
        du, dv = x[0] - self._anchor[0], x[1] - self._anchor[1]
        r2 = du * du + dv * dv
        start = tracked & ~aligned & (r2 >= self._align2)
        if start.any():
            phi = self._geo.ground_direction(x[0], x[1], du, dv, _ARRAY)
            phi = np.where(x[3] < 0.0, phi + math.pi, phi)
            var = 4.0 * self._r / np.where(start, r2, 1.0) + 0.0025
            x, P = _set_heading_n(x, P, phi, var, start)
            aligned = aligned | start
        # heading from the marker
        hv = tracked & np.isfinite(yh)
        if hv.any():
            x, P, aligned = self._heading_n(x, P, yh, aligned, hv)
        x = (x[0], x[1], _ARRAY.wrap(x[2]), x[3], np.clip(x[4], SCALE_MIN, SCALE_MAX),
             np.clip(x[5], -MAX_BIAS_RADPS, MAX_BIAS_RADPS))  # fmt: skip
        sane = tracked & _sane_n(x, P)
        if not sane.all():
            drop = ~sane
            prior = self._prior()
            k_ok = np.isfinite(x[4]) & np.isfinite(x[5])
            x = (
                np.where(drop, 0.0, x[0]),
                np.where(drop, 0.0, x[1]),
                np.where(drop, 0.0, x[2]),
                np.where(drop, 0.0, x[3]),
                np.where(drop & ~k_ok, 1.0, x[4]),
                np.where(drop & ~k_ok, 0.0, x[5]),
            )
            P = tuple(np.where(drop, pr, pi) for pr, pi in zip(prior, P, strict=True))
            tracked, aligned, used = sane, aligned & sane, used & sane
        self._x, self._P, self._cmd, self._applied = x, P, cmd, applied
        self._tracked, self._aligned, self._gated, self._misses = tracked, aligned, gated, misses
        self._last_t = np.where(used, t, self._last_t)
        if self.latency_s > 0.0:
            x, _, cmd, _ = self._propagate(x, None, cmd, applied, t_cap, t, aligned)
        vu, vv = self._velocity(x, aligned)
        now = FlatState(np.stack([x[0], x[1]], axis=-1), np.stack([vu, vv], axis=-1))
        if self.lead_s > 0.0:
            xa, _ = self._piece(x, None, cmd, 0.0, self.lead_s, aligned)
            au, av = self._velocity(xa, aligned)
            keep = tracked[:, None]
            self._ahead_n = FlatState(
                np.where(keep, np.stack([xa[0], xa[1]], axis=-1), now.position_px),
                np.where(keep, np.stack([au, av], axis=-1), now.velocity_px_s),
            )
        else:
            self._ahead_n = now
        return now

    def _heading_n(
        self,
        x: tuple[Any, ...],
        P: tuple[Any, ...],
        yh: FloatArray,
        aligned: BoolArray,
        hv: BoolArray,
    ) -> tuple[tuple[Any, ...], tuple[Any, ...], BoolArray]:
        geo = self._geo
        first = hv & ~aligned
        if first.any():
            phi = geo.ground_direction(x[0], x[1], np.cos(yh), np.sin(yh), _ARRAY)
            x, P = _set_heading_n(x, P, phi, np.full(len(yh), 4.0 * self._rh), first)
        upd = hv & aligned
        if upd.any():
            j00, j01, j10, j11 = geo.jacobian(x[0], x[1])
            c, s = np.cos(x[2]), np.sin(x[2])
            jeu, jev = j00 * c + j01 * s, j10 * c + j11 * s
            n2 = jeu * jeu + jev * jev
            hphi = (j00 * j11 - j01 * j10) / n2
            innov = _ARRAY.wrap(yh - np.arctan2(jev, jeu))
            sv = hphi * hphi * P[11] + self._rh
            ok = upd & (n2 > 0.0) & (sv > 0.0) & (innov * innov / sv <= self.params.gate_chi2)
            out = update_heading(
                P, np.where(ok, hphi, 0.0), np.where(ok, 1.0 / sv, 0.0), np.where(ok, innov, 0.0)
            )
            x = tuple(xi + np.where(ok, di, 0.0) for xi, di in zip(x, out[:6], strict=True))
            P = tuple(np.where(ok, pn, po) for pn, po in zip(out[6:], P, strict=True))
        return x, P, aligned | first


def _clip(x: float, lo: float, hi: float) -> float:
    return lo if x < lo else hi if x > hi else x


def _set_heading(
    x: tuple[Any, ...], P: tuple[Any, ...], phi: float, var: float
) -> tuple[tuple[Any, ...], tuple[Any, ...]]:
    """Heading set to ``phi`` with variance ``var``, uncorrelated with the rest."""
    p = list(P)
    for i in _PHI_ROW:
        p[i] = 0.0
    p[11] = var
    return (x[0], x[1], phi, x[3], x[4], x[5]), tuple(p)


def _set_heading_n(
    x: tuple[Any, ...], P: tuple[Any, ...], phi: Any, var: Any, which: BoolArray
) -> tuple[tuple[Any, ...], tuple[Any, ...]]:
    p = list(P)
    for i in _PHI_ROW:
        p[i] = np.where(which, 0.0, p[i])
    p[11] = np.where(which, var, p[11])
    return (x[0], x[1], np.where(which, phi, x[2]), x[3], x[4], x[5]), tuple(p)


def _sane1(x: tuple[Any, ...], P: tuple[Any, ...]) -> bool:
    if not (abs(x[0]) + abs(x[1]) <= MAX_MEASUREMENT_PX and abs(x[3]) <= MAX_COMMAND_MPS):
        return False
    if not (-10.0 <= x[2] <= 10.0):
        return False
    m = MAX_VARIANCE
    if not (0.0 <= P[0] <= m and 0.0 <= P[6] <= m and 0.0 <= P[11] <= m and 0.0 <= P[15] <= m
            and 0.0 <= P[18] <= m and 0.0 <= P[20] <= m):  # fmt: skip
        return False
    total = sum(P)
    return bool(total - total == 0.0)  # False for NaN and inf (also inf - inf); diagonal bounded


def _sane_n(x: tuple[Any, ...], P: tuple[Any, ...]) -> BoolArray:
    ok = (np.abs(x[0]) + np.abs(x[1]) <= MAX_MEASUREMENT_PX) & (np.abs(x[3]) <= MAX_COMMAND_MPS)
    ok &= np.abs(x[2]) <= 10.0
    for i in _DIAG:
        ok &= (P[i] >= 0.0) & (P[i] <= MAX_VARIANCE)
    total = np.stack(P).sum(axis=0)
    ok &= total - total == 0.0  # as _sane1: False for NaN and inf
    return np.asarray(ok)


def _finite_time(name: str, t_s: float) -> float:
    try:
        t = float(t_s)
    except (TypeError, ValueError):
        t = math.nan
    if not math.isfinite(t):
        raise ConfigError(f"observer.{name}: t_s must be a finite time [s], got {t_s!r:.40}")
    return t
