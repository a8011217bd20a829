"""The image-space flatness controller: probe, tracking flags, batching, and the closed-loop law."""

from __future__ import annotations

import math

import numpy as np
import pytest

from pixelpath.control import FlatnessController, Gains, ProbeConfig, RobotLimits, flat_pd, saturate
from pixelpath.errors import ConfigError
from pixelpath.flatness import controls_to_flat_input, flat_input_to_controls
from pixelpath.geometry import ImageModel, PinholeCamera
from pixelpath.path.references import CircleReference
from pixelpath.records import FlatReference, FlatState

W, H = 1280, 720
CENTER = ((W - 1) / 2.0, (H - 1) / 2.0)
CAM = PinholeCamera(W, H, 1000.0, 3.0, tilt_deg=20.0, yaw_deg=10.0, roll_deg=2.0)
G = CAM.ground_to_image.matrix
H_INV = np.linalg.inv(G)
MODEL = ImageModel.from_ground_to_image(CAM.ground_to_image, CENTER)
GAINS = Gains.from_natural_frequency(1.5)
LIMITS = RobotLimits()


def _random_inputs(rng: np.random.Generator, n: int) -> tuple[FlatState, FlatReference]:
    c = rng.uniform([100, 100], [1180, 620], size=(n, 2))
    cd = rng.normal(0.0, 30.0, size=(n, 2))
    ref = FlatReference(
        c + rng.normal(0.0, 5.0, size=(n, 2)),
        cd + rng.normal(0.0, 5.0, size=(n, 2)),
        rng.normal(0.0, 10.0, size=(n, 2)),
    )
    return FlatState(c, cd), ref


def test_probe_drives_straight_at_the_probe_speed() -> None:
    dt = 0.125  # exact in binary, so the probe lasts exactly 4 updates
    limits = RobotLimits(
        max_speed_mps=0.5, max_turn_radps=2.0, max_accel_mps2=0.2, min_speed_mps=0.02
    )
    ctl = FlatnessController(
        MODEL, GAINS, limits, dt, probe=ProbeConfig(speed_mps=0.1, duration_s=0.5)
    )
    est = FlatState(np.array([[400.0, 300.0]]), np.array([[0.0, -20.0]]))
    # a reference far to the side: the law would turn hard, the probe must not
    ref = FlatReference(np.array([[900.0, 100.0]]), np.array([[30.0, 0.0]]), np.zeros((1, 2)))
    speeds, turns, probing = [], [], []
    for k in range(6):
        out = ctl.step(k * dt, est, ref)
        speeds.append(float(out.command.speed_mps[0]))
        turns.append(float(out.command.turn_radps[0]))
        probing.append(bool(out.probing[0]))
        assert not out.saturated[0] or not out.probing[0]
    assert probing == [True, True, True, True, False, False]
    np.testing.assert_allclose(
        speeds[:4], [0.025, 0.05, 0.075, 0.1], rtol=1e-12
    )  # accel-limited ramp
    assert turns[:4] == [0.0] * 4
    assert turns[4] != 0.0  # after the probe the law takes over


def test_probe_speed_is_capped_by_the_speed_limit() -> None:
    limits = RobotLimits(max_speed_mps=0.05, max_accel_mps2=10.0, min_speed_mps=0.01)
    ctl = FlatnessController(
        MODEL, GAINS, limits, 0.1, probe=ProbeConfig(speed_mps=0.3, duration_s=1.0)
    )
    est = FlatState(np.array([[400.0, 300.0]]), np.zeros((1, 2)))
    ref = FlatReference(est.position_px, np.zeros((1, 2)), np.zeros((1, 2)))
    for k in range(3):
        out = ctl.step(k * 0.1, est, ref)
        assert float(out.command.speed_mps[0]) == pytest.approx(0.05)


