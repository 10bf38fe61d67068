"""Lens cleaning: retract along the axis, dwell, return; speed never above the allowed speed."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from raess.control.cleaning import LensCleaning, Phase

pytestmark = pytest.mark.timeout(60)


@settings(max_examples=15, deadline=None)
@given(st.floats(0.5, 20.0), st.floats(10.0, 60.0))
def test_cleaning_cycle_returns_to_the_start_within_the_allowed_speed(allowed: float, retract: float) -> None:
    start = np.array([1.0, 2.0, 3.0])
    axis = np.array([0.0, 0.0, 1.0])
    c = LensCleaning(start, axis, retract_mm=retract, dwell_s=0.5, speed_mm_s=10.0)
    tip, dt, farthest = start.copy(), 0.008, 0.0
    phases = []
    for _ in range(100_000):
        v = c.velocity(tip, dt, allowed)
        assert np.linalg.norm(v) <= allowed + 1e-9
        # the motion stays on the retraction axis (inside the fixture)
        assert np.allclose(np.cross(tip - start, axis), 0, atol=1e-9)
        tip = tip + v * dt
        farthest = max(farthest, float((tip - start) @ axis))
        if not phases or phases[-1] is not c.phase:
            phases.append(c.phase)
        if c.done:
            break
    assert phases == [Phase.RETRACT, Phase.DWELL, Phase.RETURN, Phase.DONE]
    assert np.linalg.norm(tip - start) < 0.2
    assert farthest == pytest.approx(retract, abs=0.2)
