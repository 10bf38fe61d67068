"""The band-pass dead zone (paper 1 Section III.B): eps_DL < D < eps_DH -> track, else hover."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from raess.config import load_config
from raess.tracking.dead_zone import BandPassGate, Decision, band_pass


@pytest.mark.timeout(30)
@settings(max_examples=200, deadline=None)
@given(d=st.floats(0, 100), low=st.floats(0, 5), width=st.floats(0.01, 50))
def test_band_pass_classification(d: float, low: float, width: float) -> None:
    high = low + width
    got = band_pass(d, low, high)
    assert (got is Decision.TRACK) == (low < d < high)
    assert (got is Decision.HOVER_TREMOR) == (d <= low)
    assert (got is Decision.HOVER_JUMP) == (d >= high)


@pytest.mark.timeout(10)
def test_slow_drift_is_followed_tremor_is_not() -> None:
    gate = BandPassGate(0.5, 30.0)
    assert gate.step([0, 0, 0])[0] is Decision.TRACK  # first sample engages
    tracked = []
    for i in range(1, 31):  # 0.1 mm per sample: below eps_DL each time, but it adds up
        d, p = gate.step([0.1 * i, 0, 0])
        tracked.append(p[0])
        if i < 6:
            assert d is Decision.HOVER_TREMOR and p[0] == 0.0
    assert tracked[-1] > 2.5  # the drift was followed in steps just above eps_DL
    rng = np.random.default_rng(0)
    held = gate.held_mm.copy()
    for _ in range(50):  # tremor around a point: held
        d, p = gate.step(held + rng.normal(0, 0.1, 3))
        assert d is Decision.HOVER_TREMOR
        np.testing.assert_array_equal(p, held)


@pytest.mark.timeout(10)
def test_jump_is_held_until_back_in_range_or_reset() -> None:
    gate = BandPassGate.from_config(load_config()["tracking"])
    gate.step([0, 0, 0])
    d, p = gate.step([100, 0, 0])
    assert d is Decision.HOVER_JUMP and np.all(p == 0)
    assert gate.step([100, 0, 1])[0] is Decision.HOVER_JUMP  # still far from the hover point
    assert gate.step([5, 0, 0])[0] is Decision.TRACK  # came back within eps_DH
    gate.reset([100, 0, 0])  # re-engaged there (e.g. the pedal)
    assert gate.step([101, 0, 0])[0] is Decision.TRACK


@pytest.mark.timeout(10)
def test_bad_input_is_named() -> None:
    with pytest.raises(ValueError, match="eps_DL < eps_DH"):
        band_pass(1.0, 5.0, 1.0)
    with pytest.raises(ValueError, match="finite 3-vector"):
        BandPassGate(0.5, 30).step([np.nan, 0, 0])
