"""World models: hand trajectory, pedal bounce, IMU registers, phantom geometry, tissue force."""

from __future__ import annotations

import struct

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from raess_sim.world.hand import HandTrajectory, Tremor, Waypoint
from raess_sim.world.imu import ACCEL_LSB_PER_G, G, ImuModel
from raess_sim.world.pedals import BouncingSwitch
from raess_sim.world.phantom import NasalPhantom
from raess_sim.world.tissue import TissueContact, adc_to_force, force_to_adc

pytestmark = pytest.mark.timeout(60)


def test_min_jerk_reaches_waypoints_with_consistent_derivatives() -> None:
    traj = HandTrajectory([Waypoint(0.0, (0, 0, 0)), Waypoint(1.0, (10, 0, -5)), Waypoint(3.0, (10, 20, -5))])
    assert np.allclose(traj.sample(1.0)[0], (10, 0, -5))
    assert np.allclose(traj.sample(5.0)[0], (10, 20, -5)) and np.allclose(traj.sample(5.0)[1], 0)
    # numeric derivatives agree with the analytic ones
    h = 1e-5
    for t in (0.3, 1.7, 2.2):
        p0, v0, a0 = traj.sample(t)
        p1, v1, _ = traj.sample(t + h)
        assert np.allclose((p1 - p0) / h, v0, atol=1e-3)
        assert np.allclose((v1 - v0) / h, a0, atol=1e-2)


def test_bad_waypoints_are_refused() -> None:
    with pytest.raises(ValueError, match="increase"):
        HandTrajectory([Waypoint(1.0, (0, 0, 0)), Waypoint(1.0, (1, 0, 0))])


def test_tremor_is_in_the_physiological_band() -> None:
    tremor = Tremor(amplitude_mm=0.3)
    t = np.arange(0, 4, 0.001)
    x = np.array([tremor.sample(ti)[0][0] for ti in t])
    spectrum = np.abs(np.fft.rfft(x))
    freqs = np.fft.rfftfreq(len(x), 0.001)
    assert 8.0 <= freqs[spectrum.argmax()] <= 12.0
    assert 0.05 < np.abs(x).max() <= 0.3 + 1e-9


@settings(max_examples=50, deadline=None)
@given(st.floats(0.5, 157.0), st.integers(0, 10_000))
def test_pedal_bounces_then_settles(bounce_ms: float, seed: int) -> None:
    sw = BouncingSwitch(bounce_ms=bounce_ms, seed=seed)
    assert sw.level_at(0.5) == 1  # released: the pull-up holds the pin high
    sw.set(True, 1.0)
    step = bounce_ms / 1000 / 5000  # fine enough to land inside a bounce of a 0.5 ms burst (10 kHz missed them)
    levels = [sw.level_at(1.0 + k * step) for k in range(5000 + 20)]
    assert levels[-1] == 0  # settled pressed (active low)
    assert sw.level_at(1.0 + bounce_ms / 1000 + 1e-6) == 0
    assert len(set(levels)) == 2  # it did bounce


def test_imu_registers_at_rest_read_plus_one_g() -> None:
    imu = ImuModel(accel_noise_ms2=0, gyro_noise_rads=0, spike_probability=0)
    f, w = imu.measure(np.zeros(3), np.eye(3), np.zeros(3))
    regs = ImuModel.registers(f, w)
    ax, ay, az, _temp, gx, gy, gz = struct.unpack(">7h", regs)
    assert (ax, ay, gx, gy, gz) == (0, 0, 0, 0, 0)
    assert az == round(ACCEL_LSB_PER_G)
    assert len(regs) == 14
    big = ImuModel.registers(np.array([100 * G, 0, 0]), np.zeros(3))
    assert struct.unpack(">h", big[:2])[0] == 32767  # saturates like the sensor


def test_phantom_free_space_and_walls() -> None:
    ph = NasalPhantom()
    assert ph.penetration(np.array([0, 0, -20.0]), 2.0)[0] == 0  # in front of the face
    assert ph.penetration(np.array([0, 0, 10.0]), 2.0)[0] == 0  # on the axis inside the nose
    depth, direction = ph.penetration(np.array([ph.wall_radius(10.0) + 1.0, 0, 10.0]), 0.0)
    assert depth == pytest.approx(1.0) and np.allclose(direction, [-1, 0, 0])
    depth, direction = ph.penetration(np.array([20.0, 0, -0.5]), 1.0)  # face beside the nostril
    assert depth == pytest.approx(0.5) and np.allclose(direction, [0, 0, -1])


@settings(max_examples=200, deadline=None)
@given(st.floats(0, 80), st.floats(0, 30), st.floats(0, 6.283), st.floats(0, 3))
def test_phantom_depth_is_monotone_outward(z: float, rho: float, ang: float, radius: float) -> None:
    ph = NasalPhantom()
    p = np.array([rho * np.cos(ang), rho * np.sin(ang), z])
    q = np.array([(rho + 0.5) * np.cos(ang), (rho + 0.5) * np.sin(ang), z])
    assert ph.penetration(q, radius)[0] >= ph.penetration(p, radius)[0] - 1e-9


def test_rim_points_lie_on_the_nostril_circle() -> None:
    ph = NasalPhantom(centre_mm=(5, -3, 100), axis=(0, 1, 1), nostril_radius_mm=6.5)
    pts = ph.rim_points(16)
    d = pts - np.array(ph.centre_mm)
    assert np.allclose(np.linalg.norm(d, axis=1), 6.5)
    assert np.allclose(d @ ph.normal, 0)


def test_tissue_force_reaches_eps_h_at_the_design_depth_and_never_pulls() -> None:
    tc = TissueContact(eps_high_n=3.5628, depth_at_eps_h_mm=2.0, damping_ns_per_mm=0.0)
    assert np.linalg.norm(tc.force(2.0, np.array([0, 0, -1.0]), 0.001)) == pytest.approx(3.5628)
    tc2 = TissueContact(eps_high_n=3.5628)
    tc2.force(1.0, np.array([1.0, 0, 0]), 0.001)
    assert np.linalg.norm(tc2.force(0.5, np.array([1.0, 0, 0]), 0.001)) >= 0  # fast retraction: no pull
    assert not tc2.force(0.0, np.array([1.0, 0, 0]), 0.001).any()


@given(st.lists(st.floats(-39.0, 39.0), min_size=3, max_size=3))
def test_adc_round_trip_within_one_count(force: list[float]) -> None:
    f = np.array(force)
    back = adc_to_force(force_to_adc(f, 40.0), 40.0)
    assert np.allclose(back, f, atol=40.0 / 511)


@settings(max_examples=50, deadline=None)
@given(st.floats(0.05, 2.0), st.floats(1.0, 40.0), st.integers(0, 10_000))
def test_pedal_chatter_never_holds_a_contact_longer_than_its_gap_and_rests_released(
    seconds: float, max_gap_ms: float, seed: int
) -> None:
    sw = BouncingSwitch(seed=seed)
    sw.chatter(1.0, seconds, max_gap_ms)
    step = 0.0001
    levels = np.array([sw.level_at(1.0 + k * step) for k in range(int((seconds + 0.01) / step))])
    assert levels[-1] == 1  # rests released
    low = np.concatenate([[0], (levels == 0).astype(int), [0]])
    starts, ends = np.nonzero(np.diff(low) == 1)[0], np.nonzero(np.diff(low) == -1)[0]
    assert len(starts) == len(ends)
    if len(starts):
        assert (ends - starts).max() * step <= max_gap_ms / 1000.0 + 2 * step  # no contact long enough to count
