"""The control loop's cycle on a simulated clock: fake robot and tracker, a fake firmware on a virtual bus.

Each safety behaviour is checked on the commands the loop actually sends: no servoL without a held pedal,
a fresh firmware permit and a tracked instrument; a firmware stop or stale firmware data holds at once;
the commanded speed never exceeds the fixtures' allowed speed.
"""

from __future__ import annotations

import uuid
from dataclasses import dataclass

import numpy as np
import pytest
from loop_rig import Clock, FakeRobot, FakeTracker
from raess.bus import Link, open_bus
from raess.config import load_config
from raess.control.loop import ControlLoop
from raess.control.modes import Mode
from raess.devices.robot import NORMAL, SAFEGUARD
from raess.fixtures import EndoscopeState, FixtureSet, SpeedLimit

pytestmark = pytest.mark.timeout(60)


class Limit:
    name = "test"

    def __init__(self, speed: float) -> None:
        self.speed = speed

    def limit(self, state: EndoscopeState) -> SpeedLimit:
        return SpeedLimit(self.speed, "test", "buffer")

    def constrain(self, state: EndoscopeState, v: np.ndarray) -> np.ndarray:
        return v


class Policy:
    def target(self, instrument_mm, axis, tip_mm):
        return instrument_mm + np.array([0.0, 0.0, 10.0])

    def velocity(self, error_mm, allowed):
        return 5.0 * error_mm  # deliberately ignores the limit: the loop must enforce it


@pytest.fixture
def rig():
    clock = Clock()
    chan = f"loop-{uuid.uuid4().hex}"
    cfg = load_config()
    fw = Link(open_bus(f"virtual:{chan}"), cfg, node="FW", clock=clock)
    host = Link(open_bus(f"virtual:{chan}"), cfg, clock=clock)
    robot, tracker = FakeRobot(clock), FakeTracker(clock)
    loop = ControlLoop(cfg, robot, host, tracker, FixtureSet([Limit(4.0)]), Policy(), np.eye(4), clock=clock)
    yield loop, fw, robot, tracker, clock
    fw.close()
    host.close()


def firmware_says(fw: Link, clock: Clock, state="NORMAL", permit=1, left=1, zone: str | None = "NORMAL") -> None:
    """The firmware's periodic frames; ``zone`` None: its Force frames have stopped."""
    fw.send("SafetyState", State=state, Reason="NONE" if state != "STOP" else "FORCE_HIGH", RunPermit=permit,
            Latched=int(state == "STOP"), UptimeMs=int(clock.t * 1000) % 2**32)  # fmt: skip
    fw.send("Pedals", LeftPressed=left)
    if zone is not None:
        fw.send("Force", Zone=zone)


def run(loop, fw, clock, cycles: int, **firmware) -> None:
    import time

    for _ in range(cycles):
        clock.t += loop.period
        if firmware is not None and firmware.get("silent") is not True:
            firmware_says(fw, clock, **{k: v for k, v in firmware.items() if k != "silent"})
        time.sleep(0.0005)  # let the virtual bus deliver
        loop.cycle()


def test_follows_only_with_pedal_permit_and_tracking_and_within_the_allowed_speed(rig) -> None:
    loop, fw, robot, _tracker, clock = rig
    run(loop, fw, clock, 5, left=0)
    assert loop.mode is Mode.HOLD and "dead-man" in loop.reason and not robot.servo
    run(loop, fw, clock, 20, left=1)
    assert loop.mode is Mode.FOLLOW and robot.servo
    speeds = [
        np.linalg.norm(b[:3] - a[:3]) * 1000 / loop.period for a, b in zip(robot.servo, robot.servo[1:], strict=False)
    ]
    assert max(speeds) <= 4.0 + 1e-6


def test_firmware_stop_and_permit_low_stop_at_once(rig) -> None:
    loop, fw, robot, _, clock = rig
    run(loop, fw, clock, 10)
    assert loop.mode is Mode.FOLLOW
    n = len(robot.servo)
    run(loop, fw, clock, 1, state="STOP", permit=0)
    assert loop.mode is Mode.STOPPED and "FORCE_HIGH" in loop.reason
    assert len(robot.servo) == n and robot.holds >= 1
    run(loop, fw, clock, 3, permit=0)
    assert loop.mode is Mode.STOPPED and len(robot.servo) == n


