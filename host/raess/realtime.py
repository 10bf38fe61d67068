"""Real-time scheduling for the periodic loops (host control loop, world loop), where the OS permits it.

A loop that stalls for the firmware's host timeout (100 ms) is stopped by the firmware, rightly; on a
loaded machine a normal-priority Python thread can stall that long. SCHED_FIFO at a modest priority lets
the loop preempt batch work. Without the privilege (not root, no CAP_SYS_NICE) nothing changes and the
caller records why.

Only periodic loops that sleep between cycles may run real-time. CPU-bound work must not: once the
real-time tasks use 95 % of the CPU (kernel.sched_rt_runtime_us), Linux throttles *all* of them for the
rest of the second, the firmware and the world loop included -- measured here as 40-110 ms stalls and
HOST_LOST stops when a child process started from a real-time thread (it inherits SCHED_FIFO) imported
numpy. :func:`normal_scheduling` gives such work back to the normal scheduler, and every child process is
started under :func:`unprivileged_children` (measured before it: the tracker client's child imported numpy at
the host's SCHED_FIFO 20 while the world loop ran at 25, both CPUs went real-time, and a SCHED_FIFO 99 probe
stalled 121 ms -- the firmware dropped its run permit during registration).
"""

from __future__ import annotations

import contextlib
import os
from collections.abc import Iterator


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


@contextlib.contextmanager
def normal_priority() -> Iterator[None]:
    """Run the block on SCHED_OTHER if the calling thread is real-time; its own policy is back on exit.

    For waits the loop cannot avoid that spin instead of sleeping: ur-rtde's ``servoL`` / ``servoStop`` loop
    without a pause until the controller reports ready for the next command. At SCHED_FIFO that spin owns
    its core, so a normal-priority thread that must run for the wait to end -- the simulated controller on
    this machine -- waits for it: measured on the simulated OR at 500 Hz, servoL calls of 20-127 ms and a
    firmware HOST_LOST (no heartbeat meanwhile). A real controller is another computer, so there the spin
    only wastes the core; on SCHED_OTHER it shares it.
    """
    if not hasattr(os, "sched_getscheduler"):
        yield
        return
    try:
        policy, param = os.sched_getscheduler(0), os.sched_getparam(0)
    except OSError:
        yield
        return
    if policy == os.SCHED_OTHER:
        yield
        return
    normal_scheduling()
    try:
        yield
    finally:
        with contextlib.suppress(OSError):
            os.sched_setscheduler(0, policy, param)


def unprivileged_children() -> contextlib.AbstractContextManager[None]:
    """Start processes inside this block: they begin on SCHED_OTHER whatever the calling thread runs at
    (a child inherits its parent thread's policy at fork; the thread gets its own policy back on exit)."""
    return normal_priority()


@contextlib.contextmanager
def scheduling_restored() -> Iterator[None]:
    """The calling thread's policy is back to what it was on exit: a scenario run from a test process must
    not leave that process (and what it starts next) real-time."""
    try:
        saved = (os.sched_getscheduler(0), os.sched_getparam(0)) if hasattr(os, "sched_getscheduler") else None
    except OSError:
        saved = None
    try:
        yield
    finally:
        if saved is not None:
            with contextlib.suppress(OSError):
                os.sched_setscheduler(0, *saved)
