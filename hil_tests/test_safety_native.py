"""The firmware's safety layer end to end (paper 1, Sec. IV, Fig. 6): the real native binary in lockstep
with the world's end of sim-I/O (``raess_sim.simio.SimIoServer``) and the host's ``raess.bus.Link`` on
the SLCAN pty.

The world steps the firmware's clock 1 ms at a time (sim-io.md "lockstep"), sending INPUTS before each
STEP, so every check is in firmware ticks and deterministic. The host heartbeat is sent before the STEP
it belongs to, with ``HostUptimeMs`` on the world clock (the firmware's freshness model only needs the
host clock to advance with the firmware's). Hazards covered: motion after reset (permit low until an
authenticated clear), excessive contact force (stop in the same tick, clear refused while the force is
high), a dead host (stop after ``firmware.host_timeout_ms``), pedal bounce (one press, not several).
"""

from __future__ import annotations

import itertools
from collections.abc import Iterator
from pathlib import Path

import pytest
from fault_report import Catalogue
from raess.bus import Link, Received, open_bus
from raess.config import load_config
from raess.firmware import FirmwareProcess
from raess_sim.simio import Inputs, Outputs, SimIoServer
from raess_sim.world.pedals import BouncingSwitch

CFG = load_config()
HOST_TIMEOUT_MS = int(CFG["firmware"]["host_timeout_ms"])
FULL_SCALE_N = float(CFG["firmware"]["force"]["adc_full_scale_n"])
PROFILE = CFG.profile(CFG.default_profile_index)
HOST_CLOCK_OFFSET_MS = 123_456  # the host's uptime is not the firmware's: only its rate matters

# the firmware acts on a command APP_MAC_VERDICT_MS = 40 ms after its auth frame (firmware/src/app.h)
COMMAND_TICKS = 50


def counts_for(force_n: float) -> int:
    """ADC counts of one axis for ``force_n`` (512 = 0 N, full scale +-adc_full_scale_n)."""
    return round(512 + force_n * 512 / FULL_SCALE_N)


class World:
    """The lockstep world: owns the firmware's clock, its inputs, and the host side of the bus."""

    def __init__(self, server: SimIoServer, link: Link) -> None:
        self.server = server
        self.link = link
        self.t = 0
        self.heartbeat = True
        self.inputs = Inputs()
        self.frames: list[Received] = []
        self.last_hb_tick: int | None = None

    def set_inputs(self, **kw: object) -> None:
        fields = {"adc": self.inputs.adc, "digital_in": self.inputs.digital_in, **kw}
        self.inputs = Inputs(**fields)  # type: ignore[arg-type]

    def step(self, n: int = 1) -> Outputs:
        out: Outputs | None = None
        for _ in range(n):
            tick = self.t + 1
            if self.heartbeat and tick % 20 == 0:
                self.link.send("HostHeartbeat", HostState="READY", HostUptimeMs=tick + HOST_CLOCK_OFFSET_MS)
                self.last_hb_tick = tick
            self.inputs.tick_ms = tick
            self.server.send_inputs(self.inputs)
            out = self.server.step(tick)
            assert out.fw_tick_ms == tick
            self.t = tick
        assert out is not None
        return out

    def read(self, timeout: float = 0.05) -> list[Received]:
        """Frames the firmware has sent so far (each tick's frames are flushed before STEP_DONE)."""
        got: list[Received] = []
        while True:
            r = self.link.poll(timeout)
            if r is None:
                break
            if isinstance(r, Received):
                got.append(r)
            timeout = 0.01
        self.frames += got
        return got

    def command(self, name: str, **signals: object) -> Received:
        data, _ = self.link.send_command(name, **signals)
        counter = data.data[1] & 0x0F
        for _ in range(COMMAND_TICKS):
            self.step()
            for r in self.read():
                if r.name == "CmdAck" and r.signals["AckedId"] == data.arbitration_id:
                    assert r.signals["AckedCounter"] == counter
                    return r
        raise AssertionError(f"no CmdAck for {name} within {COMMAND_TICKS} ticks")

    def latest(self, name: str) -> Received:
        self.read()
        rec = self.link.latest(name)
        assert rec is not None, f"no {name} received"
        return rec


