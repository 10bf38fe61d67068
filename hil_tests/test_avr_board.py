"""The AVR image on the emulated UNO (``sim/avr_board/build/raess-avr-board``, simavr 1.6, ATmega328P at
16 MHz) end to end: the host's ``raess.bus.Link`` on the board's SLCAN pty, the world's end of sim-I/O
(``raess_sim.simio.SimIoServer``) on its pins, ADC and I2C.

- Free-running (emulated cycles paced to the wall clock): FwStatus at 10 Hz, an authenticated ConfigCmd
  acknowledged, host heartbeat + authenticated StopClearReq -> NORMAL with the run permit high at the world.
- Lockstep: one scripted scenario (IMU motion, heartbeats, ConfigCmd, the power-on clear, a force above
  eps_H) run on the native binary and on the AVR board gives the same decoded frame sequence (IMU values
  within +-1 LSB: ``int`` is 16 bits on the AVR), and the permit drops at the world in the crossing tick.

Host frames are written before the STEP they belong to and at ticks whose previous tick is a light one
(no Kalman work), so that even at 500 kbaud-class link speed they reach the AVR before its tick: see
sim/avr_board/README.md, "lockstep".
"""

from __future__ import annotations

import itertools
import json
import math
import os
import shutil
import struct
import subprocess
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest
from raess.bus import Link, Received, open_bus
from raess.config import load_config
from raess.firmware import FirmwareProcess
from raess_sim.simio import Inputs, Outputs, SimIoServer

ROOT = Path(__file__).resolve().parents[1]
RUNNER = Path(os.environ.get("RAESS_AVR_BOARD", ROOT / "sim" / "avr_board" / "build" / "raess-avr-board"))
ELF = ROOT / "firmware" / "build" / "avr" / "raess-fw.elf"
NATIVE = ROOT / "firmware" / "build" / "native" / "raess-fw"
CI = os.environ.get("CI") == "true"

CFG = load_config()
FULL_SCALE_N = float(CFG["firmware"]["force"]["adc_full_scale_n"])
PROFILE = CFG.profile(CFG.default_profile_index)
BAUD, BITRATE = CFG["bus"]["serial_baud"], CFG["bus"]["can_bitrate"]
HOST_CLOCK_OFFSET_MS = 123_456
IMU_PERIOD_MS = 1000 // int(CFG["firmware"]["imu_rate_hz"])

# the firmware acts on a command APP_MAC_VERDICT_MS = 40 ms after its auth frame (firmware/src/app.h)
COMMAND_TICKS = 50


def _need(ok: bool, why: str) -> None:
    if not ok:
        if CI:
            pytest.fail(f"CI=true: {why}")
        pytest.skip(why)


@pytest.fixture(scope="module")
def built() -> None:
    """The AVR image and the board runner (built here if the toolchain is present but they are not)."""
    _need(shutil.which("avr-gcc") is not None, "avr-gcc not installed (tools/debian-packages.txt)")
    _need(Path("/usr/include/simavr/sim_avr.h").exists(), "libsimavr-dev not installed")
    if not (RUNNER.exists() and ELF.exists() and NATIVE.exists()):
        subprocess.run(["make", "-C", str(ROOT / "firmware"), "avr", "native"], check=True, capture_output=True)
    assert RUNNER.exists() and ELF.exists() and NATIVE.exists()


def counts_for(force_n: float) -> int:
    return round(512 + force_n * 512 / FULL_SCALE_N)


def imu_regs(tick: int) -> bytes:
    """A deterministic hand motion: accel/gyro counts as slow sines plus a little 'noise'."""
    vals = []
    for axis in range(7):  # ax, ay, az, temperature, gx, gy, gz
        amp = 0 if axis == 3 else (800 if axis < 3 else 300)
        base = 8192 if axis == 2 else 0
        noise = ((tick * 7919 + axis * 104729) % 61) - 30
        vals.append(int(base + amp * math.sin(2 * math.pi * tick / (400 + 37 * axis)) + noise))
    return struct.pack(">7h", *vals)


# ---- free-running ----------------------------------------------------------------------------


