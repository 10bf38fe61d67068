"""Decode a recorded bus log (candump ``.log`` and the other python-can formats) back into frames."""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path

import can

from raess import e2e
from raess.codec import Codec
from raess.protocol import ProtocolError


def decode_log(path: str | Path) -> Iterator[tuple[can.Message, str, dict | str]]:
    """Yield ``(message, name, signals)`` per frame; ``name`` is ``"?"`` and signals the reason if undecodable."""
    codec = Codec()
    for msg in can.LogReader(str(path)):
        data = bytes(msg.data)
        try:
            m, signals = codec.decode(msg.arbitration_id, data)
        except ProtocolError as exc:
            yield msg, "?", str(exc)
            continue
        if e2e.crc8_p11(m.frame_id, data) != data[0]:
            yield msg, m.name, "E2E CRC error"
            continue
        yield msg, m.name, signals
