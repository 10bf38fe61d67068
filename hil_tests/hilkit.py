"""Helpers for the end-to-end suites (a module of its own: ``conftest`` names collide across test folders)."""

from __future__ import annotations

from collections.abc import Callable

from raess.bus import Link, Received


def wait_for(link: Link, pred: Callable[[Received], bool], timeout: float, heartbeat: bool = True) -> Received:
    """Poll until a received frame satisfies ``pred``, sending the host heartbeat at 50 Hz meanwhile."""
    import time

    deadline = time.monotonic() + timeout
    next_hb = 0.0
    while time.monotonic() < deadline:
        now = time.monotonic()
        if heartbeat and now >= next_hb:
            link.send("HostHeartbeat", HostState="READY", HostUptimeMs=int(now * 1000) & 0xFFFFFFFF)
            next_hb = now + 0.02
        r = link.poll(0.005)
        if isinstance(r, Received) and pred(r):
            return r
    raise AssertionError(f"no matching frame within {timeout} s")
