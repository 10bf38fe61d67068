"""raess.bus over python-can's virtual bus: specs, E2E stamping and checking, freshness, recording, replay."""

from __future__ import annotations

import uuid
from pathlib import Path

import can
import pytest
from raess import e2e
from raess.bus import BusSpecError, Link, Received, Rejected, open_bus, parse_spec
from raess.replay import decode_log
from raess.session import Session


def test_parse_specs() -> None:
    kind, kw = parse_spec("slcan:/dev/pts/3?baud=500000&bitrate=500000")
    assert kind == "slcan" and kw == {
        "channel": "/dev/pts/3",
        "tty_baudrate": 500000,
        "bitrate": 500000,
        "sleep_after_open": 0,
    }
    assert parse_spec("socketcan:vcan0") == ("socketcan", {"channel": "vcan0"})
    _, kw = parse_spec("socketcan:vcan0?ids=0x10,144")
    assert kw["can_filters"] == [{"can_id": 0x10, "can_mask": 0x7FF, "extended": False},
                                 {"can_id": 0x90, "can_mask": 0x7FF, "extended": False}]  # fmt: skip
    assert parse_spec("virtual:x")[0] == "virtual"


@pytest.mark.parametrize(
    ("spec", "why"),
    [
        ("vcan0", "KIND:CHANNEL"),
        ("pcan:x", "unknown kind"),
        ("slcan:/dev/x?baud=fast", "baud"),
        ("slcan:/dev/x?parity=N", "unknown option"),
    ],
)
def test_bad_specs_are_named(spec: str, why: str) -> None:
    with pytest.raises(BusSpecError, match=why):
        parse_spec(spec)


def test_vanished_device_is_a_clear_error() -> None:
    with pytest.raises(BusSpecError, match="/dev/nonexistent"):
        open_bus("slcan:/dev/nonexistent?baud=500000&bitrate=500000")


class FakeClock:
    def __init__(self) -> None:
        self.t = 1000.0

    def __call__(self) -> float:
        return self.t


@pytest.fixture
def pair(tmp_path: Path):
    chan = f"raess-{uuid.uuid4().hex}"
    clock = FakeClock()
    fw_bus, host_bus = open_bus(f"virtual:{chan}"), open_bus(f"virtual:{chan}")
    session = Session(tmp_path / "s")
    fw = Link(fw_bus, node="FW", clock=clock)
    host = Link(host_bus, node="HOST", session=session, clock=clock)
    yield fw, host, clock, session
    fw.close()
    host.close()
    session.close()


def recv(link: Link) -> Received | Rejected:
    r = link.poll(1.0)
    assert r is not None
    return r


def test_frames_arrive_checked_and_valid_after_min_ok(pair) -> None:
    fw, host, _, _ = pair
    for i in range(3):
        fw.send("SafetyState", State="STOP", Reason="POWER_ON", Latched=1, UptimeMs=10 * i)
        r = recv(host)
        assert isinstance(r, Received) and r.status is e2e.Status.OK
        assert r.signals["State"] == "STOP" and r.signals["Reason"] == "POWER_ON"
    assert host.state("SafetyState") is e2e.ReceiverState.VALID


def test_corrupted_frame_is_rejected_and_recorded(pair) -> None:
    fw, host, _, session = pair
    msg = fw.send("Force", Fx=1.0, Fy=0.0, Fz=-2.0, Magnitude=2.24, Zone="NORMAL")
    bad = bytearray(msg.data)
    bad[3] ^= 0x10
    fw.bus.send(can.Message(arbitration_id=msg.arbitration_id, data=bad, is_extended_id=False))
    assert isinstance(recv(host), Received)
    r = recv(host)
    assert isinstance(r, Rejected) and "E2E" in r.reason
    fw.bus.send(can.Message(arbitration_id=0x7AB, data=bytes(8), is_extended_id=False))
    r = recv(host)
    assert isinstance(r, Rejected) and "unknown ID" in r.reason
    assert host.rejected == 2
    events = (session.dir / "events.jsonl").read_text().splitlines()
    assert len(events) == 2 and "frame_rejected" in events[0]


def test_freshness_is_judged_from_sender_clock_not_receive_time(pair) -> None:
    fw, host, clock, _ = pair
    # the firmware sends SafetyState every 10 ms of its own clock, received promptly
    for k in range(5):
        clock.t = 1000.0 + 0.010 * k
        fw.send("SafetyState", UptimeMs=5000 + 10 * k)
        recv(host)
    assert host.is_fresh("SafetyState")
    # a buffered frame: sent at uptime 5040 but only read 200 ms later -> stale although just received
    clock.t = 1000.0 + 0.25
    fw.send("SafetyState", UptimeMs=5050)
    recv(host)
    assert host.age("SafetyState") == pytest.approx(0.2, abs=1e-6)
    assert not host.is_fresh("SafetyState")


