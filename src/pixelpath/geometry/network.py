"""A network of overhead cameras: which images overlap, how to go from one to another, and which
camera should control a robot (docs/math.md §9).

Each camera has its own image model (the limited parameters) and image size; each overlapping pair
has the floor homography between their images (:class:`~pixelpath.geometry.transfer.ImageTransfer`).
Cameras that do not overlap are related through a chain of overlapping ones. A robot is controlled
in one camera's image at a time; :meth:`CameraNetwork.choose_view` says when to hand it to another:
only once it is well inside the other image (``hysteresis_px`` deeper than in the current one), only
when the current image is about to lose it (within ``handoff_margin_px`` of its border), and only
while the tracking error is small, so a hand-off happens once per crossing and never flaps.

Pure numpy; no I/O.
"""

from __future__ import annotations

import itertools
from collections import deque
from collections.abc import Mapping
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import ArrayLike

from pixelpath._types import FloatArray
from pixelpath.errors import ConfigError
from pixelpath.geometry.homography import Homography
from pixelpath.geometry.image_model import ImageModel
from pixelpath.geometry.transfer import ImageTransfer

__all__ = ["CameraNetwork", "CameraView", "HandoffRule"]


@dataclass(frozen=True, slots=True)
class CameraView:
    """One camera of the network: its name, image size and image model."""

    name: str
    width_px: int
    height_px: int
    model: ImageModel

    def margin_px(self, position_px: ArrayLike) -> FloatArray:
        """Signed distance to the nearest image border [px] (positive inside), ``(...,)``.

        NaN positions give ``-inf`` (not seen).
        """
        p = np.asarray(position_px, dtype=np.float64)
        u, v = p[..., 0], p[..., 1]
        m = np.minimum(
            np.minimum(u + 0.5, self.width_px - 0.5 - u),
            np.minimum(v + 0.5, self.height_px - 0.5 - v),
        )
        return np.asarray(np.where(np.isfinite(m), m, -np.inf), dtype=np.float64)


@dataclass(frozen=True, slots=True)
class HandoffRule:
    """When a robot moves from one camera's image to another's.

    Attributes
    ----------
    handoff_margin_px : float
        Hand off only once the robot is within this distance of the current image's border.
    hysteresis_px : float
        ... and only to an image in which it is at least this much deeper than in the current one.
    max_error_px : float
        ... and only while its tracking error is below this (the commands computed in the two
        images differ in proportion to the error; docs/math.md §9).
    """

    handoff_margin_px: float = 120.0
    hysteresis_px: float = 60.0
    max_error_px: float = 5.0

    def __post_init__(self) -> None:
        for name in ("handoff_margin_px", "hysteresis_px", "max_error_px"):
            value = getattr(self, name)
            if not (np.isfinite(value) and value > 0):
                raise ConfigError(f"handoff.{name}: must be a finite number > 0, got {value!r}")


