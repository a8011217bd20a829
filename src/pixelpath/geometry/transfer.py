"""Carrying a robot's flat state from one camera's image into another's (docs/math.md §9).

Two overhead cameras A and B that both see a patch of floor are related on that floor by one
homography, ``image_to_image = G_B G_A^-1`` (image A pixels -> image B pixels). Everything the
controller needs moves across exactly:

* the position ``c_B = pi(M c_A)``;
* the velocity ``c'_B = J_M c'_A`` with ``J_M = M(c_B) M_12 / (M_3 . c_A)``;
* the acceleration ``c''_B = J_M c''_A - 2 r_M c'_B`` with ``r_M = (M_3 . c'_A) / (M_3 . c_A)``;
* the covariance of ``(c, c')`` to first order, ``S_B = Jf S_A Jf^T`` with the 4x4 Jacobian
  ``Jf = [[J_M, 0], [dc'_B/dc_A, J_M]]``;
* the image model: B's limited parameters are those of ``H_B = H_A M^-1``; the speed ``nu`` and the
  turn rate the flat maps give are then the same in both images, so the integrator state carries
  over unchanged.

Everything here is pure numpy and batched over leading axes: points ``(..., 2)``, covariances
``(..., 4, 4)``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike

from pixelpath._types import FloatArray
from pixelpath.errors import CalibrationError, ConfigError
from pixelpath.geometry.homography import Homography, apply_homography, dlt_homography
from pixelpath.geometry.image_model import ImageModel

__all__ = ["ImageTransfer", "TransferFit", "fit_image_transfer"]


def _pair(name: str, value: ArrayLike) -> FloatArray:
    a = np.asarray(value, dtype=np.float64)
    if a.ndim < 1 or a.shape[-1] != 2:
        raise ConfigError(f"{name}: expected points of shape (..., 2), got shape {a.shape}")
    return a


@dataclass(frozen=True, slots=True)
class ImageTransfer:
    """The floor homography from image A to image B, and the exact transfer of flat states.

    Attributes
    ----------
    image_to_image : Homography
        Image A pixels -> image B pixels (``M = G_B G_A^-1``), for points on the floor.

    Examples
    --------
    >>> import numpy as np
    >>> t = ImageTransfer(Homography(np.array([[1.0, 0.0, -600.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]])))
    >>> t.position([[700.0, 300.0]])  # a pure shift: A's column 700 is B's column 100
    array([[100., 300.]])
    >>> t.velocity([[700.0, 300.0]], [[5.0, -2.0]])
    array([[ 5., -2.]])
    """

    image_to_image: Homography

    @property
    def inverse(self) -> ImageTransfer:
        """The transfer from B back to A."""
        return ImageTransfer(self.image_to_image.inverse)

    def position(self, position_a_px: ArrayLike) -> FloatArray:
        """Image-B position of floor points seen at ``position_a_px`` in A, ``(..., 2)``."""
        return apply_homography(self.image_to_image.matrix, _pair("position_a_px", position_a_px))

    def _parts(self, c_a: FloatArray) -> tuple[FloatArray, FloatArray, FloatArray]:
        """``(c_B, q3, J_M)`` at ``c_a`` (..., 2): B position, ``M_3 . c_A`` and ``J_M`` (..., 2, 2)."""
        m = self.image_to_image.matrix
        u, v = c_a[..., 0], c_a[..., 1]
        q0 = m[0, 0] * u + m[0, 1] * v + m[0, 2]
        q1 = m[1, 0] * u + m[1, 1] * v + m[1, 2]
        q3 = m[2, 0] * u + m[2, 1] * v + m[2, 2]
        bu, bv = q0 / q3, q1 / q3
        jac = np.empty((*c_a.shape[:-1], 2, 2))
        jac[..., 0, 0] = (m[0, 0] - bu * m[2, 0]) / q3
        jac[..., 0, 1] = (m[0, 1] - bu * m[2, 1]) / q3
        jac[..., 1, 0] = (m[1, 0] - bv * m[2, 0]) / q3
        jac[..., 1, 1] = (m[1, 1] - bv * m[2, 1]) / q3
        return np.stack([bu, bv], axis=-1), q3, jac

    def jacobian(self, position_a_px: ArrayLike) -> FloatArray:
        """``J_M`` at ``position_a_px``: d(c_B)/d(c_A), shape ``(..., 2, 2)``."""
        return self._parts(_pair("position_a_px", position_a_px))[2]

    def velocity(self, position_a_px: ArrayLike, velocity_a_px_s: ArrayLike) -> FloatArray:
        """Image-B velocity ``J_M c'_A`` [px/s], ``(..., 2)``."""
        c_a = _pair("position_a_px", position_a_px)
        w_a = _pair("velocity_a_px_s", velocity_a_px_s)
        jac = self._parts(c_a)[2]
        return np.asarray(np.einsum("...ij,...j->...i", jac, w_a), dtype=np.float64)

    def flat_state(
        self,
        position_a_px: ArrayLike,
        velocity_a_px_s: ArrayLike,
        accel_a_px_s2: ArrayLike | None = None,
    ) -> tuple[FloatArray, FloatArray, FloatArray | None]:
        """Position, velocity and (if given) acceleration in image B.

        Parameters
        ----------
        position_a_px, velocity_a_px_s : array_like, shape (..., 2)
        accel_a_px_s2 : array_like, shape (..., 2), optional

        Returns
        -------
        position_b_px, velocity_b_px_s : ndarray, shape (..., 2)
        accel_b_px_s2 : ndarray, shape (..., 2), or None
            ``J_M c''_A - 2 r_M c'_B``.
        """
        c_a = _pair("position_a_px", position_a_px)
        w_a = _pair("velocity_a_px_s", velocity_a_px_s)
        c_b, q3, jac = self._parts(c_a)
        w_b = np.einsum("...ij,...j->...i", jac, w_a)
        if accel_a_px_s2 is None:
            return c_b, w_b, None
        a_a = _pair("accel_a_px_s2", accel_a_px_s2)
        m = self.image_to_image.matrix
        r = (m[2, 0] * w_a[..., 0] + m[2, 1] * w_a[..., 1]) / q3
        a_b = np.einsum("...ij,...j->...i", jac, a_a) - 2.0 * r[..., None] * w_b
        return c_b, w_b, a_b

    def state_jacobian(self, position_a_px: ArrayLike, velocity_a_px_s: ArrayLike) -> FloatArray:
        """The 4x4 Jacobian of ``(c_B, c'_B)`` with respect to ``(c_A, c'_A)``, ``(..., 4, 4)``.

        The lower-left block, ``d(J_M c'_A)/d(c_A) = -r_M J_M - c'_B m_3^T / q_3`` with
        ``m_3 = (M_31, M_32)``, is what makes the velocity's uncertainty depend on the position's.
        """
        c_a = _pair("position_a_px", position_a_px)
        w_a = _pair("velocity_a_px_s", velocity_a_px_s)
        _, q3, jac = self._parts(c_a)
        m = self.image_to_image.matrix
        w_b = np.einsum("...ij,...j->...i", jac, w_a)
        r = (m[2, 0] * w_a[..., 0] + m[2, 1] * w_a[..., 1]) / q3
        lower = (
            -r[..., None, None] * jac
            - w_b[..., :, None] * (np.array([m[2, 0], m[2, 1]]) / q3[..., None])[..., None, :]
        )
        full = np.zeros((*c_a.shape[:-1], 4, 4))
        full[..., :2, :2] = jac
        full[..., 2:, 2:] = jac
        full[..., 2:, :2] = lower
        return full

    def covariance(
        self, position_a_px: ArrayLike, velocity_a_px_s: ArrayLike, covariance_a: ArrayLike
    ) -> FloatArray:
        """First-order transfer of the covariance of ``(u, v, u', v')``: ``Jf S_A Jf^T``.

        ``covariance_a`` is ``(..., 4, 4)`` in image A's px and px/s; the result is symmetric.
        """
        s_a = np.asarray(covariance_a, dtype=np.float64)
        if s_a.shape[-2:] != (4, 4):
            raise ConfigError(f"covariance_a: expected shape (..., 4, 4), got {s_a.shape}")
        jf = self.state_jacobian(position_a_px, velocity_a_px_s)
        s_b = jf @ s_a @ np.swapaxes(jf, -1, -2)
        return np.asarray(0.5 * (s_b + np.swapaxes(s_b, -1, -2)), dtype=np.float64)

    def image_model(self, model_a: ImageModel, center_b_px: ArrayLike) -> ImageModel:
        """Camera B's limited parameters from camera A's and this transfer (``H_B = H_A M^-1``).

        ``center_b_px`` is B's normalisation centre (usually its image centre). Speeds and turn
        rates computed from the flat maps agree in both images.
        """
        h_b = model_a.image_to_ground.matrix @ self.image_to_image.inverse.matrix
        return ImageModel.from_image_to_ground(h_b, center_b_px, model_a.scale_px)


