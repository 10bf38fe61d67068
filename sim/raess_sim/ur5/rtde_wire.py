"""RTDE framing and field types (UR "Real-Time Data Exchange (RTDE) Guide", protocol version 2).

Every packet: header ``>HB`` = size (u16, including the 3 header bytes) and type (u8), big-endian payload.
Field types and their struct codes as the guide lists them (and ur-rtde decodes them).
"""

from __future__ import annotations

import struct

HEADER = struct.Struct(">HB")

REQUEST_PROTOCOL_VERSION = ord("V")
GET_URCONTROL_VERSION = ord("v")
TEXT_MESSAGE = ord("M")
DATA_PACKAGE = ord("U")
CONTROL_PACKAGE_SETUP_OUTPUTS = ord("O")
CONTROL_PACKAGE_SETUP_INPUTS = ord("I")
CONTROL_PACKAGE_START = ord("S")
CONTROL_PACKAGE_PAUSE = ord("P")

#: RTDE type name -> (struct code, number of scalars).
TYPE_CODES: dict[str, tuple[str, int]] = {
    "BOOL": ("?", 1),
    "UINT8": ("B", 1),
    "UINT32": ("I", 1),
    "UINT64": ("Q", 1),
    "INT32": ("i", 1),
    "DOUBLE": ("d", 1),
    "VECTOR3D": ("3d", 3),
    "VECTOR6D": ("6d", 6),
    "VECTOR6INT32": ("6i", 6),
    "VECTOR6UINT32": ("6I", 6),
}

#: Largest packet we accept from a client; the size field allows 65535, no RTDE request needs more than this.
MAX_PACKET = 16384


def packet(ptype: int, payload: bytes = b"") -> bytes:
    """Frame one RTDE packet."""
    return HEADER.pack(HEADER.size + len(payload), ptype) + payload


class Recipe:
    """A set-up output or input recipe: names, their RTDE types and a compiled struct for the data package."""

    def __init__(self, recipe_id: int, names: list[str], types: list[str]) -> None:
        self.id = recipe_id
        self.names = names
        self.types = types
        fmt = ">B" + "".join(TYPE_CODES[t][0] for t in types)
        self.struct = struct.Struct(fmt)
        self.widths = [TYPE_CODES[t][1] for t in types]

    def pack(self, values: list[object]) -> bytes:
        """A ``U`` data package from one value (scalar or sequence) per name."""
        flat: list[object] = [self.id]
        for v, w in zip(values, self.widths, strict=True):
            if w == 1:
                flat.append(v)
            else:
                flat.extend(v)  # type: ignore[arg-type]
        return packet(DATA_PACKAGE, self.struct.pack(*flat))

    def unpack(self, payload: bytes) -> dict[str, object]:
        """Name -> value from a ``U`` payload (recipe id byte included); raises struct.error on a bad size."""
        flat = self.struct.unpack(payload)[1:]
        out: dict[str, object] = {}
        i = 0
        for name, w in zip(self.names, self.widths, strict=True):
            out[name] = flat[i] if w == 1 else tuple(flat[i : i + w])
            i += w
        return out


def split_names(raw: bytes) -> list[str]:
    """Comma-separated variable names; ur-rtde ends the list with a comma (the empty name is dropped)."""
    text = raw.decode("utf-8", errors="replace")
    return [n.strip() for n in text.split(",") if n.strip()]
