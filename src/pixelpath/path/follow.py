"""Path following: the reference point, velocity and acceleration along a waypoint path.

docs/math.md §5–6. The desired point is the closest point of the path to the robot's estimated image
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

Speed: :meth:`PathFollower.advance1` advances one robot in Python floats (a few µs, no numpy call
after the first), :meth:`PathFollower.at` wraps it (one robot) or the batched kernel (several) in a
:class:`PathFrame`, and :class:`BatchFollower` advances many robots, each on its own path of a
:class:`PathSet`, in one vectorised step. All of them compute what
``QuadraticPath.closest(p, near_s=s_prev, window_px=(0, f))``, ``max(s, s_prev)`` and
:meth:`PathFollower.frame` compute (the reference implementation), operation for operation
(:mod:`pixelpath.path._kernel`).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any, Literal

import numpy as np
from numpy.typing import ArrayLike, NDArray

from pixelpath._kernels import ckernel
from pixelpath._types import FloatArray, IntArray
from pixelpath.errors import ConfigError, PathError
from pixelpath.path import _kernel
from pixelpath.path._kernel import PathSet
from pixelpath.path.quadratic import QuadraticPath
from pixelpath.path.timing import ProfileTable, SpeedProfile, retime
from pixelpath.records import FlatReference

__all__ = [
    "FRAME1_FIELDS",
    "BatchFollower",
    "Frame1",
    "PathFollower",
    "PathFrame",
    "PathSet",
    "Timing",
]

Timing = Literal["arc_length", "parameter"]

Frame1 = tuple[float, float, float, float, float, float, float, float, float, float, float, bool]
"""One robot's reference frame in Python floats, in the order of :data:`FRAME1_FIELDS`."""

FRAME1_FIELDS: tuple[str, ...] = (
    "u_px",  # reference point [px]
    "v_px",
    "du_px_s",  # reference velocity [px/s]
    "dv_px_s",
    "ddu_px_s2",  # reference acceleration [px/s²]
    "ddv_px_s2",
    "s_px",  # path parameter of the reference point [px of chord length]
    "arc_px",  # arc length from the start to it [px]
    "remaining_px",  # arc length left to the goal [px]
    "tangent_u",  # unit tangent there
    "tangent_v",
    "done",  # within one frame of the goal (bool)
)
"""Field names of :data:`Frame1` (and of the arrays :meth:`BatchFollower.advance` returns). The first
six are the ``ref`` tuple of the control kernel ``(u_d, v_d, du_d, dv_d, ddu_d, ddv_d)``."""


def _check_options(
    speed_px_s: float,
    dt_s: float,
    window_forward_px: float,
    timing: str,
    decel_px_s2: float,
    end_speed_px_s: float,
) -> None:
    if not (speed_px_s > 0 and math.isfinite(speed_px_s)):
        raise ConfigError(f"reference.speed_px_s: must be a finite number > 0, got {speed_px_s}")
    if not (decel_px_s2 > 0 and math.isfinite(decel_px_s2)):
        raise ConfigError(f"reference.decel_px_s2: must be a finite number > 0, got {decel_px_s2}")
    if not (dt_s > 0 and math.isfinite(dt_s)):
        raise ConfigError(f"path follower: dt_s must be a finite number > 0, got {dt_s}")
    if not (window_forward_px > 0 and math.isfinite(window_forward_px)):
        raise ConfigError(
            f"path follower: window_forward_px must be a finite number > 0, got {window_forward_px}"
        )
    if not 0 < end_speed_px_s <= speed_px_s:
        raise ConfigError(
            f"reference: end speed must be in (0, speed_px_s = {speed_px_s:g}], "
            f"got {end_speed_px_s:g}"
        )
    if timing not in ("arc_length", "parameter"):
        raise ConfigError(f"reference.timing: must be arc_length or parameter, got {timing!r}")


