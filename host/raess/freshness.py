"""Freshness from the sender's clock, not from receive time (docs/architecture.md, "Freshness").

A pty or a USB-serial adapter buffers: a frame read now may have been sent long ago. Frames that carry the
sender's uptime (``SafetyState.UptimeMs``, ``FwStatus.UptimeMs``, ``HostHeartbeat.HostUptimeMs``) let the
receiver model the sender's clock: ``offset = min(rx_time - uptime)`` over a sliding window is the
observation that waited least in buffers. Then

* the sender's clock now is estimated as ``now - offset``;
* a frame's send time is its own uptime if it carries one, otherwise (the link is FIFO) at least the
  newest uptime received before it -- a conservative bound: the age is over-estimated, never under;
* its age is ``sender_now - send_time``; stale when the age exceeds the per-message timeout
  (``bus.timeouts_ms`` in the configuration).
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass, field


@dataclass
class SenderClock:
    """The sender's clock from its uptimes: the window minimum of ``rx_time - uptime``.

    The minimum is kept as a monotonic deque (each observation enters and leaves once), so ``offset`` is
    O(1): the robot's state arrives at 500 Hz, and a plain ``min`` over the 10 s window (5,000 entries)
    cost ~13 % of a control-loop cycle."""

    window_s: float = 10.0
    # candidates for the window minimum: (rx_time, rx_time - uptime), offsets strictly increasing
    _obs: deque[tuple[float, float]] = field(default_factory=deque)
    latest_uptime_s: float | None = None

    def observe(self, uptime_ms: int, rx_time: float) -> None:
        uptime_s = uptime_ms / 1000.0
        if self.latest_uptime_s is not None and uptime_s + 1.0 < self.latest_uptime_s:
            self._obs.clear()  # the sender restarted (its uptime went back): forget the old clock
        self.latest_uptime_s = uptime_s
        off = rx_time - uptime_s
        while self._obs and self._obs[-1][1] >= off:
            self._obs.pop()  # never the minimum again: a newer observation is at most as large
        self._obs.append((rx_time, off))
        while self._obs[0][0] < rx_time - self.window_s:
            self._obs.popleft()

    @property
    def offset(self) -> float | None:
        return self._obs[0][1] if self._obs else None

    def sender_now(self, now: float) -> float | None:
        off = self.offset
        return None if off is None else now - off

    def age(self, send_time_s: float | None, now: float) -> float:
        """Age in seconds of something the sender sent at ``send_time_s``; infinite when unknown."""
        s_now = self.sender_now(now)
        if s_now is None or send_time_s is None:
            return float("inf")
        return max(0.0, s_now - send_time_s)
