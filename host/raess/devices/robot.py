"""The UR5 client: ur-rtde's RTDEReceiveInterface and RTDEControlInterface, unchanged (the control interface in
a process of its own, :mod:`raess.devices.robot_commands`).

A stop is known from ``safety_status_bits``, read every cycle, never from return values: on a safeguard
stop a real UR pauses the program while ur-rtde still returns True (docs/protocols.md, UR RTDE). Freshness is judged
from the controller's own ``timestamp`` (its clock), with the bus's sender-clock model.
"""

from __future__ import annotations

import contextlib
import socket
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np

from raess.devices.robot_commands import CommandProcess, RobotCommandError, ur_rtde_control
from raess.freshness import SenderClock

# RTDE safety_status_bits (docs/protocols.md, UR RTDE)
NORMAL, REDUCED, PROTECTIVE, RECOVERY, SAFEGUARD = 1 << 0, 1 << 1, 1 << 2, 1 << 3, 1 << 4
SYSTEM_ESTOP, ROBOT_ESTOP, EMERGENCY, VIOLATION, FAULT, STOPPED_DUE_TO_SAFETY = (1 << b for b in range(5, 11))
STOP_BITS = PROTECTIVE | SAFEGUARD | SYSTEM_ESTOP | ROBOT_ESTOP | EMERGENCY | VIOLATION | FAULT


RTDE_PORT = 30004


def ur_rtde_receive(host: str, frequency_hz: float) -> Any:
    """The real state client (ur-rtde's RTDEReceiveInterface)."""
    import rtde_receive

    return rtde_receive.RTDEReceiveInterface(host, frequency_hz)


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
    RTDEControlInterface in a process of its own (ur-rtde spins in every command). ``receive`` /
    ``receive_factory`` and ``command_factory``: stand-ins for ur-rtde's, for tests.

    A cut RTDE connection is reconnected, at most every ``reconnect_interval_s`` (ur-rtde 1.6.5 recovers
    neither side by itself): the state side from a thread, the commands in their process (:meth:`_recover`).
    What happened is in :attr:`events`, for the loop's record."""

    def __init__(
        self, host: str, frequency_hz: float = -1.0, *, clock: Any = time.monotonic, receive: Any = None,
        receive_factory: Callable[[str, float], Any] | None = None,
        command_factory: Callable[[str], Any] = ur_rtde_control, reconnect_interval_s: float = 1.0,
    ) -> None:  # fmt: skip
        self.host = host
        self.frequency_hz = frequency_hz
        self.clock = clock
        if receive is None:
            receive_factory = receive_factory or ur_rtde_receive
            receive = receive_factory(host, frequency_hz)
        self.receive = receive
        self._receive_factory = receive_factory
        self.reconnect_interval_s = reconnect_interval_s
        self._next_try = 0.0
        self._reconnecting: threading.Thread | None = None
        self._state_came_back = False
        self._restart_why = ""
        self.events: list[dict[str, Any]] = []  # reconnections, for the loop's record (it takes them)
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
        self._recover(st, now)
        return st

    def _recover(self, st: RobotState, now: float) -> None:
        """Reconnect what a cut RTDE connection left dead. The state side: ur-rtde's constructor holds the GIL
        until the controller answers (forever, measured, for one that accepts and says nothing), so a thread
        first connects a plain socket (no GIL held while it waits) and only then builds a new interface
        (~5 ms on loopback), which replaces the dead one. The command side: a fresh command process
        (:meth:`CommandProcess.restart`, never blocking) after the state was reconnected (one cable: measured,
        ur-rtde's control interface then returned True to every servoL while its writes failed and the robot
        stood still); after a command raised or the process ended; and whenever the commands return False (its
        script stopped) while the robot is normal. A restart clears no stop: the firmware's stays latched."""
        if self._state_came_back:  # one cable: the commands' connection was cut with the state's
            self._state_came_back = False
            self._restart_commands("the state link was cut")
            return
        if now < self._next_try or self._reconnecting is not None:
            return
        connected = getattr(self.receive, "isConnected", lambda: True)()
        if not connected and self._receive_factory is not None:
            self._next_try = now + self.reconnect_interval_s
            self._reconnecting = threading.Thread(target=self._reconnect_receive, name="rtde-reconnect", daemon=True)
            self._reconnecting.start()
        elif connected and self.commands.error is not None:  # a command raised, or the process ended
            self._next_try = now + self.reconnect_interval_s
            self._restart_commands(f"the command client failed: {self.commands.error}")
        elif connected and self.commands.refused and st.safety_bits & NORMAL and not st.stopped:
            self._next_try = now + self.reconnect_interval_s
            self._restart_commands("commands refused")

    def _restart_commands(self, why: str) -> None:
        self._restart_why = why
        self.commands.restart()
        self.events.append({"event": "robot_commands_restart", "text": why, "pid": self.commands.pid})

    def _reconnect_receive(self) -> None:
        from raess.realtime import normal_scheduling

        normal_scheduling()  # started from the loop's thread: not at its priority (keeps its CPU, see there)
        try:
            factory = self._receive_factory
            assert factory is not None
            with socket.create_connection((self.host, RTDE_PORT), timeout=self.reconnect_interval_s):
                pass  # the controller is there and accepts
            fresh = factory(self.host, self.frequency_hz)
        except Exception as exc:  # unreachable, refused, or ur-rtde's own error: tried again later
            self.events.append({"event": "robot_state_reconnect_failed", "error": f"{type(exc).__name__}: {exc}"})
        else:
            self._sender = SenderClock()  # the controller's clock, afresh (it may have restarted)
            self._state_came_back = True  # first: the commands restart from the loop's thread (not thread-safe)
            self.receive = fresh  # the loop's next read takes it; the dead interface goes with its last reference
            self.events.append({"event": "robot_state_reconnected"})
        finally:
            self._reconnecting = None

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
        """Why the robot cannot be commanded -- a command raised, the command process ended, or the RTDE
        connection is lost (ur-rtde says so: a cut, not a slow stream, which is a stale state and a hold);
        None if it can. With the link gone the host cannot hold the robot itself: the loop stops it through
        the firmware (raess.control.loop), and a reconnection does not clear that stop."""
        self.commands.service()
        if self.commands.error is not None:
            return self.commands.error
        if not getattr(self.receive, "isConnected", lambda: True)():
            return "the robot's RTDE connection is lost"
        if self._state_came_back:
            return "the robot command client is restarting: the state link was cut"
        if self.commands.starting:
            return f"the robot command client is restarting: {self._restart_why}"
        return None

    def close(self) -> None:
        self.commands.close()
        with contextlib.suppress(RuntimeError, AttributeError):
            self.receive.disconnect()
