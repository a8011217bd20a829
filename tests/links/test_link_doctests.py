"""The ``>>>`` examples of the live config and the links run, and pass."""

from __future__ import annotations

import doctest
import importlib

import pytest

MODULES = ["pixelpath.live.config", "pixelpath.links.base", "pixelpath.links.actuator"]


@pytest.mark.parametrize("name", MODULES)
def test_docstring_examples(name: str) -> None:
    module = importlib.import_module(name)
    result = doctest.testmod(module, optionflags=doctest.ELLIPSIS | doctest.NORMALIZE_WHITESPACE)
    assert result.attempted > 0, f"{name} has no examples"
    assert result.failed == 0
