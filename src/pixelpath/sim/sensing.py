"""The analytic overhead camera: projection, Gaussian pixel noise, dropout and field of view.

Latency is handled by the caller choosing the capture time; this module only turns true poses at
that time into measurements. Deterministic for a given ``numpy.random.Generator``.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from pixelpath._types import FloatArray
from pixelpath.geometry.camera import in_image
from pixelpath.geometry.homography import Homography

__all__ = ["AnalyticCamera", "NetworkCameras", "in_image"]


@dataclass(frozen=True, slots=True)
class AnalyticCamera:
    """Measures robot positions by projecting their true pose and adding noise."""

    ground_to_image: Homography
    width_px: int
    height_px: int
    noise_px: float = 0.5
    dropout: float = 0.0

    def project(self, pose: ArrayLike) -> FloatArray:
        """True image position of poses ``(..., 3)`` -> ``(..., 2)``."""
        return self.ground_to_image.apply(np.asarray(pose, dtype=np.float64)[..., :2])

    def measure(self, pose: ArrayLike, rng: np.random.Generator) -> FloatArray:
        """Noisy measurements ``(..., 2)``; NaN rows where dropped or out of view."""
        c = self.project(pose)
        noise = rng.normal(0.0, 1.0, c.shape) * self.noise_px
        dropped = rng.random(c.shape[:-1]) < self.dropout
        seen = in_image(c, self.width_px, self.height_px) & ~dropped
        return np.where(seen[..., None], c + noise, np.nan)


@dataclass(frozen=True, slots=True)
class NetworkCameras:
    """Several analytic cameras, each measuring the robots it sees in its own image.

    ``cameras`` are ``(name, camera)`` pairs; ``seen(points_m)`` per camera says which floor
    points it sees (inside its image and in front of it). Every camera draws its own noise and
    dropout, in the order of the cameras.
    """

    cameras: tuple[tuple[str, AnalyticCamera], ...]
    sees: tuple[Callable[[FloatArray], NDArray[np.bool_]], ...]

    def measure_views(
        self,
        t_capture_s: float,
        pose: ArrayLike,
        rng: np.random.Generator,
        predicted: Callable[[str], FloatArray] | None = None,
    ) -> list[tuple[str, FloatArray]]:
        """Per camera, its measurements ``(n, 2)`` of the ``(n, 3)`` poses; NaN where not seen.

        The capture time and the loop's predictions (in each camera's image) are not needed.
        """
        p = np.asarray(pose, dtype=np.float64)
        out = []
        for (name, cam), sees in zip(self.cameras, self.sees, strict=True):
            c = cam.project(p)
            noise = rng.normal(0.0, 1.0, c.shape) * cam.noise_px
            dropped = rng.random(c.shape[:-1]) < cam.dropout
            seen = sees(p[..., :2]) & ~dropped
            out.append((name, np.where(seen[..., None], c + noise, np.nan)))
        return out