def test_stale_firmware_holds(rig) -> None:
    loop, fw, _robot, _, clock = rig
    run(loop, fw, clock, 10)
    assert loop.mode is Mode.FOLLOW
    run(loop, fw, clock, 8, silent=True)  # 64 ms without SafetyState (> 50 ms timeout)
    assert loop.mode is Mode.HOLD and "stale" in loop.reason


def test_a_silent_robot_link_holds_without_a_command_that_would_spin(rig) -> None:
    """ur-rtde's servoStop spins until the controller answers (up to 3 s): on the loop's thread the loop stopped
    with it, heartbeat included, and the firmware stopped with HOST_LOST (a CI run); in the command process it
    would still delay every command after it. The hold is deferred until the link is back; the heartbeat
    goes on."""
    loop, fw, robot, _, clock = rig
    records: list[str] = []
    loop._record = lambda rec: records.append(rec.get("cmd") or rec.get("event"))  # type: ignore[method-assign]
    run(loop, fw, clock, 10)
    assert loop.mode is Mode.FOLLOW
    robot.silent = True
    n, holds = len(robot.servo), robot.holds
    heartbeats = 0
    for _ in range(20):
        run(loop, fw, clock, 1)
        while (rx := fw.poll(0.0)) is not None:
            heartbeats += getattr(rx, "name", "") == "HostHeartbeat"
    assert loop.mode is Mode.HOLD and loop.reason == "robot state stale"
    assert robot.holds == holds and len(robot.servo) == n  # nothing sent into the silent link
    assert records.count("hold_deferred") == 1
    assert heartbeats >= 5  # 50 Hz over 160 ms: the firmware keeps hearing the host
    robot.silent = False
    run(loop, fw, clock, 1, left=0)  # the link is back; the pedal released: the hold goes out now
    assert loop.mode is Mode.HOLD and robot.holds == holds + 1


def test_robot_commands_lost_stop_the_robot_through_the_firmware(rig) -> None:
    """A robot command that raised, or a command process that ended: the host can no longer move or hold the
    robot, so it stops and asks the firmware to stop (the run permit drops), again every 100 ms until the
    firmware reports the stop (a frame can be lost)."""
    loop, fw, robot, _, clock = rig
    records: list[str] = []
    loop._record = lambda rec: records.append(rec.get("cmd") or rec.get("event"))  # type: ignore[method-assign]
    run(loop, fw, clock, 10)
    assert loop.mode is Mode.FOLLOW
    while fw.poll(0.0) is not None:
        pass
    robot.command_error = "servoL: RuntimeError: RTDE control script is not running"
    n = len(robot.servo)
    stops: list[str] = []

    def cycles(k: int, **firmware: object) -> None:
        for _ in range(k):
            run(loop, fw, clock, 1, **firmware)
            while (rx := fw.poll(0.0)) is not None:
                if getattr(rx, "name", "") == "StopRequest":
                    stops.append(rx.signals["Source"])

    cycles(5)  # 5 cycles < 100 ms
    assert loop.mode is Mode.STOPPED and loop.reason == f"robot commands lost: {robot.command_error}"
    assert stops == ["HOST_LOGIC"] and len(robot.servo) == n
    cycles(round(0.25 / loop.period))  # the firmware has not stopped (its frame lost): asked again
    assert stops == ["HOST_LOGIC"] * 3, stops
    cycles(round(0.25 / loop.period), state="STOP")  # the firmware reports its stop: no more requests
    assert len(stops) <= 4 and loop.mode is Mode.STOPPED
    assert records.count("robot_commands_lost") == 1
    robot.command_error = None
    run(loop, fw, clock, 1)
    assert records.count("robot_commands_back") == 1


def test_tracker_loss_and_robot_stop(rig) -> None:
    loop, fw, robot, tracker, clock = rig
    run(loop, fw, clock, 10)
    tracker.visible = False
    run(loop, fw, clock, 1)
    assert loop.mode is Mode.HOLD and "not tracked" in loop.reason
    tracker.visible = True
    robot.bits = NORMAL | SAFEGUARD
    run(loop, fw, clock, 1)
    assert loop.mode is Mode.STOPPED and "safeguard" in loop.reason


