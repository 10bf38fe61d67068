"""Helpers for the end-to-end suites (a module of its own: ``conftest`` names collide across test folders)."""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path
from typing import Any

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


def run_scenario_prepared(name: str, report_dir: Path, quick: bool, **kw: Any) -> Path:
    """``raess.scenarios.runner.run_scenario``, once more on a fresh world if the host's preparation stopped
    (:class:`StoppedBeforeExecution`: on a shared, loaded machine a stalled process is a correct HOST_LOST or
    safeguard stop, not what these tests judge) -- the policy of the OR fixture and the benches. A retry is
    said on stderr, not hidden; a second stop fails the test."""
    import sys

    from raess.scenarios.runner import StoppedBeforeExecution, run_scenario

    for attempt in (1, 2):
        try:
            return run_scenario(name, report_dir, quick, **kw)
        except StoppedBeforeExecution as exc:
            if attempt == 2:
                raise
            print(f"[{name}] preparation 1/2 stopped ({exc}); again on a fresh world", file=sys.stderr, flush=True)
    raise AssertionError("unreachable")
