"""Loopback of the native firmware over its SLCAN pty: heartbeats, authenticated config, rejects, exit.

Starts ``firmware/build/native/raess-fw --pty-link <tmp>/fw.pty`` and talks to it with python-can's
``slcan`` interface, decoding with cantools from protocol/raess.dbc and checking the E2E protection with
the independent PyPI ``autosar-e2e`` implementation. E2E stamping is done here for now; it moves into
``raess.bus`` later.
"""

from __future__ import annotations

import itertools
import os
import select
import signal
import socket
import struct
import subprocess
import time
from collections.abc import Iterator
from pathlib import Path

import can
import cantools
import pytest
from e2e.p11 import E2E_P11_DATAID_BOTH, e2e_p11_check, e2e_p11_protect
from raess import secoc
from raess.config import load_config
from raess.paths import repo_root

ROOT = Path(__file__).resolve().parents[1]
FW = ROOT / "firmware" / "build" / "native" / "raess-fw"
DB = cantools.database.load_file(str(ROOT / "protocol" / "raess.dbc"))
KEY = secoc.read_key(repo_root() / load_config()["security"]["key_file"]).key


def _wait_line(proc: subprocess.Popen[bytes], timeout: float) -> str:
    assert proc.stdout is not None
    deadline = time.monotonic() + timeout
    buf = b""
    while not buf.endswith(b"\n"):
        left = deadline - time.monotonic()
        if left <= 0 or not select.select([proc.stdout], [], [], left)[0]:
            raise AssertionError(f"raess-fw printed no pty line within {timeout} s (got {buf!r})")
        chunk = os.read(proc.stdout.fileno(), 1)
        if not chunk:
            raise AssertionError(f"raess-fw exited early with {proc.wait()}: {buf!r}")
        buf += chunk
    return buf.decode()