def test_zero_allowed_speed_means_no_motion(rig) -> None:
    loop, fw, robot, _, clock = rig
    loop.fixtures = FixtureSet([Limit(0.0)])
    run(loop, fw, clock, 10)
    for a, b in zip(robot.servo, robot.servo[1:], strict=False):
        assert np.allclose(a[:3], b[:3])


class Wall:
    """A fixture with a wall at x = X (mm): full speed up to it (no buffer layer: the hardest case for a
    lagging servo), and motion towards the wall removed at and past it."""

    name = "wall"

    def __init__(self, x: float) -> None:
        self.x = x

    def limit(self, state: EndoscopeState) -> SpeedLimit:
        gap = self.x - state.tip_mm[0]
        return SpeedLimit(20.0, "wall", "safe" if gap > 0 else "danger")

    def constrain(self, state: EndoscopeState, v: np.ndarray) -> np.ndarray:
        if state.tip_mm[0] >= self.x and v[0] > 0:
            v = v.copy()
            v[0] = 0.0
        return v


@dataclass
class LaggingRobot(FakeRobot):
    """Moves a fifth of the way to the commanded pose per cycle, like a servo with lookahead."""

    def servo_l(self, pose, dt, lookahead=0.1, gain=300.0) -> bool:
        self.servo.append(np.asarray(pose))
        self.tcp = self.tcp + 0.2 * (np.asarray(pose, float) - self.tcp)
        return True


def test_a_lagging_robot_is_not_driven_past_the_fixture(rig) -> None:
    loop, fw, _, _, clock = rig
    robot = LaggingRobot(clock)
    loop.robot = robot
    wall_x = robot.tcp[0] * 1000 + 10.0
    loop.fixtures = FixtureSet([Wall(wall_x)])

    class FarAway(Policy):
        def target(self, instrument_mm, axis, tip_mm):
            return tip_mm + np.array([100.0, 0.0, 0.0])  # always beyond the wall

    loop.policy = FarAway()
    run(loop, fw, clock, 200)
    assert loop.mode is Mode.FOLLOW
    # at most one servo step (20 mm/s x 8 ms) past the wall: the fixtures judge the position before the step
    assert robot.tcp[0] * 1000 <= wall_x + 20.0 * loop.period + 1e-6, robot.tcp[0] * 1000 - wall_x


class HoverPolicy(Policy):
    def target(self, instrument_mm, axis, tip_mm):
        return None  # the dead zone: hover


def test_a_hovering_policy_holds_the_tip_while_following(rig) -> None:
    """A policy that returns no target (dead zone, its first cycle) keeps the tip where it is."""
    loop, fw, robot, _, clock = rig
    loop.policy = HoverPolicy()
    run(loop, fw, clock, 20)
    assert loop.mode is Mode.FOLLOW and robot.servo
    for a, b in zip(robot.servo, robot.servo[1:], strict=False):
        assert np.allclose(a[:3], b[:3])


def test_a_babbling_firmware_does_not_keep_the_loop_from_its_heartbeat() -> None:
    """A bus that never runs dry: each cycle reads for at most half its period and goes on -- the heartbeat
    leaves at 50 Hz of the loop's clock (before the read budget, the first cycle never returned)."""
    from flood_bus import FloodBus

    clock = Clock()
    cfg = load_config()
    bus = FloodBus(clock, clock_step=0.0001)
    loop = ControlLoop(cfg, FakeRobot(clock), Link(bus, cfg, clock=clock), FakeTracker(clock), FixtureSet([Limit(4.0)]),
                       Policy(), np.eye(4), clock=clock)  # fmt: skip
    t0 = clock.t
    for _ in range(125):  # one second of cycles
        clock.t += loop.period
        loop.cycle()
    hb = loop.link.codec.message("HostHeartbeat").frame_id
    assert sum(m.arbitration_id == hb for m in bus.sent) >= 45  # 50 Hz over the clock's ~1.5 s
    assert clock.t - t0 < 125 * (loop.period + loop.period / 2 + 0.0002)  # each cycle read for <= half a period
    loop.link.close()
