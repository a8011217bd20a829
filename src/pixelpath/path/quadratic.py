"""C¹ piecewise-quadratic paths through image waypoints, with exact closest-point queries.

The curve is the paper's path (Rao, Kumar and Taylor, ICRA 2005, Sec. IV) with the corrections of
docs/math.md §5–6:

* segment ``i`` is ``c_i(σ) = a2ⁱ σ² + a1ⁱ σ + a0ⁱ`` for ``σ ∈ [0, h_i]``, with chord-length
  parameters ``h_i = |P_i − P_{i−1}|`` [px], so the global parameter ``s ∈ [0, S]`` is measured in
  pixels of chord length (it is *not* arc length, see :meth:`QuadraticPath.arc_length`);
* the waypoint slopes ``m_i = dc/ds(P_i)`` satisfy ``m_{i−1} + m_i = 2Δ_i`` with
  ``Δ_i = (P_i − P_{i−1}) / h_i``, so ``a1ⁱ = m_{i−1}`` and ``a2ⁱ = (m_i − m_{i−1}) / (2 h_i)``; one
  free condition (the ``end`` argument) fixes the whole family;
* the closest point solves the *corrected* eq. (17),
  ``2|a2|²σ³ + 3(a1·a2)σ² + (|a1|² + 2 a2·(a0 − c))σ + a1·(a0 − c) = 0``, without dividing by
  ``|a2|²``, and compares the admissible real roots with both ends of the admissible interval.

Everything here is pure numpy: no I/O, no clocks, no plotting.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Literal, TypeAlias

import numpy as np
from numpy.typing import ArrayLike

from pixelpath._types import BoolArray, FloatArray, IntArray
from pixelpath.errors import PathError

__all__ = ["END_CONDITIONS", "Closest", "EndCondition", "QuadraticPath"]


EndCondition: TypeAlias = Literal["midpoint", "linear", "tangent", "min_energy"]
"""The free condition that completes the C¹ interpolation conditions (docs/math.md §5)."""

END_CONDITIONS: tuple[EndCondition, ...] = ("midpoint", "linear", "tangent", "min_energy")
"""Every accepted value of ``end``, the default first."""

MAX_WAYPOINT_PX = 1e6
"""Largest accepted |coordinate| of a waypoint [px] (about 100 times any real image)."""

# Gauss–Legendre rule for arc lengths of nearly straight segments (closed form loses digits there).
_GL_X, _GL_W = np.polynomial.legendre.leggauss(16)
_GL_T: FloatArray = 0.5 * (_GL_X + 1.0)  # nodes on [0, 1]
_GL_WT: FloatArray = 0.5 * _GL_W  # weights on [0, 1]

# Use the closed-form arc length when the tangent turns "enough" over the segment:
# |c''| h >= _CLOSED_FORM_MIN_TURN * max|c'|.  Below it the closed form cancels (relative error
# ~ eps / ratio) while the 16-point rule is exact to rounding (|c'| has no zero within ~h/ratio).
_CLOSED_FORM_MIN_TURN = 1e-3
# Straight-segment test for the closest-point cubic (docs/math.md §6), in the scaled variable x = σ/h.
_LINEAR_RTOL = 1e-12
# Closest-point queries are processed in blocks of about this many (query, segment) pairs, so the
# (3 or 5, q, N) work arrays stay cache-sized (~128-640 kB) whatever the number of queries.
_PAIRS_PER_BLOCK = 1 << 14
_HALF_SQRT3 = 0.5 * math.sqrt(3.0)


def _readonly(a: ArrayLike) -> FloatArray:
    arr = np.array(a, dtype=np.float64, copy=True)
    arr.setflags(write=False)
    return arr


def _index_text(index: tuple[int, ...]) -> str:
    return "[" + ", ".join(str(int(i)) for i in index) + "]"


def _as_points(points: ArrayLike, name: str, *, batch: bool) -> FloatArray:
    """Validate ``points`` as float64 ``(n, 2)``, or ``(..., 2)`` if ``batch``."""
    expected = "(..., 2)" if batch else "(n, 2)"
    try:
        arr = np.asarray(points)
    except (TypeError, ValueError) as exc:  # ragged nested sequences
        raise PathError(f"{name}: must be a numeric array of shape {expected}, got {exc}") from None
    if arr.dtype.kind not in "iuf":
        raise PathError(f"{name}: must be a real numeric array, got dtype {arr.dtype}")
    if (batch and (arr.ndim < 1 or arr.shape[-1] != 2)) or (
        not batch and (arr.ndim != 2 or arr.shape[1] != 2)
    ):
        raise PathError(f"{name}: must have shape {expected}, got {arr.shape}")
    out = arr.astype(np.float64)
    bad = ~np.isfinite(out)
    if bad.any():
        where = tuple(int(i) for i in np.argwhere(bad)[0])
        value = out[where]
        what = "NaN" if math.isnan(value) else f"{value} (not finite)"
        raise PathError(f"{name}{_index_text(where[:-1])}: is {what}")
    return out


def _image_bounds(image_size_px: tuple[float, float]) -> tuple[float, float]:
    try:
        width, height = (float(x) for x in image_size_px)
    except (TypeError, ValueError):
        raise PathError(f"image_size_px: must be (width, height), got {image_size_px!r}") from None
    if not (math.isfinite(width) and math.isfinite(height) and width > 0 and height > 0):
        raise PathError(f"image_size_px: must be (width, height) > 0, got {image_size_px!r}")
    return width, height


def _unit(vector: ArrayLike, name: str) -> FloatArray:
    try:
        arr = np.asarray(vector, dtype=np.float64)
    except (TypeError, ValueError):
        raise PathError(f"{name}: must be a 2-vector, got {vector!r}") from None
    if arr.shape != (2,):
        raise PathError(f"{name}: must have shape (2,), got {arr.shape}")
    norm = math.hypot(float(arr[0]), float(arr[1]))
    if not (math.isfinite(norm) and norm > 0.0):
        raise PathError(f"{name}: must be a finite non-zero direction, got {arr.tolist()}")
    return arr / norm


def _merge_consecutive(points: FloatArray, tol: float) -> FloatArray:
    """Drop each point within ``tol`` px of the last kept one (consecutive duplicates)."""
    if len(points) == 0:
        return points
    keep = [0]
    for i in range(1, len(points)):
        if math.dist(points[i], points[keep[-1]]) > tol:
            keep.append(i)
    return points[keep]


def _propagate(m0: FloatArray, delta: FloatArray) -> FloatArray:
    """Slopes ``m_0..m_n`` from ``m_0`` by ``m_i = 2Δ_i − m_{i−1}`` (docs/math.md §5)."""
    m = np.empty((len(delta) + 1, 2))
    m[0] = m0
    for i in range(len(delta)):
        m[i + 1] = 2.0 * delta[i] - m[i]
    return m


def _slopes(
    end: EndCondition, delta: FloatArray, h: FloatArray, tangent: FloatArray | None
) -> FloatArray:
    """Waypoint slopes ``m`` (n + 1, 2) for the chosen free condition."""
    n = len(delta)
    if n == 1:  # two waypoints: one straight segment whatever the mode
        return np.stack([delta[0], delta[0]])
    if end == "linear":
        m = np.empty((n + 1, 2))
        m[n] = delta[n - 1]
        for i in range(n, 0, -1):
            m[i - 1] = 2.0 * delta[i - 1] - m[i]
        return m
    if end == "tangent":
        if tangent is None:
            raise PathError("initial_tangent: required with end='tangent', got None")
        return _propagate(tangent, delta)
    if end == "min_energy":
        # m_i = p_i + (-1)^i m_0 with p from m_0 = 0, so 2 h_i a2ⁱ = r_i + 2(-1)^i m_0 with
        # r_i = p_i − p_{i−1}; minimising Σ |2 h_i a2ⁱ|² / (4 h_i) over m_0 gives, per coordinate,
        # m_0 = −Σ (−1)^i r_i / h_i / (2 Σ 1/h_i).
        p = _propagate(np.zeros(2), delta)
        r = np.diff(p, axis=0)
        sign = np.where(np.arange(1, n + 1) % 2 == 0, 1.0, -1.0)
        weight = 1.0 / h
        m0 = -(sign * weight) @ r / (2.0 * weight.sum())
        return _propagate(m0, delta)
    # midpoint: local three-point slopes, one-sided (chord direction) at the ends
    m = np.empty((n + 1, 2))
    m[1:n] = (h[1:, None] * delta[:-1] + h[:-1, None] * delta[1:]) / (h[1:] + h[:-1])[:, None]
    m[0] = delta[0] if tangent is None else tangent
    m[n] = delta[n - 1]
    return m


def _split_at_midpoints(
    waypoints: FloatArray, m: FloatArray, delta: FloatArray, h: FloatArray
) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray]:
    """Two C¹ quadratic pieces per chord with end slopes ``m_{i−1}``, ``m_i``.

    With ``g = h_i / 2`` the knot slope ``k = 2Δ_i − (m_{i−1} + m_i) / 2`` is the one for which the
    two pieces, each with a linearly varying slope, cover the chord exactly:
    ``g (m_{i−1} + k) / 2 + g (k + m_i) / 2 = h_i Δ_i``.
    """
    g = 0.5 * h[:, None]
    m_start, m_end = m[:-1], m[1:]
    k = 2.0 * delta - 0.5 * (m_start + m_end)
    knot = waypoints[:-1] + 0.5 * g * (m_start + k)
    n = len(h)
    a0 = np.empty((2 * n, 2))
    a1 = np.empty((2 * n, 2))
    a2 = np.empty((2 * n, 2))
    a0[0::2], a0[1::2] = waypoints[:-1], knot
    a1[0::2], a1[1::2] = m_start, k
    a2[0::2], a2[1::2] = (k - m_start) / (2.0 * g), (m_end - k) / (2.0 * g)
    return a2, a1, a0, np.repeat(0.5 * h, 2)


def _arc_closed(a2: FloatArray, a1: FloatArray, sigma: FloatArray) -> FloatArray:
    """``∫_0^σ |c'|`` in closed form (docs/math.md §5), written stably.

    With ``w = 2 a2`` (``c' = a1 + w σ``), ``t = σ + w·a1/|w|²`` and ``e = |w × a1| / |w|²``,
    ``|c'| = |w| √(t² + e²)`` and ``∫ |c'| = |w|/2 · (t √(t² + e²) + e² asinh(t/e))``. This equals
    the ``ln(2√(Aq) + 2Aσ + B)`` form of docs/math.md up to a constant, and it stays exact for
    ``a1 ∥ a2`` (``e = 0``, where ``c'`` may pass through zero), where the log form is 0·log 0.
    """
    wu, wv = 2.0 * a2[..., 0], 2.0 * a2[..., 1]
    w2 = wu * wu + wv * wv
    safe_w2 = np.where(w2 > 0.0, w2, 1.0)
    t0 = (wu * a1[..., 0] + wv * a1[..., 1]) / safe_w2
    e = np.abs(wu * a1[..., 1] - wv * a1[..., 0]) / safe_w2
    has_e = e > 1e-100
    safe_e = np.where(has_e, e, 1.0)

    def antiderivative(t: FloatArray) -> FloatArray:
        log_term = np.where(has_e, e * e * np.arcsinh(t / safe_e), 0.0)
        return t * np.hypot(t, e) + log_term

    t1 = sigma + t0
    return 0.5 * np.sqrt(w2) * (antiderivative(t1) - antiderivative(t0))


def _arc_gauss(a2: FloatArray, a1: FloatArray, sigma: FloatArray) -> FloatArray:
    """``∫_0^σ |c'|`` by 16-point Gauss–Legendre (for nearly straight segments)."""
    nodes = sigma[..., None] * _GL_T
    du = 2.0 * a2[..., 0, None] * nodes + a1[..., 0, None]
    dv = 2.0 * a2[..., 1, None] * nodes + a1[..., 1, None]
    return sigma * (np.hypot(du, dv) @ _GL_WT)


def _real_stationary_points(
    k3: FloatArray, k2: FloatArray, k1: FloatArray, k0: FloatArray
) -> FloatArray:
    """Real roots of ``k3 x³ + k2 x² + k1 x + k0`` (``k3 ≥ 0``), shape ``(3,) + broadcast shape``.

    Closed form (trigonometric for three real roots, Cardano in the cancellation-free form for one),
    then two guarded Newton steps on the unnormalised cubic. Where there is one real root the two
    remaining slots hold the real part of the complex pair: near a double root that is where the
    missing minimum is, and any value is harmless because the caller only uses these as candidates.
    Nearly linear cubics (``|k3| + |k2| ≤ 1e-12 (|k1| + |k0|)``) use ``x = −k0 / k1``.
    Never NaN: a slot without a finite value holds 0.
    """
    shape = np.broadcast_shapes(k3.shape, k2.shape, k1.shape, k0.shape)
    # Lanes where a formula is undefined (k3 = 0, k1 = 0, u = 0) produce inf/NaN under errstate; each
    # such lane is overwritten by the branch that applies there, and non-finite leftovers become 0.
    with np.errstate(all="ignore"):
        linear = (np.abs(k3) + np.abs(k2)) <= _LINEAR_RTOL * (np.abs(k1) + np.abs(k0))
        x_linear = -k0 / k1
        inv_k3 = 1.0 / k3  # k3 = 0 only where a2 = 0, which is linear
        shift = k2 * inv_k3 / 3.0  # x = t − b/3 for the monic cubic x³ + b x² + c x + d
        c = k1 * inv_k3
        p3 = c / 3.0 - shift * shift  # p / 3 of the depressed cubic t³ + p t + q
        q2 = shift * shift * shift + 0.5 * (k0 * inv_k3 - shift * c)  # q / 2
        disc = q2 * q2 + p3 * p3 * p3

        # three real roots (disc <= 0, hence p3 <= 0): t = 2√(−p/3) cos(θ − 2πk/3)
        neg_p3 = np.maximum(-p3, 0.0)
        root_p = np.sqrt(neg_p3)
        cube = neg_p3 * root_p
        # (a triple root has cube = 0 and q2 = 0: cos3 = 0 and t = 0, as it should)
        cos3 = np.minimum(np.maximum(-q2 / np.where(cube > 0.0, cube, 1.0), -1.0), 1.0)
        theta = np.arccos(cos3) / 3.0  # in [0, π/3]
        r_cos, r_sin = 2.0 * root_p * np.cos(theta), 2.0 * root_p * np.sin(theta)

        # one real root: u³ = −q/2 − sign(q)√disc has no cancellation, and u v = −p/3
        u = np.cbrt(-q2 - np.copysign(np.sqrt(np.maximum(disc, 0.0)), q2))
        real = u - p3 / u
        pair = -0.5 * real

        three = disc <= 0.0
        x = np.empty((3, *shape))
        x[0] = np.where(three, r_cos, real)
        # cos(θ ∓ 2π/3) = −cos θ / 2 ± (√3/2) sin θ
        x[1] = np.where(three, -0.5 * r_cos + _HALF_SQRT3 * r_sin, pair)
        x[2] = np.where(three, -0.5 * r_cos - _HALF_SQRT3 * r_sin, pair)
        x = np.where(linear, x_linear, x - shift)
        x = np.where(np.isfinite(x), x, 0.0)
        g = ((k3 * x + k2) * x + k1) * x + k0
        for step in range(2):  # Newton polish, kept only where it reduces |g| (NaN never does)
            x_new = x - g / ((3.0 * k3 * x + 2.0 * k2) * x + k1)
            g_new = ((k3 * x_new + k2) * x_new + k1) * x_new + k0
            better = np.abs(g_new) < np.abs(g)
            x = np.where(better, x_new, x)
            if step == 0:
                g = np.where(better, g_new, g)
    return x


@dataclass(frozen=True, slots=True, eq=False)
class Closest:
    """Result of :meth:`QuadraticPath.closest` (read-only arrays).

    Attributes
    ----------
    s : ndarray, shape (...)
        Path parameter of the closest point [px of chord length, in ``[0, S]``].
    point_px : ndarray, shape (..., 2)
        The closest point on the path [px].
    distance_px : ndarray, shape (...)
        Euclidean distance from the query to ``point_px`` [px].
    """

    s: FloatArray
    point_px: FloatArray
    distance_px: FloatArray

    def __post_init__(self) -> None:
        for name in ("s", "point_px", "distance_px"):
            object.__setattr__(self, name, _readonly(getattr(self, name)))


@dataclass(frozen=True, slots=True, eq=False, repr=False)
class QuadraticPath:
    """An immutable C¹ piecewise-quadratic curve in the image, parameterised by chord length.

    Build it with :meth:`from_waypoints`. Segment ``j`` covers ``s ∈ [s0[j], s0[j] + h[j]]`` and is
    ``c(s) = a2[j] σ² + a1[j] σ + a0[j]`` with ``σ = s − s0[j]``. ``s`` is measured in px of chord
    length: at every waypoint ``s`` equals the summed chord lengths before it (``waypoint_s``), and
    ``|dc/ds|`` is near, but not equal to, 1 (use :meth:`arc_length` for true image distance).

    Attributes
    ----------
    waypoints_px : ndarray, shape (n_waypoints, 2)
        The interpolated waypoints [px], after merging consecutive duplicates.
    waypoint_s : ndarray, shape (n_waypoints,)
        Parameter of each waypoint [px]; ``point(waypoint_s) == waypoints_px``.
    end : {"midpoint", "linear", "tangent", "min_energy"}
        The free condition used (see :meth:`from_waypoints`).
    a2, a1, a0 : ndarray, shape (n_segments, 2)
        Per-segment coefficients [px⁻¹, 1, px]. With ``end="midpoint"`` there are two segments per
        chord (a knot at each chord's parameter midpoint); otherwise one.
    h : ndarray, shape (n_segments,)
        Segment parameter lengths [px], all > 0.
    s0 : ndarray, shape (n_segments,)
        Parameter at the start of each segment [px]; ``s0[0] == 0``.

    Examples
    --------
    >>> path = QuadraticPath.from_waypoints([[100, 100], [300, 150], [500, 100]])
    >>> path.point(path.waypoint_s).round(9).tolist()  # through every waypoint
    [[100.0, 100.0], [300.0, 150.0], [500.0, 100.0]]
    >>> hit = path.closest([[300.0, 170.0]])  # exact, batched over queries
    >>> round(float(hit.distance_px[0]), 6)
    20.0
    """

    waypoints_px: FloatArray
    waypoint_s: FloatArray
    end: EndCondition
    a2: FloatArray
    a1: FloatArray
    a0: FloatArray
    h: FloatArray
    s0: FloatArray
    _arc_start: FloatArray = field(init=False)  # (n_segments + 1,) cumulative true arc length
    _closed_form: BoolArray = field(init=False)  # (n_segments,) arc length by closed form?
    _scaled: FloatArray = field(init=False)  # (8, n_segments) closest-point coefficients
    _s_max: float = field(init=False)

    def __post_init__(self) -> None:
        for name in ("waypoints_px", "waypoint_s", "a2", "a1", "a0", "h", "s0"):
            object.__setattr__(self, name, _readonly(getattr(self, name)))
        if self.end not in END_CONDITIONS:
            raise PathError(f"end: must be one of {list(END_CONDITIONS)}, got {self.end!r}")
        n_seg = self.h.shape[0] if self.h.ndim == 1 else -1
        if n_seg < 1:
            raise PathError(f"h: must have shape (n_segments,) with n >= 1, got {self.h.shape}")
        for name in ("a2", "a1", "a0"):
            shape = getattr(self, name).shape
            if shape != (n_seg, 2):
                raise PathError(f"{name}: must have shape ({n_seg}, 2), got {shape}")
        if self.s0.shape != (n_seg,):
            raise PathError(f"s0: must have shape ({n_seg},), got {self.s0.shape}")
        if self.waypoints_px.ndim != 2 or self.waypoints_px.shape[1:] != (2,):
            raise PathError(f"waypoints_px: must have shape (n, 2), got {self.waypoints_px.shape}")
        if self.waypoint_s.shape != self.waypoints_px.shape[:1]:
            raise PathError(
                f"waypoint_s: must have shape {self.waypoints_px.shape[:1]}, "
                f"got {self.waypoint_s.shape}"
            )
        if not np.all(self.h > 0.0):
            raise PathError(f"h: must all be > 0, got min {float(np.min(self.h))}")

        speed0 = np.hypot(self.a1[:, 0], self.a1[:, 1])
        end_slope = self.a1 + 2.0 * self.a2 * self.h[:, None]
        speed1 = np.hypot(end_slope[:, 0], end_slope[:, 1])
        turn = 2.0 * np.hypot(self.a2[:, 0], self.a2[:, 1]) * self.h
        closed = turn >= _CLOSED_FORM_MIN_TURN * np.maximum(speed0, speed1)
        closed.setflags(write=False)
        object.__setattr__(self, "_closed_form", closed)
        arcs = self._partial_arc(np.arange(n_seg), self.h)
        object.__setattr__(self, "_arc_start", _readonly(np.concatenate([[0.0], np.cumsum(arcs)])))
        object.__setattr__(self, "_s_max", float(self.s0[-1] + self.h[-1]))
        # In x = σ / h ∈ [0, 1] a segment is A x² + B x + a0 (all in px); the cubic coefficients
        # that do not depend on the query are 2|A|², 3 A·B and |B|².
        au, av = self.a2[:, 0] * self.h**2, self.a2[:, 1] * self.h**2
        bu, bv = self.a1[:, 0] * self.h, self.a1[:, 1] * self.h
        scaled = np.stack(
            [
                au,
                av,
                bu,
                bv,
                2.0 * (au * au + av * av),
                3.0 * (au * bu + av * bv),
                bu * bu + bv * bv,
                self.s0 + self.h,
            ]
        )
        object.__setattr__(self, "_scaled", _readonly(scaled))

    # ------------------------------------------------------------------ construction
    @classmethod
    def from_waypoints(
        cls,
        points_px: ArrayLike,
        *,
        end: EndCondition = "midpoint",
        initial_tangent: ArrayLike | None = None,
        image_size_px: tuple[float, float] | None = None,
        merge_tol_px: float = 1e-6,
    ) -> QuadraticPath:
        """Interpolate waypoints with a C¹ piecewise-quadratic curve (docs/math.md §5).

        The curve passes exactly (to rounding) through every waypoint, with chord-length segment
        parameters. The C¹ conditions leave one 2-vector free; ``end`` chooses it:

        ``"midpoint"`` (default)
            Local slopes ``m_i = (h_{i+1}Δ_i + h_iΔ_{i+1}) / (h_i + h_{i+1})`` at interior waypoints
            (the slope of the parabola through three consecutive waypoints), ``m_0 = Δ_1`` (or the
            unit ``initial_tangent`` if given) and ``m_n = Δ_n``; each chord is then split at its
            parameter midpoint into two quadratics that meet C¹ (two segments per chord). Nothing
            propagates from one chord to the next, so it does not oscillate: on evenly spaced
            zig-zag waypoints the curve stays inside the waypoints' range, where the other modes
            overshoot more and more with the number of waypoints (with uneven spacing a small
            overshoot remains, ~1.5 px for 20/60 px chords against ~90 px for ``"linear"``:
            three-point slopes are not shape-preserving). It is the default for that reason.
        ``"linear"``
            The paper's condition: the last segment is straight (``a2 = 0``), and the slopes are
            recursed backwards from ``m_{n−1} = m_n = Δ_n``. Arrives straight, but any error in the
            slopes propagates undamped (``δm_i = (−1)^i δm_0``) and zig-zag data resonate.
        ``"tangent"``
            The first slope is fixed, ``m_0 = initial_tangent / |initial_tangent|`` (a unit vector:
            under chord-length parameters ``|dc/ds| ≈ 1``), e.g. the robot's current heading in the
            image, and the recursion runs forwards. Smooth start; as oscillatory as ``"linear"``.
        ``"min_energy"``
            ``m_0`` minimises the bending energy ``Σ h_i |a2ⁱ|²`` (``∝ ∫ |c''|² ds``). The slopes
            are affine in ``m_0``, so this is a 2-parameter least-squares problem with a
            closed-form solution. About halves the overshoot of ``"linear"``; still non-local.

        With two distinct waypoints every mode gives one straight segment (``initial_tangent``
        is then ignored).

        Parameters
        ----------
        points_px : array_like, shape (n, 2)
            Waypoints in the image [px], pixel convention of the package (u right, v down).
        end : {"midpoint", "linear", "tangent", "min_energy"}, optional
            The free condition, see above. Default ``"midpoint"``.
        initial_tangent : array_like, shape (2,), optional
            Direction of the path at the first waypoint, in image coordinates (only its direction
            is used). Required for ``"tangent"``; optional for ``"midpoint"`` (replaces ``Δ_1`` as
            the first slope); not accepted for the other modes.
        image_size_px : (float, float), optional
            ``(width, height)``; if given, every waypoint must lie in the image,
            ``[-0.5, width - 0.5] × [-0.5, height - 0.5]``. The curve between waypoints is not
            checked.
        merge_tol_px : float, optional
            A waypoint within this distance [px] of the previous kept one is dropped. Default 1e-6.

        Returns
        -------
        QuadraticPath

        Raises
        ------
        PathError
            Wrong shape or dtype, a NaN or infinite coordinate, a coordinate beyond ±1e6 px
            (:data:`MAX_WAYPOINT_PX`), a waypoint outside the image, fewer
            than two distinct waypoints, an unknown ``end``, or a missing, zero or misplaced
            ``initial_tangent``. The message names the offending index or argument.
        """
        points = _as_points(points_px, "points_px", batch=False)
        far = np.abs(points).max(axis=-1) > MAX_WAYPOINT_PX
        if far.any():
            i = int(np.flatnonzero(far)[0])
            raise PathError(
                f"points_px[{i}]: coordinates must be within ±{MAX_WAYPOINT_PX:g} px, got "
                f"({points[i, 0]:.6g}, {points[i, 1]:.6g})"
            )
        try:
            tol = float(merge_tol_px)
        except (TypeError, ValueError):
            tol = math.nan
        if not (math.isfinite(tol) and tol >= 0.0):
            raise PathError(f"merge_tol_px: must be a finite number >= 0, got {merge_tol_px!r}")
        if end not in END_CONDITIONS:
            raise PathError(f"end: must be one of {list(END_CONDITIONS)}, got {end!r}")
        tangent: FloatArray | None = None
        if initial_tangent is not None:
            if end not in ("tangent", "midpoint"):
                raise PathError(
                    f"initial_tangent: only used with end='tangent' or 'midpoint', got end={end!r}"
                )
            tangent = _unit(initial_tangent, "initial_tangent")
        elif end == "tangent":
            raise PathError("initial_tangent: required with end='tangent', got None")
        if image_size_px is not None:
            width, height = _image_bounds(image_size_px)
            outside = (
                (points[:, 0] < -0.5)
                | (points[:, 0] > width - 0.5)
                | (points[:, 1] < -0.5)
                | (points[:, 1] > height - 0.5)
            )
            if outside.any():
                i = int(np.flatnonzero(outside)[0])
                raise PathError(
                    f"points_px[{i}]: ({points[i, 0]:g}, {points[i, 1]:g}) is outside the image "
                    f"[-0.5, {width - 0.5:g}] x [-0.5, {height - 0.5:g}]"
                )

        waypoints = _merge_consecutive(points, tol)
        if len(waypoints) < 2:
            raise PathError(
                f"points_px: need at least 2 distinct waypoints, got {len(waypoints)} after "
                f"merging consecutive points within merge_tol_px={tol:g} ({len(points)} given)"
            )
        chord = np.diff(waypoints, axis=0)
        h = np.hypot(chord[:, 0], chord[:, 1])
        delta = chord / h[:, None]
        waypoint_s = np.concatenate([[0.0], np.cumsum(h)])
        m = _slopes(end, delta, h, tangent)
        if end == "midpoint" and len(h) > 1:
            a2, a1, a0, h_seg = _split_at_midpoints(waypoints, m, delta, h)
            s0 = np.empty(len(h_seg))
            s0[0::2] = waypoint_s[:-1]
            s0[1::2] = waypoint_s[:-1] + 0.5 * h
        else:
            a0, a1 = waypoints[:-1], m[:-1]
            a2 = (m[1:] - m[:-1]) / (2.0 * h[:, None])
            h_seg, s0 = h, waypoint_s[:-1]
        return cls(
            waypoints_px=waypoints,
            waypoint_s=waypoint_s,
            end=end,
            a2=a2,
            a1=a1,
            a0=a0,
            h=h_seg,
            s0=s0,
        )

    # ------------------------------------------------------------------ basic properties
    @property
    def n_segments(self) -> int:
        """Number of quadratic segments."""
        return int(self.h.shape[0])

    @property
    def s_max(self) -> float:
        """``S``, the parameter at the end of the path [px of chord length]."""
        return self._s_max

    @property
    def length_px(self) -> float:
        """True arc length of the path in the image [px] (not ``s_max``)."""
        return float(self._arc_start[-1])

    def bending_energy(self) -> float:
        """``Σ h_j |a2ʲ|²`` [px⁻¹], minimised by ``end="min_energy"`` (``= ∫|c''|² ds / 4``)."""
        return float(np.sum(self.h * np.sum(self.a2 * self.a2, axis=-1)))

    def __repr__(self) -> str:
        return (
            f"QuadraticPath(n_waypoints={len(self.waypoints_px)}, n_segments={self.n_segments}, "
            f"end={self.end!r}, s_max={self.s_max:.6g}, length_px={self.length_px:.6g})"
        )

    # ------------------------------------------------------------------ evaluation
    def _locate(self, s: ArrayLike) -> tuple[IntArray, FloatArray]:
        """Segment index and local parameter σ for ``s`` clipped to ``[0, S]`` (same shape as s)."""
        s_arr = np.clip(np.asarray(s, dtype=np.float64), 0.0, self.s_max)
        idx = np.clip(np.searchsorted(self.s0, s_arr, side="right") - 1, 0, self.n_segments - 1)
        return idx, s_arr - self.s0[idx]

    def point(self, s: ArrayLike) -> FloatArray:
        """Point on the path.

        Parameters
        ----------
        s : array_like, shape (...)
            Path parameter [px]; clipped to ``[0, S]``. NaN gives NaN.

        Returns
        -------
        ndarray, shape (..., 2)
            ``c(s)`` [px].
        """
        idx, sigma = self._locate(s)
        sig = sigma[..., None]
        return (self.a2[idx] * sig + self.a1[idx]) * sig + self.a0[idx]

    def tangent(self, s: ArrayLike) -> FloatArray:
        """First derivative ``dc/ds`` (not normalised) [px/px], shape ``s.shape + (2,)``.

        Continuous everywhere (the path is C¹); ``s`` is clipped to ``[0, S]``.
        """
        idx, sigma = self._locate(s)
        return 2.0 * self.a2[idx] * sigma[..., None] + self.a1[idx]

    def unit_tangent(self, s: ArrayLike) -> FloatArray:
        """``dc/ds / |dc/ds|``, shape ``s.shape + (2,)``.

        Where ``dc/ds = 0`` (a cusp, only possible when the waypoints double back), the direction
        just after the cusp, ``a2 / |a2|``, is returned.
        """
        idx, sigma = self._locate(s)
        d = 2.0 * self.a2[idx] * sigma[..., None] + self.a1[idx]
        norm = np.hypot(d[..., 0], d[..., 1])[..., None]
        a2 = self.a2[idx]
        a2_norm = np.hypot(a2[..., 0], a2[..., 1])[..., None]
        fallback = a2 / np.where(a2_norm > 0.0, a2_norm, 1.0)
        return np.where(norm > 0.0, d / np.where(norm > 0.0, norm, 1.0), fallback)

    def second_derivative(self, s: ArrayLike) -> FloatArray:
        """``d²c/ds² = 2 a2`` [px⁻¹], shape ``s.shape + (2,)``.

        Piecewise constant; at a knot the value of the following segment is returned.
        """
        idx, _ = self._locate(s)
        return 2.0 * self.a2[idx]

    # ------------------------------------------------------------------ arc length
    def _partial_arc(self, idx: IntArray, sigma: FloatArray) -> FloatArray:
        """``∫_0^σ |c'|`` on segments ``idx`` (same shapes).

        Each formula sees only its own segments: the closed form is not even evaluated where it
        would cancel (or overflow, for ``|a2|`` ~ 1e-150), nor Gauss–Legendre where it is not needed.
        """
        out = np.empty(sigma.shape)
        closed = self._closed_form[idx]
        out[closed] = _arc_closed(self.a2[idx[closed]], self.a1[idx[closed]], sigma[closed])
        gauss = ~closed
        out[gauss] = _arc_gauss(self.a2[idx[gauss]], self.a1[idx[gauss]], sigma[gauss])
        return out

    def arc_length(self, s: ArrayLike) -> FloatArray:
        """True image arc length from the start of the path to parameter ``s``.

        Per segment in closed form (docs/math.md §5, in an asinh form that is exact for a1 ∥ a2), by 16-point
        Gauss–Legendre where the segment is nearly straight (``|c''| h < 1e-3 max|c'|``).

        Parameters
        ----------
        s : array_like, shape (...)
            Path parameter [px]; clipped to ``[0, S]``.

        Returns
        -------
        ndarray, shape (...)
            Arc length [px], increasing in ``s``, ``arc_length(S) == length_px``.
        """
        idx, sigma = self._locate(s)
        return self._arc_start[idx] + self._partial_arc(idx, sigma)

    def s_at_arc_length(self, arc_px: ArrayLike) -> FloatArray:
        """Inverse of :meth:`arc_length`: the parameter at which the arc length is ``arc_px``.

        Safeguarded Newton iteration (``d arc / ds = |c'|``) inside the bracketing segment, falling
        back to bisection, vectorised over all queries; converges to ~1e-12 px.

        Parameters
        ----------
        arc_px : array_like, shape (...)
            Arc length from the start [px]; clipped to ``[0, length_px]``. NaN gives NaN.

        Returns
        -------
        ndarray, shape (...)
            Path parameter ``s`` [px].
        """
        arc = np.asarray(arc_px, dtype=np.float64)
        flat = arc.reshape(-1)
        nan = np.isnan(flat)
        target_all = np.clip(np.where(nan, 0.0, flat), 0.0, self.length_px)
        idx = np.clip(
            np.searchsorted(self._arc_start, target_all, side="right") - 1, 0, self.n_segments - 1
        )
        target = target_all - self._arc_start[idx]
        seg_arc = self._arc_start[idx + 1] - self._arc_start[idx]
        h = self.h[idx]
        sigma = np.clip(h * target / np.where(seg_arc > 0.0, seg_arc, 1.0), 0.0, h)
        lo, hi = np.zeros_like(h), h.copy()
        a2, a1 = self.a2[idx], self.a1[idx]
        tol = 1e-13 * max(self.s_max, 1.0)
        for _ in range(200):
            f = self._partial_arc(idx, sigma) - target
            lo = np.where(f <= 0.0, sigma, lo)
            hi = np.where(f >= 0.0, sigma, hi)
            d = 2.0 * a2 * sigma[:, None] + a1
            speed = np.hypot(d[:, 0], d[:, 1])
            newton = sigma - f / np.where(speed > 0.0, speed, 1.0)
            use_newton = (speed > 0.0) & (newton >= lo) & (newton <= hi)
            new = np.where(use_newton, newton, 0.5 * (lo + hi))
            step = np.abs(new - sigma)
            sigma = new
            if np.all(step <= tol):
                break
        s = self.s0[idx] + sigma
        return np.where(nan, np.nan, s).reshape(arc.shape)

    # ------------------------------------------------------------------ closest point
    def closest(
        self,
        points_px: ArrayLike,
        *,
        near_s: ArrayLike | None = None,
        window_px: float | tuple[float, float] | None = None,
    ) -> Closest:
        """Exact closest point on the path to each query point (docs/math.md §6).

        For every (query, segment) pair the stationarity condition of ``|c(σ) − q|²`` is the
        corrected eq. (17) cubic, solved in closed form (vectorised over all pairs at once, then two
        Newton steps); nearly straight pairs use the linear solution. The candidates are the real
        roots inside the admissible interval and both ends of it; the minimum distance over
        candidates and segments wins (ties go to the lower segment).

        Parameters
        ----------
        points_px : array_like, shape (..., 2)
            Query positions in the image [px].
        near_s : array_like, shape (...), optional
            Centre of a search window in parameter (broadcast against the queries), clipped to
            ``[0, S]``. Must be given together with ``window_px``.
        window_px : float or (float, float), optional
            ``f`` or ``(b, f)`` [px of parameter, >= 0]: search only ``s ∈ [near_s − b, near_s + f]
            ∩ [0, S]`` (a scalar means ``b = f``). This is the monotone progress window of docs/math.md
            §6 (``b ≈ 0``), which does not jump across self-intersections.

        Returns
        -------
        Closest
            ``s`` (...), ``point_px`` (..., 2) and ``distance_px`` (...).

        Raises
        ------
        PathError
            Bad query shape or non-finite query, ``near_s`` without ``window_px`` (or the reverse),
            a negative or NaN window, or ``near_s`` not broadcastable to the query shape.
        """
        queries = _as_points(points_px, "points_px", batch=True)
        batch_shape = queries.shape[:-1]
        flat = queries.reshape(-1, 2)
        n_query = flat.shape[0]
        if (near_s is None) != (window_px is None):
            raise PathError(
                "near_s, window_px: give both or neither, got "
                f"near_s={'None' if near_s is None else 'set'}, "
                f"window_px={'None' if window_px is None else 'set'}"
            )
        s_max = self._s_max
        window: tuple[FloatArray, FloatArray] | None = None
        if near_s is not None and window_px is not None:
            back, forward = _window(window_px)
            centre = np.asarray(near_s, dtype=np.float64)
            if centre.shape != batch_shape:
                try:
                    centre = np.broadcast_to(centre, batch_shape)
                except ValueError:
                    raise PathError(
                        f"near_s: must broadcast to the query shape {batch_shape}, "
                        f"got {centre.shape}"
                    ) from None
            centre = centre.reshape(-1)
            if np.isnan(centre).any():
                raise PathError("near_s: contains NaN")
            centre = np.minimum(np.maximum(centre, 0.0), s_max)
            window = (np.maximum(centre - back, 0.0), np.minimum(centre + forward, s_max))

        s = np.empty(n_query)
        point = np.empty((n_query, 2))
        block = max(1, _PAIRS_PER_BLOCK // self.n_segments)
        for start in range(0, n_query, block):
            sl = slice(start, start + block)
            part = None if window is None else (window[0][sl], window[1][sl])
            s[sl], point[sl] = self._closest_block(flat[sl], part)
        diff = point - flat
        distance = np.hypot(diff[:, 0], diff[:, 1])
        return Closest(
            s=s.reshape(batch_shape),
            point_px=point.reshape(*batch_shape, 2),
            distance_px=distance.reshape(batch_shape),
        )

    def _closest_block(
        self, query: FloatArray, window: tuple[FloatArray, FloatArray] | None
    ) -> tuple[FloatArray, FloatArray]:
        """Closest ``(s, point)`` for queries (q, 2), optionally within ``[w_lo, w_hi]`` (q,)."""
        first, stop = 0, self.n_segments
        if window is not None:  # only the segments that meet some window take part
            w_lo, w_hi = window
            first, stop = self._segment_range(float(w_lo.min()), float(w_hi.max()))
        au, av, bu, bv, k3, k2, bb, s_end = self._scaled[:, first:stop]
        h, s0 = self.h[first:stop], self.s0[first:stop]
        cu = self.a0[first:stop, 0] - query[:, 0, None]  # (q, N): a0 − query
        cv = self.a0[first:stop, 1] - query[:, 1, None]
        k1 = bb + 2.0 * (au * cu + av * cv)
        k0 = bu * cu + bv * cv
        roots = _real_stationary_points(k3, k2, k1, k0)
        x = np.empty((5, *cu.shape))  # candidates: both ends of the interval and three roots
        if window is None:
            x[0], x[1] = 0.0, 1.0
            x[2:] = np.minimum(np.maximum(roots, 0.0), 1.0)
        else:
            x[0] = np.minimum(np.maximum((w_lo[:, None] - s0) / h, 0.0), 1.0)
            x[1] = np.minimum(np.maximum((w_hi[:, None] - s0) / h, 0.0), 1.0)
            x[2:] = np.minimum(np.maximum(roots, x[0]), x[1])
        du = (au * x + bu) * x + cu
        dv = (av * x + bv) * x + cv
        dist2 = du * du + dv * dv
        best = dist2.min(axis=0)  # (q, N)
        if window is not None:
            best[(w_lo[:, None] > s_end) | (w_hi[:, None] < s0)] = np.inf
        seg = np.argmin(best, axis=1)  # (q,), ties go to the lower segment
        rows = np.arange(query.shape[0])
        x_best = x[np.argmin(dist2[:, rows, seg], axis=0), rows, seg]
        sigma = x_best * h[seg]
        seg += first
        sig = sigma[:, None]
        point = (self.a2[seg] * sig + self.a1[seg]) * sig + self.a0[seg]
        return self.s0[seg] + sigma, point

    def _segment_range(self, lo: float, hi: float) -> tuple[int, int]:
        """``first, stop`` such that segments ``first..stop-1`` are those meeting ``[lo, hi]``."""
        first = int(np.searchsorted(self._scaled[7], lo, side="left"))  # first with s0 + h >= lo
        stop = int(np.searchsorted(self.s0, hi, side="right"))  # one past the last with s0 <= hi
        return first, stop


def _window(window_px: float | tuple[float, float]) -> tuple[float, float]:
    try:
        if isinstance(window_px, tuple | list):
            back, forward = (float(w) for w in window_px)
        else:
            back = forward = float(window_px)
    except (TypeError, ValueError):
        raise PathError(
            f"window_px: must be a number or (back, forward), got {window_px!r}"
        ) from None
    if not (back >= 0.0 and forward >= 0.0):  # also rejects NaN
        raise PathError(f"window_px: must be >= 0, got {window_px!r}")
    return back, forward
