"""The loop across a camera network: measurements between images, the exact hand-off, no flapping,
and a robot no camera sees is stopped (runtime/views.py, docs/math.md §9)."""

from __future__ import annotations

import copy
import itertools
import math

import numpy as np
import pytest

from pixelpath.control import RobotLimits
from pixelpath.errors import ConfigError
from pixelpath.estimation.observer import ImageObserver, ObserverGains
from pixelpath.geometry import PinholeCamera
from pixelpath.geometry.homography import Homography
from pixelpath.geometry.image_model import ImageModel
from pixelpath.geometry.network import CameraNetwork, CameraView, HandoffRule
from pixelpath.geometry.transfer import ImageTransfer
from pixelpath.path import QuadraticPath
from pixelpath.records import Measurement
from pixelpath.runtime import (
    ControllerSpec,
    Loop,
    ObserverSpec,
    PathTask,
    RobotSpec,
    SupervisorConfig,
)
from pixelpath.runtime.views import ViewsSpec
from pixelpath.sim.dynamics import step_unicycle

DT = 1 / 30


def _cameras() -> list[PinholeCamera]:
    return [
        PinholeCamera(1280, 720, focal_px=900, height_m=3.0, tilt_deg=t, yaw_deg=y, origin_m=(x, 0))
        for x, t, y in ((0.0, 12.0, 3.0), (3.5, 8.0, -2.0), (7.0, 15.0, 1.0))
    ]


def _network(cams: list[PinholeCamera]) -> CameraNetwork:
    views = [
        CameraView(n, 1280, 720, ImageModel.from_ground_to_image(c.ground_to_image, c.principal))
        for n, c in zip("abc", cams, strict=True)
    ]

    def link(i: int, j: int) -> ImageTransfer:
        m = cams[j].ground_to_image.matrix @ cams[i].ground_to_image.inverse.matrix
        return ImageTransfer(Homography(m))

    return CameraNetwork(tuple(views), {("a", "b"): link(0, 1), ("b", "c"): link(1, 2)})


def _measure(cams, net, t, name, pose, rng, noise=0.5):  # type: ignore[no-untyped-def]
    out = []
    for c, v in zip(cams, net.views, strict=True):
        p = c.ground_to_image.apply(pose[:2])
        if v.margin_px(p) > 0 and bool(v.model.sees_ground(p)):
            out.append(Measurement(t, name, p + rng.normal(0, noise, 2), camera=v.name))
    return out


def _corridor_run(seed: int = 0, noise: float = 0.5):  # type: ignore[no-untyped-def]
    cams = _cameras()
    net = _network(cams)
    floor = np.array([[-1.0, 0.3], [1.0, -0.2], [3.5, 0.3], [6.0, -0.2], [8.0, 0.1]])
    path = QuadraticPath.from_waypoints(cams[0].ground_to_image.apply(floor))
    loop = Loop(
        [RobotSpec("r", RobotLimits(), task=PathTask(path, 60.0))],
        net.views[0].model,
        dt_s=DT,
        views=ViewsSpec(net, HandoffRule(), {"r": "a"}),
    )
    pose = np.array([-1.0, 0.3, 0.0])
    rng = np.random.default_rng(seed)
    rows = []
    for k in range(2000):
        t = k * DT
        out = loop.step(t, _measure(cams, net, t, "r", pose, rng, noise))
        assert out.cameras is not None
        rows.append((t, out.command.speed_mps[0], out.command.turn_radps[0], out.cameras[0]))
        pose = step_unicycle(pose, out.command.speed_mps[0], out.command.turn_radps[0], DT)
        if out.state[0] == "arrived":
            break
    return loop, pose, rows, path, cams


