"""Paired-point registration NDI -> robot (paper 1 eqs. 4-10): recovery, reflection fix, refusals, TRE, RANSAC."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import assume, given, settings
from hypothesis import strategies as st
from raess.registration.paired_point import (
    RansacOptions,
    RegistrationError,
    register_points,
    rigid_fit,
    tre_from_fle,
)
from scipy.spatial.transform import Rotation
from sksurgerycore.algorithms.errors import compute_tre_from_fle
from sksurgerycore.algorithms.procrustes import orthogonal_procrustes

seeds = st.integers(0, 2**32 - 1)


def _random_case(seed: int, n: int, planar: bool) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    rng = np.random.default_rng(seed)
    R = Rotation.random(random_state=rng.integers(2**31)).as_matrix()
    t = rng.uniform(-800, 800, 3)
    pts = rng.uniform(-60, 60, (n, 3))
    if planar:  # planar fiducials: the case in which eq. 9 without the fix can return a reflection
        pts[:, 2] = 0.0
        pts = pts @ Rotation.random(random_state=rng.integers(2**31)).as_matrix().T
    s = np.linalg.svd(pts - pts.mean(0), compute_uv=False)
    assume(s[1] > 0.05 * s[0])  # well away from the refused (near-)collinear case
    return pts, pts @ R.T + t, np.column_stack([np.vstack([R, np.zeros(3)]), np.append(t, 1)])


@pytest.mark.timeout(60)
@settings(max_examples=60, deadline=None)
@given(seed=seeds, n=st.integers(3, 25), planar=st.booleans())
def test_recovers_random_rigid_transforms(seed: int, n: int, planar: bool) -> None:
    ndi, robot, T = _random_case(seed, n, planar)
    reg = register_points(ndi, robot)
    np.testing.assert_allclose(reg.transform, T, atol=1e-8)
    assert reg.fre_mm < 1e-8
    assert np.linalg.det(reg.rotation) == pytest.approx(1.0)
    assert reg.residuals_mm.shape == (n,) and reg.inliers.all()


@pytest.mark.timeout(60)
@settings(max_examples=60, deadline=None)
@given(seed=seeds, n=st.integers(3, 25), planar=st.booleans(), noise=st.floats(0.0, 3.0))
def test_agrees_with_scikit_surgerycore(seed: int, n: int, planar: bool, noise: float) -> None:
    ndi, robot, _ = _random_case(seed, n, planar)
    robot = robot + np.random.default_rng(seed + 1).normal(0, noise, robot.shape)
    reg = register_points(ndi, robot)
    R, t, fre = orthogonal_procrustes(robot, ndi)
    np.testing.assert_allclose(reg.rotation, R, atol=1e-7)
    np.testing.assert_allclose(reg.translation, t.ravel(), atol=1e-6)
    assert reg.fre_mm == pytest.approx(fre, rel=1e-6, abs=1e-9)
    np.testing.assert_allclose(np.sqrt(np.mean(reg.residuals_mm**2)), reg.fre_mm, rtol=1e-9)


@pytest.mark.timeout(10)
def test_reflection_fix_on_a_mirrored_set() -> None:
    # the robot points are a mirror image of the NDI points: plain eq. 9 (R = V U^T) returns det -1
    rng = np.random.default_rng(7)
    ndi = rng.uniform(-50, 50, (8, 3))
    robot = ndi * np.array([1.0, 1.0, -1.0])
    n_bar, u_bar = ndi.mean(0), robot.mean(0)
    U, _, Vt = np.linalg.svd((ndi - n_bar).T @ (robot - u_bar))
    assert np.linalg.det(Vt.T @ U.T) < 0  # the printed eq. 9 would give a reflection here
    R, _ = rigid_fit(ndi, robot)
    assert np.linalg.det(R) == pytest.approx(1.0)
    R_ref, _, _ = orthogonal_procrustes(robot, ndi)
    np.testing.assert_allclose(R, R_ref, atol=1e-9)


@pytest.mark.timeout(10)
@pytest.mark.parametrize(
    ("ndi", "robot", "match"),
    [
        (np.zeros((2, 3)), np.zeros((2, 3)), "at least 3"),
        (np.eye(3), np.eye(4)[:, :3], "unequal point counts"),
        ([[0, 0, 0], [1, 0, 0], [2, 0, 0], [3, 0, 0]], [[0, 0, 0], [0, 1, 0], [0, 2, 0], [0, 3, 0]], "collinear"),
        ([[0, 0, 0], [10, 0, 0], [20, 0.001, 0]], [[0, 0, 0], [10, 0, 0], [20, 0.001, 0]], "collinear"),
        (np.ones((4, 3)), np.ones((4, 3)), "coincide"),
        ([[0, 0, 0], [1, 0, 0], [0, np.nan, 0]], np.eye(3), "NaN"),
        (np.zeros((3, 2)), np.zeros((3, 2)), r"\(N, 3\)"),
    ],
)
def test_refuses_bad_point_sets(ndi: object, robot: object, match: str) -> None:
    with pytest.raises(RegistrationError, match=match):
        register_points(np.asarray(ndi, float), np.asarray(robot, float))


@pytest.mark.timeout(60)
def test_tre_estimate_matches_monte_carlo() -> None:
    """Fitzpatrick's TRE(FLE) prediction agrees with simulation within 10 %."""
    rng = np.random.default_rng(3)
    fid = np.array([[0, 0, 0], [80, 0, 0], [0, 60, 0], [0, 0, 40], [70, 50, 30], [20, 70, 10]], float)
    target = np.array([150.0, -40.0, 90.0])
    sigma = 0.5  # per axis -> FLE_rms = sigma * sqrt(3)
    errs = []
    for _ in range(3000):
        noisy = fid + rng.normal(0, sigma, fid.shape)
        R, t = rigid_fit(noisy, fid)  # noisy NDI -> true robot
        errs.append(np.linalg.norm(R @ target + t - target))
    mc = float(np.sqrt(np.mean(np.square(errs))))
    predicted = tre_from_fle(fid, sigma * np.sqrt(3), target)
    assert predicted == pytest.approx(mc, rel=0.1)
    reg = register_points(fid, fid, fle_rms_mm=sigma * np.sqrt(3))
    assert reg.tre_mm(target) == pytest.approx(predicted)
    assert not reg.fle_estimated


