"""Robot commands never stall the loop (raess.devices.command_thread): ur-rtde's commands spin until the
controller is ready -- up to 3 s when the RTDE link is lost mid-command. The loop must keep its heartbeat
(else the firmware stops with HOST_LOST although only the robot link was lost), and the newest command wins."""

from __future__ import annotations

import threading
import time
import uuid

import numpy as np
import pytest
from raess.bus import Link, open_bus
from raess.config import load_config
from raess.control.loop import ControlLoop
from raess.control.modes import Mode
from raess.devices.command_thread import CommandThread
from raess.devices.robot import NORMAL, RobotClient
from raess.fixtures import EndoscopeState, FixtureSet, SpeedLimit

pytestmark = pytest.mark.timeout(60)
POSE = [0.1, -0.4, 0.3, 0.0, 3.14159, 0.0]


class SpinningControl:
    """servoStop spins (as ur-rtde's sendCommand does on a lost link) until ``release`` is set."""

    def __init__(self) -> None:
        self.release = threading.Event()
        self.ran: list[tuple[str, object]] = []

    def servoL(self, pose, *args) -> bool:
        self.ran.append(("servoL", pose))
        return True

    def servoStop(self, deceleration) -> bool:
        self.ran.append(("servoStop", deceleration))
        while not self.release.is_set():  # busy, like the C++ loop (no sleep)
            pass
        return True

    def stopL(self, deceleration) -> bool:
        self.ran.append(("stopL", deceleration))
        return True

    def stopScript(self) -> None:
        pass

    def disconnect(self) -> None:
        pass


class StaleReceive:
    """A robot link whose state stopped arriving: the timestamp no longer advances."""

    def getTimestamp(self) -> float:
        return 12.0

    def getActualTCPPose(self) -> list[float]:
        return list(POSE)

    def getActualTCPSpeed(self) -> list[float]:
        return [0.0] * 6

    def getActualQ(self) -> list[float]:
        return [0.0] * 6

    def getSafetyStatusBits(self) -> int:
        return NORMAL

    def disconnect(self) -> None:
        pass


def test_a_spinning_command_returns_to_the_caller_and_the_newest_command_runs_after_it() -> None:
    control = SpinningControl()
    robot = RobotClient("test", interfaces=(StaleReceive(), control))
    try:
        t0 = time.monotonic()
        robot.hold()  # spins on the command thread
        assert time.monotonic() - t0 < 0.5
        robot.servo_l([*POSE[:2], 0.31, *POSE[3:]], 0.002)  # posted; not run yet: the thread is busy
        robot.servo_l([*POSE[:2], 0.32, *POSE[3:]], 0.002)  # replaces the one before
        assert robot.command_stalled_s > 0
        control.release.set()
        deadline = time.monotonic() + 5
        while len(control.ran) < 2 and time.monotonic() < deadline:
            time.sleep(0.001)
        assert [c[0] for c in control.ran] == ["servoStop", "servoL"]
        assert control.ran[1][1][2] == 0.32  # the newest target, the older one dropped
        assert robot._commands.replaced == 1
        assert robot.command_stalled_s == 0.0
    finally:
        control.release.set()
        robot.close()


def _fail() -> None:
    raise RuntimeError("RTDE gone")


def test_an_error_reaches_a_caller_that_waits_and_the_record_either_way() -> None:
    commands = CommandThread("test")
    try:
        with pytest.raises(RuntimeError, match="RTDE"):
            commands.call(_fail, 1.0)
        assert commands.call(lambda: 7, 1.0) == (True, 7)
        commands.last_error = None
        assert commands.call(_fail, 0.0) == (False, None)  # posted: nobody waits for it
        deadline = time.monotonic() + 5
        while commands.errors < 2 and time.monotonic() < deadline:
            time.sleep(0.001)
        assert commands.last_error == "RuntimeError: RTDE gone" and commands.errors == 2
    finally:
        commands.close()


class Clock:
    def __init__(self) -> None:
        self.t = 100.0

    def __call__(self) -> float:
        return self.t


class Free:
    name = "free"

    def limit(self, state: EndoscopeState) -> SpeedLimit:
        return SpeedLimit(20.0, "free", "safe")

    def constrain(self, state: EndoscopeState, v: np.ndarray) -> np.ndarray:
        return v


def test_the_loop_keeps_its_heartbeat_while_a_robot_command_spins() -> None:
    clock, cfg, chan = Clock(), load_config(), f"spin-{uuid.uuid4().hex}"
    fw = Link(open_bus(f"virtual:{chan}"), cfg, node="FW", clock=clock)
    host = Link(open_bus(f"virtual:{chan}"), cfg, clock=clock)
    control = SpinningControl()
    robot = RobotClient("test", clock=clock, interfaces=(StaleReceive(), control))
    loop = ControlLoop(cfg, robot, host, None, FixtureSet([Free()]), None, np.eye(4), clock=clock)
    try:
        heartbeats, worst = 0, 0.0
        for _ in range(60):  # 0.48 s of loop time at 125 Hz, the robot state stale throughout
            clock.t += loop.period
            fw.send("SafetyState", State="NORMAL", Reason="NONE", RunPermit=1, Latched=0,
                    UptimeMs=int(clock.t * 1000) % 2**32)  # fmt: skip
            fw.send("Pedals", LeftPressed=1)  # the firmware fine and the pedal held: only the robot link is lost
            time.sleep(0.0005)  # let the virtual bus deliver
            t0 = time.monotonic()
            loop.cycle()
            worst = max(worst, time.monotonic() - t0)
            time.sleep(0.001)
            while (rx := fw.poll(0.0)) is not None:
                heartbeats += getattr(rx, "name", "") == "HostHeartbeat"
        assert loop.mode is Mode.HOLD and loop.reason == "robot state stale", loop.reason
        assert control.ran and control.ran[0][0] == "servoStop"  # the hold went out and is spinning
        assert robot.command_stalled_s > 0.3
        assert worst < 0.25, f"a cycle waited {worst:.3f} s on the spinning command"
        assert heartbeats >= 20  # 50 Hz over 0.48 s: the firmware keeps hearing the host
    finally:
        control.release.set()
        robot.close()
        fw.close()
        host.close()
