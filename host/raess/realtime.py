"""Real-time scheduling for the periodic loops (host control loop, world loop), where the OS permits it.

A loop that stalls for the firmware's host timeout (100 ms) is stopped by the firmware, rightly; on a
loaded machine a normal-priority Python thread can stall that long. SCHED_FIFO at a modest priority lets
the loop preempt batch work. Without the privilege (not root, no CAP_SYS_NICE) nothing changes and the
caller records why.

Only periodic loops that sleep between cycles may run real-time. CPU-bound work must not: once the
real-time tasks use 95 % of the CPU (kernel.sched_rt_runtime_us), Linux throttles *all* of them for the
rest of the second, the firmware and the world loop included -- measured here as 40-110 ms stalls and
HOST_LOST stops when a child process started from a real-time thread (it inherits SCHED_FIFO) imported
numpy. :func:`normal_scheduling` gives such work back to the normal scheduler.
"""

from __future__ import annotations

import contextlib
import os


def try_realtime(priority: int = 20) -> str:
    """Switch the calling thread to SCHED_FIFO at ``priority``; returns what happened, for the event log."""
    if not hasattr(os, "sched_setscheduler"):
        return "real-time scheduling not available on this OS"
    try:
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(priority))
    except (PermissionError, OSError) as exc:
        return f"normal scheduling (SCHED_FIFO refused: {exc.strerror or exc})"
    return f"SCHED_FIFO priority {priority}"


def normal_scheduling() -> None:
    """Put the calling thread (and what it starts: children inherit the policy) on SCHED_OTHER."""
    if hasattr(os, "sched_setscheduler"):
        with contextlib.suppress(OSError):
            os.sched_setscheduler(0, os.SCHED_OTHER, os.sched_param(0))
