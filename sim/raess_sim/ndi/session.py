"""Combined API state machine of one link to the simulated tracker (docs/protocols.md, "NDI Combined API").

Implements the subset scikit-surgerynditracker 1.0.6 / ndicapi 3.7.6 use (nditracker.py and
ndicapi.cxx ``ndiSerialProbe``): INIT, RESET, GETINFO (``ERROR01``: like a Vicra without GETINFO,
so the probe falls back to ``VER:0``), VER, COMM (a no-op here: a pty has no baud rate), BEEP,
PHSR, PHF, PHRQ, PVWR, PINIT, PENA, PDIS, TSTART, TSTOP, BX, TX.

Modes: after power-up only INIT/RESET/VER/GETINFO/COMM/BEEP are accepted (others ``ERROR0C``). INIT is
accepted in any mode and returns to setup mode with every handle freed (a new client always starts
with INIT, and on a pty we cannot see its serial break). Setup-only commands while tracking, BX/TX
outside tracking, TSTART while tracking and TSTOP outside it are ``ERROR0C``.

Port handles are allocated lowest-free from 01; handle ``h`` reports tool ``tools[h - 1]``, so the
n-th PHRQ after INIT is the n-th tool (ROM contents are stored but never interpreted).
"""

from __future__ import annotations

import logging
from dataclasses import dataclass, field

from raess_sim.ndi.crc import text_reply
from raess_sim.ndi.device import NDISim
from raess_sim.ndi.protocol import (
    ERR_HANDLE,
    ERR_INVALID,
    ERR_MODE,
    ERR_NO_HANDLES,
    ERR_NOT_INITIALISED,
    ERR_PARAMS,
    ERR_TOO_LONG,
    OKAY,
    Command,
    CommandError,
    error_reply,
    is_hex,
    parse_command,
)
from raess_sim.ndi.replies import (
    DISABLED,
    PORT_ENABLED,
    PORT_INITIALISED,
    PORT_OCCUPIED,
    FrameReport,
    ToolReport,
    encode_bx,
    encode_tx,
)

log = logging.getLogger(__name__)

ROM_BYTES = 1024
OPT_XFORMS, OPT_NOT_NORMALLY_REPORTED = 0x0001, 0x0800
_PRE_INIT = frozenset({"INIT", "RESET", "VER", "GETINFO", "COMM", "BEEP"})
_SETUP_ONLY = frozenset({"PHRQ", "PHF", "PVWR", "PINIT", "PENA", "PDIS", "COMM", "TSTART"})
_TRACKING_ONLY = frozenset({"BX", "TX", "TSTOP"})


@dataclass
class Handle:
    number: int
    rom: bytearray = field(default_factory=lambda: bytearray(ROM_BYTES))
    rom_written: bool = False
    initialised: bool = False
    enabled: bool = False
    priority: str = ""

    @property
    def status_bits(self) -> int:
        bits = PORT_OCCUPIED
        if self.initialised:
            bits |= PORT_INITIALISED
        if self.enabled:
            bits |= PORT_ENABLED
        return bits


