"""Script port (TCP 30003, the "real-time interface" that accepts URScript programs).

ur-rtde uploads its ~42 KB control script (``def rtde_control(): ... end``) here. We do not interpret
URScript: a complete top-level program (a ``def`` line and its closing, unindented ``end``) starts the
controller's built-in emulation of that control script (:meth:`URController.start_program`). The register
offset the script was generated with (``global reg_offset_int = 0|24``) is read from the text. A top-level
``sec``/single line is accepted and discarded.
"""

from __future__ import annotations

import re

from raess_sim.ur5.controller import URController
from raess_sim.ur5.net import Client, TcpServer, recv_some

SCRIPT_PORT = 30003
MAX_SCRIPT = 1 << 20
_DEF = re.compile(rb"^def\s+\w+\s*\(\s*\)\s*:", re.MULTILINE)
_END = re.compile(rb"^end\b", re.MULTILINE)
_OFFSET = re.compile(rb"reg_offset_int\s*=\s*(\d+)")


class ScriptServer:
    def __init__(self, ctrl: URController, host: str, port: int = SCRIPT_PORT) -> None:
        self.ctrl = ctrl
        self.programs_received = 0
        self._server = TcpServer(host, port, self._handle, "script")

    def start(self) -> None:
        self._server.start()

    def stop(self) -> None:
        self._server.stop()

    def _handle(self, client: Client) -> None:
        buf = b""
        while True:
            data = recv_some(client, lambda: self._server.stopping)
            if data is None:
                return
            buf += data
            while True:
                m = _DEF.search(buf)
                if m is None:
                    # keep only a possible partial 'def' line
                    buf = buf[buf.rfind(b"\n") + 1 :] if len(buf) < MAX_SCRIPT else b""
                    break
                e = _END.search(buf, m.end())
                if e is None:
                    if len(buf) > MAX_SCRIPT:
                        buf = b""
                    break
                program, buf = buf[m.start() : e.end()], buf[e.end() :]
                self._run(program)

    def _run(self, program: bytes) -> None:
        self.programs_received += 1
        off = _OFFSET.search(program)
        offset = int(off.group(1)) if off else 0
        self.ctrl.stop_program("new program")
        self.ctrl.start_program(offset if offset in (0, 24) else 0)
