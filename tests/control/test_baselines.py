"""The baselines (pure pursuit, Stanley, rear-wheel feedback, LQR): steering direction, speed profile,
limits, probe, arguments, and closed-loop convergence and curvature feedforward.

The steering sign is checked physically: the commanded (speed, turn) is integrated with the true
unicycle on the ground and projected through the true camera, and the robot's *image* heading must
rotate towards the path. That covers the handedness of the camera (``sign(det Q)``, negative for a
downward camera with v pointing down) without restating the controller's own convention.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
import pytest
from numpy.typing import NDArray

from pixelpath.control import (
    LqrController,
    ProbeConfig,
    PurePursuitController,
    RearWheelController,
    RobotLimits,
    StanleyController,
)
from pixelpath.control.baselines import _ImageSteering
from pixelpath.errors import ConfigError
from pixelpath.geometry import Homography, ImageModel, PinholeCamera
from pixelpath.path.follow import PathFollower
from pixelpath.path.quadratic import QuadraticPath
from pixelpath.records import FlatState
from pixelpath.sim.dynamics import step_unicycle

FloatArray = NDArray[np.float64]
W, H = 1280, 720
CENTER = ((W - 1) / 2.0, (H - 1) / 2.0)
DT = 1.0 / 30.0
KINDS: dict[str, type[_ImageSteering]] = {
    "pure_pursuit": PurePursuitController,
    "stanley": StanleyController,
    "rear_wheel": RearWheelController,
    "lqr": LqrController,
}
FEEDFORWARD = ["stanley", "rear_wheel", "lqr"]
CAMERAS = {
    # straight down, v down: ground x -> +u, ground y -> -v (handedness -1)
    "down": PinholeCamera(
        W, H, 1000.0, 3.0, tilt_deg=0.0, yaw_deg=0.0, roll_deg=0.0
    ).ground_to_image,
    "tilted": PinholeCamera(
        W, H, 1000.0, 3.0, tilt_deg=25.0, yaw_deg=40.0, roll_deg=3.0
    ).ground_to_image,
    # a mirrored view (ground y -> +v): handedness +1
    "mirrored": Homography(np.array([[330.0, 0.0, 640.0], [0.0, 330.0, 360.0], [0.0, 0.0, 1.0]])),
}


def _model(g: Homography) -> ImageModel:
    return ImageModel.from_ground_to_image(g, CENTER)


def _controller(kind: str, g: Homography, path: QuadraticPath, **kwargs: Any) -> _ImageSteering:
    limits = kwargs.pop("limits", RobotLimits())
    probe = kwargs.pop("probe", ProbeConfig(duration_s=0.0))
    n = kwargs.pop("n_robots", 1)
    ctl: _ImageSteering = KINDS[kind](
        _model(g), limits, DT, path, n_robots=n, probe=probe, **kwargs
    )
    return ctl


def _straight(angle_deg: float, length: float = 500.0) -> QuadraticPath:
    t = np.array([math.cos(math.radians(angle_deg)), math.sin(math.radians(angle_deg))])
    mid = np.array(CENTER)
    return QuadraticPath.from_waypoints([mid - 0.5 * length * t, mid + 0.5 * length * t])


def _ground_state(
    g: Homography, c: FloatArray, psi_img: float, speed_mps: float
) -> tuple[FloatArray, FlatState]:
    """A ground pose at image point ``c`` moving with image heading ``psi_img``, and its flat state."""
    inv = g.inverse
    xy = inv.apply(c)
    d = inv.apply(c + 1e-4 * np.array([math.cos(psi_img), math.sin(psi_img)])) - xy
    heading = math.atan2(d[1], d[0])
    pose = np.array([xy[0], xy[1], heading])
    e = 1e-6
    ahead = g.apply(xy + e * speed_mps * np.array([math.cos(heading), math.sin(heading)]))
    behind = g.apply(xy - e * speed_mps * np.array([math.cos(heading), math.sin(heading)]))
    return pose, FlatState(c[None], ((ahead - behind) / (2.0 * e))[None])


def _image_heading(g: Homography, pose: FloatArray) -> float:
    xy, th = pose[:2], pose[2]
    d = g.apply(xy + 1e-5 * np.array([math.cos(th), math.sin(th)])) - g.apply(xy)
    return math.atan2(d[1], d[0])


def _wrap(a: float) -> float:
    return (a + math.pi) % (2.0 * math.pi) - math.pi


# ----------------------------------------------------------------------------- steering


@pytest.mark.parametrize("kind", list(KINDS))
@pytest.mark.parametrize("camera", list(CAMERAS))
@pytest.mark.parametrize("path_deg", [0.0, 90.0, 200.0])
@pytest.mark.parametrize(
    "side", [+1.0, -1.0], ids=["right-of-path-in-image", "left-of-path-in-image"]
)
def test_an_offset_robot_turns_towards_the_path(
    kind: str, camera: str, path_deg: float, side: float
) -> None:
    g = CAMERAS[camera]
    path = _straight(path_deg)
    tangent = path.unit_tangent(0.0)
    normal = np.array([-tangent[1], tangent[0]])  # +90° in (u, v): to the right on screen (v down)
    c = np.array(CENTER) - 100.0 * tangent + side * 12.0 * normal
    pose, est = _ground_state(g, c, math.radians(path_deg), 0.1)
    ctl = _controller(kind, g, path)
    ctl.speed_mps = np.array([0.1])
    follower = PathFollower(path, speed_px_s=30.0, dt_s=DT, window_forward_px=10.0)
    out = ctl.step(0.0, est, follower.at(0.0, est.position_px))
    speed, turn = float(out.command.speed_mps[0]), float(out.command.turn_radps[0])
    assert speed > 0.0 and abs(turn) > 1e-3
    # integrate the command: the image heading rotates towards the path (away from +normal if right)
    after = step_unicycle(pose, speed, turn, 0.1)
    dpsi = _wrap(_image_heading(g, after) - _image_heading(g, pose))
    assert -side * dpsi > 0.0
    # ... and the robot gets nearer to the path over a few frames of the same command
    offsets = [
        side * float((g.apply(step_unicycle(pose, speed, turn, t)[:2]) - path.point(0.0)) @ normal)
        for t in (0.0, 0.5, 1.0)
    ]
    assert offsets[2] < offsets[0]
    # for the downward camera (handedness -1) the turn rate is the image heading rate, negated
    if camera == "down":
        assert _model(g).handedness == -1
        assert np.sign(turn) == side  # right of the path on screen = right on the ground: turn left
    if camera == "mirrored":
        assert _model(g).handedness == +1
        assert np.sign(turn) == -side


@pytest.mark.parametrize("kind", list(KINDS))
@pytest.mark.parametrize("heading_error_deg", [30.0, -30.0])
def test_a_robot_on_the_path_heading_off_turns_back(kind: str, heading_error_deg: float) -> None:
    g = CAMERAS["tilted"]
    path = _straight(0.0)
    c = np.array(CENTER) + np.array([-100.0, 0.0])
    pose, est = _ground_state(g, c, math.radians(heading_error_deg), 0.1)
    ctl = _controller(kind, g, path)
    ctl.speed_mps = np.array([0.1])
    follower = PathFollower(path, speed_px_s=30.0, dt_s=DT, window_forward_px=10.0)
    out = ctl.step(0.0, est, follower.at(0.0, est.position_px))
    after = step_unicycle(pose, out.command.speed_mps[0], out.command.turn_radps[0], 0.1)
    dpsi = _wrap(_image_heading(g, after) - _image_heading(g, pose))
    assert np.sign(dpsi) == -np.sign(heading_error_deg)


def test_on_the_path_and_along_it_neither_turns() -> None:
    g = CAMERAS["down"]  # no perspective: the straight path is straight on the ground too
    path = _straight(30.0)
    c = path.point(150.0)
    _, est = _ground_state(g, c, math.radians(30.0), 0.1)
    follower = PathFollower(path, speed_px_s=30.0, dt_s=DT, window_forward_px=10.0)
    for kind in KINDS:
        ctl = _controller(kind, g, path)
        ctl.speed_mps = np.array([0.1])
        out = ctl.step(0.0, est, follower.at(0.0, est.position_px))
        assert abs(float(out.command.turn_radps[0])) < 1e-6


# ----------------------------------------------------------------------------- speed


@pytest.mark.parametrize("kind", list(KINDS))
def test_same_speed_profile_as_the_reference(kind: str) -> None:
    """The commanded ground speed is |Q(c) c_dot_d|, the speed that moves at the reference's image
    speed; from rest it is reached within the acceleration limit."""
    g = CAMERAS["tilted"]
    model = _model(g)
    path = QuadraticPath.from_waypoints([[200, 500], [500, 300], [800, 350], [1100, 200]])
    limits = RobotLimits(max_accel_mps2=0.5)
    ctl = _controller(kind, g, path, limits=limits)
    follower = PathFollower(path, speed_px_s=40.0, dt_s=DT, window_forward_px=10.0)
    s = np.array([0.0])
    speeds, targets = [], []
    for _ in range(40):
        c = path.point(s)
        _, est = _ground_state(g, c[0], math.atan2(*path.tangent(s[0])[::-1]), 0.1)
        frame = follower.at(0.0, c)
        target = float(
            np.linalg.norm(model.ground_velocity(frame.position_px, frame.velocity_px_s))
        )
        out = ctl.step(0.0, est, frame)
        speeds.append(float(out.command.speed_mps[0]))
        targets.append(target)
        s = s + 2.0
    speeds_a, targets_a = np.array(speeds), np.array(targets)
    ramp = np.minimum(limits.max_accel_mps2 * DT * np.arange(1, 41), np.inf)
    reached = np.flatnonzero(np.abs(speeds_a - targets_a) < 1e-12)
    assert reached.size and reached[0] < 20
    k = int(reached[0])
    # before: the acceleration-limited ramp from rest; after: exactly the reference's speed
    np.testing.assert_allclose(speeds_a[:k], ramp[:k], rtol=1e-12)
    np.testing.assert_allclose(speeds_a[k:], targets_a[k:], rtol=0, atol=1e-12)
    # ... which is 40 px/s along the path in the image, in ground units through the true camera
    c = path.point(np.arange(40) * 2.0)
    step = 1e-6 * 40.0 * path.unit_tangent(np.arange(40) * 2.0)
    ground = (g.inverse.apply(c + step) - g.inverse.apply(c - step)) / 2e-6
    np.testing.assert_allclose(targets_a, np.linalg.norm(ground, axis=-1), rtol=1e-6)


@pytest.mark.parametrize("kind", list(KINDS))
def test_the_stopping_ramp_slows_the_command(kind: str) -> None:
    g = CAMERAS["down"]
    model = _model(g)
    path = _straight(0.0, length=300.0)
    follower = PathFollower(
        path, speed_px_s=40.0, dt_s=DT, window_forward_px=10.0, decel_px_s2=20.0, end_speed_px_s=8.0
    )
    ctl = _controller(kind, g, path)
    speeds = []
    for s in np.linspace(265.0, 299.0, 12):  # the ramp starts 38.4 px before the goal
        c = path.point(np.array([s]))
        _, est = _ground_state(g, c[0], 0.0, 0.1)
        ctl.speed_mps = np.array(
            [
                float(
                    np.linalg.norm(
                        model.ground_velocity(c, follower.frame(np.array([s])).velocity_px_s)
                    )
                )
            ]
        )
        speeds.append(float(ctl.step(0.0, est, follower.at(0.0, c)).command.speed_mps[0]))
    assert np.all(np.diff(speeds) < 0)
    assert speeds[-1] == pytest.approx(
        float(np.sqrt(8.0**2 + 2 * 20.0 * 1.0) * model.speed_scale(path.point(299.0))), rel=1e-6
    )


# ----------------------------------------------------------------------------- limits


@pytest.mark.parametrize("kind", list(KINDS))
def test_limits_are_respected_for_random_states(kind: str) -> None:
    rng = np.random.default_rng(11)
    g = CAMERAS["tilted"]
    path = QuadraticPath.from_waypoints([[200, 600], [500, 200], [800, 500], [1100, 150]])
    limits = RobotLimits(
        max_speed_mps=0.3, max_turn_radps=0.7, max_accel_mps2=0.4, min_speed_mps=0.02
    )
    n = 300
    ctl = _controller(kind, g, path, limits=limits, n_robots=n)
    follower = PathFollower(path, speed_px_s=60.0, dt_s=DT, window_forward_px=10.0, n_robots=n)
    s = rng.uniform(0.0, path.s_max, n)
    saturated_any = False
    for _ in range(20):
        c = path.point(s) + rng.normal(0.0, 25.0, (n, 2))
        cd = rng.normal(0.0, 40.0, (n, 2))
        prev = rng.uniform(0.0, limits.max_speed_mps, n)
        ctl.speed_mps = prev.copy()
        out = ctl.step(0.0, FlatState(c, cd), follower.at(0.0, c))
        speed, turn = out.command.speed_mps, out.command.turn_radps
        assert speed.shape == turn.shape == (n,)
        assert np.all(np.isfinite(speed)) and np.all(np.isfinite(turn))
        assert np.all(speed >= 0.0)
        assert np.all(speed <= limits.max_speed_mps + 1e-12)
        assert np.all(np.abs(turn) <= limits.max_turn_radps + 1e-12)
        assert np.all(np.abs(speed - prev) <= limits.max_accel_mps2 * DT + 1e-12)
        np.testing.assert_array_equal(ctl.speed_mps, speed)  # the integrator holds the command
        assert out.flat_accel_px_s2.shape == (n, 2)
        saturated_any |= bool(out.saturated.any())
        s = np.minimum(s + 1.0, path.s_max)
    assert saturated_any  # the turn cap was really exercised


@pytest.mark.parametrize("kind", list(KINDS))
def test_untracked_robots_are_commanded_to_zero(kind: str) -> None:
    g = CAMERAS["tilted"]
    path = _straight(0.0)
    ctl = _controller(kind, g, path, n_robots=2)
    follower = PathFollower(path, speed_px_s=30.0, dt_s=DT, window_forward_px=10.0, n_robots=2)
    c = np.array([[500.0, 370.0], [600.0, 350.0]])
    est = FlatState(c, np.array([[20.0, 0.0], [20.0, 0.0]]))
    ctl.speed_mps = np.array([0.1, 0.1])
    out = ctl.step(0.0, est, follower.at(0.0, c), tracked=np.array([True, False]))
    assert out.command.speed_mps[1] == 0.0 and out.command.turn_radps[1] == 0.0
    np.testing.assert_array_equal(out.flat_accel_px_s2[1], 0.0)
    assert out.command.speed_mps[0] > 0.0


# ----------------------------------------------------------------------------- probe


@pytest.mark.parametrize("kind", list(KINDS))
def test_probe_drives_straight_then_steers(kind: str) -> None:
    g = CAMERAS["tilted"]
    path = _straight(0.0)
    dt = 0.125  # exact in binary: the probe lasts exactly duration / dt updates
    limits = RobotLimits(max_accel_mps2=0.2)
    ctl = KINDS[kind](_model(g), limits, dt, path, probe=ProbeConfig(speed_mps=0.1, duration_s=0.5))
    follower = PathFollower(path, speed_px_s=30.0, dt_s=dt, window_forward_px=10.0)
    # far off the path: the steering law would turn hard, the probe must not
    c = np.array([[500.0, 420.0]])
    est = FlatState(c, np.array([[0.0, 20.0]]))
    speeds, turns, probing = [], [], []
    for k in range(7):
        out = ctl.step(k * dt, est, follower.at(k * dt, c))
        speeds.append(float(out.command.speed_mps[0]))
        turns.append(float(out.command.turn_radps[0]))
        probing.append(bool(out.probing[0]))
        assert not (out.probing[0] and out.saturated[0])
    assert probing == [True] * 4 + [False] * 3
    np.testing.assert_allclose(speeds[:4], [0.025, 0.05, 0.075, 0.1], rtol=1e-12)
    assert turns[:4] == [0.0] * 4
    assert all(abs(t) > 0.05 for t in turns[4:])
    # stop() re-arms the probe
    ctl.stop()
    assert ctl.speed_mps[0] == 0.0
    assert bool(ctl.step(0.0, est, follower.at(0.0, c)).probing[0])


# ----------------------------------------------------------------------------- arguments


@pytest.mark.parametrize(
    ("kind", "kwargs", "field"),
    [
        ("pure_pursuit", {"lookahead_px": 0.0}, "controller.lookahead_px"),
        ("pure_pursuit", {"lookahead_px": -5.0}, "controller.lookahead_px"),
        ("pure_pursuit", {"lookahead_px": float("nan")}, "controller.lookahead_px"),
        ("stanley", {"cross_track_gain": 0.0}, "controller.cross_track_gain"),
        ("stanley", {"cross_track_gain": float("nan")}, "controller.cross_track_gain"),
        ("stanley", {"heading_gain_radps": -1.0}, "controller.heading_gain_radps"),
        ("stanley", {"softening_px_s": 0.0}, "controller.softening_px_s"),
        ("rear_wheel", {"heading_gain_per_px": 0.0}, "controller.rear_heading_gain_per_px"),
        (
            "rear_wheel",
            {"cross_track_gain_per_px2": float("inf")},
            "controller.rear_cross_gain_per_px2",
        ),
        ("lqr", {"cross_weight_per_px2": -1.0}, "controller.lqr_cross_weight_per_px2"),
        ("lqr", {"heading_weight": float("nan")}, "controller.lqr_heading_weight"),
    ],
)
def test_bad_parameters_are_config_errors(kind: str, kwargs: dict[str, float], field: str) -> None:
    with pytest.raises(ConfigError, match=field):
        _controller(kind, CAMERAS["tilted"], _straight(0.0), **kwargs)


@pytest.mark.parametrize("kind", list(KINDS))
def test_bad_period_and_probe_are_config_errors(kind: str) -> None:
    model, path = _model(CAMERAS["tilted"]), _straight(0.0)
    with pytest.raises(ConfigError, match="dt_s"):
        KINDS[kind](model, RobotLimits(), 0.0, path)
    with pytest.raises(ConfigError, match="probe_speed_mps"):
        KINDS[kind](model, RobotLimits(), DT, path, probe=ProbeConfig(speed_mps=0.0))
    with pytest.raises(ConfigError, match="probe_duration_s"):
        KINDS[kind](model, RobotLimits(), DT, path, probe=ProbeConfig(duration_s=-1.0))


# ----------------------------------------------------------------------------- closed loop


def _closed_loop(
    kind: str, g: Homography, path: QuadraticPath, start_px: FloatArray, psi0: float, t_s: float
) -> tuple[FloatArray, FloatArray]:
    """Drive the true unicycle with perfect flat state; (times, cross-track distance in px)."""
    ctl = _controller(kind, g, path)
    follower = PathFollower(path, speed_px_s=30.0, dt_s=DT, window_forward_px=10.0)
    pose, _ = _ground_state(g, start_px, psi0, 0.1)
    ctl.speed_mps = np.array([0.1])
    times, dist = [], []
    for k in range(int(t_s / DT)):
        c = g.apply(pose[:2])
        step = (
            1e-6
            * max(float(ctl.speed_mps[0]), 0.01)
            * np.array([math.cos(pose[2]), math.sin(pose[2])])
        )
        cd = (g.apply(pose[:2] + step) - g.apply(pose[:2] - step)) / 2e-6
        est = FlatState(c[None], cd[None])
        frame = follower.at(0.0, est.position_px)
        if bool(frame.done[0]):
            break
        out = ctl.step(k * DT, est, frame)
        pose = step_unicycle(
            pose, float(out.command.speed_mps[0]), float(out.command.turn_radps[0]), DT
        )
        times.append(k * DT)
        dist.append(float(np.abs(path.closest(g.apply(pose[:2])).distance_px)))
    return np.array(times), np.array(dist)


@pytest.mark.parametrize("kind", list(KINDS))
def test_straight_line_converges(kind: str) -> None:
    g = CAMERAS["tilted"]
    path = QuadraticPath.from_waypoints([[150.0, 360.0], [1130.0, 360.0]])
    t, d = _closed_loop(kind, g, path, np.array([200.0, 390.0]), 0.0, 25.0)
    assert d[0] > 20.0
    assert np.all(d[t > 15.0] < 0.05), d[t > 15.0].max()


@pytest.mark.parametrize("kind", FEEDFORWARD)
def test_circle_is_tracked_with_feedforward(kind: str) -> None:
    """On an arc (constant curvature) the feedforward holds the robot on the path: the residual error
    is far below what the feedback alone leaves (feedback needs an error to turn)."""
    g = CAMERAS["down"]
    ang = np.linspace(0.0, 1.6 * np.pi, 17)
    wps = np.stack([640.0 + 220.0 * np.cos(ang), 360.0 + 220.0 * np.sin(ang)], axis=-1)
    path = QuadraticPath.from_waypoints(wps)
    start = path.point(0.0)
    t, d = _closed_loop(kind, g, path, start, math.pi / 2, 30.0)
    with_ff = float(np.sqrt(np.mean(d[t > 8.0] ** 2)))

    class NoFeedforward(KINDS[kind]):  # type: ignore[misc, valid-type]
        def _errors(self, estimate: FlatState, reference: Any) -> Any:
            from dataclasses import replace

            err = super()._errors(estimate, reference)
            return replace(err, feedforward_radps=np.zeros_like(err.feedforward_radps))

    KINDS["_noff"] = NoFeedforward
    try:
        t2, d2 = _closed_loop("_noff", g, path, start, math.pi / 2, 30.0)
    finally:
        del KINDS["_noff"]
    without_ff = float(np.sqrt(np.mean(d2[t2 > 8.0] ** 2)))
    assert with_ff < 0.05, with_ff
    assert with_ff < 0.2 * without_ff, (with_ff, without_ff)


def test_lqr_gains_solve_the_riccati_equation() -> None:
    from scipy.linalg import solve_discrete_are

    from pixelpath.control.baselines import lqr_gains

    v, dt, qe, qt = 45.0, DT, 2e-3, 0.3
    k = lqr_gains([v], dt, qe, qt)[0]
    a = np.array([[1.0, v * dt], [0.0, 1.0]])
    b = np.array([[0.5 * v * dt * dt], [dt]])
    p = solve_discrete_are(a, b, np.diag([qe, qt]), np.eye(1))
    np.testing.assert_allclose(k, np.linalg.solve(1.0 + b.T @ p @ b, b.T @ p @ a)[0], rtol=1e-10)
    # the closed loop is stable
    assert np.all(np.abs(np.linalg.eigvals(a - b @ k[None, :])) < 1.0)
