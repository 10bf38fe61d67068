"""Links lost mid-motion (the fault catalogue): the tracker's cable pulled, the robot's RTDE connection cut.

Each runs on its own simulated OR (world, native firmware, host) while following the wander hand. The safe
reaction is judged on the world's own record: the TCP at rest within the allowance, the host's mode and
reason recorded, no stop of the firmware (nothing else is wrong). The tracker client reconnects by itself
once the cable is back (raess.devices.tracker) and, the dead-man pedal still held, following resumes; so do
the robot's RTDE clients (raess.devices.robot: a new state interface, a fresh command process). A robot
command client that dies is a stop, not a hold: the host can no longer hold the robot itself, so it asks
the firmware to stop.
"""

from __future__ import annotations

import json
import os
import signal
import time
from collections.abc import Iterator
from pathlib import Path

import pytest
from fault_report import Catalogue
from raess.scenarios.operating_room import MOVING_MM_S, OperatingRoom, operating_room
from raess.scenarios.world_record import AT_REST_MM_S, rest_after

HOSTS = {"tracker": "127.0.0.61", "rtde": "127.0.0.62", "commands": "127.0.0.64"}


@pytest.fixture
def orr(request: pytest.FixtureRequest, tmp_path: Path) -> Iterator[OperatingRoom]:
    with operating_room(tmp_path, HOSTS[request.param]) as room:
        yield room


def modes(orr: OperatingRoom, after: float) -> list[dict]:
    recs = [json.loads(x) for x in (orr.session / "commands.jsonl").read_text().splitlines() if '"event"' in x]
    kinds = ("mode", "tracker_error", "tracker_reconnected", "robot_state_reconnected", "robot_commands_restart")
    return [r for r in recs if r["t"] >= after and r["event"] in kinds]


