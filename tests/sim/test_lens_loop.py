"""The closed loop on a distorted (wide-angle) camera: with the lens model it tracks as on an ideal
camera; without it, the measurements are off by the distortion and so is the robot.

The rendered sensor of a fixed-camera scenario is rebuilt with a lens in the renderer (the frames
are distorted, k1 = -0.3, k2 = 0.1 for the scenario's focal length: 5 px at the bottom centre to
~25 px at the right edge, where the path runs) and, for the run "with the lens model", an :class:`UndistortingDetector` in front of the
tracker. The error is against the true tracked point in the ideal (reference) image.
"""

from __future__ import annotations

import dataclasses
from typing import Any

import numpy as np
import pytest

cv2 = pytest.importorskip("cv2")

from pixelpath.scenario import Scenario, example_text, parse_scenario  # noqa: E402
from pixelpath.sim import world  # noqa: E402
from pixelpath.sim.render import Renderer  # noqa: E402
from pixelpath.sim.vision_sensing import RenderedSensor  # noqa: E402
from pixelpath.sim.world import RunResult, simulate  # noqa: E402
from pixelpath.vision.lens import LensModel, UndistortingDetector  # noqa: E402

# a path along the bottom and up the right side of the image, where a wide-angle lens bends most
START = [220, 600]
WAYPOINTS = [[260, 580], [640, 610], [1040, 570], [1090, 380]]


def _scenario() -> Scenario:
    import tomllib

    data: dict[str, Any] = tomllib.loads(example_text("demo"))
    data["obstacles"] = []
    data["sensing"] = {**data.get("sensing", {}), "mode": "rendered"}
    data["robot"]["start_px"] = START
    data["reference"]["waypoints_px"] = WAYPOINTS
    data["run"]["duration_s"] = 60.0
    return parse_scenario(data, source="lens loop")


def _lens(s: Scenario) -> LensModel:
    cam = s.camera
    assert cam is not None
    k = cam.intrinsics
    return LensModel(k, np.array([-0.3, 0.1, 0.0, 0.0, 0.0]), (s.width_px, s.height_px))


def _run(monkeypatch: pytest.MonkeyPatch, s: Scenario, *, distort: bool, model: bool) -> RunResult:
    lens = _lens(s)
    real = world.make_sensor

    def make(scenario: Scenario, camera: Any) -> Any:
        sensor = real(scenario, camera)
        assert isinstance(sensor, RenderedSensor)
        if distort:
            cfg = dataclasses.replace(sensor.renderer.config, lens=lens)
            sensor.renderer = Renderer.from_config(cfg)
        if model:
            sensor.detector = UndistortingDetector(sensor.detector, lens)  # type: ignore[assignment]
        return sensor

    with monkeypatch.context() as m:
        m.setattr(world, "make_sensor", make)
        return simulate(s)


def _rms(result: RunResult) -> float:
    value = result.metrics["rms_error_after_convergence_px"]
    assert value is not None, f"never converged ({result.status})"
    return float(value)


def _whole_rms(result: RunResult, after_s: float = 5.0) -> float:
    t, err = result.trace["t_s"], result.trace["error_px"]
    return float(np.sqrt(np.mean(err[t >= after_s] ** 2)))


@pytest.mark.slow
def test_closed_loop_on_a_distorted_camera(monkeypatch: pytest.MonkeyPatch) -> None:
    s = _scenario()
    ideal = _run(monkeypatch, s, distort=False, model=False)
    with_model = _run(monkeypatch, s, distort=True, model=True)
    without = _run(monkeypatch, s, distort=True, model=False)
    runs = {"ideal": ideal, "model": with_model, "none": without}
    whole = {k: _whole_rms(r) for k, r in runs.items()}
    print({k: (r.status, r.metrics["rms_error_after_convergence_px"]) for k, r in runs.items()})
    print({k: round(v, 3) for k, v in whole.items()})
    assert ideal.status == with_model.status == "arrived"
    assert _rms(with_model) <= 1.2 * _rms(ideal)  # as on an ideal camera
    assert whole["model"] <= 1.2 * whole["ideal"]
    assert whole["none"] > 5.0 * whole["model"]  # without the model: off by the distortion
    assert whole["none"] > 2.0  # pixels, not tenths