def test_a_robot_drives_the_corridor_with_one_handoff_per_boundary_and_no_jump() -> None:
    loop, pose, rows, path, cams = _corridor_run()
    assert loop.state == ["arrived"]
    goal_m = cams[0].ground_to_image.inverse.apply(path.waypoints_px[-1])
    assert math.dist(pose[:2], goal_m) < 0.01  # within 1 cm of the goal
    cams_seq = [r[3] for r in rows]
    switches = [(a, b) for a, b in itertools.pairwise(cams_seq) if a != b]
    assert switches == [("a", "b"), ("b", "c")]  # each once: no flapping
    assert loop.views is not None and len(loop.views.handoffs) == 2
    speed = np.array([r[1] for r in rows])
    turn = np.array([r[2] for r in rows])
    ds, dw = np.abs(np.diff(speed)), np.abs(np.diff(turn))
    at = [k for k in range(1, len(rows)) if cams_seq[k] != cams_seq[k - 1]]
    away = np.ones(len(ds), bool)
    away[:150] = False  # the start
    away[-150:] = False  # the braking
    for k in at:
        away[max(0, k - 31) : k + 30] = False
    for k in at:  # the change at a hand-off is one of a frame's ordinary changes
        assert ds[k - 1] <= np.percentile(ds[away], 99)
        assert dw[k - 1] <= np.percentile(dw[away], 99)


def test_a_handoff_keeps_nu_the_progress_and_moves_the_observer_state_exactly() -> None:
    cams = _cameras()
    net = _network(cams)
    floor = np.array([[1.0, 0.0], [2.0, 0.05], [3.5, 0.0]])
    path = QuadraticPath.from_waypoints(cams[0].ground_to_image.apply(floor))
    loop = Loop(
        [RobotSpec("r", RobotLimits(), task=PathTask(path, 60.0))],
        net.views[0].model,
        dt_s=DT,
        views=ViewsSpec(net, HandoffRule(), {"r": "a"}),
    )
    views = loop.views
    assert views is not None
    pose = np.array([1.0, 0.0, 0.0])
    rng = np.random.default_rng(1)
    before = None
    for k in range(900):
        t = k * DT
        if views.camera_names() == ("a",):
            group = loop._groups[0]
            before = (
                float(group.controller.speed_mps[0]),
                loop.observer.position_px.copy(),
                loop.observer.velocity_px_s.copy(),
                float(loop._paths.s_px[0]) if loop._paths is not None else math.nan,
            )
        out = loop.step(t, _measure(cams, net, t, "r", pose, rng))
        pose = step_unicycle(pose, out.command.speed_mps[0], out.command.turn_radps[0], DT)
        if views.handoffs:
            break
    assert views.handoffs and views.handoffs[0].target == "b"
    assert before is not None
    # nu is whatever the controller held before, then one step of the same law: close, not reset
    assert loop._groups[0].controller.model is net.views[1].model
    assert abs(float(out.command.speed_mps[0]) - before[0]) < 0.01
    assert before[0] > 0.1
    # the progress went on from where it was (it lives in the home image)
    assert loop._paths is not None and float(loop._paths.s_px[0]) >= before[3]


def test_observer_transfer_moves_the_delayed_state_and_the_inputs() -> None:
    """The moved observer predicts (over its latency, through its moved inputs) what the old one
    predicts, carried into the new image: exact at the capture, to second order after it."""
    tr = _network(_cameras()).transfer("a", "b")
    gains = ObserverGains.steady_state_kalman(DT, 10.0, 0.5)
    for n in (1, 3):
        obs = ImageObserver(gains, n_robots=n, latency_s=0.1)
        for k in range(20):
            y = np.array([[1000.0 + 2 * k + j, 300.0 + k] for j in range(n)])
            obs.step(k * DT, y)
            obs.push_input(k * DT, np.tile([[30.0, -12.0]], (n, 1)))
        old = copy.deepcopy(obs)
        p, v = obs.position_px.copy(), obs.velocity_px_s.copy()
        obs.transfer_robot(n - 1, tr.flat_state)
        p_b, v_b, _ = tr.flat_state(p[n - 1], v[n - 1])
        np.testing.assert_allclose(obs.position_px[n - 1], p_b, rtol=1e-12)
        np.testing.assert_allclose(obs.velocity_px_s[n - 1], v_b, rtol=1e-12)
        np.testing.assert_array_equal(obs.position_px[: n - 1], p[: n - 1])  # others untouched
        nothing = np.full((n, 2), np.nan)
        e_old, e_new = old.step(20 * DT, nothing), obs.step(20 * DT, nothing)
        q, w, _ = tr.flat_state(e_old.position_px[n - 1], e_old.velocity_px_s[n - 1])
        np.testing.assert_allclose(e_new.position_px[n - 1], q, atol=1e-3)
        np.testing.assert_allclose(e_new.velocity_px_s[n - 1], w, atol=2e-2)
    with pytest.raises(ConfigError, match="transfer_robot"):
        obs.transfer_robot(5, tr.flat_state)


