"""``raess sim all`` as a real process: the real clients reach every endpoint it announces, the world's
control socket works, and stopping the world stops everything it started.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import rtde_receive
from raess.bus import Link, Received, open_bus
from raess.config import load_config
from raess_sim.world.control import ControlClient

pytestmark = pytest.mark.timeout(120)
HOST = "127.0.0.9"
NDI_CLIENT = Path(__file__).resolve().parents[1] / "ndi" / "ndi_client.py"


@pytest.fixture(scope="module")
def world(tmp_path_factory: pytest.TempPathFactory):
    run_dir = tmp_path_factory.mktemp("world")
    proc = subprocess.Popen(
        [sys.executable, "-m", "raess", "sim", "all", "--run-dir", str(run_dir), "--host", HOST, "--duration", "90"],
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
    )
    ep_path = run_dir / "endpoints.json"
    deadline = time.monotonic() + 30
    while not ep_path.exists():
        if proc.poll() is not None or time.monotonic() > deadline:
            out = proc.stdout.read() if proc.stdout else ""
            proc.kill()
            pytest.fail(f"world did not come up (exit {proc.poll()}): {out}")
        time.sleep(0.1)
    endpoints = json.loads(ep_path.read_text())
    yield proc, endpoints, run_dir
    if proc.poll() is None:
        proc.send_signal(signal.SIGTERM)
        proc.wait(20)


def test_robot_speaks_rtde_and_is_safeguard_stopped_without_permit(world) -> None:
    _, ep, _ = world
    r = rtde_receive.RTDEReceiveInterface(ep["robot"]["host"])
    try:
        pose = np.array(r.getActualTCPPose())
        bits = int(r.getSafetyStatusBits())
    finally:
        r.disconnect()
    assert np.all(np.isfinite(pose)) and np.linalg.norm(pose[:3]) > 0.2
    # the firmware starts in STOP with its permit low: the world holds the UR5 in a safeguard stop
    assert bits & (1 << 4), bin(bits)


def test_firmware_is_reachable_on_its_announced_bus(world) -> None:
    _, ep, _ = world
    link = Link(open_bus(ep["firmware"]["bus"]), load_config())
    try:
        deadline = time.monotonic() + 5
        got = set()
        while time.monotonic() < deadline and not {"FwStatus", "SafetyState"} <= got:
            r = link.poll(0.05)
            if isinstance(r, Received):
                got.add(r.name)
        assert {"FwStatus", "SafetyState"} <= got
        assert link.latest("SafetyState").signals["RunPermit"] == 0
    finally:
        link.close()


def _track(ep: dict, roms: list[str], tmp: Path, frames: int = 8) -> dict:
    cfg = {"tracker type": "polaris", "serial port": ep["tracker"]["pty"], "romfiles": roms}
    out = tmp / f"ndi-{time.monotonic_ns()}.json"
    subprocess.run([sys.executable, str(NDI_CLIENT), json.dumps(cfg), str(out), f"--frames={frames}"], timeout=60)
    return json.loads(out.read_text())


def test_tracker_sees_the_world_and_occlusion_hides_a_tool(world, tmp_path: Path) -> None:
    _, ep, _ = world
    roms = []
    for i in range(2):  # instrument, endoscope (three visible tools trip a known ndicapi BX decoding bug)
        p = tmp_path / f"tool{i}.rom"
        p.write_bytes(bytes(range(i, i + 200)))
        roms.append(str(p))
    res = _track(ep, roms, tmp_path)
    assert res["ok"], res
    last = np.array(res["frames"][-1]["tracking"])
    assert np.all(np.isfinite(last[0])) and np.all(np.isfinite(last[1]))
    # the instrument and the endoscope marker are a few cm apart, ~1.1 m from the camera
    assert 500 < np.linalg.norm(last[0][:3, 3]) < 1336
    ctl = ControlClient(ep["control"])
    try:
        ctl.call("occlude", tool="instrument", seconds=5.0)
        res = _track(ep, roms, tmp_path, frames=4)
    finally:
        ctl.close()
    assert res["ok"], res
    hidden = np.array(res["frames"][-1]["tracking"])
    assert np.isnan(hidden[0][:3]).all() and np.all(np.isfinite(hidden[1]))


def test_control_socket_commands_and_errors(world) -> None:
    _, ep, _ = world
    ctl = ControlClient(ep["control"])
    try:
        ctl.call("pedal", which="left", pressed=True)
        time.sleep(0.05)
        assert ctl.call("status")["left"] is True
        with pytest.raises(RuntimeError, match="pedal 'middle'"):
            ctl.call("pedal", which="middle", pressed=True)
        with pytest.raises(RuntimeError, match="unknown command"):
            ctl.call("teleport")
        assert ctl.call("status")["firmware_alive"] is True
    finally:
        ctl.close()


def test_ground_truth_is_recorded_as_it_happens(world) -> None:
    _, ep, run_dir = world
    lines = Path(ep["ground_truth"]).read_text().splitlines()
    assert lines[0].startswith("t,instr_x") and len(lines) > 100
    assert (run_dir / "robot").is_dir()


def test_a_stalled_world_keeps_every_controller_cycle_in_the_record_and_one_clock(world) -> None:
    """The controller's cycles ride on the world's loop: a stall of the world process (here SIGSTOP for
    0.3 s) pauses both clocks together. Before, the controller's own thread caught the stall up without
    recording it (a hole in ur5_truth.csv) while the world's clock slipped (the two clocks 0.3 s apart)."""
    proc, ep, run_dir = world
    truth = run_dir / "robot" / "ur5_truth.csv"
    dt = 1.0 / 125  # CB3 (config robot.controller 3.x)
    time.sleep(0.5)
    os.kill(proc.pid, signal.SIGSTOP)
    try:
        time.sleep(0.3)
    finally:
        os.kill(proc.pid, signal.SIGCONT)
    time.sleep(0.5)
    t = np.array([float(line.split(",", 1)[0]) for line in truth.read_text().splitlines()[1:-1]])
    assert len(t) > 100
    steps = np.diff(t)
    assert np.allclose(steps, dt, atol=1e-5), f"holes in the robot's record: steps up to {steps.max() * 1000:.0f} ms"
    rows = Path(ep["ground_truth"]).read_text().splitlines()
    head = rows[0].split(",")
    it, ir = head.index("t"), head.index("robot_t")
    pairs = np.array([[float(v) for v in (r.split(",")[it], r.split(",")[ir])] for r in rows[1:-1]])
    lag = pairs[:, 0] - pairs[:, 1]
    assert lag.min() >= -1e-6 and lag.max() < dt + 1e-6, (
        f"the world's clock minus the robot's: {lag.min():.3f} to {lag.max():.3f} s"
    )
    events = [json.loads(x) for x in (run_dir / "world_events.jsonl").read_text().splitlines() if x.strip()]
    slips = [e for e in events if e["kind"] == "world_slip"]
    assert slips and max(e["behind_ms"] for e in slips) >= 200.0, "the world's slip was not recorded"


def test_stopping_the_world_stops_everything_it_started(world) -> None:
    proc, ep, _ = world
    proc.send_signal(signal.SIGTERM)
    assert proc.wait(20) == 0
    with pytest.raises(ProcessLookupError):
        os.kill(ep["firmware"]["pid"], 0)
    assert not Path(ep["control"]).exists() and not Path(ep["sim_io"]).exists()
