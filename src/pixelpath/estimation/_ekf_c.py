"""The EKF with its step compiled (``pixelpath._ckernel``; the kernel is ``src/ckernel/ekf.h``).

:class:`CEkfObserver` is what :class:`~pixelpath.estimation.ekf.EkfObserver` builds when the
compiled kernels are in use (:mod:`pixelpath._kernels`). It keeps every robot's state in one
``(R, 44)`` array that the kernel updates in place, one call per step for all robots; the
attributes the Python form reads and writes (``_x``, ``_P``, ``_tracked``, ...) are views of that
array, so every method of the Python form still works on it (the public properties, the tests that
set a state). The command history stays a deque of the commands sent (the propagation's pieces are
planned here from its times, :meth:`CEkfObserver._plan`) with their values also in a ``(K, R, 2)``
table that the kernel reads.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from numpy.typing import ArrayLike

from pixelpath._kernels import ckernel
from pixelpath._types import FloatArray
from pixelpath.estimation.ekf import COMPILED, EkfObserver, _finite_time
from pixelpath.records import FlatState

__all__ = ["CEkfObserver"]

# the state row of one robot (ekf.h)
_X, _P, _CMD, _ANCHOR = 0, 6, 27, 29
_TRACKED, _ALIGNED, _GATED, _MISSES, _LAST_T = 31, 32, 33, 34, 35
_NOW, _AHEAD, _NS = 36, 40, 44
_NAN = math.nan


class CEkfObserver(EkfObserver):
    """:class:`EkfObserver` with the compiled step (the same results; see the module notes)."""

    _S: FloatArray
    _C: FloatArray
    _now_stale: bool

    # ------------------------------------------------------------------ state in one array
    def _reset_state(self) -> None:
        ck = ckernel()
        assert ck is not None, "CEkfObserver needs the compiled kernels"
        self._ck = ck
        n = self.n_robots
        self._S = np.zeros((n, _NS))
        self._K = max(8, math.ceil(self.latency_s / self.dt_s) + 8)
        self._C = np.zeros((self._K, n, 2))
        prior = [float(np.asarray(v).reshape(-1)[0]) for v in self._prior()]
        g, prm = self._geo, self.params
        self._cprm = np.array(
            [
                *(g.l11, g.l12, g.l22, g.p1, g.p2, g.cu, g.cv, g.s),
                self._a,
                self._r,
                self._rh,
                self._qp,
                self._qk,
                self._qb,
                self._sn2,
                self._tn2,
                self._align2,
                prm.gate_chi2,
                float(self.reacquire_frames),
                self.latency_s,
                self.lead_s,
                *prior,
            ]
        ).tobytes()
        super()._reset_state()
        # refill the command table from the history (a reset keeps it)
        for _, seq, s, w in self._commands:
            self._write_command(seq, s, w)

    def _cols(self, lo: int, hi: int) -> tuple[Any, ...]:
        if self._scalar:
            return tuple(self._S[0, lo:hi].tolist())
        return tuple(self._S[:, k] for k in range(lo, hi))

    def _set_cols(self, lo: int, values: tuple[Any, ...]) -> None:
        for k, value in enumerate(values):
            self._S[:, lo + k] = value
        self._now_stale = True  # the state was set from outside a step: NOW is not its output

    @property
    def _x(self) -> tuple[Any, ...]:
        return self._cols(_X, _X + 6)

    @_x.setter
    def _x(self, value: tuple[Any, ...]) -> None:
        self._set_cols(_X, value)

    @property
    def _P(self) -> tuple[Any, ...]:
        return self._cols(_P, _P + 21)

    @_P.setter
    def _P(self, value: tuple[Any, ...]) -> None:
        self._set_cols(_P, value)

    @property
    def _cmd(self) -> tuple[Any, Any]:
        return self._cols(_CMD, _CMD + 2)

    @_cmd.setter
    def _cmd(self, value: tuple[Any, Any]) -> None:
        self._set_cols(_CMD, value)

    @property
    def _anchor(self) -> tuple[Any, Any]:
        return self._cols(_ANCHOR, _ANCHOR + 2)

    @_anchor.setter
    def _anchor(self, value: tuple[Any, Any]) -> None:
        self._set_cols(_ANCHOR, value)

    def predicted(self) -> FlatState:
        if self.latency_s > 0.0 or self._now_stale:  # NOW is at the arrival time, or stale
            return super().predicted()
        s = self._S  # at the capture time, which is the arrival time without latency
        return FlatState(s[:, _NOW : _NOW + 2].copy(), s[:, _NOW + 2 : _NOW + 4].copy())

    def _flag(self, k: int) -> Any:
        return self._S.item(k) != 0.0 if self._scalar else self._S[:, k] != 0.0

    @property
    def _tracked(self) -> Any:
        return self._flag(_TRACKED)

    @_tracked.setter
    def _tracked(self, value: Any) -> None:
        self._S[:, _TRACKED] = value

    @property
    def _aligned(self) -> Any:
        return self._flag(_ALIGNED)

    @_aligned.setter
    def _aligned(self, value: Any) -> None:
        self._S[:, _ALIGNED] = value
        self._now_stale = True

    @property
    def _gated(self) -> Any:
        return self._flag(_GATED)

    @_gated.setter
    def _gated(self, value: Any) -> None:
        self._S[:, _GATED] = value

    @property
    def _misses(self) -> Any:
        if self._scalar:
            return int(self._S.item(_MISSES))
        return self._S[:, _MISSES].astype(np.int64)

    @_misses.setter
    def _misses(self, value: Any) -> None:
        self._S[:, _MISSES] = value

    @property
    def _last_t(self) -> Any:
        return self._S.item(_LAST_T) if self._scalar else self._S[:, _LAST_T]

    @_last_t.setter
    def _last_t(self, value: Any) -> None:
        self._S[:, _LAST_T] = value

    # ------------------------------------------------------------------ commands
    def _write_command(self, seq: int, s: Any, w: Any) -> None:
        slot = seq % self._K
        self._C[slot, :, 0] = s
        self._C[slot, :, 1] = w

    def _append(self, t: float, s: Any, w: Any) -> None:
        super()._append(t, s, w)
        if len(self._commands) > self._K:  # a longer history than planned for: a larger table
            while len(self._commands) > self._K:
                self._K *= 2
            self._C = np.zeros((self._K, self.n_robots, 2))
            for _, seq, si, wi in self._commands:
                self._write_command(seq, si, wi)
        else:
            self._write_command(self._seq, s, w)

    def push_command(self, t_s: float, speed_mps: ArrayLike, turn_radps: ArrayLike) -> None:
        t = _finite_time("push_command", t_s)
        try:
            s = np.ascontiguousarray(speed_mps, dtype=np.float64)
            w = np.ascontiguousarray(turn_radps, dtype=np.float64)
        except (TypeError, ValueError):
            s = w = np.zeros(0)
        if self._scalar or s.shape != (self.n_robots,) or w.shape != (self.n_robots,):
            super().push_command(t_s, speed_mps, turn_radps)  # its checks, and one robot's floats
            return
        # the table's slot holds the command read as sent (an absurd one as a stop); the history
        # keeps a copy (_append's regrowing reads it)
        if len(self._commands) + 1 > self._K:
            super().push_command(t, s, w)
            return
        slot = (self._seq + 1) % self._K
        self._ck.ekf_push(self._C, slot, s, w)
        self._seq += 1
        cmds = self._commands
        cmds.append((t, self._seq, self._C[slot, :, 0].copy(), self._C[slot, :, 1].copy()))
        horizon = t - self.latency_s - 2.0 * self.dt_s
        while len(cmds) > 1 and cmds[1][0] <= horizon:
            cmds.popleft()

    def correct(self, speed_mps: ArrayLike, turn_radps: ArrayLike) -> tuple[FloatArray, FloatArray]:
        s = np.ascontiguousarray(speed_mps, dtype=np.float64)
        w = np.ascontiguousarray(turn_radps, dtype=np.float64)
        if s.shape != (self.n_robots,) or w.shape != (self.n_robots,):
            return super().correct(s, w)
        out_s, out_w = np.empty(self.n_robots), np.empty(self.n_robots)
        self._ck.ekf_correct(self._S, s, w, out_s, out_w)
        return out_s, out_w

    def correct1(self, speed_mps: float, turn_radps: float) -> tuple[float, float]:
        if speed_mps == 0.0 and turn_radps == 0.0:
            return 0.0, 0.0
        return speed_mps / self._S.item(4), turn_radps - self._S.item(5)

    def scale1(self) -> float:
        return float(self._S.item(4))

    @property
    def speed_scale(self) -> FloatArray:
        return self._S[:, 4].copy()

    # ------------------------------------------------------------------ the step
    def _plan(self, t0: float, t1: float, applied: int) -> tuple[tuple[float, ...], int]:
        """:meth:`EkfObserver._propagate`'s pieces from ``t0`` to ``t1``, without their values.

        ``(final, slot, a, tau, slot, a, tau, ...)``: each piece's command (its slot in the
        table, -1 for the command in force), lag factor and length, and the slot of the command
        in force afterwards (-1: unchanged); and the new ``applied``. The same walk as
        ``_propagate``, case for case.
        """
        cmds = self._commands
        k = self._K
        if cmds and t1 > t0:
            tj, sj = cmds[-1][0], cmds[-1][1]
            if sj <= applied:
                return (-1.0, -1.0, 0.0, t1 - t0), applied
            if sj == applied + 1 and t0 <= tj < t1:
                slot = float(sj % k)
                if tj > t0:
                    return (slot, -1.0, 0.0, tj - t0, slot, self._a, t1 - tj), sj
                return (slot, slot, self._a, t1 - tj), sj
        pieces: list[float] = []
        t, a, cur = t0, 0.0, -1.0
        for tj, sj, _, _ in cmds:
            if sj <= applied:
                continue
            if tj >= t1:
                break
            if tj > t or a > 0.0:
                pieces += (cur, a, max(tj - t, 0.0))
                t = max(t, tj)
            cur, applied, a = float(sj % k), sj, self._a
        if t1 > t or a > 0.0:
            pieces += (cur, a, max(t1 - t, 0.0))
        return (cur, *pieces), applied

    def _plans(self, t: float) -> tuple[tuple[float, ...], tuple[float, ...]]:
        """The propagation before the update (delayed time -> capture) and after it (capture ->
        arrival, with latency), as :meth:`EkfObserver.step1` makes them."""
        t_cap = t - self.latency_s
        td = self._t_delayed
        pre: tuple[float, ...] = ()
        if td is not None and t_cap > td:
            pre, self._applied = self._plan(td, t_cap, self._applied)
        self._t_delayed = t_cap
        post: tuple[float, ...] = ()
        if self.latency_s > 0.0:
            post = self._plan(t_cap, t, self._applied)[0]
        return pre, post

    def step1(
        self, t_s: float, u_px: float, v_px: float, heading_img_rad: float = _NAN
    ) -> tuple[float, float, float, float]:
        pre, post = self._plans(t_s)
        out = self._ck.ekf_step1(
            self._cprm, self._S, self._C, u_px, v_px, heading_img_rad, t_s, pre, post
        )
        self._now_stale = False
        self._ahead1 = out[4:]
        return out[:4]  # type: ignore[no-any-return]

    def state1(self) -> tuple[bool, float, float, float, float, float]:
        if (
            self.latency_s > 0.0 or self._now_stale
        ):  # the velocity at the capture time, not the arrival's
            return super().state1()
        s = self._S
        return (s.item(_TRACKED) != 0.0, s.item(_LAST_T), *s[0, _NOW : _NOW + 4].tolist())

    def _step_n(self, t: float, y: FloatArray, yh: FloatArray) -> FlatState:
        pre, post = self._plans(t)
        self._ck.ekf_step(
            self._cprm,
            self._S,
            self._C,
            np.ascontiguousarray(y, dtype=np.float64),
            np.ascontiguousarray(yh, dtype=np.float64),
            t,
            pre,
            post,
        )
        self._now_stale = False
        s = self._S
        self._ahead_n = FlatState(
            s[:, _AHEAD : _AHEAD + 2].copy(), s[:, _AHEAD + 2 : _AHEAD + 4].copy()
        )
        return FlatState(s[:, _NOW : _NOW + 2].copy(), s[:, _NOW + 2 : _NOW + 4].copy())


COMPILED.append(CEkfObserver)  # EkfObserver(...) builds this one when the kernels are compiled
