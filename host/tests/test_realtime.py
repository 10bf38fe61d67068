"""Scheduling hygiene (raess.realtime): only the periodic loops run real-time; children and the caller of a
scenario do not. A CPU-bound child at SCHED_FIFO throttles every real-time task, the firmware included."""

from __future__ import annotations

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


class _Control:
    """ur-rtde's control interface as the loop meets it; records the policy each command runs at."""

    def __init__(self) -> None:
        self.policies: list[int] = []

    def _command(self, *args: object) -> bool:
        self.policies.append(os.sched_getscheduler(0))
        return True

    servoL = servoStop = stopL = stopScript = disconnect = _command


def test_robot_commands_run_at_normal_priority_while_the_loop_stays_real_time() -> None:
    from raess.devices.robot import RobotClient

    control = _Control()

    def body() -> tuple[int, int]:
        assert try_realtime(3) == "SCHED_FIFO priority 3"
        robot = RobotClient("test", interfaces=(object(), control))
        robot.servo_l([0.1, -0.4, 0.3, 0.0, 3.1, 0.0], 0.002)
        robot.hold()
        robot.stop_linear()
        return os.sched_getscheduler(0), os.sched_getparam(0).sched_priority

    assert _in_thread(body) == (os.SCHED_FIFO, 3)
    # ur-rtde spins until the controller is ready: at SCHED_FIFO it starved the simulated controller (HOST_LOST)
    assert control.policies == [os.SCHED_OTHER] * 3
