"""The transform chain of paper 1 eq. 11 (reference, endoscope and instrument markers)."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from raess.registration.chain import TrackerChain, tool_tip_and_axis
from raess.registration.paired_point import register_points
from raess.registration.transforms import apply, invert, make_transform
from scipy.spatial.transform import Rotation


def _pose(rng: np.random.Generator, scale: float) -> np.ndarray:
    return make_transform(Rotation.random(random_state=rng.integers(2**31)).as_matrix(), rng.uniform(-scale, scale, 3))


@pytest.mark.timeout(30)
@settings(max_examples=40, deadline=None)
@given(seed=st.integers(0, 2**32 - 1))
def test_instrument_in_base_is_independent_of_camera_motion(seed: int) -> None:
    rng = np.random.default_rng(seed)
    T_base_ref, T_base_instr, T_tcp_marker, T_base_tcp = (_pose(rng, s) for s in (500, 500, 50, 500))
    chain = TrackerChain(T_base_ref, T_tcp_marker)
    for _ in range(3):  # wherever the camera is
        T_base_ndi = _pose(rng, 2000)
        T_ndi_ref = invert(T_base_ndi) @ T_base_ref
        T_ndi_instr = invert(T_base_ndi) @ T_base_instr
        T_ndi_scope = invert(T_base_ndi) @ T_base_tcp @ T_tcp_marker
        np.testing.assert_allclose(chain.instrument_in_base(T_ndi_ref, T_ndi_instr), T_base_instr, atol=1e-8)
        np.testing.assert_allclose(chain.tcp_from_tracker(T_ndi_ref, T_ndi_scope), T_base_tcp, atol=1e-8)
        dt, dr = chain.tcp_disagreement(T_base_tcp, T_ndi_ref, T_ndi_scope)
        assert dt < 1e-8 and dr < 1e-5


@pytest.mark.timeout(10)
def test_registration_in_reference_coordinates_feeds_the_chain() -> None:
    rng = np.random.default_rng(2)
    T_base_ref, T_base_ndi = _pose(rng, 500), _pose(rng, 1500)
    T_ndi_ref = invert(T_base_ndi) @ T_base_ref
    fid_base = rng.uniform(-80, 80, (6, 3)) + np.array([400.0, 0, 200])
    fid_ndi = apply(invert(T_base_ndi), fid_base)
    reg = register_points(apply(invert(T_ndi_ref), fid_ndi), fid_base)  # points in reference-marker coordinates
    np.testing.assert_allclose(reg.transform, T_base_ref, atol=1e-8)
    T_base_instr = _pose(rng, 300)
    chain = TrackerChain(reg.transform)
    got = chain.instrument_in_base(T_ndi_ref, invert(T_base_ndi) @ T_base_instr)
    np.testing.assert_allclose(got, T_base_instr, atol=1e-8)


@pytest.mark.timeout(10)
def test_tool_tip_and_axis_and_errors() -> None:
    T = make_transform(Rotation.from_euler("x", 90, degrees=True).as_matrix(), [1, 2, 3])
    tip, axis = tool_tip_and_axis(T, [0, 0, 100], [0, 0, 2])
    np.testing.assert_allclose(tip, [1, -98, 3], atol=1e-9)
    np.testing.assert_allclose(axis, [0, -1, 0], atol=1e-9)
    with pytest.raises(ValueError, match="non-zero"):
        tool_tip_and_axis(T, [0, 0, 0], [0, 0, 0])
    with pytest.raises(ValueError, match="no marker-to-TCP"):
        TrackerChain(np.eye(4)).tcp_from_tracker(np.eye(4), np.eye(4))
    with pytest.raises(ValueError, match="4x4"):
        TrackerChain(np.eye(3))