@pytest.mark.timeout(10)
def test_tre_agrees_with_scikit_surgerycore_on_axis_aligned_fiducials() -> None:
    # sksurgerycore 0.8.3 indexes eigenvector *rows*; on an axis-aligned set rows and columns coincide
    fid = np.array([[-40, 0, 0], [40, 0, 0], [0, -25, 0], [0, 25, 0], [0, 0, -10], [0, 0, 10]], float)
    target = np.array([[30.0, 80.0, -50.0]])
    ours = tre_from_fle(fid, 0.7, target[0])
    assert ours**2 == pytest.approx(compute_tre_from_fle(fid, 0.49, target), rel=1e-9)


@pytest.mark.timeout(10)
def test_fle_estimated_from_fre_without_given_fle() -> None:
    rng = np.random.default_rng(5)
    ndi = rng.uniform(-50, 50, (10, 3))
    reg = register_points(ndi, ndi + rng.normal(0, 0.3, ndi.shape))
    assert reg.fle_estimated
    assert reg.fle_rms_mm == pytest.approx(reg.fre_mm * np.sqrt(10 / 8))


@pytest.mark.timeout(30)
@settings(max_examples=25, deadline=None)
@given(seed=seeds, n_out=st.integers(1, 3))
def test_ransac_rejects_outliers(seed: int, n_out: int) -> None:
    rng = np.random.default_rng(seed)
    ndi, robot, T = _random_case(seed, 12, planar=False)
    robot = robot + rng.normal(0, 0.1, robot.shape)
    bad = rng.choice(12, n_out, replace=False)
    robot[bad] += rng.choice([-1, 1], (n_out, 3)) * rng.uniform(10, 30, (n_out, 3))
    reg = register_points(ndi, robot, ransac=RansacOptions(threshold_mm=1.5))
    assert set(np.flatnonzero(~reg.inliers)) == set(bad)
    np.testing.assert_allclose(reg.transform[:3, 3], T[:3, 3], atol=1.0)
    assert np.all(reg.residuals_mm[bad] > 5.0)
    plain = register_points(ndi, robot)
    assert plain.fre_mm > 3 * reg.fre_mm


@pytest.mark.timeout(10)
def test_ransac_refuses_when_nothing_agrees() -> None:
    rng = np.random.default_rng(1)
    with pytest.raises(RegistrationError, match="RANSAC"):
        register_points(
            rng.uniform(-50, 50, (6, 3)),
            rng.uniform(-50, 50, (6, 3)),
            ransac=RansacOptions(threshold_mm=0.01, min_inliers=4),
        )


@pytest.mark.timeout(30)
@settings(max_examples=40, deadline=None)
@given(seed=seeds)
def test_tre_estimate_is_invariant_under_rigid_motion(seed: int) -> None:
    # (scikit-surgerycore 0.8.3's compute_tre_from_fle is not: it reads eigenvector rows, not columns)
    rng = np.random.default_rng(seed)
    fid = rng.uniform(-60, 60, (6, 3))
    target = rng.uniform(-150, 150, 3)
    R = Rotation.random(random_state=rng.integers(2**31)).as_matrix()
    t = rng.uniform(-500, 500, 3)
    assert tre_from_fle(fid @ R.T + t, 0.5, R @ target + t) == pytest.approx(tre_from_fle(fid, 0.5, target), rel=1e-9)
