"""Protective, safeguard and emergency stops as ur-rtde sees them; none clears by itself."""

from __future__ import annotations

import csv
import json
import math
import time
from collections.abc import Iterator
from pathlib import Path

import dashboard_client
import numpy as np
import pytest
import rtde_control
import rtde_receive
from raess_sim.ur5.process import UR5SimProcess

from .helpers import wait_for

HOST = "127.0.0.23"
PROTECTIVE, SAFEGUARD, EMERGENCY = 1 << 2, 1 << 4, 1 << 7


Rig = tuple[UR5SimProcess, rtde_receive.RTDEReceiveInterface, rtde_control.RTDEControlInterface, Path]


@pytest.fixture
def rig(tmp_path: Path) -> Iterator[Rig]:
    sim = UR5SimProcess(
        HOST, "3.15", record_dir=str(tmp_path), protective_unlock_delay_s=0.5, permit_timeout_s=0.05
    ).start()
    sim.feed_permit(True, 0.005)
    r = c = None
    try:
        r = rtde_receive.RTDEReceiveInterface(HOST)
        c = rtde_control.RTDEControlInterface(HOST)
        yield sim, r, c, tmp_path
    finally:
        if c is not None:
            c.disconnect()
        if r is not None:
            r.disconnect()
        sim.stop()


def _events(d: Path) -> list[str]:
    return [json.loads(line)["event"] for line in (d / "ur5_events.jsonl").read_text().splitlines()]


def _speed(r: rtde_receive.RTDEReceiveInterface) -> float:
    return float(np.max(np.abs(r.getActualQd())))


@pytest.mark.timeout(60)
def test_protective_stop_until_unlocked(rig: Rig) -> None:
    _, r, c, d = rig
    q = r.getActualQ()
    beyond = list(q)
    beyond[0] = 2 * math.pi + 0.2  # outside the +-360 deg joint range
    c.servoJ(beyond, 0.5, 0.5, 0.008, 0.1, 300)
    assert wait_for(r.isProtectiveStopped, 1.0)
    assert r.getSafetyStatusBits() & PROTECTIVE and r.getSafetyMode() == 3
    assert not c.servoL(r.getActualTCPPose(), 0.5, 0.5, 0.008, 0.1, 300)
    db = dashboard_client.DashboardClient(HOST)
    db.connect()
    try:
        with pytest.raises(RuntimeError, match="Cannot unlock protective stop"):
            db.unlockProtectiveStop()  # refused: less than the unlock delay after the stop
        assert r.isProtectiveStopped()
        time.sleep(1.0)
        assert r.isProtectiveStopped()  # it never clears by itself
        assert not c.speedL([0, 0, 0.01, 0, 0, 0], 0.5, 0.0)
        db.unlockProtectiveStop()
        assert wait_for(lambda: not r.isProtectiveStopped(), 1.0)
        assert r.getSafetyStatusBits() & 1  # normal mode
        assert not c.isProgramRunning()  # the stop ended the control script, as on the robot
        assert c.reuploadScript()
        assert wait_for(c.isProgramRunning, 2.0)
        p = np.array(r.getActualTCPPose())
        assert c.moveL(list(p + np.array([0, 0, 0.01, 0, 0, 0])), 0.1, 0.5)
        assert r.getActualTCPPose()[2] == pytest.approx(p[2] + 0.01, abs=0.2e-3)
    finally:
        db.disconnect()
    ev = _events(d)
    assert ev.index("protective_stop") < ev.index("protective_stop_unlocked")


@pytest.mark.timeout(60)
def test_dropped_permit_safeguard_stops_and_does_not_resume(rig: Rig) -> None:
    sim, r, c, d = rig
    assert c.speedJ([0.0, 0.0, 0.0, 0.0, 0.0, 1.0], 2.0, 0.0)  # wrist 3 at 1 rad/s
    assert wait_for(lambda: _speed(r) > 0.99, 2.0)
    sim.feed_permit(False)
    t0 = time.monotonic()
    assert wait_for(lambda: r.getSafetyStatusBits() & SAFEGUARD, 0.5)
    # safeguard deceleration 8 rad/s^2: 1 rad/s -> 0 in 0.125 s (+ a few cycles of latency)
    assert wait_for(lambda: _speed(r) == 0.0, 0.5)
    assert time.monotonic() - t0 < 0.4
    assert c.speedJ([0.0, 0.0, 0.0, 0.0, 0.0, 1.0], 2.0, 0.0)  # True although it has no effect (as ur-rtde)
    time.sleep(0.2)
    assert _speed(r) == 0.0
    sim.feed_permit(True, 0.005)
    assert wait_for(lambda: not r.getSafetyStatusBits() & SAFEGUARD, 0.5)
    q = r.getActualQ()
    time.sleep(0.5)
    assert r.getActualQ() == pytest.approx(q, abs=2e-4)  # no motion by itself
    assert c.speedJ([0.0, 0.0, 0.0, 0.0, 0.0, 0.5], 2.0, 0.0)  # the host commands again
    assert wait_for(lambda: _speed(r) > 0.49, 1.0)
    c.speedStop(10.0)
    # ground truth: the decay after the stop event, from the recorded rows
    rows = list(csv.DictReader((d / "ur5_truth.csv").open()))
    stop_rows = [row for row in rows if int(row["safety_status_bits"]) & SAFEGUARD]
    assert stop_rows
    t_stop = float(stop_rows[0]["t"])
    after = [row for row in stop_rows if float(row["t"]) >= t_stop + 0.14]
    assert after and all(abs(float(row["qd5"])) < 1e-9 for row in after)
    assert "safeguard_stop" in _events(d)


@pytest.mark.timeout(60)
def test_stale_permit_is_a_safeguard_stop(rig: Rig) -> None:
    sim, r, _, _ = rig
    sim.feed_permit(None)  # the link goes silent
    assert wait_for(lambda: r.getSafetyStatusBits() & SAFEGUARD, 0.5)
    events = sim.call("events")
    assert any(e.kind == "safeguard_stop" and e.detail == "permit stale" for e in events)
    time.sleep(0.3)
    assert r.getSafetyStatusBits() & SAFEGUARD  # stays


@pytest.mark.timeout(60)
def test_emergency_stop(rig: Rig) -> None:
    sim, r, c, _ = rig
    assert c.speedL([0.05, 0, 0, 0, 0, 0], 1.0, 0.0)
    time.sleep(0.3)
    sim.call("trigger_emergency_stop")
    assert wait_for(lambda: r.getSafetyStatusBits() & EMERGENCY, 0.5)
    assert r.isEmergencyStopped()
    assert wait_for(lambda: r.getRobotMode() == 3, 1.0)  # powered off after the category-1 stop
    assert _speed(r) == 0.0
    assert not c.servoL(r.getActualTCPPose(), 0.5, 0.5, 0.008, 0.1, 300)
    time.sleep(0.3)
    assert r.isEmergencyStopped()  # no auto reset
    sim.call("release_emergency_stop")
    db = dashboard_client.DashboardClient(HOST)
    db.connect()
    try:
        db.powerOn()
        db.brakeRelease()
    finally:
        db.disconnect()
    assert wait_for(lambda: r.getRobotMode() == 7 and not r.isEmergencyStopped(), 1.0)
    assert c.reuploadScript()
    assert wait_for(c.isProgramRunning, 2.0)
    assert c.speedL([0.0, 0.01, 0, 0, 0, 0], 1.0, 0.0)
    assert wait_for(lambda: r.getActualTCPSpeed()[1] > 0.009, 1.0)
    c.speedStop(10.0)
