"""A small world for driving the loop in tests: exact unicycles seen by an exact camera."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from pixelpath.geometry import ImageModel, PinholeCamera
from pixelpath.kinematics import step_unicycle
from pixelpath.records import LoopOutput, Measurement, RobotId

CAMERA = PinholeCamera(1280, 720, focal_px=1000, height_m=3.0, tilt_deg=20)
MODEL = ImageModel.from_ground_to_image(CAMERA.ground_to_image, CAMERA.principal)


class World:
    """Robots at true poses; ``read`` projects them (noise optional), ``send`` integrates."""

    def __init__(
        self,
        names: Sequence[RobotId],
        start_px: Sequence[tuple[float, float]],
        heading_rad: float = 0.0,
        *,
        dt_s: float = 1 / 30,
        noise_px: float = 0.0,
        seed: int = 0,
    ) -> None:
        g = CAMERA.ground_to_image
        self.names = list(names)
        self.poses = np.array(
            [[*g.inverse.apply(np.array(p, dtype=float)), heading_rad] for p in start_px]
        )
        self.dt_s = dt_s
        self.noise_px = noise_px
        self.rng = np.random.default_rng(seed)
        self.outputs: list[LoopOutput] = []
        self.hidden: set[RobotId] = set()
        self.corrupt: dict[RobotId, float] = {}
        self.stopped_all = 0

    def image_px(self) -> np.ndarray:
        return np.asarray(CAMERA.ground_to_image.apply(self.poses[:, :2]))

    def read(self, t_s: float, predicted_px: np.ndarray) -> list[Measurement]:
        px = self.image_px() + self.noise_px * self.rng.standard_normal(self.poses[:, :2].shape)
        out = []
        for name, p in zip(self.names, px, strict=True):
            if name in self.hidden:
                continue
            if name in self.corrupt:
                p = np.array([self.corrupt[name], p[1]])
            out.append(Measurement(t_s, name, p))
        return out

    def send(self, output: LoopOutput) -> None:
        self.outputs.append(output)
        self.poses = step_unicycle(
            self.poses, output.command.speed_mps, output.command.turn_radps, self.dt_s
        )

    def stop_all(self) -> None:
        self.stopped_all += 1

    def failures(self) -> list[tuple[RobotId, str]]:
        return []


def speeds(world: World) -> np.ndarray:
    return np.array([o.command.speed_mps for o in world.outputs])


def turns(world: World) -> np.ndarray:
    return np.array([o.command.turn_radps for o in world.outputs])


def within_limits(world: World, max_speed: float, max_turn: float, max_accel: float) -> bool:
    s, w = speeds(world), turns(world)
    ok = np.all(np.isfinite(s)) and np.all(np.isfinite(w))
    ok &= bool(np.all((s >= 0) & (s <= max_speed + 1e-12)))
    ok &= bool(np.all(np.abs(w) <= max_turn + 1e-12))
    ds = np.diff(np.concatenate([np.zeros((1, s.shape[1])), s]), axis=0)
    # a stop (to zero) is always allowed at once
    ok &= bool(np.all((np.abs(ds) <= max_accel * world.dt_s + 1e-12) | (s == 0.0)))
    return ok
