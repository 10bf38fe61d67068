"""e-Series 5.11 mode: 500 Hz data, remote-control check, servoL at 500 Hz."""

from __future__ import annotations

import time
from collections.abc import Iterator

import numpy as np
import pytest
import rtde_control
import rtde_receive
from raess_sim.ur5.process import UR5SimProcess

from .helpers import RawRTDE

HOST = "127.0.0.22"


@pytest.fixture(scope="module")
def sim() -> Iterator[UR5SimProcess]:
    with UR5SimProcess(HOST, "5.11", seed=4) as s:
        yield s


@pytest.mark.timeout(60)
def test_eseries_clients_servol_at_500_hz(sim: UR5SimProcess) -> None:
    r = rtde_receive.RTDEReceiveInterface(HOST)
    c = rtde_control.RTDEControlInterface(HOST)
    try:
        assert "is in remote control" in sim.call("dashboard_log")  # 127.0.0.x is not localhost
        assert c.isProgramRunning()
        start = np.array(r.getActualTCPPose())
        target = start + np.array([0.0, 0.02, -0.02, 0, 0, 0])
        for _ in range(500):
            t0 = c.initPeriod()
            assert c.servoL(list(target), 0.5, 0.5, 0.002, 0.1, 300)
            c.waitPeriod(t0)
        c.servoStop(10.0)
        time.sleep(0.1)
        assert np.linalg.norm(np.array(r.getActualTCPPose())[:3] - target[:3]) < 0.3e-3
    finally:
        c.stopScript()
        c.disconnect()
        r.disconnect()


@pytest.mark.timeout(30)
def test_data_rate_is_500_hz(sim: UR5SimProcess) -> None:
    raw = RawRTDE(HOST)
    try:
        raw.request("V", b"\x00\x02")
        assert raw.request("v")[:8] == b"\x00\x00\x00\x05\x00\x00\x00\x0b"
        rid, _ = raw.setup_outputs(["timestamp", "actual_q"], 500.0)
        assert rid == 1
        assert raw.request("S") == b"\x01"
        arrivals, stamps = [], []
        t_end = time.monotonic() + 1.0
        while time.monotonic() < t_end:
            t, p = raw.recv()
            if t == "U":
                arrivals.append(time.perf_counter())
                stamps.append(np.frombuffer(p[1:9], dtype=">f8")[0])
        assert 400 <= len(stamps) <= 560  # roughly 500 Hz on a busy 2-core machine
        assert np.diff(stamps) == pytest.approx(0.002, abs=1e-9)  # no package skipped in controller time
        assert np.median(np.diff(arrivals)) == pytest.approx(0.002, abs=0.0005)
    finally:
        raw.close()


@pytest.mark.timeout(30)
def test_frequency_above_controller_rate_is_refused(sim: UR5SimProcess) -> None:
    raw = RawRTDE(HOST)
    try:
        raw.request("V", b"\x00\x02")
        rid, _ = raw.setup_outputs(["timestamp"], 1000.0)
        assert rid == 0
    finally:
        raw.close()
