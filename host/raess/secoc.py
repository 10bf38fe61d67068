"""Authenticated commands, AUTOSAR SecOC style: the host half of ``firmware/src/secoc.c``.

The commands that change safety behaviour (ConfigCmd, ModeCmd, ProfileCmd, StopClearReq) are each
followed by their auth frame (ID + 1, layout fixed in ``protocol/raess.dbc``): DataCounter, the low 16
bits of a 32-bit freshness value, and a 32-bit MAC. The MAC is SipHash-2-4 under a 128-bit per-device
key, truncated to its low 32 bits, over DataID (2 bytes LE) || the 8 payload bytes || the full freshness
(4 bytes LE). SipHash comes from PyPI ``siphash24`` (the C side is our own, checked against it and against
the SipHash paper's reference vector by ``firmware/tests/py/test_secoc_core.py``).

Freshness: the firmware accepts only values above the last one it accepted (its floor, persisted across
resets and published in AuthStatus), so the host sends ``max(own counter, floor) + 1``.

Keys: a key file holds 32 hex digits and comment lines. ``raess key new`` makes a provisioned key
(mode 0600); the firmware build makes a *development* key for its own tree when none is given, marked
as such, and refuses one in a production build (``firmware/tools/gen_key_header.py``).
"""

from __future__ import annotations

import os
import secrets
import stat
from dataclasses import dataclass
from pathlib import Path

import siphash24

KEY_LEN = 16
DEV_MARKER = "raess development key"


class KeyFileError(ValueError):
    """A key file that cannot be used; the message names the file and the problem."""


@dataclass(frozen=True)
class DeviceKey:
    key: bytes
    development: bool
    path: Path

    def __repr__(self) -> str:  # never print the key itself
        kind = "development" if self.development else "provisioned"
        return f"DeviceKey({kind}, {self.path})"


def read_key(path: str | os.PathLike[str]) -> DeviceKey:
    p = Path(path)
    try:
        text = p.read_text()
    except FileNotFoundError:
        raise KeyFileError(f"{p}: no such key file (make one with `raess key new {p}`)") from None
    except OSError as exc:
        raise KeyFileError(f"{p}: cannot read the key file: {exc.strerror}") from None
    lines = [ln.strip() for ln in text.splitlines()]
    body = [ln for ln in lines if ln and not ln.startswith("#")]
    if len(body) != 1:
        raise KeyFileError(f"{p}: expected one line of {2 * KEY_LEN} hex digits, found {len(body)} lines")
    try:
        key = bytes.fromhex(body[0])
    except ValueError:
        raise KeyFileError(f"{p}: the key line is not hexadecimal") from None
    if len(key) != KEY_LEN:
        raise KeyFileError(f"{p}: the key is {len(key)} bytes, SipHash-2-4 needs {KEY_LEN}")
    development = any(DEV_MARKER in ln for ln in lines if ln.startswith("#"))
    return DeviceKey(key, development, p)


def write_key(path: str | os.PathLike[str], *, development: bool = False) -> DeviceKey:
    """A new random key in a new file, readable by its owner only; never overwrites a key."""
    p = Path(path)
    header = ["# raess device key: SipHash-2-4, 128 bit. Keep it secret: it authorises safety commands."]
    if development:
        header.append(f"# {DEV_MARKER}: generated for this build tree; never in a production build")
    text = "\n".join([*header, secrets.token_bytes(KEY_LEN).hex(), ""])
    try:
        p.parent.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise KeyFileError(f"{p}: cannot create the key file's folder: {exc.strerror or exc}") from None
    try:
        fd = os.open(p, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o600)
    except FileExistsError:
        raise KeyFileError(f"{p}: exists; a key is never overwritten (remove it first if you mean to)") from None
    except OSError as exc:
        raise KeyFileError(f"{p}: cannot create the key file: {exc.strerror or exc}") from None
    with os.fdopen(fd, "w") as f:
        f.write(text)
    return read_key(p)


def key_is_private(path: Path) -> bool:
    """Not readable by group or others (what a production build demands)."""
    return not (path.stat().st_mode & (stat.S_IRWXG | stat.S_IRWXO))


def siphash(key: bytes, msg: bytes) -> int:
    """SipHash-2-4 of ``msg`` as the 64-bit little-endian integer."""
    return int.from_bytes(siphash24.siphash24(msg, key=key).digest(), "little")


def mac_input(data_id: int, payload: bytes, freshness: int) -> bytes:
    if len(payload) != 8:
        raise ValueError(f"payload must be 8 bytes, got {len(payload)}")
    return data_id.to_bytes(2, "little") + bytes(payload) + (freshness & 0xFFFFFFFF).to_bytes(4, "little")


def mac(key: bytes, data_id: int, payload: bytes, freshness: int) -> int:
    """The 32-bit truncated MAC of one command (``secoc_mac`` in firmware/src/secoc.c)."""
    return siphash(key, mac_input(data_id, payload, freshness)) & 0xFFFFFFFF


class FreshnessCounter:
    """The sender's freshness: strictly increasing, and never at or below what the receiver accepted."""

    def __init__(self, start: int = 0) -> None:
        self.value = start & 0xFFFFFFFF
        self.floor: int | None = None  # the firmware's, from its last AuthStatus

    def observe_floor(self, floor: int) -> None:
        self.floor = floor
        if floor > self.value:
            self.value = floor

    def next(self) -> int:
        self.value = (self.value + 1) & 0xFFFFFFFF
        return self.value
