"""A bus that never runs dry: a fresh, valid firmware frame waiting at every read (a babbling node, or a host
too starved of CPU to catch up). Readers must still return; the frames the host sends are kept."""

from __future__ import annotations

from collections.abc import Callable

import can
from raess.bus import Link


class DrainNeverEnded(AssertionError):
    pass


class FloodBus(can.BusABC):
    """``clock_step``: advance ``clock`` (a simulated clock with a ``t``) by this much per frame read, as
    reading takes time; ``flooding = False`` makes the bus run dry."""

    def __init__(self, clock: object | None = None, clock_step: float = 0.0, limit: int = 20_000) -> None:
        super().__init__(channel="flood")
        self._fw = Link(can.Bus(interface="virtual", channel="flood-encoder"), node="FW")  # only to build frames
        self._uptime_ms = 0
        self.clock, self.clock_step, self.limit = clock, clock_step, limit
        self.flooding = True
        self.reads = 0
        self.sent: list[can.Message] = []
        self.make: Callable[[], can.Message] = self._safety_state

    def _safety_state(self) -> can.Message:
        self._uptime_ms += 1
        return self._fw._build("SafetyState", {"State": "NORMAL", "RunPermit": 1, "UptimeMs": self._uptime_ms})

    def _recv_internal(self, timeout: float | None) -> tuple[can.Message | None, bool]:
        if not self.flooding:
            return None, True
        self.reads += 1
        if self.reads > self.limit:
            raise DrainNeverEnded(f"{self.limit} frames read in one go: the reader never returned")
        if self.clock is not None:
            self.clock.t += self.clock_step
        return self.make(), True

    def send(self, msg: can.Message, timeout: float | None = None) -> None:
        self.sent.append(msg)

    def shutdown(self) -> None:
        self._fw.close()
        super().shutdown()
