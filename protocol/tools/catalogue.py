"""Derived views of the catalogue: the message table and the serial link budget (protocol/README.md)."""

from __future__ import annotations

from raess.config import load_config
from raess.protocol import is_authenticated, load_dbc

SLCAN_FRAME_CHARS = 1 + 3 + 1 + 2 * 8 + 1  # 't' + 3 hex ID + DLC + 16 hex data + '\r'
BITS_PER_CHAR = 10  # 8N1 UART


def rates() -> dict[str, float]:
    """Frames per second of each cyclic message; event messages count as 0 here."""
    return {m.name: (1000.0 / m.cycle_time if m.cycle_time else 0.0) for m in load_dbc().messages}


def link_budget(baud: int) -> dict[str, float]:
    capacity = baud / (SLCAN_FRAME_CHARS * BITS_PER_CHAR)
    db = load_dbc()
    per_dir = {"FW": 0.0, "HOST": 0.0}
    for m in db.messages:
        per_dir[m.senders[0]] += 1000.0 / m.cycle_time if m.cycle_time else 0.0
    return {"capacity_fps": capacity, "fw_to_host_fps": per_dir["FW"], "host_to_fw_fps": per_dir["HOST"]}


def markdown() -> str:
    db = load_dbc()
    lines = [
        "| ID | message | sender | rate | auth | signals |",
        "|---|---|---|---|---|---|",
    ]
    for m in sorted(db.messages, key=lambda m: m.frame_id):
        send = m.dbc.attributes.get("GenMsgSendType") if m.dbc else None
        kind = send.value if send else "Cyclic"
        rate = f"{1000 // m.cycle_time} Hz" if m.cycle_time else ""
        rate = {"OnEvent": "event", "CyclicAndOnChange": f"{rate} + on change"}.get(kind, rate)
        sigs = ", ".join(
            f"{s.name}" + (f" [{s.unit}]" if s.unit else "")
            for s in m.signals
            if s.name not in ("E2E_Crc", "E2E_Counter")
        )
        auth = f"+ {m.name.removesuffix('Cmd').removesuffix('Req')}Auth" if is_authenticated(m) else ""
        lines.append(f"| 0x{m.frame_id:03X} | {m.name} | {m.senders[0]} | {rate} | {auth} | {sigs} |")
    cfg = load_config()
    lines.append("")
    lines.append("Link budget of the serial link (SLCAN, 8N1, 22 characters per 8-byte frame):")
    lines.append("")
    lines.append("| baud | capacity | firmware → host | host → firmware | load (fw → host) |")
    lines.append("|---|---|---|---|---|")
    for baud in sorted({115200, cfg["bus"]["serial_baud"]}):
        b = link_budget(baud)
        load = b["fw_to_host_fps"] / b["capacity_fps"]
        lines.append(
            f"| {baud} | {b['capacity_fps']:.0f} frames/s | {b['fw_to_host_fps']:.0f} frames/s "
            f"| {b['host_to_fw_fps']:.0f} frames/s | {100 * load:.0f} % |"
        )
    return "\n".join(lines) + "\n"
