"""Combined API command framing and parsing (docs/protocols.md, "NDI Combined API").

A command is ``NAME`` + (``:`` params + 4 hex CRC16 | `` `` params | nothing) + CR. The name is the
leading run of ``A-Z0-9`` (ndicapi's ``ndiCommandVA`` uses the same rule). Only the ``:`` form carries a
CRC, computed over everything before it, and a wrong CRC is ``ERROR04``.

Error codes used by the simulator (NDI API guide numbering as far as we use it):
``01`` invalid command, ``02`` command too long, ``04`` bad CRC, ``07`` bad parameters,
``0C`` not valid in the current mode, ``2B`` port handle not allocated, ``14`` no free port handle,
``0E`` port handle not initialised.
"""

from __future__ import annotations

import string
from dataclasses import dataclass

from raess_sim.ndi.crc import crc16, crc_hex, text_reply

ERR_INVALID = 0x01
ERR_TOO_LONG = 0x02
ERR_BAD_CRC = 0x04
ERR_PARAMS = 0x07
ERR_NOT_INITIALISED = 0x0E
ERR_MODE = 0x0C
ERR_NO_HANDLES = 0x14
ERR_HANDLE = 0x2B

MAX_COMMAND_BYTES = 1024  # the longest real command, PVWR, is 143 bytes
_NAME_CHARS = frozenset((string.ascii_uppercase + string.digits).encode())
_HEX = frozenset(string.hexdigits)


class CommandError(Exception):
    """A command the device answers with ``ERRORxx``."""

    def __init__(self, code: int, reason: str = "") -> None:
        super().__init__(f"ERROR{code:02X} {reason}".strip())
        self.code = code


@dataclass(frozen=True)
class Command:
    """A parsed command: name, parameter text (CRC removed) and whether it came with a CRC."""

    name: str
    params: str = ""
    has_crc: bool = False


def is_hex(text: str) -> bool:
    return bool(text) and all(c in _HEX for c in text)


def parse_command(line: bytes) -> Command:
    """Parse one command line (without its CR); raise :class:`CommandError` for a bad one."""
    if not line:
        raise CommandError(ERR_INVALID, "empty command")
    if len(line) > MAX_COMMAND_BYTES:
        raise CommandError(ERR_TOO_LONG, "command too long")
    if any(b < 0x20 or b > 0x7E for b in line):
        raise CommandError(ERR_INVALID, "non-printable byte")
    n = 0
    while n < len(line) and line[n] in _NAME_CHARS:
        n += 1
    if n == 0:
        raise CommandError(ERR_INVALID, "no command name")
    name = line[:n].decode()
    rest = line[n:]
    if not rest:
        return Command(name)
    sep, body = rest[:1], rest[1:]
    if sep == b" ":
        return Command(name, body.decode())
    if sep != b":":
        raise CommandError(ERR_INVALID, "bad separator")
    if len(body) < 4 or not is_hex(body[-4:].decode()):
        raise CommandError(ERR_BAD_CRC, "missing CRC")
    if crc16(line[:-4]) != int(body[-4:], 16):
        raise CommandError(ERR_BAD_CRC, "CRC mismatch")
    return Command(name, body[:-4].decode(), has_crc=True)


def encode_command(name: str, params: str = "", *, colon: bool = True) -> bytes:
    """Frame a command as ndicapi does: with ``:`` and its CRC (or bare, when ``colon`` is false)."""
    if not colon:
        return (name + (" " + params if params else "")).encode() + b"\r"
    text = f"{name}:{params}".encode()
    return text + crc_hex(text) + b"\r"


def error_reply(code: int) -> bytes:
    """``ERRORxx`` + CRC + CR."""
    return text_reply(b"ERROR%02X" % code)


OKAY = text_reply(b"OKAY")
