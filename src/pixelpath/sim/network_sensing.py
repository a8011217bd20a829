"""Rendered sensing across a camera network: every camera renders its own frame, detects the
markers in it and tracks them by marker id (``docs/vision.md``, ``docs/math.md`` §9).

Each camera of ``[[cameras]]`` gets its own renderer (its image size; the same floor texture in the
world frame, so the cameras see one floor), its own detector (windowed or not, as ``[detector]``
says) and its own tracker. A camera whose image contains no robot's marker centre is not rendered
in that frame (it would detect nothing): the simulator's shortcut, not the camera's knowledge.
Positions are in each camera's own image, of the marker plane (``markers.height_m``), the plane the
network's homographies are then made for.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import TYPE_CHECKING, Protocol

import numpy as np
from numpy.typing import ArrayLike

from pixelpath._types import FloatArray
from pixelpath.errors import ConfigError

if TYPE_CHECKING:
    from pixelpath.scenario import Scenario
    from pixelpath.sim.vision_sensing import RenderedSensor

__all__ = ["RenderedViews", "ViewSensor"]


class ViewSensor(Protocol):
    """What the simulator needs of a network's sensing: every camera's measurements of a frame."""

    def measure_views(
        self,
        t_capture_s: float,
        pose: ArrayLike,
        rng: np.random.Generator,
        predicted: Callable[[str], FloatArray] | None = None,
    ) -> list[tuple[str, FloatArray]]:
        """Per camera ``(name, (n, 2))`` in its own image [px]; NaN where it measured nothing.

        ``predicted(name)`` gives the loop's predictions in that camera's image (for gating).
        """
        ...


class RenderedViews:
    """One :class:`~pixelpath.sim.vision_sensing.RenderedSensor` per camera of the network."""

    def __init__(self, scenario: Scenario) -> None:
        from pixelpath.sim.render import Renderer
        from pixelpath.sim.vision_sensing import (
            BORDER_PX,
            GATE_PX,
            RenderedSensor,
            _detector,
        )
        from pixelpath.vision.track import MarkerTracker

        net = scenario.network
        if net is None:
            raise ConfigError("rendered views: the scenario has no camera network")
        cfg = scenario.config
        mk, sens = cfg.markers, cfg.sensing
        ids = [r.marker_id for r in scenario.robots]
        self.cameras = net.cameras
        self.sensors: list[RenderedSensor] = []
        for c in net.cameras:
            if c.camera is None:
                raise ConfigError(f'cameras: {c.name!r}: "rendered" needs the physical camera')
            renderer = Renderer(
                c.width_px,
                c.height_px,
                marker_dictionary=mk.dictionary,
                marker_size_m=mk.size_m,
                marker_height_m=mk.height_m,
                body_radius_m=mk.body_radius_m,
                blur_px=sens.blur_px,
                noise_sigma=sens.image_noise_grey,
                jpeg_quality=sens.jpeg_quality,
            )
            tracker = MarkerTracker(
                {marker: i for i, marker in enumerate(ids)},
                image_size_px=(c.width_px, c.height_px),
                border_margin_px=BORDER_PX,
                gate_px=GATE_PX,
            )
            self.sensors.append(
                RenderedSensor(
                    renderer,
                    _detector(scenario, ids),
                    tracker,
                    c.camera,
                    None,
                    ids,
                    dropout=sens.dropout,
                )
            )

    def measure_views(
        self,
        t_capture_s: float,
        pose: ArrayLike,
        rng: np.random.Generator,
        predicted: Callable[[str], FloatArray] | None = None,
    ) -> list[tuple[str, FloatArray]]:
        p = np.asarray(pose, dtype=np.float64)
        out = []
        for c, sensor in zip(self.cameras, self.sensors, strict=True):
            if not c.sees(p[:, :2]).any():
                out.append((c.name, np.full((len(p), 2), np.nan)))
                continue
            pred = None if predicted is None else predicted(c.name)
            out.append((c.name, sensor.measure(t_capture_s, p, rng, predicted_px=pred)))
        return out
