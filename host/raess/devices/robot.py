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

from raess.devices.command_thread import CommandThread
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
    """Reads on the caller's thread; commands on :class:`raess.devices.command_thread.CommandThread` (servoL
    posted, the stops waited for at most a cycle, ``dt`` of the last servoL), so a spinning ur-rtde call
    never stalls the loop.
    ``interfaces``: (receive, control) objects in place of ur-rtde's, for tests."""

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
        self._commands = CommandThread(f"robot-commands-{host}")
        self._wait_s = 0.008  # a cycle at 125 Hz until the first servoL says the period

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

    def servo_l(self, pose: np.ndarray, dt: float, lookahead: float = 0.1, gain: float = 300.0) -> None:
        """servoL towards ``pose`` ([m, rotvec]), posted to the command thread: it is sent at once, or when the
        command before it has returned, unless a newer command replaces it first. Whether the robot moves
        is read from its state and bits, never from a return value (module docstring)."""
        target = list(map(float, pose))
        self._wait_s = dt
        self._commands.call(lambda: self.control.servoL(target, 0.0, 0.0, dt, lookahead, gain), 0.0)

    def hold(self) -> None:
        """Stop servoing with a controlled deceleration (the safe command when anything is stale)."""
        self._commands.call(lambda: self.control.servoStop(2.0), self._wait_s)

    def stop_linear(self, deceleration: float = 2.0) -> None:
        self._commands.call(lambda: self.control.stopL(deceleration), self._wait_s)

    @property
    def command_stalled_s(self) -> float:
        """How long the robot command now running has run (0 when none is): a lost link spins up to 3 s."""
        return self._commands.busy_s()

    @property
    def command_error(self) -> str | None:
        """The newest error a robot command raised (None if none has)."""
        return self._commands.last_error

    def close(self) -> None:
        def disconnect() -> None:
            for f in (self.control.stopScript, self.control.disconnect):
                with contextlib.suppress(RuntimeError):
                    f()

        with contextlib.suppress(RuntimeError):  # after a command still spinning (ur-rtde's 3 s timeout)
            self._commands.call(disconnect, 5.0)
        self._commands.close()
        with contextlib.suppress(RuntimeError):
            self.receive.disconnect()
