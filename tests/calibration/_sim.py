"""Synthetic calibration data: a pinhole camera over the floor and the exact unicycle."""

from __future__ import annotations

from dataclasses import dataclass
from typing import TypedDict

import numpy as np
from numpy.typing import NDArray

from pixelpath.calibration import Manoeuvre, MotionTrack, excitation_manoeuvre, free_radius_m
from pixelpath.geometry.camera import PinholeCamera
from pixelpath.geometry.homography import Homography
from pixelpath.geometry.image_model import ImageModel
from pixelpath.sim.dynamics import integrate_commands

FloatArray = NDArray[np.float64]

WIDTH, HEIGHT = 1280, 720
SIZE = (WIDTH, HEIGHT)
CENTER = np.array([(WIDTH - 1) / 2.0, (HEIGHT - 1) / 2.0])


class Limits(TypedDict):
    max_speed_mps: float
    max_turn_radps: float
    max_accel_mps2: float


LIMITS: Limits = {"max_speed_mps": 0.5, "max_turn_radps": 1.5, "max_accel_mps2": 0.5}


def random_camera(rng: np.random.Generator) -> PinholeCamera:
    """1280x720, focal 900-1100 px, height 2.5-3.5 m, tilt 0-40 deg, any yaw, roll within 15 deg."""
    return PinholeCamera(
        WIDTH,
        HEIGHT,
        focal_px=float(rng.uniform(900.0, 1100.0)),
        height_m=float(rng.uniform(2.5, 3.5)),
        tilt_deg=float(rng.uniform(0.0, 40.0)),
        yaw_deg=float(rng.uniform(-180.0, 180.0)),
        roll_deg=float(rng.uniform(-15.0, 15.0)),
    )


def true_model(ground_to_image: Homography) -> ImageModel:
    return ImageModel.from_ground_to_image(ground_to_image, CENTER)


@dataclass(frozen=True)
class Drive:
    track: MotionTrack
    model: ImageModel  # the truth
    manoeuvre: Manoeuvre | None
    true_px: FloatArray  # noise-free image positions


def drive(
    ground_to_image: Homography,
    speed_mps: FloatArray,
    turn_radps: FloatArray,
    t_s: FloatArray,
    rng: np.random.Generator,
    *,
    px_noise: float = 0.0,
    speed_noise: float = 0.0,
    turn_noise: float = 0.0,
    start_px: FloatArray | None = None,
    heading_rad: float | None = None,
) -> Drive:
    """Drive the commands (with multiplicative speed / additive turn noise on the *actual* motion),
    project through the true camera and add detection noise; the track records the commands."""
    k = t_s.size
    true_v = speed_mps * (1.0 + speed_noise * rng.standard_normal(k))
    true_w = turn_radps + turn_noise * rng.standard_normal(k)
    start = ground_to_image.inverse.apply(CENTER if start_px is None else start_px)
    heading = float(rng.uniform(-np.pi, np.pi)) if heading_rad is None else heading_rad
    poses = integrate_commands(
        np.array([start[0], start[1], heading]), true_v[:-1], true_w[:-1], np.diff(t_s)
    )
    px = ground_to_image.apply(poses[:, :2])
    noisy = px + px_noise * rng.standard_normal(px.shape)
    track = MotionTrack(t_s=t_s, position_px=noisy, speed_mps=speed_mps, turn_radps=turn_radps)
    return Drive(track=track, model=true_model(ground_to_image), manoeuvre=None, true_px=px)


def excite(
    camera: PinholeCamera,
    rng: np.random.Generator,
    *,
    duration_s: float = 30.0,
    px_noise: float = 0.0,
    speed_noise: float = 0.0,
    turn_noise: float = 0.0,
) -> Drive:
    """Drive the default excitation manoeuvre from the image centre, sized from the true model."""
    g2i = camera.ground_to_image
    radius = free_radius_m(SIZE, CENTER, model=true_model(g2i))
    man = excitation_manoeuvre(free_radius_m=radius, duration_s=duration_s, **LIMITS)
    d = drive(
        g2i,
        man.speed_mps,
        man.turn_radps,
        man.t_s,
        rng,
        px_noise=px_noise,
        speed_noise=speed_noise,
        turn_noise=turn_noise,
    )
    return Drive(track=d.track, model=d.model, manoeuvre=man, true_px=d.true_px)


def piecewise(
    segments: list[tuple[float, float, float]], rate_hz: float = 30.0
) -> tuple[FloatArray, FloatArray, FloatArray]:
    """Commands from ``(speed_mps, turn_radps, duration_s)`` segments: ``(t_s, speed, turn)``."""
    v: list[float] = []
    w: list[float] = []
    for speed, turn, duration in segments:
        n = round(duration * rate_hz)
        v += [speed] * n
        w += [turn] * n
    speed_a = np.array([*v, 0.0])
    turn_a = np.array([*w, 0.0])
    return np.arange(speed_a.size) / rate_hz, speed_a, turn_a


def mirrored(ground_to_image: Homography) -> Homography:
    """The same camera with the image flipped left-right (a 'mirror' video setting)."""
    flip = np.array([[-1.0, 0.0, WIDTH - 1.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]])
    return Homography(flip @ ground_to_image.matrix)


def rel_error(theta: FloatArray, reference: FloatArray) -> float:
    """Largest parameter error relative to the largest parameter."""
    return float(np.max(np.abs(theta - reference)) / np.max(np.abs(reference)))
