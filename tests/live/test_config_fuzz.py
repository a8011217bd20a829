"""Any value at any key of a live config: it validates, or fails with one ConfigError line."""

from __future__ import annotations

import copy
from typing import Any

from hypothesis import given, settings
from hypothesis import strategies as st

from pixelpath.errors import ConfigError
from pixelpath.live.config import parse_live_config

VALID: dict[str, Any] = {
    "camera": {"source": 0, "width_px": 1280, "height_px": 720, "fps": 30.0},
    "calibration": {"source": "lab"},
    "supervisor": {"lost_after_s": 0.2},
    "recording": {"path": "run.mcap", "frame_every": 2},
    "robots": [
        {
            "name": "ada",
            "marker_id": 1,
            "link": {"kind": "dds", "namespace": "ada", "domain_id": 3, "rate_hz": 20.0},
            "task": {"kind": "waypoints", "waypoints_px": [[100, 100], [300, 200]]},
        },
        {"name": "bob", "marker_id": 2, "link": {"kind": "serial", "port": "/dev/ttyUSB0"}},
        {
            "name": "cyd",
            "marker_id": 3,
            "link": {"kind": "zenoh", "listen": ["tcp/127.0.0.1:7447"]},
        },
    ],
    "lab": {
        "port": 0,
        "camera": {"tilt_deg": 10.0},
        "robots": [{"name": "ada", "start_px": [100, 100]}],
    },
}


def paths(node: Any, prefix: tuple[Any, ...] = ()) -> list[tuple[Any, ...]]:
    out = [prefix] if prefix else []
    if isinstance(node, dict):
        for k, v in node.items():
            out += paths(v, (*prefix, k))
    elif isinstance(node, list):
        for i, v in enumerate(node):
            out += paths(v, (*prefix, i))
    return out


PATHS = paths(VALID)
scalars = st.one_of(
    st.integers(-(2**70), 2**70),
    st.floats(allow_nan=True, allow_infinity=True),
    st.text(max_size=30),
    st.booleans(),
)
values = st.recursive(
    scalars,
    lambda inner: (
        st.lists(inner, max_size=3) | st.dictionaries(st.text(max_size=8), inner, max_size=3)
    ),
    max_leaves=6,
)


def test_valid_base() -> None:
    parse_live_config(copy.deepcopy(VALID))


@settings(max_examples=150, deadline=None)
@given(st.sampled_from(PATHS), values, st.booleans())
def test_any_value_anywhere(path: tuple[Any, ...], value: Any, delete: bool) -> None:
    data = copy.deepcopy(VALID)
    node: Any = data
    for key in path[:-1]:
        node = node[key]
    if delete and isinstance(node, dict):
        del node[path[-1]]
    else:
        node[path[-1]] = value
    try:
        parse_live_config(data, "fuzz.toml")
    except ConfigError as exc:
        text = str(exc)
        assert text.startswith("fuzz.toml: ") and "\n" not in text and len(text) < 400
