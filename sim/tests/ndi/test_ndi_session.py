"""The Combined API state machine, the device model and the line framer, without a transport."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from raess_sim.ndi import NDISim, Occlusion, Session
from raess_sim.ndi.crc import crc16, crc_hex
from raess_sim.ndi.framing import OVERLONG, LineFramer
from raess_sim.ndi.poses import make_pose, matrix_from_quat, quat_from_matrix, rotvec_matrix
from raess_sim.ndi.protocol import encode_command
from raess_sim.ndi.replies import DISABLED, MISSING, VALID, decode_bx, decode_tx


class FakeClock:
    def __init__(self) -> None:
        self.t = 0.0

    def __call__(self) -> float:
        return self.t


def send(s: Session, name: str, params: str = "") -> bytes:
    reply = s.handle_line(encode_command(name, params)[:-1])
    if not reply.startswith(b"\xc4\xa5"):
        assert reply.endswith(b"\r") and crc16(reply[:-5]) == int(reply[-5:-1], 16), reply
        return reply[:-5]
    return reply


def tracking_session(ntools: int = 3, **kw: object) -> tuple[Session, FakeClock]:
    clock = FakeClock()
    s = Session(NDISim(clock=clock, start_time=0.0, **kw))  # type: ignore[arg-type]
    assert send(s, "INIT") == b"OKAY"
    for i in range(ntools):
        assert send(s, "PHRQ", "*********1****") == b"%02X" % (i + 1)
        assert send(s, "PVWR", f"{i + 1:02X}0000" + "AB" * 64) == b"OKAY"
        assert send(s, "PINIT", f"{i + 1:02x}") == b"OKAY"
        assert send(s, "PENA", f"{i + 1:02x}D") == b"OKAY"
    assert send(s, "TSTART") == b"OKAY"
    return s, clock


@pytest.mark.timeout(5)
def test_error_codes() -> None:
    s = Session(NDISim())
    assert send(s, "PHRQ", "*********1****") == b"ERROR0C"  # before INIT
    assert s.handle_line(b"INIT:E3A5") == b"OKAYA896\r"
    assert send(s, "FOO") == b"ERROR01"
    assert s.handle_line(b"INIT:0000") == b"ERROR04" + crc_hex(b"ERROR04") + b"\r"
    assert send(s, "BX", "0801") == b"ERROR0C"  # not tracking
    assert send(s, "PINIT", "05") == b"ERROR2B"
    assert send(s, "PENA", "01D") == b"ERROR2B"
    assert send(s, "GETINFO", "Features.Firmware.Version") == b"ERROR01"
    assert send(s, "COMM", "50000") == b"OKAY"
    assert send(s, "PHRQ", "*********1****") == b"01"
    assert send(s, "PENA", "01D") == b"ERROR0E"  # not initialised
    assert send(s, "PVWR", "01" + "0000" + "00" * 10) == b"ERROR07"
    assert send(s, "TSTART") == b"OKAY"
    assert send(s, "PHRQ", "*********1****") == b"ERROR0C"  # setup command while tracking
    assert send(s, "TSTART") == b"ERROR0C"
    assert send(s, "BX", "FFFF") == b"ERROR07"
    assert send(s, "TSTOP") == b"OKAY"
    assert send(s, "TSTOP") == b"ERROR0C"


@pytest.mark.timeout(5)
def test_phsr_lists_handles_by_state() -> None:
    s = Session(NDISim())
    send(s, "INIT")
    for _ in range(3):
        send(s, "PHRQ", "*********1****")
    assert send(s, "PHSR", "01") == b"00"
    assert send(s, "PHSR", "02") == b"03010010200103001"
    send(s, "PINIT", "01")
    send(s, "PINIT", "02")
    send(s, "PENA", "02D")
    assert send(s, "PHSR", "03") == b"0101011"
    assert send(s, "PHSR", "04") == b"0102031"
    assert send(s, "PHF", "01") == b"OKAY"
    assert send(s, "PHSR") == b"020203103001"
    assert send(s, "PHRQ", "*********1****") == b"01"  # lowest free handle again
    assert send(s, "INIT") == b"OKAY"
    assert send(s, "PHSR", "00") == b"00"


@pytest.mark.timeout(10)
def test_bx_and_tx_frames_follow_the_20hz_clock() -> None:
    s, clock = tracking_session()
    clock.t = 1.01
    a = decode_bx(send(s, "BX", "0801"))
    clock.t = 1.04  # same 50 ms tick: same pose, noise included
    b = decode_bx(send(s, "BX", "0801"))
    assert a == b
    assert [t.frame for t in a.tools] == [60, 60, 60]
    assert [t.status for t in a.tools] == [VALID] * 3
    assert all(t.port_status == 0x31 for t in a.tools)
    clock.t = 1.06
    c = decode_tx(send(s, "TX", "0801"))
    assert [t.frame for t in c.tools] == [63, 63, 63]
    assert c.tools[1].position == pytest.approx(a.tools[1].position, abs=1.5)
    assert c.tools[0].position != pytest.approx(a.tools[0].position, abs=1e-3)


@pytest.mark.timeout(10)
def test_disabled_and_unknown_tools() -> None:
    s, _ = tracking_session(ntools=0, tools=["instrument"])
    send(s, "TSTOP")
    for _ in range(3):
        send(s, "PHRQ", "*********1****")
    send(s, "PINIT", "01")
    send(s, "PENA", "01D")
    send(s, "PINIT", "02")
    send(s, "PENA", "02D")  # handle 02 has no tool in the scene -> never seen
    send(s, "TSTART")
    frame = decode_bx(send(s, "BX"))
    assert [t.status for t in frame.tools] == [VALID, MISSING, DISABLED]


@pytest.mark.timeout(30)
def test_noise_statistics_and_truth() -> None:
    sim = NDISim(clock=FakeClock(), start_time=0.0, noise_rms_mm=0.25, seed=3)
    errs, angles = [], []
    for tick in range(2000):
        m = sim.measure(1, tick)
        truth = sim.pose_source("endoscope", tick / 20)
        assert truth is not None and m.status == VALID
        errs.append(np.linalg.norm(np.array(m.position) - truth[:3, 3]))
        r = matrix_from_quat(m.quaternion).T @ truth[:3, :3]
        angles.append(math.degrees(math.acos(min(1.0, (np.trace(r) - 1) / 2))))
    rms = float(np.sqrt(np.mean(np.square(errs))))
    assert 0.23 < rms < 0.27, rms
    assert max(errs) < 1.5
    assert 0.02 < float(np.mean(angles)) < 0.2


@pytest.mark.timeout(10)
def test_occlusions_volume_and_probability() -> None:
    far = make_pose((0, 0, 0), (0.0, 0.0, -1500.0))
    sim = NDISim(
        pose_source=lambda tool, t: far if tool == "reference" else make_pose((0, 0, 0), (0, 0, -800.0)),
        occlusions=[Occlusion("instrument", 1.0, 2.0)],
        clock=FakeClock(),
        start_time=0.0,
    )
    assert sim.measure(0, 19).status == VALID
    assert sim.measure(0, 20).status == MISSING and not sim.measure(0, 20).out_of_volume
    assert sim.measure(0, 40).status == VALID
    ref = sim.measure(2, 5)
    assert ref.status == MISSING and ref.out_of_volume and sim.port_status_bits(ref) == 0x40  # beyond 1336 mm
    assert NDISim(model="vega", pose_source=lambda tool, t: far).measure(2, 5).status == VALID
    half = NDISim(dropout_probability=0.5, seed=1)
    lost = sum(half.measure(0, k).status == MISSING for k in range(400))
    assert 150 < lost < 250


@pytest.mark.timeout(20)
@settings(max_examples=200, deadline=None)
@given(st.tuples(*[st.floats(-3, 3)] * 3))
def test_quaternion_round_trip(rv: tuple[float, float, float]) -> None:
    rot = rotvec_matrix(np.array(rv))
    q = quat_from_matrix(rot)
    assert q[0] >= 0 and math.isclose(sum(c * c for c in q), 1.0, rel_tol=1e-9)
    assert np.allclose(matrix_from_quat(q), rot, atol=1e-9)


@pytest.mark.timeout(5)
def test_framer() -> None:
    f = LineFramer(max_len=16, idle_reset_s=0.5)
    assert f.feed(b"INIT:E3", 0.0) == []
    assert f.feed(b"A5\rVER:", 0.1) == [b"INIT:E3A5"]
    assert f.feed(b"065EE\r\r\n", 0.2) == [b"VER:065EE"]  # empty lines dropped
    assert f.feed(b"X" * 40, 0.3) == [OVERLONG]
    assert f.feed(b"more\rTSTOP\r", 0.4) == [b"TSTOP"]  # the overlong line is discarded to its CR
    assert f.feed(b"garbage", 0.5) == []
    assert f.feed(b"INIT:E3A5\r", 2.0) == [b"INIT:E3A5"]  # the idle partial line was dropped
    f.feed(b"junk", 2.1)
    f.reset()
    assert f.feed(b"BX\r", 2.2) == [b"BX"]


@pytest.mark.timeout(30)
@settings(max_examples=300, deadline=None)
@given(st.lists(st.binary(max_size=64), max_size=20))
def test_session_answers_every_line_with_a_framed_reply(chunks: list[bytes]) -> None:
    s = Session(NDISim())
    s.handle_line(b"INIT:E3A5")
    f = LineFramer()
    for chunk in chunks:
        for line in f.feed(chunk, 0.0):
            reply = s.overlong() if line is None else s.handle_line(line)
            if reply.startswith(b"\xc4\xa5"):
                decode_bx(reply)
            else:
                assert reply.endswith(b"\r") and crc16(reply[:-5]) == int(reply[-5:-1], 16)
