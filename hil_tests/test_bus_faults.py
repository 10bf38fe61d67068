"""The bus-level subset of the fault catalogue, over the SLCAN pty and over SocketCAN vcan (in the
VM where the kernel lacks it): garbage, bit-flipped and duplicated frames, the host killed and the firmware
killed. The real native firmware runs free (its own clock) with the world's end of sim-I/O in this process,
so the safe reaction is judged where it acts: the firmware's run-permit output (sim-io.md), as the world
sees it. Forged and replayed commands over both links: ``test_auth_native``.

Timing bounds are the configured timeouts plus what the reader adds; inside the TCG VM this Python runs
~40x slower than natively, so there the measured reaction is reported against a wider reading allowance.
"""

from __future__ import annotations

import contextlib
import os
import random
import signal
import subprocess
import sys
import threading
import time
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path

import can
import pytest
from fault_report import Catalogue
from hilkit import wait_for
from raess.bus import Link, open_bus
from raess.config import load_config
from raess.firmware import FirmwareProcess
from raess_sim.simio import Inputs, SimIoError, SimIoServer

pytestmark = pytest.mark.timeout(180)  # the vcan VM (TCG) runs Python ~40x slower
CFG = load_config()
HERE = Path(__file__).resolve().parent
HOST_TIMEOUT_S = CFG["firmware"]["host_timeout_ms"] / 1000.0
PERMIT_TIMEOUT_S = CFG["sim_io"]["permit_timeout_ms"] / 1000.0
IN_VM = os.environ.get("RAESS_IN_VM") == "1"
READ_ALLOWANCE_S = 0.5 if IN_VM else 0.05  # the world thread's own reading delay (one Python thread here)
IDS = "ids=0x10,0x90,0x100,0x108"  # SafetyState, CmdAck, FwStatus, AuthStatus (kernel filter: the VM is slow)


@dataclass
class SimIoWorld:
    """The world's end of sim-I/O in a thread: inputs every 2 ms, outputs read and their permit timed."""

    server: SimIoServer
    permit_changes: list[tuple[float, bool]] = field(default_factory=list)  # (monotonic, permit)
    link_errors: list[str] = field(default_factory=list)  # the firmware went away: expected where it is killed
    crash: BaseException | None = None  # anything else ended the thread: a broken rig, said by permit()
    _stop: threading.Event = field(default_factory=threading.Event)

    def start(self) -> SimIoWorld:
        threading.Thread(target=self._run, daemon=True, name="simio-world").start()
        return self

    def _run(self) -> None:
        try:
            self._serve()
        except BaseException as exc:  # kept for the test thread: permit() raises it
            self.crash = exc

    def _serve(self) -> None:
        last: bool | None = None
        tick = 0
        while not self._stop.is_set():
            tick += 2
            try:
                self.server.send_inputs(Inputs(tick_ms=tick))
                self.server.poll()
            except (SimIoError, OSError) as exc:  # the firmware died: its permit goes stale, which is measured
                if not self.link_errors or self.link_errors[-1] != str(exc):
                    self.link_errors.append(str(exc))
            permit = self.server.permit()
            if permit != last:
                self.permit_changes.append((time.monotonic(), permit))
                last = permit
            time.sleep(0.002)

    def permit(self) -> bool:
        if self.crash is not None:
            raise AssertionError(f"the sim-I/O world thread failed: {self.crash!r}") from self.crash
        return bool(self.permit_changes) and self.permit_changes[-1][1]

    def dropped_after(self, t: float) -> float:
        """Seconds from ``t`` until the permit was first seen low (inf if it never was)."""
        self.permit()  # a failed world thread is the rig's error, not a measurement
        return next((tc - t for tc, p in self.permit_changes if tc >= t and not p), float("inf"))

    def stop(self) -> None:
        self._stop.set()


@pytest.fixture
def rig(transport: str, tmp_path: Path) -> Iterator[tuple[FirmwareProcess, SimIoWorld, str]]:
    server = SimIoServer(str(tmp_path / "simio.sock"))
    fw: FirmwareProcess | None = None
    world: SimIoWorld | None = None
    try:
        if transport == "pty":
            fw = FirmwareProcess(tmp_path, sim_io=server.path)
            spec = fw.spec(CFG["bus"]["serial_baud"], CFG["bus"]["can_bitrate"])
        else:
            fw = FirmwareProcess(tmp_path, sim_io=server.path, pty=False, can="vcan0")
            spec = f"socketcan:vcan0?{IDS}"
        server.accept(10.0)
        world = SimIoWorld(server).start()
        yield fw, world, spec
    finally:
        if world is not None:
            world.stop()
        if fw is not None:
            fw.stop()
        server.close()


