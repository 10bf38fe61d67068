"""The procedures' link service (raess.procedures.service): the heartbeat keeps its 50 Hz whatever the bus does."""

from __future__ import annotations

import itertools
import time
import uuid

import numpy as np
import pytest
from flood_bus import FloodBus
from raess.bus import Link, open_bus
from raess.devices.robot import NORMAL, SAFEGUARD, RobotState
from raess.procedures.service import ProcedureError, Service

pytestmark = pytest.mark.timeout(30)


class Clock:
    def __init__(self) -> None:
        self.t = 50.0

    def __call__(self) -> float:
        return self.t


class NoTracker:
    def poll(self) -> list:
        return []


def test_a_babbling_bus_does_not_keep_the_heartbeat_back() -> None:
    """On the link's clock, a frame always waiting and each read taking 0.1 ms: every tick returns after its
    read budget (half the 8 ms period), so the heartbeat leaves every 20 ms plus at most one tick -- far
    inside the firmware's 100 ms host timeout. Before the budget, the first tick never returned (FloodBus
    raises)."""
    clock = Clock()
    bus = FloodBus(clock, clock_step=0.0001)
    svc = Service(Link(bus, clock=clock), robot=None, tracker=NoTracker())  # type: ignore[arg-type]
    hb = svc.link.codec.message("HostHeartbeat").frame_id
    sent_at: list[float] = []
    while clock.t < 51.0:  # one second of ticks, 8 ms apart as a procedure runs them
        t, n = clock.t, len(bus.sent)
        svc.tick()
        assert clock.t - t <= svc.period_s / 2 + 0.0002  # the read budget, and one frame
        sent_at += [t] * sum(m.arbitration_id == hb for m in bus.sent[n:])
        clock.t += svc.period_s
    assert len(sent_at) >= 40  # 50 Hz, on the 12 ms ticks (8 ms apart plus a 4 ms read): one beat each 24 ms
    assert max(b - a for a, b in itertools.pairwise(sent_at)) <= 0.020 + svc.period_s + svc.period_s / 2 + 0.0002
    svc.link.close()


class StoppingRobot:
    """Safeguard-stopped after its first servoL, as when the firmware's run permit falls mid-move."""

    def __init__(self) -> None:
        self.bits, self.holds = NORMAL, 0

    def read(self) -> RobotState:
        return RobotState(np.array([0.1, -0.4, 0.3, 0.0, 3.1, 0.0]), np.zeros(6), np.zeros(6), self.bits, 0.0, 0.0)

    def servo_l(self, pose, dt) -> bool:
        self.bits = NORMAL | SAFEGUARD
        return True

    def hold(self) -> None:
        self.holds += 1


def test_a_stop_during_a_move_says_which_layer_stopped_it_and_why() -> None:
    chan = f"svc-{uuid.uuid4().hex}"
    fw, host = Link(open_bus(f"virtual:{chan}"), node="FW"), Link(open_bus(f"virtual:{chan}"))
    fw.send("SafetyState", State="STOP", Reason="HOST_LOST", RunPermit=0, Latched=1, UptimeMs=10)
    time.sleep(0.01)
    svc = Service(host, StoppingRobot(), NoTracker())  # type: ignore[arg-type]
    svc.tick()
    target = np.eye(4)
    target[:3, 3] = (110.0, -400.0, 300.0)
    with pytest.raises(ProcedureError, match=r"safeguard stop.*firmware STOP \(HOST_LOST\), run permit 0"):
        svc.move_to(target)
    fw.close()
    host.close()