def _frame1_arrays(out: Frame1, shape: tuple[int, ...]) -> PathFrame:
    """A :class:`PathFrame` of batch ``shape`` (of size 1) from one :data:`Frame1`.

    The fields are views of one new array (one allocation instead of eight).
    """
    values = np.array(out[:11])
    done = np.array(out[11])
    if shape == (1,):
        vec = values[None, :]
        return PathFrame(
            vec[:, 0:2],
            vec[:, 2:4],
            vec[:, 4:6],
            values[6:7],
            values[7:8],
            values[8:9],
            vec[:, 9:11],
            done[None],
        )
    return PathFrame(
        values[0:2].reshape(*shape, 2),
        values[2:4].reshape(*shape, 2),
        values[4:6].reshape(*shape, 2),
        values[6:7].reshape(shape),
        values[7:8].reshape(shape),
        values[8:9].reshape(shape),
        values[9:11].reshape(*shape, 2),
        done.reshape(shape),
    )


def _frame_from_arrays(out: tuple[FloatArray, ...], shape: tuple[int, ...]) -> PathFrame:
    """A :class:`PathFrame` of batch ``shape`` from the kernels' 12 flat (R,) arrays."""
    u, v, du, dv, ddu, ddv, s, arc, rem, tu, tv, done = out
    return PathFrame(
        np.stack([u, v], axis=-1).reshape(*shape, 2),
        np.stack([du, dv], axis=-1).reshape(*shape, 2),
        np.stack([ddu, ddv], axis=-1).reshape(*shape, 2),
        s.reshape(shape),
        arc.reshape(shape),
        rem.reshape(shape),
        np.stack([tu, tv], axis=-1).reshape(*shape, 2),
        np.asarray(done, dtype=bool).reshape(shape),
    )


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

    :meth:`at` returns a :class:`PathFrame`; :meth:`advance1` advances one robot in Python floats
    and returns a :data:`Frame1` tuple (the fast path for a control loop); :meth:`frame` evaluates
    the reference at given progress values without updating anything. The options are read-only
    after construction (the kernels hold them).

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
    profile : SpeedProfile, optional
        A time scaling under the robot's limits (:mod:`pixelpath.path.timing`, arc-length timing
        only): the image speed is ``min(profile, speed_px_s, stopping ramp)``. Applied to each frame
        after the follower's own (:func:`pixelpath.path.timing.retime`).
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
        profile: SpeedProfile | None = None,
    ) -> None:
        _check_options(speed_px_s, dt_s, window_forward_px, timing, decel_px_s2, end_speed_px_s)
        if not n_robots >= 1:
            raise ConfigError(f"path follower: n_robots must be >= 1, got {n_robots}")
        if profile is not None and timing != "arc_length":
            raise ConfigError("path follower: a speed profile needs timing = 'arc_length'")
        self.profile = profile
        self.path = path
        self.speed_px_s = float(speed_px_s)
        self.dt_s = float(dt_s)
        self.window_forward_px = float(window_forward_px)
        self.timing: Timing = timing
        self.decel_px_s2 = float(decel_px_s2)
        self.end_speed_px_s = float(end_speed_px_s)
        self.n_robots = int(n_robots)
        self._opt = _kernel.Options(
            self.speed_px_s,
            self.end_speed_px_s**2,
            2.0 * self.decel_px_s2,
            self.decel_px_s2,
            self.dt_s,
            self.window_forward_px,
            timing == "arc_length",
        )
        self._float_path: _kernel.FloatPath | None = None  # built on first use
        self._batch: BatchFollower | None = None  # several robots on this path (built on first use)
        self._s1: float | None = None  # one robot: progress (floats) ...
        self._first1 = 0  # ... and the first segment its last window met (a cursor)
        self._shape1: tuple[int, ...] = (1,)  # batch shape of the last one-robot at()
        self._ck = ckernel()  # the compiled kernels (pixelpath._kernels), or None
        self._cargs: tuple[Any, ...] | None = None  # their packed path (built on first use)

    def __setattr__(self, name: str, value: object) -> None:
        if name in _FOLLOWER_OPTIONS and hasattr(self, "_opt"):
            raise AttributeError(f"PathFollower.{name} is read-only (build a new follower)")
        object.__setattr__(self, name, value)

    @property
    def s_px(self) -> FloatArray | None:
        """Current progress [px of chord length] of each robot, or None before the first call."""
        if self._s1 is not None:
            return np.full(self._shape1, self._s1)
        if self._batch is not None and self._batch.started:
            return self._batch.s_px.reshape(self._shape1)
        return None

    def reset(self) -> None:
        """Forget the progress: the next call searches the whole path again."""
        self._s1 = None
        self._first1 = 0
        self._batch = None

    def advance1(self, u_px: float, v_px: float) -> Frame1:
        """Advance one robot to the closest point of its window and return the reference (floats).

        The same result as :meth:`at` for one robot (to ~1e-13 px, see the module notes), without
        building numpy arrays: the windowed closest point and the frame are computed in Python
        floats (the first call, a global search, uses :meth:`QuadraticPath.closest`).

        Parameters
        ----------
        u_px, v_px : float
            Estimated image position [px].

        Returns
        -------
        Frame1
            ``(u, v, du, dv, ddu, ddv, s, arc, remaining, tangent_u, tangent_v, done)``: reference
            point [px], velocity [px/s], acceleration [px/s²], path parameter [px], arc length
            from the start and to the goal [px], unit tangent, done flag (:data:`FRAME1_FIELDS`).

        Raises
        ------
        PathError
            A non-finite position.
        ConfigError
            The follower is tracking several robots (call :meth:`reset` first).
        """
        u, v = float(u_px), float(v_px)
        if u - u != 0.0 or v - v != 0.0:
            raise PathError(f"position_px: must be finite, got ({u}, {v})")
        fp = self._float_path
        if fp is None:
            fp = self._float_path = _kernel.FloatPath(self.path)
        s_prev = self._s1
        if s_prev is not None and self._ck is not None:  # the compiled kernel: the same steps
            cargs = self._cargs
            if cargs is None:
                cargs = self._cargs = self._c_path(fp)
            frame, first_c, s = self._ck.path_advance1(*cargs, s_prev, self._first1, u, v)
            self._s1, self._first1 = s, first_c
            out = frame if frame is not None else self._frame_tuple(s)  # None: a cusp
            if self.profile is not None:
                return self._retime1(self.profile, out)
            return out
        if s_prev is None:
            if self._batch is not None:
                raise ConfigError(
                    "path follower: tracks several robots, got one position (call reset() first)"
                )
            s = float(self.path.closest((u, v)).s)
            j = fp.locate(s, 0)
            first = 0
        else:
            s_max = fp.s_max
            lo = 0.0 if s_prev < 0.0 else (s_max if s_prev > s_max else s_prev)
            hi = lo + self.window_forward_px
            hi = s_max if hi > s_max else hi
            first = fp.first_segment(lo, self._first1)
            j, s = _kernel.closest1(fp, first, u, v, lo, hi)
            if not s > s_prev:  # np.maximum(s, s_prev)
                s = s_prev
        try:
            out = _kernel.frame1(fp, self._opt, s, j)
        except ZeroDivisionError:  # a cusp, |c'| = 0: the array form's inf/NaN (and warnings)
            out = self._frame_tuple(s)
        self._s1 = s
        self._first1 = first
        if self.profile is not None:
            return self._retime1(self.profile, out)
        return out

    def _frame_tuple(self, s: float) -> Frame1:
        """The array form's frame at ``s`` as a float tuple (where the float form cannot: a cusp)."""
        fr = self.frame(np.array([s]))
        return (
            *(float(x) for x in fr.position_px[0]),
            *(float(x) for x in fr.velocity_px_s[0]),
            *(float(x) for x in fr.accel_px_s2[0]),
            s,
            float(fr.arc_px[0]),
            float(fr.remaining_px[0]),
            *(float(x) for x in fr.tangent[0]),
            bool(fr.done[0]),
        )  # type: ignore[return-value]

    def _c_path(self, fp: _kernel.FloatPath) -> tuple[Any, ...]:
        """The leading arguments of ``_ckernel.path_advance1`` for this path and options."""
        ps = PathSet.from_paths([self.path])
        opt = _kernel.c_options(self._opt, 1).tobytes()
        return (ps.closest, ps.frame, ps.bounds, _kernel.C_CONSTANTS, opt, 0, fp.n, fp.s_max,
                fp.length_px)  # fmt: skip

    def _retime1(self, profile: SpeedProfile, out: Frame1) -> Frame1:
        """The profile's speed in a float frame (:func:`pixelpath.path.timing.retime`, one robot)."""
        u, v, du, dv, ddu, ddv, s, arc, rem, tu, tv, done = out
        vp, dvp = profile.at1(arc)
        ramp = math.sqrt(self.end_speed_px_s**2 + 2.0 * self.decel_px_s2 * max(rem, 0.0))
        vk = ramp if ramp < self.speed_px_s else self.speed_px_s
        if not vp < vk:
            return out
        ratio = vp / vk
        along = ddu * tu + ddv * tv
        nu, nv = ddu - along * tu, ddv - along * tv
        r2 = ratio * ratio
        return (
            u,
            v,
            du * ratio,
            dv * ratio,
            nu * r2 + tu * dvp,
            nv * r2 + tv * dvp,
            s,
            arc,
            rem,
            tu,
            tv,
            done,
        )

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
        tangent = d1 / norm[..., None]
        if self.profile is not None:
            vp, dvp = self.profile.at(arc)
            vel, acc = retime(vp, dvp, vel, acc, tangent, speed)
        return PathFrame(point, vel, acc, s, arc, remaining, tangent, np.asarray(done))

    def at(self, t_s: float, position_px: ArrayLike) -> PathFrame:
        """Advance each robot's progress to its closest point and return the references.

        The first call searches the whole path; later ones the window ``[s_prev, s_prev +
        window_forward_px]``, and progress never decreases. One robot runs the float kernel of
        :meth:`advance1`; several the batched kernel of :class:`BatchFollower`. The result is that
        of the reference implementation (``QuadraticPath.closest`` with ``near_s``/``window_px``,
        ``max(s, s_prev)``, :meth:`frame`) to ~1e-13 px (see :mod:`pixelpath.path._kernel`).

        Parameters
        ----------
        t_s : float
            Unused (path references are time-free); kept for the common reference interface.
        position_px : array_like, shape (n_robots, 2)
            Estimated image positions (or shape (2,) for one robot: the fields are then scalars).

        Raises
        ------
        PathError
            Bad shape or a non-finite position.
        ConfigError
            A different number of robots than the progress is for (call :meth:`reset` first).
        """
        del t_s
        p = np.asarray(position_px, dtype=np.float64)
        if p.ndim < 1 or p.shape[-1] != 2:
            raise PathError(f"position_px: must have shape (..., 2), got {p.shape}")
        shape = p.shape[:-1]
        if p.size == 2 and self._batch is None:
            u, v = p.reshape(2).tolist()
            out = self.advance1(u, v)
            self._shape1 = shape
            return _frame1_arrays(out, shape)
        if self._s1 is not None:
            raise ConfigError(
                f"path follower: tracks one robot, got {p.size // 2} positions (call reset() first)"
            )
        n = p.size // 2
        if self._batch is None:
            self._batch = BatchFollower(
                PathSet.from_paths([self.path]),
                np.zeros(n, dtype=np.intp),
                speed_px_s=self.speed_px_s,
                dt_s=self.dt_s,
                window_forward_px=self.window_forward_px,
                timing=self.timing,
                decel_px_s2=self.decel_px_s2,
                end_speed_px_s=self.end_speed_px_s,
                profiles=None if self.profile is None else [self.profile] * n,
            )
        elif self._batch.n_robots != n:
            raise ConfigError(
                f"path follower: tracks {self._batch.n_robots} robots, got {n} positions "
                "(call reset() first)"
            )
        self._shape1 = shape
        flat = p.reshape(n, 2)
        return _frame_from_arrays(self._batch.advance(flat[:, 0], flat[:, 1]), shape)


