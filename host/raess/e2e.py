"""End-to-end protection of every frame, AUTOSAR E2E Profile 11 style (protocol/README.md, "E2E rules").

Byte 0 is a CRC-8 SAE-J1850 (polynomial 0x1D, start 0x00, no final XOR) over the DataID (low byte, high
byte; DataID = the CAN ID) and payload bytes 1..n-1; the low nibble of byte 1 is the alive counter 0..14.
The receiver classifies each frame (:class:`Status`) and feeds a windowed state machine
(:class:`ReceiverState`: NODATA -> INIT -> VALID <-> INVALID). The firmware's ``e2e.c`` implements the same
rules; ``protocol/vectors/e2e.json`` holds the cases both sides check.
"""

from __future__ import annotations

import enum
from collections import deque
from dataclasses import dataclass, field

COUNTER_MODULUS = 15  # counter values 0..14; 15 never valid


def _make_table() -> list[int]:
    table = []
    for byte in range(256):
        crc = byte
        for _ in range(8):
            crc = ((crc << 1) ^ 0x1D) & 0xFF if crc & 0x80 else (crc << 1) & 0xFF
        table.append(crc)
    return table


_TABLE = _make_table()


def crc8_p11(data_id: int, data: bytes | bytearray) -> int:
    """CRC over DataID (low, high) and ``data[1:]``; ``data[0]`` (the CRC byte itself) is skipped."""
    crc = 0x00
    for b in (data_id & 0xFF, (data_id >> 8) & 0xFF, *data[1:]):
        crc = _TABLE[crc ^ b]
    return crc


def protect(data: bytearray, data_id: int, counter: int) -> bytearray:
    """Write ``counter`` into the low nibble of byte 1 and the CRC into byte 0, in place."""
    if not 0 <= counter < COUNTER_MODULUS:
        raise ValueError(f"E2E counter {counter} outside 0..14")
    if len(data) < 2:
        raise ValueError("E2E needs at least 2 bytes")
    data[1] = (data[1] & 0xF0) | counter
    data[0] = crc8_p11(data_id, data)
    return data


class Status(enum.Enum):
    OK = "OK"  # new data, counter advanced by 1..max_delta (frames may have been lost in between)
    REPEATED = "REPEATED"  # same counter again: not new data
    WRONGSEQUENCE = "WRONGSEQUENCE"  # counter jumped more than max_delta
    ERROR = "ERROR"  # CRC wrong, counter 15, or wrong length


@dataclass
class Checker:
    """Per-message frame check (the P11 ``check`` step)."""

    data_id: int
    length: int = 8
    max_delta: int = 3
    last_counter: int | None = None

    def check(self, data: bytes | bytearray) -> Status:
        if len(data) != self.length:
            return Status.ERROR
        counter = data[1] & 0x0F
        if counter >= COUNTER_MODULUS or data[0] != crc8_p11(self.data_id, data):
            return Status.ERROR
        if self.last_counter is None:
            self.last_counter = counter
            return Status.OK
        delta = (counter - self.last_counter) % COUNTER_MODULUS
        if delta == 0:
            return Status.REPEATED
        # a wrong sequence also resynchronises, so one lost burst costs one frame, not all that follow
        self.last_counter = counter
        return Status.OK if delta <= self.max_delta else Status.WRONGSEQUENCE


class ReceiverState(enum.Enum):
    NODATA = "NODATA"
    INIT = "INIT"
    VALID = "VALID"
    INVALID = "INVALID"


@dataclass
class StateMachine:
    """Windowed E2E state machine (AUTOSAR E2E_SM): only VALID data is acted upon.

    OK counts as good; ERROR and WRONGSEQUENCE as errors; REPEATED as neither.
    """

    window_size: int = 8
    min_ok_init: int = 2
    min_ok_invalid: int = 4
    max_error_valid: int = 1
    state: ReceiverState = ReceiverState.NODATA
    window: deque[Status] = field(default_factory=deque)

    def feed(self, status: Status) -> ReceiverState:
        if self.state is ReceiverState.NODATA and status is Status.ERROR:
            return self.state  # garbage alone does not prove a sender exists
        self.window.append(status)
        while len(self.window) > self.window_size:
            self.window.popleft()
        ok = sum(s is Status.OK for s in self.window)
        err = sum(s in (Status.ERROR, Status.WRONGSEQUENCE) for s in self.window)
        if self.state in (ReceiverState.NODATA, ReceiverState.INIT):
            if err > self.max_error_valid:
                self.state = ReceiverState.INVALID
            elif ok >= self.min_ok_init:
                self.state = ReceiverState.VALID
            else:
                self.state = ReceiverState.INIT
        elif self.state is ReceiverState.VALID:
            if err > self.max_error_valid:
                self.state = ReceiverState.INVALID
        elif ok >= self.min_ok_invalid and err <= self.max_error_valid:
            self.state = ReceiverState.VALID
        return self.state
