"""The world's sim-I/O end against a stand-in firmware client: packet layout and the fail-safe permit."""

from __future__ import annotations

import socket
import struct
from pathlib import Path

import pytest
from raess_sim.simio import HELLO, OUTPUTS, PIN_RUN_PERMIT, STEP_DONE, VERSION, Inputs, SimIoError, SimIoServer


class Clock:
    t = 0.0

    def __call__(self) -> float:
        return self.t


@pytest.fixture
def link(tmp_path: Path):
    clock = Clock()
    server = SimIoServer(str(tmp_path / "io.sock"), permit_timeout_s=0.02, clock=clock)
    fw = socket.socket(socket.AF_UNIX, socket.SOCK_SEQPACKET)
    fw.connect(server.path)
    server.accept(1.0)
    yield server, fw, clock
    fw.close()
    server.close()


def outputs(permit: bool, tick: int, kind: int = OUTPUTS) -> bytes:
    return struct.pack("<BBHI", kind, VERSION, (1 << PIN_RUN_PERMIT) if permit else 0, tick)


def test_inputs_layout_matches_the_spec(link) -> None:
    server, fw, _ = link
    server.send_inputs(Inputs.with_pedals(left=True, right=False, tick_ms=7, adc=(1, 2, 3, 4, 5, 1023)))
    pkt = fw.recv(256)
    assert len(pkt) == 38 and pkt[:2] == bytes([0x10, VERSION])
    tick, *adc = struct.unpack_from("<I6H", pkt, 4)
    assert tick == 7 and adc == [1, 2, 3, 4, 5, 1023]
    (din,) = struct.unpack_from("<H", pkt, 20)
    assert din == 1 << 3  # left pressed (low), right released (high)


def test_permit_needs_connection_high_pin_and_a_recent_update(link) -> None:
    server, fw, clock = link
    assert not server.permit()  # nothing heard yet
    fw.send(struct.pack("<BBBBI", HELLO, VERSION, 0, 0, 0))
    fw.send(outputs(True, 1))
    server.poll(0.2)
    assert server.hello == (0, 0, 0)
    assert server.permit()
    clock.t += 0.021  # no refresh within the timeout
    assert not server.permit()
    fw.send(outputs(True, 30))
    server.poll(0.2)
    assert server.permit()
    fw.send(outputs(False, 31))
    server.poll(0.2)
    assert not server.permit()


def test_closed_socket_drops_the_permit(link) -> None:
    server, fw, _ = link
    fw.send(outputs(True, 1))
    server.poll(0.2)
    assert server.permit()
    fw.close()
    server.poll(0.2)
    assert not server.connected and not server.permit()


def test_malformed_packets_are_dropped_and_counted(link) -> None:
    server, fw, _ = link
    fw.send(b"\x20\x01\x80")  # short
    fw.send(b"\x20\x09" + bytes(6))  # wrong version
    fw.send(b"\x55\x01" + bytes(6))  # unknown type
    fw.send(outputs(True, 2))
    got = server.poll(0.2)
    assert server.dropped == 3 and [k for k, _ in got] == [OUTPUTS]


def test_lockstep_step_waits_for_step_done(link) -> None:
    server, fw, _ = link
    fw.send(outputs(False, 10, STEP_DONE))
    out = server.step(10, timeout=1.0)
    assert out.fw_tick_ms == 10 and not out.run_permit
    assert fw.recv(64)[:1] == b"\x11"


def test_bad_inputs_are_refused() -> None:
    with pytest.raises(SimIoError, match=r"0\.\.1023"):
        Inputs(adc=(0, 0, 0, 0, 0, 2000)).pack()
