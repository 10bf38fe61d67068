"""The in-process API the world uses: stepping, permit, e-stop, pose getter and flushed ground truth."""

from __future__ import annotations

import csv
from pathlib import Path

import numpy as np
import pytest
from raess_sim.ur5 import UR5Kinematics, UR5Sim

HOST = "127.0.0.25"


@pytest.mark.timeout(30)
def test_stepped_sim_records_and_stops(tmp_path: Path) -> None:
    tcp = [0.0, 0.0, 0.2, 0.0, 0.0, 0.0]
    sim = UR5Sim(HOST, "5.11", record_dir=tmp_path, tcp_offset=tcp, seed=1).start(threaded=False)
    try:
        sim.step(0.1)
        assert sim.tcp_pose() == pytest.approx(UR5Kinematics(tcp).fk(sim.joint_positions()), abs=1e-12)
        rows = list(csv.DictReader((tmp_path / "ur5_truth.csv").open()))  # readable while running: flushed
        assert len(rows) == 50  # 0.1 s at 500 Hz
        assert float(rows[-1]["t"]) == pytest.approx(0.1)
        sim.set_safeguard_permit(False)
        sim.step()
        assert sim.safety_status_bits & (1 << 4)
        sim.set_safeguard_permit(True)
        sim.step()
        assert sim.safety_status_bits == 1
        sim.trigger_emergency_stop()
        sim.step(0.5)
        assert sim.safety_status_bits & (1 << 7)
        assert [e.kind for e in sim.events][:3] == ["safeguard_stop", "safeguard_released", "emergency_stop"]
        events = (tmp_path / "ur5_events.jsonl").read_text()
        assert "emergency_stop" in events and "powered_off_by_emergency_stop" in events
        assert np.all(np.isfinite(sim.joint_positions()))
    finally:
        sim.stop()


@pytest.mark.timeout(30)
def test_only_loopback() -> None:
    with pytest.raises(ValueError, match="loopback"):
        UR5Sim("0.0.0.0")
