"""Controller configuration values: gains and robot limits, with physical bounds.

Every value must be a finite number inside a range that a real ground robot and a real camera could
have; anything else is refused with a :class:`~pixelpath.errors.ConfigError` naming the field. The
bounds are generous (a factor of ten or more beyond any robot the package was tested with) so they
only catch nonsense such as ``1e308``, ``inf`` or ``1e-300``:

========================  ====================  ================================================
value                     accepted              why
========================  ====================  ================================================
``natural_freq_radps``    (0, 100]              a camera-rate loop cannot close faster (and the
                                                controller also needs ``omega_n dt <= 1``)
``damping``               (0, 10]               beyond ~2 the loop is only slower
``k0`` [1/s²]             (0, 1e4]              ``omega_n^2`` with the bound above
``k1`` [1/s]              (0, 2e3]              ``2 zeta omega_n`` with the bounds above
``max_speed_mps``         [1e-3, 20]            faster than any camera-tracked ground robot
``max_turn_radps``        [1e-3, 100]           ~16 turns per second
``max_accel_mps2``        [1e-3, 100]           ~10 g
``min_speed_mps``         [1e-4, max_speed)     the floor of the flat map (divided by)
========================  ====================  ================================================
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from pixelpath.errors import ConfigError

__all__ = [
    "MAX_ACCEL_MPS2",
    "MAX_DAMPING",
    "MAX_K0",
    "MAX_K1",
    "MAX_NATURAL_FREQ_RADPS",
    "MAX_SPEED_MPS",
    "MAX_TURN_RADPS",
    "Gains",
    "RobotLimits",
]

#: Upper bounds of the configuration values (see the module docstring).
MAX_NATURAL_FREQ_RADPS = 100.0
MAX_DAMPING = 10.0
MAX_K0 = MAX_NATURAL_FREQ_RADPS**2
MAX_K1 = 2.0 * MAX_DAMPING * MAX_NATURAL_FREQ_RADPS
MAX_SPEED_MPS = 20.0
MAX_TURN_RADPS = 100.0
MAX_ACCEL_MPS2 = 100.0
#: Smallest accepted speed, turn-rate and acceleration limit (a robot that cannot move is refused).
MIN_LIMIT = 1e-3
#: Smallest accepted speed floor [m/s] (the flat map divides by its square).
MIN_FLOOR_MPS = 1e-4


def check_range(name: str, value: object, hi: float, *, lo: float = 0.0, unit: str = "") -> float:
    """``value`` as a float in ``(0, hi]`` (``[lo, hi]`` with ``lo > 0``), or a ConfigError naming
    ``name`` (expected vs got)."""
    span = f"[{lo:g}, {hi:g}]" if lo > 0 else f"(0, {hi:g}]"
    try:
        x = float(value)  # type: ignore[arg-type]
    except (TypeError, ValueError):
        raise ConfigError(f"{name}: must be a number in {span}{unit}, got {value!r:.40}") from None
    if not (math.isfinite(x) and 0.0 < x <= hi and x >= lo):
        raise ConfigError(f"{name}: must be in {span}{unit}, got {x:.6g}")
    return x


@dataclass(frozen=True, slots=True)
class Gains:
    """PD gains of the flat-space law ``v = a_d + k1 (v_d - v) + k0 (p_d - p)``, per image axis.

    Parameters
    ----------
    k0 : float
        Position gain [1/s²], in ``(0, 1e4]``.
    k1 : float
        Velocity gain [1/s], in ``(0, 2e3]``.
    """

    k0: float
    k1: float

    def __post_init__(self) -> None:
        for name, hi in (("k0", MAX_K0), ("k1", MAX_K1)):
            value = getattr(self, name)
            try:
                x = float(value)
            except (TypeError, ValueError):
                x = math.nan
            if not (math.isfinite(x) and 0.0 < x <= hi):
                raise ConfigError(
                    f"gains: k0 and k1 must be in (0, {MAX_K0:g}] and (0, {MAX_K1:g}], got "
                    f"k0={self.k0!r:.40}, k1={self.k1!r:.40}"
                )
            object.__setattr__(self, name, x)

    @classmethod
    def from_natural_frequency(cls, natural_freq_radps: float, damping: float = 1.0) -> Gains:
        """``k0 = omega_n^2``, ``k1 = 2 zeta omega_n`` (critical damping at ``zeta = 1``).

        Parameters
        ----------
        natural_freq_radps : float
            ``omega_n`` [rad/s], in ``(0, 100]``.
        damping : float
            ``zeta``, in ``(0, 10]``.
        """
        wn = check_range(
            "controller.natural_freq_radps", natural_freq_radps, MAX_NATURAL_FREQ_RADPS
        )
        zeta = check_range("controller.damping", damping, MAX_DAMPING)
        return cls(wn**2, 2.0 * zeta * wn)


@dataclass(frozen=True, slots=True)
class RobotLimits:
    """Actuator limits; ``min_speed_mps`` is the floor that keeps the flat map away from nu = 0.

    Parameters
    ----------
    max_speed_mps : float
        [m/s], in ``[1e-3, 20]``.
    max_turn_radps : float
        [rad/s], in ``[1e-3, 100]``.
    max_accel_mps2 : float
        [m/s²], in ``[1e-3, 100]``.
    min_speed_mps : float
        [m/s], in ``[1e-4, max_speed_mps)``.
    """

    max_speed_mps: float = 0.5
    max_turn_radps: float = 2.0
    max_accel_mps2: float = 1.0
    min_speed_mps: float = 0.02

    def __post_init__(self) -> None:
        for name, hi in (
            ("max_speed_mps", MAX_SPEED_MPS),
            ("max_turn_radps", MAX_TURN_RADPS),
            ("max_accel_mps2", MAX_ACCEL_MPS2),
        ):
            value = check_range(f"robot.{name}", getattr(self, name), hi, lo=MIN_LIMIT)
            object.__setattr__(self, name, value)
        try:
            lo = float(self.min_speed_mps)
        except (TypeError, ValueError):
            lo = math.nan
        if not MIN_FLOOR_MPS <= lo < self.max_speed_mps:
            raise ConfigError(
                f"controller.min_speed_mps: must be >= {MIN_FLOOR_MPS:g} and < robot.max_speed_mps "
                f"({self.max_speed_mps}), got {self.min_speed_mps!r:.40}"
            )
        object.__setattr__(self, "min_speed_mps", lo)
