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


class _StarvedClock:
    """A simulated clock for the controller thread on a busy machine: every sleep wakes ``late`` seconds
    late and every controller tick costs ``tick_cost`` seconds (the GIL, other real-time threads)."""

    def __init__(self, late: float, tick_cost: float) -> None:
        self.now, self.late, self.tick_cost = 0.0, late, tick_cost

    def clock(self) -> float:
        return self.now

    def sleep(self, s: float) -> None:
        self.now += s + self.late


@pytest.mark.timeout(30)
@pytest.mark.parametrize("late_periods, tick_cost_periods", [(0.0, 0.1), (3.0, 0.4), (12.0, 0.6), (40.0, 0.9)])
def test_the_controller_clock_keeps_real_time_when_its_thread_is_starved(
    late_periods: float, tick_cost_periods: float
) -> None:
    """Clients judge freshness by the controller's timestamp (ticks x dt): it must not drift behind the
    wall clock however late the thread runs (it ran at 0.9x real time under a 500 Hz host, and the host
    then held on "robot state stale" for the whole run)."""
    sim = UR5Sim(HOST, "5.11", seed=1)
    dt = sim.ctrl.dt
    fake = _StarvedClock(late_periods * dt, tick_cost_periods * dt)
    tick = sim.ctrl.tick

    def costly_tick() -> None:
        tick()
        fake.now += fake.tick_cost

    sim.ctrl.tick = costly_tick  # type: ignore[method-assign]
    sim._run(clock=fake.clock, sleep=fake.sleep, cycles=3000)
    # behind by at most what one pass costs (a late wake-up and its catch-up), never drifting further
    one_pass = (late_periods * (1.0 + tick_cost_periods) + 6.0) * dt  # + the 5-period catch-up threshold
    assert fake.now - one_pass <= sim.ctrl.t <= fake.now + dt
    assert sim.slips == 0


@pytest.mark.timeout(30)
def test_a_stall_longer_than_the_catch_up_limit_slips_the_clock_and_is_counted() -> None:
    sim = UR5Sim(HOST, "5.11", seed=1)
    fake = _StarvedClock(0.0, 0.0)
    stalled = [False]

    def sleep(s: float) -> None:
        fake.now += s
        if not stalled[0] and fake.now > 0.5:
            stalled[0] = True
            fake.now += 2.0  # the thread did not run for 2 s

    sim._run(clock=fake.clock, sleep=sleep, cycles=1000)
    assert sim.slips == 1
    assert sim.ctrl.t == pytest.approx(fake.now - 2.0, abs=6 * sim.ctrl.dt)  # the 2 s were not raced through
