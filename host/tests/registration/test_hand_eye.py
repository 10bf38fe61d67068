"""Marker -> TCP hand-eye calibration (OpenCV calibrateHandEye) and its collection planner."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from raess.registration.hand_eye import (
    HandEyeError,
    calibrate_marker_to_tcp,
    plan_hand_eye_poses,
    rotation_diversity,
)
from raess.registration.transforms import invert, make_transform, pose_difference
from scipy.spatial.transform import Rotation


def _random_pose(rng: np.random.Generator, scale: float) -> np.ndarray:
    return make_transform(Rotation.random(random_state=rng.integers(2**31)).as_matrix(), rng.uniform(-scale, scale, 3))


def _pairs(seed: int, noise_mm: float = 0.0, noise_deg: float = 0.0, n: int = 12):
    rng = np.random.default_rng(seed)
    X = _random_pose(rng, 60)  # marker on the endoscope holder, tens of mm from the TCP
    Y = _random_pose(rng, 1500)  # NDI camera ~1.5 m from the robot base
    centre = _random_pose(rng, 500)
    pairs = []
    for G in plan_hand_eye_poses(centre, n_poses=n):
        M = invert(Y) @ G @ X
        dR = Rotation.from_rotvec(np.radians(noise_deg) * rng.normal(size=3) / np.sqrt(3)).as_matrix()
        M = M @ make_transform(dR, rng.normal(0, noise_mm, 3))
        pairs.append((G, M))
    return pairs, X, Y


@pytest.mark.timeout(60)
@settings(max_examples=15, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), method=st.sampled_from(["tsai", "park", "horaud", "andreff", "daniilidis"]))
def test_recovers_marker_to_tcp_without_noise(seed: int, method: str) -> None:
    pairs, X, Y = _pairs(seed)
    res = calibrate_marker_to_tcp(pairs, method=method)
    dt, dr = pose_difference(res.T_tcp_marker, X)
    assert dt < 1e-4 and dr < 1e-5
    dt, dr = pose_difference(res.T_base_world, Y)
    assert dt < 1e-3 and dr < 1e-5
    assert res.rms_mm < 1e-3 and res.residual_mm.shape == (12,)


@pytest.mark.timeout(30)
def test_tracker_noise_gives_sub_millimetre_calibration_and_honest_residuals() -> None:
    pairs, X, _ = _pairs(11, noise_mm=0.25, noise_deg=0.1, n=15)
    res = calibrate_marker_to_tcp(pairs)
    dt, dr = pose_difference(res.T_tcp_marker, X)
    assert dt < 1.0 and dr < 0.3
    assert 0.1 < res.rms_mm < 1.5  # residuals reflect the noise, neither zero nor huge
    assert res.diversity.ok


@pytest.mark.timeout(10)
def test_plan_is_diverse_and_starts_at_the_centre() -> None:
    centre = make_transform(np.eye(3), [400, 0, 300])
    plan = plan_hand_eye_poses(centre, n_poses=10, tilt_deg=20)
    np.testing.assert_allclose(plan[0], centre)
    rep = rotation_diversity(plan)
    assert rep.ok and rep.n_poses == 10
    for G in plan:  # moderate tilts keep the marker facing the camera
        assert np.degrees(np.arccos(np.clip(G[:3, 2] @ centre[:3, 2], -1, 1))) <= 20.0 + 1e-9


@pytest.mark.timeout(10)
def test_single_axis_rotations_are_refused() -> None:
    poses = [
        make_transform(Rotation.from_euler("z", a, degrees=True).as_matrix(), [a, 0, 0]) for a in range(0, 100, 10)
    ]
    rep = rotation_diversity(poses)
    assert not rep.ok and any("axes too alike" in p for p in rep.problems)
    with pytest.raises(HandEyeError, match="axes too alike"):
        calibrate_marker_to_tcp([(G, G) for G in poses])


@pytest.mark.timeout(10)
def test_small_rotations_and_too_few_poses_are_refused() -> None:
    poses = [
        make_transform(Rotation.from_rotvec(np.radians(2) * np.eye(3)[k % 3]).as_matrix(), [k, 0, 0]) for k in range(9)
    ]
    assert any("largest rotation" in p for p in rotation_diversity(poses).problems)
    with pytest.raises(HandEyeError, match="at least 3"):
        calibrate_marker_to_tcp([(np.eye(4), np.eye(4))] * 2)
    with pytest.raises(HandEyeError, match="unknown hand-eye method"):
        calibrate_marker_to_tcp(_pairs(1)[0], method="magic")
    with pytest.raises(ValueError, match="not a proper rotation"):
        calibrate_marker_to_tcp([(np.diag([1, 1, -1, 1.0]), np.eye(4))] * 3)