def test_untracked_robots_get_zero_and_start_their_probe_when_seen() -> None:
    rng = np.random.default_rng(4)
    est, ref = _random_inputs(rng, 3)
    ctl = FlatnessController(
        MODEL, GAINS, LIMITS, 1 / 30, n_robots=3, probe=ProbeConfig(duration_s=0.1)
    )
    tracked = np.array([True, False, True])
    for k in range(5):
        out = ctl.step(k / 30, est, ref, tracked=tracked)
        assert out.command.speed_mps[1] == 0.0 and out.command.turn_radps[1] == 0.0
        np.testing.assert_array_equal(out.flat_accel_px_s2[1], 0.0)
        assert not out.probing[1] and not out.saturated[1]
        assert np.all(out.command.speed_mps[[0, 2]] > 0)
    assert math.isnan(ctl.probe_left_s[1])
    out = ctl.step(5 / 30, est, ref, tracked=np.array([True, True, True]))
    assert out.probing[1] and out.command.speed_mps[1] > 0 and out.command.turn_radps[1] == 0.0
    assert not out.probing[0]
    # stop() zeroes the speed and re-arms the probe
    ctl.stop([0])
    assert ctl.speed_mps[0] == 0.0 and math.isnan(ctl.probe_left_s[0])
    out = ctl.step(6 / 30, est, ref)
    assert out.probing[0]


def test_five_robots_batched_equal_five_single_controllers() -> None:
    """The array kernel (n > 1) and the float kernel (n = 1) give the same commands."""
    rng = np.random.default_rng(9)
    n, dt = 5, 1 / 30
    probe = ProbeConfig(speed_mps=0.1, duration_s=0.1)
    batched = FlatnessController(MODEL, GAINS, LIMITS, dt, n_robots=n, probe=probe)
    singles = [FlatnessController(MODEL, GAINS, LIMITS, dt, probe=probe) for _ in range(n)]
    for k in range(12):
        est, ref = _random_inputs(rng, n)
        tracked = rng.random(n) < 0.8
        out = batched.step(k * dt, est, ref, tracked=tracked)
        for i, ctl in enumerate(singles):
            one = ctl.step(
                k * dt,
                FlatState(est.position_px[i : i + 1], est.velocity_px_s[i : i + 1]),
                FlatReference(
                    ref.position_px[i : i + 1],
                    ref.velocity_px_s[i : i + 1],
                    ref.accel_px_s2[i : i + 1],
                ),
                tracked=tracked[i : i + 1],
            )
            np.testing.assert_allclose(
                one.command.speed_mps[0], out.command.speed_mps[i], rtol=1e-12, atol=1e-15
            )
            np.testing.assert_allclose(
                one.command.turn_radps[0], out.command.turn_radps[i], rtol=1e-12, atol=1e-15
            )
            np.testing.assert_allclose(
                one.flat_accel_px_s2[0], out.flat_accel_px_s2[i], rtol=1e-10, atol=1e-10
            )
            assert one.saturated[0] == out.saturated[i] and one.probing[0] == out.probing[i]


@pytest.mark.parametrize("saturation", ["project", "curvature"])
@pytest.mark.parametrize(
    ("n", "dt", "probe_s"),
    [(1, 1 / 30, 2 / 30), (4, 1 / 30, 2 / 30), (1, 0.005, 0.0), (4, 0.005, 0.0)],
)
def test_controller_equals_the_composition_of_the_published_maps(
    n: int, dt: float, probe_s: float, saturation: str
) -> None:
    """flat_pd -> flat_input_to_controls -> probe -> saturate -> controls_to_flat_input.

    With no probe and a short period the speed starts below the floor (0.02 m/s > 1 m/s² * 5 ms).
    ``project`` (docs/math.md §12): the speed as :func:`saturate` gives it without a turn, the turn
    rate clipped on its own.
    """
    rng = np.random.default_rng(21 + n)
    probe = ProbeConfig(speed_mps=0.1, duration_s=probe_s)
    ctl = FlatnessController(
        MODEL, GAINS, LIMITS, dt, n_robots=n, probe=probe, saturation=saturation
    )
    any_sat = False
    for k in range(10):
        est, ref = _random_inputs(rng, n)
        tracked = np.ones(n, dtype=bool) if n == 1 else rng.random(n) < 0.8
        prev = ctl.speed_mps.copy()
        out = ctl.step(k * dt, est, ref, tracked=tracked)
        probing = out.probing
        vflat = flat_pd(GAINS, est, ref)
        accel, turn = flat_input_to_controls(
            MODEL,
            est.position_px,
            est.velocity_px_s,
            prev,
            vflat,
            min_speed_mps=LIMITS.min_speed_mps,
        )
        accel = np.where(probing, (min(probe.speed_mps, LIMITS.max_speed_mps) - prev) / dt, accel)
        turn = np.where(probing, 0.0, turn)
        floor = np.where(probing, 0.0, LIMITS.min_speed_mps)
        if saturation == "curvature":
            speed, turn, sat = saturate(LIMITS, prev, accel, turn, dt, min_speed_mps=floor)
        else:
            speed, _, sat = saturate(LIMITS, prev, accel, 0.0 * turn, dt, min_speed_mps=floor)
            wmax = LIMITS.max_turn_radps
            sat = sat | (np.abs(turn) > wmax)
            turn = np.clip(turn, -wmax, wmax)
        speed = np.where(tracked, speed, 0.0)
        turn = np.where(tracked, turn, 0.0)
        flat = controls_to_flat_input(
            MODEL,
            est.position_px,
            est.velocity_px_s,
            np.maximum(speed, LIMITS.min_speed_mps),
            (speed - prev) / dt,
            turn,
        )
        flat = np.where(tracked[:, None], flat, 0.0)
        np.testing.assert_allclose(out.command.speed_mps, speed, rtol=1e-12, atol=1e-15)
        np.testing.assert_allclose(out.command.turn_radps, turn, rtol=1e-10, atol=1e-12)
        np.testing.assert_allclose(out.flat_accel_px_s2, flat, rtol=1e-9, atol=1e-9)
        np.testing.assert_array_equal(out.saturated, sat & tracked & ~probing)
        # the acceleration limit holds for every tracked robot, also from rest
        dv = np.abs(out.command.speed_mps - prev)[tracked]
        assert np.all(dv <= LIMITS.max_accel_mps2 * dt * (1 + 1e-12))
        any_sat |= bool(out.saturated.any())
    assert any_sat  # the random draws exercise the limits