@pytest.fixture
def board(built: None, tmp_path: Path) -> Iterator[tuple[FirmwareProcess, SimIoServer, Link]]:
    server = SimIoServer(str(tmp_path / "simio.sock"))
    fw: FirmwareProcess | None = None
    link: Link | None = None
    try:
        fw = FirmwareProcess(tmp_path, sim_io=server.path, binary=RUNNER)
        server.accept(5.0)
        link = Link(open_bus(fw.spec(BAUD, BITRATE)), CFG)
        yield fw, server, link
    finally:
        if link is not None:
            link.close()
        if fw is not None:
            fw.stop()
        server.close()


def _pump(link: Link, server: SimIoServer, seconds: float, want: str | None = None, **match: Any) -> list[Received]:
    """Host heartbeat at 50 Hz and the world's end read meanwhile; returns what came (stops at ``want``)."""
    got: list[Received] = []
    deadline = time.monotonic() + seconds
    next_hb = 0.0
    while time.monotonic() < deadline:
        now = time.monotonic()
        if now >= next_hb:
            link.send("HostHeartbeat", HostState="READY", HostUptimeMs=int(now * 1000) & 0xFFFFFFFF)
            next_hb = now + 0.02
        server.poll()
        r = link.poll(0.002)
        if isinstance(r, Received):
            got.append(r)
            if r.name == want and all(r.signals.get(k) == v for k, v in match.items()):
                break
    return got


@pytest.mark.timeout(60)
def test_avr_board_free_running_over_the_pty(board: tuple[FirmwareProcess, SimIoServer, Link]) -> None:
    fw, server, link = board
    server.poll(0.5)
    assert server.hello == (1, 0, 0), server.hello  # target avr, free-running
    assert os.path.realpath(fw.link_path) == fw.pty  # type: ignore[arg-type]

    # FwStatus heartbeats at 10 Hz, on the firmware's clock and on ours
    t0 = time.monotonic()
    got = _pump(link, server, 1.5)
    status = [r for r in got if r.name == "FwStatus"]
    assert 10 <= len(status) <= 16, len(status)
    up = [r.signals["UptimeMs"] for r in status]
    assert all(b - a == 100 for a, b in itertools.pairwise(up)), up
    wall = status[-1].rx_time - status[0].rx_time
    assert abs(wall - 0.1 * (len(status) - 1)) < 0.15, (wall, len(status))
    assert time.monotonic() - t0 < 2.5
    assert all(r.usable for r in status[2:])
    assert status[-1].signals["FwState"] == "RUN"

    # the power-on stop: permit low at the world
    assert not server.permit()
    st = link.latest("SafetyState")
    assert st is not None and (st.signals["State"], st.signals["Reason"]) == ("STOP", "POWER_ON")

    # an authenticated ConfigCmd is acknowledged
    data, _ = link.send_command("ConfigCmd", ParamId="PEDAL_DEBOUNCE_MS", PedalDebounceMs=25)
    got = _pump(link, server, 2.0, "CmdAck", AckedId=data.arbitration_id)
    ack = got[-1]
    assert ack.name == "CmdAck" and ack.signals["Result"] == "OK", ack.signals
    assert ack.signals["AckedCounter"] == data.data[1] & 0x0F

    # heartbeat + the authenticated clear -> NORMAL, permit high at the world (and kept fresh). The host
    # heartbeat must be fresh on the firmware's clock: on a loaded machine this Python loop can stall
    # past host_timeout_ms (100 ms), so one refusal for HOST (Detail 2) is retried after fresh beats.
    for attempt in range(2):
        _pump(link, server, 0.2)
        data, _ = link.send_command("StopClearReq", ClearReason="POWER_ON")
        got = _pump(link, server, 2.0, "CmdAck", AckedId=data.arbitration_id)
        ack = got[-1]
        assert ack.name == "CmdAck", [r.name for r in got[-5:]]
        if ack.signals["Result"] == "REFUSED_UNSAFE" and ack.signals["Detail"] == 2 and attempt == 0:
            continue
        assert ack.signals["Result"] == "OK", (
            str(ack.signals),
            str(link.latest("FwStatus").signals),
            str(link.latest("SafetyState").signals),
        )  # type: ignore[union-attr]
        break
    got = _pump(link, server, 2.0, "SafetyState", State="NORMAL")
    st2 = got[-1].signals
    assert (st2["State"], st2["Latched"], st2["RunPermit"]) == ("NORMAL", 0, 1), st2
    _pump(link, server, 0.2)
    assert server.last_outputs is not None and server.last_outputs.run_permit
    # D7 high and refreshed every 5 ms of emulated time: fresh within the world's 20 ms permit timeout
    # whenever the emulator keeps real time (on a loaded machine it can lag by tens of ms: then the
    # world sees a stale permit, which is the fail-safe behaviour, so only "mostly fresh" is required)
    fresh = []
    for _ in range(20):
        _pump(link, server, 0.01)
        fresh.append(server.permit())
        assert server.last_outputs.run_permit
    assert sum(fresh) >= 5, fresh
    assert fw.alive


