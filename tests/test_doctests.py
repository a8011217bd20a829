"""The ``>>>`` examples in the public docstrings run, and pass."""

from __future__ import annotations

import doctest
import importlib

import pytest

MODULES = [
    "pixelpath.control.flatness",
    "pixelpath.estimation.ekf",
    "pixelpath.estimation.observer",
    "pixelpath.geometry.homography",
    "pixelpath.geometry.image_model",
    "pixelpath.kinematics",
    "pixelpath.path.quadratic",
    "pixelpath.records",
    "pixelpath.runtime.loop",
    "pixelpath.runtime.supervisor",
    "pixelpath.sim.dynamics",
]


@pytest.mark.parametrize("name", MODULES)
def test_docstring_examples(name: str) -> None:
    module = importlib.import_module(name)
    result = doctest.testmod(module, optionflags=doctest.ELLIPSIS | doctest.NORMALIZE_WHITESPACE)
    assert result.attempted > 0, f"{name} has no examples"
    assert result.failed == 0
