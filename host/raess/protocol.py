"""The message catalogue (protocol/raess.dbc) as the host sees it.

One source of truth: IDs, signal scalings, ranges, cycle times and value tables come from the DBC through
cantools; nothing here repeats them.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path

import cantools
from cantools.database.can import Database, Message

from raess.paths import dbc_path

E2E_CRC = "E2E_Crc"
E2E_COUNTER = "E2E_Counter"
COUNTER_MAX = 14  # AUTOSAR P11: the alive counter runs 0..14; 15 is never valid


class ProtocolError(ValueError):
    """A frame or a value that does not fit the catalogue."""


@lru_cache(maxsize=4)
def load_dbc(path: str | None = None) -> Database:
    return cantools.database.load_file(str(path or dbc_path()), strict=True)


def message(name_or_id: str | int, db: Database | None = None) -> Message:
    db = db or load_dbc()
    try:
        if isinstance(name_or_id, int):
            return db.get_message_by_frame_id(name_or_id)
        return db.get_message_by_name(name_or_id)
    except KeyError:
        raise ProtocolError(f"no message {name_or_id!r} in {dbc_path()}") from None


def is_authenticated(msg: Message) -> bool:
    """Commands that change safety behaviour: each is followed by its auth frame (ID + 1)."""
    return bool(
        msg.dbc and msg.dbc.attributes.get("RaessAuthenticated") and msg.dbc.attributes["RaessAuthenticated"].value
    )


def auth_message(cmd: Message, db: Database | None = None) -> Message:
    auth = message(cmd.frame_id + 1, db)
    if not auth.name.endswith("Auth"):
        raise ProtocolError(f"{cmd.name}: frame {cmd.frame_id + 1:#x} is not its auth frame")
    return auth


@dataclass(frozen=True)
class ParamSignal:
    """One firmware parameter of ConfigCmd: its ParamId, name and the multiplexed signal carrying it."""

    param_id: int
    name: str
    signal: str
    scale: float
    unit: str
    wire_min: float
    wire_max: float


def config_params(db: Database | None = None) -> list[ParamSignal]:
    """The ConfigCmd multiplexer table, ordered by ParamId."""
    msg = message("ConfigCmd", db)
    mux = msg.get_signal_by_name("ParamId")
    names = {int(v): str(n) for v, n in (mux.choices or {}).items()}
    out = []
    for sig in msg.signals:
        if sig.multiplexer_ids:
            (pid,) = sig.multiplexer_ids
            out.append(
                ParamSignal(pid, names[pid], sig.name, float(sig.scale), sig.unit or "", sig.minimum, sig.maximum)
            )
    return sorted(out, key=lambda p: p.param_id)


def dbc_file() -> Path:
    return dbc_path()
