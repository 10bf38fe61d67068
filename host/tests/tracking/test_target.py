"""The tracking target (paper 1 Fig. 4, Table 3): D_IE and theta_IE are kept for every strategy."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import assume, given, settings
from hypothesis import strategies as st
from raess.config import load_config
from raess.tracking.target import (
    STRATEGIES,
    Strategy,
    TargetError,
    hold_azimuth_reference,
    strategy_from_config,
    target_pose,
    toward_axis_reference,
)

vec = st.lists(st.floats(-1.0, 1.0), min_size=3, max_size=3).map(np.array)
point = st.lists(st.floats(-500.0, 500.0), min_size=3, max_size=3).map(np.array)


@pytest.mark.timeout(10)
def test_table3_has_nine_strategies() -> None:
    assert len(STRATEGIES) == 9
    assert {(s.d_ie_mm, s.theta_ie_deg) for s in STRATEGIES} == {
        (d, a) for d in (5.0, 10.0, 15.0) for a in (30.0, 45.0, 60.0)
    }
    assert strategy_from_config(load_config()["tracking"]) == Strategy(10.0, 45.0)


@pytest.mark.timeout(60)
@settings(max_examples=300, deadline=None)
@given(strategy=st.sampled_from(STRATEGIES), tip=point, axis=vec, ref=vec)
def test_target_keeps_distance_and_angle_for_every_strategy(strategy: Strategy, tip, axis, ref) -> None:
    assume(np.linalg.norm(axis) > 0.1 and np.linalg.norm(ref) > 0.1)
    u, r = axis / np.linalg.norm(axis), ref / np.linalg.norm(ref)
    assume(np.linalg.norm(np.cross(u, r)) > 0.1)
    t = target_pose(strategy, tip, axis, ref)
    offset = t.tip_mm - tip
    assert np.linalg.norm(offset) == pytest.approx(strategy.d_ie_mm, rel=1e-9)
    # the view line makes theta_IE with the instrument axis, and looks at the instrument tip
    assert math.degrees(math.acos(np.clip(t.axis @ u, -1, 1))) == pytest.approx(strategy.theta_ie_deg, abs=1e-6)
    np.testing.assert_allclose(t.tip_mm + strategy.d_ie_mm * t.axis, tip, atol=1e-9)
    # behind the tip (towards the handle) and on the reference's side of the instrument
    assert offset @ u < 0
    assert (offset - (offset @ u) * u) @ r > 0
    R = t.pose[:3, :3]
    np.testing.assert_allclose(R.T @ R, np.eye(3), atol=1e-9)
    assert np.linalg.det(R) == pytest.approx(1.0)
    np.testing.assert_allclose(R[:, 2], t.axis, atol=1e-12)


@pytest.mark.timeout(10)
def test_hold_azimuth_keeps_the_scope_on_its_side() -> None:
    tip, u = np.array([0.0, 0, 50]), np.array([0.0, 0, 1])
    scope = np.array([-6.0, 4.0, 40.0])
    ref = hold_azimuth_reference(tip, u, scope)
    np.testing.assert_allclose(ref, np.array([-6.0, 4.0, 0]) / math.hypot(6, 4))
    t = target_pose(Strategy(10, 45), tip, u, ref)
    np.testing.assert_allclose(t.tip_mm[:2] / np.linalg.norm(t.tip_mm[:2]), ref[:2])
    ref2 = toward_axis_reference(np.array([3.0, 0, 20]), np.zeros(3), u)
    np.testing.assert_allclose(ref2, [-1.0, 0, 0])


@pytest.mark.timeout(10)
def test_degenerate_inputs_are_named() -> None:
    u = np.array([0.0, 0, 1])
    with pytest.raises(TargetError, match=r"within 5\.0 deg of the instrument axis"):
        target_pose(Strategy(10, 45), np.zeros(3), u, [0.01, 0, 1])
    with pytest.raises(TargetError, match="instrument_axis must be non-zero"):
        target_pose(Strategy(10, 45), np.zeros(3), np.zeros(3), [1, 0, 0])
    with pytest.raises(TargetError, match="instrument_tip_mm must be a finite 3-vector"):
        target_pose(Strategy(10, 45), [np.nan, 0, 0], u, [1, 0, 0])
    with pytest.raises(TargetError, match="on the instrument's axis"):
        hold_azimuth_reference(np.zeros(3), u, [0, 0, -10])
    with pytest.raises(TargetError, match="on the nasal axis"):
        toward_axis_reference(np.zeros(3), [0, 0, 5], u)
    with pytest.raises(TargetError, match="D_IE must be positive"):
        Strategy(0, 45)
    with pytest.raises(TargetError, match="theta_IE"):
        Strategy(10, 120)
