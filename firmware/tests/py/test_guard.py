"""Force guard and safety state machine (src/force.c, src/safety.c; paper 1 Sec. III.C, IV, Fig. 6):
every sample at or above eps_H is answered in its own tick (stop latched, permit low), hysteresis
stops chatter, a stop is only cleared by a valid request, and the host watchdog with its freshness
model (protocol/README.md "freshness")."""

from __future__ import annotations

import itertools
import math

import pytest
from fw_core import CLEAR_OK, NORMAL, NOT_LATCHED, REASON, REFUSED_UNSAFE, SLOW, STOP, WRONG_REASON, Guard
from hypothesis import given, settings
from hypothesis import strategies as st
from raess.config import firmware_parameters, load_config

CFG = load_config()
PARAMS = {p.name: p.raw_default for p in firmware_parameters(CFG)}
EPS_L, EPS_H, HYST = PARAMS["FORCE_EPS_LOW"], PARAMS["FORCE_EPS_HIGH"], PARAMS["FORCE_HYSTERESIS"]
FS = round(CFG["firmware"]["force"]["adc_full_scale_n"] / 0.0001)
TIMEOUT = PARAMS["HOST_TIMEOUT_MS"]


def magnitude_raw(a: tuple[int, int, int]) -> float:
    """|F| in 0.1 mN from ADC counts."""
    return math.sqrt(sum((c - 512) ** 2 for c in a)) * FS / 512


def running_guard() -> Guard:
    g = Guard(EPS_L, EPS_H, HYST, FS, TIMEOUT)
    g.heartbeat(0, 1000)
    g.heartbeat(1, 1001)
    assert g.clear(REASON["POWER_ON"], 1) == CLEAR_OK
    return g


adc = st.integers(0, 1023)
samples = st.lists(
    st.tuples(adc, adc, adc) | st.tuples(st.integers(470, 560), st.just(512), st.just(512)), max_size=200
)


@pytest.mark.timeout(60)
@settings(max_examples=300, deadline=None)
@given(seq=samples)
def test_no_sample_at_or_above_eps_high_goes_unanswered(seq) -> None:
    g = running_guard()
    for t, a in enumerate(seq, start=2):
        g.heartbeat(t, 1000 + t)
        out = g.tick(a, t, watchdog=True)
        if magnitude_raw(a) >= EPS_H:
            assert out["zone"] == STOP and out["latched"] and out["permit"] == 0 and out["state"] == STOP
        if out["latched"]:
            assert out["permit"] == 0  # latched until a clear, whatever the force does now


@pytest.mark.timeout(60)
@settings(max_examples=200, deadline=None)
@given(noise=st.lists(st.integers(-1, 1), min_size=10, max_size=300), which=st.sampled_from(["low", "high"]))
def test_noise_at_a_threshold_does_not_chatter(noise, which) -> None:
    """+-1 count of noise around a threshold changes the zone at most once (hysteresis >= 2 counts)."""
    eps = EPS_L if which == "low" else EPS_H
    c0 = 512 + round(eps * 512 / FS)
    g = Guard(EPS_L, EPS_H, HYST, FS, TIMEOUT)
    zones = [g.tick((c0 + n, 512, 512))["zone"] for n in noise]
    changes = sum(1 for a, b in itertools.pairwise(zones) if a != b)
    assert changes <= 1


@pytest.mark.timeout(30)
def test_zones_and_thresholds_round_towards_safety() -> None:
    g = Guard(EPS_L, EPS_H, HYST, FS, TIMEOUT)
    enter_slow, leave_slow, enter_stop, leave_stop = g.thresholds()
    assert leave_slow < enter_slow < leave_stop < enter_stop
    assert enter_stop <= (EPS_H * 512 / FS) ** 2 and enter_slow <= (EPS_L * 512 / FS) ** 2
    assert g.tick((512, 512, 512))["zone"] == NORMAL
    slow = 512 + math.ceil((EPS_L + EPS_H) / 2 * 512 / FS)
    assert g.tick((slow, 512, 512))["zone"] == SLOW
    assert g.tick((512, 512, 512))["zone"] == NORMAL


