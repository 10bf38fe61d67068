"""Authenticated commands against the real native firmware over its pty and over SocketCAN (vcan, in the VM
where the kernel lacks it: the bus-level subset of the fault catalogue): forged, unauthenticated and
replayed commands are refused with a nack and counted, and the freshness floor survives a firmware restart
on the same EEPROM file."""

from __future__ import annotations

import time
from pathlib import Path

import can
import pytest
from hilkit import wait_for
from raess import secoc
from raess.bus import Link, Received, open_bus
from raess.config import load_config
from raess.firmware import FirmwareProcess

pytestmark = pytest.mark.timeout(120)  # the vcan VM (TCG) runs Python ~40x slower
CFG = load_config()


def start(run_dir: Path, transport: str) -> tuple[FirmwareProcess, Link]:
    if transport in ("pty", "avr"):  # avr: the ATmega328P image in the simavr board, its EEPROM in the file
        fw = FirmwareProcess(run_dir, nv=run_dir / "eeprom.bin", target="native" if transport == "pty" else "avr")
        spec = fw.spec(CFG["bus"]["serial_baud"], CFG["bus"]["can_bitrate"])
    else:
        fw = FirmwareProcess(run_dir, nv=run_dir / "eeprom.bin", pty=False, can="vcan0")
        spec = "socketcan:vcan0?ids=0x90,0x108"  # CmdAck, AuthStatus: filtered in the kernel (the VM is slow)
    link = Link(open_bus(spec), CFG)
    wait_for(link, lambda r: r.name == "AuthStatus", 10.0)
    return fw, link


def ack_for(link: Link, data: can.Message) -> Received:
    counter = data.data[1] & 0x0F
    return wait_for(
        link,
        lambda r: r.name == "CmdAck" and r.signals["AckedId"] == data.arbitration_id
        and r.signals["AckedCounter"] == counter,
        5.0,
    )  # fmt: skip


def rejects(link: Link) -> int:
    return int(wait_for(link, lambda r: r.name == "AuthStatus", 2.0).signals["AuthRejects"])


def test_forged_and_unauthenticated_commands_are_refused_and_counted(tmp_path: Path, transport: str) -> None:
    fw, link = start(tmp_path, transport)
    try:
        status = wait_for(link, lambda r: r.name == "AuthStatus", 2.0)
        assert status.signals["KeyKind"] == "DEVELOPMENT"  # this tree's own key, never a production one
        # an attacker without the key: a MAC under another key
        forger = Link(link.bus, CFG, key=secoc.DeviceKey(bytes(16), False, Path("forged")))
        forger.freshness.observe_floor(int(status.signals["FreshnessFloor"]))
        forger._tx_counter = link._tx_counter  # who watched the bus continues the alive counters: E2E is no security
        data, _ = forger.send_command("ConfigCmd", ParamId="HOST_TIMEOUT_MS", HostTimeoutMs=900)
        assert ack_for(link, data).signals["Result"] == "AUTH_FAILED"
        # a data frame without its auth frame
        data = link.send("ConfigCmd", ParamId="HOST_TIMEOUT_MS", HostTimeoutMs=900)
        assert ack_for(link, data).signals["Result"] == "AUTH_TIMEOUT"
        assert rejects(link) == 2
        # the genuine host is still heard, and only it changes the parameter
        data, _ = link.send_command("ConfigCmd", ParamId="PEDAL_DEBOUNCE_MS", PedalDebounceMs=25)
        assert ack_for(link, data).signals["Result"] == "OK"
    finally:
        link.close()
        fw.stop()


def test_a_recorded_command_replayed_after_a_restart_is_refused(tmp_path: Path, transport: str) -> None:
    replayed_after_a_restart(tmp_path, transport)


def test_the_avr_image_keeps_its_freshness_floor_in_eeprom_across_a_restart(tmp_path: Path) -> None:
    """The same on the ATmega328P image: its EEPROM (the simavr board's --nv file) carries the floor."""
    replayed_after_a_restart(tmp_path, "avr")


def replayed_after_a_restart(tmp_path: Path, transport: str) -> None:
    fw, link = start(tmp_path, transport)
    try:
        data, auth = link.send_command("ConfigCmd", ParamId="PEDAL_DEBOUNCE_MS", PedalDebounceMs=30)
        assert ack_for(link, data).signals["Result"] == "OK"
    finally:
        link.close()
        fw.stop()
    fw, link = start(tmp_path, transport)  # a reset: same EEPROM, new E2E receivers
    try:
        floor = int(wait_for(link, lambda r: r.name == "AuthStatus", 2.0).signals["FreshnessFloor"])
        assert floor >= int(link.codec.db.decode_message(auth.arbitration_id, auth.data)["FreshnessLow"])
        link.bus.send(data)  # byte for byte as recorded
        link.bus.send(auth)
        t0 = time.monotonic()
        assert ack_for(link, data).signals["Result"] == "REPLAYED"
        assert time.monotonic() - t0 < 1.0
        assert rejects(link) == 1
        # the host follows the published floor: its next command is fresh (its alive counters step
        # past the replayed frames', which the firmware's E2E receivers have now seen)
        link._next_counter(data.arbitration_id)
        link._next_counter(auth.arbitration_id)
        data, _ = link.send_command("ConfigCmd", ParamId="PEDAL_DEBOUNCE_MS", PedalDebounceMs=35)
        assert ack_for(link, data).signals["Result"] == "OK"
    finally:
        link.close()
        fw.stop()
