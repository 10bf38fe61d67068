"""The host's HostHeartbeat at the catalogue's rate (``GenMsgCycleTime`` in ``protocol/raess.dbc``: 20 ms).

The firmware stops (HOST_LOST, latched) when no valid heartbeat arrives for ``firmware.host_timeout_ms``
(100 ms): five beats. Every host -- the control loop, the procedures, the test hosts -- beats through this.
"""

from __future__ import annotations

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
