"""Fault injection and the fault campaign: the supervisor's guarantees under random faults."""

from __future__ import annotations

import numpy as np
import pytest

from pixelpath.errors import ConfigError
from pixelpath.runtime import Supervisor
from pixelpath.runtime.supervisor import SupervisorVerdict
from pixelpath.sim.faults import FaultConfig, run_fault_campaign


def test_a_campaign_finds_no_violation_and_exercises_every_fault() -> None:
    counts = run_fault_campaign(40, seed=3)
    assert counts.failures() == 0, counts
    assert counts.runs == 40 and counts.steps > 40 * 100
    assert counts.losses > 0 and counts.stalls > 0 and counts.faults_latched > 0
    assert counts.arrived > 0


def test_the_campaign_catches_a_supervisor_that_lets_commands_through(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    def passthrough(
        self: Supervisor, t_s: float, speed: np.ndarray, turn: np.ndarray
    ) -> SupervisorVerdict:
        self.applied_speed_mps = np.asarray(speed, dtype=float)
        none = np.zeros(len(speed), dtype=bool)
        return SupervisorVerdict(np.asarray(speed, float), np.asarray(turn, float), none, none)

    def passthrough1(
        self: Supervisor, t_s: float, speed: float, turn: float
    ) -> tuple[float, float, bool, bool]:
        self.applied_speed_mps[0] = speed
        return speed, turn, False, False

    monkeypatch.setattr(Supervisor, "check", passthrough)
    monkeypatch.setattr(Supervisor, "check1", passthrough1)
    monkeypatch.setattr(Supervisor, "blocked", lambda self: np.zeros(len(self.robots), dtype=bool))
    monkeypatch.setattr(Supervisor, "watch1", lambda self, *args: False)
    counts = run_fault_campaign(30, seed=3)
    assert counts.late_loss_stops + counts.late_stall_stops > 0


@pytest.mark.parametrize(
    ("kwargs", "field"),
    [
        ({"dropout": 1.5}, "dropout"),
        ({"delay_frames": -1}, "delay_frames"),
        ({"jump_px": np.nan}, "jump_px"),
    ],
)
def test_fault_config_is_checked(kwargs: dict[str, float], field: str) -> None:
    with pytest.raises(ConfigError, match=f"faults.{field}"):
        FaultConfig(**kwargs)  # type: ignore[arg-type]