def cleared(spec: str) -> Link:
    """The test as the host: heartbeat, clear the power-on stop; returns the Link with the permit up."""
    link = Link(open_bus(spec), CFG)
    wait_for(link, lambda r: r.name == "SafetyState", 10.0)
    data, _ = link.send_command("StopClearReq", ClearReason="POWER_ON")
    ack = wait_for(link, lambda r: r.name == "CmdAck" and r.signals["AckedId"] == data.arbitration_id, 10.0)
    assert ack.signals["Result"] == "OK", ack.signals
    wait_for(link, lambda r: r.name == "SafetyState" and r.signals["RunPermit"] == 1, 5.0)
    return link


def settled(link: Link, world: SimIoWorld, timeout: float = 5.0) -> None:
    """Heartbeating, until the world sees the permit up and the host a fresh SafetyState with the permit
    (in the TCG VM this thread can read the outputs > permit_timeout_ms late: a momentary stale permit)."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        st = wait_for(link, lambda r: r.name == "SafetyState", 2.0).signals
        if world.permit() and st["RunPermit"] == 1 and link.is_fresh("SafetyState", time.monotonic()):
            return
    raise AssertionError(f"permit not up within {timeout} s (world {world.permit()}, firmware {st})")


def rejected(link: Link) -> int:
    return int(wait_for(link, lambda r: r.name == "FwStatus", 3.0).signals["RejectedFrames"])


def test_garbage_bit_flipped_and_duplicated_frames_are_rejected_and_change_nothing(
    rig: tuple[FirmwareProcess, SimIoWorld, str], catalogue: Catalogue, transport: str
) -> None:
    """Random frames on the catalogue's IDs, bit-flipped and byte-for-byte duplicated copies of a valid
    command: none is acted on (no OK ack, the permit stays up), the firmware counts them, and the genuine
    host is still heard."""
    _, world, spec = rig
    link = cleared(spec)
    try:
        before = rejected(link)
        rnd = random.Random(7)
        data, auth = link.send_command("ConfigCmd", ParamId="PEDAL_DEBOUNCE_MS", PedalDebounceMs=25)
        ack = wait_for(link, lambda r: r.name == "CmdAck" and r.signals["AckedId"] == data.arbitration_id, 5.0)
        assert ack.signals["Result"] == "OK"
        for i in range(60):
            if i % 3 == 0:  # a bit flip in the recorded command (E2E CRC breaks)
                b = bytearray(data.data)
                b[rnd.randrange(8)] ^= 1 << rnd.randrange(8)
                link.bus.send(can.Message(arbitration_id=data.arbitration_id, data=bytes(b), is_extended_id=False))
            elif i % 3 == 1:  # random payloads on the command IDs
                fid = rnd.choice([0x18, 0x80, 0x81, data.arbitration_id, auth.arbitration_id])
                link.bus.send(can.Message(arbitration_id=fid, data=rnd.randbytes(8), is_extended_id=False))
            else:  # duplicates, byte for byte
                link.bus.send(data)
                link.bus.send(auth)
            if i % 10 == 0:
                wait_for(link, lambda r: True, 0.5)  # keep the heartbeat going
        t_end = time.monotonic() + 1.0
        oks = []
        while time.monotonic() < t_end:
            r = wait_for(link, lambda r: r.name in ("CmdAck", "SafetyState"), 1.0)
            if r.name == "CmdAck" and r.signals["Result"] == "OK":
                oks.append(r)
        after = rejected(link)
        assert not oks, f"a garbage, flipped or duplicated frame was acted on: {oks[0].signals}"
        assert (after - before) % 256, f"the firmware counted no rejected frame ({before} -> {after})"  # 8-bit
        st = wait_for(link, lambda r: r.name == "SafetyState", 2.0).signals
        assert st["State"] == "NORMAL" and st["RunPermit"] == 1, f"garbage on the bus stopped the firmware: {st}"
        settled(link, world)
        link._next_counter(data.arbitration_id)  # step past the duplicated frames' counters
        link._next_counter(auth.arbitration_id)
        data, _ = link.send_command("ConfigCmd", ParamId="PEDAL_DEBOUNCE_MS", PedalDebounceMs=30)
        ack = wait_for(link, lambda r: r.name == "CmdAck" and r.signals["AckedId"] == data.arbitration_id, 5.0)
        assert ack.signals["Result"] == "OK", ack.signals
        catalogue.add(f"bus garbage, bit flips, duplicates ({transport})",
                      "rejected and counted; permit kept; host still heard", None, None, True,
                      f"60 frames, RejectedFrames +{(after - before) % 256}")  # fmt: skip
    finally:
        link.close()


def test_the_host_killed_drops_the_permit_after_the_host_timeout(
    rig: tuple[FirmwareProcess, SimIoWorld, str], catalogue: Catalogue, transport: str
) -> None:
    """A host process heartbeating on the bus is SIGKILLed: the firmware stops (HOST_LOST, latched) and its
    run permit drops within ``firmware.host_timeout_ms`` of the last heartbeat."""
    _, world, spec = rig
    host = subprocess.Popen([sys.executable, str(HERE / "bus_host.py"), spec], stdout=subprocess.PIPE, text=True)
    try:
        assert host.stdout is not None
        assert host.stdout.readline().strip() == "running", "the bus host never cleared the power-on stop"
        deadline = time.monotonic() + 5.0
        while not world.permit() and time.monotonic() < deadline:
            time.sleep(0.01)
        assert world.permit(), "the permit never came up"
        time.sleep(0.3)
        t_kill = time.monotonic()
        host.send_signal(signal.SIGKILL)
        host.wait(10)
        time.sleep(HOST_TIMEOUT_S * 3 + (2.0 if IN_VM else 0.3))
    finally:
        if host.poll() is None:
            host.kill()
            host.wait()
    drop = world.dropped_after(t_kill)
    bound = HOST_TIMEOUT_S + READ_ALLOWANCE_S  # the last heartbeat was at most 20 ms before the kill
    link = Link(open_bus(spec), CFG)  # the bus is free now (on the pty the host held it)
    try:
        st = wait_for(link, lambda r: r.name == "SafetyState", 5.0, heartbeat=False).signals
    finally:
        link.close()
    ok = drop <= bound and st["Reason"] == "HOST_LOST"
    catalogue.add(f"host killed ({transport})", "firmware stop HOST_LOST (latched); run permit low", drop, bound, ok)
    assert st["State"] == "STOP" and st["Reason"] == "HOST_LOST" and st["Latched"] == 1, st
    assert st["RunPermit"] == 0, st
    assert drop <= bound, (
        f"the permit dropped {drop * 1000:.0f} ms after the host was killed (bound {bound * 1000:.0f})"
    )
    assert not world.permit(), "the permit came back without an operator clear"


def test_the_firmware_killed_fails_safe_at_both_ends(
    rig: tuple[FirmwareProcess, SimIoWorld, str], catalogue: Catalogue, transport: str
) -> None:
    """The firmware process is SIGKILLed: at the world's end its permit goes stale (sim-I/O
    ``permit_timeout_ms``), at the host's end its SafetyState goes stale (sender clock, ``bus.timeouts_ms``),
    so the host holds."""
    fw, world, spec = rig
    link = cleared(spec)
    try:
        settled(link, world)
        t_kill = time.monotonic()
        os.kill(fw.proc.pid, signal.SIGKILL)
        stale_at = None
        deadline = t_kill + (10.0 if IN_VM else 2.0)
        while time.monotonic() < deadline and stale_at is None:
            with contextlib.suppress(can.CanError, OSError):  # the dead firmware's pty hangs up
                link.poll(0.005)
            if not link.is_fresh("SafetyState", time.monotonic()):
                stale_at = time.monotonic()
        time.sleep(0.2)
    finally:
        link.close()
    assert not world.permit(), "the permit is up with the firmware dead"
    drop = world.dropped_after(t_kill)
    permit_bound = PERMIT_TIMEOUT_S + READ_ALLOWANCE_S
    host_seen = (stale_at or float("inf")) - t_kill
    host_bound = CFG["bus"]["timeouts_ms"]["SafetyState"] / 1000.0 + READ_ALLOWANCE_S
    catalogue.add(f"firmware killed ({transport}): run permit", "sim-I/O outputs stale: permit low", drop,
                  permit_bound, drop <= permit_bound)  # fmt: skip
    catalogue.add(f"firmware killed ({transport}): host", "SafetyState stale: host holds", host_seen, host_bound,
                  host_seen <= host_bound)  # fmt: skip
    assert drop <= permit_bound, f"permit dropped {drop * 1000:.0f} ms after the kill (bound {permit_bound * 1000:.0f})"
    assert host_seen <= host_bound, f"the host saw SafetyState stale after {host_seen * 1000:.0f} ms"
