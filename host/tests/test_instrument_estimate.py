"""The fused instrument estimate beats holding the last tracker pose between frames (paper 1 III.B)."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from raess.instrument_estimate import InstrumentEstimate
from raess_sim.world.hand import HandTrajectory, Waypoint
from raess_sim.world.imu import ImuModel

pytestmark = pytest.mark.timeout(60)


def run(use_imu: bool, seed: int = 0) -> tuple[float, float]:
    rng = np.random.default_rng(seed)
    hand = HandTrajectory([Waypoint(0.0, (0, 0, 0)), Waypoint(1.0, (30, -10, 5)), Waypoint(2.0, (0, 20, -10))])
    imu = ImuModel(accel_noise_ms2=0.02, spike_probability=0.0, seed=seed)
    est, held = InstrumentEstimate(), None
    err_fused, err_held = [], []
    rot = np.eye(3)
    for k in range(2000):  # 1 kHz truth, tracker at 20 Hz, IMU at 100 Hz
        t = k / 1000
        p, _, a = hand.sample(t)
        if k % 50 == 0:
            meas = p + rng.normal(0, 0.25 / np.sqrt(3), 3)
            est.add_position(t, meas)
            held = meas
        if use_imu and k % 10 == 0:
            f, _ = imu.measure(a / 1000.0, rot, np.zeros(3))
            est.add_acceleration(t, f, rot)
        if k > 100:
            err_fused.append(np.linalg.norm(est.position(t) - p))
            err_held.append(np.linalg.norm(held - p))
    return float(np.mean(err_fused)), float(np.mean(err_held))


def test_fusion_tracks_between_frames_better_than_a_held_pose() -> None:
    fused_imu, held = run(use_imu=True)
    fused_no_imu, _ = run(use_imu=False)
    assert fused_imu < 0.5 * held, (fused_imu, held)
    assert fused_imu < fused_no_imu, (fused_imu, fused_no_imu)


def test_estimate_before_any_position_is_not_ready() -> None:
    est = InstrumentEstimate()
    est.add_acceleration(0.0, np.array([0, 0, 9.8]), np.eye(3))
    assert not est.ready


def _still(est: InstrumentEstimate, p: np.ndarray, t0: float, n: int) -> float:
    for k in range(n):
        est.add_position(t0 + k / 20, p)
    return t0 + n / 20


@settings(max_examples=60, deadline=None)
@given(jump=st.floats(31.0, 200.0), frames=st.integers(1, 2), direction=st.sampled_from([0, 1, 2]))
def test_an_outlier_shorter_than_the_release_is_not_fused(jump: float, frames: int, direction: int) -> None:
    """A reflection (beyond eps_DH from the prediction, fewer than release_frames in a row) leaves the estimate
    where the instrument is; it is counted."""
    est = InstrumentEstimate(gate_mm=30.0, release_frames=3)
    here = np.array([10.0, -5.0, 3.0])
    t = _still(est, here, 0.0, 20)
    offset = np.zeros(3)
    offset[direction] = jump
    t = _still(est, here + offset, t, frames)
    t = _still(est, here, t, 5)
    assert np.linalg.norm(est.position(t) - here) < 0.5
    assert est.rejected == frames


def test_a_jump_that_stays_is_taken_after_the_release() -> None:
    est = InstrumentEstimate(gate_mm=30.0, release_frames=3)
    here, there = np.zeros(3), np.array([0.0, 40.0, 0.0])
    t = _still(est, here, 0.0, 20)
    t = _still(est, there, t, 2)
    assert np.linalg.norm(est.position(t) - here) < 0.5  # still an outlier
    t = _still(est, there, t, 1)  # the third in a row: the instrument is there
    assert np.linalg.norm(est.position(t) - there) < 0.5
    assert est.rejected == 2