@dataclass(frozen=True, slots=True)
class TransferFit:
    """A fitted image-to-image homography and how well it transfers the points it was fitted on.

    Attributes
    ----------
    transfer : ImageTransfer
    inliers : ndarray of bool, shape (n,)
    rms_px : float
        RMS transfer error of the inliers in image B [px].
    max_px : float
        Largest inlier transfer error [px].
    """

    transfer: ImageTransfer
    inliers: np.ndarray
    rms_px: float
    max_px: float


def fit_image_transfer(
    points_a_px: ArrayLike,
    points_b_px: ArrayLike,
    *,
    threshold_px: float = 3.0,
    iterations: int = 500,
    seed: int = 0,
) -> TransferFit:
    """Estimate the floor homography from image A to image B from matched floor points.

    The points are shared floor points, landmarks, or a robot's own synchronised track seen by
    both cameras. With more than four pairs, a RANSAC over minimal four-point DLT fits (seeded, so
    the same input gives the same fit) selects the inliers within ``threshold_px``; the final
    homography is the Hartley-normalised DLT of all inliers.

    Parameters
    ----------
    points_a_px, points_b_px : array_like, shape (n, 2)
        The same floor points in image A and image B, n >= 4.
    threshold_px : float
        Inlier threshold on the transfer error in image B [px].
    iterations : int
        RANSAC draws.
    seed : int
        Seed of the draws.

    Raises
    ------
    CalibrationError
        Fewer than 4 pairs, non-finite points, or no homography with at least 4 inliers.
    """
    a = _pair("points_a_px", points_a_px)
    b = _pair("points_b_px", points_b_px)
    if a.ndim != 2 or a.shape != b.shape:
        raise CalibrationError(
            f"fit_image_transfer: need matching (n, 2) point lists, got {a.shape} and {b.shape}"
        )
    n = a.shape[0]
    if n < 4:
        raise CalibrationError(f"fit_image_transfer: need at least 4 point pairs, got {n}")
    if not (np.all(np.isfinite(a)) and np.all(np.isfinite(b))):
        raise CalibrationError("fit_image_transfer: points must be finite")
    if not (np.isfinite(threshold_px) and threshold_px > 0):
        raise ConfigError(f"fit_image_transfer: threshold_px must be > 0, got {threshold_px!r}")

    def errors(matrix: FloatArray) -> FloatArray:
        with np.errstate(all="ignore"):
            d = np.linalg.norm(apply_homography(matrix, a) - b, axis=-1)
        return np.where(np.isfinite(d), d, np.inf)

    best = np.ones(n, dtype=bool)
    if n > 4:
        rng = np.random.default_rng(seed)
        best_count = -1
        for _ in range(max(1, iterations)):
            pick = rng.choice(n, size=4, replace=False)
            try:
                matrix = dlt_homography(a[pick], b[pick])
            except (CalibrationError, ConfigError, np.linalg.LinAlgError):
                continue
            inl = errors(matrix) <= threshold_px
            count = int(inl.sum())
            if count > best_count:
                best, best_count = inl, count
                if count == n:
                    break
        if best_count < 4:
            raise CalibrationError(
                f"fit_image_transfer: no homography with 4 or more inliers within {threshold_px} px"
            )
    matrix = dlt_homography(a[best], b[best])
    err = errors(matrix)
    # One refit on the inliers of the refined homography (a RANSAC sample can miss a few).
    refined = err <= threshold_px
    if refined.sum() >= 4 and not np.array_equal(refined, best):
        best = refined
        matrix = dlt_homography(a[best], b[best])
        err = errors(matrix)
    inlier_err = err[best]
    return TransferFit(
        ImageTransfer(Homography(matrix)),
        best,
        float(np.sqrt(np.mean(inlier_err**2))),
        float(inlier_err.max()),
    )
