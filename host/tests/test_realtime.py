"""Scheduling hygiene (raess.realtime): only the periodic loops run real-time; children and the caller of a
scenario do not. A CPU-bound child at SCHED_FIFO throttles every real-time task, the firmware included."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import threading
from collections.abc import Callable

import pytest
from raess.realtime import scheduling_restored, try_realtime, unprivileged_children

pytestmark = [
    pytest.mark.timeout(30),
    pytest.mark.skipif(os.geteuid() != 0, reason="SCHED_FIFO needs root (CI runs as root)"),
]

CHILD = [sys.executable, "-c", "import os; print(os.sched_getscheduler(0))"]


def _in_thread(fn: Callable[[], object]) -> object:
    """Run ``fn`` in a thread of its own: a policy is per thread, and pytest's must stay as it is."""
    box: list[object] = []
    t = threading.Thread(target=lambda: box.append(fn()))
    t.start()
    t.join(20)
    return box[0]


def _child_policy() -> int:
    return int(subprocess.run(CHILD, capture_output=True, text=True, check=True).stdout)


def test_a_child_started_from_a_real_time_thread_inherits_it_unless_unprivileged() -> None:
    def body() -> tuple[int, int, int]:
        assert try_realtime(3) == "SCHED_FIFO priority 3"
        inherited = _child_policy()
        with unprivileged_children():
            spared = _child_policy()
        return inherited, spared, os.sched_getscheduler(0)

    inherited, spared, after = _in_thread(body)  # type: ignore[misc]
    assert inherited == os.SCHED_FIFO  # what the guard is for
    assert spared == os.SCHED_OTHER
    assert after == os.SCHED_FIFO  # the loop gets its priority back


def test_scheduling_restored_undoes_a_real_time_switch_inside() -> None:
    def body() -> tuple[int, int]:
        with scheduling_restored():
            try_realtime(3)
            inside = os.sched_getscheduler(0)
        return inside, os.sched_getscheduler(0)

    assert _in_thread(body) == (os.SCHED_FIFO, os.SCHED_OTHER)


AFFINITY_CHILD = [sys.executable, "-c", "import json, os; print(json.dumps(sorted(os.sched_getaffinity(0))))"]


@pytest.mark.skipif((os.cpu_count() or 1) < 2, reason="a CPU of its own for the loop needs two CPUs")
def test_the_loop_gets_a_cpu_of_its_own_and_children_start_off_it() -> None:
    """Measured at 500 Hz: the loop alone on a CPU missed 0.04-2.3 % of its deadlines, sharing them 2-23 %."""
    from raess.realtime import cpu_plan, keep_off_loop_cpu, normal_scheduling, onto_loop_cpu

    plan = cpu_plan()
    assert plan is not None and len(plan.loop) == 1 and not plan.loop & plan.rest
    assert plan.loop | plan.rest <= set(range(os.cpu_count() or 1))

    def body() -> tuple[set[int], list[int], set[int], set[int], tuple[set[int], int]]:
        assert "control loop on CPU" in onto_loop_cpu()
        assert try_realtime(3) == "SCHED_FIFO priority 3"
        on_loop = os.sched_getaffinity(0)
        with unprivileged_children():
            child = json.loads(subprocess.run(AFFINITY_CHILD, capture_output=True, text=True, check=True).stdout)
        after = os.sched_getaffinity(0)
        keep_off_loop_cpu()
        off = os.sched_getaffinity(0)
        onto_loop_cpu()
        batch: list[tuple[set[int], int]] = []

        def work() -> None:  # a thread the loop starts inherits its CPU and policy (tracker reconnect, paths)
            normal_scheduling()
            batch.append((os.sched_getaffinity(0), os.sched_getscheduler(0)))

        t = threading.Thread(target=work)
        t.start()
        t.join(10)
        return on_loop, child, after, off, batch[0]

    on_loop, child, after, off, batch = _in_thread(body)  # type: ignore[misc]
    assert on_loop == set(plan.loop) and after == set(plan.loop)  # the loop keeps its CPU
    assert set(child) == set(plan.rest)  # the world, the tracker and command clients: never on the loop's CPU
    assert off == set(plan.rest)
    assert batch == (set(plan.loop), os.SCHED_OTHER)  # batch work: not real-time (its CPU: normal_scheduling)


