"""The host's robot client (real ur-rtde) against the UR5 simulator: state, freshness, servoL, stop bits."""

from __future__ import annotations

import time

import numpy as np
import pytest
from raess.devices.robot import SAFEGUARD, RobotClient, describe_safety
from raess_sim.ur5.process import UR5SimProcess

pytestmark = pytest.mark.timeout(90)
HOST = "127.0.0.41"


@pytest.fixture(scope="module")
def rig():
    sim = UR5SimProcess(HOST, "3.15", permit_timeout_s=0.05).start()
    sim.feed_permit(True, 0.005)
    client = RobotClient(HOST)
    yield sim, client
    client.close()
    sim.stop()


def test_state_is_fresh_and_servo_moves_the_tcp(rig) -> None:
    _sim, client = rig
    st = client.read()
    assert not st.stopped, describe_safety(st.safety_bits)
    assert client.age() < 0.05
    target = st.tcp_pose.copy()
    target[2] += 0.01  # 10 mm up
    for _ in range(200):  # 1.6 s at 125 Hz
        t0 = time.monotonic()
        client.servo_l(target, 0.008)
        time.sleep(max(0.0, 0.008 - (time.monotonic() - t0)))
    client.hold()
    assert np.linalg.norm(client.read().tcp_pose[:3] - target[:3]) < 0.5e-3


def test_a_dropped_permit_shows_in_the_bits_though_servol_returns_true(rig) -> None:
    sim, client = rig
    sim.feed_permit(None)  # the permit goes stale
    deadline = time.monotonic() + 2
    while time.monotonic() < deadline and not client.read().safety_bits & SAFEGUARD:
        time.sleep(0.01)
    st = client.read()
    assert st.stopped and "safeguard stop" in describe_safety(st.safety_bits)
    # ur-rtde itself cannot tell (the client posts its servoL and returns nothing); the bits can
    client.servo_l(st.tcp_pose, 0.008)
    assert client.commands.wait_idle(2.0) and client.commands.last_result is True
    assert client.command_error is None
    sim.feed_permit(True, 0.005)


def test_a_silent_robot_is_stale(rig) -> None:
    _, client = rig
    client.read()
    assert client.age(now=client.clock() + 0.5) >= 0.45


def test_a_cut_rtde_connection_is_reconnected_on_both_sides_and_recorded() -> None:
    """A pulled cable, out for 1 s: ur-rtde recovers neither side by itself (measured: the state froze; the
    commands returned True while their writes failed). The client tries the state again every interval
    (failures recorded), builds a new state interface once the controller answers, then a fresh command
    process; servoL moves the TCP again."""
    host = "127.0.0.42"
    sim = UR5SimProcess(host, "3.15", permit_timeout_s=0.05).start()
    sim.feed_permit(True, 0.005)
    client = RobotClient(host, reconnect_interval_s=0.2)
    try:
        start = client.read().tcp_pose.copy()
        assert sim.call("drop_rtde_clients", 1.0) == 2  # and refused for 1 s: the cable still out
        target = start.copy()
        target[2] += 0.01
        moved, deadline = False, time.monotonic() + 10
        while time.monotonic() < deadline and not moved:
            st = client.read()
            if client.age() < 0.05:
                client.servo_l(target, 0.008)
            moved = np.linalg.norm(st.tcp_pose[:3] - start[:3]) > 5e-3
            time.sleep(0.008)
        kinds = [e["event"] for e in client.events]
        k = kinds.index("robot_state_reconnected")
        assert k >= 1 and set(kinds[:k]) == {"robot_state_reconnect_failed"}, client.events  # while it was out
        assert kinds[k + 1 :] == ["robot_commands_restart"], client.events
        assert client.commands.restarts == [True], client.commands.error
        assert moved, f"the TCP did not move after the reconnection: {client.events}"
        assert client.command_error is None
    finally:
        client.close()
        sim.stop()
