"""ur-rtde's real RTDEReceiveInterface / RTDEControlInterface against the simulator in CB3 3.15 mode."""

from __future__ import annotations

import time
from collections.abc import Iterator

import numpy as np
import pytest
import rtde_control
import rtde_receive
from raess_sim.ur5.kinematics import UR5Kinematics
from raess_sim.ur5.process import UR5SimProcess

from .helpers import RawRTDE, wait_for

HOST = "127.0.0.21"
TCP = [0.0, 0.0, 0.25, 0.0, 0.0, 0.0]  # an endoscope 25 cm along the flange z axis


@pytest.fixture(scope="module")
def sim() -> Iterator[UR5SimProcess]:
    with UR5SimProcess(HOST, "3.15", tcp_offset=TCP, seed=3) as s:
        yield s


@pytest.fixture(scope="module")
def clients(
    sim: UR5SimProcess,
) -> Iterator[tuple[rtde_receive.RTDEReceiveInterface, rtde_control.RTDEControlInterface]]:
    r = rtde_receive.RTDEReceiveInterface(HOST)
    c = rtde_control.RTDEControlInterface(HOST)
    yield r, c
    c.stopScript()
    c.disconnect()
    r.disconnect()


@pytest.mark.timeout(30)
def test_connects_and_runs_the_control_script(sim: UR5SimProcess, clients) -> None:
    r, c = clients
    assert c.isConnected() and r.isConnected()
    assert c.isProgramRunning()
    assert r.getRuntimeState() == 2  # PLAYING
    assert r.getSafetyMode() == 1 and r.getRobotMode() == 7
    log = sim.call("dashboard_log")
    assert all(cmd in ("PolyscopeVersion", "get serial number", "is in remote control", "stop") for cmd in log)


@pytest.mark.timeout(30)
def test_servol_reaches_pose_consistent_with_fk(clients) -> None:
    r, c = clients
    start = np.array(r.getActualTCPPose())
    target = start + np.array([0.02, -0.01, 0.03, 0, 0, 0])
    dt = 0.008
    for _ in range(150):  # 1.2 s of 125 Hz servoL
        t0 = c.initPeriod()
        assert c.servoL(list(target), 0.5, 0.5, dt, 0.1, 300)
        c.waitPeriod(t0)
    assert c.servoStop(10.0)
    time.sleep(0.1)
    q = np.array(r.getActualQ())
    pose = np.array(r.getActualTCPPose())
    assert np.linalg.norm(pose[:3] - target[:3]) < 0.3e-3
    fk = UR5Kinematics(TCP).fk(q)
    assert pose == pytest.approx(fk, abs=1e-6)
    assert np.array(r.getActualQd()) == pytest.approx(np.zeros(6), abs=1e-3)


@pytest.mark.timeout(30)
def test_speedl_moves_and_stopl_stops(clients) -> None:
    r, c = clients
    p0 = np.array(r.getActualTCPPose())
    assert c.speedL([0.0, 0.05, 0.0, 0, 0, 0], 0.5, 0.0)
    time.sleep(0.6)
    v = np.array(r.getActualTCPSpeed())
    assert v[:3] == pytest.approx([0.0, 0.05, 0.0], abs=2e-3)
    t0 = time.monotonic()
    c.stopL(1.0)  # void in ur-rtde 1.6.5; 0.05 m/s at 1 m/s^2 stops in 50 ms
    assert wait_for(lambda: np.linalg.norm(r.getActualTCPSpeed()[:3]) < 1e-6, 1.0)
    assert time.monotonic() - t0 < 0.3
    moved = np.array(r.getActualTCPPose())[1] - p0[1]
    assert 0.02 < moved < 0.05
    time.sleep(0.3)
    assert np.array(r.getActualTCPPose())[1] - p0[1] == pytest.approx(moved, abs=2e-4)  # stays stopped


@pytest.mark.timeout(30)
def test_movel_blocks_until_arrival(clients) -> None:
    r, c = clients
    target = np.array(r.getActualTCPPose()) + np.array([-0.03, 0.0, -0.02, 0, 0, 0])
    assert c.moveL(list(target), 0.1, 0.5)
    assert np.array(r.getActualTCPPose())[:3] == pytest.approx(target[:3], abs=0.2e-3)


@pytest.mark.timeout(30)
def test_tcp_offset_and_kinematics_via_script_commands(clients) -> None:
    r, c = clients
    assert c.getTCPOffset() == pytest.approx(TCP)
    q = r.getActualQ()
    assert c.getForwardKinematics(q, TCP) == pytest.approx(list(UR5Kinematics(TCP).fk(q)), abs=1e-9)


@pytest.mark.timeout(30)
def test_data_rate_is_125_hz() -> None:
    raw = RawRTDE(HOST)
    try:
        assert raw.request("V", b"\x00\x02") == b"\x01"
        rid, types = raw.setup_outputs(["timestamp"], 125.0)
        assert rid == 1 and types == ["DOUBLE"]
        assert raw.request("S") == b"\x01"
        stamps = []
        t_end = time.monotonic() + 1.0
        while time.monotonic() < t_end:
            t, p = raw.recv()
            if t == "U":
                stamps.append(np.frombuffer(p[1:9], dtype=">f8")[0])
        assert 100 <= len(stamps) <= 140
        assert np.diff(stamps) == pytest.approx(0.008, abs=1e-9)
    finally:
        raw.close()


@pytest.mark.timeout(30)
def test_rate_follows_ur_rtde_frequency(clients) -> None:
    r, _ = clients
    ts0, w0 = r.getTimestamp(), time.monotonic()
    assert wait_for(lambda: r.getTimestamp() > ts0 + 0.5, 2.0)
    assert (r.getTimestamp() - ts0) / (time.monotonic() - w0) == pytest.approx(1.0, abs=0.1)
