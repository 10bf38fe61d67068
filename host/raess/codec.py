"""Encode and decode catalogue frames with cantools, with E2E stamping and strict range checks.

Out-of-range values are rejected with an error naming message, signal, value and range; never clipped.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import Any

import cantools
from cantools.database.can import Database, Message

from raess import e2e
from raess.protocol import E2E_COUNTER, E2E_CRC, ProtocolError, load_dbc


class Codec:
    def __init__(self, db: Database | None = None) -> None:
        self.db = db or load_dbc()

    def message(self, name_or_id: str | int) -> Message:
        try:
            if isinstance(name_or_id, int):
                return self.db.get_message_by_frame_id(name_or_id)
            return self.db.get_message_by_name(name_or_id)
        except KeyError:
            raise ProtocolError(f"unknown message {name_or_id!r}") from None

    def encode(self, name: str, signals: Mapping[str, Any], counter: int) -> bytes:
        """Physical signal values (E2E fields excluded) -> 8 protected bytes."""
        msg = self.message(name)
        values = dict(signals)
        known = {s.name for s in msg.signals}
        unknown = set(values) - known
        if unknown:
            raise ProtocolError(
                f"{name}: no signal(s) {sorted(unknown)} (has {sorted(known - {E2E_CRC, E2E_COUNTER})})"
            )
        for key, value in values.items():
            if isinstance(value, float) and not math.isfinite(value):
                raise ProtocolError(f"{name}.{key}: {value} is not a finite number")
        values[E2E_CRC] = 0
        values[E2E_COUNTER] = 0
        for sig in msg.signals:
            if sig.name not in values and not sig.multiplexer_ids:
                values[sig.name] = 0  # spare-free catalogue: an unset field is sent as raw 0
        try:
            data = bytearray(msg.encode(values, strict=True, padding=False))
        except (cantools.database.errors.EncodeError, KeyError, ValueError, TypeError) as exc:
            raise ProtocolError(f"{name}: cannot encode: {exc}") from None
        return bytes(e2e.protect(data, msg.frame_id, counter))

    def decode(self, frame_id: int, data: bytes, *, choices: bool = True) -> tuple[Message, dict[str, Any]]:
        msg = self.message(frame_id)
        if len(data) != msg.length:
            raise ProtocolError(f"{msg.name}: {len(data)} bytes, the catalogue says {msg.length}")
        try:
            return msg, dict(msg.decode(data, decode_choices=choices, scaling=True))
        except (cantools.database.errors.DecodeError, KeyError, ValueError) as exc:
            raise ProtocolError(f"{msg.name}: cannot decode {data.hex()}: {exc}") from None

    def decode_raw(self, frame_id: int, data: bytes) -> dict[str, int]:
        msg = self.message(frame_id)
        return {k: int(v) for k, v in msg.decode(data, decode_choices=False, scaling=False).items()}
