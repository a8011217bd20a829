"""Loading a live config with its calibration file; the links of a whole config, opened together."""

from __future__ import annotations

import builtins
import sys
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from pixelpath.calibration import calibrate_points
from pixelpath.errors import ConfigError, TransportError
from pixelpath.geometry.camera import PinholeCamera
from pixelpath.io import write_calibration
from pixelpath.io.live_config import load_live_config
from pixelpath.links import FakeLink, LogLink, NullLink, actuator_from_config, make_link
from pixelpath.live.config import lab_image_model, parse_live_config

ROBOT = '[[robots]]\nname = "{name}"\nmarker_id = {id}\nlink = {link}\n'


def test_calibration_file_is_read_relative_to_the_config(tmp_path: Path) -> None:
    cam = PinholeCamera(1280, 720, 1000.0, 3.0, 10.0, 0.0, 0.0)
    image = np.random.default_rng(2).uniform([0.0, 0.0], [1280.0, 720.0], (12, 2))
    ground = cam.ground_to_image.inverse.apply(image)
    cal = calibrate_points(image, ground, center_px=(639.5, 359.5))
    (tmp_path / "cal").mkdir()
    write_calibration(tmp_path / "cal" / "calibration.json", cal)
    cfg = tmp_path / "live.toml"
    cfg.write_text(
        '[camera]\nsource = "video.mp4"\n[calibration]\npath = "cal/calibration.json"\n'
        + ROBOT.format(name="ada", id=0, link='{ kind = "log" }')
    )
    setup = load_live_config(cfg)
    assert setup.calibration is not None and setup.calibration.method == "points"
    np.testing.assert_allclose(setup.image_model.theta, cal.model.theta)
    assert setup.resolve("video.mp4") == tmp_path / "video.mp4"


def test_lab_model_matches_the_lab_camera() -> None:
    cfg = parse_live_config(
        {
            "camera": {"source": 0},
            "calibration": {"source": "lab"},
            "robots": [{"name": "a", "marker_id": 0, "link": {"kind": "none"}}],
            "lab": {"camera": {"tilt_deg": 15.0}},
        }
    )
    model = lab_image_model(cfg)
    cam = PinholeCamera(1280, 720, 1000.0, 3.0, 15.0, 0.0, 0.0)
    g = cam.plane_to_image(cfg.markers.height_m)
    p_m = np.array([[0.3, -0.2], [0.0, 0.1]])
    v_m = np.array([[0.2, 0.0], [0.0, -0.1]])
    p_px = g.apply(p_m)
    v_px = (g.apply(p_m + 1e-6 * v_m) - p_px) / 1e-6
    ground = model.ground_velocity(p_px, v_px)
    np.testing.assert_allclose(np.linalg.norm(ground, axis=-1), [0.2, 0.1], rtol=1e-4)


def config(links: list[str]) -> Any:
    text = {
        "camera": {"source": 0},
        "calibration": {"source": "lab"},
        "lab": {},
        "robots": [],
    }
    import tomllib

    for i, link in enumerate(links):
        text["robots"].append(  # type: ignore[attr-defined]
            {"name": f"r{i}", "marker_id": i, "link": tomllib.loads(f"x = {link}")["x"]}
        )
    return parse_live_config(text)


def test_actuator_from_config_opens_every_link() -> None:
    act = actuator_from_config(config(['{ kind = "none" }', '{ kind = "log" }']))
    try:
        assert act.robots == ("r0", "r1")
    finally:
        act.close()
    assert isinstance(make_link("x", config(['{ kind = "log" }']).robots[0].link), LogLink)
    assert isinstance(make_link("x", config(['{ kind = "none" }']).robots[0].link), NullLink)


def test_a_link_that_does_not_open_closes_the_others(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    pytest.importorskip("serial")
    opened: list[FakeLink] = []
    import pixelpath.links as links

    real = links.make_link

    def fake_make_link(name: str, cfg: Any) -> Any:
        if cfg.kind == "none":
            link = FakeLink()
            opened.append(link)
            return link
        return real(name, cfg)

    monkeypatch.setattr(links, "make_link", fake_make_link)
    missing = tmp_path / "ttyUSB7"
    cfg = config(['{ kind = "none" }', f'{{ kind = "serial", port = "{missing}" }}'])
    with pytest.raises(TransportError) as info:
        links.actuator_from_config(cfg)
    assert (
        str(info.value)
        == f"robots.r1.link: serial port {missing}: cannot open: No such file or directory"
    )
    assert len(opened) == 1 and opened[0].closed and opened[0].sent == []  # nothing was sent


@pytest.mark.parametrize(
    ("module", "kind", "extra"),
    [
        ("cyclonedds", '{ kind = "dds" }', "dds"),
        ("zenoh", '{ kind = "zenoh", listen = ["tcp/127.0.0.1:1"] }', "zenoh"),
        ("serial", '{ kind = "serial", port = "/dev/null" }', "serial"),
    ],
)
def test_a_missing_extra_names_the_pip_install(
    module: str, kind: str, extra: str, monkeypatch: pytest.MonkeyPatch
) -> None:
    import pixelpath.links.dds as dds

    monkeypatch.setattr(dds, "_TYPES", {})
    real_import = builtins.__import__

    def no_module(name: str, *args: Any, **kwargs: Any) -> Any:
        if name == module or name.startswith(module + "."):
            raise ImportError(name)
        return real_import(name, *args, **kwargs)

    monkeypatch.setattr(builtins, "__import__", no_module)
    for mod in [m for m in sys.modules if m == module or m.startswith(module + ".")]:
        monkeypatch.delitem(sys.modules, mod)
    with pytest.raises(ConfigError, match=rf'pip install "pixelpath\[{extra}\]"'):
        make_link("r0", config([kind]).robots[0].link)
