"""The UR5 client: ur-rtde's RTDEReceiveInterface and RTDEControlInterface, unchanged (the control interface in
a process of its own, :mod:`raess.devices.robot_commands`).

A stop is known from ``safety_status_bits``, read every cycle, never from return values: on a safeguard
stop a real UR pauses the program while ur-rtde still returns True (PROTOCOLS.md). Freshness is judged
from the controller's own ``timestamp`` (its clock), with the bus's sender-clock model.
"""

from __future__ import annotations

import contextlib
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np

from raess.devices.robot_commands import CommandProcess, RobotCommandError, ur_rtde_control
from raess.freshness import SenderClock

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
    """The robot's state read on the caller's thread (RTDEReceiveInterface: it copies values a C++ thread keeps);
    its commands posted to :class:`raess.devices.robot_commands.CommandProcess`, which runs
    RTDEControlInterface in a process of its own (ur-rtde spins in every command). ``receive`` and
    ``command_factory``: stand-ins for ur-rtde's, for tests."""

    def __init__(
        self, host: str, frequency_hz: float = -1.0, *, clock: Any = time.monotonic, receive: Any = None,
        command_factory: Callable[[str], Any] = ur_rtde_control,
    ) -> None:  # fmt: skip
        self.host = host
        self.clock = clock
        if receive is None:
            import rtde_receive

            receive = rtde_receive.RTDEReceiveInterface(host, frequency_hz)
        self.receive = receive
        self.commands = CommandProcess(host, command_factory)
        try:
            self.commands.start()
        except RobotCommandError:
            with contextlib.suppress(RuntimeError, AttributeError):
                self.receive.disconnect()
            raise
        self._sender = SenderClock()
        self._last: RobotState | None = None

    def read(self) -> RobotState:
        r = self.receive
        self.commands.service()  # the command child's replies, and the pending command sent (never blocks)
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

    def servo_l(self, pose: np.ndarray, dt: float, lookahead: float = 0.1, gain: float = 300.0) -> None:
        """servoL towards ``pose`` ([m, rotvec]), posted (the newest command wins). Whether the robot moves is
        read from its state and bits, never from a return value (module docstring)."""
        self.commands.post("servoL", list(map(float, pose)), 0.0, 0.0, float(dt), float(lookahead), float(gain))

    def hold(self) -> None:
        """Stop servoing with a controlled deceleration (the safe command when anything is stale)."""
        self.commands.post("servoStop", 2.0)

    def service(self) -> None:
        """Send a pending command and take the command child's replies (``read`` does this too; never blocks)."""
        self.commands.service()

    @property
    def command_error(self) -> str | None:
        """Why the robot cannot be commanded (a command raised, or the command process ended); None if it can."""
        self.commands.service()
        return self.commands.error

    def close(self) -> None:
        self.commands.close()
        with contextlib.suppress(RuntimeError, AttributeError):
            self.receive.disconnect()
