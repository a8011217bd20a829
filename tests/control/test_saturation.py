"""Gains and actuator limits: the speed integrator and the curvature-keeping saturation."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from pixelpath.control import Gains, RobotLimits, saturate
from pixelpath.errors import ConfigError


@pytest.mark.parametrize(("wn", "zeta"), [(1.5, 1.0), (0.3, 0.7), (4.0, 2.0)])
def test_gains_from_natural_frequency(wn: float, zeta: float) -> None:
    g = Gains.from_natural_frequency(wn, zeta)
    assert g.k0 == pytest.approx(wn**2)
    assert g.k1 == pytest.approx(2 * zeta * wn)
    # the characteristic polynomial s^2 + k1 s + k0 has the requested roots
    roots = np.roots([1.0, g.k1, g.k0])
    assert np.prod(roots).real == pytest.approx(wn**2)
    assert -np.sum(roots).real == pytest.approx(2 * zeta * wn)
    if zeta < 1.0:
        np.testing.assert_allclose(np.abs(roots), wn, rtol=1e-9)
    if zeta == 1.0:
        np.testing.assert_allclose(roots, [-wn, -wn], atol=1e-6)


@pytest.mark.parametrize(
    ("call", "field"),
    [
        (lambda: Gains.from_natural_frequency(0.0), "natural_freq_radps"),
        (lambda: Gains.from_natural_frequency(float("nan")), "natural_freq_radps"),
        (lambda: Gains.from_natural_frequency(1.0, -1.0), "damping"),
        (lambda: Gains(0.0, 1.0), "gains"),
        (lambda: RobotLimits(max_speed_mps=0.0), "max_speed_mps"),
        (lambda: RobotLimits(max_turn_radps=-1.0), "max_turn_radps"),
        (lambda: RobotLimits(max_accel_mps2=float("nan")), "max_accel_mps2"),
        (lambda: RobotLimits(max_speed_mps=0.5, min_speed_mps=0.5), "min_speed_mps"),
        (lambda: RobotLimits(min_speed_mps=0.0), "min_speed_mps"),
    ],
)
def test_invalid_gains_and_limits(call: object, field: str) -> None:
    with pytest.raises(ConfigError, match=field):
        call()  # type: ignore[operator]


limits_st = st.builds(
    RobotLimits,
    max_speed_mps=st.floats(0.1, 2.0),
    max_turn_radps=st.floats(0.2, 5.0),
    max_accel_mps2=st.floats(0.05, 3.0),
    min_speed_mps=st.floats(0.001, 0.05),
)


@settings(max_examples=300, deadline=None)
@given(
    limits_st,
    st.floats(0.0, 1.0),  # previous speed, as a fraction of the maximum
    st.floats(-50.0, 50.0),
    st.floats(-50.0, 50.0),
    st.floats(1e-3, 0.1),
)
def test_saturate_never_exceeds_the_limits(
    lim: RobotLimits, frac: float, accel: float, turn: float, dt: float
) -> None:
    prev = frac * lim.max_speed_mps  # may be below the floor (e.g. at rest)
    speed, w, _ = saturate(lim, prev, accel, turn, dt)
    speed, w = float(speed), float(w)
    tol = 1e-12
    assert speed <= lim.max_speed_mps + tol
    assert speed >= min(lim.min_speed_mps, prev + lim.max_accel_mps2 * dt) - tol
    assert speed > 0.0
    assert abs(w) <= lim.max_turn_radps + tol
    assert abs(speed - prev) <= lim.max_accel_mps2 * dt * (1 + 1e-12) + tol
    # the turn never changes sign
    assert w * turn >= 0.0


@settings(max_examples=200, deadline=None)
@given(
    limits_st,
    st.floats(0.0, 1.0),
    st.floats(-3.0, 3.0),
    st.floats(-50.0, 50.0),
    st.floats(1e-3, 0.1),
)
def test_saturate_keeps_the_curvature_when_deceleration_allows(
    lim: RobotLimits, frac: float, accel: float, turn: float, dt: float
) -> None:
    prev = max(frac * lim.max_speed_mps, lim.min_speed_mps)
    da = lim.max_accel_mps2 * dt
    speed_free = float(
        np.clip(prev + np.clip(accel * dt, -da, da), lim.min_speed_mps, lim.max_speed_mps)
    )
    kappa = turn / speed_free  # the curvature the unsaturated command would drive
    speed, w, sat = saturate(lim, prev, accel, turn, dt)
    speed, w = float(speed), float(w)
    if abs(turn) <= lim.max_turn_radps:
        assert w == pytest.approx(turn, rel=1e-15) and speed == pytest.approx(speed_free, abs=1e-15)
        return
    assert bool(sat)
    needed = lim.max_turn_radps / abs(kappa)  # the speed at which the turn limit is just met
    if needed >= max(prev - da, lim.min_speed_mps):
        assert abs(w) == pytest.approx(lim.max_turn_radps, rel=1e-12)
        assert w / speed == pytest.approx(kappa, rel=1e-9)
    else:
        # cannot slow down enough: as slow as allowed, at the turn limit (curvature reduced)
        assert speed == pytest.approx(max(prev - da, lim.min_speed_mps), rel=1e-12)
        assert abs(w) == pytest.approx(lim.max_turn_radps, rel=1e-12)
        assert abs(w / speed) < abs(kappa)


def test_saturate_concrete_cases() -> None:
    lim = RobotLimits(max_speed_mps=0.5, max_turn_radps=2.0, max_accel_mps2=1.0, min_speed_mps=0.02)
    dt = 0.1
    # nothing active
    s, w, sat = saturate(lim, 0.3, 0.5, 1.0, dt)
    assert (float(s), float(w), bool(sat)) == (pytest.approx(0.35), 1.0, False)
    # acceleration limit
    s, w, sat = saturate(lim, 0.3, 10.0, 0.0, dt)
    assert float(s) == pytest.approx(0.4) and bool(sat)
    # speed limit
    s, _, sat = saturate(lim, 0.45, 1.0, 0.0, dt)
    assert float(s) == pytest.approx(0.5) and bool(sat)
    # turn limit: 3 rad/s at 0.3 m/s is curvature 10 /m; keep it at 2 rad/s -> 0.2 m/s
    s, w, sat = saturate(lim, 0.3, 0.0, 3.0, dt)
    assert float(s) == pytest.approx(0.2) and float(w) == pytest.approx(2.0) and bool(sat)
    # ... and if the deceleration limit forbids 0.2 m/s in one step (0.1 m/s^2 * 0.1 s)
    slow = RobotLimits(0.5, 2.0, 0.1, 0.02)
    s, w, _ = saturate(slow, 0.3, 0.0, 3.0, dt)
    assert float(s) == pytest.approx(0.29) and float(w) == pytest.approx(2.0)
    # from rest the floor is approached within the acceleration limit (0.01 m/s per step here)
    s, w, _ = saturate(RobotLimits(0.5, 2.0, 0.1, 0.02), 0.0, 0.0, 0.0, dt)
    assert float(s) == pytest.approx(0.01)
    s, _, _ = saturate(lim, 0.0, 0.0, 0.0, dt)
    assert float(s) == pytest.approx(0.02)


def test_saturate_batched_equals_single() -> None:
    lim = RobotLimits()
    rng = np.random.default_rng(2)
    prev = rng.uniform(0, 0.5, 50)
    accel = rng.normal(0, 3, 50)
    turn = rng.normal(0, 3, 50)
    s, w, sat = saturate(lim, prev, accel, turn, 1 / 30)
    for i in range(50):
        si, wi, sati = saturate(lim, prev[i], accel[i], turn[i], 1 / 30)
        assert (s[i], w[i], sat[i]) == (float(si), float(wi), bool(sati))
