"""The SO(3) maps and 3-vector helpers the loop uses every cycle agree with scipy's and numpy's, including near 0
and near pi."""

from __future__ import annotations

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st
from raess.geometry import cross, finite3, matrix_to_rotvec, norm3, rotvec_to_matrix
from scipy.spatial.transform import Rotation

unit = st.tuples(*[st.floats(-1, 1)] * 3).map(np.array).filter(lambda v: np.linalg.norm(v) > 1e-3)
angle = st.one_of(st.floats(0.0, np.pi), st.floats(0.0, 1e-8), st.floats(np.pi - 1e-6, np.pi))


@settings(max_examples=400, deadline=None)
@given(unit, angle)
def test_the_maps_agree_with_scipy_and_invert_each_other(axis: np.ndarray, theta: float) -> None:
    rv = axis / np.linalg.norm(axis) * theta
    m = rotvec_to_matrix(rv)
    assert np.allclose(m, Rotation.from_rotvec(rv).as_matrix(), atol=1e-12)
    back = matrix_to_rotvec(m)
    assert np.allclose(rotvec_to_matrix(back), m, atol=1e-9)
    assert np.linalg.norm(back) <= np.pi + 1e-12
    if theta < np.pi - 1e-3:  # away from pi the vector itself is unique
        assert np.allclose(back, rv, atol=1e-9)
        assert np.allclose(back, Rotation.from_matrix(m).as_rotvec(), atol=1e-9)


vec = st.tuples(*[st.floats(-1e3, 1e3)] * 3).map(np.array)


@given(vec, vec)
def test_cross_is_numpys(a: np.ndarray, b: np.ndarray) -> None:
    assert np.allclose(cross(a, b), np.cross(a, b), rtol=1e-12, atol=1e-9)


any_float = st.floats(allow_nan=True, allow_infinity=True)


@given(vec)
def test_norm3_is_numpys(v: np.ndarray) -> None:
    # atol: numpy squares the components, which underflows below ~1e-154; hypot does not
    assert np.isclose(norm3(v), np.linalg.norm(v), rtol=1e-14, atol=1e-150)
    assert norm3(v.tolist()) == norm3(v)


@given(st.tuples(any_float, any_float, any_float).map(np.array))
def test_finite3_is_numpys(v: np.ndarray) -> None:
    assert finite3(v) == bool(np.all(np.isfinite(v)))
