"""FK against the DH table and an independent reference; analytic IK round trips (all branches)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as hs
from raess_sim.ur5.kinematics import (
    Q_MAX,
    Q_MIN,
    UR5Kinematics,
    matrix_to_pose,
    matrix_to_rotvec,
    pose_to_matrix,
    rotvec_to_matrix,
)
from scipy.spatial.transform import Rotation

joint = hs.floats(-math.pi, math.pi, allow_nan=False)
joints = hs.lists(joint, min_size=6, max_size=6).map(np.array)
tcp = hs.tuples(hs.floats(-0.05, 0.05), hs.floats(-0.05, 0.05), hs.floats(0.0, 0.3), *[hs.floats(-1.0, 1.0)] * 3).map(
    np.array
)


def reference_fk(q: np.ndarray) -> np.ndarray:
    """UR5 DH chain written out with scipy rotations (independent of the module's matrices)."""
    d = [0.089159, 0, 0, 0.10915, 0.09465, 0.0823]
    a = [0, -0.425, -0.39225, 0, 0, 0]
    alpha = [math.pi / 2, 0, 0, math.pi / 2, -math.pi / 2, 0]
    t = np.eye(4)
    for i in range(6):
        rz = np.eye(4)
        rz[:3, :3] = Rotation.from_euler("z", q[i]).as_matrix()
        tz = np.eye(4)
        tz[2, 3] = d[i]
        tx = np.eye(4)
        tx[0, 3] = a[i]
        rx = np.eye(4)
        rx[:3, :3] = Rotation.from_euler("x", alpha[i]).as_matrix()
        t = t @ rz @ tz @ tx @ rx
    return t


@pytest.mark.timeout(30)
def test_fk_known_poses() -> None:
    k = UR5Kinematics()
    # all zero: arm stretched along -x; flange at x = a2 + a3, y = -(d4 + d6), z = d1 - d5
    p = k.fk(np.zeros(6))
    assert p[:3] == pytest.approx([-0.81725, -0.19145, -0.005491], abs=1e-9)
    p = k.fk([0, -math.pi / 2, 0, -math.pi / 2, 0, 0])  # arm straight up
    assert p[2] == pytest.approx(0.089159 + 0.425 + 0.39225 + 0.09465, abs=1e-9)


@pytest.mark.timeout(60)
@settings(max_examples=200, deadline=None)
@given(joints)
def test_fk_matches_reference(q: np.ndarray) -> None:
    assert UR5Kinematics().fk_matrix(q) == pytest.approx(reference_fk(q), abs=1e-12)


@pytest.mark.timeout(60)
@settings(max_examples=300, deadline=None)
@given(joints, tcp)
def test_ik_fk_round_trip(q: np.ndarray, tcp_offset: np.ndarray) -> None:
    k = UR5Kinematics(tcp_offset)
    pose = k.fk(q)
    sols = k.ik_all(pose, q6_hint=float(q[5]))
    assert sols, "a reachable pose has solutions"
    assert len(sols) <= 8
    for s in sols:
        assert k.fk_matrix(s) == pytest.approx(k.fk_matrix(q), abs=1e-7)
    near = k.ik(pose, q)
    assert near is not None
    # the nearest branch is the one we came from (away from singular configurations, where several coincide)
    if abs(math.sin(q[4])) > 1e-3:
        assert k.fk_matrix(near) == pytest.approx(k.fk_matrix(q), abs=1e-7)
        assert np.max(np.abs(near - q)) < 1e-5


@pytest.mark.timeout(30)
def test_eight_branches_generic_pose() -> None:
    k = UR5Kinematics()
    q = np.array([0.3, -1.0, 1.6, -1.4, -1.2, 0.4])  # wrist centre well inside the workspace
    sols = k.ik_all(k.fk(q))
    assert len(sols) == 8
    distinct = {tuple(np.round(s, 6)) for s in sols}
    assert len(distinct) == 8


@pytest.mark.timeout(30)
def test_nearest_keeps_multiturn_joints_within_limits() -> None:
    k = UR5Kinematics()
    q = np.array([5.5, -1.2, 1.1, -1.4, -1.2, -5.9])  # base and wrist 3 beyond +-pi
    near = k.ik(k.fk(q), q)
    assert near is not None
    assert near == pytest.approx(q, abs=1e-6)
    assert np.all(near <= Q_MAX) and np.all(near >= Q_MIN)


@pytest.mark.timeout(30)
def test_wrist_singularity_keeps_q6() -> None:
    k = UR5Kinematics()
    q = np.array([0.2, -1.3, 1.2, -1.5, 0.0, 0.7])  # theta5 = 0: joints 4 and 6 aligned
    near = k.ik(k.fk(q), q)
    assert near is not None
    assert k.fk_matrix(near) == pytest.approx(k.fk_matrix(q), abs=1e-7)
    assert near[5] == pytest.approx(0.7)


@pytest.mark.timeout(30)
def test_unreachable_pose_has_no_solution() -> None:
    k = UR5Kinematics()
    assert k.ik([2.0, 0.0, 0.3, 0.0, math.pi, 0.0], np.zeros(6)) is None


@pytest.mark.timeout(60)
@settings(max_examples=300, deadline=None)
@given(hs.lists(hs.floats(-4.0, 4.0), min_size=3, max_size=3))
def test_rotation_vector_against_scipy(rv: list[float]) -> None:
    m = rotvec_to_matrix(rv)
    assert m == pytest.approx(Rotation.from_rotvec(rv).as_matrix(), abs=1e-12)
    back = matrix_to_rotvec(m)
    assert np.linalg.norm(back) <= math.pi + 1e-9
    assert rotvec_to_matrix(back) == pytest.approx(m, abs=1e-9)
    pose = [0.1, 0.2, 0.3, *rv]
    assert pose_to_matrix(matrix_to_pose(pose_to_matrix(pose))) == pytest.approx(pose_to_matrix(pose), abs=1e-9)


@pytest.mark.timeout(30)
def test_jacobian_matches_finite_differences() -> None:
    k = UR5Kinematics([0.0, 0.0, 0.2, 0.0, 0.0, 0.0])
    q = np.array([0.3, -1.2, 1.1, -1.4, -1.2, 0.4])
    jac = k.jacobian(q)
    h = 1e-7
    for i in range(6):
        dq = np.zeros(6)
        dq[i] = h
        t1, t0 = k.fk_matrix(q + dq), k.fk_matrix(q - dq)
        assert jac[:3, i] == pytest.approx((t1[:3, 3] - t0[:3, 3]) / (2 * h), abs=1e-6)
        w = matrix_to_rotvec(t1[:3, :3] @ t0[:3, :3].T) / (2 * h)
        assert jac[3:, i] == pytest.approx(w, abs=1e-6)
