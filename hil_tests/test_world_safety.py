"""End to end through the real processes: the world (UR5, tracker, sim-I/O), the native firmware, a host.

The host is killed with SIGKILL while the contact force rises above eps_H: the firmware's force guard and
its run permit must stop the robot on their own. Checked on the world's own record (world_events.jsonl,
robot/ur5_truth.csv), never on what a host believes.
"""

from __future__ import annotations

import csv
import json
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
from fault_report import Catalogue
from raess.bus import Link, Received, open_bus
from raess.config import load_config
from raess_sim.world.control import ControlClient

pytestmark = pytest.mark.timeout(120)
HERE = Path(__file__).resolve().parent


def start_world(run_dir: Path, host: str) -> tuple[subprocess.Popen, dict]:
    proc = subprocess.Popen(
        [sys.executable, "-m", "raess", "sim", "all", "--run-dir", str(run_dir), "--host", host, "--duration", "100"],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )
    deadline = time.monotonic() + 30
    while not (run_dir / "endpoints.json").exists():
        assert proc.poll() is None and time.monotonic() < deadline, "world did not start"
        time.sleep(0.05)
    return proc, json.loads((run_dir / "endpoints.json").read_text())


def events(path: Path) -> list[dict]:
    return [json.loads(x) for x in path.read_text().splitlines() if x.strip()]


def test_host_killed_while_force_rises_the_firmware_stops_the_robot(tmp_path: Path, catalogue: Catalogue) -> None:
    eps_high = load_config().profile(load_config().default_profile_index)["eps_high_n"]
    world, ep = start_world(tmp_path / "world", "127.0.0.12")
    host = subprocess.Popen([sys.executable, str(HERE / "host_driver.py"), str(tmp_path / "world" / "endpoints.json")],
                            stdout=subprocess.PIPE, text=True)  # fmt: skip
    ctl = ControlClient(ep["control"])
    try:
        assert host.stdout is not None
        line = host.stdout.readline()
        assert line.strip() == "moving", f"the host never got the robot moving: {line!r}"
        assert ctl.call("status")["permit"] is True
        time.sleep(0.3)
        # the force rises through eps_L to above eps_H; the host dies half-way
        for i, f in enumerate([0.5, 1.0, 1.5, 2.0, 2.5, 3.0, 3.5, 4.0, 4.5]):
            ctl.call("force", newtons=[0.0, 0.0, f * eps_high / 3.5])
            if i == 4:
                host.send_signal(signal.SIGKILL)
            time.sleep(0.01)
        time.sleep(1.0)
        status = ctl.call("status")
        assert status["permit"] is False
    finally:
        if host.poll() is None:
            host.kill()
        host.wait()
        ctl.close()
    # the firmware latched FORCE_HIGH (the first reason, before the host-lost watchdog would have fired)
    link = Link(open_bus(ep["firmware"]["bus"]), load_config())
    try:
        deadline = time.monotonic() + 3
        st = None
        while time.monotonic() < deadline:
            r = link.poll(0.05)
            if isinstance(r, Received) and r.name == "SafetyState":
                st = r
                break
        assert st is not None and st.signals["State"] == "STOP" and st.signals["Reason"] == "FORCE_HIGH"
        assert st.signals["RunPermit"] == 0 and st.signals["Latched"] == 1
    finally:
        link.close()
        world.send_signal(signal.SIGTERM)
        world.wait(30)
    run = tmp_path / "world"
    ev = events(run / "world_events.jsonl")
    crossing = next(e for e in ev if e["kind"] == "extra_force" and abs(e["newtons"][2]) >= eps_high)
    permit_off = [e for e in ev if e["kind"] == "permit" and e["value"] is False and e["t"] >= crossing["t"] - 0.05]
    assert permit_off, "the world never saw the permit drop"
    reaction = permit_off[0]["t"] - crossing["t"]
    catalogue.add("host killed mid-motion while the force rises", "firmware FORCE_HIGH stop on its own; permit low;"
                  " UR5 safeguard stop, at rest", reaction, 0.05, reaction < 0.05)  # fmt: skip
    assert reaction < 0.05, f"permit dropped {reaction * 1000:.1f} ms after the force crossed eps_H"
    # the robot's own record: a safeguard stop, and at rest afterwards
    robot_ev = events(run / "robot" / "ur5_events.jsonl")
    assert any(e["event"] == "safeguard_stop" for e in robot_ev[1:]), robot_ev
    with open(run / "robot" / "ur5_truth.csv") as f:
        rows = list(csv.DictReader(f))
    tail = rows[-50:]
    assert all(max(abs(float(r[f"qd{j}"])) for j in range(6)) < 1e-6 for r in tail)
    assert all(int(r["safety_status_bits"]) & (1 << 4) for r in tail)
