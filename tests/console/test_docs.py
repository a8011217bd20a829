"""The console's ``>>>`` examples run and pass; the page's files ship in the package."""

from __future__ import annotations

import doctest
import importlib
from importlib import resources

import pytest

MODULES = [
    "pixelpath.console.messages",
    "pixelpath.console.plan",
    "pixelpath.console.replay",
    "pixelpath.console.server",
    "pixelpath.runtime.clocks_realtime",
]


@pytest.mark.parametrize("name", MODULES)
def test_docstring_examples(name: str) -> None:
    module = importlib.import_module(name)
    result = doctest.testmod(module, optionflags=doctest.ELLIPSIS | doctest.NORMALIZE_WHITESPACE)
    assert result.attempted > 0, f"{name} has no examples"
    assert result.failed == 0


def test_the_page_ships_with_the_package_and_loads_nothing_from_elsewhere() -> None:
    static = resources.files("pixelpath.console").joinpath("static")
    html = static.joinpath("index.html").read_text("utf-8")
    js = static.joinpath("console.js").read_text("utf-8")
    css = static.joinpath("console.css").read_text("utf-8")
    assert 'src="/static/console.js"' in html and 'href="/static/console.css"' in html
    for text in (html, js, css):  # offline: no CDN, no other host
        assert "http://" not in text and "https://" not in text and "//cdn" not in text
