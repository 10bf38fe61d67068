"""Following a moving instrument (docs/paper-notes.md T2): velocity feed-forward, tremor low-pass, latency
lead -- never above the allowed speed, the dead zone's hover kept, D_IE / theta_IE kept for every strategy."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from raess.config import load_config
from raess.tracking.approach import ApproachLaw, approach_velocity
from raess.tracking.dead_zone import BandPassGate, Decision
from raess.tracking.feed_forward import FeedForward, VelocityLowPass, servo_lag_s
from raess.tracking.policy import FollowPolicy
from raess.tracking.target import STRATEGIES, Strategy

vec3 = st.lists(st.floats(-100.0, 100.0), min_size=3, max_size=3).map(np.array)
AXIS = np.array([0.0, 0.0, 1.0])


@pytest.mark.timeout(30)
@settings(max_examples=300, deadline=None)
@given(e=vec3, ff=vec3, dt=st.floats(0.001, 0.1), allowed=st.floats(0.0, 50.0), tau=st.floats(0.02, 2.0),
       vmax=st.floats(0.0, 50.0))  # fmt: skip
def test_feed_forward_never_above_allowed(e, ff, dt: float, allowed: float, tau: float, vmax: float) -> None:
    v = approach_velocity(e, dt, allowed, ApproachLaw(tau, vmax, 0.05), feedforward_mm_s=ff)
    assert np.linalg.norm(v) <= min(allowed, vmax) + 1e-9


def ramp_lag(feedforward: bool, tau: float = 0.1, v: float = 8.0, dt: float = 0.008) -> float:
    """Steady-state distance behind a target moving at v (mm/s)."""
    law, x = ApproachLaw(tau, 20.0, 0.05), np.zeros(3)
    for k in range(int(3.0 / dt)):
        target = np.array([v * k * dt, 0.0, 0.0])
        x = x + approach_velocity(target - x, dt, 20.0, law, np.array([v, 0, 0]) if feedforward else None) * dt
    return float(np.linalg.norm(np.array([v * (k + 1) * dt, 0, 0]) - x))


@pytest.mark.timeout(10)
def test_feed_forward_removes_the_lag_of_the_exponential_law() -> None:
    without, with_ff = ramp_lag(False), ramp_lag(True)
    assert without == pytest.approx(8.0 * 0.1, rel=0.1)  # a first-order law lags v * tau
    assert with_ff < 0.1 * without


@pytest.mark.timeout(10)
def test_low_pass_passes_voluntary_motion_and_rejects_tremor() -> None:
    dt = 0.008

    def amplitude(f_hz: float) -> float:
        lp = VelocityLowPass(6.0)
        out = [lp.step(np.array([math.sin(2 * math.pi * f_hz * k * dt), 0, 0]), dt)[0] for k in range(1000)]
        return float(np.max(np.abs(out[500:])))

    assert amplitude(0.5) > 0.95  # hand motion
    assert amplitude(10.0) < 0.3  # physiological tremor, 8-12 Hz
    lp = VelocityLowPass(6.0)
    for _ in range(200):
        got = lp.step(np.array([5.0, -2.0, 1.0]), dt)
    np.testing.assert_allclose(got, [5.0, -2.0, 1.0], atol=1e-6)  # a steady velocity passes unchanged


@pytest.mark.timeout(10)
def test_lead_from_config_is_servo_lag_plus_tracker_latency() -> None:
    cfg = load_config()
    ff = FeedForward.from_config(cfg)
    lag = servo_lag_s(cfg["robot"]["servo_lookahead_s"], cfg["robot"]["servo_gain"])
    assert lag == pytest.approx(cfg["robot"]["servo_lookahead_s"] + 3 / cfg["robot"]["servo_gain"])
    assert ff.lead_s == pytest.approx(lag + cfg["tracking"]["tracker_latency_s"])
    assert servo_lag_s(0.0, 1e6) == pytest.approx(0.03 + 3 / 2000)  # URScript's ranges


DEFAULT_STRATEGY = Strategy(10, 45)


def policy(strategy: Strategy = DEFAULT_STRATEGY, lead: float = 0.12) -> FollowPolicy:
    return FollowPolicy(strategy, BandPassGate(0.5, 30.0), 0.008, np.zeros(3), AXIS, ApproachLaw(0.1, 20.0),
                        FeedForward(lead, 6.0, 0.3))  # fmt: skip


@pytest.mark.timeout(10)
def test_still_instrument_hovers_exactly_and_feeds_nothing_forward() -> None:
    pol = policy()
    rng = np.random.default_rng(0)
    tip = np.array([7.0, 0.0, -7.0])
    first = None
    for k in range(200):  # tremor well inside eps_DL, with a spurious velocity from the estimate
        pol.set_instrument_velocity(rng.normal(0, 3.0, 3))
        got = pol.target(rng.normal(0, 0.05, 3), AXIS, tip)
        if k == 100:  # past the moving window after engaging
            first = got
    assert pol.last_decision is Decision.HOVER_TREMOR
    np.testing.assert_allclose(got, first)  # the target around the hover point, unmoved
    np.testing.assert_array_equal(pol.velocity(np.zeros(3), 20.0), np.zeros(3))  # nothing fed forward


@pytest.mark.timeout(10)
def test_moving_instrument_is_led_and_stays_within_the_dead_zone_ball() -> None:
    pol, v, dt = policy(lead=0.0), np.array([10.0, 0.0, 0.0]), 0.008
    tip = np.array([7.0, 0.0, -7.0])
    for k in range(100):
        p = v * k * dt
        pol.set_instrument_velocity(v)
        pol.target(p, AXIS, tip)
        point = pol.last_tracked  # the point the target is placed around
        assert point is not None and pol.gate.held_mm is not None
        assert np.linalg.norm(point - pol.gate.held_mm) <= pol.gate.low_mm + 1e-9  # within the dead zone's ball
    assert np.linalg.norm(point - p) < 0.1  # continues the motion instead of lagging up to eps_DL behind
    np.testing.assert_allclose(pol.velocity(np.zeros(3), 20.0), v)  # the instrument's velocity is fed forward
    assert np.linalg.norm(pol.velocity(np.zeros(3), 4.0)) == pytest.approx(4.0)  # ... capped at the allowed
    led = policy(lead=0.12)
    for k in range(100):
        led.set_instrument_velocity(v)
        led.target(v * k * dt, AXIS, tip)
    np.testing.assert_allclose(led.last_tracked - point, v * 0.12, atol=1e-6)  # predicted lead_s ahead


@pytest.mark.timeout(30)
@settings(max_examples=100, deadline=None)
@given(strategy=st.sampled_from(STRATEGIES), v=vec3, lead=st.floats(0.0, 0.3))
def test_target_keeps_distance_and_angle_around_the_predicted_instrument(strategy, v, lead: float) -> None:
    pol = policy(strategy, lead)
    v = v / 10.0
    tip = np.array([8.0, 3.0, -9.0])
    for k in range(20):
        p = v * k * 0.008
        pol.set_instrument_velocity(v)
        target = pol.target(p, AXIS, tip)
    offset = target - pol.last_tracked
    assert np.linalg.norm(offset) == pytest.approx(strategy.d_ie_mm, abs=1e-9)
    angle = math.degrees(math.acos(np.clip((-offset / np.linalg.norm(offset)) @ AXIS, -1, 1)))
    assert angle == pytest.approx(strategy.theta_ie_deg, abs=1e-6)
