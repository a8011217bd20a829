"""Controller configuration values: gains and robot limits."""

from __future__ import annotations

from dataclasses import dataclass

from pixelpath.errors import ConfigError

__all__ = ["Gains", "RobotLimits"]


@dataclass(frozen=True, slots=True)
class Gains:
    """PD gains of the flat-space law ``v = a_d + k1 (v_d - v) + k0 (p_d - p)``, per image axis."""

    k0: float
    k1: float

    def __post_init__(self) -> None:
        if not (self.k0 > 0 and self.k1 > 0):
            raise ConfigError(f"gains: k0 and k1 must be > 0, got k0={self.k0}, k1={self.k1}")

    @classmethod
    def from_natural_frequency(cls, natural_freq_radps: float, damping: float = 1.0) -> Gains:
        """``k0 = omega_n^2``, ``k1 = 2 zeta omega_n`` (critical damping at ``zeta = 1``)."""
        if not natural_freq_radps > 0:
            raise ConfigError(
                f"controller.natural_freq_radps: must be > 0, got {natural_freq_radps}"
            )
        if not damping > 0:
            raise ConfigError(f"controller.damping: must be > 0, got {damping}")
        return cls(natural_freq_radps**2, 2.0 * damping * natural_freq_radps)


@dataclass(frozen=True, slots=True)
class RobotLimits:
    """Actuator limits; ``min_speed_mps`` is the floor that keeps the flat map away from nu = 0."""

    max_speed_mps: float = 0.5
    max_turn_radps: float = 2.0
    max_accel_mps2: float = 1.0
    min_speed_mps: float = 0.02

    def __post_init__(self) -> None:
        for name in ("max_speed_mps", "max_turn_radps", "max_accel_mps2"):
            if not getattr(self, name) > 0:
                raise ConfigError(f"robot.{name}: must be > 0, got {getattr(self, name)}")
        if not 0 < self.min_speed_mps < self.max_speed_mps:
            raise ConfigError(
                "controller.min_speed_mps: must be > 0 and < robot.max_speed_mps "
                f"({self.max_speed_mps}), got {self.min_speed_mps}"
            )
