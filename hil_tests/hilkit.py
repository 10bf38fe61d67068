"""Helpers for the end-to-end suites (a module of its own: ``conftest`` names collide across test folders)."""

from __future__ import annotations

from collections.abc import Callable

from raess.bus import Link, Received
from raess.heartbeat import Heartbeat


def wait_for(link: Link, pred: Callable[[Received], bool], timeout: float, heartbeat: bool = True) -> Received:
    """Poll until a received frame satisfies ``pred``, sending the host heartbeat at 50 Hz meanwhile."""
    import time

    deadline = time.monotonic() + timeout
    beats = Heartbeat(link)
    while (now := time.monotonic()) < deadline:
        if heartbeat:
            beats.beat(now)
        r = link.poll(0.005)
        if isinstance(r, Received) and pred(r):
            return r
    raise AssertionError(f"no matching frame within {timeout} s")