class Session:
    """One link's protocol state. :meth:`handle_line` never raises: every input gets a reply."""

    def __init__(self, sim: NDISim) -> None:
        self.sim = sim
        self.initialised = False
        self.tracking = False
        self.handles: dict[int, Handle] = {}

    # -- entry point --------------------------------------------------------------------------------
    def handle_line(self, line: bytes) -> bytes:
        """Reply (framed, CRC and CR included) to one command line without its CR."""
        try:
            return self._dispatch(parse_command(line))
        except CommandError as exc:
            log.debug("ndi: %r -> %s", line[:80], exc)
            return error_reply(exc.code)
        except Exception:  # a simulator bug must not take the device down
            log.exception("ndi: internal error on %r", line[:80])
            return error_reply(ERR_INVALID)

    def overlong(self) -> bytes:
        """Reply to a line that exceeded the command buffer."""
        return error_reply(ERR_TOO_LONG)

    def _dispatch(self, cmd: Command) -> bytes:
        handler = getattr(self, f"_cmd_{cmd.name}", None)
        if handler is None:
            raise CommandError(ERR_INVALID, f"unknown command {cmd.name}")
        if not self.initialised and cmd.name not in _PRE_INIT:
            raise CommandError(ERR_MODE, "not initialised")
        if self.tracking and cmd.name in _SETUP_ONLY:
            raise CommandError(ERR_MODE, "not valid while tracking")
        if not self.tracking and cmd.name in _TRACKING_ONLY:
            raise CommandError(ERR_MODE, "not tracking")
        reply: bytes = handler(cmd.params)
        return reply

    # -- helpers ------------------------------------------------------------------------------------
    def _handle(self, text: str) -> Handle:
        if len(text) < 2 or not is_hex(text[:2]):
            raise CommandError(ERR_PARAMS, "bad port handle")
        h = self.handles.get(int(text[:2], 16))
        if h is None:
            raise CommandError(ERR_HANDLE, f"handle {text[:2]} not allocated")
        return h

    # -- system -------------------------------------------------------------------------------------
    def _cmd_INIT(self, params: str) -> bytes:
        self.initialised, self.tracking = True, False
        self.handles.clear()
        return OKAY

    def _cmd_RESET(self, params: str) -> bytes:
        self.initialised, self.tracking = False, False
        self.handles.clear()
        return text_reply(b"RESET")

    def _cmd_GETINFO(self, params: str) -> bytes:
        raise CommandError(ERR_INVALID, "GETINFO not supported (Vicra-like firmware)")

    def _cmd_VER(self, params: str) -> bytes:
        if params and not params.isdigit():
            raise CommandError(ERR_PARAMS, "bad VER type")
        return text_reply(self.sim.version_text(int(params or 0)).encode())

    def _cmd_COMM(self, params: str) -> bytes:
        if len(params) != 5 or not (params[0] in "01234567A" and all(c in "012" for c in params[1:])):
            raise CommandError(ERR_PARAMS, "bad COMM parameters")
        return OKAY

    def _cmd_BEEP(self, params: str) -> bytes:
        return text_reply(b"1")

    # -- port handles -------------------------------------------------------------------------------
    def _cmd_PHSR(self, params: str) -> bytes:
        kind = 0 if not params else int(params, 16) if len(params) == 2 and is_hex(params) else -1
        if kind not in (0, 1, 2, 3, 4):
            raise CommandError(ERR_PARAMS, "bad PHSR type")
        hs = sorted(self.handles.values(), key=lambda h: h.number)
        select = {
            0: lambda h: True,
            1: lambda h: False,  # no handle is ever waiting to be freed
            2: lambda h: not h.initialised,
            3: lambda h: h.initialised and not h.enabled,
            4: lambda h: h.enabled,
        }[kind]
        chosen = [h for h in hs if select(h)]
        entries = "".join(f"{h.number:02X}{h.status_bits:03X}" for h in chosen)
        return text_reply(f"{len(chosen):02X}{entries}".encode())

    def _cmd_PHRQ(self, params: str) -> bytes:
        if len(params) != 14:
            raise CommandError(ERR_PARAMS, "PHRQ takes 14 characters")
        free = [n for n in range(1, self.sim.model.max_handles + 1) if n not in self.handles]
        if not free:
            raise CommandError(ERR_NO_HANDLES, "no free port handle")
        self.handles[free[0]] = Handle(free[0])
        return text_reply(f"{free[0]:02X}".encode())

    def _cmd_PHF(self, params: str) -> bytes:
        h = self._handle(params)
        if len(params) != 2:
            raise CommandError(ERR_PARAMS, "PHF takes a handle")
        del self.handles[h.number]
        return OKAY

    def _cmd_PVWR(self, params: str) -> bytes:
        if len(params) != 2 + 4 + 128 or not is_hex(params):
            raise CommandError(ERR_PARAMS, "PVWR takes handle, address and 64 bytes")
        h = self._handle(params)
        addr = int(params[2:6], 16)
        if addr % 64 or addr + 64 > ROM_BYTES:
            raise CommandError(ERR_PARAMS, "bad PVWR address")
        h.rom[addr : addr + 64] = bytes.fromhex(params[6:])
        h.rom_written = True
        return OKAY

    def _cmd_PINIT(self, params: str) -> bytes:
        h = self._handle(params)
        if len(params) != 2:
            raise CommandError(ERR_PARAMS, "PINIT takes a handle")
        h.initialised = True
        return OKAY

    def _cmd_PENA(self, params: str) -> bytes:
        h = self._handle(params)
        if len(params) != 3 or params[2] not in "SDB":
            raise CommandError(ERR_PARAMS, "PENA takes a handle and S/D/B")
        if not h.initialised:
            raise CommandError(ERR_NOT_INITIALISED, "handle not initialised")
        h.enabled, h.priority = True, params[2]
        return OKAY

    def _cmd_PDIS(self, params: str) -> bytes:
        h = self._handle(params)
        h.enabled = False
        return OKAY

    # -- tracking -----------------------------------------------------------------------------------
    def _cmd_TSTART(self, params: str) -> bytes:
        self.tracking = True
        return OKAY

    def _cmd_TSTOP(self, params: str) -> bytes:
        self.tracking = False
        return OKAY

    def _reply_option(self, params: str) -> int:
        if not params:
            return OPT_XFORMS
        if len(params) != 4 or not is_hex(params):
            raise CommandError(ERR_PARAMS, "reply option is 4 hex digits")
        option = int(params, 16)
        if not option & OPT_XFORMS or option & ~(OPT_XFORMS | OPT_NOT_NORMALLY_REPORTED):
            raise CommandError(ERR_PARAMS, f"reply option {option:04X} not simulated (0001/0801 are)")
        return option

    def frame_report(self) -> FrameReport:
        """The current frame for every allocated handle (DISABLED unless enabled)."""
        tools = []
        tick = self.sim.tick()  # one measurement instant for the whole reply
        for h in sorted(self.handles.values(), key=lambda h: h.number):
            if not h.enabled:
                tools.append(ToolReport(h.number, DISABLED))
                continue
            m = self.sim.measure(h.number - 1, tick)
            tools.append(
                ToolReport(
                    h.number,
                    m.status,
                    m.quaternion,
                    m.position,
                    m.rms,
                    h.status_bits | self.sim.port_status_bits(m),
                    m.frame,
                )
            )
        return FrameReport(tuple(tools))

    def _cmd_BX(self, params: str) -> bytes:
        self._reply_option(params)
        return encode_bx(self.frame_report())

    def _cmd_TX(self, params: str) -> bytes:
        self._reply_option(params)
        return text_reply(encode_tx(self.frame_report()))