def test_invalid_controller_arguments() -> None:
    with pytest.raises(ConfigError):
        FlatnessController(MODEL, GAINS, LIMITS, 0.0)
    with pytest.raises(ConfigError, match="probe_speed_mps"):
        ProbeConfig(speed_mps=0.0)
    with pytest.raises(ConfigError, match="probe_duration_s"):
        ProbeConfig(duration_s=-1.0)


# ----------------------------------------------------------------------------- closed loop
def _image_state(x: float, y: float, phi: float, nu: float) -> tuple[np.ndarray, np.ndarray]:
    """Exact image position and velocity of the unicycle (J = M G12 / (G3 . w), from G alone)."""
    q = G @ (x, y, 1.0)
    c = q[:2] / q[2]
    jac = (G[:2, :2] - np.outer(c, G[2, :2])) / q[2]
    return c, jac @ (nu * math.cos(phi), nu * math.sin(phi))


def _closed_loop_deviation(
    dt: float, duration: float, e0: np.ndarray, wn: float = 1.5
) -> tuple[float, float]:
    """Run the controller on exact state; max |e(t) - e_analytic(t)| and max |e(t)| (px)."""
    ref = CircleReference((640.0, 360.0), 25.0, radius_px=100.0)
    r0 = ref.at(0.0)
    c0 = r0.position_px + e0
    w = H_INV @ (*c0, 1.0)
    x, y = w[:2] / w[2]
    # start with the reference's ground velocity (heading and speed) at its start point
    wr = H_INV @ (*r0.position_px, 1.0)
    q_mat = (H_INV[:2, :2] - np.outer(wr[:2] / wr[2], H_INV[2, :2])) / wr[2]
    wd = q_mat @ r0.velocity_px_s
    phi, nu = math.atan2(wd[1], wd[0]), math.hypot(wd[0], wd[1])
    ctl = FlatnessController(
        MODEL, Gains.from_natural_frequency(wn), LIMITS, dt, probe=ProbeConfig(duration_s=0.0)
    )
    ctl.speed_mps[:] = nu
    steps = round(duration / dt)
    err = np.empty((steps, 2))
    edot0 = np.zeros(2)
    for k in range(steps):
        t = k * dt
        c, cd = _image_state(x, y, phi, float(ctl.speed_mps[0]))
        r = ref.at(t)
        if k == 0:
            edot0 = cd - r.velocity_px_s
        err[k] = c - r.position_px
        out = ctl.step(t, FlatState(c, cd), r)
        assert not out.saturated[0] and not out.probing[0]
        v, om = float(out.command.speed_mps[0]), float(out.command.turn_radps[0])
        half = 0.5 * om * dt  # exact unicycle step
        chord = v * dt * (math.sin(half) / half if half != 0.0 else 1.0)
        x, y, phi = (
            x + chord * math.cos(phi + half),
            y + chord * math.sin(phi + half),
            phi + om * dt,
        )
    t = (np.arange(steps) * dt)[:, None]
    analytic = (e0 + (edot0 + wn * e0) * t) * np.exp(-wn * t)
    return float(np.abs(err - analytic).max()), float(np.abs(err).max())


