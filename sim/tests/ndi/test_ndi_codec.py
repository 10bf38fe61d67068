"""CRC16, command parser and BX/TX reply codecs (docs/protocols.md, "NDI Combined API")."""

from __future__ import annotations

import struct

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from raess_sim.ndi.crc import crc16, crc_hex, text_reply
from raess_sim.ndi.protocol import (
    ERR_BAD_CRC,
    ERR_INVALID,
    CommandError,
    encode_command,
    parse_command,
)
from raess_sim.ndi.replies import (
    DISABLED,
    MISSING,
    VALID,
    FrameReport,
    ToolReport,
    decode_bx,
    decode_tx,
    encode_bx,
    encode_tx,
)

FAST = settings(max_examples=150, deadline=None)


@pytest.mark.timeout(5)
def test_crc_check_values() -> None:
    assert crc_hex(b"INIT:") == b"E3A5"
    assert text_reply(b"OKAY") == b"OKAYA896\r"
    assert text_reply(b"RESET") == b"RESETBE6F\r"
    assert crc_hex(b"VER:0") == b"65EE"  # ndiSerialProbe's hard-coded "VER:065EE"
    assert crc_hex(b"GETINFO:Features.Firmware.Version") == b"0492"
    assert crc16(b"123456789") == 0xBB3D  # the CRC-16/ARC catalogue check value


@pytest.mark.timeout(20)
@FAST
@given(st.binary(max_size=300))
def test_crc_residue_is_zero(data: bytes) -> None:
    """Appending the CRC little-endian gives 0: why ndicapi can check a BX body CRC over header+body."""
    assert crc16(data + struct.pack("<H", crc16(data))) == 0


_NAMES = st.text(alphabet="ABCDEFGHIJKLMNOPQRSTUVWXYZ0123456789", min_size=1, max_size=8)
_PARAMS = st.text(alphabet=st.characters(min_codepoint=0x20, max_codepoint=0x7E), max_size=140)


@pytest.mark.timeout(20)
@FAST
@given(_NAMES, _PARAMS)
def test_command_round_trip(name: str, params: str) -> None:
    cmd = parse_command(encode_command(name, params)[:-1])
    assert (cmd.name, cmd.params, cmd.has_crc) == (name, params, True)


@pytest.mark.timeout(20)
@FAST
@given(_NAMES, _PARAMS, st.integers(0, 3), st.sampled_from("0123456789ABCDEF"))
def test_corrupted_crc_is_error04(name: str, params: str, pos: int, digit: str) -> None:
    line = bytearray(encode_command(name, params)[:-1])
    i = len(line) - 4 + pos
    if chr(line[i]) == digit:
        return
    line[i] = ord(digit)
    with pytest.raises(CommandError) as err:
        parse_command(bytes(line))
    assert err.value.code == ERR_BAD_CRC


@pytest.mark.timeout(20)
@FAST
@given(st.binary(max_size=200))
def test_parser_raises_only_command_errors(line: bytes) -> None:
    try:
        cmd = parse_command(line)
    except CommandError as exc:
        assert exc.code in (0x01, 0x02, 0x04)
    else:
        assert cmd.name and cmd.name.isalnum()


@pytest.mark.timeout(5)
def test_parser_forms() -> None:
    assert parse_command(b"INIT:E3A5").name == "INIT"
    assert parse_command(b"VER 4") == parse_command(b"VER 4")
    assert parse_command(b"VER 4").params == "4" and not parse_command(b"VER 4").has_crc
    assert parse_command(b"TSTOP").params == ""
    assert parse_command(b"PHF:01" + crc_hex(b"PHF:01")).params == "01"
    for bad, code in [(b"INIT:", ERR_BAD_CRC), (b"INIT:E3A6", ERR_BAD_CRC), (b"init:E3A5", ERR_INVALID),
                      (b"INIT;E3A5", ERR_INVALID), (b"\xffINIT", ERR_INVALID)]:  # fmt: skip
        with pytest.raises(CommandError) as err:
            parse_command(bad)
        assert err.value.code == code, bad


_F32 = st.floats(-9999, 9999, width=32, allow_nan=False)  # TX carries +-9999.99 mm
_QUAT = st.tuples(*[st.floats(-1, 1, width=32)] * 4)
_TOOL = st.builds(
    ToolReport,
    handle=st.integers(1, 255),
    status=st.sampled_from([VALID, MISSING, DISABLED]),
    quaternion=_QUAT,
    position=st.tuples(_F32, _F32, _F32),
    rms=st.floats(0, 8, width=32),
    port_status=st.integers(0, 2**32 - 1),
    frame=st.integers(0, 2**32 - 1),
)
_FRAME = st.builds(FrameReport, tools=st.lists(_TOOL, max_size=8).map(tuple), system_status=st.integers(0, 0xFFFF))


def _expected(report: FrameReport, tx: bool = False) -> FrameReport:
    """What survives the wire: no pose unless VALID; for DISABLED, BX sends only the handle (TX still
    sends port status and frame)."""
    tools = []
    for t in report.tools:
        if t.status == DISABLED and not tx:
            tools.append(ToolReport(t.handle, DISABLED))
        elif t.status != VALID:
            tools.append(ToolReport(t.handle, t.status, port_status=t.port_status, frame=t.frame))
        else:
            tools.append(t)
    return FrameReport(tuple(tools), report.system_status)


@pytest.mark.timeout(30)
@FAST
@given(_FRAME)
def test_bx_round_trip(report: FrameReport) -> None:
    assert decode_bx(encode_bx(report)) == _expected(report)


@pytest.mark.timeout(30)
@FAST
@given(_FRAME, st.data())
def test_bx_corruption_is_detected(report: FrameReport, data: st.DataObject) -> None:
    wire = bytearray(encode_bx(report))
    i = data.draw(st.integers(0, len(wire) - 1))
    wire[i] ^= data.draw(st.integers(1, 255))
    with pytest.raises(ValueError):
        decode_bx(bytes(wire))


@pytest.mark.timeout(30)
@FAST
@given(_FRAME)
def test_tx_round_trip(report: FrameReport) -> None:
    decoded = decode_tx(encode_tx(report))
    expected = _expected(report, tx=True)
    assert decoded.system_status == expected.system_status
    assert len(decoded.tools) == len(expected.tools)
    for got, want in zip(decoded.tools, expected.tools, strict=True):
        assert (got.handle, got.status, got.port_status, got.frame) == (
            want.handle,
            want.status,
            want.port_status,
            want.frame,
        )
        assert got.quaternion == pytest.approx(want.quaternion, abs=0.5e-4 + 1e-9)
        assert got.position == pytest.approx(want.position, abs=0.5e-2 + 1e-6)
        assert got.rms == pytest.approx(want.rms, abs=0.5e-4 + 1e-9)


@pytest.mark.timeout(5)
def test_tx_layout_matches_ndicapi_offsets() -> None:
    """ndiGetTXTransform reads q at 0/6/12/18 (6 chars), x y z at 24/31/38 (7), error at 45 (6)."""
    text = encode_tx(FrameReport((ToolReport(1, VALID, (1, 0, 0, 0), (-12.34, 5.0, -1100.5), 0.25, 0x31, 0x2A),)))
    assert text == b"0101+10000+00000+00000+00000-001234+000500-110050+02500000000310000002A\n0000"