@pytest.mark.timeout(30)
def test_avr_board_stops_cleanly_and_reports_cycles(built: None, tmp_path: Path) -> None:
    fw = FirmwareProcess(tmp_path, binary=RUNNER)
    time.sleep(0.3)
    assert fw.stop() == 0  # SIGTERM: clean exit, and the link is gone
    assert not (tmp_path / "fw.pty").exists()

    report = tmp_path / "cycles.json"
    proc = subprocess.Popen(
        [str(RUNNER), "--pty-link", str(tmp_path / "b.pty"), "--fast", "--report-cycles", str(report)],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
    )
    try:
        assert proc.stdout is not None
        assert proc.stdout.readline().decode().startswith("slcan pty: /dev/pts/")
        time.sleep(0.5)
    finally:
        proc.terminate()
        _, err = proc.communicate(timeout=5)
    assert proc.returncode == 0, err
    rep = json.loads(report.read_text())
    assert rep["loop"]["n"] > 100 and rep["filter"]["n"] > 0 and rep["imu_read"]["n"] > 0
    assert 0 < rep["stack_bytes"] < 2048 - 1024
    assert rep["loop_overruns"] == 0


# ---- lockstep: native and AVR, frame for frame -------------------------------------------------


class World:
    """The lockstep world (as hil_tests/test_safety_native.py): clock, inputs, host side of the bus."""

    def __init__(self, server: SimIoServer, link: Link) -> None:
        self.server = server
        self.link = link
        self.t = 0
        self.adc = [512, 512, 512, 0, 0, 0]
        self.din = Inputs().digital_in
        self.frames: list[Received] = []
        self.outputs: list[Outputs] = []
        self.host_sent = False

    def step(self, n: int = 1) -> Outputs:
        out: Outputs | None = None
        for _ in range(n):
            tick = self.t + 1
            if tick % 20 == 0:
                self.link.send("HostHeartbeat", HostState="READY", HostUptimeMs=tick + HOST_CLOCK_OFFSET_MS)
                self.host_sent = True
            if self.host_sent:
                time.sleep(0.002)  # the pty delivers asynchronously: let the bytes reach its master end
                self.host_sent = False
            self.server.send_inputs(
                Inputs(tick_ms=tick, adc=tuple(self.adc), digital_in=self.din, imu_regs=imu_regs(tick))
            )
            out = self.server.step(tick)
            assert out.fw_tick_ms == tick
            self.outputs.append(out)
            self.t = tick
            if tick % 10 == 0:
                self.read(0.0)
        assert out is not None
        return out

    def align(self) -> None:
        """Step until the next tick is an IMU-read tick (no Kalman work) after the idle one, not a heartbeat
        tick, and 15 ticks after anything the host sent: the AVR runs late after a heavy tick (app.c's
        ticks exceed 1 ms on the AVR, see sim/avr_board/README.md) and must have caught up."""
        self.step(15)
        while (self.t + 1) % IMU_PERIOD_MS != 0 or (self.t + 1) % 20 == 0:
            self.step()

    def read(self, timeout: float = 0.02) -> list[Received]:
        got: list[Received] = []
        while True:
            r = self.link.poll(timeout)
            if r is None:
                break
            if isinstance(r, Received):
                got.append(r)
            timeout = 0.0 if timeout == 0.0 else 0.005
        self.frames += got
        return got

    def command(self, name: str, **signals: object) -> Received:
        self.align()
        data, _ = self.link.send_command(name, **signals)
        self.host_sent = True
        seen = len(self.frames)
        # a fixed number of ticks whenever the ack comes, so both targets run the same timeline
        for _ in range(COMMAND_TICKS):
            self.step()
            self.read(0.01)
        for r in self.frames[seen:]:
            if r.name == "CmdAck" and r.signals["AckedId"] == data.arbitration_id:
                return r
        raise AssertionError(f"no CmdAck for {name} within {COMMAND_TICKS} ticks")