@pytest.fixture
def firmware(tmp_path: Path) -> Iterator[tuple[subprocess.Popen[bytes], str, Path]]:
    if not FW.exists():
        pytest.fail(f"{FW} missing: run `make -C firmware native` first")
    link = tmp_path / "fw.pty"
    proc = subprocess.Popen([str(FW), "--pty-link", str(link)], stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    try:
        line = _wait_line(proc, 5.0)
        assert line.startswith("slcan pty: /dev/pts/"), line
        pty = line.split(": ", 1)[1].strip()
        assert os.path.realpath(link) == pty
        yield proc, pty, link
    finally:
        if proc.poll() is None:
            proc.send_signal(signal.SIGTERM)
            try:
                proc.wait(5)
            except subprocess.TimeoutExpired:
                proc.kill()
                proc.wait()


@pytest.fixture
def bus(firmware: tuple[subprocess.Popen[bytes], str, Path]) -> Iterator[can.BusABC]:
    _, pty, _ = firmware
    b = can.Bus(interface="slcan", channel=pty, ttyBaudrate=500000, bitrate=500000, sleep_after_open=0)
    try:
        yield b
    finally:
        b.shutdown()


class Host:
    """The host's side of the link: stamps E2E per message, collects decoded, CRC-checked frames."""

    def __init__(self, bus: can.BusABC) -> None:
        self.bus = bus
        self.counters: dict[int, int] = {}
        self.sent: dict[str, bytes] = {}  # the last payload sent per message (what a MAC covers)

    def send(self, name: str, signals: dict[str, int], *, corrupt: bool = False) -> int:
        msg = DB.get_message_by_name(name)
        values = {s.name: 0 for s in msg.signals if not s.multiplexer_ids}
        values.update(signals)
        data = bytearray(msg.encode(values, scaling=False, strict=True))
        counter = self.counters.get(msg.frame_id, 0)
        self.counters[msg.frame_id] = (counter + 1) % 15
        data[1] = (data[1] & 0xF0) | counter
        e2e_p11_protect(data, msg.frame_id, data_id_mode=E2E_P11_DATAID_BOTH, increment_counter=False)
        if corrupt:
            data[0] ^= 0x01
        self.bus.send(can.Message(arbitration_id=msg.frame_id, is_extended_id=False, data=data))
        self.sent[name] = bytes(data)
        return counter

    def frames(self, name: str, timeout: float, count: int = 1, pred=lambda d: True) -> list[dict]:
        """Collect count frames of message name (decoded raw) matching pred, checking every CRC seen."""
        frame_id = DB.get_message_by_name(name).frame_id
        out: list[dict] = []
        deadline = time.monotonic() + timeout
        while len(out) < count and time.monotonic() < deadline:
            m = self.bus.recv(timeout=max(0.0, deadline - time.monotonic()))
            if m is None:
                break
            assert e2e_p11_check(bytearray(m.data), m.arbitration_id), f"bad CRC: {m}"
            if m.arbitration_id != frame_id:
                continue
            d = DB.decode_message(m.arbitration_id, m.data, decode_choices=False, scaling=False)
            if pred(d):
                out.append(d)
        return out


@pytest.mark.timeout(30)
def test_heartbeat_and_safety_state(bus: can.BusABC) -> None:
    host = Host(bus)
    status = host.frames("FwStatus", timeout=3.0, count=8)
    assert len(status) == 8, "FwStatus frames missing"
    # rate from the firmware's own clock (a pty buffers: receive time says little)
    # (mean period within 10 %, single steps loosely: a loaded CI machine may delay one tick)
    up = [s["UptimeMs"] for s in status]
    steps = [b - a for a, b in itertools.pairwise(up)]
    assert 90 <= (up[-1] - up[0]) / len(steps) <= 110 and all(50 <= x <= 150 for x in steps), steps
    counters = [s["E2E_Counter"] for s in status]
    assert all((b - a) % 15 == 1 for a, b in itertools.pairwise(counters)), counters
    assert status[-1]["FwState"] == 1  # RUN
    safety = host.frames("SafetyState", timeout=2.0, count=5)
    assert len(safety) == 5
    s = safety[-1]
    assert (s["State"], s["Reason"], s["Latched"], s["RunPermit"]) == (2, 1, 1, 0)  # STOP, POWER_ON
    up = [x["UptimeMs"] for x in safety]
    steps = [b - a for a, b in itertools.pairwise(up)]
    assert 9 <= (up[-1] - up[0]) / len(steps) <= 11 and all(1 <= x <= 30 for x in steps), steps


def _config(host: Host, param: str, raw: int, param_id: int) -> dict:
    # the MAC by hand (PyPI siphash24 over the layout of protocol/README.md), fresh above the floor
    fresh = host.frames("AuthStatus", timeout=2.0)[0]["FreshnessFloor"] + 1
    counter = host.send("ConfigCmd", {"ParamId": param_id, param: raw})
    mac = secoc.mac(KEY, 0x80, host.sent["ConfigCmd"], fresh)
    host.send("ConfigAuth", {"DataCounter": counter, "FreshnessLow": fresh & 0xFFFF, "Mac": mac})
    acks = host.frames("CmdAck", timeout=3.0, pred=lambda d: d["AckedCounter"] == counter)
    assert acks, "no CmdAck"
    ack = acks[0]
    assert ack["AckedId"] == 0x80 and ack["ParamId"] == param_id and ack["Detail"] == 0
    return ack


@pytest.mark.timeout(30)
def test_config_ok_and_out_of_range(bus: can.BusABC) -> None:
    host = Host(bus)
    assert _config(host, "PedalDebounceMs", 25, 5)["Result"] == 0  # OK
    # inside the DBC signal range but outside the configuration's range (1..200 ms): not applied
    assert _config(host, "PedalDebounceMs", 500, 5)["Result"] == 2  # OUT_OF_RANGE


@pytest.mark.timeout(30)
def test_config_without_auth_times_out(bus: can.BusABC) -> None:
    host = Host(bus)
    counter = host.send("ConfigCmd", {"ParamId": 5, "PedalDebounceMs": 30})
    acks = host.frames("CmdAck", timeout=3.0, pred=lambda d: d["AckedCounter"] == counter)
    assert acks and acks[0]["Result"] == 5  # AUTH_TIMEOUT


@pytest.mark.timeout(30)
def test_bad_crc_is_rejected(bus: can.BusABC) -> None:
    host = Host(bus)
    before = host.frames("FwStatus", timeout=2.0)[0]["RejectedFrames"]
    for _ in range(3):
        host.send("HostHeartbeat", {"HostState": 1, "HostUptimeMs": 1}, corrupt=True)
    bus.send(can.Message(arbitration_id=0x7FF, is_extended_id=False, data=bytes(8)))  # unknown ID
    time.sleep(0.15)

    def grown(d: dict) -> bool:
        return (d["RejectedFrames"] - before) % 256 >= 4

    assert host.frames("FwStatus", timeout=2.0, pred=grown), "RejectedFrames did not grow by 4"


@pytest.mark.timeout(30)
def test_sigterm_exits_cleanly(firmware: tuple[subprocess.Popen[bytes], str, Path]) -> None:
    proc, pty, link = firmware
    b = can.Bus(interface="slcan", channel=pty, ttyBaudrate=500000, bitrate=500000, sleep_after_open=0)
    try:
        assert Host(b).frames("FwStatus", timeout=2.0)
    finally:
        b.shutdown()  # the reader goes away: the firmware must keep running
    time.sleep(0.3)
    assert proc.poll() is None
    proc.send_signal(signal.SIGTERM)
    assert proc.wait(5) == 0
    assert not link.exists() and not link.is_symlink()


@pytest.mark.timeout(30)
def test_simio_lockstep(tmp_path: Path) -> None:
    """The firmware end of protocol/sim-io.md: HELLO, OUTPUTS with the permit low, STEP -> STEP_DONE."""
    path = tmp_path / "io.sock"
    srv = socket.socket(socket.AF_UNIX, socket.SOCK_SEQPACKET)
    srv.bind(str(path))
    srv.listen(1)
    srv.settimeout(5)
    proc = subprocess.Popen(
        [str(FW), "--pty-link", str(tmp_path / "fw.pty"), "--sim-io", str(path), "--lockstep"],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
    )
    try:
        conn, _ = srv.accept()
        conn.settimeout(5)
        _wait_line(proc, 5.0)
        hello = conn.recv(64)
        assert len(hello) == 8 and hello[:4] == bytes([0x01, 1, 0, 1])  # HELLO v1, native, lockstep
        inputs = struct.pack("<BBHI6HH14sH", 0x10, 1, 0, 0, *([512] * 6), 0xFFFF, bytes(14), 0)
        conn.send(inputs)
        conn.send(struct.pack("<BBHI", 0x11, 1, 0, 250))  # STEP until 250 ms
        while True:
            pkt = conn.recv(64)
            assert len(pkt) == 8, pkt
            kind, ver, dout, tick = struct.unpack("<BBHI", pkt)
            assert ver == 1 and not dout & 0x80, pkt  # run permit (D7) low
            if kind == 0x21:
                break
            assert kind == 0x20
        assert tick == 250
        conn.send(struct.pack("<BBHI", 0x11, 1, 0, 260))
        while (pkt := conn.recv(64))[0] != 0x21:
            pass
        assert struct.unpack("<BBHI", pkt)[3] == 260
        proc.send_signal(signal.SIGTERM)
        assert proc.wait(5) == 0
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
        srv.close()
