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

With two or more CPUs the control loop also gets one of its own (:func:`cpu_plan`, ``robot.loop_cpu``):
the loop thread moves onto it (:func:`onto_loop_cpu`), and everything else is started off it.
"""

from __future__ import annotations

import contextlib
import functools
import os
from collections.abc import Iterator
from dataclasses import dataclass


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
    """Batch work: put the calling thread (and what it starts: children inherit the policy) on SCHED_OTHER.

    Its CPU stays as it is. Moving the path-loading thread (started by the loop, on the loop's CPU) onto the
    others stopped a CI run with HOST_LOST: that thread holds the GIL between its calls, and on the CPU it
    shares with the world and the firmware it waited to run while the loop waited for the GIL."""
    _scheduler_other()


def _scheduler_other() -> None:
    if hasattr(os, "sched_setscheduler"):
        with contextlib.suppress(OSError):
            os.sched_setscheduler(0, os.SCHED_OTHER, os.sched_param(0))


@contextlib.contextmanager
def normal_priority() -> Iterator[None]:
    """Run the block on SCHED_OTHER if the calling thread is real-time; its own policy is back on exit.

    For work that spins or is batch work, and for starting children (:func:`unprivileged_children`). Measured
    when ur-rtde's ``servoL`` (which spins until the controller reports ready) ran at the loop's SCHED_FIFO:
    the spin owned its core and starved the normal-priority simulated controller it waited for -- servoL
    calls of 20-127 ms and a firmware HOST_LOST. The commands now spin in a process of their own on the
    normal scheduler (:mod:`raess.devices.robot_commands`).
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
    _scheduler_other()
    try:
        yield
    finally:
        with contextlib.suppress(OSError):
            os.sched_setscheduler(0, policy, param)


@contextlib.contextmanager
def unprivileged_children() -> Iterator[None]:
    """Start processes inside this block: they begin on SCHED_OTHER whatever the calling thread runs at, and
    off the control loop's CPU (:func:`cpu_plan`). A child inherits its parent thread's policy and affinity
    at fork; the thread gets its own back on exit."""
    with normal_priority(), _affinity(None if (plan := cpu_plan()) is None else plan.rest):
        yield


# ---- a CPU of its own for the control loop ----------------------------------------------------------
# Measured on the simulated OR at 500 Hz (two CPUs): with every process free to run anywhere, the loop's
# cycle took p50 1.1-1.4 ms and missed its 2 ms deadline in 2-23 % of cycles, though it was not preempted
# (time.thread_time): whatever ran on its CPU between cycles left it a cold cache. With the loop alone on
# one CPU and the world, firmware, tracker and command processes on the other: p50 0.55 ms, 0.2 % misses.
# Pinning the loop thread alone (the others still free to use its CPU) did not help (5.8-10 %).

CPU_PLAN_ENV = "RAESS_CPU_PLAN"  # "loop=3;rest=0,1,2": one plan for the whole process tree (children inherit it)


@dataclass(frozen=True)
class CpuPlan:
    loop: frozenset[int]  # the control loop's thread, alone
    rest: frozenset[int]  # every other process and thread of the stack

    def __str__(self) -> str:
        return f"control loop on CPU {_cpus(self.loop)}, everything else on CPU {_cpus(self.rest)}"


def _cpus(s: frozenset[int]) -> str:
    return ",".join(map(str, sorted(s)))


def _parse_plan(text: str) -> CpuPlan:
    """The plan a parent passed on; a malformed one is an error naming the variable, not a silent no-plan."""
    try:
        parts = dict(kv.split("=", 1) for kv in text.split(";"))
        loop, rest = (frozenset(int(c) for c in parts[k].split(",")) for k in ("loop", "rest"))
    except (KeyError, ValueError):
        loop = rest = frozenset()
    if not loop or not rest or loop & rest:
        raise ValueError(f"{CPU_PLAN_ENV}={text!r}: expected 'loop=N;rest=N,...' with disjoint, non-empty sets")
    return CpuPlan(loop, rest)


@functools.cache
def cpu_plan() -> CpuPlan | None:
    """The loop's CPU and the others, or None: fewer than two CPUs, no affinity API, or ``robot.loop_cpu`` is
    "shared". The first process of a tree decides from the CPUs it may use (a ``taskset`` is respected) and
    passes the plan on in the environment."""
    if not hasattr(os, "sched_setaffinity"):
        return None
    from raess.config import load_config

    if load_config()["robot"]["loop_cpu"] != "dedicated":
        return None
    inherited = os.environ.get(CPU_PLAN_ENV)
    if inherited is not None:
        return _parse_plan(inherited)
    cpus = sorted(os.sched_getaffinity(0))
    if len(cpus) < 2:
        return None
    plan = CpuPlan(frozenset(cpus[-1:]), frozenset(cpus[:-1]))
    os.environ[CPU_PLAN_ENV] = f"loop={_cpus(plan.loop)};rest={_cpus(plan.rest)}"
    return plan


def keep_off_loop_cpu() -> str:
    """Put the calling thread (and the threads and processes it starts) off the loop's CPU; says what it did."""
    return _move_to("rest")


def onto_loop_cpu() -> str:
    """Move the calling thread -- the control loop -- onto its own CPU; says what it did."""
    return _move_to("loop")


@contextlib.contextmanager
def on_loop_cpu() -> Iterator[None]:
    """Run the block on the loop's CPU, its affinity back on exit: a host run inside another program (the
    registration scenario's placements, :func:`host_placement` for each)."""
    with _affinity(None if (plan := cpu_plan()) is None else plan.loop):
        yield


def host_placement() -> str:
    """Where a host's threads live, decided once: the calling thread -- the host's main thread, before it
    opens its devices -- goes onto the loop's CPU at normal priority, and every thread it starts (the
    control loop, which makes itself real-time there; the operator socket's; the device clients') inherits
    that CPU; the processes it starts go off it (:func:`unprivileged_children`).

    Threads of one interpreter share its lock. Measured in a soak with the host's other threads on the
    CPU the world (SCHED_FIFO 25) and the firmware (30) use: one of them took the lock while the loop
    read the bus and was then kept off its CPU by those real-time processes for 259 ms -- the loop waited
    for the lock, missed five heartbeats and the firmware stopped (HOST_LOST). On the loop's CPU they run
    only while the loop sleeps, the loop preempts them at once, and the lock comes back within the switch
    interval."""
    normal_scheduling()
    return _move_to("loop")


def _move_to(side: str) -> str:
    plan = cpu_plan()
    if plan is None:
        return "no CPU reserved for the control loop"
    try:
        os.sched_setaffinity(0, getattr(plan, side))
    except OSError as exc:
        return f"affinity refused ({exc.strerror or exc}): no CPU reserved for the control loop"
    return str(plan)


@contextlib.contextmanager
def _affinity(cpus: frozenset[int] | None) -> Iterator[None]:
    if cpus is None or not hasattr(os, "sched_setaffinity"):
        yield
        return
    try:
        saved = os.sched_getaffinity(0)
        os.sched_setaffinity(0, cpus)
    except OSError:
        yield
        return
    try:
        yield
    finally:
        with contextlib.suppress(OSError):
            os.sched_setaffinity(0, saved)


@contextlib.contextmanager
def scheduling_restored() -> Iterator[None]:
    """The calling thread's policy and CPU affinity are back to what they were on exit: a scenario run from a
    test process must not leave that process (and what it starts next) real-time or pinned."""
    try:
        saved = (os.sched_getscheduler(0), os.sched_getparam(0)) if hasattr(os, "sched_getscheduler") else None
    except OSError:
        saved = None
    cpus = os.sched_getaffinity(0) if hasattr(os, "sched_getaffinity") else None
    try:
        yield
    finally:
        if saved is not None:
            with contextlib.suppress(OSError):
                os.sched_setscheduler(0, *saved)
        if cpus is not None:
            with contextlib.suppress(OSError):
                os.sched_setaffinity(0, cpus)
