"""Scenario files: every bad input is a one-line ConfigError naming the field; valid ones resolve."""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from pixelpath import scenario as scenario_mod
from pixelpath.errors import ConfigError
from pixelpath.geometry import ImageModel, PinholeCamera
from pixelpath.scenario import EXAMPLES, example_text, load_example, load_scenario, parse_scenario
from pixelpath.sim.world import simulate

CIRCLE = '[reference]\nkind = "circle"\n'


def _load_text(tmp_path: Path, text: str, name: str = "bad.toml") -> None:
    p = tmp_path / name
    p.write_text(text, encoding="utf-8")
    load_scenario(p)


def _error(tmp_path: Path, text: str) -> str:
    with pytest.raises(ConfigError) as info:
        _load_text(tmp_path, text)
    msg = str(info.value)
    assert "\n" not in msg, msg
    # the source is the file name (validation) or its path (TOML syntax errors)
    assert msg.split(": ", 1)[0].endswith("bad.toml"), msg
    return msg


@pytest.mark.parametrize(
    ("text", "expected"),
    [
        ("[camera\nwidth_px = 3\n", "invalid TOML"),
        ('reference = {kind = "circle"\n', "invalid TOML"),
        ("[reference]\nkind = 'circle'\nkind = 'ellipse'\n", "invalid TOML"),  # duplicate key
        (CIRCLE + "[foo]\nx = 1\n", "foo: unknown key"),
        (CIRCLE + "surprise = 1\n", "reference.surprise: unknown key"),
        (CIRCLE + "[camera]\nfocal = 800\n", "camera.focal: unknown key"),
        (CIRCLE + "[sensing]\nnoise = 0.5\n", "sensing.noise: unknown key"),
        (CIRCLE + "radius_px = -3\n", "reference.radius_px: must be > 0, got -3"),
        (
            CIRCLE + "[sensing]\nnoise_px = nan\n",
            "sensing.noise_px: must be a finite number, got nan",
        ),
        (CIRCLE + "[camera]\ntilt_deg = inf\n", "camera.tilt_deg: must be a finite number"),
        (
            CIRCLE + "[camera]\nground_to_image = [[1000, 0, 640], [0, -1000, 360], [0, nan, 3]]\n",
            "camera.ground_to_image[2][1]: must be a finite number, got nan",
        ),
        (CIRCLE + "center_px = [nan, 300]\n", "reference.center_px[0]: must be a finite number"),
        (CIRCLE + "[robot]\nstart_m = [0.0, -inf]\n", "robot.start_m[1]: must be a finite number"),
        (
            CIRCLE + "[camera]\ntilt_deg = 80\n",
            "camera.tilt_deg: the camera does not see the ground",
        ),
        (CIRCLE + "radius_px = 500\n", "reference: leaves the 1280x720 image"),
        (CIRCLE + "center_px = [100, 100]\n", "reference: leaves the 1280x720 image"),
        (CIRCLE + "[robot]\nstart_px = [1300, 300]\n", "robot.start_px: the start is outside"),
        (CIRCLE + "[robot]\nstart_m = [100.0, 0.0]\n", "robot.start_m: the start is outside"),
        (
            CIRCLE + "[robot]\nstart_px = [600, 300]\nstart_m = [0, 0]\n",
            "robot: give exactly one of start_px and start_m",
        ),
        (
            CIRCLE
            + "[camera]\nfocal_px = 800\nground_to_image = [[1, 0, 0], [0, 1, 0], [0, 0, 1]]\n",
            "camera: give either ground_to_image or the physical camera (focal_px), not both",
        ),
        (
            CIRCLE + "[camera]\nground_to_image = [[1, 0], [0, 1]]\n",
            "ground_to_image: must be a 3x3 matrix",
        ),
        (
            CIRCLE + "[camera]\nground_to_image = [[1, 0, 0], [0, 1, 0], [0, 0, 0]]\n",
            "camera.ground_to_image: matrix is singular",
        ),
        ('[reference]\nkind = "square"\n', "reference: must be one of"),
        ("[reference]\nradius_px = 100\n", "reference: missing 'kind'"),
        ("[camera]\ntilt_deg = 10\n", "reference: required, but missing"),
        (CIRCLE + "period_s = 1\n", "reference.period_s: the reference needs up to"),
        (CIRCLE + "period_s = 3000\n", "reference.period_s: the reference slows to"),
        (CIRCLE + "radius_px = 'big'\n", "reference.radius_px: must be a number, got 'big'"),
        (CIRCLE + "[camera]\nwidth_px = 12.5\n", "camera.width_px: must be an integer"),
        (CIRCLE + "[run]\nseed = -1\n", "run.seed: must be >= 0, got -1"),
        (CIRCLE + "[sensing]\ndropout = 1.5\n", "sensing.dropout: must be <= 1, got 1.5"),
        (CIRCLE + "[sensing]\nlatency_s = -0.1\n", "sensing.latency_s: must be >= 0"),
        (
            CIRCLE + "[controller]\nmin_speed_mps = 0.6\n",
            "controller.min_speed_mps: must be < robot.max_speed_mps",
        ),
        (CIRCLE + "[controller]\nkind = 'pid'\n", "controller.kind"),
        (
            '[reference]\nkind = "ellipse"\nsemi_axes_px = [100, -3]\n',
            "reference.semi_axes_px[1]: must be > 0",
        ),
        (
            '[reference]\nkind = "ellipse"\nsemi_axes_px = [100, 3, 4]\n',
            "reference.semi_axes_px: must have at most 2 items",
        ),
        (CIRCLE + "[camera]\nwidth_px = 0\n", "camera.width_px: must be > 0"),
    ],
)
def test_bad_inputs_name_the_field(tmp_path: Path, text: str, expected: str) -> None:
    msg = _error(tmp_path, text)
    assert expected in msg


