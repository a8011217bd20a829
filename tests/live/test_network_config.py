"""A live config with a camera network: ``[[cameras]]``, ``[network]``, ``[handoff]``,
``[[lab.cameras]]`` and a robot's home camera; the resolved network and the tasks across views."""

from __future__ import annotations

import copy
import json
import tomllib
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from pixelpath.errors import ConfigError
from pixelpath.io.live_config import load_live_config
from pixelpath.live.config import parse_live_config
from pixelpath.live.network import lab_network, load_network, network_loop, network_tasks

EXAMPLE = Path(__file__).resolve().parents[2] / "examples" / "lab" / "lab_network.toml"
DOC: dict[str, Any] = tomllib.loads(EXAMPLE.read_text())


def _doc(**changes: Any) -> dict[str, Any]:
    data = copy.deepcopy(DOC)
    for dotted, value in changes.items():
        node: Any = data
        keys = dotted.split("__")
        for k in keys[:-1]:
            node = node[int(k)] if k.isdigit() else node[k]
        if value is ...:
            del node[keys[-1]]
        else:
            node[keys[-1]] = value
    return data


def test_the_example_resolves_to_three_cameras_in_a_row() -> None:
    setup = load_live_config(EXAMPLE)
    cfg = setup.config
    assert cfg.camera.source == cfg.cameras[0].source  # [camera] defaults to the first camera
    net = load_network(setup)
    assert net.names == ("left", "middle", "right") and net.home == {"ada": "left"}
    assert set(net.network.links) == {("left", "middle"), ("middle", "right")}
    assert net.rule.handoff_margin_px == 60
    loop = network_loop(cfg, net)
    assert loop.views is not None and loop.dt_s == pytest.approx(1 / 20)


def test_waypoints_given_in_other_cameras_are_the_same_floor_points_in_the_home_image() -> None:
    setup = load_live_config(EXAMPLE)
    cfg = setup.config
    floor = lab_network(cfg)  # the exact cameras of the markers' plane
    task = network_tasks(cfg, load_network(setup))["ada"]
    path = task.path  # type: ignore[union-attr]
    given = cfg.robots[0].task
    assert given is not None
    home = floor.camera("left").ground_to_image
    for cam, p in zip(given.camera, given.waypoints_px, strict=True):  # type: ignore[union-attr]
        want_m = floor.camera(cam).ground_to_image.inverse.apply(np.array(p))
        d = path.closest(home.apply(want_m)).distance_px
        assert float(d) < 1e-6  # the path passes through it


@pytest.mark.parametrize(
    ("changes", "says"),
    [
        ({"network": ...}, "network: required with [[cameras]]"),
        ({"cameras__1__name": "left"}, "cameras[1].name: 'left' is already cameras[0]'s"),
        ({"cameras__0__name": "left-1"}, "cameras[0].name"),
        ({"robots__0__camera": "top"}, "robots[0].camera: no camera named 'top'"),
        ({"lab__cameras": []}, "lab.cameras: give one [[lab.cameras]] per camera"),
        ({"lab__cameras__2__name": "left"}, "lab.cameras: give one [[lab.cameras]] per camera"),
        ({"safety": {"enabled": True}}, "safety.enabled: with [[cameras]]"),
        ({"observer": {"kind": "ekf"}}, "observer.kind: with [[cameras]]"),
        (
            {"controller": {"kind": "pure_pursuit"}},
            'controller.kind: with [[cameras]], only "flatness"',
        ),
        (
            {"cameras__0__calibration": "a.json"},
            "cameras[0].calibration: not used with calibration",
        ),
        ({"network__homographies": "n.json"}, "network.homographies: not used with calibration"),
        ({"network__endpoint": "x"}, "network.endpoint"),
        ({"network__key_prefix": "a b"}, "key_prefix: must be a ROS 2 name"),
        ({"network__camera_timeout_s": 0}, "network.camera_timeout_s"),
        ({"network__oops": 1}, "network.oops"),
        (
            {"calibration": {"source": "file", "path": "c.json"}},
            "cameras[0].calibration: required",
        ),
        ({"lab__cameras__0__ground_to_image": [[1, 0, 0], [0, 1, 0], [0, 0, 1]]}, "lab.cameras[0]"),
    ],
)
def test_a_bad_network_is_one_line_naming_the_key(changes: dict[str, Any], says: str) -> None:
    with pytest.raises(ConfigError) as e:
        parse_live_config(_doc(**changes), "net.toml")
    assert says in str(e.value) and "\n" not in str(e.value)


def test_network_keys_without_cameras_are_refused() -> None:
    base = {
        "camera": {"source": "http://127.0.0.1:1/stream.mjpg"},
        "calibration": {"source": "lab"},
        "robots": [{"name": "ada", "marker_id": 1, "link": {"kind": "none"}}],
        "lab": {},
    }
    for extra, says in (
        ({"network": {"endpoint": "tcp/127.0.0.1:7448"}}, "network: needs a camera network"),
        ({"handoff": {}}, "handoff: needs a camera network"),
    ):
        with pytest.raises(ConfigError, match=says):
            parse_live_config({**base, **extra})
    robot = {**base["robots"][0], "camera": "left"}  # type: ignore[index]
    with pytest.raises(ConfigError, match=r"robots\[0\].camera: needs a camera network"):
        parse_live_config({**base, "robots": [robot]})


