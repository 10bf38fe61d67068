"""BX (binary) and TX (text) tracking replies: encoders and decoders (docs/protocols.md, "NDI Combined API").

BX: ``C4 A5``, u16le body length, u16le CRC16 of those 4 bytes, body, u16le CRC16 of the body. Body:
u8 handle count; per handle u8 handle, u8 status (1 valid, 2 missing, 4 disabled); unless missing or
disabled 8 x f32le (q0 qx qy qz, x y z in mm, RMS error); unless disabled u32le port status + u32le frame
number; then u16le system status. (Reply option 0x0001; option 0x0800 changes nothing in this layout.)

TX: 2 hex handle count; per handle ``HH`` + 51 characters (``+NNNNN`` x 4 quaternion x 1e-4,
``+NNNNNN`` x 3 position x 0.01 mm, ``+NNNNN`` RMS error x 1e-4) or ``MISSING`` / ``DISABLED``, then
8 hex port status, 8 hex frame number, LF; then 4 hex system status. The CRC and CR are added by
:func:`raess_sim.ndi.crc.text_reply`. Positions are a sign and 6 digits (7 characters: ndicapi's
``ndiGetTXTransform`` reads them at offsets 24/31/38).
"""

from __future__ import annotations

import struct
from dataclasses import dataclass

from raess_sim.ndi.crc import crc16

VALID, MISSING, DISABLED = 0x01, 0x02, 0x04
# port status bits (API guide, PHSR / BX port status)
PORT_OCCUPIED, PORT_INITIALISED, PORT_ENABLED, PORT_OUT_OF_VOLUME = 0x01, 0x10, 0x20, 0x40

BX_START = b"\xc4\xa5"
_HDR = struct.Struct("<2sH")
_POSE = struct.Struct("<8f")
_STATUS_FRAME = struct.Struct("<II")
_TX_QUAT, _TX_POS, _TX_ERR = 1e-4, 1e-2, 1e-4


@dataclass(frozen=True)
class ToolReport:
    """One handle in a BX/TX reply. Quaternion is (q0, qx, qy, qz); position in mm."""

    handle: int
    status: int = VALID
    quaternion: tuple[float, float, float, float] = (1.0, 0.0, 0.0, 0.0)
    position: tuple[float, float, float] = (0.0, 0.0, 0.0)
    rms: float = 0.0
    port_status: int = 0
    frame: int = 0


@dataclass(frozen=True)
class FrameReport:
    """A whole BX/TX reply."""

    tools: tuple[ToolReport, ...]
    system_status: int = 0


def encode_bx(report: FrameReport) -> bytes:
    """The binary BX reply, header and CRCs included."""
    body = bytearray([len(report.tools)])
    for tool in report.tools:
        body += bytes([tool.handle, tool.status])
        if tool.status == DISABLED:
            continue
        if tool.status == VALID:
            body += _POSE.pack(*tool.quaternion, *tool.position, tool.rms)
        body += _STATUS_FRAME.pack(tool.port_status & 0xFFFFFFFF, tool.frame & 0xFFFFFFFF)
    body += struct.pack("<H", report.system_status & 0xFFFF)
    header = _HDR.pack(BX_START, len(body))
    return header + struct.pack("<H", crc16(header)) + bytes(body) + struct.pack("<H", crc16(bytes(body)))


