"""The live examples (examples/lab/*.toml) validate, and the lab starts on each of them."""

from __future__ import annotations

import copy
import random
import socket
import time
import tomllib
from pathlib import Path
from typing import Any

import pytest

from pixelpath.io.live_config import load_live_config
from pixelpath.lab.app import Lab
from pixelpath.live.config import parse_live_config

EXAMPLES = sorted((Path(__file__).resolve().parents[2] / "examples" / "lab").glob("*.toml"))


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def isolated(data: dict[str, Any], tmp_path: Path) -> dict[str, Any]:
    """The example with free ports, a random DDS domain and pty paths in ``tmp_path``."""
    data = copy.deepcopy(data)
    domain = random.randint(1, 200)
    port = free_port()
    for r in data["robots"]:
        link = r["link"]
        if link["kind"] == "dds":
            link["domain_id"] = domain
        elif link["kind"] == "zenoh":
            link["connect"] = [f"tcp/127.0.0.1:{port}"]
        elif link["kind"] == "serial":
            link["port"] = str(tmp_path / f"{r['name']}.tty")
    data["lab"]["port"] = 0
    return data


def test_there_are_examples_of_every_link() -> None:
    kinds = {r["link"]["kind"] for p in EXAMPLES for r in tomllib.loads(p.read_text())["robots"]}
    assert kinds == {"dds", "zenoh", "serial"}


@pytest.mark.parametrize("path", EXAMPLES, ids=lambda p: p.name)
def test_example_loads_and_the_lab_runs(path: Path, tmp_path: Path) -> None:
    pytest.importorskip("cv2")
    setup = load_live_config(path)  # the file as shipped, with its calibration
    assert setup.config.lab is not None
    config = parse_live_config(isolated(tomllib.loads(path.read_text()), tmp_path), path.name)
    with Lab(config) as lab:
        time.sleep(0.3)
        assert lab.frames_rendered >= 2
        assert lab.ready is not None and set(lab.ready.robots) == {r.name for r in config.robots}
