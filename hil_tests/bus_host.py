"""A bus-only host for the bus-level faults: heartbeat at 50 Hz, clear the power-on stop, nothing else.

Run as its own process (so a test can SIGKILL it): ``python bus_host.py BUS_SPEC``. Prints ``running`` once
the firmware reports NORMAL with its run permit up, then heartbeats until it is killed.
"""

from __future__ import annotations

import sys
import time

from raess.bus import Link, Received, open_bus
from raess.config import load_config
from raess.heartbeat import Heartbeat


def main() -> int:
    link = Link(open_bus(sys.argv[1]), load_config())
    beats = Heartbeat(link)
    next_clear = 0.0
    announced = False
    while True:
        now = time.monotonic()
        beats.beat(now)
        r = link.poll(0.005)
        if not isinstance(r, Received) or r.name != "SafetyState":
            continue
        st = r.signals
        if st["Latched"] and st["Reason"] == "POWER_ON" and now >= next_clear:
            link.send_command("StopClearReq", ClearReason="POWER_ON")
            next_clear = now + 0.5
        if not announced and st["State"] == "NORMAL" and st["RunPermit"]:
            print("running", flush=True)
            announced = True


if __name__ == "__main__":
    sys.exit(main())
