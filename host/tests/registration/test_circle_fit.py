"""Nostril circle fit (paper 1 eq. 1): recovery under noise, a bound that shrinks with more points, refusals."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from raess.registration.circle_fit import CircleFitError, fit_circle
from scipy.spatial.transform import Rotation


def _circle(seed: int, n: int, sigma: float) -> tuple[np.ndarray, np.ndarray, float, np.ndarray]:
    rng = np.random.default_rng(seed)
    R = Rotation.random(random_state=rng.integers(2**31)).as_matrix()
    centre = rng.uniform(-300, 300, 3)
    r0 = rng.uniform(5.0, 12.0)  # nostril radius, mm
    t = rng.uniform(0, 2 * np.pi, n)
    pts = np.column_stack([r0 * np.cos(t), r0 * np.sin(t), np.zeros(n)]) @ R.T + centre
    return pts + rng.normal(0, sigma, pts.shape), centre, r0, R[:, 2]


@pytest.mark.timeout(60)
@settings(max_examples=80, deadline=None, derandomize=True)
@given(seed=st.integers(0, 2**32 - 1), n=st.integers(8, 200), sigma=st.floats(0.01, 0.5))
def test_recovers_circle_within_a_bound_shrinking_with_n(seed: int, n: int, sigma: float) -> None:
    pts, centre, r0, normal = _circle(seed, n, sigma)
    fit = fit_circle(pts, normal)
    bound = sigma / np.sqrt(n)  # statistical error of a full-circle fit scales as sigma / sqrt(n)
    assert np.linalg.norm(fit.center_mm - centre) < 12 * bound
    assert abs(fit.radius_mm - r0) < 8 * bound
    assert np.degrees(np.arccos(min(1.0, fit.normal @ normal))) < np.degrees(10 * bound / r0)
    assert fit.normal @ normal > 0  # oriented into the nose
    assert fit.rms_mm == pytest.approx(np.sqrt(fit.plane_rms_mm**2 + fit.circle_rms_mm**2))
    assert fit.rms_mm < 3 * sigma


@pytest.mark.timeout(60)
def test_error_shrinks_as_one_over_sqrt_n() -> None:
    def rms_centre_error(n: int) -> float:
        errs = [
            np.linalg.norm(fit_circle(p, nrm).center_mm - c)
            for p, c, _, nrm in (_circle(s, n, 0.3) for s in range(200))
        ]
        return float(np.sqrt(np.mean(np.square(errs))))

    e16, e256 = rms_centre_error(16), rms_centre_error(256)
    assert e256 < e16
    assert e256 / e16 == pytest.approx(0.25, rel=0.3)  # sqrt(16 / 256)


@pytest.mark.timeout(10)
def test_exact_circle_and_residuals() -> None:
    t = np.linspace(0, 2 * np.pi, 12, endpoint=False)
    pts = np.column_stack([7 * np.cos(t), 7 * np.sin(t), np.zeros(12)]) + np.array([10.0, 20, 30])
    pts[0, 2] += 0.5  # one point off the plane: its plane residual shows it
    fit = fit_circle(pts, [0, 0, -1])
    assert fit.radius_mm == pytest.approx(7.0, abs=0.05)
    np.testing.assert_allclose(fit.normal, [0, 0, -1], atol=0.05)  # flipped to the given inward side
    assert np.argmax(np.abs(fit.plane_residuals_mm)) == 0
    assert fit.circle_residuals_mm.shape == (12,)


@pytest.mark.timeout(10)
@pytest.mark.parametrize(
    ("pts", "hint", "match"),
    [
        (np.zeros((2, 3)), [0, 0, 1], "at least 3"),
        ([[0, 0, 0], [1, 0, 0], [2, 0, 0], [3, 0, 0]], [0, 0, 1], "collinear"),
        (np.ones((5, 3)), [0, 0, 1], "coincide"),
        ([[5, 0, 0], [0, 5, 0], [-5, 0, 0], [0, -5, 0]], [1, 0, 0], "which side"),
        ([[5, 0, 0], [0, 5, 0], [-5, 0, 0], [0, -5, 0]], [0, 0, 0], "non-zero"),
        ([[5, 0, 0], [0, np.inf, 0], [-5, 0, 0]], [0, 0, 1], "NaN or infinite"),
    ],
)
def test_refuses_bad_input(pts: object, hint: object, match: str) -> None:
    with pytest.raises(CircleFitError, match=match):
        fit_circle(np.asarray(pts, float), np.asarray(hint, float))
