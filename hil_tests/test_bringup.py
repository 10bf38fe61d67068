"""Bring-up on the whole simulated OR, as at the console (the host waits for the operator, it does not halt):
a force above eps_H during the rim trace stops the robot, the stop stays latched with its reason shown to
the operator, and nothing clears it -- not the host, not the force going away."""

from __future__ import annotations

import json
import subprocess
import sys
import time
from pathlib import Path

import pytest
from raess.codec import Codec
from raess.control.operator_socket import OperatorClient
from raess.runner import WorldHandle, stop_process

pytestmark = pytest.mark.timeout(300)
ROBOT_HOST = "127.0.0.85"
OVER_EPS_H_N = 6.0  # the default profile's eps_H is 3.56 N


def world_events(run_dir: Path) -> list[dict]:
    path = run_dir / "world_events.jsonl"
    return [json.loads(x) for x in path.read_text().splitlines() if x.strip()] if path.exists() else []


def status(sock: str) -> dict:
    client = OperatorClient(sock, timeout=5.0)
    try:
        client.call("subscribe")
        return client.next_status()
    finally:
        client.close()


def test_a_force_above_eps_h_during_the_rim_trace_stops_and_stays_stopped(tmp_path: Path) -> None:
    from raess_sim.world.control import ControlClient

    session = tmp_path / "session"
    session.mkdir()
    world = WorldHandle(session / "world", extra=["--host", ROBOT_HOST])
    ctl = ControlClient(world.endpoints["control"])
    log = open(session / "host.log", "w")  # noqa: SIM115
    host = subprocess.Popen([sys.executable, "-m", "raess.host_process", str(session / "world" / "endpoints.json"),
                             str(session), "--hand", "none"], stdout=log, stderr=subprocess.STDOUT)  # fmt: skip
    try:
        deadline = time.monotonic() + 150
        while not any(e.get("name") == "trace-rim" for e in world_events(session / "world")):
            assert host.poll() is None and time.monotonic() < deadline, (session / "host.log").read_text()[-3000:]
            time.sleep(0.1)
        ctl.call("force", newtons=[0.0, 0.0, OVER_EPS_H_N])
        while "ready:" not in (session / "host.log").read_text():
            assert host.poll() is None and time.monotonic() < deadline, (session / "host.log").read_text()[-3000:]
            time.sleep(0.2)
        sock = json.loads((session / "host_endpoints.json").read_text())["operator_socket"]
        st = status(sock)
        assert st["mode"] == "STOPPED" and "FORCE_HIGH" in st["reason"], st["reason"]
        assert st["firmware"]["latched"] and st["status_name"] == "FIRMWARE_STOP"
        ctl.call("force", newtons=None)  # the force goes away: the stop stays until the operator clears it
        time.sleep(3.0)
        st = status(sock)
        assert st["mode"] == "STOPPED" and st["firmware"]["latched"] and "FORCE_HIGH" in st["reason"]
        assert not ctl.call("status")["permit"]
    finally:
        stop_process(host)
        log.close()
        ctl.close()
        world.stop()
    # the host asked for one clear only: the firmware's power-on stop, before the force
    clear_id = f" {Codec().message('StopClearReq').frame_id:03X}#"
    sent = [x for x in (session / "bus.log").read_text().splitlines() if clear_id in x and x.rstrip().endswith("T")]
    codec = Codec()
    frame_id = codec.message("StopClearReq").frame_id
    reasons = {str(codec.decode(frame_id, bytes.fromhex(x.split("#")[1].split()[0]))[1]["ClearReason"]) for x in sent}
    assert reasons == {"POWER_ON"}
    events = [json.loads(x) for x in (session / "events.jsonl").read_text().splitlines()]
    assert any(e["kind"] == "bringup_done" for e in events)