def test_exact_model_gives_the_linear_error_dynamics() -> None:
    """e'' + k1 e' + k0 e = 0 per axis: e(t) = (e0 + (e0' + wn e0) t) exp(-wn t) (docs/math.md §4).

    The deviation is first order in the zero-order-hold step (measured 0.014, 0.007 px for 4 and
    2 ms with a 10 px initial error, over 6 s).
    """
    e0 = np.array([6.0, -8.0])
    dev4, emax = _closed_loop_deviation(0.004, 6.0, e0)
    dev2, _ = _closed_loop_deviation(0.002, 6.0, e0)
    assert emax > 7.9  # the error really was there and decayed along the analytic curve
    assert dev2 < 0.02 and dev4 < 0.04
    assert 0.4 < dev2 / dev4 < 0.6  # first order in dt: the linearisation itself is exact


# --- the projection (docs/math.md §12) -------------------------------------------------------------


def test_projection_gives_the_closest_admissible_ground_acceleration() -> None:
    """Over random states the applied (nu_dot, omega) minimises the ground-frame distance
    ``(nu_dot - nu_dot*)^2 + nu_f^2 (omega - omega*)^2`` over the admissible box (brute force)."""
    rng = np.random.default_rng(12)
    dt = 1 / 30
    ctl = FlatnessController(
        MODEL, Gains.from_natural_frequency(8.0), LIMITS, dt, saturation="project"
    )
    lim = LIMITS
    hits = 0
    for _ in range(200):
        est, ref = _random_inputs(rng, 1)
        ref = FlatReference(
            ref.position_px + rng.normal(0.0, 20.0, (1, 2)), ref.velocity_px_s, ref.accel_px_s2
        )
        prev = float(rng.uniform(0.03, 0.5))
        ctl.speed_mps[:] = prev
        ctl.probe_left_s[:] = 0.0  # past the probe
        out = ctl.step(0.0, est, ref)
        vflat = flat_pd(ctl.gains, est, ref)
        a_star, w_star = flat_input_to_controls(
            MODEL, est.position_px, est.velocity_px_s, prev, vflat, min_speed_mps=lim.min_speed_mps
        )
        nu_f = max(prev, lim.min_speed_mps)
        a_lo = max(-lim.max_accel_mps2, (lim.min_speed_mps - prev) / dt)
        a_hi = min(lim.max_accel_mps2, (lim.max_speed_mps - prev) / dt)
        grid_a = np.linspace(a_lo, a_hi, 401)
        grid_w = np.linspace(-lim.max_turn_radps, lim.max_turn_radps, 401)
        dist = (grid_a[:, None] - a_star[0]) ** 2 + nu_f**2 * (grid_w[None, :] - w_star[0]) ** 2
        a_app = (float(out.command.speed_mps[0]) - prev) / dt
        w_app = float(out.command.turn_radps[0])
        got = (a_app - a_star[0]) ** 2 + nu_f**2 * (w_app - w_star[0]) ** 2
        assert got <= dist.min() * (1 + 1e-9) + 1e-12
        hits += bool(abs(w_star[0]) > lim.max_turn_radps)
    assert hits > 20  # the turn limit really acted in many of the cases


def _lab_scenario(speed: float | str, noise_px: float, **controller: object) -> dict[str, object]:
    """benchmarks/bench_tracking.py's setting: the u-turn, 40 px off the path at the start."""
    waypoints = [[200, 200], [900, 200], [1050, 360], [900, 520], [200, 520]]
    cam = {"focal_px": 1000, "height_m": 3.0, "tilt_deg": 25, "yaw_deg": 10, "roll_deg": 2}
    camera = PinholeCamera(1280, 720, **cam)  # type: ignore[arg-type]
    g_inv = camera.ground_to_image.inverse
    d = g_inv.apply(np.array(waypoints[1], float)) - g_inv.apply(np.array(waypoints[0], float))
    return {
        "camera": cam,
        "robot": {"start_px": [200.0, 240.0], "heading_deg": math.degrees(math.atan2(d[1], d[0]))},
        "reference": {"kind": "waypoints", "waypoints_px": waypoints, "speed_px_s": speed},
        "controller": {"kind": "flatness", "saturation": "project", **controller},
        "sensing": {"noise_px": noise_px, "rate_hz": 30},
        "observer": {"kind": "ekf"},
        "run": {"duration_s": 150, "seed": 7},
    }


