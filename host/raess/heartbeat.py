"""The host's HostHeartbeat at the catalogue's rate (``GenMsgCycleTime`` in ``protocol/raess.dbc``: 20 ms).

The firmware stops (HOST_LOST, latched) when no valid heartbeat arrives for ``firmware.host_timeout_ms``
(100 ms): five beats. Every host -- the control loop, the procedures, the test hosts -- beats through this.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from raess.bus import Link
from raess.host_clock import host_uptime_ms


class Heartbeat:
    def __init__(self, link: Link) -> None:
        self.link = link
        self.period_s = link.codec.message("HostHeartbeat").cycle_time / 1000.0
        self._next = float("-inf")

    def beat(self, now: float, state: str = "READY") -> bool:
        """Send one if it is due at ``now`` (the caller's monotonic clock); says whether it did."""
        if now < self._next:
            return False
        self.link.send("HostHeartbeat", HostState=state, HostUptimeMs=host_uptime_ms(now))
        self._next = now + self.period_s
        return True


def recorded_gaps_ms(session: Path) -> np.ndarray:
    """The gaps between the HostHeartbeat frames a host sent, as its session's bus log (``bus.log``, candump
    format, ``T`` for sent) recorded them, in ms: what the firmware's host watchdog judges."""
    from raess.codec import Codec

    hb = f" {Codec().message('HostHeartbeat').frame_id:03X}#"
    ts = []
    path = Path(session) / "bus.log"
    if not path.exists():
        return np.zeros(0)
    with open(path) as fh:
        for line in fh:
            if hb in line and line.rstrip().endswith("T") and line.startswith("("):
                ts.append(float(line[1 : line.index(")")]))
    return np.diff(np.array(ts)) * 1000.0 if len(ts) > 1 else np.zeros(0)


def longest_gap_text(session: Path) -> str:
    """ "longest heartbeat gap N ms", for a stop's message."""
    gaps = recorded_gaps_ms(session)
    return f"longest heartbeat gap {gaps.max():.1f} ms" if len(gaps) else "no heartbeat recorded"
