"""The UR5 client: ur-rtde's RTDEReceiveInterface and RTDEControlInterface, unchanged.

A stop is known from ``safety_status_bits``, read every cycle, never from return values: on a safeguard
stop a real UR pauses the program while ur-rtde still returns True (PROTOCOLS.md). Freshness is judged
from the controller's own ``timestamp`` (its clock), with the bus's sender-clock model.
"""

from __future__ import annotations

import contextlib
import time
from dataclasses import dataclass
from typing import Any

import numpy as np

from raess.freshness import SenderClock
from raess.realtime import normal_priority

# RTDE safety_status_bits (PROTOCOLS.md)
NORMAL, REDUCED, PROTECTIVE, RECOVERY, SAFEGUARD = 1 << 0, 1 << 1, 1 << 2, 1 << 3, 1 << 4
SYSTEM_ESTOP, ROBOT_ESTOP, EMERGENCY, VIOLATION, FAULT, STOPPED_DUE_TO_SAFETY = (1 << b for b in range(5, 11))
STOP_BITS = PROTECTIVE | SAFEGUARD | SYSTEM_ESTOP | ROBOT_ESTOP | EMERGENCY | VIOLATION | FAULT


def describe_safety(bits: int) -> str:
    names = ["normal", "reduced", "protective stop", "recovery", "safeguard stop", "system e-stop",
             "robot e-stop", "emergency stop", "violation", "fault", "stopped due to safety"]  # fmt: skip
    return ", ".join(n for i, n in enumerate(names) if bits & (1 << i)) or "none"


@dataclass(frozen=True)
class RobotState:
    tcp_pose: np.ndarray  # [x, y, z (m), rx, ry, rz]
    tcp_speed: np.ndarray  # [vx, vy, vz (m/s), wx, wy, wz]
    q: np.ndarray
    safety_bits: int
    robot_time_s: float  # the controller's timestamp
    rx_time: float  # host monotonic time of reading

    @property
    def stopped(self) -> bool:
        return bool(self.safety_bits & STOP_BITS) or not self.safety_bits & NORMAL

    @property
    def tcp_mm(self) -> np.ndarray:
        return self.tcp_pose[:3] * 1000.0

    @property
    def speed_mm_s(self) -> float:
        return float(np.linalg.norm(self.tcp_speed[:3]) * 1000.0)


class RobotClient:
    """ur-rtde's two interfaces, called on the caller's thread. A second Python thread for the commands was
    tried: on the normal scheduler it held the GIL while preempted, and the real-time loop waited for it
    (CI runs with 70-120 ms host stalls and HOST_LOST). ``interfaces``: (receive, control) objects in place
    of ur-rtde's, for tests."""

    def __init__(
        self, host: str, frequency_hz: float = -1.0, *, clock: Any = time.monotonic,
        interfaces: tuple[Any, Any] | None = None,
    ) -> None:  # fmt: skip
        self.host = host
        self.clock = clock
        if interfaces is None:
            import rtde_control
            import rtde_receive

            interfaces = rtde_receive.RTDEReceiveInterface(host, frequency_hz), rtde_control.RTDEControlInterface(host)
        self.receive, self.control = interfaces
        self._sender = SenderClock()
        self._last: RobotState | None = None

    def read(self) -> RobotState:
        r = self.receive
        now = self.clock()
        ts = float(r.getTimestamp())
        self._sender.observe(round(ts * 1000), now)
        st = RobotState(
            np.asarray(r.getActualTCPPose(), float),
            np.asarray(r.getActualTCPSpeed(), float),
            np.asarray(r.getActualQ(), float),
            int(r.getSafetyStatusBits()),
            ts,
            now,
        )
        self._last = st
        return st

    def age(self, now: float | None = None) -> float:
        """Age (s, controller clock) of the newest state; infinite before the first."""
        if self._last is None:
            return float("inf")
        return self._sender.age(self._last.robot_time_s, self.clock() if now is None else now)

    def servo_l(self, pose: np.ndarray, dt: float, lookahead: float = 0.1, gain: float = 300.0) -> bool:
        """servoL towards ``pose`` ([m, rotvec]); the return value says nothing about stops (read the bits).
        ur-rtde spins until the controller is ready for the command: not at real-time priority
        (:func:`raess.realtime.normal_priority`)."""
        target = list(map(float, pose))
        with normal_priority():
            return bool(self.control.servoL(target, 0.0, 0.0, dt, lookahead, gain))

    def hold(self) -> None:
        """Stop servoing with a controlled deceleration (the safe command when anything is stale)."""
        with normal_priority():
            self.control.servoStop(2.0)

    def stop_linear(self, deceleration: float = 2.0) -> None:
        with normal_priority():
            self.control.stopL(deceleration)

    def close(self) -> None:
        for f in (self.control.stopScript, self.control.disconnect, self.receive.disconnect):
            with contextlib.suppress(RuntimeError):
                f()
