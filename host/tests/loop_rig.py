"""A host's control loop on a simulated clock: a fake robot and tracker, a fake firmware on a virtual bus, and
:class:`SteppedRuntime`, the real :class:`raess.control.runtime.HostRuntime` whose cycles run in the caller's
thread, one period of the simulated clock each, instead of in its real-time thread."""

from __future__ import annotations

import time
import uuid
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from raess.bus import Link, open_bus
from raess.config import load_config
from raess.control.runtime import Devices, HostRuntime
from raess.devices.robot import NORMAL, SAFEGUARD, RobotState
from raess.devices.tracker import TrackerFrame
from raess.session import Session


class Clock:
    def __init__(self, t: float = 100.0) -> None:
        self.t = t

    def __call__(self) -> float:
        return self.t


@dataclass
class FakeRobot:
    clock: Clock
    tcp: np.ndarray = field(default_factory=lambda: np.array([0.1, -0.4, 0.3, 0.0, 3.14159, 0.0]))
    bits: int = NORMAL
    servo: list[np.ndarray] = field(default_factory=list)
    servo_t: list[float] = field(default_factory=list)
    holds: int = 0
    silent: bool = False  # the robot link lost: its state no longer arrives
    command_error: str | None = None  # the robot can no longer be commanded (raess.devices.robot)
    stop_when_permit_low: Any = None  # a callable: True while the firmware's permit is low (safeguard input)

    def read(self) -> RobotState:
        if self.stop_when_permit_low is not None:
            self.bits = NORMAL | SAFEGUARD if self.stop_when_permit_low() else NORMAL
        return RobotState(self.tcp.copy(), np.zeros(6), np.zeros(6), self.bits, self.clock.t, self.clock.t)

    @property
    def _last(self) -> RobotState:
        return self.read()

    def age(self, now: float | None = None) -> float:
        return 10.0 if self.silent else 0.0

    def servo_l(self, pose, dt, lookahead=0.1, gain=300.0) -> bool:
        self.servo.append(np.asarray(pose))
        self.servo_t.append(self.clock.t)
        self.tcp = np.asarray(pose, float)
        return True

    def hold(self) -> None:
        self.holds += 1

    def close(self) -> None:
        pass


@dataclass
class FakeTracker:
    clock: Clock
    visible: bool = True
    frame: int = 0
    error: str | None = None

    def poll(self) -> list[TrackerFrame]:
        self.frame += 3
        pose = np.eye(4)
        pose[:3, 3] = (100.0, -400.0, 280.0)
        return [TrackerFrame(self.frame, self.clock.t, {"instrument": pose if self.visible else None}, {})]

    def is_fresh(self, name: str, timeout_s: float, now: float | None = None) -> bool:
        return self.visible

    def stop(self) -> None:
        pass


@dataclass
class FakeFirmware:
    """What the firmware says each cycle; ``zone`` None: its Force frames have stopped."""

    link: Link
    clock: Clock
    state: str = "NORMAL"
    reason: str = "NONE"
    permit: int = 1
    latched: int = 0
    left: int = 1
    zone: str | None = "NORMAL"
    received: list[Any] = field(default_factory=list)

    def say(self) -> None:
        up = int(self.clock.t * 1000) % 2**32
        self.link.send("SafetyState", State=self.state, Reason=self.reason, RunPermit=self.permit,
                       Latched=self.latched, UptimeMs=up)  # fmt: skip
        self.link.send("Pedals", LeftPressed=self.left)
        self.link.send("AuthStatus", FreshnessFloor=0)
        if self.zone is not None:
            self.link.send("Force", Zone=self.zone)
        for r in self.link.drain(0.01):
            self.received.append(r)

    def stop(self, reason: str) -> None:
        self.state, self.reason, self.permit, self.latched = "STOP", reason, 0, 1

    def clear(self) -> None:
        """What the operator's accepted clear does."""
        self.state, self.reason, self.permit, self.latched = "NORMAL", "NONE", 1, 0

    def commands(self, name: str) -> list[dict[str, Any]]:
        return [r.signals for r in self.received if getattr(r, "name", None) == name]


class SteppedRuntime(HostRuntime):
    """The real runtime, its cycles stepped on the simulated clock in the caller's thread (no real-time thread):
    ``run`` advances the clock one period per cycle, the firmware speaking before each."""

    firmware: FakeFirmware
    clock: Clock
    on_cycle: Any = None  # called before each cycle (a test's scripted world)

    def start(self) -> HostRuntime:
        if self.workspace is None:
            from raess.control.sources import Workspace

            self.workspace = Workspace(self.robot.read().tcp_mm.copy(), self.bringup.workspace_half_mm)
        return self

    def run(self, duration: float | None = None, should_stop=lambda: False) -> None:
        t0 = self.clock.t
        while not should_stop() and (duration is None or self.clock.t - t0 < duration - 1e-9):
            self.clock.t += self.loop.period
            if self.on_cycle is not None:
                self.on_cycle(self)
            self.firmware.say()
            time.sleep(0.0003)  # let the virtual bus deliver
            self._run_calls()
            self.loop.cycle()
            self.after_cycle()


def script(rt: SteppedRuntime, actions: dict[int, Any]) -> dict[str, int]:
    """Run ``actions[n]()`` before the n-th cycle from now (a test's scripted firmware or surgeon); returns
    the cycle count, updated as the runtime runs."""
    ticks = {"n": 0}

    def on_cycle(_rt: SteppedRuntime) -> None:
        ticks["n"] += 1
        if (act := actions.get(ticks["n"])) is not None:
            act()

    rt.on_cycle = on_cycle
    return ticks


def stepped_runtime(tmp: Path, robot_stops_on_permit: bool = True) -> SteppedRuntime:
    clock = Clock()
    chan = f"rig-{uuid.uuid4().hex}"
    cfg = load_config()
    session = Session.create(tmp / "sessions")
    fw_link = Link(open_bus(f"virtual:{chan}"), cfg, node="FW", clock=clock)
    host_link = Link(open_bus(f"virtual:{chan}"), cfg, clock=clock, session=session)
    robot, tracker = FakeRobot(clock), FakeTracker(clock)
    fw = FakeFirmware(fw_link, clock)
    if robot_stops_on_permit:
        robot.stop_when_permit_low = lambda: not fw.permit
    rt = SteppedRuntime(cfg, Devices(host_link, robot, tracker), session)  # type: ignore[arg-type]
    rt.loop.clock = clock
    rt.firmware, rt.clock = fw, clock
    return rt