def test_a_waypoint_outside_the_image_it_is_given_in_is_refused(tmp_path: Path) -> None:
    setup = load_live_config(EXAMPLE)
    net = load_network(setup)
    doc = _doc(robots__0__task__waypoints_px=[[133.7, 175.5], [474.4, 119.9], [700.0, 226.3]])
    doc["robots"][0]["task"]["camera"] = ["left", "left", "middle"]
    cfg = parse_live_config(doc)
    with pytest.raises(
        ConfigError,
        match=r"robots\[0\].task.waypoints_px\[2\]: \[700, 226.3\] is "
        r"outside the 640x360 image of camera 'middle'",
    ):
        network_tasks(cfg, net)
    doc["robots"][0]["task"]["camera"] = ["left", "middle"]
    with pytest.raises(ConfigError, match="give one camera, or one per waypoint"):
        network_tasks(parse_live_config(doc), net)


def test_calibration_files_and_the_network_json_give_the_same_network(tmp_path: Path) -> None:
    """The file route (a calibration.json per camera and pixelpath calibrate network's
    network.json) reads back the lab's exact models and homographies."""
    from pixelpath.calibration.points import calibrate_points
    from pixelpath.geometry.transfer import fit_image_transfer
    from pixelpath.io.calibration_json import write_calibration
    from pixelpath.io.network_json import NetworkLink

    setup = load_live_config(EXAMPLE)
    exact = load_network(setup).network
    floor = lab_network(setup.config)
    doc = _doc(calibration={"source": "file", "path": "left.json"})
    links = []
    rng = np.random.default_rng(0)
    for i, cam in enumerate(doc["cameras"]):
        c = floor.camera(cam["name"])
        g = c.ground_to_image
        ground = g.inverse.apply(rng.uniform([50, 50], [590, 310], (200, 2)))
        cal = calibrate_points(
            g.apply(ground), ground, center_px=c.center_px, image_size_px=(640, 360)
        )
        write_calibration(tmp_path / f"{cam['name']}.json", cal)
        cam["calibration"] = f"{cam['name']}.json"
        if i:
            a = floor.camera(doc["cameras"][i - 1]["name"])
            shared = ground[a.sees(ground)]  # the floor points both see
            fit = fit_image_transfer(a.ground_to_image.apply(shared), g.apply(shared))
            links.append(NetworkLink(a.name, c.name, fit, len(shared), "points"))
    from pixelpath.io.network_json import write_network

    write_network(tmp_path / "network.json", links)
    doc["network"]["homographies"] = "network.json"
    del doc["lab"]
    text = _toml(doc)
    (tmp_path / "net.toml").write_text(text)
    net = load_network(load_live_config(tmp_path / "net.toml"))
    p = np.array([500.0, 200.0])
    for a, b in (("left", "middle"), ("left", "right"), ("right", "middle")):
        got, want = net.network.transfer(a, b).position(p), exact.transfer(a, b).position(p)
        assert np.allclose(got, want, atol=1e-6)
    got_theta = net.network.view("middle").model.theta
    assert np.allclose(got_theta, exact.view("middle").model.theta, rtol=1e-6, atol=1e-9)


def _toml(doc: dict[str, Any]) -> str:
    """A small TOML writer for these documents (tables, arrays of tables, scalars, arrays)."""
    out: list[str] = []

    def value(v: Any) -> str:
        if isinstance(v, bool):
            return "true" if v else "false"
        if isinstance(v, str):
            return json.dumps(v)
        if isinstance(v, list):
            return "[" + ", ".join(value(x) for x in v) + "]"
        if isinstance(v, dict):
            return "{ " + ", ".join(f"{k} = {value(x)}" for k, x in v.items()) + " }"
        return repr(v)

    def table(name: str, d: dict[str, Any], header: str) -> None:
        out.append(header)
        subs = []
        for k, v in d.items():
            if isinstance(v, dict) or (isinstance(v, list) and v and isinstance(v[0], dict)):
                subs.append((k, v))
            else:
                out.append(f"{k} = {value(v)}")
        for k, v in subs:
            full = f"{name}.{k}" if name else k
            if isinstance(v, dict):
                table(full, v, f"[{full}]")
            else:
                for item in v:
                    table(full, item, f"[[{full}]]")

    table("", doc, "")
    return "\n".join(out) + "\n"


def test_the_lab_model_of_a_network_config_is_its_first_cameras() -> None:
    setup = load_live_config(EXAMPLE)  # [camera] and the setup's model: the first camera's
    first = load_network(setup).network.view("left").model
    assert np.allclose(setup.image_model.theta, first.theta, rtol=1e-12, atol=1e-12)