@pytest.mark.timeout(30)
def test_slow_keeps_the_permit_and_stop_latches() -> None:
    g = running_guard()
    slow = 512 + math.ceil((EPS_L + EPS_H) / 2 * 512 / FS)
    out = g.tick((512, slow, 512), 2)
    assert out["state"] == SLOW and out["permit"] == 1
    high = 512 + math.ceil(EPS_H * 512 / FS)
    out = g.tick((512, 512, high), 3)
    assert out["state"] == STOP and out["reason"] == REASON["FORCE_HIGH"] and out["permit"] == 0
    out = g.tick((512, 512, 512), 4)
    assert out["latched"] and out["permit"] == 0


@pytest.mark.timeout(30)
def test_clear_rules() -> None:
    g = running_guard()
    assert g.clear(REASON["FORCE_HIGH"], 2) == NOT_LATCHED
    high = 512 + math.ceil(EPS_H * 512 / FS)
    g.tick((high, 512, 512), 3)
    assert g.clear(REASON["POWER_ON"], 3) == WRONG_REASON
    assert g.clear(REASON["FORCE_HIGH"], 3) == REFUSED_UNSAFE  # force still high
    # just below eps_L but inside the hysteresis band: still refused (zone SLOW)
    band = 512 + math.floor((EPS_L - HYST / 2) * 512 / FS)
    g.heartbeat(4, 1004)
    g.tick((band, 512, 512), 4)
    assert g.get()["zone"] == SLOW and g.clear(REASON["FORCE_HIGH"], 4) == REFUSED_UNSAFE
    g.tick((512, 512, 512), 5)
    assert g.clear(REASON["FORCE_HIGH"], 5) == CLEAR_OK
    assert g.get()["permit"] == 1 and g.get()["reason"] == REASON["NONE"]


@pytest.mark.timeout(30)
def test_watchdog_latches_host_lost_after_the_timeout() -> None:
    g = running_guard()
    for t in range(2, 60):
        g.heartbeat(t, 1000 + t)
    last = 59
    for t in range(60, 300):
        g.watchdog(t)
        if g.get()["latched"]:
            break
    assert t - last == TIMEOUT and g.get()["reason"] == REASON["HOST_LOST"]
    # heartbeats again: no self-clearing
    for t2 in range(t, t + 50):
        g.heartbeat(t2, 1000 + t2)
        g.watchdog(t2)
    assert g.get()["latched"] and g.get()["permit"] == 0


@pytest.mark.timeout(30)
def test_reset_is_a_latched_power_on_stop() -> None:
    g = Guard(EPS_L, EPS_H, HYST, FS, TIMEOUT)
    assert g.get() == {"latched": 1, "reason": REASON["POWER_ON"], "state": STOP, "permit": 0, "zone": NORMAL}
    assert g.clear(REASON["POWER_ON"], 0) == REFUSED_UNSAFE  # no host yet


@pytest.mark.timeout(30)
def test_freshness_rejects_a_buffered_backlog_and_replays() -> None:
    g = running_guard()
    for t in range(2, 40, 20):
        assert g.heartbeat(t, 1000 + t)
    # the link stalls for 150 ms, then delivers the backlog of 50 Hz heartbeats at once
    now = 200
    uptimes = range(40, 200, 20)
    fresh = [g.heartbeat(now, 1000 + u) for u in uptimes]
    # each is aged in the host's clock (offset = min(rx - uptime) = -1000): now - u, not 0
    assert fresh == [now - u < TIMEOUT for u in uptimes]
    assert g.host_age(now) == 20  # the newest (uptime 180) is 20 ms old
    assert not g.heartbeat(now + 1, 1000 + 180)  # repeated uptime: not a new heartbeat
    assert not g.heartbeat(now + 1, 1000 + 100)  # going back a little: replay / reorder
    assert not g.heartbeat(now + 1, 999, valid=False)  # E2E state not VALID: ignored


@pytest.mark.timeout(30)
def test_freshness_follows_a_restarted_host() -> None:
    g = running_guard()
    g.heartbeat(10, 5000)
    assert g.heartbeat(20, 3)  # the uptime jumped back by > 1 s: a new host clock
    assert g.host_age(20) == 0