@pytest.fixture
def world(tmp_path: Path) -> Iterator[World]:
    server = SimIoServer(str(tmp_path / "simio.sock"))
    fw: FirmwareProcess | None = None
    link: Link | None = None
    try:
        fw = FirmwareProcess(tmp_path, sim_io=server.path, lockstep=True)
        server.accept(5.0)
        link = Link(open_bus(fw.spec(CFG["bus"]["serial_baud"], CFG["bus"]["can_bitrate"])), CFG)
        yield World(server, link)
    finally:
        if link is not None:
            link.close()
        if fw is not None:
            fw.stop()
        server.close()


def start_running(w: World) -> None:
    """Heartbeat for 100 ms, then the authenticated clear of the power-on stop."""
    w.step(100)
    ack = w.command("StopClearReq", ClearReason="POWER_ON")
    assert ack.signals["Result"] == "OK", ack.signals
    out = w.step()
    st = w.latest("SafetyState").signals
    assert st["State"] == "NORMAL" and st["Latched"] == 0 and st["RunPermit"] == 1, st
    assert out.run_permit


@pytest.mark.timeout(60)
def test_reset_starts_stopped_with_the_permit_low(world: World) -> None:
    for _ in range(10):  # the first SafetyState the host can see (the one at 0 ms predates its port)
        out = world.step()
        assert not out.run_permit
    assert not world.server.permit(lockstep=True)
    st = world.latest("SafetyState").signals
    assert (st["State"], st["Reason"], st["Latched"], st["RunPermit"]) == ("STOP", "POWER_ON", 1, 0)
    # a clear with the wrong reason is refused and changes nothing
    world.step(60)
    ack = world.command("StopClearReq", ClearReason="HOST_LOST")
    assert ack.signals["Result"] == "WRONG_REASON"
    assert not world.step().run_permit


@pytest.mark.timeout(60)
def test_clear_without_host_heartbeat_is_refused(world: World) -> None:
    world.heartbeat = False
    world.step(50)
    ack = world.command("StopClearReq", ClearReason="POWER_ON")
    assert ack.signals["Result"] == "REFUSED_UNSAFE"
    assert not world.step().run_permit


@pytest.mark.timeout(60)
def test_force_above_eps_high_drops_the_permit_in_the_same_tick(world: World) -> None:
    start_running(world)
    world.step(5)
    world.read()  # nothing of before may be mistaken for the answer
    above = counts_for(PROFILE["eps_high_n"] * 1.2)
    world.set_inputs(adc=(512, 512, above, 0, 0, 0))
    crossing_tick = world.t + 1
    out = world.step()
    assert out.fw_tick_ms == crossing_tick and not out.run_permit
    first = world.read()[0]
    assert first.name == "SafetyState", first
    st = first.signals
    assert (st["State"], st["Reason"], st["Latched"], st["RunPermit"]) == ("STOP", "FORCE_HIGH", 1, 0)
    assert st["UptimeMs"] == crossing_tick
    # latched: the force going away does not clear it, and a clear is refused while it is high
    ack = world.command("StopClearReq", ClearReason="FORCE_HIGH")
    assert ack.signals["Result"] == "REFUSED_UNSAFE"
    world.set_inputs(adc=(512, 512, 512, 0, 0, 0))
    assert not world.step(20).run_permit
    force = world.latest("Force").signals
    assert force["Zone"] == "NORMAL"
    ack = world.command("StopClearReq", ClearReason="FORCE_HIGH")
    assert ack.signals["Result"] == "OK"
    assert world.step().run_permit


@pytest.mark.timeout(60)
def test_slow_zone_keeps_the_permit(world: World) -> None:
    start_running(world)
    mid = counts_for((PROFILE["eps_low_n"] + PROFILE["eps_high_n"]) / 2)
    world.set_inputs(adc=(mid, 512, 512, 0, 0, 0))
    assert world.step(20).run_permit
    assert world.latest("SafetyState").signals["State"] == "SLOW"
    assert world.latest("Force").signals["Zone"] == "SLOW"