# every float field of every section, set to NaN, +inf and -inf
_SECTIONS: dict[str, Any] = {
    "camera": scenario_mod.CameraConfig,
    "robot": scenario_mod.RobotConfig,
    "reference": scenario_mod.CircleConfig,
    "controller": scenario_mod.ControllerConfig,
    "observer": scenario_mod.ObserverConfig,
    "sensing": scenario_mod.SensingConfig,
    "run": scenario_mod.RunConfig,
}
_FLOAT_FIELDS = [
    (section, name)
    for section, cls in _SECTIONS.items()
    for name, info in cls.model_fields.items()
    if info.annotation is float
]


def test_the_float_field_list_is_not_empty() -> None:
    assert len(_FLOAT_FIELDS) >= 25
    assert ("sensing", "noise_px") in _FLOAT_FIELDS and ("reference", "radius_px") in _FLOAT_FIELDS


@pytest.mark.parametrize(
    ("section", "name"), _FLOAT_FIELDS, ids=[f"{s}.{n}" for s, n in _FLOAT_FIELDS]
)
@pytest.mark.parametrize("value", ["nan", "inf", "-inf"])
def test_non_finite_numbers_anywhere(tmp_path: Path, section: str, name: str, value: str) -> None:
    body = (
        f'kind = "circle"\n{name} = {value}\n' if section == "reference" else f"{name} = {value}\n"
    )
    text = (CIRCLE if section != "reference" else "") + f"[{section}]\n" + body
    msg = _error(tmp_path, text)
    assert f"{section}.{name}: must be a finite number" in msg


@pytest.mark.parametrize(
    "text",
    [
        CIRCLE + "[robot]\nheading_deg = true\n",
        CIRCLE + "[sensing]\nnoise_px = false\n",
        CIRCLE + "radius_px = '150'\n",
        CIRCLE + "[camera]\nwidth_px = '1280'\n",
        CIRCLE + "clockwise = 'yes'\n",
        CIRCLE + "clockwise = 1\n",
    ],
)
def test_wrong_types_are_not_coerced(tmp_path: Path, text: str) -> None:
    with pytest.raises(ConfigError):
        _load_text(tmp_path, text)


def test_file_errors(tmp_path: Path) -> None:
    with pytest.raises(ConfigError, match="no such scenario file"):
        load_scenario(tmp_path / "missing.toml")
    with pytest.raises(ConfigError, match="is a directory"):
        load_scenario(tmp_path)
    bad = tmp_path / "latin1.toml"
    bad.write_bytes(b'[reference]\nkind = "circle"\n# caf\xe9\n')
    with pytest.raises(ConfigError, match="not UTF-8 text"):
        load_scenario(bad)
    with pytest.raises(ConfigError, match="example: must be one of"):
        example_text("nope")