def _tracking_rms(data: dict[str, object]) -> tuple[str, float, float]:
    from pixelpath.scenario import parse_scenario
    from pixelpath.sim.world import simulate

    res = simulate(parse_scenario(data, source="test"))
    tr = res.trace
    err = tr["error_px"][tr["progress_px"] >= 400.0]
    return res.status, float(np.sqrt(np.mean(err**2))), float(err.max())


def test_at_the_speed_limit_the_projection_arrives_on_the_path() -> None:
    """speed_px_s = "max", noise-free: the earlier law (``saturation="curvature"``) slows down
    for an over-limit turn and here ends at the speed floor turning at the limit (measured: a
    timeout, 0.88 px RMS); the projection arrives (measured 0.016 px RMS, max 0.058 px; issue
    10's bias line at the speed limit is 0.02 px)."""
    status, rms, worst = _tracking_rms(_lab_scenario("max", 0.0, natural_freq_radps=8.0))
    assert status == "arrived"
    assert rms <= 0.02 and worst <= 0.1, (rms, worst)


def test_closed_loop_accuracy_at_30_px_s_with_the_ekf() -> None:
    """30 px/s: noise-free bias well under issue 10's 0.005 px; at 0.5 px noise with an
    overdamped tuning (measured 0.073 px on this path) under 0.085 px."""
    status, rms, _ = _tracking_rms(_lab_scenario(30.0, 0.0, natural_freq_radps=6.0))
    assert status == "arrived" and rms <= 0.005, rms
    status, rms, _ = _tracking_rms(_lab_scenario(30.0, 0.5, natural_freq_radps=1.5, damping=1.5))
    assert status == "arrived" and rms <= 0.085, rms


# --- the sampled design (docs/math.md §12) ---------------------------------------------------------


@pytest.mark.parametrize(("wn", "zeta"), [(6.0, 1.0), (2.0, 1.5), (21.0, 0.7), (30.0, 1.0)])
@pytest.mark.parametrize("lead_periods", [0.0, 0.5, 1.0])
def test_sampled_gains_place_the_poles_of_the_held_loop(
    wn: float, zeta: float, lead_periods: float
) -> None:
    """The double integrator under a held input, the law evaluated at the state predicted
    ``lead`` ahead under the previous input (as the EKF's ``ahead``), carrying ``c w_old``: the
    closed loop's eigenvalues are ``exp(s T)`` of the continuous poles, and 0."""
    from pixelpath.control.flatness import sampled_gains

    t = 1 / 30
    lead = lead_periods * t
    k0, k1, c = sampled_gains(Gains.from_natural_frequency(wn, zeta), t, lead)

    def a(tau: float) -> np.ndarray:
        return np.array([[1.0, tau], [0.0, 1.0]])

    def b(tau: float) -> np.ndarray:
        return np.array([tau * tau / 2.0, tau])

    # state (e, e_dot, w_old); w = -[k0 k1] (A(l) x + B(l) w_old) + c w_old
    gain = np.array([k0, k1])
    w_row = np.concatenate([-gain @ a(lead), [-gain @ b(lead) + c]])
    closed = np.zeros((3, 3))
    closed[:2, :2] = a(t)
    closed[:2, :] += np.outer(b(t), w_row)
    closed[2, :] = w_row
    got = np.sort_complex(np.linalg.eigvals(closed))
    s = np.roots([1.0, 2.0 * zeta * wn, wn * wn]).astype(complex)
    want = np.sort_complex(np.concatenate([np.exp(s * t), [0.0]]))
    np.testing.assert_allclose(got, want, atol=1e-7)


def test_sampled_design_closed_loop_accuracy() -> None:
    """Noise-free, the EKF (lead half a period), the sampled design: issue 10's bias lines
    (0.005 px at 30 px/s; at the speed limit within 0.03 px here, measured 0.017 px)."""
    status, rms, _ = _tracking_rms(
        _lab_scenario(30.0, 0.0, natural_freq_radps=6.0, design="sampled")
    )
    assert status == "arrived" and rms <= 0.005, rms
    status, rms, worst = _tracking_rms(
        _lab_scenario("max", 0.0, natural_freq_radps=8.0, design="sampled")
    )
    assert status == "arrived" and rms <= 0.03 and worst <= 0.1, (rms, worst)