def decode_bx(data: bytes) -> FrameReport:
    """Parse a binary BX reply; ``ValueError`` for a bad header, length or CRC."""
    if len(data) < 8 or data[:2] != BX_START:
        raise ValueError("not a BX reply")
    (length,) = struct.unpack_from("<H", data, 2)
    (hcrc,) = struct.unpack_from("<H", data, 4)
    if hcrc != crc16(data[:4]):
        raise ValueError("bad BX header CRC")
    if len(data) != length + 8:
        raise ValueError(f"BX length {len(data)} != {length + 8}")
    body = data[6 : 6 + length]
    if struct.unpack_from("<H", data, 6 + length)[0] != crc16(body):
        raise ValueError("bad BX body CRC")
    tools = []
    pos = 1
    try:
        for _ in range(body[0]):
            handle, status = body[pos], body[pos + 1]
            pos += 2
            if status == DISABLED:
                tools.append(ToolReport(handle, status))
                continue
            quat: tuple[float, ...] = (1.0, 0.0, 0.0, 0.0)
            xyz: tuple[float, ...] = (0.0, 0.0, 0.0)
            rms = 0.0
            if status == VALID:
                vals = _POSE.unpack_from(body, pos)
                pos += _POSE.size
                quat, xyz, rms = vals[0:4], vals[4:7], vals[7]
            port_status, frame = _STATUS_FRAME.unpack_from(body, pos)
            pos += _STATUS_FRAME.size
            tools.append(ToolReport(handle, status, quat, xyz, rms, port_status, frame))  # type: ignore[arg-type]
        (system_status,) = struct.unpack_from("<H", body, pos)
    except (IndexError, struct.error) as exc:
        raise ValueError("truncated BX body") from exc
    if pos + 2 != len(body):
        raise ValueError("trailing bytes in BX body")
    return FrameReport(tuple(tools), system_status)


def _signed(value: float, scale: float, digits: int) -> str:
    limit = 10**digits - 1
    n = max(-limit, min(limit, round(value / scale)))
    return f"{n:+0{digits + 1}d}"


def encode_tx(report: FrameReport) -> bytes:
    """The TX reply text (no CRC, no CR)."""
    parts = [f"{len(report.tools):02X}"]
    for tool in report.tools:
        parts.append(f"{tool.handle:02X}")
        if tool.status == VALID:
            parts.extend(_signed(q, _TX_QUAT, 5) for q in tool.quaternion)
            parts.extend(_signed(p, _TX_POS, 6) for p in tool.position)
            parts.append(_signed(tool.rms, _TX_ERR, 5))
        else:
            parts.append("MISSING" if tool.status == MISSING else "DISABLED")
        parts.append(f"{tool.port_status & 0xFFFFFFFF:08X}{tool.frame & 0xFFFFFFFF:08X}\n")
    parts.append(f"{report.system_status & 0xFFFF:04X}")
    return "".join(parts).encode()


def decode_tx(data: bytes) -> FrameReport:
    """Parse TX reply text (CRC and CR already removed); ``ValueError`` if malformed."""
    text = data.decode("ascii")
    try:
        count = int(text[0:2], 16)
        pos = 2
        tools = []
        for _ in range(count):
            handle = int(text[pos : pos + 2], 16)
            pos += 2
            status, quat, xyz, rms = VALID, (1.0, 0.0, 0.0, 0.0), (0.0, 0.0, 0.0), 0.0
            if text.startswith("MISSING", pos):
                status, pos = MISSING, pos + 7
            elif text.startswith("DISABLED", pos):
                status, pos = DISABLED, pos + 8
            else:
                f = text[pos : pos + 51]
                if len(f) != 51 or any(f[i] not in "+-" for i in (0, 6, 12, 18, 24, 31, 38, 45)):
                    raise ValueError("bad TX transform")
                quat = tuple(int(f[i : i + 6]) * _TX_QUAT for i in (0, 6, 12, 18))  # type: ignore[assignment]
                xyz = tuple(int(f[i : i + 7]) * _TX_POS for i in (24, 31, 38))  # type: ignore[assignment]
                rms = int(f[45:51]) * _TX_ERR
                pos += 51
            port_status, frame = int(text[pos : pos + 8], 16), int(text[pos + 8 : pos + 16], 16)
            pos += 16
            if text[pos : pos + 1] != "\n":
                raise ValueError("TX handle record not ended by LF")
            pos += 1
            tools.append(ToolReport(handle, status, quat, xyz, rms, port_status, frame))
        if len(text) != pos + 4:
            raise ValueError("bad TX system status")
        return FrameReport(tuple(tools), int(text[pos:], 16))
    except (IndexError, ValueError) as exc:
        raise ValueError(f"malformed TX reply: {exc}") from exc
