"""The robot command process: the loop's posts never block, the newest command wins, the spin runs on the
normal scheduler, and a failing command or a vanished process is an error the loop can read."""

from __future__ import annotations

import functools
import os
import time

import pytest
from fake_controls import CutControl, RecordingControl, refusing_control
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


def test_a_restart_never_blocks_keeps_the_newest_command_and_then_runs_it(tmp_path) -> None:
    """A cut connection: commands return False (ur-rtde's script stopped). restart() returns at once; the
    servoLs posted while the fresh child starts wait, the newest pending, and run once it is up."""
    cmds = CommandProcess("test", functools.partial(CutControl, marker=str(tmp_path / "cut"))).start()
    try:
        cmds.post("servoStop", 2.0)
        assert cmds.wait_idle(5.0) and cmds.refused and cmds.last_result is False
        old = cmds.pid
        t0 = time.monotonic()
        cmds.restart()
        for k in range(50):
            cmds.post("servoL", [0.1, -0.4, 0.3 + k * 1e-6, 0.0, 3.1, 0.0], 0.0, 0.0, 0.008, 0.1, 300.0)
        assert time.monotonic() - t0 < 0.5  # the child's start (imports, ur-rtde) is not the caller's time
        assert cmds.wait_idle(10.0)
        assert cmds.restarts == [True] and cmds.pid != old
        assert not cmds.refused and cmds.last_result[0] == "servoL" and cmds.last_result[1][0][2] == 0.3 + 49e-6
        assert cmds.error is None
    finally:
        cmds.close()


class FakeReceive:
    """ur-rtde's state interface: a normal robot whose controller clock runs; ``connected`` as ur-rtde says."""

    def __init__(self, connected: bool = True, bits: int = 1) -> None:
        self.connected, self.bits, self.t0 = connected, bits, time.monotonic()

    def isConnected(self) -> bool:
        return self.connected

    def getTimestamp(self) -> float:
        return time.monotonic() - self.t0 if self.connected else 0.0

    def getActualTCPPose(self) -> list[float]:
        return [0.1, -0.4, 0.3, 0.0, 3.1, 0.0]

    def getActualTCPSpeed(self) -> list[float]:
        return [0.0] * 6

    def getActualQ(self) -> list[float]:
        return [0.0] * 6

    def getSafetyStatusBits(self) -> int:
        return self.bits

    def disconnect(self) -> None:
        pass


def test_the_client_restarts_refused_commands_only_while_the_robot_is_normal(tmp_path) -> None:
    from raess.devices.robot import NORMAL, SAFEGUARD, RobotClient

    receive = FakeReceive(bits=NORMAL | SAFEGUARD)
    cut = functools.partial(CutControl, marker=str(tmp_path / "cut"))
    client = RobotClient("test", receive=receive, command_factory=cut, reconnect_interval_s=0.05)
    try:
        client.hold()
        assert client.commands.wait_idle(5.0) and client.commands.refused
        end = time.monotonic() + 0.3
        while time.monotonic() < end:  # a safeguard stop: refused commands are the stop's, not a cut link
            client.read()
            time.sleep(0.01)
        assert client.commands.restarts == [] and client.events == []
        receive.bits = NORMAL
        end = time.monotonic() + 10.0
        while time.monotonic() < end and not client.commands.restarts:
            client.read()
            time.sleep(0.01)
        assert client.commands.restarts == [True]
        assert [e["event"] for e in client.events] == ["robot_commands_restart"]
        client.hold()
        assert client.commands.wait_idle(5.0) and not client.commands.refused
    finally:
        client.close()


@pytest.mark.parametrize("listening", [True, False])
def test_a_lost_state_connection_is_rebuilt_once_the_controller_answers(listening: bool) -> None:
    """isConnected() False: a thread connects a plain socket first (ur-rtde's constructor would hold the GIL
    until the controller answers), then builds a new interface that replaces the dead one; nothing there is
    a recorded failure, tried again only after the interval."""
    import socket

    from raess.devices.robot import RTDE_PORT, RobotClient

    host = "127.0.0.43" if listening else "127.0.0.44"
    server = socket.create_server((host, RTDE_PORT)) if listening else None
    built: list[FakeReceive] = []

    def factory(h: str, hz: float) -> FakeReceive:
        built.append(FakeReceive())
        return built[-1]

    dead = FakeReceive(connected=False)
    client = RobotClient(host, receive=dead, receive_factory=factory, command_factory=RecordingControl,
                         reconnect_interval_s=0.5)  # fmt: skip
    try:
        assert client.command_error == "the robot's RTDE connection is lost"  # a cut is a stop, not a hold
        end = time.monotonic() + 0.4  # within one interval: one attempt
        while time.monotonic() < end:
            client.read()
            time.sleep(0.01)
        kinds = [e["event"] for e in client.events]
        if listening:
            assert kinds == ["robot_state_reconnected", "robot_commands_restart"]  # one cable: both were cut
            assert client.receive is built[0] and client.age() < 0.1
            assert client.commands.wait_idle(10.0) and client.command_error is None  # the fresh command process
        else:
            assert kinds == ["robot_state_reconnect_failed"] and client.receive is dead and not built
            assert "refused" in client.events[0]["error"].lower(), client.events
            assert client.command_error == "the robot's RTDE connection is lost"
    finally:
        client.close()
        if server is not None:
            server.close()


def test_a_killed_command_process_is_an_error_then_restarted() -> None:
    """The loop reads the error (and stops the robot through the firmware); one interval later the client
    starts a fresh command process, so once the operator has cleared the stop the robot can be commanded."""
    import signal

    from raess.devices.robot import RobotClient

    client = RobotClient("test", receive=FakeReceive(), command_factory=RecordingControl, reconnect_interval_s=0.2)
    try:
        old = client.commands.pid
        os.kill(old, signal.SIGKILL)
        end = time.monotonic() + 5.0
        while time.monotonic() < end and client.command_error is None:
            client.read()
            time.sleep(0.01)
        assert "ended" in (client.command_error or "")
        end = time.monotonic() + 10.0
        while time.monotonic() < end and (not client.commands.restarts or client.command_error is not None):
            client.read()
            time.sleep(0.01)
        assert client.commands.restarts == [True] and client.commands.pid != old
        assert client.command_error is None
        assert [e["event"] for e in client.events] == ["robot_commands_restart"]
        assert "the command client failed" in client.events[0]["text"]
    finally:
        client.close()
