"""Pedal debouncer (src/debounce.c; the Bounce2 library's stable interval): no bounce shorter than the
interval yields an event, bursts up to the literature's worst case (157 ms, Ganssle) give one event, and
the millis() rollover changes nothing."""

from __future__ import annotations

import numpy as np
import pytest
from fw_core import EV_PRESS, EV_RELEASE, Debouncer
from hypothesis import given, settings
from hypothesis import strategies as st

INTERVAL = 20  # config/raess.toml firmware.pedal_debounce_ms


def expand(runs: list[tuple[int, int]]) -> np.ndarray:
    """[(level, n samples)] -> 1 kHz samples."""
    return np.concatenate([np.full(n, lvl, np.uint8) for lvl, n in runs]) if runs else np.zeros(0, np.uint8)


@pytest.mark.timeout(60)
@settings(max_examples=300, deadline=None)
@given(
    pulses=st.lists(st.tuples(st.integers(1, INTERVAL), st.integers(INTERVAL + 1, 60)), max_size=20),
    interval=st.just(INTERVAL) | st.integers(1, 200),
    t0=st.integers(0, 2**32 - 1),
)
def test_no_pulse_shorter_than_the_interval_yields_an_event(pulses, interval, t0) -> None:
    # released, then pulses of <= interval samples pressed separated by long releases
    runs = [(0, interval + 1)]
    for width, gap in pulses:
        runs += [(1, min(width, interval)), (0, max(gap, interval + 1))]
    ev = Debouncer(t0).run(expand(runs), t0, interval)
    assert not ev.any()


@pytest.mark.timeout(60)
@settings(max_examples=200, deadline=None)
@given(
    burst=st.lists(st.integers(1, 19), min_size=1, max_size=80).filter(lambda b: sum(b) <= 157),
    t0=st.integers(0, 2**32 - 1),
)
def test_a_bounce_burst_then_pressed_is_one_press(burst, t0) -> None:
    """Bursts of level changes, each level held < 20 ms, up to 157 ms long, then held pressed."""
    runs = [(0, 30)] + [(i % 2 ^ 1, n) for i, n in enumerate(burst)] + [(1, 100)]
    raw = expand(runs)
    d = Debouncer(t0)
    ev = d.run(raw, t0, INTERVAL)
    assert list(ev[ev != 0]) == [EV_PRESS]
    # accepted exactly INTERVAL ms after the last change (1 kHz sampling)
    settle = int(np.nonzero(np.diff(raw))[0][-1]) + 1  # the last change of level
    assert int(np.nonzero(ev)[0][0]) == settle + INTERVAL
    info = d.get(t0 + len(raw) - 1)
    assert info["presses"] == 1 and info["level"] == 1


@pytest.mark.timeout(30)
def test_press_release_counts_durations_across_the_rollover() -> None:
    t0 = 2**32 - 250  # millis() wraps 250 ms into the run
    d = Debouncer(t0)
    raw = expand([(0, 50), (1, 300), (0, 100)])
    ev = d.run(raw, t0, INTERVAL)
    assert list(np.nonzero(ev)[0]) == [50 + INTERVAL, 350 + INTERVAL]
    assert ev[50 + INTERVAL] == EV_PRESS and ev[350 + INTERVAL] == EV_RELEASE
    info = d.get(t0 + len(raw) - 1)
    assert info["presses"] == 1 and info["releases"] == 1
    assert info["prev_dur"] == 300  # the press lasted 300 ms, measured over the wrap
    assert info["duration"] == len(raw) - 1 - (350 + INTERVAL)


@pytest.mark.timeout(30)
def test_counters_wrap_like_the_pedals_frame() -> None:
    d = Debouncer(0)
    raw = expand([(0, 30), (1, 30)] * 300)
    d.run(raw, 0, INTERVAL)
    assert d.get(len(raw))["presses"] == 300 % 256
