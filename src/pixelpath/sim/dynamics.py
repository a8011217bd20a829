"""The simulated robots' motion: exact unicycle kinematics and the actuator between command and wheels.

:class:`Actuators` turns the commands the loop sends into what the simulated robots do: a speed
scale error and a turn bias (a miscalibrated robot), per-frame speed and turn noise, and a
first-order response lag (docs/scenario.md, ``[robot] actuator``). A stop ``(0, 0)`` stops the
motors: no bias and no noise, only the lag's run-down.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from pixelpath._types import FloatArray
from pixelpath.errors import ConfigError
from pixelpath.kinematics import integrate_commands, step_unicycle

__all__ = ["ActuatorModel", "Actuators", "integrate_commands", "step_unicycle"]


@dataclass(frozen=True, slots=True)
class ActuatorModel:
    """One simulated robot's actuator.

    Attributes
    ----------
    speed_scale_error : float
        The robot drives ``(1 + speed_scale_error)`` times the speed it is sent.
    turn_bias_radps : float
        ... and turns at the rate it is sent plus this [rad/s].
    speed_noise : float
        Per-frame speed noise, standard deviation as a fraction of the speed sent.
    turn_noise_radps : float
        Per-frame turn-rate noise, standard deviation [rad/s].
    lag_s : float
        Time constant of the first-order response of speed and turn rate [s] (0: immediate).

    Examples
    --------
    >>> ActuatorModel().ideal, ActuatorModel(speed_scale_error=0.03).ideal
    (True, False)
    """

    speed_scale_error: float = 0.0
    turn_bias_radps: float = 0.0
    speed_noise: float = 0.0
    turn_noise_radps: float = 0.0
    lag_s: float = 0.0

    def __post_init__(self) -> None:
        for name, lo, hi in (
            ("speed_scale_error", -0.5, 0.5),
            ("turn_bias_radps", -1.0, 1.0),
            ("speed_noise", 0.0, 0.5),
            ("turn_noise_radps", 0.0, 10.0),
            ("lag_s", 0.0, 10.0),
        ):
            value = getattr(self, name)
            try:
                x = float(value)
            except (TypeError, ValueError):
                x = math.nan
            if not (math.isfinite(x) and lo <= x <= hi):
                raise ConfigError(f"robot.{name}: must be in [{lo:g}, {hi:g}], got {value!r:.40}")
            object.__setattr__(self, name, x)

    @property
    def ideal(self) -> bool:
        """The robot does exactly what it is sent."""
        return not (
            self.speed_scale_error
            or self.turn_bias_radps
            or self.speed_noise
            or self.turn_noise_radps
            or self.lag_s
        )


class Actuators:
    """Many robots' actuators: :meth:`drive` maps the commands sent to the speeds driven.

    Parameters
    ----------
    models : sequence of ActuatorModel
        One per robot.
    dt_s : float
        The command period [s]: a command holds for one period; the lag acts per period.
    rng : numpy.random.Generator
        The noise (drawn only when some robot has noise, so ideal robots use no random numbers).

    Examples
    --------
    >>> act = Actuators([ActuatorModel(speed_scale_error=0.03, turn_bias_radps=0.03)], 1 / 30,
    ...                 np.random.default_rng(0))
    >>> speed, turn = act.drive(np.array([0.2]), np.array([0.0]))
    >>> round(float(speed[0]), 4), round(float(turn[0]), 4)
    (0.206, 0.03)
    >>> act.drive(np.array([0.0]), np.array([0.0]))  # a stop is a stop
    (array([0.]), array([0.]))
    """

    def __init__(
        self, models: Sequence[ActuatorModel], dt_s: float, rng: np.random.Generator
    ) -> None:
        self.models = tuple(models)
        n = len(self.models)
        self.scale = np.array([1.0 + m.speed_scale_error for m in self.models])
        self.bias = np.array([m.turn_bias_radps for m in self.models])
        self.speed_noise = np.array([m.speed_noise for m in self.models])
        self.turn_noise = np.array([m.turn_noise_radps for m in self.models])
        self.gain = np.array(
            [1.0 if m.lag_s == 0.0 else -math.expm1(-dt_s / m.lag_s) for m in self.models]
        )
        self.ideal = all(m.ideal for m in self.models)
        self._noisy = bool(self.speed_noise.any() or self.turn_noise.any())
        self._lagged = bool((self.gain < 1.0).any())
        self.rng = rng
        self.speed_mps: FloatArray = np.zeros(n)
        self.turn_radps: FloatArray = np.zeros(n)

    def drive(self, speed_mps: FloatArray, turn_radps: FloatArray) -> tuple[FloatArray, FloatArray]:
        """The speeds and turn rates the robots drive over the next period, ``(n,)`` each."""
        if self.ideal:
            return speed_mps, turn_radps
        stop = (speed_mps == 0.0) & (turn_radps == 0.0)
        speed = speed_mps * self.scale
        turn = turn_radps + self.bias
        if self._noisy:
            n = len(self.models)
            speed = speed * (1.0 + self.speed_noise * self.rng.standard_normal(n))
            turn = turn + self.turn_noise * self.rng.standard_normal(n)
        speed = np.where(stop, 0.0, speed)
        turn = np.where(stop, 0.0, turn)
        if self._lagged:
            speed = self.speed_mps + self.gain * (speed - self.speed_mps)
            turn = self.turn_radps + self.gain * (turn - self.turn_radps)
        self.speed_mps, self.turn_radps = speed, turn
        return speed, turn