@pytest.mark.skipif((os.cpu_count() or 1) < 2, reason="a CPU of its own for the loop needs two CPUs")
def test_procedures_run_on_the_loop_cpu_and_give_it_back() -> None:
    """Before the loop runs, its CPU is the procedures' (they heartbeat and servo as the loop does); after the
    block the thread is where it was (off the loop's CPU, as between runs)."""
    from raess.realtime import cpu_plan, keep_off_loop_cpu, on_loop_cpu

    plan = cpu_plan()
    assert plan is not None

    def body() -> tuple[set[int], set[int]]:
        keep_off_loop_cpu()
        with on_loop_cpu():
            inside = os.sched_getaffinity(0)
        return inside, os.sched_getaffinity(0)

    inside, after = _in_thread(body)  # type: ignore[misc]
    assert inside == set(plan.loop) and after == set(plan.rest)


@pytest.mark.skipif((os.cpu_count() or 1) < 2, reason="a CPU of its own for the loop needs two CPUs")
def test_a_host_keeps_its_threads_on_the_loop_cpu_and_its_processes_off_it() -> None:
    """Threads share the interpreter's lock with the loop: they live on its CPU, where only the loop preempts
    them; the processes they start live on the others."""
    import json
    import subprocess

    from raess.realtime import cpu_plan, host_placement, unprivileged_children

    plan = cpu_plan()
    assert plan is not None

    def body() -> tuple[set[int], set[int], set[int], int]:
        host_placement()
        seen: list[set[int]] = []
        t = threading.Thread(target=lambda: seen.append(os.sched_getaffinity(0)))
        t.start()
        t.join(10)
        with unprivileged_children():
            child = subprocess.run(["python3", "-c", "import os; print(sorted(os.sched_getaffinity(0)))"],
                                   capture_output=True, text=True, timeout=30)  # fmt: skip
        return seen[0], os.sched_getaffinity(0), set(json.loads(child.stdout)), os.sched_getscheduler(0)

    started, caller, child, policy = _in_thread(body)  # type: ignore[misc]
    assert started == caller == set(plan.loop) and child == set(plan.rest)
    assert policy == os.SCHED_OTHER


def test_a_plan_is_passed_on_and_garbage_is_a_clear_error() -> None:
    from raess.realtime import CpuPlan, _parse_plan

    assert _parse_plan("loop=3;rest=0,1,2") == CpuPlan(frozenset({3}), frozenset({0, 1, 2}))
    for bad in ("", "loop=1", "loop=1;rest=1", "loop=;rest=0", "loop=x;rest=0"):
        with pytest.raises(ValueError, match=r"RAESS_CPU_PLAN=.*expected 'loop=N;rest=N,\.\.\.'"):
            _parse_plan(bad)


def test_a_shared_loop_cpu_in_the_config_reserves_nothing(monkeypatch: pytest.MonkeyPatch) -> None:
    import raess.config
    from raess.realtime import cpu_plan

    cfg = raess.config.load_config()
    monkeypatch.setattr(raess.config, "load_config", lambda: {**cfg, "robot": {**cfg["robot"], "loop_cpu": "shared"}})
    assert cpu_plan.__wrapped__() is None


def test_scheduling_restored_undoes_a_cpu_switch_inside() -> None:
    def body() -> tuple[set[int], set[int]]:
        before = os.sched_getaffinity(0)
        with scheduling_restored():
            os.sched_setaffinity(0, {min(before)})
        return before, os.sched_getaffinity(0)

    before, after = _in_thread(body)  # type: ignore[misc]
    assert before == after