def test_frames_without_uptime_inherit_the_conservative_bound(pair) -> None:
    fw, host, clock, _ = pair
    for k in range(3):
        clock.t = 1000.0 + 0.010 * k
        fw.send("SafetyState", UptimeMs=100 + 10 * k)
        recv(host)
        fw.send("Force", Fx=0.5)
        recv(host)
    assert host.is_fresh("Force")
    clock.t += 0.080  # no new uptime-bearing frame: Force's age grows with the sender's clock
    assert not host.is_fresh("Force")


def test_silence_means_stale(pair) -> None:
    _, host, _, _ = pair
    assert not host.is_fresh("SafetyState")
    assert host.age("FwStatus") == float("inf")


def test_repeated_frame_is_not_new_data(pair) -> None:
    fw, host, _, _ = pair
    msg = fw.send("Pedals", LeftPressed=1)
    recv(host)
    fw.bus.send(msg)
    r = recv(host)
    assert isinstance(r, Received) and r.status is e2e.Status.REPEATED


def test_authenticated_command_is_a_data_and_auth_pair(pair) -> None:
    fw, host, _, _ = pair
    data, auth = host.send_command("ConfigCmd", ParamId="PEDAL_DEBOUNCE_MS", PedalDebounceMs=25)
    assert auth.arbitration_id == data.arbitration_id + 1
    r1, r2 = recv(fw), recv(fw)
    assert isinstance(r1, Received) and r1.signals["PedalDebounceMs"] == 25
    assert isinstance(r2, Received) and r2.name == "ConfigAuth"
    assert r2.signals["DataCounter"] == data.data[1] & 0x0F
    with pytest.raises(ValueError, match="not an authenticated"):
        host.send_command("HostHeartbeat", HostUptimeMs=1)


def test_recorded_log_replays_to_the_same_values(pair) -> None:
    fw, host, _, session = pair
    sent = [
        ("FwStatus", {"FwState": "RUN", "UptimeMs": 1234, "FaultFlags": 0, "RejectedFrames": 2}),
        ("ImuAccel", {"Ax": 0.5, "Ay": -9.806, "Az": 0.001}),
        ("Pedals", {"LeftPressed": 1, "LeftPressCount": 3, "LeftStateMs": 420}),
    ]
    received = []
    for name, sig in sent:
        fw.send(name, sig)
        received.append(recv(host))
    host.send("HostHeartbeat", HostState="READY", HostUptimeMs=99)
    session.close()
    replayed = list(decode_log(session.dir / "bus.log"))
    assert [n for _, n, _ in replayed] == ["FwStatus", "ImuAccel", "Pedals", "HostHeartbeat"]
    for (_, _, sig), rec in zip(replayed, received, strict=False):
        assert sig == rec.signals
    assert replayed[3][2]["HostUptimeMs"] == 99


def test_slcan_bus_reads_whole_lines_and_a_poll_never_waits() -> None:
    """raess.bus.SlcanBus over a real pty: frames split across reads, several per read, a BEL error reply."""
    import os
    import pty

    from raess.bus import SlcanBus

    master, slave = pty.openpty()
    bus = SlcanBus(channel=os.ttyname(slave), tty_baudrate=500000, bitrate=500000, sleep_after_open=0)
    try:
        assert bus.recv(0) is None
        os.write(master, b"t0102AB")  # half a line: nothing yet
        assert bus.recv(0.05) is None
        os.write(master, b"CD\r\at0201FF\rt03")
        m1 = bus.recv(1.0)
        m2 = bus.recv(1.0)  # the BEL between them (an error reply) is a line of its own, not a frame
        assert (m1.arbitration_id, bytes(m1.data)) == (0x010, b"\xab\xcd")
        assert (m2.arbitration_id, bytes(m2.data)) == (0x020, b"\xff")
        assert bus.recv(0.01) is None  # the rest of the third line has not come
        os.write(master, b"00\r")
        m3 = bus.recv(1.0)
        assert m3 is not None and m3.arbitration_id == 0x030 and m3.dlc == 0
    finally:
        bus.shutdown()
        os.close(master)
        os.close(slave)


def test_a_flood_is_read_for_the_budget_then_left_waiting_and_the_backlog_recorded(tmp_path: Path) -> None:
    """A reader that drains "until nothing is left" never returns from a bus that never runs dry (measured: a
    procedure read the firmware's frames as they came for 100 ms, sent no heartbeat, HOST_LOST)."""
    from flood_bus import FloodBus

    clock = FakeClock()
    bus = FloodBus(clock, clock_step=0.0001)  # 0.1 ms per frame read
    session = Session(tmp_path / "s")
    host = Link(bus, node="HOST", session=session, clock=clock)
    got = list(host.drain(0.004))
    assert 35 <= len(got) <= 45 and all(isinstance(r, Received) for r in got)
    assert host.backlogged
    assert len(list(host.drain(0.004))) >= 35  # still flooding: one backlog, recorded once
    bus.flooding = False
    assert list(host.drain(0.004)) == [] and not host.backlogged
    session.close()
    kinds = [e.split('"kind": "')[1].split('"')[0] for e in (session.dir / "events.jsonl").read_text().splitlines()]
    assert kinds == ["bus_backlog", "bus_backlog_cleared"]
    host.close()
