"""Garbage-collector pauses kept out of the real-time loop, and the ones that remain measured.

CPython's cyclic collector runs in whichever thread allocates; a full (generation 2) collection walks every
tracked object of the process. In a long-lived process -- the host after registration and path loading, or
a scenario run inside a test process -- that is millions of objects, and the loop thread stood still for
117 ms (HOST_LOST in the planned-path run, no cycle over its deadline: the pause fell between cycles) up to
2.4 s (CI, fixture-orientation inside pytest). :func:`freeze_for_realtime` moves everything that exists
when the loop starts to the permanent generation (``gc.freeze``, constant time: no collection first, which
would itself be the pause -- the garbage of the set-up stays, bounded), so later collections walk only what
the loop itself allocates. :class:`PauseMeter` records each collection longer than a
threshold, for the session's event log.
"""

from __future__ import annotations

import gc
import time
from typing import Any


def freeze_for_realtime() -> None:
    """Freeze every tracked object. Constant time; ``gc.get_freeze_count()`` is not (it walks the list: 72 ms
    for 443,000 objects inside a CI test process, and the firmware's host timeout is 100 ms)."""
    gc.freeze()


class PauseMeter:
    """Collections longer than ``threshold_s``, as (generation, seconds), until :meth:`take`."""

    def __init__(self, threshold_s: float = 0.005) -> None:
        self.threshold_s = threshold_s
        self._t0 = 0.0
        self._slow: list[tuple[int, float]] = []
        gc.callbacks.append(self._on_gc)

    def _on_gc(self, phase: str, info: dict[str, Any]) -> None:
        if phase == "start":
            self._t0 = time.perf_counter()
        elif (d := time.perf_counter() - self._t0) > self.threshold_s:
            self._slow.append((int(info.get("generation", -1)), d))

    def take(self) -> list[tuple[int, float]]:
        out, self._slow = self._slow, []
        return out

    def close(self) -> None:
        if self._on_gc in gc.callbacks:
            gc.callbacks.remove(self._on_gc)