def test_ground_to_image_camera_works() -> None:
    cam = PinholeCamera(1280, 720, 900.0, 2.5, tilt_deg=25.0, yaw_deg=-40.0, roll_deg=4.0)
    data = {
        "camera": {"ground_to_image": cam.ground_to_image.tolist()},
        "reference": {"kind": "circle", "radius_px": 120, "period_s": 30},
        "run": {"duration_s": 20},
    }
    s = parse_scenario(data)
    assert s.camera is None
    assert s.ground_to_image.approx_equal(cam.ground_to_image)
    # the image model comes from the matrix alone and equals the physical camera's
    np.testing.assert_allclose(
        s.exact_image_model().theta,
        ImageModel.from_ground_to_image(cam.ground_to_image, s.image_center_px).theta,
        rtol=1e-12,
    )
    result = simulate(s)
    assert result.status == "completed"
    assert (
        result.metrics["convergence_time_s"] is not None
        and result.metrics["convergence_time_s"] < 15
    )


def test_start_m_works() -> None:
    s = parse_scenario(
        {"robot": {"start_m": [0.2, -0.1], "heading_deg": 45}, "reference": {"kind": "circle"}}
    )
    assert s.start_pose == pytest.approx((0.2, -0.1, math.radians(45)))
    px = s.ground_to_image.apply([0.2, -0.1])
    result = simulate(
        parse_scenario(
            {
                "robot": {"start_m": [0.2, -0.1], "heading_deg": 45},
                "reference": {"kind": "circle"},
                "run": {"duration_s": 1},
            }
        )
    )
    np.testing.assert_allclose([result.trace["u_px"][0], result.trace["v_px"][0]], px, atol=1e-9)
    # start_px gives the same pose through the inverse homography
    s2 = parse_scenario(
        {"robot": {"start_px": px.tolist(), "heading_deg": 45}, "reference": {"kind": "circle"}}
    )
    assert s2.start_pose == pytest.approx(s.start_pose, abs=1e-12)


def test_defaults() -> None:
    s = parse_scenario({"reference": {"kind": "circle"}})
    c = s.config
    assert (c.camera.width_px, c.camera.height_px, c.camera.focal_px, c.camera.tilt_deg) == (
        1280,
        720,
        1000.0,
        20.0,
    )
    assert c.sensing.rate_hz == 30 and c.sensing.lost_after_s == 0.2
    assert c.controller.natural_freq_radps == 1.5 and c.controller.min_speed_mps == 0.02
    assert c.run.duration_s == 60 and c.run.seed == 0
    # the default start is the image centre and the curve is centred there too
    np.testing.assert_allclose(
        s.ground_to_image.apply(s.start_pose[:2]), s.image_center_px, atol=1e-9
    )


@pytest.mark.parametrize("name", ["circle", "ellipse", "figure8"])
def test_examples_load(name: str) -> None:
    assert name in EXAMPLES
    s = load_example(name)
    assert s.source == f"example {name}"
    assert s.reference is not None and s.config.reference.kind == name
    assert s.camera is not None and s.camera.sees_ground_everywhere()


def test_every_listed_example_loads() -> None:
    for name in EXAMPLES:
        load_example(name)


def _screen_angle_deg(points: np.ndarray, center: tuple[float, float]) -> np.ndarray:
    """Angles counter-clockwise on the screen (v points down), from +u."""
    return np.degrees(np.arctan2(-(points[..., 1] - center[1]), points[..., 0] - center[0]))


def test_phase_and_direction_follow_the_screen() -> None:
    s = parse_scenario(
        {
            "reference": {
                "kind": "circle",
                "center_px": [640, 360],
                "radius_px": 100,
                "phase_deg": 90,
            }
        }
    )
    assert s.reference is not None
    np.testing.assert_allclose(
        s.reference.at(0.0).position_px, [640.0, 260.0], atol=1e-9
    )  # the top
    a0, a1 = _screen_angle_deg(s.reference.at(np.array([0.0, 1.0])).position_px, (640.0, 360.0))
    assert a1 > a0  # counter-clockwise on the screen by default


def test_rotation_is_counter_clockwise_on_the_screen() -> None:
    s = parse_scenario(
        {
            "reference": {
                "kind": "ellipse",
                "center_px": [640, 360],
                "semi_axes_px": [300, 100],
                "rotation_deg": 30,
            }
        }
    )
    assert s.reference is not None
    pts = s.reference.sample(3601)
    far = pts[np.argmax(np.linalg.norm(pts - [640.0, 360.0], axis=1))]
    angle = float(_screen_angle_deg(far, (640.0, 360.0))) % 180.0
    assert angle == pytest.approx(30.0, abs=0.2)  # the major axis points up and to the right