@dataclass(frozen=True, slots=True)
class CameraNetwork:
    """Cameras and the floor homographies between the images of overlapping pairs.

    Parameters
    ----------
    views : sequence of CameraView
        Distinct names.
    links : mapping of (name_a, name_b) to ImageTransfer
        Image a -> image b for each overlapping pair (the reverse direction is derived).

    Raises
    ------
    ConfigError
        Duplicate names, a link naming an unknown camera, or cameras not all connected.
    """

    views: tuple[CameraView, ...]
    links: Mapping[tuple[str, str], ImageTransfer]
    _index: dict[str, int] = field(init=False, repr=False)
    _direct: dict[tuple[str, str], ImageTransfer] = field(init=False, repr=False)
    _chained: dict[tuple[str, str], ImageTransfer] = field(init=False, repr=False)

    def __post_init__(self) -> None:
        views = tuple(self.views)
        names = [v.name for v in views]
        if not names:
            raise ConfigError("cameras: need at least one camera")
        if len(set(names)) != len(names):
            raise ConfigError(f"cameras: names must be distinct, got {names}")
        index = {n: i for i, n in enumerate(names)}
        direct: dict[tuple[str, str], ImageTransfer] = {}
        for (a, b), t in self.links.items():
            for n in (a, b):
                if n not in index:
                    raise ConfigError(f"cameras: link ({a!r}, {b!r}) names unknown camera {n!r}")
            if a == b:
                raise ConfigError(f"cameras: link ({a!r}, {b!r}) joins a camera to itself")
            direct[(a, b)] = t
            direct.setdefault((b, a), t.inverse)
        object.__setattr__(self, "views", views)
        object.__setattr__(self, "_index", index)
        object.__setattr__(self, "_direct", direct)
        object.__setattr__(self, "_chained", {})  # products along chains, made once when asked
        unreachable = [n for n in names if self._route(names[0], n) is None]
        if unreachable:
            raise ConfigError(
                f"cameras: {', '.join(map(repr, unreachable))} share no overlap with "
                f"{names[0]!r} (directly or through other cameras)"
            )

    @property
    def names(self) -> tuple[str, ...]:
        return tuple(v.name for v in self.views)

    def view(self, name: str) -> CameraView:
        try:
            return self.views[self._index[name]]
        except KeyError:
            raise ConfigError(f"cameras: no camera named {name!r}") from None

    def _route(self, a: str, b: str) -> list[str] | None:
        """The fewest-hop chain of overlapping cameras from a to b (BFS), or None."""
        prev: dict[str, str | None] = {a: None}
        todo = deque([a])
        while todo:
            n = todo.popleft()
            if n == b:
                chain = [n]
                while (p := prev[chain[-1]]) is not None:
                    chain.append(p)
                return chain[::-1]
            for x, y in self._direct:
                if x == n and y not in prev:
                    prev[y] = n
                    todo.append(y)
        return None

    def transfer(self, a: str, b: str) -> ImageTransfer:
        """Image a -> image b: the direct link, or the product along the shortest chain."""
        self.view(a), self.view(b)
        if a == b:
            return ImageTransfer(Homography.identity())
        if (a, b) in self._direct:
            return self._direct[(a, b)]
        if (a, b) in self._chained:
            return self._chained[(a, b)]
        chain = self._route(a, b)
        assert chain is not None  # every camera is connected (checked at construction)
        m = np.eye(3)
        for x, y in itertools.pairwise(chain):
            m = self._direct[(x, y)].image_to_image.matrix @ m
        out = ImageTransfer(Homography(m / np.cbrt(np.linalg.det(m))))
        self._chained[(a, b)] = out
        return out

    def margins(self, camera: str, position_px: ArrayLike) -> dict[str, FloatArray]:
        """How deep inside every camera's image a floor point seen at ``position_px`` in
        ``camera`` is [px], ``(...,)`` per camera (``-inf`` where it lies behind a camera's
        horizon)."""
        p = np.asarray(position_px, dtype=np.float64)
        out: dict[str, FloatArray] = {}
        for v in self.views:
            with np.errstate(all="ignore"):
                q = self.transfer(camera, v.name).position(p)
            # a point past B's horizon maps to B's image but from behind the camera: refuse it
            seen = v.model.sees_ground(q) if v.name != camera else np.ones(p.shape[:-1], bool)
            out[v.name] = np.where(seen, v.margin_px(q), -np.inf)
        return out

    def choose_view(
        self, current: str, position_px: ArrayLike, error_px: float, rule: HandoffRule
    ) -> str:
        """The camera that should control a robot at ``position_px`` (in ``current``'s image).

        Stays with ``current`` unless it is within ``rule.handoff_margin_px`` of its border, another
        camera sees the robot ``rule.hysteresis_px`` deeper, and ``error_px`` is below
        ``rule.max_error_px``; then returns the camera that sees it deepest. A robot that has left
        the current image altogether moves to the deepest view whatever the error (the
        alternative is to lose it).
        """
        m = {
            k: float(np.asarray(v).reshape(-1)[0])
            for k, v in self.margins(current, position_px).items()
        }
        here = m[current]
        best = max(m, key=lambda k: m[k])
        if best == current:
            return current
        if here < 0.0 and m[best] > 0.0:
            return best
        if (
            here < rule.handoff_margin_px
            and m[best] >= here + rule.hysteresis_px
            and np.isfinite(error_px)
            and error_px < rule.max_error_px
        ):
            return best
        return current