def run_scenario(binary: Path, tmp_path: Path) -> tuple[World, int]:
    """The scripted run; returns the world (frames, outputs) and the tick of the force crossing."""
    tmp_path.mkdir(parents=True, exist_ok=True)
    server = SimIoServer(str(tmp_path / "simio.sock"))
    fw = link = None
    try:
        fw = FirmwareProcess(tmp_path, sim_io=server.path, lockstep=True, binary=binary)
        server.accept(5.0)
        link = Link(open_bus(fw.spec(BAUD, BITRATE)), CFG)
        w = World(server, link)
        w.step(100)
        ack = w.command("ConfigCmd", ParamId="PEDAL_DEBOUNCE_MS", PedalDebounceMs=25)
        assert ack.signals["Result"] == "OK", ack.signals
        ack = w.command("StopClearReq", ClearReason="POWER_ON")
        assert ack.signals["Result"] == "OK", ack.signals
        w.din = Inputs.with_pedals(True, False).digital_in  # left pedal held: D2 low against its pull-up
        w.step(30)
        w.din = Inputs.with_pedals(False, True).digital_in
        w.step(30)
        assert w.outputs[-1].run_permit
        w.adc[2] = counts_for(PROFILE["eps_high_n"] * 1.2)
        crossing = w.t + 1
        out = w.step()
        assert out.fw_tick_ms == crossing and not out.run_permit
        w.step(40)
        w.read(0.1)
        return w, crossing
    finally:
        if link is not None:
            link.close()
        if fw is not None:
            fw.stop()
        server.close()


def _comparable(w: World) -> list[tuple[str, dict[str, Any]]]:
    """The decoded frames from the SafetyState of tick 20 on (what came before the host opened its port
    may be lost on either target), without the CRC."""
    start = next(i for i, r in enumerate(w.frames) if r.name == "SafetyState" and r.signals["UptimeMs"] == 20)
    return [(r.name, {k: v for k, v in r.signals.items() if k != "E2E_Crc"}) for r in w.frames[start:]]


@pytest.mark.timeout(120)
def test_lockstep_native_and_avr_give_the_same_frames(built: None, tmp_path: Path) -> None:
    native, n_cross = run_scenario(NATIVE, tmp_path / "native")
    avr, a_cross = run_scenario(RUNNER, tmp_path / "avr")
    assert n_cross == a_cross
    # the world saw the same pins, tick for tick
    assert [o.digital_out for o in native.outputs] == [o.digital_out for o in avr.outputs]
    first_low = next(o.fw_tick_ms for o in avr.outputs if o.fw_tick_ms >= a_cross and not o.run_permit)
    assert first_low == a_cross
    a, n = _comparable(avr), _comparable(native)
    assert len(a) == len(n) and len(a) > 80, (len(a), len(n))
    imu_scale = {
        name: {s.name: s.scale for s in avr.link.codec.message(name).signals} for name in ("ImuAccel", "ImuGyro")
    }
    off_by_one = 0
    for i, ((an, asig), (nn, nsig)) in enumerate(zip(a, n, strict=True)):
        assert an == nn, (i, an, nn)
        if an in imu_scale:
            for k, v in nsig.items():
                if k in imu_scale[an] and k != "E2E_Counter":
                    assert abs(asig[k] - v) <= imu_scale[an][k] * 1.001, (i, an, k, asig[k], v)
                    off_by_one += asig[k] != v
                else:
                    assert asig[k] == v, (i, an, k)
        else:
            assert asig == nsig, (i, an, asig, nsig)
    # the crossing: the first SafetyState of that tick says STOP / FORCE_HIGH on both
    stop = [s for name, s in a if name == "SafetyState" and s["UptimeMs"] == a_cross]
    assert stop and (stop[0]["State"], stop[0]["Reason"], stop[0]["RunPermit"]) == ("STOP", "FORCE_HIGH", 0)
    assert off_by_one <= len(a) // 10
    pedals = [s for name, s in a if name == "Pedals"]
    assert any(p["LeftPressed"] for p in pedals) and any(p["RightPressed"] for p in pedals)
