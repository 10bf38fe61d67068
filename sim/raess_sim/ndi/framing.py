"""Split a byte stream into CR-terminated Combined API commands, robustly.

* A line longer than :data:`~raess_sim.ndi.protocol.MAX_COMMAND_BYTES` yields one :data:`OVERLONG`
  marker (answered with ``ERROR02``) and is discarded up to its CR.
* A partial line left idle for ``idle_reset_s`` is discarded when new bytes arrive (a real host writes a
  command in one go; left-over garbage must not corrupt the next client's first command, and on a pty
  we cannot see the serial break a host sends to reset the device). :meth:`reset` does the same at once
  (the pty transport calls it when the host flushes its input, as ndicapi does before every command).
* LF around a command is ignored; empty lines get no reply.
"""

from __future__ import annotations

from typing import Final

from raess_sim.ndi.protocol import MAX_COMMAND_BYTES

OVERLONG: Final = None


class LineFramer:
    def __init__(self, max_len: int = MAX_COMMAND_BYTES, idle_reset_s: float = 0.5) -> None:
        self.max_len = max_len
        self.idle_reset_s = idle_reset_s
        self._buf = bytearray()
        self._discarding = False
        self._last = 0.0

    def reset(self) -> None:
        self._buf.clear()
        self._discarding = False

    def feed(self, data: bytes, now: float) -> list[bytes | None]:
        """Lines (without CR) completed by ``data``; ``None`` (OVERLONG) for each overlong line."""
        if (self._buf or self._discarding) and now - self._last > self.idle_reset_s:
            self.reset()
        self._last = now
        out: list[bytes | None] = []
        start = 0
        while True:
            cr = data.find(b"\r", start)
            chunk = data[start:] if cr < 0 else data[start:cr]
            if not self._discarding:
                self._buf += chunk
                if len(self._buf) > self.max_len:
                    out.append(OVERLONG)
                    self._buf.clear()
                    self._discarding = True
            if cr < 0:
                return out
            if not self._discarding:
                line = bytes(self._buf).strip(b"\n")
                if line:
                    out.append(line)
            self._buf.clear()
            self._discarding = False
            start = cr + 1
