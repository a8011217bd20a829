"""Shared synthetic scenes for the vision tests: cameras, random robot poses, accuracy summaries."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pytest

from pixelpath.geometry.camera import PinholeCamera

WIDTH, HEIGHT = 1280, 720
MARKER_HEIGHT_M = 0.05


def cameras() -> dict[str, PinholeCamera]:
    """A straight-down and two ~30° tilted cameras over a ~3 m field, markers of 30-37 px."""
    return {
        "down": PinholeCamera(WIDTH, HEIGHT, focal_px=1000.0, height_m=2.5),
        "tilt30": PinholeCamera(WIDTH, HEIGHT, focal_px=1000.0, height_m=2.2, tilt_deg=30.0),
        "tilt30_yaw_roll": PinholeCamera(
            WIDTH, HEIGHT, focal_px=1000.0, height_m=2.2, tilt_deg=28.0, yaw_deg=40.0, roll_deg=5.0
        ),
    }


def min_side_px(corners_px: np.ndarray) -> float:
    """Shortest side of a quadrilateral (4, 2) [px]."""
    return float(np.min(np.linalg.norm(corners_px - np.roll(corners_px, 1, axis=0), axis=1)))


def random_poses(
    camera: PinholeCamera,
    n: int,
    rng: np.random.Generator,
    *,
    margin_px: float = 100.0,
    height_m: float = MARKER_HEIGHT_M,
) -> np.ndarray:
    """n robot poses (n, 3) whose marker centres fall uniformly inside the image (minus a margin)."""
    image_to_plane = np.linalg.inv(camera.plane_to_image(height_m).matrix)
    uv = rng.uniform([margin_px, margin_px], [WIDTH - margin_px, HEIGHT - margin_px], size=(n, 2))
    q = np.column_stack([uv, np.ones(n)]) @ image_to_plane.T
    xy = q[:, :2] / q[:, 2:3]
    return np.column_stack([xy, rng.uniform(-np.pi, np.pi, n)])


def angle_diff_deg(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    d = np.asarray(a) - np.asarray(b)
    return np.abs(np.rad2deg((d + np.pi) % (2 * np.pi) - np.pi))


@dataclass(frozen=True)
class Accuracy:
    """Per-marker errors against ground truth."""

    position_px: np.ndarray
    heading_deg: np.ndarray
    missed: int

    def line(self, label: str) -> str:
        p, h = self.position_px, self.heading_deg
        return (
            f"{label}: n={len(p)} missed={self.missed} position mean {p.mean():.3f} px "
            f"max {p.max():.3f} px, heading mean {h.mean():.3f} deg max {h.max():.3f} deg"
        )


@pytest.fixture
def rng() -> np.random.Generator:
    return np.random.default_rng(20240611)


class Synth:
    """The helpers above, handed to tests through the ``synth`` fixture."""

    width = WIDTH
    height = HEIGHT
    marker_height_m = MARKER_HEIGHT_M
    cameras = staticmethod(cameras)
    min_side_px = staticmethod(min_side_px)
    random_poses = staticmethod(random_poses)
    angle_diff_deg = staticmethod(angle_diff_deg)
    Accuracy = Accuracy


@pytest.fixture(scope="session")
def synth() -> type[Synth]:
    return Synth