@pytest.mark.timeout(60)
def test_host_lost_after_the_timeout(world: World) -> None:
    start_running(world)
    world.step(15)
    world.heartbeat = False
    assert world.last_hb_tick is not None
    last = world.last_hb_tick  # received and counted in this tick
    drop = None
    for _ in range(HOST_TIMEOUT_MS + 20):
        if not world.step().run_permit:
            drop = world.t
            break
    assert drop is not None, "permit never dropped"
    assert abs((drop - last) - HOST_TIMEOUT_MS) <= 1, (drop, last)
    st = world.latest("SafetyState").signals
    assert (st["State"], st["Reason"], st["RunPermit"]) == ("STOP", "HOST_LOST", 0)
    # the heartbeat coming back does not clear it by itself
    world.heartbeat = True
    assert not world.step(60).run_permit
    assert world.latest("SafetyState").signals["Reason"] == "HOST_LOST"


@pytest.mark.timeout(60)
def test_operator_stop_request(world: World) -> None:
    start_running(world)
    world.link.send("StopRequest", Source="CONSOLE", HostUptimeMs=world.t)
    assert not world.step().run_permit
    st = world.latest("SafetyState").signals
    assert (st["State"], st["Reason"]) == ("STOP", "OPERATOR_STOP")


@pytest.mark.timeout(60)
def test_pedal_bounce_gives_one_press(world: World) -> None:
    world.step(10)  # the first Pedals frame is at 8 ms
    before = world.latest("Pedals").signals
    # 40 ms of contact bounce (levels held 1..4 ms), then held: one press, about 20 ms after it settles
    pattern = [1, 0, 0, 1, 1, 1, 0, 1, 0, 0, 0, 0, 1, 1, 0, 1, 1, 1, 1, 0] * 2
    for pressed in pattern:
        world.set_inputs(digital_in=Inputs.with_pedals(bool(pressed), False).digital_in)
        world.step()
    world.set_inputs(digital_in=Inputs.with_pedals(True, False).digital_in)
    world.step(60)
    world.read()
    pedals = [r.signals for r in world.frames if r.name == "Pedals"]
    presses = {(p["LeftPressCount"] - before["LeftPressCount"]) % 256 for p in pedals}
    assert presses <= {0, 1} and pedals[-1]["LeftPressCount"] == (before["LeftPressCount"] + 1) % 256
    assert pedals[-1]["LeftPressed"] == 1 and pedals[-1]["LeftReleaseCount"] == before["LeftReleaseCount"]


@pytest.mark.timeout(120)
def test_pedal_chatter_without_a_press_gives_no_press(world: World, catalogue: Catalogue) -> None:
    """A worn or wet switch: the contact chatters for 1 s (the world's chatter model, every contact shorter
    than the debounce), tick by tick in lockstep -- no press, no release, the pedal reads released throughout.
    (On the free-running OR a late world or firmware can hold a level past the debounce, which is then,
    correctly, a press: this is judged where the pin is known every millisecond.)"""
    debounce_ms = float(CFG["firmware"]["pedal_debounce_ms"])
    sw = BouncingSwitch(seed=11)
    world.step(10)
    before = world.latest("Pedals").signals
    sw.chatter(world.t / 1000.0, 1.0, debounce_ms - 5.0)
    levels = []
    for _ in range(1100):
        left = sw.pressed_at((world.t + 1) / 1000.0)
        levels.append(left)
        world.set_inputs(digital_in=Inputs.with_pedals(left, False).digital_in)
        world.step()
    world.read()
    pedals = [r.signals for r in world.frames if r.name == "Pedals"][1:]
    pressed = [p for p in pedals if p["LeftPressed"] or p["LeftPressCount"] != before["LeftPressCount"]]
    toggles = sum(a != b for a, b in itertools.pairwise(levels))
    catalogue.add("pedal chatter (1 s, contacts < debounce; lockstep)", "no press, no release", None, None,
                  not pressed and toggles > 50, f"{toggles} contact changes, {len(pressed)} press frames")  # fmt: skip
    assert toggles > 50, f"the pedal hardly chattered ({toggles} changes)"
    assert pedals, "no Pedals frame during the chatter"
    assert not pressed, f"chatter read as a press: {pressed[0]}"
