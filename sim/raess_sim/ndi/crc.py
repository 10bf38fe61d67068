"""CRC-16/ARC as the NDI Combined API uses it (docs/protocols.md, "NDI Combined API").

Polynomial x^16 + x^15 + x^2 + 1 (0x8005, reflected 0xA001), initial value 0, no final XOR: the
``CalcCRC16`` routine of NDI's API guide that ndicapi copies. Check values: ``INIT:`` -> ``E3A5``,
``OKAY`` -> ``A896``, ``RESET`` -> ``BE6F``.
"""

from __future__ import annotations


def _table() -> tuple[int, ...]:
    out = []
    for byte in range(256):
        crc = byte
        for _ in range(8):
            crc = (crc >> 1) ^ 0xA001 if crc & 1 else crc >> 1
        out.append(crc)
    return tuple(out)


_TABLE = _table()


def crc16(data: bytes, crc: int = 0) -> int:
    """CRC-16/ARC of ``data``, continuing from ``crc`` (0 for a fresh computation)."""
    for byte in data:
        crc = (crc >> 8) ^ _TABLE[(crc ^ byte) & 0xFF]
    return crc


def crc_hex(data: bytes) -> bytes:
    """The four upper-case hex digits NDI appends to text commands and replies."""
    return b"%04X" % crc16(data)


def text_reply(text: bytes) -> bytes:
    """Frame a text reply: ``text`` + 4 hex CRC16 + CR (API guide, "Reply format")."""
    return text + crc_hex(text) + b"\r"
