"""The fused instrument estimate beats holding the last tracker pose between frames (paper 1 III.B)."""

from __future__ import annotations

import numpy as np
import pytest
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