def test_the_transfer_agrees_with_a_robot_seen_by_both_cameras_at_once() -> None:
    """Two observers, one per camera, on one robot in the overlap: A's state carried into B agrees
    with B's own state to the level of the measurement noise."""
    cams = _cameras()
    tr = _network(cams).transfer("a", "b")
    gains = ObserverGains.steady_state_kalman(DT, 10.0, 0.5)
    obs_a, obs_b = ImageObserver(gains), ImageObserver(gains)
    rng = np.random.default_rng(7)
    pose = np.array([1.3, -0.3, 0.2])
    dp, dv, speed_b = [], [], []
    for k in range(240):  # 8 s through the overlap (x 1.3 .. 2.5 m)
        t = k * DT
        ya = cams[0].ground_to_image.apply(pose[:2]) + rng.normal(0, 0.5, 2)
        yb = cams[1].ground_to_image.apply(pose[:2]) + rng.normal(0, 0.5, 2)
        ea, eb = obs_a.step(t, ya[None]), obs_b.step(t, yb[None])
        obs_a.push_input(t, np.zeros((1, 2)))
        obs_b.push_input(t, np.zeros((1, 2)))
        if k >= 60:  # converged
            p, v, _ = tr.flat_state(ea.position_px, ea.velocity_px_s)
            dp.append(np.linalg.norm(p - eb.position_px))
            dv.append(np.linalg.norm(v - eb.velocity_px_s))
            speed_b.append(np.linalg.norm(eb.velocity_px_s))
        pose = step_unicycle(pose, 0.15, 0.05, DT)
    assert np.sqrt(np.mean(np.square(dp))) < 0.5  # px: within the measurement noise
    assert np.median(speed_b) > 40.0  # px/s: it moved
    assert np.sqrt(np.mean(np.square(dv))) < 0.1 * np.median(speed_b)


def test_measurements_prefer_the_current_camera_and_transfer_the_others() -> None:
    cams = _cameras()
    net = _network(cams)
    path = QuadraticPath.from_waypoints(cams[0].ground_to_image.apply([[1.8, 0.0], [2.5, 0.1]]))
    loop = Loop(
        [RobotSpec("r", task=PathTask(path, 30.0)), RobotSpec("q")],
        net.views[0].model,
        dt_s=DT,
        views=ViewsSpec(net, HandoffRule(), {"r": "a", "q": "b"}),
    )
    floor = np.array([1.9, 0.0])  # deep enough in b that q stays there
    pa, pb = cams[0].ground_to_image.apply(floor), cams[1].ground_to_image.apply(floor)
    ra = cams[0].ground_to_image.apply(np.array([1.0, 0.0]))  # deep in a
    out = loop.step(
        0.0,
        [
            Measurement(0.0, "r", pb + 5.0, camera="b"),  # not r's camera: ignored, a saw it
            Measurement(0.0, "r", ra, camera="a"),
            Measurement(0.0, "q", pa, camera="a"),  # q is in b: moved there
            Measurement(0.0, "q", pa, camera="nope"),  # an unknown camera: ignored
        ],
    )
    np.testing.assert_allclose(out.measured_px[0], ra)
    np.testing.assert_allclose(out.measured_px[1], pb, atol=1e-9)
    assert out.cameras == ("a", "b")
    bad = loop.step(DT, [Measurement(DT, "q", [math.nan, 1.0], camera="a")])
    assert any(e.kind == "nonfinite_measurement" and e.robot == "q" for e in bad.events)


