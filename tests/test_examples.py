"""The files in examples/ run headless and stay valid (so they never rot)."""

from __future__ import annotations

import subprocess
import sys
import tomllib
from pathlib import Path

import pytest

from pixelpath.scenario import load_scenario, parse_scenario
from pixelpath.sim.world import simulate

EXAMPLES = Path(__file__).resolve().parents[1] / "examples"


@pytest.mark.parametrize("script", sorted(EXAMPLES.glob("*.py")), ids=lambda p: p.name)
def test_example_scripts_run(script: Path) -> None:
    proc = subprocess.run(
        [sys.executable, str(script)], capture_output=True, text=True, timeout=120, check=False
    )
    assert proc.returncode == 0, proc.stderr
    assert "status arrived" in proc.stdout


@pytest.mark.parametrize("toml", sorted(EXAMPLES.glob("*.toml")), ids=lambda p: p.name)
def test_example_scenarios_load_and_start(toml: Path) -> None:
    load_scenario(toml)  # validates everything, including the landmarks over the whole sway
    data = tomllib.loads(toml.read_text())
    data["run"]["duration_s"] = 1.0  # a second of closed loop through the real pipeline
    result = simulate(parse_scenario(data, source=toml.name))
    assert result.status in {"timeout", "completed"}
    assert result.metrics["measurement_fraction"] > 0.9
