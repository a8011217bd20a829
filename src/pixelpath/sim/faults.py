"""Fault injection between a measurement source and the loop, for fault campaigns and tests.

:class:`FaultySource` wraps any :class:`~pixelpath.runtime.MeasurementSource` and, drawing from its
own random generator, drops detections, delays them (late frames), adds bursts of large noise,
jumps, NaN positions (a broken sensor), and stalls the whole stream (no frame at all). It records
what it delivered, so a checker knows when each robot was last really seen.
"""

from __future__ import annotations

import math
from collections import deque
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np

from pixelpath._types import FloatArray
from pixelpath.errors import ConfigError
from pixelpath.records import Measurement, RobotId
from pixelpath.runtime import MeasurementSource

__all__ = ["FaultConfig", "FaultySource"]


@dataclass(frozen=True, slots=True)
class FaultConfig:
    """Probabilities per frame (per robot where it applies) and the sizes of the faults.

    Attributes
    ----------
    dropout : float
        A detection is dropped.
    delay_frames : int
        Every delivered frame is this many frames late (its measurements keep their capture time).
    burst : float
        A burst of extra noise starts (lasting ``burst_s``, of ``burst_px`` standard deviation).
    jump : float
        A detection is offset by ``jump_px`` in a random direction, for one frame.
    nan : float
        A detection's position is NaN (a broken sensor: the supervisor latches a fault).
    stall : float
        The whole stream stalls (no frame) for ``stall_s``.
    """

    dropout: float = 0.0
    delay_frames: int = 0
    burst: float = 0.0
    burst_s: float = 0.5
    burst_px: float = 5.0
    jump: float = 0.0
    jump_px: float = 80.0
    nan: float = 0.0
    stall: float = 0.0
    stall_s: float = 0.5

    def __post_init__(self) -> None:
        for name in ("dropout", "burst", "jump", "nan", "stall"):
            p = getattr(self, name)
            if not 0.0 <= p <= 1.0:
                raise ConfigError(f"faults.{name}: must be a probability in [0, 1], got {p!r}")
        if not 0 <= self.delay_frames <= 30:
            raise ConfigError(f"faults.delay_frames: must be in [0, 30], got {self.delay_frames}")
        for name in ("burst_s", "burst_px", "jump_px", "stall_s"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v >= 0.0):
                raise ConfigError(f"faults.{name}: must be a finite number >= 0, got {v!r}")


@dataclass(slots=True)
class _Log:
    """What was delivered: per tick, the robots with a finite measurement, and stalled ticks."""

    seen: list[tuple[float, frozenset[RobotId]]] = field(default_factory=list)
    stalled: list[float] = field(default_factory=list)


class FaultySource:
    """A measurement source that misbehaves as configured (see :class:`FaultConfig`)."""

    def __init__(
        self, source: MeasurementSource, config: FaultConfig, rng: np.random.Generator
    ) -> None:
        self.source = source
        self.config = config
        self.rng = rng
        self.log = _Log()
        self._queue: deque[Sequence[Measurement] | None] = deque()
        self._burst_until: dict[RobotId, float] = {}
        self._stall_until = -math.inf

    def read(self, t_s: float, predicted_px: FloatArray) -> Sequence[Measurement] | None:
        cfg, rng = self.config, self.rng
        frame = self.source.read(t_s, predicted_px)
        out: list[Measurement] | None = None
        if frame is not None:
            out = []
            for m in frame:
                if rng.random() < cfg.dropout:
                    continue
                p = np.array(m.position_px, dtype=np.float64)
                if rng.random() < cfg.burst:
                    self._burst_until[m.robot] = t_s + cfg.burst_s
                if t_s < self._burst_until.get(m.robot, -math.inf):
                    p = p + cfg.burst_px * rng.standard_normal(2)
                if rng.random() < cfg.jump:
                    a = rng.uniform(0.0, 2.0 * math.pi)
                    p = p + cfg.jump_px * np.array([math.cos(a), math.sin(a)])
                if rng.random() < cfg.nan:
                    p = np.array([math.nan, p[1]])
                out.append(Measurement(m.t_s, m.robot, p, m.heading_img_rad))
        if rng.random() < cfg.stall:
            self._stall_until = t_s + cfg.stall_s
        self._queue.append(out)
        delivered = self._queue.popleft() if len(self._queue) > cfg.delay_frames else None
        if t_s < self._stall_until:
            delivered = None
        if delivered is None:
            self.log.stalled.append(t_s)
            return None
        seen = frozenset(m.robot for m in delivered if np.all(np.isfinite(m.position_px)))
        self.log.seen.append((t_s, seen))
        return delivered