_FOLLOWER_OPTIONS = frozenset(
    (
        "path",
        "speed_px_s",
        "dt_s",
        "window_forward_px",
        "timing",
        "decel_px_s2",
        "end_speed_px_s",
        "n_robots",
        "profile",
    )
)


class BatchFollower:
    """Progress of many robots, each along its own path of a :class:`PathSet`, in one step.

    Robot ``r`` follows ``paths.paths[path_index[r]]``. Every step gathers, per robot, only the
    segments its window ``[s_prev, s_prev + window_forward_px]`` meets (padded to the largest count
    of this step) and solves them all at once; the result equals :class:`PathFollower` robot by
    robot (the reference arithmetic, operation for operation).

    Parameters
    ----------
    paths : PathSet
    path_index : array_like of int, shape (n_robots,)
        The path of each robot.
    speed_px_s, window_forward_px, decel_px_s2, end_speed_px_s : float or array_like (n_robots,)
        As for :class:`PathFollower`, one value for all robots or one per robot.
    dt_s : float
        Control period.
    timing : {"arc_length", "parameter"} or sequence of them (one per robot)
    profiles : sequence of SpeedProfile or None, optional
        One per robot (None: that robot keeps the constant speed), as for :class:`PathFollower`.
    """

    def __init__(
        self,
        paths: PathSet,
        path_index: ArrayLike,
        *,
        speed_px_s: ArrayLike,
        dt_s: float,
        window_forward_px: ArrayLike,
        timing: Timing | Sequence[Timing] = "arc_length",
        decel_px_s2: ArrayLike = 20.0,
        end_speed_px_s: ArrayLike = 10.0,
        profiles: Sequence[SpeedProfile | None] | None = None,
    ) -> None:
        if not isinstance(paths, PathSet):
            raise ConfigError(f"paths: must be a PathSet, got {type(paths).__name__}")
        pid = np.asarray(path_index)
        if pid.ndim != 1 or pid.shape[0] < 1 or pid.dtype.kind not in "iu":
            raise ConfigError(
                f"path_index: must be a non-empty 1-d integer array, got {pid.dtype} {pid.shape}"
            )
        if pid.min() < 0 or pid.max() >= paths.n_paths:
            raise ConfigError(
                f"path_index: must be in [0, {paths.n_paths - 1}], got {pid.min()}..{pid.max()}"
            )
        n = pid.shape[0]
        timings = [timing] * n if isinstance(timing, str) else list(timing)
        columns = {}
        for name, value in (
            ("speed_px_s", speed_px_s),
            ("window_forward_px", window_forward_px),
            ("decel_px_s2", decel_px_s2),
            ("end_speed_px_s", end_speed_px_s),
        ):
            arr = np.asarray(value, dtype=np.float64)
            if arr.shape not in ((), (n,)):
                raise ConfigError(f"{name}: must be a number or shape ({n},), got {arr.shape}")
            columns[name] = np.broadcast_to(arr, (n,))
        if len(timings) != n:
            raise ConfigError(f"timing: must be one value or {n}, got {len(timings)}")
        for r in range(n):
            _check_options(
                float(columns["speed_px_s"][r]),
                dt_s,
                float(columns["window_forward_px"][r]),
                timings[r],
                float(columns["decel_px_s2"][r]),
                float(columns["end_speed_px_s"][r]),
            )

        def per_robot(x: FloatArray) -> Any:
            # one value for all robots stays a float: the kernels then do scalar-array arithmetic
            return float(x[0]) if np.all(x == x[0]) else np.array(x)

        arc = np.array([t == "arc_length" for t in timings])
        self.paths = paths
        self.path_index: IntArray = pid.astype(np.intp)
        self.dt_s = float(dt_s)
        self.n_robots = n
        end = per_robot(columns["end_speed_px_s"])
        decel = per_robot(columns["decel_px_s2"])
        self._opt = _kernel.Options(
            per_robot(columns["speed_px_s"]),
            end**2,
            2.0 * decel,
            decel,
            self.dt_s,
            per_robot(columns["window_forward_px"]),
            bool(arc[0]) if np.all(arc == arc[0]) else arc,
        )
        self._robots = _kernel.Robots.of(paths, self.path_index, self._opt.window_px)
        # progress and window cursor of each robot; a pending robot's next step is a global search
        # (its window step runs from s = 0 with the rest and is then replaced)
        self._s: FloatArray = np.zeros(n)
        self._first: IntArray = paths.start[self.path_index].copy()
        self._pending = np.ones(n, dtype=bool)
        self._profiles: ProfileTable | None = None
        if profiles is not None and any(p is not None for p in profiles):
            if len(profiles) != n:
                raise ConfigError(f"profiles: must be one per robot ({n}), got {len(profiles)}")
            if any(p is not None and not arc[r] for r, p in enumerate(profiles)):
                raise ConfigError("profiles: a speed profile needs timing = 'arc_length'")
            self._profiles = ProfileTable.of(profiles)
            self._cruise = np.broadcast_to(columns["speed_px_s"], (n,)).copy()
            self._end_sq = np.broadcast_to(columns["end_speed_px_s"], (n,)) ** 2
            self._two_decel = 2.0 * np.broadcast_to(columns["decel_px_s2"], (n,))
        # the compiled kernel (pixelpath._kernels), or None; its per-robot options and ranges
        self._ck = ckernel()
        if self._ck is not None:
            self._c_opt = _kernel.c_options(self._opt, n)
            self._c_start = np.ascontiguousarray(paths.start[self.path_index])
            self._c_paths = (paths.closest, paths.frame, paths.bounds, _kernel.C_CONSTANTS)
            self._c_rows = np.arange(n)
            if self._profiles is not None:
                tab = self._profiles
                self._c_profile = tuple(
                    np.ascontiguousarray(a)
                    for a in (tab.speed_sq, tab.step_px, tab.last, tab.has, self._cruise,
                              self._end_sq, self._two_decel)
                )  # fmt: skip

    @classmethod
    def from_followers(cls, followers: Sequence[PathFollower]) -> BatchFollower:
        """One robot per follower, with its path and options (all must share ``dt_s``)."""
        if not followers:
            raise ConfigError("followers: must not be empty")
        dts = {f.dt_s for f in followers}
        if len(dts) != 1:
            raise ConfigError(f"followers: must share dt_s, got {sorted(dts)}")
        return cls(
            PathSet.from_paths([f.path for f in followers]),
            np.arange(len(followers)),
            speed_px_s=[f.speed_px_s for f in followers],
            dt_s=followers[0].dt_s,
            window_forward_px=[f.window_forward_px for f in followers],
            timing=[f.timing for f in followers],
            decel_px_s2=[f.decel_px_s2 for f in followers],
            end_speed_px_s=[f.end_speed_px_s for f in followers],
            profiles=[f.profile for f in followers],
        )

    @property
    def started(self) -> bool:
        """Whether every robot has made its first (global) search since construction or reset."""
        return not np.count_nonzero(self._pending)

    @property
    def s_px(self) -> FloatArray:
        """Progress of each robot [px of chord length], (n_robots,); NaN until its first call."""
        return np.where(self._pending, np.nan, self._s)

    def reset(self, robots: ArrayLike | None = None) -> None:
        """Forget the progress of ``robots`` (default all): their next step searches globally."""
        sel = self._select(robots)
        if sel is None:
            self._pending[:] = True
        else:
            self._pending[sel] = True

    def restore(self, robots: ArrayLike, s_px: ArrayLike) -> None:
        """Set the progress of ``robots`` to ``s_px`` (e.g. carried over from another follower);
        their next step searches their window from there, not the whole path."""
        sel = self._select(robots)
        sel = np.arange(self.n_robots) if sel is None else sel
        s = np.asarray(s_px, dtype=np.float64).reshape(-1)
        if s.shape != sel.shape or not np.all(np.isfinite(s)):
            raise ConfigError(f"s_px: must be {sel.shape[0]} finite numbers, got {s!r:.60}")
        self._s[sel] = s
        self._first[sel] = self._robots.subset(sel).first_segment(self.paths, s)
        self._pending[sel] = False

    def _select(self, robots: ArrayLike | None) -> IntArray | None:
        if robots is None:
            return None
        sel = np.asarray(robots)
        if sel.dtype == np.bool_ and sel.shape == (self.n_robots,):
            return np.flatnonzero(sel)
        if sel.ndim != 1 or sel.dtype.kind not in "iu":
            raise ConfigError(
                f"robots: must be a 1-d array of indices or a ({self.n_robots},) mask, "
                f"got {sel.dtype} {sel.shape}"
            )
        if sel.size and (sel.min() < 0 or sel.max() >= self.n_robots):
            raise ConfigError(
                f"robots: indices must be in [0, {self.n_robots - 1}], got {sel.min()}..{sel.max()}"
            )
        return sel.astype(np.intp)

    def advance(
        self, u_px: ArrayLike, v_px: ArrayLike, robots: ArrayLike | None = None
    ) -> tuple[Any, ...]:
        """Advance robots to the closest point of their windows; the references as arrays.

        Parameters
        ----------
        u_px, v_px : array_like, shape (n,)
            Estimated image positions [px] of the robots advanced.
        robots : array_like of int (n,) or bool mask (n_robots,), optional
            Which robots to advance (default all, ``n = n_robots``); the others keep their
            progress. Stepping a subset costs a few gathers more than stepping all.

        Returns
        -------
        tuple of 12 ndarrays, shape (n,)
            In the order of :data:`FRAME1_FIELDS` (``done`` is a bool array).

        Raises
        ------
        PathError
            Positions of the wrong shape or not finite.
        ConfigError
            Bad ``robots``.
        """
        sel = self._select(robots)
        qu = np.asarray(u_px, dtype=np.float64)
        qv = np.asarray(v_px, dtype=np.float64)
        n = self.n_robots if sel is None else sel.shape[0]
        if qu.shape != (n,) or qv.shape != (n,):
            raise PathError(
                f"position_px: must be {n} positions, got shapes {qu.shape} and {qv.shape}"
            )
        if np.count_nonzero(np.isfinite(qu)) + np.count_nonzero(np.isfinite(qv)) != 2 * n:
            raise PathError("position_px: must be finite, got NaN or inf")
        if n == 0:
            return (*(np.empty(0) for _ in range(11)), np.empty(0, dtype=bool))
        if self._ck is not None and not np.count_nonzero(
            self._pending if sel is None else self._pending[sel]
        ):
            return self._advance_c(qu, qv, sel)
        paths = self.paths
        if sel is None:
            opt, robots_, s_prev, first, pending = (
                self._opt,
                self._robots,
                self._s,
                self._first,
                self._pending,
            )
        else:
            opt, robots_ = self._opt.subset(sel), self._robots.subset(sel)
            s_prev, first, pending = self._s[sel], self._first[sel], self._pending[sel]
        s, segment, first = _kernel.step_batch(paths, opt, robots_, first, s_prev, qu, qv)
        if np.count_nonzero(pending):  # their first call: a global search
            fresh = np.flatnonzero(pending)
            pid = robots_.pid[fresh]
            s_fresh = np.empty(fresh.shape[0])
            for p in np.unique(pid):
                mine = pid == p
                query = np.stack([qu[fresh[mine]], qv[fresh[mine]]], axis=-1)
                s_fresh[mine] = paths.paths[p].closest(query).s
            # the window cursor of the next step, and a segment at or before that of s
            cursor = robots_.subset(fresh).first_segment(paths, s_fresh)
            s[fresh], first[fresh] = s_fresh, cursor
            segment[fresh] = np.maximum(cursor - 1, paths.start[pid])
        if sel is None:
            self._s, self._first = s, first
            self._pending[:] = False
        else:
            self._s[sel], self._first[sel], self._pending[sel] = s, first, False
        out = _kernel.frame_batch(paths, opt, robots_, s, segment)
        if self._profiles is None:
            return out
        return self._retime(self._profiles, out, sel)

    def _advance_c(self, qu: FloatArray, qv: FloatArray, sel: IntArray | None) -> tuple[Any, ...]:
        """:meth:`advance` for robots past their first step, by the compiled kernels (the window
        and frame in one call, the speed profiles in another)."""
        assert self._ck is not None
        rob = self._robots
        if not (self._s.flags.c_contiguous and self._s.dtype == np.float64):
            self._s = np.ascontiguousarray(self._s, dtype=np.float64)
        if not (self._first.flags.c_contiguous and self._first.dtype == np.intp):
            self._first = np.ascontiguousarray(self._first, dtype=np.intp)
        f64 = np.float64
        u, v = np.ascontiguousarray(qu, dtype=f64), np.ascontiguousarray(qv, dtype=f64)
        n = u.shape[0]
        out = np.empty((12, n))
        if sel is None:
            self._ck.path_step(*self._c_paths, self._c_opt, self._c_start, rob.sent, rob.s_max,
                               rob.length_px, self._s, self._first, u, v, out)  # fmt: skip
        else:
            s, first = self._s[sel], self._first[sel]
            self._ck.path_step(*self._c_paths, self._c_opt[sel], self._c_start[sel],
                               rob.sent[sel], rob.s_max[sel], rob.length_px[sel], s, first, u, v,
                               out)  # fmt: skip
            self._s[sel], self._first[sel] = s, first
        if self._profiles is not None:  # the robots' speed profiles, in place
            rows = self._c_rows if sel is None else np.ascontiguousarray(sel, dtype=np.intp)
            self._ck.profile_retime(*self._c_profile, rows, out)
        return (*out[:11], out[11] != 0.0)

    def _retime(
        self, table: ProfileTable, out: tuple[Any, ...], sel: IntArray | None
    ) -> tuple[Any, ...]:
        """The robots' profiles applied to a batch of frames (see :func:`.timing.retime`)."""
        u, v, du, dv, ddu, ddv, s, arc, rem, tu, tv, done = out
        rows = np.arange(self.n_robots) if sel is None else sel
        vp, dvp = table.at(arc, rows)
        ramp = np.sqrt(self._end_sq[rows] + self._two_decel[rows] * np.maximum(rem, 0.0))
        vk = np.minimum(ramp, self._cruise[rows])
        tangent = np.stack([tu, tv], axis=-1)
        vel, acc = retime(
            vp, dvp, np.stack([du, dv], axis=-1), np.stack([ddu, ddv], axis=-1), tangent, vk
        )
        return (u, v, vel[:, 0], vel[:, 1], acc[:, 0], acc[:, 1], s, arc, rem, tu, tv, done)

    def at(self, t_s: float, position_px: ArrayLike, robots: ArrayLike | None = None) -> PathFrame:
        """:meth:`advance` as a :class:`PathFrame` (``position_px`` (n, 2); ``t_s`` unused)."""
        del t_s
        p = np.asarray(position_px, dtype=np.float64)
        if p.ndim != 2 or p.shape[1] != 2:
            raise PathError(f"position_px: must have shape (n, 2), got {p.shape}")
        return _frame_from_arrays(self.advance(p[:, 0], p[:, 1], robots), (p.shape[0],))
