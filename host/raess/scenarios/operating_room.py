"""The simulated operating room, for the end-to-end suites and benchmarks that judge the world's own record.

One OR: the world (UR5 over RTDE, NDI tracker, pedals, tissue, IMU), the native firmware, and the host in its
own process (``raess.host_process --no-hyperboloid``: the real host -- clears the power-on stop, registers,
fits the nostril, then runs the control loop with its operator socket -- set up as for paper 1's Fig. 10
tracking experiment, without the hyperboloid, so that the mode and safety logic is what limits the robot).
A test plays the surgeon through the world's control socket (pedals, hand motion, tissue force, marker
occlusion, faults) and the operator through the host's operator socket (stop, clear).
"""

from __future__ import annotations

import contextlib
import json
import subprocess
import sys
import time
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

from raess_sim.world.control import ControlClient

from raess.config import Config, load_config
from raess.console.link import send_command
from raess.control.operator_socket import OperatorClient
from raess.runner import WorldHandle, stop_process
from raess.scenarios.runner import HAND_AT_START_S
from raess.scenarios.world_record import Allowances, WorldRecord

HOST_READY_S = 150.0  # registration + nostril fit on a loaded 2-core machine
MOVING_MM_S = 2.0  # "following": the TCP reached at least this speed in the window


@dataclass
class OperatingRoom:
    run_dir: Path
    ctl: ControlClient
    operator: str
    cfg: Config
    allow: Allowances
    host: subprocess.Popen | None = None

    @property
    def world_control(self) -> str:
        """The world's control socket path (what the console's simulation keys talk to)."""
        return str(json.loads((self.run_dir / "endpoints.json").read_text())["control"])

    @property
    def session(self) -> Path:
        """The host's session directory (bus.log, commands.jsonl, events.jsonl); the world's is inside it."""
        return self.run_dir.parent

    def world_t(self) -> float:
        return float(self.ctl.call("status")["t"])

    def record(self) -> WorldRecord:
        return WorldRecord(self.run_dir, self.cfg["endoscope"]["length_mm"])

    def firmware_reason(self) -> str:
        client = OperatorClient(self.operator, timeout=5.0)
        try:
            client.call("subscribe")
            return str(client.next_status()["firmware"]["reason"])
        finally:
            client.close()

    def clear_stops(self, timeout: float = 15.0) -> None:
        """The operator clears any latched stop (force removed first); waits for the permit and a normal robot."""
        self.ctl.call("force", newtons=None)
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            st = self.ctl.call("status")
            if st["permit"] and st["safety_status_bits"] == 1:
                return
            if not st["permit"]:
                send_command(self.operator, "clear_stop", reason=self.firmware_reason())
            time.sleep(0.3)
        raise AssertionError(f"the stop could not be cleared: {self.ctl.call('status')}")

    def start_following(self) -> None:
        """A clean start: no stop, no force, pedal up; then the wander hand from its start, pedal held.

        The simulated hand jumps to its start when the scenario begins (a teleport, not a motion): the host's
        estimate takes a jump beyond eps_DH only after a few frames (raess.instrument_estimate), and the dead
        zone then holds until following is re-engaged -- so the pedal goes down once the hand is there, as the
        scenario runner does."""
        self.clear_stops()
        self.ctl.call("pedal", which="left", pressed=False)
        time.sleep(0.3)
        self.ctl.call("scenario", name="wander")
        time.sleep(HAND_AT_START_S)
        self.ctl.call("pedal", which="left", pressed=True)

    def last(self, rec: WorldRecord, kind: str, **match: object) -> float:
        ev = [e for e in rec.world_events if e.get("kind") == kind and all(e.get(k) == v for k, v in match.items())]
        assert ev, f"no world event {kind} {match}"
        return float(ev[-1]["t"])


def _bring_up(session: Path, robot_host: str) -> tuple[WorldHandle, subprocess.Popen, str | None]:
    """World, then host; returns them and the operator socket, or None for it when the host did not come up."""
    session.mkdir(parents=True)
    world = WorldHandle(session / "world", extra=["--host", robot_host])
    with open(session / "host.log", "w") as log:
        host = subprocess.Popen(
            [sys.executable, "-m", "raess.host_process", str(session / "world" / "endpoints.json"), str(session),
             "--no-hyperboloid", "--hand", "none", "--halt-on-stop"],
            stdout=log, stderr=subprocess.STDOUT,
        )  # fmt: skip
    deadline = time.monotonic() + HOST_READY_S
    while "ready:" not in (session / "host.log").read_text():
        if host.poll() is not None or time.monotonic() > deadline:
            return world, host, None
        time.sleep(0.2)
    return world, host, json.loads((session / "host_endpoints.json").read_text())["operator_socket"]


def _stop(world: WorldHandle, host: subprocess.Popen) -> None:
    stop_process(host)
    world.stop()


@contextlib.contextmanager
def operating_room(root: Path, robot_host: str) -> Iterator[OperatingRoom]:
    """The OR (world, native firmware, ``raess.host_process --no-hyperboloid``) in ``root``, brought up once
    more on a fresh world if the host's preparation failed (on a shared, loaded machine a stalled process is a
    correct HOST_LOST / safeguard stop during registration; not under test)."""
    cfg = load_config()
    for attempt in (1, 2):
        session = root / f"session-{attempt}"
        world, host, operator = _bring_up(session, robot_host)
        if operator is not None:
            break
        _stop(world, host)
        if attempt == 2:
            raise RuntimeError(f"the host did not come up:\n{(session / 'host.log').read_text()[-3000:]}")
    assert operator is not None
    ctl = ControlClient(world.endpoints["control"])
    try:
        yield OperatingRoom(session / "world", ctl, operator, cfg, Allowances.from_config(cfg), host)
    finally:
        ctl.close()
        _stop(world, host)
