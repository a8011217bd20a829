"""The core packages are pure computation: importing them pulls in no GUI, vision, network or
concurrency machinery (and none of pixelpath's own edge packages)."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

import pixelpath

CORE = [
    "pixelpath.geometry",
    "pixelpath.flatness",
    "pixelpath.path",
    "pixelpath.control",
    "pixelpath.estimation",
]
FORBIDDEN = [
    "cv2",
    "matplotlib",
    "PIL",
    "asyncio",
    "socket",
    "ssl",
    "selectors",
    "http",
    "urllib.request",
    "threading",
    "multiprocessing",
    "concurrent.futures",
    "subprocess",
    "rich",
    "pydantic",
    "pixelpath.sim",
    "pixelpath.vision",
    "pixelpath.report",
    "pixelpath.cli",
    "pixelpath.scenario",
]

_PROBE = """
import json, sys
import numpy  # the baseline: numpy's own imports are fine
forbidden = json.loads(sys.argv[1])
out = {"<numpy>": sorted(m for m in forbidden if m in sys.modules)}
for name in json.loads(sys.argv[2]):
    before = set(sys.modules)
    __import__(name)
    out[name] = sorted(m for m in forbidden if m in sys.modules and m not in before)
print(json.dumps(out))
"""


def _imports(modules: list[str]) -> dict[str, list[str]]:
    res = subprocess.run(
        [sys.executable, "-c", _PROBE, json.dumps(FORBIDDEN), json.dumps(modules)],
        capture_output=True,
        text=True,
        timeout=120,
        check=True,
    )
    return json.loads(res.stdout)


def test_the_probe_sees_forbidden_imports() -> None:
    """The check can fail: numpy alone is clean, and a forbidden import is seen."""
    found = _imports(["json", "asyncio"])
    assert found["<numpy>"] == [] and found["json"] == []
    assert {"asyncio", "socket"} <= set(found["asyncio"])


def test_core_packages_import_nothing_forbidden() -> None:
    found = _imports(CORE)
    assert found == {"<numpy>": [], **{name: [] for name in CORE}}


_CALIBRATION = sorted(
    f"pixelpath.calibration.{p.stem}"
    for p in (Path(pixelpath.__file__).parent / "calibration").glob("*.py")
    if p.stem != "__init__"
)


@pytest.mark.skipif(not _CALIBRATION, reason="no calibration package yet")
def test_calibration_imports_nothing_forbidden() -> None:
    found = _imports(_CALIBRATION)
    assert found == {"<numpy>": [], **{name: [] for name in _CALIBRATION}}
