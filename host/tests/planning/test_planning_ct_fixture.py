"""The clearance field as a forbidden virtual fixture in the fixtures interface."""

from __future__ import annotations

import itertools

import numpy as np
import pytest
from ct_samples import tube_phantom
from raess.fixtures.base import EndoscopeState, Fixture, FixtureSet, SpeedLimit
from raess.planning.clearance import clearance_field
from raess.planning.ct_fixture import CTFixture
from raess.planning.grid import build_grid
from raess.planning.volume import Volume


@pytest.fixture(scope="module")
def setup():
    hu, s, _ = tube_phantom(bend=False, radius_vox=8)
    v = Volume(hu, (0.5, 0.5, 1.0))
    g = build_grid(v, s[::-1])
    c = clearance_field(g.airway, v.spacing_zyx)
    T = np.eye(4)
    a = np.deg2rad(30)
    T[:3, :3] = [[np.cos(a), -np.sin(a), 0], [np.sin(a), np.cos(a), 0], [0, 0, 1]]
    T[:3, 3] = [200.0, -30.0, 10.0]
    return v, c, T


def robot_point(T: np.ndarray, ct_mm) -> np.ndarray:
    return T[:3, :3] @ np.asarray(ct_mm, float) + T[:3, 3]


def state(T, ct_mm) -> EndoscopeState:
    return EndoscopeState(tip_mm=robot_point(T, ct_mm), axis=np.array([0.0, 0.0, 1.0]))


@pytest.mark.timeout(30)
def test_speed_falls_to_zero_at_the_scope_radius(setup) -> None:
    v, c, T = setup
    f = CTFixture(v, c, T, scope_diameter_mm=2.0, buffer_mm=1.5, v0_mm_s=20.0)
    assert isinstance(f, Fixture)
    centre = np.array([24 * 0.5, 24 * 0.5, 20.0])  # tube axis (x, y) = (24, 24) voxels, radius 8 voxels = 4 mm
    speeds = []
    for off in np.linspace(0.0, 4.0, 41):  # walk from the axis to the wall along x
        lim = f.limit(state(T, centre + np.array([off, 0, 0])))
        assert isinstance(lim, SpeedLimit) and lim.source == "ct" and lim.speed_mm_s >= 0
        speeds.append(lim.speed_mm_s)
    assert speeds[0] == 20.0 and f.limit(state(T, centre)).layer == "safe"
    assert all(a >= b - 1e-9 for a, b in itertools.pairwise(speeds)), "speed must fall towards the wall"
    near = f.limit(state(T, centre + np.array([2.3, 0, 0])))  # clearance ~1.8 mm: in the buffer above R = 1
    assert near.layer == "buffer" and 0 < near.speed_mm_s < 20
    touching = f.limit(state(T, centre + np.array([3.2, 0, 0])))  # clearance < R
    assert touching.layer == "danger" and touching.speed_mm_s == 0.0
    assert f.limit(state(T, [-50.0, 0, 0])).layer == "inactive"


@pytest.mark.timeout(30)
def test_constrain_removes_motion_into_the_tissue_and_composes(setup) -> None:
    v, c, T = setup
    f = CTFixture(v, c, T, scope_diameter_mm=2.0)
    st = state(T, np.array([12.0 + 3.3, 12.0, 20.0]))  # against the +x wall
    out_ct = np.array([1.0, 0.0, 0.0])  # towards the wall in CT
    v_in = T[:3, :3] @ (5 * out_ct + [0, 0, 3.0])
    v_ok = f.constrain(st, v_in)
    assert (T[:3, :3].T @ v_ok)[0] == pytest.approx(0.0, abs=0.2)  # the wall-ward part removed
    assert (T[:3, :3].T @ v_ok)[2] == pytest.approx(3.0, abs=0.3)  # sliding along it kept
    away = T[:3, :3] @ -out_ct
    np.testing.assert_allclose(f.constrain(st, away), away)
    ev = FixtureSet([f]).evaluate(st)
    assert ev.limit.speed_mm_s == 0.0 and ev.limit.source == "ct"


@pytest.mark.timeout(30)
def test_bad_inputs(setup) -> None:
    v, c, T = setup
    with pytest.raises(ValueError, match="not a proper rotation"):
        CTFixture(v, c, np.diag([2.0, 1, 1, 1]), 2.0)
    with pytest.raises(ValueError, match="clearance shape"):
        CTFixture(v, c[:-1], T, 2.0)
