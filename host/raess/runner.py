"""``raess run-or`` (``make run``): bring up the simulated operating room and watch it.

Starts the world process (``raess sim all``: UR5, NDI tracker, firmware, sim-I/O) in the session
directory, connects the host's bus link to the firmware it announces in ``endpoints.json``, sends the
host heartbeat, and prints the safety state, the run permit and the robot's safety status once a second.
On a terminal it runs until Ctrl-C; otherwise for ``--duration`` seconds (default 5). The operator
console takes this place when it lands. Closing stops everything it started.
"""

from __future__ import annotations

import json
import signal
import subprocess
import sys
import time
from pathlib import Path

from raess.bus import Link, open_bus
from raess.config import load_config
from raess.session import Session


class WorldError(RuntimeError):
    pass


class WorldHandle:
    """``raess sim all`` as a child process, with its endpoints."""

    def __init__(self, run_dir: Path, extra: list[str] | None = None, timeout: float = 30.0) -> None:
        self.run_dir = run_dir
        cmd = [sys.executable, "-m", "raess", "sim", "all", "--run-dir", str(run_dir), *(extra or [])]
        self.log = open(run_dir.parent / "world.log", "w")  # noqa: SIM115
        self.proc = subprocess.Popen(cmd, stdout=self.log, stderr=subprocess.STDOUT)
        ep = run_dir / "endpoints.json"
        deadline = time.monotonic() + timeout
        while not ep.exists():
            if self.proc.poll() is not None or time.monotonic() > deadline:
                self.stop()
                raise WorldError(f"the world did not start; see {self.log.name}")
            time.sleep(0.05)
        self.endpoints = json.loads(ep.read_text())

    def stop(self) -> int | None:
        if self.proc.poll() is None:
            self.proc.send_signal(signal.SIGTERM)
            try:
                self.proc.wait(20)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait()
        self.log.close()
        return self.proc.returncode


def run_or(duration: float | None, session_root: str) -> int:
    from raess_sim.world.control import ControlClient

    cfg = load_config()
    session = Session.create(session_root)
    if duration is None and not sys.stdout.isatty():
        duration = 5.0
    world = WorldHandle(session.dir / "world")
    ctl = ControlClient(world.endpoints["control"])
    link = Link(open_bus(world.endpoints["firmware"]["bus"]), cfg, session=session)
    session.event("run_started", endpoints=world.endpoints)
    print(f"simulated OR up: {world.endpoints['run_dir']}/endpoints.json", flush=True)
    t0 = time.monotonic()
    next_hb = next_print = t0
    try:
        while duration is None or time.monotonic() - t0 < duration:
            now = time.monotonic()
            if now >= next_hb:
                link.send("HostHeartbeat", HostState="READY", HostUptimeMs=int((now - t0) * 1000))
                next_hb += 1.0 / 50
            while link.poll(0.0) is not None:
                pass
            if now >= next_print:
                st, status = link.latest("SafetyState"), ctl.call("status")
                safety = f"{st.signals['State']}/{st.signals['Reason']}" if st else "no data"
                print(
                    f"t={now - t0:6.1f}s firmware={safety} fresh={link.is_fresh('SafetyState')} "
                    f"permit={status['permit']} robot_safety_bits={status['safety_status_bits']:#x} "
                    f"force={status['force_n']} N",
                    flush=True,
                )
                next_print += 1.0
            time.sleep(0.002)
    except KeyboardInterrupt:
        pass
    finally:
        link.close()
        ctl.close()
        code = world.stop()
        session.event("run_stopped", world_exit=code)
        session.close()
    print(f"session recorded to {session.dir}")
    return 0
