"""Calibration of the limited parameters from the robot's own motion (docs/math.md §7).

Data: the image track of the robot's axle centre and the commands ``(speed_mps, turn_radps)`` it was
driven with. Unknowns: ``theta = (l11, l12, l22, p1, p2)`` in normalised image coordinates
``c_n = (c_px - center_px) / scale_px``. With ``w(c; theta) = pi(N(theta) c_n)`` (the virtual ground
frame) and ``w_odo`` the pose dead-reckoned from the commands in the robot's own frame, the residuals
are the gauge-invariant *pairwise odometry distances* (docs/math.md §7 (b))

    r_ij = ||w(c_i) - w(c_j)|| - ||w_odo_i - w_odo_j||,     lag_min <= j - i <= lag_max,

solved by robust nonlinear least squares (``scipy.optimize.least_squares``, method "trf",
``x_scale="jac"``, soft-L1 loss by default). Pairs shorter than a third of the window are left out:
the norm of a short noisy chord is biased upwards by about ``sigma^2 / (2 ||chord||)``, which would
bias the scale.

The cost is exactly invariant under ``l22 -> -l22`` (a mirror of the virtual ground), so the mirror
bit is fixed separately: from the commanded turns (``sign(l22) = sign(omega) sign(c_dot x c_ddot)``,
because ``omega = det Q (c_dot x c_ddot) / ||Q c_dot||^2`` and ``sign det Q = sign(l11 l22)``), or, if the
track has no turns, from the camera convention (a camera looking down with v pointing down sees the
ground mirrored: ``l22 < 0``).

See docs/calibration.md for the method, the choices and the measured accuracy.
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass
from typing import Literal

import numpy as np
from numpy.typing import ArrayLike, NDArray

from pixelpath._types import FloatArray, IntArray
from pixelpath.calibration.result import (
    WORK_AREA_FRACTION,
    Calibration,
    MirrorSource,
    check_common_arguments,
    predicted_speed_map_error,
)
from pixelpath.errors import CalibrationError, ConfigError
from pixelpath.geometry.image_model import ImageModel
from pixelpath.kinematics import integrate_commands

__all__ = ["MotionTrack", "calibrate_motion", "dead_reckon"]


Initial = Literal["fronto", "linear", "auto"]
Loss = Literal["linear", "soft_l1", "huber", "cauchy", "arctan"]
TurnSignSource = Literal["auto", "turns", "convention"]
_LOSSES = ("linear", "soft_l1", "huber", "cauchy", "arctan")

#: Plausibility bounds (issue 9 §5): median frame interval [s] (1 Hz to 10 kHz cameras); image
#: turning per radian of commanded turning; metres per pixel at the image centre (a 1280 px image
#: 0.13 m to 128 m wide); commanded speeds [m/s] and turn rates [rad/s] (those of RobotLimits).
FRAME_INTERVAL_RANGE_S = (1e-4, 1.0)
TURN_CONSISTENCY_RANGE = (0.75, 4.0 / 3.0)
METRES_PER_PIXEL_RANGE = (1e-4, 0.1)
MAX_SPEED_MPS = 20.0
MAX_TURN_RADPS = 100.0
#: Longest accepted pair window [s].
MAX_WINDOW_S = 60.0

_EXCITE = "drive an excitation manoeuvre (pixelpath.calibration.excitation_manoeuvre)"


@dataclass(frozen=True, slots=True, eq=False)
class MotionTrack:
    """An image track of one robot with the commands it was driven with.

    Attributes
    ----------
    t_s : ndarray, shape (K,)
        Sample times [s], strictly increasing.
    position_px : ndarray, shape (K, 2)
        Detected image position of the axle centre [px]; a row of NaN where the robot was not
        detected.
    speed_mps : ndarray, shape (K,)
        Commanded speed [m/s] applied from row k to row k + 1 (the last row is not used).
    turn_radps : ndarray, shape (K,)
        Commanded turn rate [rad/s], counter-clockwise positive in the robot's (right-handed) frame,
        applied from row k to row k + 1.
    """

    t_s: FloatArray
    position_px: FloatArray
    speed_mps: FloatArray
    turn_radps: FloatArray

    def __post_init__(self) -> None:
        t = np.array(self.t_s, dtype=np.float64)
        pos = np.array(self.position_px, dtype=np.float64)
        v = np.array(self.speed_mps, dtype=np.float64)
        w = np.array(self.turn_radps, dtype=np.float64)
        if t.ndim != 1:
            raise ConfigError(f"motion track: t_s must have shape (K,), got {t.shape}")
        k = t.shape[0]
        if pos.shape != (k, 2):
            raise ConfigError(
                f"motion track: position_px must have shape ({k}, 2), got {pos.shape}"
            )
        for name, arr in (("speed_mps", v), ("turn_radps", w)):
            if arr.shape != (k,):
                raise ConfigError(f"motion track: {name} must have shape ({k},), got {arr.shape}")
            bad = np.flatnonzero(~np.isfinite(arr))
            if bad.size:
                raise ConfigError(
                    f"motion track: {name}[{bad[0]}] must be a finite number, got {arr[bad[0]]}"
                )
        bad = np.flatnonzero(~np.isfinite(t))
        if bad.size:
            raise ConfigError(
                f"motion track: t_s[{bad[0]}] must be a finite number, got {t[bad[0]]}"
            )
        step = np.flatnonzero(np.diff(t) <= 0)
        if step.size:
            i = int(step[0]) + 1
            raise ConfigError(
                f"motion track: t_s must increase strictly, got t_s[{i}] = {t[i]} after {t[i - 1]}"
            )
        nan = np.isnan(pos)
        half = np.flatnonzero(nan[:, 0] != nan[:, 1])
        if half.size:
            raise ConfigError(
                f"motion track: position_px[{half[0]}] has one NaN coordinate; "
                "mark a missing detection with NaN in both"
            )
        inf = np.flatnonzero(np.isinf(pos).any(axis=1))
        if inf.size:
            raise ConfigError(f"motion track: position_px[{inf[0]}] is infinite")
        for name, arr in (("t_s", t), ("position_px", pos), ("speed_mps", v), ("turn_radps", w)):
            arr.flags.writeable = False
            object.__setattr__(self, name, arr)

    @property
    def valid(self) -> NDArray[np.bool_]:
        """Rows with a detection, shape (K,)."""
        return np.asarray(np.isfinite(self.position_px[:, 0]))

    @property
    def duration_s(self) -> float:
        """``t_s[-1] - t_s[0]`` (0 for fewer than two rows)."""
        return float(self.t_s[-1] - self.t_s[0]) if self.t_s.shape[0] > 1 else 0.0

    def __len__(self) -> int:
        return int(self.t_s.shape[0])


def dead_reckon(track: MotionTrack) -> FloatArray:
    """Poses ``[x_m, y_m, heading_rad]`` integrated exactly from the commands, shape (K, 3).

    The robot's own frame: pose 0 is ``(0, 0, 0)``; command k is held from ``t_s[k]`` to
    ``t_s[k + 1]`` (exact unicycle under a zero-order hold, :mod:`pixelpath.kinematics`).
    """
    return integrate_commands(
        np.zeros(3), track.speed_mps[:-1], track.turn_radps[:-1], np.diff(track.t_s)
    )


# --------------------------------------------------------------------------- the model
def _ground(theta: FloatArray, cn: FloatArray) -> tuple[FloatArray, FloatArray]:
    """Virtual ground points ``pi(N c_n)`` (M, 2) and their Jacobian wrt theta (M, 2, 5)."""
    l11, l12, l22, p1, p2 = theta
    u, v = cn[:, 0], cn[:, 1]
    d = 1.0 + p1 * u + p2 * v
    x = (l11 * u + l12 * v) / d
    y = l22 * v / d
    zero = np.zeros_like(u)
    jx = np.stack([u / d, v / d, zero, -x * u / d, -x * v / d], axis=-1)
    jy = np.stack([zero, zero, v / d, -y * u / d, -y * v / d], axis=-1)
    return np.stack([x, y], axis=-1), np.stack([jx, jy], axis=-2)


@dataclass(frozen=True, slots=True)
class _Problem:
    cn: FloatArray  # (M, 2) normalised valid positions
    row: IntArray  # (M,) their track rows
    first: IntArray  # (P,) index into cn
    second: IntArray  # (P,)
    target_m: FloatArray  # (P,) odometry distances
    first_row: IntArray  # (P,) track rows of the two samples
    second_row: IntArray

    def residuals(self, theta: FloatArray) -> FloatArray:
        w, _ = _ground(theta, self.cn)
        return np.asarray(np.linalg.norm(w[self.first] - w[self.second], axis=-1) - self.target_m)

    def jacobian(self, theta: FloatArray) -> FloatArray:
        w, jw = _ground(theta, self.cn)
        diff = w[self.first] - w[self.second]
        dist = np.linalg.norm(diff, axis=-1)
        unit = diff / np.maximum(dist, 1e-300)[:, None]
        dj = jw[self.first] - jw[self.second]
        return np.asarray(unit[:, 0, None] * dj[:, 0, :] + unit[:, 1, None] * dj[:, 1, :])


# --------------------------------------------------------------------------- checks
def _direction_clusters(
    angles: FloatArray, weights: FloatArray, tol: float
) -> list[tuple[float, float]]:
    """Group motion directions (mod pi) into clusters separated by gaps > tol.

    Returns (mass fraction, angular extent) per cluster.
    """
    order = np.argsort(angles)
    a = angles[order]
    wt = weights[order]
    gaps = np.diff(np.concatenate([a, [a[0] + np.pi]]))
    big = np.flatnonzero(gaps > tol)
    if big.size == 0:
        return [(1.0, np.pi)]
    total = float(wt.sum())
    clusters = []
    # rotate so that a cluster starts right after the first big gap
    start = int(big[0]) + 1
    idx = np.roll(np.arange(a.size), -start)
    a_r = np.unwrap(a[idx] * 2.0) / 2.0
    w_r = wt[idx]
    g_r = np.diff(a_r) > tol
    bounds = np.concatenate([[0], np.flatnonzero(g_r) + 1, [a.size]])
    for lo, hi in itertools.pairwise(bounds):
        clusters.append((float(w_r[lo:hi].sum()) / total, float(a_r[hi - 1] - a_r[lo])))
    return clusters


def _check_data(
    track: MotionTrack, odo: FloatArray, *, min_duration_s: float, min_valid_samples: int
) -> None:
    """Refuse data that cannot determine theta, with a message that says what motion to add."""
    k = len(track)
    valid = track.valid
    n_valid = int(valid.sum())
    if k == 0 or n_valid == 0:
        raise CalibrationError(
            "no detections: the robot was never found in the image; check the detector and that the "
            "robot is in view, then record again"
        )
    if track.duration_s < min_duration_s:
        raise CalibrationError(
            f"track too short: {track.duration_s:.1f} s, need at least {min_duration_s:g} s; "
            f"{_EXCITE} for about 30 s"
        )
    if n_valid < min_valid_samples:
        raise CalibrationError(
            f"too few detections: {n_valid} of {k} rows, need at least {min_valid_samples}; keep the "
            f"robot in view and detected, or record longer"
        )
    dt = np.diff(track.t_s)
    step = np.abs(track.speed_mps[:-1]) * dt
    travelled = float(step.sum())
    pos = track.position_px[valid]
    extent = float(np.linalg.norm(pos.max(axis=0) - pos.min(axis=0)))
    if travelled < 0.2 or extent < 20.0:
        raise CalibrationError(
            f"the robot barely moved (commanded distance {travelled:.3f} m, image extent "
            f"{extent:.1f} px; need >= 0.2 m and >= 20 px); {_EXCITE} across the view"
        )
    # directions of motion (mod pi) of the moving steps, weighted by distance
    moving = (step > 1e-9) & valid[:-1] & valid[1:]
    heading_mid = odo[:-1, 2] + 0.5 * track.turn_radps[:-1] * dt
    ang = np.mod(heading_mid[moving], np.pi)
    clusters = _direction_clusters(ang, step[moving], np.deg2rad(3.0))
    significant = [c for c in clusters if c[0] >= 0.02]
    curved = any(ext >= np.deg2rad(15.0) for _, ext in significant)
    if curved or len(significant) >= 2:
        return  # two directions are enough if pairs span the turns; the rank check decides
    centred = pos - pos.mean(axis=0)
    sv = np.linalg.svd(centred, compute_uv=False)
    if sv[1] < 0.01 * sv[0]:
        raise CalibrationError(
            "all motion was along one straight line; drive at least three non-parallel "
            f"segments or an arc ({_EXCITE})"
        )
    raise CalibrationError(
        "all motion was along parallel lines (one direction); drive at least three "
        f"non-parallel segments or an arc ({_EXCITE})"
    )


def _check_units(track: MotionTrack) -> None:
    """Refuse a time axis that no camera has (a median frame interval outside [1e-4, 1] s: t_s in
    milliseconds, microseconds, or scaled) and commands no robot has (speeds in cm/s, turns in
    deg/s)."""
    if len(track) < 2:
        return
    for name, values, hi, unit in (
        ("speed_mps", track.speed_mps, MAX_SPEED_MPS, "m/s"),
        ("turn_radps", track.turn_radps, MAX_TURN_RADPS, "rad/s"),
    ):
        worst = int(np.argmax(np.abs(values)))
        if abs(values[worst]) > hi:
            raise CalibrationError(
                f"implausible commands: {name}[{worst}] = {values[worst]:.4g}, expected at most "
                f"{hi:g} {unit}; {name} must be in {unit}"
            )
    dt_med = float(np.median(np.diff(track.t_s)))
    lo, hi = FRAME_INTERVAL_RANGE_S
    if not lo <= dt_med <= hi:
        raise CalibrationError(
            f"implausible time stamps: the median interval between rows is {dt_med:.4g} s (a camera "
            f"at {1.0 / dt_med:.4g} Hz), expected {lo:g} to {hi:g} s; t_s must be in seconds"
        )


def _wrap(angle: FloatArray) -> FloatArray:
    return np.asarray((angle + np.pi) % (2.0 * np.pi) - np.pi)


def _turn_consistency(
    track: MotionTrack, odo: FloatArray, theta: FloatArray, center: FloatArray, scale_px: float
) -> tuple[float, float]:
    """How much the image track turns per radian of commanded turning, and how much was commanded.

    Chords of ``L`` rows of the fitted virtual-ground track and of the dead-reckoned track
    (``L`` such that the commanded turn over a chord stays below 0.5 rad); the change of chord
    direction between consecutive chords, image ``a_i`` against odometry ``b_i``, over moving
    chords. Returns the least-squares slope ``sum a b / sum b^2`` (1 for consistent data: the
    turning seen does not depend on the unknown scale; ``1 / f`` if ``t_s`` was multiplied by
    ``f``) and ``sum |b|`` [rad].
    """
    n = len(track)
    dt_med = float(np.median(np.diff(track.t_s)))
    w_max = float(np.max(np.abs(track.turn_radps))) if n else 0.0
    lag = int(max(1, min(n // 4, np.floor(0.5 / max(w_max * dt_med, 1e-12)))))
    valid = track.valid
    w = np.full((n, 2), np.nan)
    w[valid] = _ground(theta, (track.position_px[valid] - center) / scale_px)[0]
    k = np.arange(max(n - 2 * lag, 0))
    a, b, c = k, k + lag, k + 2 * lag
    ok = valid[a] & valid[b] & valid[c]
    o1, o2 = odo[b, :2] - odo[a, :2], odo[c, :2] - odo[b, :2]
    n1, n2 = np.hypot(o1[:, 0], o1[:, 1]), np.hypot(o2[:, 0], o2[:, 1])
    lengths = np.concatenate([n1, n2])
    if not np.any(lengths > 0):
        return 1.0, 0.0
    moving = 0.3 * float(np.median(lengths[lengths > 0]))
    ok &= (n1 >= moving) & (n2 >= moving)
    if not ok.any():
        return 1.0, 0.0
    i1, i2 = w[b] - w[a], w[c] - w[b]
    turn_img = _wrap(np.arctan2(i2[ok, 1], i2[ok, 0]) - np.arctan2(i1[ok, 1], i1[ok, 0]))
    turn_odo = _wrap(np.arctan2(o2[ok, 1], o2[ok, 0]) - np.arctan2(o1[ok, 1], o1[ok, 0]))
    total = float(np.sum(np.abs(turn_odo)))
    if total <= 0.0:
        return 1.0, 0.0
    return float(turn_img @ turn_odo / (turn_odo @ turn_odo)), total


def _check_plausible(
    track: MotionTrack,
    odo: FloatArray,
    model: ImageModel,
    center: FloatArray,
    scale_px: float,
    *,
    trust_turn_sign: bool,
) -> None:
    """Refuse a fit that the data contradict: commanded turns that the image track does not make
    (wrong time units, a time axis scaled, turn rates in deg/s), or a physically absurd scale.

    Without ``trust_turn_sign`` (the mirror bit from the convention) only the magnitude of the
    turning is compared."""
    slope, total = _turn_consistency(track, odo, model.theta, center, scale_px)
    if not trust_turn_sign:
        slope = abs(slope)
    lo, hi = TURN_CONSISTENCY_RANGE
    if total >= 1.0 and not lo <= slope <= hi:
        raise CalibrationError(
            f"the commands do not match the image track: it turns {slope:.2f} rad per radian of "
            f"commanded turning (expected {lo:.2f} to {hi:.2f}); check that t_s is in seconds and "
            "turn_radps in rad/s, counter-clockwise positive"
        )
    m_per_px = float(model.speed_scale(center))
    lo, hi = METRES_PER_PIXEL_RANGE
    if not lo <= m_per_px <= hi:
        raise CalibrationError(
            f"implausible scale: {m_per_px:.3g} m per pixel at the image centre (expected {lo:g} to "
            f"{hi:g}); check that speed_mps is in m/s and t_s in seconds"
        )


def _turn_sign(track: MotionTrack, odo: FloatArray, lag: int) -> tuple[float, float]:
    """Evidence for sign(l22) from the turns: ``(vote, turn)``.

    For every row k with detections ``lag`` rows before and after, the sign of the image curvature is
    that of ``cross(c_k - c_{k-m}, c_{k+m} - c_k)`` and the commanded turn is the odometry heading
    change over the same rows. Rows count where both chords are at least 10 px long (the robot moves)
    and their directions differ by more than ~3 degrees. ``vote`` in [-1, 1] is the turn-weighted
    mean agreement (``sign(l22) = sign(vote)``); ``turn`` is the clear turning it rests on [rad].
    """
    pos = track.position_px
    k = len(track)
    if k <= 2 * lag:
        return 0.0, 0.0
    a = pos[lag:-lag] - pos[: -2 * lag]
    b = pos[2 * lag :] - pos[lag:-lag]
    cross = a[:, 0] * b[:, 1] - a[:, 1] * b[:, 0]
    turn = odo[2 * lag :, 2] - odo[: -2 * lag, 2]
    na, nb = np.linalg.norm(a, axis=1), np.linalg.norm(b, axis=1)
    ok = np.isfinite(cross) & (na >= 10.0) & (nb >= 10.0)
    sin_angle = np.where(ok, cross / np.where(ok, na * nb, 1.0), 0.0)
    clear = ok & (np.abs(sin_angle) > 0.05) & (np.abs(turn) > 0.05)
    if not np.any(clear):
        return 0.0, 0.0
    weight = np.abs(turn[clear])
    vote = float(np.sum(np.sign(turn[clear]) * np.sign(sin_angle[clear]) * weight) / weight.sum())
    # every turn is seen by about 2 lag overlapping windows
    return vote, float(weight.sum() / (2 * lag))


# --------------------------------------------------------------------------- initial guesses
def _fronto_guess(prob: _Problem, sign: float) -> FloatArray:
    """theta0 = (s, 0, sign s, 0, 0) with s = median(odometry distance / normalised image distance)."""
    dn = np.linalg.norm(prob.cn[prob.first] - prob.cn[prob.second], axis=-1)
    ok = dn > 0
    s = float(np.median(prob.target_m[ok] / dn[ok]))
    return np.array([s, 0.0, sign * s, 0.0, 0.0])


def _linear_guess(
    track: MotionTrack, odo: FloatArray, cn_all: FloatArray, prob: _Problem, lag: int
) -> FloatArray | None:
    """The linear method of docs/math.md §1: ``(-v_dot, u_dot) M(c) G_12 e(phi) = 0`` for G_12 up to scale.

    Tangents are central chords over ``lag`` rows, headings come from the odometry (any SE(2) gauge
    is absorbed by G_12). Returns None when the system is degenerate.
    """
    k = len(track)
    if k <= 2 * lag:
        return None
    idx = np.arange(lag, k - lag)
    tangent = cn_all[idx + lag] - cn_all[idx - lag]
    c = cn_all[idx]
    moving = np.abs(track.speed_mps[idx]) > 1e-6
    ok = np.all(np.isfinite(tangent), axis=1) & np.all(np.isfinite(c), axis=1) & moving
    ok &= np.linalg.norm(tangent, axis=1) > 0
    if ok.sum() < 10:
        return None
    tangent, c, phi = tangent[ok], c[ok], odo[idx[ok], 2]
    tangent = tangent / np.linalg.norm(tangent, axis=1)[:, None]
    n = np.stack([-tangent[:, 1], tangent[:, 0]], axis=-1)
    a = np.stack([n[:, 0], n[:, 1], -(n[:, 0] * c[:, 0] + n[:, 1] * c[:, 1])], axis=-1)
    e = np.stack([np.cos(phi), np.sin(phi)], axis=-1)
    rows = (a[:, :, None] * e[:, None, :]).reshape(-1, 6)
    _, sv, vt = np.linalg.svd(rows, full_matrices=False)
    if sv[-2] < 1e-9 * sv[0]:
        return None
    g12 = vt[-1].reshape(3, 2)
    h3 = np.cross(g12[:, 0], g12[:, 1])
    if abs(h3[2]) < 1e-12 * np.linalg.norm(h3):
        return None
    p = h3[:2] / h3[2]
    # J(c) ~ (h3 . c) M(c) G12 up to a scalar; fix the sign from the direction of travel
    cc = np.concatenate([c, np.ones((c.shape[0], 1))], axis=1)
    mg = np.stack(
        [g12[0] - c[:, 0, None] * g12[2], g12[1] - c[:, 1, None] * g12[2]], axis=-2
    )  # (n, 2, 2)
    je = (cc @ h3)[:, None] * np.einsum("nij,nj->ni", mg, e)
    sgn = np.sign(np.sum(je * tangent * np.sign(track.speed_mps[idx[ok]])[:, None]))
    j0 = h3[2] * g12[:2, :] * (sgn if sgn != 0 else 1.0)  # J at c = 0 (up to a positive scalar)
    if abs(np.linalg.det(j0)) < 1e-300:
        return None
    q0 = np.linalg.inv(j0)
    l11 = float(np.hypot(q0[0, 0], q0[1, 0]))
    cos, sin = q0[0, 0] / l11, q0[1, 0] / l11
    lmat = np.array([[cos, sin], [-sin, cos]]) @ q0
    theta = np.array([l11, lmat[0, 1], lmat[1, 1], p[0], p[1]])
    # overall metric scale from the odometry distances
    w, _ = _ground(theta, prob.cn)
    dist = np.linalg.norm(w[prob.first] - w[prob.second], axis=-1)
    good = dist > 0
    if not np.any(good):
        return None
    scale = float(np.median(prob.target_m[good] / dist[good]))
    theta[:3] *= scale
    # the depth factor must stay positive over the data
    d = 1.0 + prob.cn @ theta[3:]
    if not np.all(np.isfinite(theta)) or np.any(d <= 0):
        return None
    return theta


# --------------------------------------------------------------------------- solving
def _soft_scale(r: FloatArray) -> float:
    """Robust residual scale: 2.5 x 1.4826 x MAD, floored to stay positive on exact data."""
    mad = float(np.median(np.abs(r - np.median(r))))
    return max(2.5 * 1.4826 * mad, 1e-9)


def _solve(prob: _Problem, theta0: FloatArray, loss: Loss) -> tuple[FloatArray, float]:
    """Two-stage robust solve: the loss scale from the start residuals, then re-estimated."""
    # imported here: scipy.optimize pulls in threading and sockets, which the core never loads
    from scipy.optimize import least_squares

    theta = theta0.copy()
    for _ in range(2):
        f_scale = _soft_scale(prob.residuals(theta))
        sol = least_squares(
            prob.residuals,
            theta,
            jac=lambda th, *_: prob.jacobian(th),
            method="trf",
            loss=loss,
            f_scale=f_scale,
            x_scale="jac",
            ftol=1e-12,
            xtol=1e-12,
            gtol=1e-12,
            max_nfev=200,
        )
        theta = np.asarray(sol.x, dtype=np.float64)
    f_scale = _soft_scale(prob.residuals(theta))
    return theta, f_scale


def _canonical_sign(theta: FloatArray, sign: float) -> FloatArray:
    """Map a solution to l11 > 0 and sign(l22) = sign (both flips leave the cost unchanged)."""
    th = theta.copy()
    if th[0] < 0:
        th[:2] = -th[:2]
    if np.sign(th[2]) != sign:
        th[2] = -th[2]
    return th


def _robust_slope(r: FloatArray, f_scale: float, loss: Loss) -> FloatArray:
    """``psi'(r)``: the slope of the influence function of scipy's losses, ``z = (r / f_scale)^2``.

    scipy minimises ``sum f^2 rho(z) / 2``; its gradient is ``sum psi(r) J`` with
    ``psi(r) = rho'(z) r`` and ``psi'(r) = rho'(z) + 2 z rho''(z)``.
    """
    z = (r / f_scale) ** 2
    if loss == "linear":
        return np.ones_like(r)
    if loss == "soft_l1":
        return np.asarray((1.0 + z) ** -1.5)
    if loss == "huber":
        return np.asarray(np.where(z <= 1.0, 1.0, 0.0))
    if loss == "cauchy":
        return np.asarray(np.maximum((1.0 - z) / (1.0 + z) ** 2, 0.0))
    return np.asarray(np.maximum((1.0 - 3.0 * z**2) / (1.0 + z**2) ** 2, 0.0))


def _rank(jac: FloatArray, rtol: float = 1e-7) -> tuple[int, FloatArray]:
    """Numerical rank of a Jacobian after scaling its columns to unit norm."""
    norms = np.linalg.norm(jac, axis=0)
    norms = np.where(norms > 0, norms, 1.0)
    sv = np.asarray(np.linalg.svd(jac / norms, compute_uv=False), dtype=np.float64)
    if sv.size == 0 or sv[0] == 0:
        return 0, sv
    return int(np.sum(sv > rtol * sv[0])), sv


def _detection_noise_px(track: MotionTrack) -> float:
    """Detection noise [px] from the third differences of the image track (robust, MAD).

    For white noise ``var(c_{k+2} - 3 c_{k+1} + 3 c_k - c_{k-1}) = 20 sigma^2``; smooth motion at the
    camera rate contributes almost nothing (jerk x dt^3), and jumps are outvoted by the median.
    """
    pos = track.position_px
    d3 = pos[3:] - 3.0 * pos[2:-1] + 3.0 * pos[1:-2] - pos[:-3]
    d3 = d3[np.all(np.isfinite(d3), axis=1)].ravel()
    if d3.size < 8:
        return 0.0
    mad = float(np.median(np.abs(d3 - np.median(d3))))
    return 1.4826 * mad / float(np.sqrt(20.0))


def _prefix(values: FloatArray) -> FloatArray:
    """Prefix sums along axis 0 with a leading zero: ``out[j] - out[i] = sum(values[i:j])``."""
    return np.concatenate([np.zeros((1, *values.shape[1:])), np.cumsum(values, axis=0)])


def _pair_range_sum(deltas: FloatArray, first: IntArray, second: IntArray, n: int) -> FloatArray:
    """For every step k, the sum of ``deltas[p]`` over the pairs with ``first[p] <= k < second[p]``."""
    acc = np.zeros((n + 1, *deltas.shape[1:]))
    np.add.at(acc, first, deltas)
    np.add.at(acc, second, -deltas)
    return np.asarray(np.cumsum(acc, axis=0)[:n])


@dataclass(frozen=True, slots=True)
class _NoiseModel:
    """Estimated noise levels and the resulting parameter covariance."""

    detection_px: float
    speed_rel: float
    turn_radps: float
    covariance: FloatArray


def _noise_covariance(
    prob: _Problem,
    r: FloatArray,
    theta: FloatArray,
    weights: FloatArray,
    inlier: NDArray[np.bool_],
    track: MotionTrack,
    odo: FloatArray,
    scale_px: float,
) -> _NoiseModel:
    """Covariance of theta from a model of the noise that drives the residuals.

    Residual pairs share detections and odometry steps (each detection enters up to 2 x window pairs),
    so the textbook ``s^2 (J^T J)^-1`` is far too optimistic. Instead the residuals are linearised in
    three independent white noises:

    * detection noise ``sigma_c`` [px], isotropic, per detection;
    * relative speed noise ``sigma_v``: step length ``v_k dt_k (1 + sigma_v n_k)``;
    * turn-rate noise ``sigma_w`` [rad/s]: heading step ``(w_k + sigma_w n_k) dt_k``.

    ``E r_p^2 = sigma_c^2 a_p + sigma_v^2 b_p + sigma_w^2 c_p`` gives the three variances by
    non-negative least squares over the inlier pairs, and the M-estimator linearisation
    ``d theta = -(sum psi'_p J_p J_p^T)^-1 sum psi'_p J_p d r_p`` propagates them exactly through the
    shared noise (``weights`` are ``psi'(r_p)`` of the robust loss).

    ``prob`` is the *idealised* problem (:func:`_idealised`): the linearisation is taken at noise-free
    positions, as the asymptotic covariance requires, so noise cannot fake information; ``r`` are the
    measured residuals.
    """
    from scipy.optimize import nnls

    w, jw = _ground(theta, prob.cn)
    i_idx, j_idx = prob.first, prob.second
    diff = w[i_idx] - w[j_idx]
    unit = diff / np.maximum(np.linalg.norm(diff, axis=-1), 1e-300)[:, None]
    jac = np.einsum("pi,pij->pj", unit, jw[i_idx] - jw[j_idx])
    # d w / d c_px at every detection: (L - w p^T) / (d scale_px)
    l11, l12, l22, p1, p2 = theta
    lmat = np.array([[l11, l12], [0.0, l22]])
    d = 1.0 + prob.cn @ theta[3:]
    gw = (lmat[None] - w[:, :, None] * np.array([p1, p2])[None, None, :]) / (d * scale_px)[
        :, None, None
    ]
    gi = np.einsum("pi,pij->pj", unit, gw[i_idx])  # d r / d c_i, (P, 2)
    gj = -np.einsum("pi,pij->pj", unit, gw[j_idx])

    # odometry: step k from row k to k + 1
    fr, sr = prob.first_row, prob.second_row
    dt = np.diff(track.t_s)
    n_steps = dt.size
    mid_heading = odo[:-1, 2] + 0.5 * track.turn_radps[:-1] * dt
    e = np.stack([np.cos(mid_heading), np.sin(mid_heading)], axis=-1)
    ell = np.abs(track.speed_mps[:-1]) * dt
    m = 0.5 * (odo[:-1, :2] + odo[1:, :2])
    od = odo[sr, :2] - odo[fr, :2]
    q = od / np.maximum(np.linalg.norm(od, axis=-1), 1e-300)[:, None]
    g = np.stack([q[:, 1], -q[:, 0]], axis=-1)  # R90^T q
    go = np.sum(g * odo[sr, :2], axis=-1)

    # variance-component regressors
    a_p = np.sum(gi**2, axis=-1) + np.sum(gj**2, axis=-1)
    pe = _prefix((ell**2)[:, None, None] * e[:, :, None] * e[:, None, :])
    ee = pe[sr] - pe[fr]
    b_p = np.einsum("pi,pij,pj->p", q, ee, q)
    s0 = _prefix(dt**2)
    s1 = _prefix((dt**2)[:, None] * m)
    s2 = _prefix((dt**2)[:, None, None] * m[:, :, None] * m[:, None, :])
    c_p = (
        go**2 * (s0[sr] - s0[fr])
        - 2.0 * go * np.sum(g * (s1[sr] - s1[fr]), axis=-1)
        + np.einsum("pi,pij,pj->p", g, s2[sr] - s2[fr], g)
    )
    var_c = _detection_noise_px(track) ** 2
    # squared residuals have variance ~ 2 (E r^2)^2: weight the regression by 1 / E r^2 (two passes)
    rhs = r[inlier] ** 2 - var_c * a_p[inlier]
    design = np.stack([b_p, c_p], axis=-1)[inlier]
    col = np.linalg.norm(design, axis=0)
    col = np.where(col > 0, col, 1.0)
    wt = 1.0 / np.maximum(var_c * a_p[inlier], 1e-30)
    var = np.zeros(2)
    for _ in range(2):
        sol, _ = nnls(design / col * wt[:, None], rhs * wt)
        var = sol / col
        wt = 1.0 / np.maximum(var_c * a_p[inlier] + design @ var, 1e-30)
    var_v, var_w = (float(x) for x in var)

    # propagate: score sensitivities to each noise source
    wj = jac * weights[:, None]  # psi'_p J_p
    hess = jac.T @ wj
    s_c = np.zeros((prob.cn.shape[0], 5, 2))
    np.add.at(s_c, i_idx, wj[:, :, None] * gi[:, None, :])
    np.add.at(s_c, j_idx, wj[:, :, None] * gj[:, None, :])
    t_v = _pair_range_sum(wj[:, :, None] * q[:, None, :], fr, sr, n_steps)  # (n, 5, 2)
    s_v = -np.einsum("kij,kj->ki", t_v, e) * ell[:, None]
    t_w1 = _pair_range_sum(wj * go[:, None], fr, sr, n_steps)  # (n, 5)
    t_w2 = _pair_range_sum(wj[:, :, None] * g[:, None, :], fr, sr, n_steps)  # (n, 5, 2)
    s_w = -(t_w1 - np.einsum("kij,kj->ki", t_w2, m)) * dt[:, None]
    middle = (
        var_c * np.einsum("kia,kja->ij", s_c, s_c) + var_v * (s_v.T @ s_v) + var_w * (s_w.T @ s_w)
    )
    h_inv = np.linalg.pinv(hess)
    cov = h_inv @ middle @ h_inv
    return _NoiseModel(
        detection_px=float(np.sqrt(var_c)),
        speed_rel=float(np.sqrt(var_v)),
        turn_radps=float(np.sqrt(var_w)),
        covariance=np.asarray(0.5 * (cov + cov.T)),
    )


def _idealised(prob: _Problem, theta: FloatArray, odo: FloatArray) -> _Problem | None:
    """The same pairs at noise-free positions: the odometry, placed rigidly onto the fitted track.

    The dead-reckoned poses are aligned to the fitted virtual-ground points ``pi(N c_k)`` by the best
    rigid motion (rotation or reflection: the cost cannot tell the mirror) and mapped back into the
    image with ``N^-1``. Straight odometry legs are exactly straight, so a degenerate motion stays
    exactly degenerate here, while in the measured positions the detection noise fakes information
    about the unobservable directions (an exactly rank-4 problem measures rank 5, sigma_5 / sigma_1
    ~ 0.04 at 0.5 px). None if the placed track leaves the ground (d <= 0).
    """
    w, _ = _ground(theta, prob.cn)
    o = odo[prob.row, :2]
    o_mean, w_mean = o.mean(axis=0), w.mean(axis=0)
    u, _, vt = np.linalg.svd((w - w_mean).T @ (o - o_mean))
    rot = u @ vt
    placed = (o - o_mean) @ rot.T + w_mean
    n_inv = np.linalg.inv(
        np.array([[theta[0], theta[1], 0.0], [0.0, theta[2], 0.0], [theta[3], theta[4], 1.0]])
    )
    q = np.concatenate([placed, np.ones((placed.shape[0], 1))], axis=1) @ n_inv.T
    if np.any(q[:, 2] * np.sign(q[:, 2].mean()) <= 0):
        return None
    cn = q[:, :2] / q[:, 2:3]
    if np.any(1.0 + cn @ theta[3:] <= 0):
        return None
    return _Problem(
        cn=cn,
        row=prob.row,
        first=prob.first,
        second=prob.second,
        target_m=prob.target_m,
        first_row=prob.first_row,
        second_row=prob.second_row,
    )


def _build_problem(
    track: MotionTrack, odo: FloatArray, center: FloatArray, scale_px: float, window_s: float
) -> tuple[_Problem, int]:
    """The residual pairs: both rows detected, lag in [window / 3, window] (about 9 lags), and an
    odometry distance of at least 30 % of the median (pairs while stopped or turning in place carry
    no information, and short noisy chords bias the scale)."""
    dt_med = float(np.median(np.diff(track.t_s)))
    lag_max = max(round(window_s / dt_med), 3)
    lag_min = max(lag_max // 3, 1)
    valid = track.valid
    rows = np.flatnonzero(valid)
    index_of_row = np.full(len(track), -1, dtype=np.intp)
    index_of_row[rows] = np.arange(rows.size)
    first_l, second_l = [], []
    for lag in range(lag_min, lag_max + 1, max(1, (lag_max - lag_min) // 8)):
        i = np.arange(max(len(track) - lag, 0))
        ok = valid[i] & valid[i + lag]
        first_l.append(i[ok])
        second_l.append(i[ok] + lag)
    first_rows = np.concatenate(first_l)
    second_rows = np.concatenate(second_l)
    target = np.linalg.norm(odo[first_rows, :2] - odo[second_rows, :2], axis=-1)
    positive = target[target > 0]
    keep = target >= 0.3 * float(np.median(positive)) if positive.size else target > 0
    if int(keep.sum()) < 50:
        raise CalibrationError(
            f"too few usable detection pairs within {window_s:g} s ({int(keep.sum())}); keep the "
            f"robot moving and detected in consecutive frames ({_EXCITE})"
        )
    first_rows, second_rows, target = first_rows[keep], second_rows[keep], target[keep]
    cn = (track.position_px[rows] - center) / scale_px
    prob = _Problem(
        cn=cn,
        row=rows,
        first=index_of_row[first_rows],
        second=index_of_row[second_rows],
        target_m=target,
        first_row=first_rows,
        second_row=second_rows,
    )
    return prob, lag_max


def calibrate_motion(
    track: MotionTrack,
    *,
    center_px: ArrayLike,
    scale_px: float = 500.0,
    image_size_px: tuple[int, int] | None = None,
    window_s: float = 1.5,
    loss: Loss = "soft_l1",
    initial: Initial = "auto",
    turn_sign_source: TurnSignSource = "auto",
    min_duration_s: float = 5.0,
    min_valid_samples: int = 50,
    work_fraction: float = WORK_AREA_FRACTION,
    max_predicted_error: float = 0.25,
) -> Calibration:
    """Estimate the limited parameters from a driven track (docs/math.md §7, pairwise odometry distances).

    Parameters
    ----------
    track : MotionTrack
        Image track and commands; rows without a detection are NaN.
    center_px : array_like, shape (2,)
        Normalisation centre [px], normally the image centre ``((W - 1) / 2, (H - 1) / 2)``.
    scale_px : float
        Normalisation scale [px].
    image_size_px : (int, int), optional
        ``(width, height)`` for the speed-map error; default ``2 * center_px + 1``.
    window_s : float
        Longest time between the two samples of a residual pair [s]; pairs shorter than a third of
        it are not used (short noisy chords bias the scale).
    loss : str
        scipy robust loss ("soft_l1" default; "huber", "cauchy", "arctan", or "linear" for none).
        Its scale is 2.5 robust standard deviations (MAD) of the residuals, re-estimated once.
    initial : {"auto", "fronto", "linear"}
        Starting point: fronto-parallel ``(s, 0, +-s, 0, 0)`` with ``s`` from the median ratio of
        odometry to image distances; the linear method of docs/math.md §1; or both, keeping the lower cost
        ("auto", default).
    turn_sign_source : {"auto", "turns", "convention"}
        Where ``sign(l22)`` comes from (the distances cannot tell, docs/math.md §7):

        * "turns": the commanded turns against the curvature of the image track; needs >= 1 rad of
          turning while moving, with >= 75 % (turn-weighted) agreement;
        * "convention": ``l22 < 0``, a camera looking down at the floor with v pointing down
          (true unless the video is mirrored);
        * "auto" (default): the turns, which must then agree with the convention (a disagreement
          means a clockwise-positive ``turn_radps`` or a mirrored video, and is refused); the
          convention alone when the track has too little turning.
    min_duration_s : float
        Shortest accepted track [s].
    min_valid_samples : int
        Fewest accepted detections.
    work_fraction : float
        Size of the work area for the speed-map error (fraction of width and height).
    max_predicted_error : float
        Refuse a result whose predicted relative speed-map error over the work area exceeds this
        (0.25 = 25 %): the data did not determine the camera.

    Returns
    -------
    Calibration
        ``method == "motion"``; ``image_to_ground`` is the virtual-frame representative.

    Raises
    ------
    CalibrationError
        Data that cannot determine the five parameters (no detections, too short, barely moving, one
        straight line, parallel lines, two directions only, numerically rank-deficient), with what
        motion to add; or implausible data (issue 9 §5): a median time step outside
        :data:`FRAME_INTERVAL_RANGE_S`, commanded turns that the image track does not make
        (:func:`_turn_consistency` outside :data:`TURN_CONSISTENCY_RANGE`, e.g. ``t_s`` scaled),
        or a scale outside :data:`METRES_PER_PIXEL_RANGE`.
    """
    center, scale_px, image_size_px = check_common_arguments(
        "calibrate_motion", center_px, scale_px, image_size_px, work_fraction, max_predicted_error
    )
    if not (isinstance(window_s, int | float) and 0 < window_s <= MAX_WINDOW_S):
        raise ConfigError(
            f"calibrate_motion: window_s (--window-s) must be in (0, {MAX_WINDOW_S:g}] s, got "
            f"{window_s!r:.40}"
        )
    for arg, number, hi in (
        ("min_duration_s", min_duration_s, 1e6),
        ("min_valid_samples", min_valid_samples, 1e9),
    ):
        if not (isinstance(number, int | float) and 0 <= number <= hi):
            raise ConfigError(f"calibrate_motion: {arg} must be in [0, {hi:g}], got {number!r:.40}")
    for name, value, allowed in (
        ("loss", loss, _LOSSES),
        ("initial", initial, ("auto", "fronto", "linear")),
        ("turn_sign_source", turn_sign_source, ("auto", "turns", "convention")),
    ):
        if value not in allowed:
            raise ConfigError(f"calibrate_motion: {name} must be one of {allowed}, got {value!r}")
    if image_size_px is None:
        image_size_px = (round(2 * center[0] + 1), round(2 * center[1] + 1))

    odo = dead_reckon(track) if len(track) > 0 else np.zeros((0, 3))
    _check_data(track, odo, min_duration_s=min_duration_s, min_valid_samples=min_valid_samples)
    _check_units(track)

    prob, lag_max = _build_problem(track, odo, center, scale_px, window_s)
    cn_all = (track.position_px - center) / scale_px
    valid = track.valid

    # ---- mirror bit
    vote, clear_turn = _turn_sign(track, odo, max(lag_max // 2, 2))
    mirror: MirrorSource
    if turn_sign_source == "convention" or (turn_sign_source == "auto" and clear_turn < 1.0):
        sign, mirror = -1.0, "convention"
    elif clear_turn < 1.0:
        raise CalibrationError(
            f"cannot tell the mirror sign from the turns: only {clear_turn:.2f} rad of turning "
            "while moving, need 1 rad; drive arcs, or use turn_sign_source='convention'"
        )
    elif abs(vote) < 0.5:  # 75 % agreement
        raise CalibrationError(
            "the commanded turns disagree with the curvature of the image track (only "
            f"{50 * (1 + abs(vote)):.0f} % of the turning agrees on one sign, need 75 %); check "
            "turn_radps (counter-clockwise positive, the command applied from this row to the "
            "next) and that the track follows one robot"
        )
    else:
        sign, mirror = (1.0 if vote > 0 else -1.0), "turns"
        if turn_sign_source == "auto" and sign > 0:
            raise CalibrationError(
                "the turns say the image is mirrored (l22 > 0), against the convention for a "
                "downward camera with v pointing down: if turn_radps is clockwise-positive, flip "
                "its sign; if the video really is mirrored, use turn_sign_source='turns'"
            )

    # ---- initial guess(es) and robust solve
    starts: list[FloatArray] = []
    if initial in ("linear", "auto"):
        lin = _linear_guess(track, odo, cn_all, prob, max(lag_max // 3, 2))
        if lin is not None:
            starts.append(lin)
        elif initial == "linear":
            raise CalibrationError(
                "the linear initial guess is degenerate for this track; drive arcs in several "
                "directions or use initial='fronto'"
            )
    if initial in ("fronto", "auto"):
        starts.append(_fronto_guess(prob, sign))
    solutions: list[tuple[FloatArray, float]] = []
    for theta0 in starts:
        theta, f_scale = _solve(prob, theta0, loss)
        d = 1.0 + prob.cn @ theta[3:]
        size = float(np.max(np.abs(theta[:3]))) if np.all(np.isfinite(theta)) else 0.0
        if size > 0 and np.all(d > 0) and min(abs(theta[0]), abs(theta[2])) > 1e-6 * size:
            solutions.append((theta, f_scale))
    if not solutions:
        raise CalibrationError(
            "the solver did not converge to a camera that sees the whole track; "
            f"{_EXCITE} and record again"
        )
    # compare the candidates with one common loss scale
    common = min(fs for _, fs in solutions)
    theta, f_scale = min(
        solutions, key=lambda s: float(np.sum(_robust_rho(prob.residuals(s[0]), common, loss)))
    )
    theta = _canonical_sign(theta, sign)

    # ---- rank, covariance, residuals
    r = prob.residuals(theta)
    ideal = _idealised(prob, theta, odo) or prob
    rank, _ = _rank(ideal.jacobian(theta))
    if rank < 5:
        raise CalibrationError(
            f"the motion determines only {rank} of the 5 limited parameters (numerical rank of the "
            f"Jacobian); add arcs or segments in new directions ({_EXCITE})"
        )
    inlier = np.abs(r) <= 4.0 * f_scale / 2.5  # 4 robust standard deviations
    residual_rms = float(np.sqrt(np.mean(r[inlier] ** 2 if np.any(inlier) else r**2)))
    noise = _noise_covariance(
        ideal, r, theta, _robust_slope(r, f_scale, loss), inlier, track, odo, scale_px
    )
    cov = noise.covariance

    model = ImageModel(theta, center, scale_px)
    _check_plausible(track, odo, model, center, scale_px, trust_turn_sign=mirror == "turns")
    err = predicted_speed_map_error(model, cov, image_size_px, work_fraction=work_fraction)
    if not err.work_area <= max_predicted_error:
        raise CalibrationError(
            f"the motion determines the camera poorly: predicted speed-map error "
            f"{100 * err.work_area:.0f} % over the work area (limit {100 * max_predicted_error:g} %); "
            f"drive longer and in more directions, with arcs ({_EXCITE})"
        )
    return Calibration(
        model=model,
        image_to_ground=model.image_to_ground.matrix,
        covariance=cov,
        residual_rms=residual_rms,
        speed_map_error=err,
        samples=len(track),
        valid_samples=int(valid.sum()),
        duration_s=track.duration_s,
        method="motion",
        image_size_px=(int(image_size_px[0]), int(image_size_px[1])),
        mirror_source=mirror,
    )


def _robust_rho(r: FloatArray, f_scale: float, loss: Loss) -> FloatArray:
    """scipy's robust cost ``f_scale^2 rho((r / f_scale)^2)`` per residual."""
    z = (r / f_scale) ** 2
    if loss == "linear":
        rho = z
    elif loss == "soft_l1":
        rho = 2.0 * (np.sqrt(1.0 + z) - 1.0)
    elif loss == "huber":
        rho = np.where(z <= 1.0, z, 2.0 * np.sqrt(z) - 1.0)
    elif loss == "cauchy":
        rho = np.log1p(z)
    else:
        rho = np.arctan(z)
    return np.asarray(f_scale**2 * rho)
