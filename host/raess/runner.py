"""``raess run-or`` (``make run``): the simulated operating room with the operator console.

On a terminal: the world process (``raess sim all``: UR5, NDI tracker, firmware, sim-I/O), the host
process (``raess.host_process``: registration, nostril fit, control loop, operator socket) and the
console in the foreground; quitting the console stops everything it started. Without a terminal (or with
``--duration``) it runs the default scenario headless and writes its report instead.
"""

from __future__ import annotations

import json
import signal
import subprocess
import sys
import time
from pathlib import Path

from raess.realtime import keep_off_loop_cpu, unprivileged_children
from raess.session import Session


class WorldError(RuntimeError):
    pass


def stop_process(proc: subprocess.Popen, timeout_s: float = 20.0) -> None:
    """SIGTERM (the host closes its devices and session), then SIGKILL if it has not ended in ``timeout_s``."""
    if proc.poll() is None:
        proc.send_signal(signal.SIGTERM)
        try:
            proc.wait(timeout_s)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()


class WorldHandle:
    """``raess sim all`` as a child process, with its endpoints."""

    def __init__(self, run_dir: Path, extra: list[str] | None = None, timeout: float = 30.0) -> None:
        self.run_dir = run_dir
        cmd = [sys.executable, "-m", "raess", "sim", "all", "--run-dir", str(run_dir), *(extra or [])]
        self.log = open(run_dir.parent / "world.log", "w")  # noqa: SIM115
        with unprivileged_children():  # the world sets its own loop real-time; its start-up is batch work
            self.proc = subprocess.Popen(cmd, stdout=self.log, stderr=subprocess.STDOUT)
        ep = run_dir / "endpoints.json"
        deadline = time.monotonic() + timeout
        while not ep.exists():
            if self.proc.poll() is not None or time.monotonic() > deadline:
                self.stop()
                tail = "".join(Path(self.log.name).read_text().splitlines(keepends=True)[-15:])
                raise WorldError(f"the world did not start (see {self.log.name}):\n{tail}")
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
    """The main job: on a terminal, the simulated OR with the operator console; otherwise the default
    scenario headless, with its report."""
    if not sys.stdout.isatty() or duration is not None:
        from raess.scenarios.runner import run_scenario

        out = run_scenario(
            DEFAULT_SCENARIO, None, quick=duration is not None and duration < 30, session_root=session_root
        )
        print(f"no terminal: ran the {DEFAULT_SCENARIO!r} scenario headless; report in {out}")
        return 0
    from raess.console.app import ConsoleApp

    session = Session.create(session_root)
    world = WorldHandle(session.dir / "world")
    host_log = open(session.dir / "host.log", "w")  # noqa: SIM115
    host = subprocess.Popen(
        [sys.executable, "-m", "raess.host_process", str(session.dir / "world" / "endpoints.json"), str(session.dir)],
        stdout=host_log, stderr=subprocess.STDOUT,
    )  # fmt: skip
    keep_off_loop_cpu()  # the console shares the world's CPUs, not the host loop's
    host_ep = session.dir / "host_endpoints.json"
    print("starting the simulated OR: world up; the host is registering the tracker and fitting the nostril ...")
    try:
        deadline = time.monotonic() + 120
        while not host_ep.exists():
            if host.poll() is not None or time.monotonic() > deadline:
                raise WorldError(f"the host did not come up; see {host_log.name}")
            time.sleep(0.2)
        sock = json.loads(host_ep.read_text())["operator_socket"]
        ConsoleApp(sock, world_control=world.endpoints["control"]).run()
    finally:
        stop_process(host)
        host_log.close()
        world.stop()
        session.close()
    print(f"session recorded to {session.dir}")
    return 0


DEFAULT_SCENARIO = "tracking"
