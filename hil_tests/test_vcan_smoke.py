"""Smoke test of real SocketCAN on vcan0 through python-can.

Runs where the kernel has AF_CAN and vcan0 is up: directly, or inside the VM that `tools/vm/with-vcan.sh`
boots when the host kernel lacks AF_CAN. Without vcan0 the tests skip, except under CI=true where they fail:
a CI run must never pass by silently not exercising SocketCAN.
"""

from __future__ import annotations

import contextlib
import os
import socket
import time
from collections.abc import Iterator
from pathlib import Path

import can
import pytest

pytestmark = [pytest.mark.vcan, pytest.mark.timeout(60)]

CHANNEL = "vcan0"
# generous: Python runs several times slower inside the TCG VM
RECV_TIMEOUT_S = 5.0

FRAMES = [
    can.Message(arbitration_id=0x123, is_extended_id=False, data=bytes([0xDE, 0xAD, 0xBE, 0xEF])),
    can.Message(arbitration_id=0x7FF, is_extended_id=False, data=b""),
    can.Message(arbitration_id=0x000, is_extended_id=False, data=bytes(range(8))),
    can.Message(arbitration_id=0x1ABCDEF0, is_extended_id=True, data=bytes([1, 2, 3])),
    can.Message(arbitration_id=0x00000001, is_extended_id=True, data=bytes([0xFF] * 8)),
]

# vcan0 may be shared with other processes on a host that has AF_CAN: only accept our own frame ids
FILTERS = [
    {"can_id": m.arbitration_id, "can_mask": 0x1FFFFFFF if m.is_extended_id else 0x7FF, "extended": m.is_extended_id}
    for m in FRAMES
]


def _vcan_problem() -> str | None:
    """Why vcan0 cannot be used, or None when it can."""
    af_can = getattr(socket, "AF_CAN", None)
    if af_can is None:
        return "this Python has no socket.AF_CAN"
    try:
        with socket.socket(af_can, socket.SOCK_RAW, socket.CAN_RAW) as s:
            s.bind((CHANNEL,))
    except OSError as exc:
        return f"cannot bind a CAN_RAW socket to {CHANNEL}: {exc}"
    return None


def _require_vcan() -> None:
    problem = _vcan_problem()
    if problem is None:
        return
    msg = f"SocketCAN {CHANNEL} unavailable ({problem}); run under tools/vm/with-vcan.sh"
    if os.environ.get("CI") == "true":
        pytest.fail(f"CI=true: {msg}", pytrace=False)
    pytest.skip(msg)


@contextlib.contextmanager
def _buses(**rx_kwargs: object) -> Iterator[tuple[can.BusABC, can.BusABC]]:
    _require_vcan()
    with (
        can.Bus(interface="socketcan", channel=CHANNEL, receive_own_messages=False) as tx,
        can.Bus(
            interface="socketcan", channel=CHANNEL, receive_own_messages=False, can_filters=FILTERS, **rx_kwargs
        ) as rx,
    ):
        yield tx, rx


def _same_frame(got: can.Message, want: can.Message) -> bool:
    return (
        got.arbitration_id == want.arbitration_id
        and got.is_extended_id == want.is_extended_id
        and got.dlc == len(want.data)
        and bytes(got.data) == bytes(want.data)
        and not got.is_remote_frame
        and not got.is_error_frame
    )


def _describe(m: can.Message) -> str:
    return f"{m.arbitration_id:#x}{' ext' if m.is_extended_id else ''} [{bytes(m.data).hex()}]"


def test_standard_and_extended_frames_round_trip() -> None:
    with _buses() as (tx, rx):
        for want in FRAMES:
            tx.send(want, timeout=RECV_TIMEOUT_S)
            got = rx.recv(timeout=RECV_TIMEOUT_S)
            assert got is not None, f"no frame received for {_describe(want)}"
            assert _same_frame(got, want), f"sent {_describe(want)}, received {_describe(got)}"
            assert got.channel == CHANNEL
        # receive_own_messages=False: the sender must not see its own frames
        assert tx.recv(timeout=0.2) is None


def test_notifier_logger_writes_candump_log_that_logreader_reads_back(tmp_path: Path) -> None:
    path = tmp_path / "vcan0.log"
    with _buses() as (tx, rx):
        seen = can.BufferedReader()
        logger = can.Logger(path)
        notifier = can.Notifier(rx, [logger, seen])
        try:
            for m in FRAMES:
                tx.send(m, timeout=RECV_TIMEOUT_S)
            received: list[can.Message] = []
            deadline = time.monotonic() + RECV_TIMEOUT_S
            while len(received) < len(FRAMES) and time.monotonic() < deadline:
                got = seen.get_message(timeout=0.1)
                if got is not None:
                    received.append(got)
        finally:
            notifier.stop()
            logger.stop()
    assert len(received) == len(FRAMES), f"notifier delivered {len(received)} of {len(FRAMES)} frames"

    text = path.read_text()
    # candump -l format: "(1700000000.123456) vcan0 123#DEADBEEF"
    lines = text.splitlines()
    assert len(lines) == len(FRAMES), text
    assert lines[0].startswith("(") and f") {CHANNEL} 123#DEADBEEF" in lines[0], lines[0]
    assert f" {CHANNEL} 1ABCDEF0#010203" in lines[3], lines[3]

    read_back = list(can.LogReader(path))
    assert len(read_back) == len(FRAMES)
    for got, live, want in zip(read_back, received, FRAMES, strict=True):
        assert _same_frame(got, want), f"logged {_describe(want)}, read back {_describe(got)}"
        assert got.channel == CHANNEL
        assert got.timestamp == pytest.approx(live.timestamp, abs=1e-6)
