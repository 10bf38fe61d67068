"""The host's uptime, one origin per process: every HostHeartbeat and StopRequest carries it.

The firmware judges the host's freshness by this clock (it must only advance; a jump back reads as a
restarted host), so every sender in the process must use the same origin.
"""

from __future__ import annotations

import time

_EPOCH = time.monotonic()


def host_uptime_ms(now: float | None = None) -> int:
    """Milliseconds since this process started its host clock (wraps at 2^32 like the DBC field)."""
    return int(((time.monotonic() if now is None else now) - _EPOCH) * 1000) % 2**32