def test_a_robot_no_camera_sees_is_stopped_after_lost_after_s() -> None:
    cams = _cameras()
    net = _network(cams)
    path = QuadraticPath.from_waypoints(cams[0].ground_to_image.apply([[0.0, 0.0], [1.5, 0.1]]))
    loop = Loop(
        [RobotSpec("r", task=PathTask(path, 30.0))],
        net.views[0].model,
        dt_s=DT,
        supervisor=SupervisorConfig(lost_after_s=0.2),
        views=ViewsSpec(net),
    )
    rng = np.random.default_rng(0)
    pose = np.array([0.0, 0.0, 0.0])
    for k in range(60):
        out = loop.step(k * DT, _measure(cams, net, k * DT, "r", pose, rng))
        pose = step_unicycle(pose, out.command.speed_mps[0], out.command.turn_radps[0], DT)
    assert out.command.speed_mps[0] > 0.0
    kinds = []
    for k in range(60, 60 + 8):  # 0.27 s unseen
        out = loop.step(k * DT, [])
        kinds += [e.kind for e in out.events]
    assert out.command.speed_mps[0] == 0.0 and out.halted[0]
    assert "lost" in kinds


def test_a_network_loop_refuses_what_it_does_not_support() -> None:
    net = _network(_cameras())
    path = QuadraticPath.from_waypoints([[100.0, 300.0], [600.0, 320.0]])
    spec = ControllerSpec(kind="pure_pursuit")
    with pytest.raises(ConfigError, match="flatness"):
        Loop(
            [RobotSpec("r", controller=spec, task=PathTask(path, 30.0))],
            net.views[0].model,
            dt_s=DT,
            views=ViewsSpec(net),
        )
    with pytest.raises(ConfigError, match="unknown robot"):
        Loop([RobotSpec("r")], net.views[0].model, dt_s=DT, views=ViewsSpec(net, home={"x": "a"}))
    with pytest.raises(ConfigError, match="names camera"):
        Loop([RobotSpec("r")], net.views[0].model, dt_s=DT, views=ViewsSpec(net, home={"r": "z"}))


def test_a_network_of_one_camera_is_the_one_camera_loop() -> None:
    """The hooks change nothing when there is nothing to transfer: one camera as a network gives
    the commands of the plain (array-form) loop, to round-off."""
    cam = _cameras()[0]
    model = ImageModel.from_ground_to_image(cam.ground_to_image, cam.principal)
    net = CameraNetwork((CameraView("a", 1280, 720, model),), {})
    path = QuadraticPath.from_waypoints([[200.0, 300.0], [600.0, 420.0], [1000.0, 300.0]])
    robots = [RobotSpec("r", task=PathTask(path, 40.0)), RobotSpec("q", task=PathTask(path, 30.0))]
    plain = Loop(robots, model, dt_s=DT, batched=True, observer=ObserverSpec(kind="kalman"))
    viewed = Loop(robots, model, dt_s=DT, views=ViewsSpec(net))
    rng = np.random.default_rng(2)
    pose = np.array([cam.ground_to_image.inverse.apply(np.array([210.0, 310.0]))] * 2)
    pose = np.concatenate([pose, np.zeros((2, 1))], axis=1)
    pose[1, :2] += 0.3
    for k in range(300):
        t = k * DT
        y = cam.ground_to_image.apply(pose[:, :2]) + rng.normal(0, 0.5, (2, 2))
        ms = [Measurement(t, n, y[i]) for i, n in enumerate(("r", "q"))]
        a, b = plain.step(t, ms), viewed.step(t, ms)
        np.testing.assert_allclose(b.values, a.values, rtol=1e-12, atol=1e-9, equal_nan=True)
        pose = step_unicycle(pose, a.command.speed_mps, a.command.turn_radps, DT)
    assert b.cameras == ("a", "a") and a.cameras is None
