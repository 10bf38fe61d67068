"""The servo model (no network): limits are never exceeded, lag and repeatability are realistic."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as hs
from raess_sim.ur5.controller import CMD_SERVOJ, CMD_SERVOL, CMD_SPEEDL, URController
from raess_sim.ur5.kinematics import Q_MAX, Q_MIN, QD_MAX, QDD_MAX


def _controller(version: tuple[int, int, int, int] = (3, 15, 7, 0), noise: float = 0.0) -> URController:
    c = URController(version, noise_std_rad=noise, seed=1)
    assert c.start_program(0)
    return c


def _command(c: URController, cmd: int, doubles: list[float]) -> None:
    values: dict[str, object] = {"input_int_register_0": cmd}
    values.update({f"input_double_register_{i}": v for i, v in enumerate(doubles)})
    c.write_inputs(values)


@pytest.mark.timeout(120)
@settings(max_examples=40, deadline=None)
@given(
    hs.lists(hs.floats(-2 * math.pi, 2 * math.pi), min_size=6, max_size=6),
    hs.floats(0.0, 0.3),
    hs.floats(50, 3000),
    hs.sampled_from([(3, 15, 7, 0), (5, 11, 1, 0)]),
)
def test_servo_never_exceeds_joint_limits(target: list[float], lookahead: float, gain: float, version) -> None:
    c = _controller(version)
    _command(c, CMD_SERVOJ, [*target, 0.0, 0.0, c.dt, lookahead, gain])
    qd_prev = c.motion.qd.copy()
    for _ in range(int(1.5 / c.dt)):
        c.tick()
        m = c.motion
        assert np.all(np.abs(m.qd) <= QD_MAX + 1e-9)
        assert np.all(np.abs(m.qd - qd_prev) <= QDD_MAX * c.dt + 1e-9) or c.protective
        assert np.all(m.q <= Q_MAX + 1e-12) and np.all(m.q >= Q_MIN - 1e-12)
        qd_prev = m.qd.copy()


@pytest.mark.timeout(60)
def test_servo_lag_follows_lookahead_and_settles() -> None:
    c = _controller()
    q0 = c.motion.q.copy()
    target = q0 + np.array([0.05, 0, 0, 0, 0, 0])
    _command(c, CMD_SERVOJ, [*target, 0, 0, c.dt, 0.1, 300])
    reached_63 = None
    for k in range(int(1.0 / c.dt)):
        c.tick()
        if reached_63 is None and c.motion.q[0] - q0[0] >= 0.05 * (1 - math.exp(-1)):
            reached_63 = (k + 1) * c.dt
    assert reached_63 is not None
    # first-order lookahead filter (0.1 s) plus the 10 ms gain loop
    assert 0.09 <= reached_63 <= 0.14
    assert c.motion.q[0] == pytest.approx(target[0], abs=1e-4)


@pytest.mark.timeout(60)
def test_servol_reaches_pose_with_repeatability_noise() -> None:
    c = _controller(noise=2.5e-5)
    pose = c.kin.fk(c.motion.q)
    pose[0] += 0.03
    pose[2] -= 0.02
    _command(c, CMD_SERVOL, [*pose, 0, 0, c.dt, 0.05, 500])
    for _ in range(int(1.0 / c.dt)):
        c.tick()
    errs = []
    for _ in range(200):
        c.tick()
        errs.append(np.linalg.norm(c.kin.fk(c.actual_q)[:3] - pose[:3]))
    assert max(errs) < 0.1e-3  # UR5 repeatability +-0.1 mm
    assert np.std(errs) > 1e-6  # and it is not a perfect robot


@pytest.mark.timeout(60)
def test_speedl_follows_tool_velocity() -> None:
    c = _controller()
    p0 = c.kin.fk(c.motion.q)
    _command(c, CMD_SPEEDL, [0.05, 0.0, -0.02, 0, 0, 0, 1.0, 0.0])
    for _ in range(int(1.0 / c.dt)):
        c.tick()
    v = c.kin.jacobian(c.motion.q) @ c.motion.qd
    assert v == pytest.approx([0.05, 0.0, -0.02, 0, 0, 0], abs=1e-4)
    p1 = c.kin.fk(c.motion.q)
    assert p1[3:] == pytest.approx(p0[3:], abs=1e-4)  # orientation held


@pytest.mark.timeout(60)
def test_target_beyond_position_limit_protective_stops() -> None:
    c = _controller()
    target = [*c.motion.q]
    target[0] = 2 * math.pi + 0.1
    _command(c, CMD_SERVOJ, [*target, 0, 0, c.dt, 0.1, 300])
    c.tick()
    assert c.protective and c.safety_status_bits & (1 << 2)
    assert not c.program_running
