"""Commanding the scope's axis (paper 1 Fig. 8; docs/paper-notes.md F5): never above the allowed angular
speed V / L, and beyond k_2 no rotation that increases phi."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import assume, given, settings
from hypothesis import strategies as st
from raess.fixtures import EndoscopeState, HyperboloidFixture, HyperboloidGeometry, SpeedLaw
from raess.geometry import rotvec_to_matrix
from raess.tracking.orientation import (
    angular_allowed,
    angular_velocity,
    clamp_to_cone,
    constrain_angular,
    rotation_between,
)

vec = st.lists(st.floats(-1.0, 1.0), min_size=3, max_size=3).map(np.array)
N = np.array([0.0, 0.0, 1.0])
THETA = math.radians(30.0)


def fixture() -> HyperboloidFixture:
    return HyperboloidFixture(HyperboloidGeometry(np.zeros(3), N, 6.0, THETA, 40.0), SpeedLaw("linear", 20.0, 1.0))


@pytest.mark.timeout(30)
@settings(max_examples=200, deadline=None)
@given(a=vec, b=vec, allowed=st.floats(0.0, 1.0), tau=st.floats(0.02, 1.0))
def test_angular_velocity_turns_towards_the_goal_never_above_allowed(a, b, allowed: float, tau: float) -> None:
    assume(np.linalg.norm(a) > 0.1 and np.linalg.norm(b) > 0.1)
    w = angular_velocity(a, b, 0.008, allowed, tau)
    assert np.linalg.norm(w) <= allowed + 1e-12
    a1 = rotvec_to_matrix(w * 0.008) @ (a / np.linalg.norm(a))
    ang = float(np.linalg.norm(rotation_between(a, b)))
    assume(ang < math.pi - 0.01)
    assert np.linalg.norm(rotation_between(a1, b)) <= ang + 1e-9  # never away from the goal


@pytest.mark.timeout(30)
@settings(max_examples=200, deadline=None)
@given(tilt=st.floats(1.001, 1.5), w=vec, az=st.floats(0, 2 * math.pi))
def test_beyond_k2_no_rotation_increases_phi(tilt: float, w, az: float) -> None:
    side = np.array([math.cos(az), math.sin(az), 0.0])
    axis = rotvec_to_matrix(side * tilt * THETA) @ N
    s = EndoscopeState(np.array([0.0, 0.0, -5.0]), axis)
    allowed = angular_allowed(1.0, 200.0)
    got = constrain_angular(fixture(), s, w, allowed)
    assert np.linalg.norm(got) <= allowed + 1e-12
    phi0 = math.acos(axis @ N)
    phi1 = math.acos(np.clip((rotvec_to_matrix(got * 1e-3) @ axis) @ N, -1, 1))
    assert phi1 <= phi0 + 1e-9


@pytest.mark.timeout(10)
def test_allowed_angular_speed_is_the_speed_law_over_the_scope_length() -> None:
    assert angular_allowed(20.0, 200.0) == pytest.approx(0.1)
    assert angular_allowed(1.0, 200.0) == pytest.approx(0.005)
    with pytest.raises(ValueError, match="lever"):
        angular_allowed(1.0, 0.0)
    inside = clamp_to_cone(rotvec_to_matrix(np.array([0.3, 0, 0])) @ N, N, 0.5)
    np.testing.assert_allclose(inside, rotvec_to_matrix(np.array([0.3, 0, 0])) @ N)
    out = clamp_to_cone(rotvec_to_matrix(np.array([0.9, 0, 0])) @ N, N, 0.5)
    assert math.acos(out @ N) == pytest.approx(0.5)


@pytest.mark.timeout(30)
def test_tilting_by_the_law_stops_at_k2() -> None:
    """Integrate the command (the loop's law) against a goal at 1.6 theta: phi ends at theta k2."""
    fx, axis, dt = fixture(), N.copy(), 0.008
    goal = rotvec_to_matrix(np.array([1.6 * THETA, 0, 0])) @ N
    tip = np.array([0.0, 0.0, -5.0])
    for _ in range(int(30 / dt)):
        s = EndoscopeState(tip, axis)
        allowed = angular_allowed(fx.limit(s).speed_mm_s, 200.0)
        w = constrain_angular(fx, s, angular_velocity(axis, goal, dt, allowed, 0.1), allowed)
        axis = rotvec_to_matrix(w * dt) @ axis
    phi = math.acos(axis @ N)
    assert THETA * 0.99 < phi <= THETA * (1 + 1e-3)
