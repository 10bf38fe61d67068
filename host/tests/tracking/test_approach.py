"""The piecewise exponential approach law: clipped to the fixtures' allowed speed, never overshooting."""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from raess.config import load_config
from raess.fixtures import EndoscopeState, ForceZone, build_fixtures
from raess.registration.circle_fit import fit_circle
from raess.tracking.approach import ApproachLaw, approach_speed, approach_velocity

errors = st.lists(st.floats(-100.0, 100.0), min_size=3, max_size=3).map(np.array)


@pytest.mark.timeout(30)
@settings(max_examples=300, deadline=None)
@given(
    e=errors,
    dt=st.floats(0.001, 0.1),
    allowed=st.floats(0.0, 50.0),
    tau=st.floats(0.02, 2.0),
    vmax=st.floats(0.0, 50.0),
)
def test_never_above_allowed_nor_overshooting(e, dt: float, allowed: float, tau: float, vmax: float) -> None:
    law = ApproachLaw(tau, vmax, 0.05)
    v = approach_velocity(e, dt, allowed, law)
    speed = float(np.linalg.norm(v))
    assert speed <= min(allowed, vmax) + 1e-9
    assert speed * dt <= np.linalg.norm(e) + 1e-9  # one step never passes the target
    if speed > 0:
        assert v @ e > 0  # towards the target
        np.testing.assert_allclose(np.cross(v, e), 0, atol=1e-6 * max(1, np.linalg.norm(e)) * speed)


@pytest.mark.timeout(10)
def test_pieces() -> None:
    law = ApproachLaw(time_constant_s=0.2, v_max_mm_s=20.0, tolerance_mm=0.1)
    assert approach_speed(0.05, 0.008, 20, law) == 0.0  # at the target
    d, dt = 1.0, 0.008  # exponential piece: leaves d * exp(-dt / tau) after one step
    s = approach_speed(d, dt, 20, law)
    assert d - s * dt == pytest.approx(d * math.exp(-dt / 0.2))
    assert approach_speed(100.0, dt, 20, law) == 20.0  # saturated at v_max
    assert approach_speed(100.0, dt, 1.0, law) == 1.0  # saturated at the fixtures' allowed speed
    assert approach_speed(100.0, dt, math.inf, law) == 20.0
    speeds = [approach_speed(x, dt, 20, law) for x in np.linspace(0.11, 10, 50)]
    assert all(b >= a for a, b in itertools.pairwise(speeds))  # monotone in the error


@pytest.mark.timeout(10)
def test_bad_input_is_named() -> None:
    with pytest.raises(ValueError, match="dt must be positive"):
        approach_velocity(np.ones(3), 0.0, 10)
    with pytest.raises(ValueError, match="allowed speed"):
        approach_velocity(np.ones(3), 0.01, -1)
    with pytest.raises(ValueError, match="finite 3-vector"):
        approach_velocity([np.nan, 0, 0], 0.01, 10)
    with pytest.raises(ValueError, match="time_constant_s"):
        ApproachLaw(time_constant_s=0)


@pytest.mark.timeout(30)
@settings(max_examples=60, deadline=None)
@given(e=errors, x=st.floats(-15, 15), z=st.floats(-50, 50), zone=st.sampled_from(list(ForceZone)))
def test_commanded_speed_within_the_fixture_set(e, x: float, z: float, zone) -> None:
    t = np.linspace(0, 2 * np.pi, 12, endpoint=False)
    circle = fit_circle(np.column_stack([6 * np.cos(t), 6 * np.sin(t), np.zeros(12)]), [0, 0, 1])
    fs = build_fixtures(load_config(), circle, force_zone=zone)
    s = EndoscopeState(np.array([x, 0.0, z]), np.array([0.0, 0.0, 1.0]))
    allowed = fs.evaluate(s).limit.speed_mm_s
    v = fs.constrain(s, approach_velocity(e, 0.008, allowed))
    assert np.linalg.norm(v) <= allowed + 1e-9
