"""The robot command process: the loop's posts never block, the newest command wins, the spin runs on the
normal scheduler, and a failing command or a vanished process is an error the loop can read."""

from __future__ import annotations

import functools
import os
import time

import pytest
from fake_controls import RecordingControl, refusing_control
from raess.devices.robot_commands import CommandProcess, RobotCommandError
from raess.realtime import try_realtime

pytestmark = pytest.mark.timeout(60)


def start(**kw: object) -> CommandProcess:
    return CommandProcess("test", functools.partial(RecordingControl, **kw)).start()


def test_posts_never_block_and_the_newest_command_wins() -> None:
    cmds = start(delay_s=0.2)  # every command spins 200 ms (a slow controller)
    try:
        t0 = time.monotonic()
        for k in range(500):  # a second at 500 Hz, posted while the child is busy
            cmds.post("servoL", [0.1, -0.4, 0.3 + k * 1e-6, 0.0, 3.1, 0.0], 0.0, 0.0, 0.002, 0.1, 300.0)
        cmds.post("servoStop", 2.0)
        posting = time.monotonic() - t0
        assert cmds.wait_idle(5.0)
        assert posting < 0.5, f"posting 501 commands took {posting:.3f} s"  # at 200 ms each, sent ones took 100 s
        ran = [t.kind for t in cmds.timings]
        assert ran[-1] == "servoStop" and len(ran) <= 3, ran  # the first two, then the newest: the hold
        assert cmds.last_result[0] == "servoStop"
        assert cmds.replaced == 501 - len(ran)
    finally:
        cmds.close()


def test_commands_run_in_order_when_the_controller_keeps_up() -> None:
    cmds = start()
    try:
        for k in range(20):
            cmds.post("servoL", [float(k)] * 6, 0.0, 0.0, 0.008, 0.1, 300.0)
            assert cmds.wait_idle(2.0)
            assert cmds.last_result[1][0] == [float(k)] * 6
        assert cmds.replaced == 0 and len(cmds.timings) == 20
        assert all(t.wait_s >= 0 and t.run_s >= 0 for t in cmds.timings)
    finally:
        cmds.close()


@pytest.mark.skipif(os.geteuid() != 0, reason="SCHED_FIFO needs root (CI runs as root)")
def test_the_spin_runs_on_the_normal_scheduler_while_the_loop_is_real_time() -> None:
    """ur-rtde spins until the controller is ready: at SCHED_FIFO it starved the simulated controller."""
    import threading

    out: dict[str, object] = {}

    def body() -> None:  # on a thread of its own: the policy is per thread
        out["rt"] = try_realtime(3)
        cmds = start()
        try:
            cmds.post("servoL", [0.0] * 6, 0.0, 0.0, 0.002, 0.1, 300.0)
            cmds.wait_idle(5.0)
            out["child"] = cmds.last_result[2]
            out["self"] = os.sched_getscheduler(0)
        finally:
            cmds.close()

    th = threading.Thread(target=body)
    th.start()
    th.join()
    assert out["rt"] == "SCHED_FIFO priority 3"
    assert out["child"] == os.SCHED_OTHER and out["self"] == os.SCHED_FIFO


def test_a_failing_command_is_an_error_until_one_succeeds() -> None:
    cmds = start(fail="servoL")
    try:
        cmds.post("servoL", [0.0] * 6, 0.0, 0.0, 0.008, 0.1, 300.0)
        cmds.wait_idle(2.0)
        assert cmds.error == "servoL: RuntimeError: RTDE control script is not running"
        cmds.post("servoStop", 2.0)
        cmds.wait_idle(2.0)
        assert cmds.error is None
    finally:
        cmds.close()


def test_a_vanished_command_process_is_an_error_and_posting_still_returns() -> None:
    cmds = start()
    try:
        cmds._proc.kill()
        cmds._proc.join()
        for _ in range(5):
            cmds.post("servoL", [0.0] * 6, 0.0, 0.0, 0.008, 0.1, 300.0)
        assert cmds.error is not None and "robot command process ended" in cmds.error
        assert not cmds.wait_idle(0.2)
    finally:
        cmds.close()


def test_a_controller_that_refuses_is_a_clear_error() -> None:
    with pytest.raises(RobotCommandError, match=r"failed to start: RuntimeError: could not connect .* test"):
        CommandProcess("test", refusing_control).start()
