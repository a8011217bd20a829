"""Planar homographies as an immutable value type, batched over points.

A homography maps homogeneous 2-D points, ``q ~ M p``. Points are ``(..., 2)`` float64 arrays; the
third homogeneous coordinate is added and divided out here, once. Names say which way a homography
maps (``ground_to_image``, ``image_to_ground``); a bare matrix is only used inside functions whose
docstring says so.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import ArrayLike

from pixelpath._types import FloatArray
from pixelpath.errors import ConfigError

__all__ = ["Homography", "apply_homography", "dehomogenize", "dlt_homography", "homogenize"]


def homogenize(points: ArrayLike) -> FloatArray:
    """Append a 1 to the last axis: ``(..., 2) -> (..., 3)``."""
    p = np.asarray(points, dtype=np.float64)
    return np.concatenate([p, np.ones((*p.shape[:-1], 1))], axis=-1)


def dehomogenize(q: ArrayLike) -> FloatArray:
    """Divide by the last coordinate: ``(..., 3) -> (..., 2)`` (the paper's pi)."""
    q = np.asarray(q, dtype=np.float64)
    return np.asarray(q[..., :2] / q[..., 2:3], dtype=np.float64)


def apply_homography(matrix: ArrayLike, points: ArrayLike) -> FloatArray:
    """Map points through a 3x3 matrix ``M``: returns ``pi(M [p; 1])``.

    Parameters
    ----------
    matrix : array_like, shape (..., 3, 3)
        Homography (broadcast against the points' leading axes).
    points : array_like, shape (..., 2)

    Returns
    -------
    ndarray, shape (..., 2)
    """
    m = np.asarray(matrix, dtype=np.float64)
    p = np.asarray(points, dtype=np.float64)
    x, y = p[..., 0], p[..., 1]
    if m.ndim == 2:
        q0 = m[0, 0] * x + m[0, 1] * y + m[0, 2]
        q1 = m[1, 0] * x + m[1, 1] * y + m[1, 2]
        q2 = m[2, 0] * x + m[2, 1] * y + m[2, 2]
    else:
        q0 = m[..., 0, 0] * x + m[..., 0, 1] * y + m[..., 0, 2]
        q1 = m[..., 1, 0] * x + m[..., 1, 1] * y + m[..., 1, 2]
        q2 = m[..., 2, 0] * x + m[..., 2, 1] * y + m[..., 2, 2]
    return np.stack([q0 / q2, q1 / q2], axis=-1)


def _hartley(points: FloatArray) -> FloatArray:
    """T with ``T [p; 1]`` centred on the points and at mean distance sqrt(2) from the origin."""
    mean = points.mean(axis=0)
    dist = float(np.mean(np.linalg.norm(points - mean, axis=1)))
    s = np.sqrt(2.0) / dist if dist > 0 else 1.0
    return np.array([[s, 0.0, -s * mean[0]], [0.0, s, -s * mean[1]], [0.0, 0.0, 1.0]])


def _dlt_rows(
    src: FloatArray, dst: FloatArray, t_src: FloatArray, t_dst: FloatArray
) -> tuple[FloatArray, FloatArray, FloatArray]:
    """The DLT matrix ``A`` (2N, 9) in normalised coordinates: rows ``k`` are
    ``[0, -z c_k, y c_k]`` and rows ``N + k`` are ``[z c_k, 0, -x c_k]``; also ``c`` and ``w``."""
    c = homogenize(src) @ t_src.T
    w = homogenize(dst) @ t_dst.T
    zero = np.zeros_like(c)
    x, y, z = w[:, 0:1], w[:, 1:2], w[:, 2:3]
    rows = np.concatenate(
        [
            np.concatenate([zero, -z * c, y * c], axis=1),
            np.concatenate([z * c, zero, -x * c], axis=1),
        ],
        axis=0,
    )
    return rows, c, w


def _dlt_svd(rows: FloatArray) -> tuple[FloatArray, FloatArray]:
    """Singular values (padded with zeros to nine) and the nine right singular vectors of the DLT
    matrix, in O(N) time and memory: the SVD of the 9x9 ``R`` of a QR factorisation (the same
    values and vectors, without the (2N, 2N) ``U`` that the plain SVD builds)."""
    if rows.shape[0] >= 9:
        rows = np.asarray(np.linalg.qr(rows, mode="r"), dtype=np.float64)
    _, sv, vt = np.linalg.svd(rows, full_matrices=True)
    return np.concatenate([sv, np.zeros(9 - sv.size)]), vt


def _dlt_source_jacobian(source: ArrayLike, target: ArrayLike) -> tuple[FloatArray, FloatArray]:
    """First-order derivative of the DLT homography with respect to the source points, in O(N).

    The DLT solution is the eigenvector ``h`` of ``M = A^T A`` of the smallest eigenvalue
    ``lambda_8``. Moving one source coordinate changes two rows of ``A`` (by ``dA``), and first-order
    perturbation of a symmetric eigenproblem gives
    ``dh = -sum_{i<8} v_i v_i^T (dA^T A h + A^T dA h) / (lambda_i - lambda_8)``, with ``v_i`` and
    ``lambda_i = sigma_i^2`` from the one SVD of ``A``. The Hartley normalisations are held fixed:
    they change the (algebraic) weighting only, whose effect on the solution is of second order
    (residual times perturbation).

    Returns
    -------
    h : ndarray, shape (3, 3)
        The DLT homography, denormalised but not scaled to ``det = 1``.
    dh : ndarray, shape (N, 2, 3, 3)
        ``d h / d source[k, axis]``, at the same scale.
    """
    src = np.asarray(source, dtype=np.float64).reshape(-1, 2)
    dst = np.asarray(target, dtype=np.float64).reshape(-1, 2)
    n = src.shape[0]
    t_src, t_dst = _hartley(src), _hartley(dst)
    rows, _, w = _dlt_rows(src, dst, t_src, t_dst)
    sv, vt = _dlt_svd(rows)
    h = vt[-1]
    lam = sv * sv
    r = rows @ h
    r0, r1 = r[:n], r[n:]
    x, y, z = w[:, 0], w[:, 1], w[:, 2]
    scale = t_src[0, 0]  # d c / d source = scale * e_axis
    dmh = np.empty((n, 2, 9))
    for axis in (0, 1):
        # dA h: rows k and N + k only
        e0 = scale * (-z * h[3 + axis] + y * h[6 + axis])
        e1 = scale * (z * h[axis] - x * h[6 + axis])
        term = rows[:n] * e0[:, None] + rows[n:] * e1[:, None]  # A^T (dA h)
        # dA^T (A h): dA_k = [0, -z dc, y dc], dA_{N+k} = [z dc, 0, -x dc]
        term[:, 3 + axis] -= scale * z * r0
        term[:, 6 + axis] += scale * y * r0
        term[:, axis] += scale * z * r1
        term[:, 6 + axis] -= scale * x * r1
        dmh[:, axis] = term
    with np.errstate(divide="ignore", invalid="ignore"):  # a repeated smallest value: infinite
        coef = 1.0 / (lam[:8] - lam[8])
    dh = -((dmh @ vt[:8].T) * coef) @ vt[:8]
    t_inv = np.linalg.inv(t_dst)
    return t_inv @ h.reshape(3, 3) @ t_src, t_inv @ dh.reshape(n, 2, 3, 3) @ t_src


def dlt_homography(source: ArrayLike, target: ArrayLike) -> FloatArray:
    """Hartley-normalised DLT: the least-squares ``H`` with ``target ~ H source`` (no outlier test).

    Two rows per correspondence, ``[0, -w c^T, y c^T; w c^T, 0, -x c^T]``, in Hartley-normalised
    coordinates; the SVD null vector, denormalised.

    Parameters
    ----------
    source, target : array_like, shape (N, 2), N >= 4
        Corresponding points (any units), not three of every four on a line.

    Returns
    -------
    ndarray, shape (3, 3)
        Scaled to ``det H = 1`` (when the determinant is finite and non-zero).
    """
    src = np.asarray(source, dtype=np.float64).reshape(-1, 2)
    dst = np.asarray(target, dtype=np.float64).reshape(-1, 2)
    if src.shape != dst.shape or src.shape[0] < 4:
        raise ConfigError(
            f"dlt_homography: need N >= 4 matching points, got {src.shape} and {dst.shape}"
        )
    t_src, t_dst = _hartley(src), _hartley(dst)
    rows, _, _ = _dlt_rows(src, dst, t_src, t_dst)
    _, vt = _dlt_svd(rows)
    h = np.linalg.inv(t_dst) @ vt[-1].reshape(3, 3) @ t_src
    det = float(np.linalg.det(h))
    if det != 0.0 and np.isfinite(det):
        h = h / np.cbrt(det)
    return np.asarray(h, dtype=np.float64)


def _readonly(a: ArrayLike) -> FloatArray:
    out = np.array(a, dtype=np.float64, copy=True)
    out.flags.writeable = False
    return out


@dataclass(frozen=True, slots=True)
class Homography:
    """An invertible 3x3 projective map of the plane, defined up to scale.

    ``matrix`` is stored as given (copied, read-only); :meth:`apply` divides out the scale, so
    ``Homography(M)`` and ``Homography(3 * M)`` map points identically.

    Examples
    --------
    >>> import numpy as np
    >>> h = Homography(np.array([[2.0, 0.0, 10.0], [0.0, 2.0, 5.0], [0.0, 0.0, 1.0]]))
    >>> h.apply([[1.0, 1.0], [0.0, 0.0]]).tolist()
    [[12.0, 7.0], [10.0, 5.0]]
    >>> h.inverse.apply(h.apply([3.0, 4.0])).round(12).tolist()
    [3.0, 4.0]
    """

    matrix: FloatArray

    def __post_init__(self) -> None:
        """Refuse anything but a finite, invertible 3x3 matrix (ConfigError)."""
        try:
            m = _readonly(self.matrix)
        except (TypeError, ValueError):
            raise ConfigError(
                f"homography: must be a 3x3 matrix of numbers, got {self.matrix!r:.60}"
            ) from None
        if m.shape != (3, 3):
            raise ConfigError(f"homography: must be a 3x3 matrix, got shape {m.shape}")
        if not np.all(np.isfinite(m)):
            raise ConfigError("homography: contains NaN or infinity")
        scale = float(np.abs(m).max())
        if scale == 0.0 or abs(np.linalg.det(m / scale)) < 1e-12:
            raise ConfigError("homography: matrix is singular (it maps the plane to a line)")
        object.__setattr__(self, "matrix", m)

    @classmethod
    def identity(cls) -> Homography:
        return cls(np.eye(3))

    @classmethod
    def from_correspondences(cls, source: ArrayLike, target: ArrayLike) -> Homography:
        """The homography mapping ``source`` points onto ``target`` (normalised DLT, >= 4 pairs)."""
        return cls(dlt_homography(source, target))

    def apply(self, points: ArrayLike) -> FloatArray:
        """Map points ``(..., 2) -> (..., 2)``."""
        return apply_homography(self.matrix, points)

    @property
    def inverse(self) -> Homography:
        return Homography(np.asarray(np.linalg.inv(self.matrix), dtype=np.float64))

    def then(self, other: Homography) -> Homography:
        """The map that applies ``self`` first, then ``other`` (matrix ``other @ self``)."""
        return Homography(other.matrix @ self.matrix)

    def __matmul__(self, other: Homography) -> Homography:
        """``a @ b`` applies ``b`` first, like matrices."""
        return Homography(self.matrix @ other.matrix)

    def normalized_det(self) -> Homography:
        """The same map scaled so that ``det(matrix) == 1`` (what the velocity formulas assume)."""
        d = float(np.linalg.det(self.matrix))
        return Homography(np.asarray(self.matrix / np.cbrt(d), dtype=np.float64))

    def approx_equal(self, other: Homography, *, rtol: float = 1e-9) -> bool:
        """Equality up to scale (and sign)."""
        a = self.matrix / np.linalg.norm(self.matrix)
        b = other.matrix / np.linalg.norm(other.matrix)
        if float(np.sum(a * b)) < 0:
            b = -b
        return bool(np.allclose(a, b, rtol=0.0, atol=rtol))

    def tolist(self) -> list[list[float]]:
        return [[float(v) for v in row] for row in self.matrix]

    def __eq__(self, other: Any) -> bool:
        return isinstance(other, Homography) and bool(np.array_equal(self.matrix, other.matrix))

    def __hash__(self) -> int:
        return hash(self.matrix.tobytes())
