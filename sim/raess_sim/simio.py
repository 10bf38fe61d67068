"""The world's end of the sim-I/O channel (protocol/sim-io.md).

The world listens on a Unix ``SOCK_SEQPACKET`` socket; the firmware (native HAL or simavr board runner)
connects. The world sends INPUTS (ADC counts, pin levels, IMU registers) and, in lockstep, STEP; the
firmware sends HELLO, OUTPUTS and STEP_DONE. :meth:`SimIoServer.permit` is fail-safe: no connection,
no recent update or a low D7 all mean *no permit*.
"""

from __future__ import annotations

import os
import socket
import struct
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field

VERSION = 1
HELLO, INPUTS, STEP, OUTPUTS, STEP_DONE = 0x01, 0x10, 0x11, 0x20, 0x21
PIN_LEFT_PEDAL, PIN_RIGHT_PEDAL, PIN_RUN_PERMIT, PIN_LED = 2, 3, 7, 13
IMU_REGS = 14  # MPU-6050 0x3B..0x48

_HELLO = struct.Struct("<BBBBI")
_INPUTS = struct.Struct(f"<BBHI6HH{IMU_REGS}sH")
_STEP = struct.Struct("<BBHI")
_OUTPUTS = struct.Struct("<BBHI")  # OUTPUTS and STEP_DONE share the layout
SIZES = {HELLO: _HELLO.size, INPUTS: _INPUTS.size, STEP: _STEP.size, OUTPUTS: _OUTPUTS.size, STEP_DONE: _OUTPUTS.size}
assert _INPUTS.size == 38, _INPUTS.size


class SimIoError(RuntimeError):
    """A sim-I/O packet or connection problem."""


@dataclass
class Inputs:
    """One input image, world -> firmware. Defaults: force at 0 N (512), pedals released (pull-ups high)."""

    tick_ms: int = 0
    adc: Sequence[int] = (512, 512, 512, 0, 0, 0)
    digital_in: int = (1 << PIN_LEFT_PEDAL) | (1 << PIN_RIGHT_PEDAL)
    imu_regs: bytes = bytes(IMU_REGS)

    def pack(self) -> bytes:
        if len(self.adc) != 6 or any(not 0 <= a <= 1023 for a in self.adc):
            raise SimIoError(f"adc counts must be six values in 0..1023, got {list(self.adc)}")
        if len(self.imu_regs) != IMU_REGS:
            raise SimIoError(f"imu_regs must be {IMU_REGS} bytes")
        return _INPUTS.pack(INPUTS, VERSION, 0, self.tick_ms & 0xFFFFFFFF, *self.adc, self.digital_in, self.imu_regs, 0)

    @staticmethod
    def with_pedals(left: bool, right: bool, **kw: object) -> Inputs:
        """Pedals are active low: pressed pulls the pin to GND."""
        level = (0 if left else 1 << PIN_LEFT_PEDAL) | (0 if right else 1 << PIN_RIGHT_PEDAL)
        return Inputs(digital_in=level, **kw)  # type: ignore[arg-type]


@dataclass
class Outputs:
    digital_out: int
    fw_tick_ms: int
    rx_time: float

    @property
    def run_permit(self) -> bool:
        return bool(self.digital_out & (1 << PIN_RUN_PERMIT))


@dataclass
class SimIoServer:
    """One firmware connection. Not thread-safe: call from the world's loop."""

    path: str
    permit_timeout_s: float = 0.020
    clock: Callable[[], float] = time.monotonic
    hello: tuple[int, int, int] | None = None  # (target, flags, fw_tick_ms)
    last_outputs: Outputs | None = None
    dropped: int = 0
    _listener: socket.socket | None = field(default=None, repr=False)
    _conn: socket.socket | None = field(default=None, repr=False)

    def __post_init__(self) -> None:
        if os.path.exists(self.path):
            os.unlink(self.path)
        self._listener = socket.socket(socket.AF_UNIX, socket.SOCK_SEQPACKET)
        self._listener.bind(self.path)
        self._listener.listen(1)

    @property
    def connected(self) -> bool:
        return self._conn is not None

    def accept(self, timeout: float) -> None:
        assert self._listener is not None
        self._listener.settimeout(timeout)
        try:
            self._conn, _ = self._listener.accept()
        except TimeoutError:
            raise SimIoError(f"no firmware connected to {self.path} within {timeout} s") from None
        self._conn.setblocking(False)

    def send_inputs(self, inputs: Inputs) -> None:
        self._send(inputs.pack())

    def step(self, until_ms: int, timeout: float = 2.0) -> Outputs:
        """Lockstep: let the firmware run until its clock reads ``until_ms``; returns its STEP_DONE."""
        self._send(_STEP.pack(STEP, VERSION, 0, until_ms & 0xFFFFFFFF))
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            for kind, out in self.poll(timeout=max(0.0, deadline - time.monotonic())):
                if kind == STEP_DONE:
                    return out  # type: ignore[return-value]
        raise SimIoError(f"firmware did not finish STEP {until_ms} within {timeout} s")

    def _send(self, pkt: bytes) -> None:
        if self._conn is None:
            raise SimIoError("no firmware connected")
        try:
            self._conn.send(pkt)
        except (BrokenPipeError, ConnectionResetError):
            self._drop()
            raise SimIoError("firmware closed the sim-I/O socket") from None

    def poll(self, timeout: float = 0.0) -> list[tuple[int, object]]:
        """Read what the firmware sent; returns [(type, HELLO tuple | Outputs)]."""
        if self._conn is None:
            return []
        got: list[tuple[int, object]] = []
        self._conn.settimeout(timeout if timeout > 0 else 0.0)
        try:
            while True:
                pkt = self._conn.recv(256)
                if not pkt:
                    self._drop()
                    break
                got.append(self._parse(pkt))
                self._conn.setblocking(False)
        except (BlockingIOError, TimeoutError):
            pass
        except ConnectionResetError:
            self._drop()
        return [g for g in got if g[0] != -1]

    def _parse(self, pkt: bytes) -> tuple[int, object]:
        kind = pkt[0]
        if SIZES.get(kind) != len(pkt) or pkt[1] != VERSION or kind not in (HELLO, OUTPUTS, STEP_DONE):
            self.dropped += 1
            return (-1, None)
        if kind == HELLO:
            _, _, target, flags, tick = _HELLO.unpack(pkt)
            self.hello = (target, flags, tick)
            return (HELLO, self.hello)
        _, _, dout, tick = _OUTPUTS.unpack(pkt)
        self.last_outputs = Outputs(dout, tick, self.clock())
        return (kind, self.last_outputs)

    def _drop(self) -> None:
        if self._conn is not None:
            self._conn.close()
        self._conn = None

    def permit(self, *, lockstep: bool = False) -> bool:
        """Fail-safe run permit (sim-io.md): connected, D7 high, and recent (free-running) or answered."""
        return self.permit_reason(lockstep=lockstep) == "ok"

    def permit_reason(self, *, lockstep: bool = False) -> str:
        """``"ok"``, or why there is no permit (recorded by the world, so a stop can be traced)."""
        out = self.last_outputs
        if self._conn is None:
            return "no firmware connection"
        if out is None:
            return "no outputs yet"
        if not out.run_permit:
            return "D7 low"
        age = self.clock() - out.rx_time
        if not lockstep and age > self.permit_timeout_s:
            return f"outputs stale ({age * 1000:.0f} ms)"
        return "ok"

    def close(self) -> None:
        self._drop()
        if self._listener is not None:
            self._listener.close()
            self._listener = None
        if os.path.exists(self.path):
            os.unlink(self.path)
