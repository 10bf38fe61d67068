"""The follow policy's scope axis inside the hyperboloid (docs/paper-notes.md F6): the shaft pivots in the
nostril, so the axis-line constraint (paper 1 Table 1, d_0 <= R_0) holds by construction, within the
orientation constraint's free layer, and the axis never jumps."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import assume, given, settings
from hypothesis import strategies as st
from raess.fixtures import EndoscopeState, HyperboloidFixture, HyperboloidGeometry, SpeedLaw
from raess.tracking.approach import ApproachLaw
from raess.tracking.dead_zone import BandPassGate
from raess.tracking.orientation import rotation_between
from raess.tracking.policy import FollowPolicy
from raess.tracking.target import Strategy

pytestmark = pytest.mark.timeout(60)
CENTRE = np.array([-487.0, -109.0, 201.0])
N = np.array([0.0, 0.0, -1.0])  # into the nose (the scenario's nostril faces +z)
TILT = math.radians(24.0)
point = st.tuples(st.floats(-30, 30), st.floats(-30, 30), st.floats(-60, 60)).map(np.array)


def policy(pivot: bool = True) -> FollowPolicy:
    return FollowPolicy(Strategy(10.0, 45.0), BandPassGate(0.5, 30.0), 0.008, CENTRE, N, ApproachLaw(0.1, 20.0),
                        pivot=pivot, max_tilt_rad=TILT)  # fmt: skip


def axis_for(target: np.ndarray, pivot: bool = True) -> np.ndarray | None:
    p = policy(pivot)
    p.last_target = CENTRE + target
    return p.target_axis()


def _tilt(a: np.ndarray) -> float:
    return float(np.linalg.norm(rotation_between(N, a)))


def _d0(target: np.ndarray, a: np.ndarray) -> float:
    """Where the axis line through the target crosses the nostril plane, from the centre (mm)."""
    return float(np.linalg.norm(target - (target @ N) / (a @ N) * a))


def test_no_axis_without_pivot_or_before_a_target() -> None:
    assert axis_for(np.array([1.0, 2.0, -20.0]), pivot=False) is None
    assert policy().target_axis() is None


@settings(max_examples=300, deadline=None)
@given(target=point)
def test_the_axis_stays_in_the_orientation_constraints_free_layer(target: np.ndarray) -> None:
    a = axis_for(target)
    assert a is not None and abs(np.linalg.norm(a) - 1) < 1e-9
    assert _tilt(a) <= TILT + 1e-9


@settings(max_examples=300, deadline=None)
@given(depth=st.floats(10.0, 60.0), side=st.sampled_from([-1.0, 1.0]), tilt=st.floats(0.0, 0.99),
       azimuth=st.floats(0.0, 2 * math.pi))  # fmt: skip
def test_away_from_the_nostril_plane_the_axis_line_passes_through_the_centre(
    depth: float, side: float, tilt: float, azimuth: float
) -> None:
    r = depth * math.tan(tilt * TILT)  # inside the free layer's cone: not clamped
    target = side * depth * N + r * np.array([math.cos(azimuth), math.sin(azimuth), 0.0])
    a = axis_for(target)
    assert a is not None and _d0(target, a) < 1e-6


@settings(max_examples=300, deadline=None)
@given(target=point)
def test_near_the_plane_the_crossing_is_no_farther_out_than_the_target(target: np.ndarray) -> None:
    depth = float(target @ N)
    radial = float(np.linalg.norm(target - depth * N))
    a = axis_for(target)
    assume(a is not None and _tilt(a) < TILT - 1e-6)  # unclamped
    assert _d0(target, a) <= radial + 1e-9


@settings(max_examples=300, deadline=None)
@given(target=point, step=st.tuples(st.floats(-1, 1), st.floats(-1, 1), st.floats(-1, 1)).map(np.array))
def test_the_axis_never_jumps(target: np.ndarray, step: np.ndarray) -> None:
    """Continuous in the target (across the nostril plane too): at most 0.6 rad per mm of target motion
    (radial / blend^2 at the plane, 42 mm / (10 mm)^2 here)."""
    step = step * 0.05
    a, b = axis_for(target), axis_for(target + step)
    assert a is not None and b is not None
    assert float(np.linalg.norm(rotation_between(a, b))) <= 0.6 * float(np.linalg.norm(step)) + 1e-9


def test_a_deep_off_axis_target_keeps_every_constraint_in_the_free_layer() -> None:
    """The reason for pivoting (Fig. 12): the tip 20 mm deep and 4 mm off the axis, the axis through the
    nostril -- position, orientation and axis-line all below k_1 (with the nasal axis kept instead, the
    axis-line ratio would be 4 / R_0 > k_1)."""
    g = HyperboloidGeometry(CENTRE, N, 4.5, math.radians(30.0), 40.0)
    fx = HyperboloidFixture(g, SpeedLaw("linear", 20.0, 1.0))
    target = np.array([4.0, 0.0, -20.0])
    a = axis_for(target)
    assert a is not None
    ks = {lim.source: lim.ratio for lim in fx.constraint_limits(EndoscopeState(CENTRE + target, a, np.zeros(3)))}
    assert max(ks.values()) <= 0.8, ks
    kept = fx.constraint_limits(EndoscopeState(CENTRE + target, N, np.zeros(3)))
    assert max(lim.ratio for lim in kept) > 0.8


@settings(max_examples=300, deadline=None)
@given(target=point)
def test_the_target_is_kept_in_the_position_constraints_free_layer(target: np.ndarray) -> None:
    """A Table 3 target beyond k_1 R(z) is moved radially onto it (same height); inside, or beyond Z_lim
    where the hyperboloid does not constrain, it is left alone (F6)."""
    g = HyperboloidGeometry(CENTRE, N, 4.5, math.radians(30.0), 40.0)
    p = policy()
    p.fixture, p.fixture_k = g, 0.8
    t = CENTRE + target
    out = p._into_fixture(t)
    z = g.height(t)
    r = float(np.linalg.norm(target - z * N))
    if not g.in_scope(t) or r <= 0.8 * g.radius_at(z):
        assert np.array_equal(out, t)
    else:
        assert abs(g.height(out) - z) < 1e-9
        assert abs(float(np.linalg.norm(out - CENTRE - z * N)) - 0.8 * g.radius_at(z)) < 1e-9
        assert p._into_fixture(out) is out or np.allclose(p._into_fixture(out), out)
    p.pivot = False
    assert np.array_equal(p._into_fixture(t), t)  # without the hyperboloid the Table 3 target stands
