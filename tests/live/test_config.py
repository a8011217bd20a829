"""The live config schema: defaults, the link union, one-line errors naming the key."""

from __future__ import annotations

import copy
from pathlib import Path
from typing import Any

import pytest

from pixelpath.errors import ConfigError
from pixelpath.io.live_config import load_live_config, read_live_config
from pixelpath.live.config import (
    DdsLinkConfig,
    SerialLinkConfig,
    ZenohLinkConfig,
    dds_topic,
    lab_image_model,
    parse_live_config,
    task_from_config,
)
from pixelpath.runtime import CurveTask, PathTask

BASE: dict[str, Any] = {
    "camera": {"source": "http://127.0.0.1:8080/stream.mjpg"},
    "calibration": {"source": "lab"},
    "robots": [
        {
            "name": "ada",
            "marker_id": 1,
            "link": {"kind": "dds", "namespace": "ada", "domain_id": 7},
            "task": {"kind": "waypoints", "waypoints_px": [[400, 360], [800, 360]]},
        }
    ],
    "lab": {"robots": [{"name": "ada", "start_px": [400, 400]}]},
}


def cfg_with(**changes: Any) -> dict[str, Any]:
    data = copy.deepcopy(BASE)
    for dotted, value in changes.items():
        node: Any = data
        keys = dotted.split("__")
        for k in keys[:-1]:
            node = node[int(k)] if k.isdigit() else node[k]
        last = keys[-1]
        if value is ...:
            del node[last]
        else:
            node[last] = value
    return data


def test_defaults_and_link() -> None:
    cfg = parse_live_config(copy.deepcopy(BASE))
    link = cfg.robots[0].link
    assert isinstance(link, DdsLinkConfig)
    assert (link.rate_hz, link.robot_timeout_s, link.stale_after_s) == (20.0, 0.5, 0.25)
    assert dds_topic(link) == "rt/ada/cmd_vel"
    assert cfg.supervisor.lost_after_s == 0.2 and cfg.recording.frame_every == 1
    assert cfg.lab is not None and cfg.lab.robot_timeout_s == 0.5 and cfg.lab.host == "127.0.0.1"
    assert cfg.robot("ada").marker_id == 1


@pytest.mark.parametrize(
    ("changes", "message"),
    [
        ({"robots__0__link__kind": "carrier_pigeon"}, "robots[0].link: must be one of"),
        ({"robots__0__link__kind": ...}, "robots[0].link: missing 'kind' (one of dds, zenoh"),
        ({"robots__0__link__rate_hz": 3.0}, "rate_hz: must be >= 2 / robot_timeout_s = 4 Hz"),
        ({"robots__0__link__domain_id": 300}, "robots[0].link.domain_id: must be <= 232, got 300"),
        ({"robots__0__link__namespace": "1bad"}, "namespace: must be a ROS 2 name"),
        ({"robots__0__link__colour": "red"}, "robots[0].link.colour: unknown key"),
        ({"camera__source": 1.5}, "camera.source: must be a device index or a path/URL string"),
        ({"calibration": {}}, "calibration: path: required"),
        ({"robots__0__marker_id": 60}, "robots[0].marker_id: must be < 50 for DICT_5X5_50"),
        ({"robots__0__task__kind": "spiral"}, "robots[0].task: must be one of"),
        ({"lab__robots__0__name": "bob"}, "lab.robots[0].name: 'bob' is not one of the [[robots]]"),
        (
            {"lab__camera": {"ground_to_image": [[1, 0, 0], [0, 1, 0], [0, 0, 1]]}},
            "needs the physical camera",
        ),
        ({"robots": []}, "robots: must have at least 1 items"),
        ({"supervisor": {"lost_after_s": -1.0}}, "supervisor.lost_after_s: must be > 0"),
    ],
)
def test_errors_are_one_line_naming_the_key(changes: dict[str, Any], message: str) -> None:
    with pytest.raises(ConfigError) as info:
        parse_live_config(cfg_with(**changes), "lab.toml")
    text = str(info.value)
    assert text.startswith("lab.toml: ") and "\n" not in text
    assert message in text


def test_duplicate_names_ports_and_markers() -> None:
    two = copy.deepcopy(BASE)
    serial = {"kind": "serial", "port": "/dev/ttyUSB0"}
    two["robots"] = [
        {"name": "a", "marker_id": 1, "link": serial},
        {"name": "b", "marker_id": 2, "link": serial},
    ]
    two["lab"] = {}
    with pytest.raises(ConfigError, match=r"robots\[1\].link.port: '/dev/ttyUSB0' is already"):
        parse_live_config(two)
    two["robots"][1]["link"] = {"kind": "none"}
    two["robots"][1]["marker_id"] = 1
    with pytest.raises(ConfigError, match=r"robots\[1\].marker_id: 1 is already used"):
        parse_live_config(two)


def test_link_kinds() -> None:
    z = ZenohLinkConfig.model_validate({"kind": "zenoh", "listen": ["tcp/127.0.0.1:7447"]})
    assert (z.key_format, z.mode, z.scouting) == ("bridge", "peer", False)
    with pytest.raises(ValueError, match="connect"):
        ZenohLinkConfig.model_validate({"kind": "zenoh"})
    s = SerialLinkConfig.model_validate(
        {
            "kind": "serial",
            "port": "/dev/x",
            "mode": "wheels",
            "wheel_base_m": 0.16,
            "wheel_radius_m": 0.033,
        }
    )
    assert s.baud == 115200
    with pytest.raises(ValueError, match="wheel_base_m, wheel_radius_m: required"):
        SerialLinkConfig.model_validate({"kind": "serial", "port": "/dev/x", "mode": "wheels"})
    with pytest.raises(ValueError, match="only used with"):
        SerialLinkConfig.model_validate({"kind": "serial", "port": "/dev/x", "wheel_base_m": 0.1})


def test_tasks_and_lab_model() -> None:
    cfg = parse_live_config(copy.deepcopy(BASE))
    task = cfg.robots[0].task
    assert task is not None
    t = task_from_config(task, image_size_px=(1280, 720))
    assert isinstance(t, PathTask)
    assert t.goal_px == (800.0, 360.0)
    circle = parse_live_config(cfg_with(robots__0__task={"kind": "circle", "radius_px": 100.0}))
    assert circle.robots[0].task is not None
    c = task_from_config(circle.robots[0].task, image_size_px=(1280, 720))
    assert isinstance(c, CurveTask)
    model = lab_image_model(cfg)
    assert model.center_px.tolist() == [639.5, 359.5]


def test_loader(tmp_path: Path) -> None:
    p = tmp_path / "lab.toml"
    p.write_text(
        '[camera]\nsource = 0\n[calibration]\nsource = "lab"\n[lab]\n'
        '[[robots]]\nname = "ada"\nmarker_id = 0\nlink = { kind = "none" }\n'
    )
    setup = load_live_config(p)
    assert setup.calibration is None and setup.config.camera.source == 0
    assert setup.resolve("x.json") == tmp_path / "x.json"
    p.write_text("[camera\n")
    with pytest.raises(ConfigError, match=r"lab\.toml: invalid TOML"):
        read_live_config(p)
    with pytest.raises(ConfigError, match="no such config file"):
        read_live_config(tmp_path / "missing.toml")
    p.write_text(
        '[camera]\nsource = 0\n[calibration]\npath = "nope.json"\n'
        '[[robots]]\nname = "ada"\nmarker_id = 0\nlink = { kind = "none" }\n'
    )
    with pytest.raises(ConfigError, match=r"lab.toml: calibration.path: nope.json: cannot read"):
        load_live_config(p)