def resumed_after(orr: OperatingRoom, t0: float, timeout: float = 15.0) -> float | None:
    """World time at which the TCP was following again (moving), or None within ``timeout``."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        time.sleep(0.5)
        now = orr.world_t()
        if orr.record().max_speed(now - 0.5, now) > MOVING_MM_S:
            return now
    return None


def following(orr: OperatingRoom) -> tuple[float, float]:
    """Follow for 3 s; returns (world t, host monotonic t) at which the fault may come."""
    orr.start_following()
    time.sleep(3.0)
    now = orr.world_t()
    moving = orr.record().max_speed(now - 1.0, now)
    assert moving > MOVING_MM_S, f"the robot was not following before the fault ({moving:.2f} mm/s)"
    # the fault's time is read after the check: reading the record takes long on a loaded machine (a CI run
    # measured the reaction from before it and saw the robot still following, 0.4 s before the fault)
    return orr.world_t(), time.monotonic()


def following_then(orr: OperatingRoom, call: str, **kw: object) -> tuple[float, float]:
    """Follow for 3 s, then the fault (a world control call); returns (world t, host monotonic t) of the fault."""
    t0, mono = following(orr)
    orr.ctl.call(call, **kw)
    return t0, mono


@pytest.mark.timeout(150, func_only=True)
@pytest.mark.parametrize("orr", ["tracker"], indirect=True)
def test_tracker_cable_pulled_holds_at_rest(orr: OperatingRoom, catalogue: Catalogue) -> None:
    t0, mono = following_then(orr, "tracker_disconnect", seconds=2.0)
    time.sleep(2.5)
    rec = orr.record()
    resumed_at = resumed_after(orr, t0)
    a = orr.allow.tracker_s
    rest = rest_after(rec, t0, t0 + 2.0)
    v = rec.max_speed(t0 + a, t0 + 2.0)
    held = [m for m in modes(orr, mono) if m.get("mode") == "HOLD" and "instrument" in m.get("reason", "")]
    events = [m["event"] for m in modes(orr, mono)]
    status = orr.ctl.call("status")
    back = "never" if resumed_at is None else f"{resumed_at - t0:.1f} s after the cable was pulled"
    catalogue.add("tracker disconnected (cable, 2 s)", "hold: TCP at rest; no stop; resumes when reconnected", rest,
                  a, v < AT_REST_MM_S and bool(held) and resumed_at is not None, f"following again {back}")  # fmt: skip
    assert v < AT_REST_MM_S, f"TCP at {v:.2f} mm/s with the tracker disconnected (from {a * 1000:.0f} ms)"
    assert held, "the host recorded no HOLD for the lost tracker"
    assert status["permit"] and status["safety_status_bits"] == 1, f"a stop where a hold was due: {status}"
    assert "tracker_error" in events and "tracker_reconnected" in events, f"tracker loss not recorded: {events}"
    assert resumed_at is not None, "following did not resume once the tracker was back (pedal held)"


@pytest.mark.timeout(120, func_only=True)
@pytest.mark.parametrize("orr", ["rtde"], indirect=True)
def test_rtde_connection_lost_stops_through_the_firmware_and_reconnects(
    orr: OperatingRoom, catalogue: Catalogue
) -> None:
    """The robot's cable out for 2 s: the host can no longer hold the robot itself, so it stops it through the
    firmware (latched), TCP at rest. Once the cable is back the host rebuilds its state interface and command
    process; the stop stays until the operator clears it, and then it follows again."""
    t0, mono = following_then(orr, "rtde_drop", seconds=2.0)
    time.sleep(4.0)
    rec = orr.record()
    a = orr.allow.rtde_s
    rest = rest_after(rec, t0, t0 + 2.0)
    v = rec.max_speed(t0 + a, t0 + 4.0)
    stopped = [m for m in modes(orr, mono) if m.get("mode") == "STOPPED" and "RTDE connection" in m.get("reason", "")]
    events = [m["event"] for m in modes(orr, mono)]
    drops = rec.events("rtde_drop")
    cut = drops[-1]["clients"] if drops else 0
    latched = orr.ctl.call("status")  # after the reconnection: still stopped (no self-clear)
    orr.start_following()  # the operator clears the stop, the surgeon re-engages the pedal
    resumed_at = resumed_after(orr, orr.world_t())
    back = "never" if resumed_at is None else f"{resumed_at - t0:.1f} s after the cut, once cleared"
    ok = v < AT_REST_MM_S and bool(stopped) and not latched["permit"] and resumed_at is not None
    catalogue.add("RTDE connection lost (cable, 2 s)", "stop through the firmware: TCP at rest; reconnects", rest, a,
                  ok, f"{cut} connections cut; following again {back}")  # fmt: skip
    assert cut >= 2, f"the world cut fewer RTDE connections than the host holds (receive, control): {drops}"
    assert v < AT_REST_MM_S, f"TCP at {v:.2f} mm/s with RTDE lost (from {a * 1000:.0f} ms)"
    assert stopped, f"the host did not stop on the lost robot link: {modes(orr, mono)}"
    assert not latched["permit"], f"the stop cleared itself after the reconnection: {latched}"
    assert "robot_state_reconnected" in events and "robot_commands_restart" in events, events
    assert resumed_at is not None, f"not following after the operator's clear: {modes(orr, mono)}"


@pytest.mark.timeout(120, func_only=True)
@pytest.mark.parametrize("orr", ["commands"], indirect=True)
def test_robot_command_process_killed_stops_through_the_firmware(orr: OperatingRoom, catalogue: Catalogue) -> None:
    """ur-rtde's control interface runs in a process of its own (raess.devices.robot_commands); killed while
    following, the host records the loss, goes STOPPED and has the firmware latch a stop (the run permit
    drops); the robot is at rest and nothing clears the stop by itself. The host starts a fresh command
    client; after the operator's clear it follows again."""
    events = [json.loads(x) for x in (orr.session / "events.jsonl").read_text().splitlines()]
    pid = int(next(e["pid"] for e in events if e["kind"] == "robot_commands"))
    t0, mono = following(orr)
    os.kill(pid, signal.SIGKILL)
    time.sleep(2.5)
    rec = orr.record()
    a = orr.allow.rtde_s  # the servo settles on its last target, as when the RTDE connection is lost
    rest = rest_after(rec, t0, t0 + 2.0)
    v = rec.max_speed(t0 + a, t0 + 2.0)
    recs = [json.loads(x) for x in (orr.session / "commands.jsonl").read_text().splitlines() if '"event"' in x]
    recs = [r for r in recs if r["t"] >= mono]
    lost = [r for r in recs if r["event"] == "robot_commands_lost"]
    stopped = [r for r in recs if r["event"] == "mode" and r["reason"].startswith("robot commands lost")]
    permit = orr.ctl.call("status")["permit"]
    time.sleep(2.0)
    still = orr.ctl.call("status")["permit"]
    catalogue.add("robot command client killed", "stop: host STOPPED, firmware stop latched, TCP at rest", rest, a,
                  v < AT_REST_MM_S and bool(lost) and bool(stopped) and not permit and not still,
                  lost[0]["error"] if lost else "not recorded")  # fmt: skip
    assert lost and "robot command process ended" in lost[0]["error"], f"the loss was not recorded: {recs[:5]}"
    assert stopped, "the host did not go STOPPED"
    assert not permit, "the firmware did not stop (no StopRequest from the host)"
    assert not still, "the stop cleared by itself"
    assert v < AT_REST_MM_S, f"TCP at {v:.2f} mm/s with the command client gone (from {a * 1000:.0f} ms)"
    restarts = [r for r in recs if r["event"] == "robot_commands_restart"]
    assert restarts and restarts[0]["pid"] != pid, f"no fresh command client: {recs[:8]}"
    orr.start_following()  # the operator clears the stop, the surgeon re-engages the pedal
    assert resumed_after(orr, orr.world_t()) is not None, "not following after the operator's clear"
