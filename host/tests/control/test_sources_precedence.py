"""Every motion source under the loop's one precedence, on the real runtime stepped on a simulated clock:
following, lens cleaning, the planned path and a procedure move each stay at or below V_S in the force slow
zone, send nothing while a stop is latched, and hold while the left pedal is released."""

from __future__ import annotations

import numpy as np
import pytest
from loop_rig import SteppedRuntime, stepped_runtime
from raess.control.modes import Mode
from raess.control.path_follow import PathFollower
from raess.fixtures import FixtureSet
from raess.fixtures.force import ForceFixture

pytestmark = pytest.mark.timeout(60)
SOURCES = ["follow", "cleaning", "path", "move"]


class Towards:
    """A following policy that wants the tip 20 mm from where it is, as fast as it may."""

    def __init__(self, goal: np.ndarray) -> None:
        self.goal = goal

    def target(self, instrument_mm, axis, tip_mm):
        return self.goal

    def velocity(self, error_mm, allowed):
        n = float(np.linalg.norm(error_mm))
        return error_mm / n * allowed if n > 1e-9 else np.zeros(3)


def engage(rt: SteppedRuntime, source: str) -> None:
    """Set the loop up for ``source`` and start it; the robot should then move."""
    tip = rt.robot.read().tcp_mm
    force = ForceFixture(rt.cfg.profile(rt.profile_name), v_free_mm_s=rt.cfg["fixture"]["v0_mm_s"])
    axis = np.array([0.0, 0.0, -1.0])
    ahead, side = np.array([20.0, 0.0, 0.0]), np.array([0.0, 20.0, 0.0])
    policy = Towards(tip + ahead)
    if source == "path":
        policy = PathFollower.with_approach(tip, np.array([tip + ahead, tip + ahead + side]), 5.0, rt.loop.period)
    rt.set_following(np.eye(4), FixtureSet([force]), policy, axis)
    if source == "cleaning":
        rt.loop.operator.clean_requested = True
    if source == "move":
        g = np.eye(4)
        g[:3, :3] = np.diag([1.0, -1.0, -1.0])
        g[:3, 3] = tip + ahead
        rt.loop.source = None
        rt.move(g)


@pytest.fixture
def rt(tmp_path):
    r = stepped_runtime(tmp_path)
    r.start()
    r.run(0.1)
    yield r
    r.close()
    r.firmware.link.close()


def tip_speeds(rt: SteppedRuntime, since: int = 0) -> np.ndarray:
    p = np.array([s[:3] for s in rt.robot.servo[since:]]) * 1000.0
    return np.linalg.norm(np.diff(p, axis=0), axis=1) / rt.loop.period if len(p) > 1 else np.zeros(0)


@pytest.mark.parametrize("source", SOURCES)
def test_each_source_moves_when_all_is_well(rt, source: str) -> None:
    engage(rt, source)
    rt.run(0.5)
    assert rt.loop.mode in (Mode.FOLLOW, Mode.CLEANING, Mode.MOVE), rt.loop.reason
    assert tip_speeds(rt).max() > 1.0


@pytest.mark.parametrize("source", SOURCES)
def test_each_source_is_at_most_v_s_in_the_slow_zone(rt, source: str) -> None:
    rt.firmware.zone = "SLOW"
    rt.run(0.1)
    engage(rt, source)
    rt.run(1.0)
    v_s = rt.cfg.profile(rt.profile_name)["v_slow_mm_s"]
    v = tip_speeds(rt)
    assert len(v) > 10 and v.max() <= v_s + 1e-6


@pytest.mark.parametrize("source", SOURCES)
def test_each_source_sends_nothing_while_a_stop_is_latched(rt, source: str) -> None:
    rt.firmware.stop("OPERATOR_STOP")
    rt.run(0.1)
    engage(rt, source)
    n = len(rt.robot.servo)
    rt.run(1.0)
    assert rt.loop.mode is Mode.STOPPED and len(rt.robot.servo) == n


@pytest.mark.parametrize("source", SOURCES)
def test_each_source_holds_while_the_left_pedal_is_released(rt, source: str) -> None:
    engage(rt, source)
    rt.run(0.3)
    rt.firmware.left = 0
    rt.run(0.1)
    n = len(rt.robot.servo)
    rt.run(1.0)
    assert rt.loop.mode is Mode.HOLD and "dead-man" in rt.loop.reason
    assert len(rt.robot.servo) == n and rt.robot.holds
