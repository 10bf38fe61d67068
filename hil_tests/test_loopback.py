"""Loopback integration of the real firmware binary and the host's bus layer, over the pty (SLCAN) and
over SocketCAN vcan0 (``make hil-vcan``): heartbeat seen, configuration acknowledged or refused, and the
recorded session log replays to the same decoded values.
"""

from __future__ import annotations

import time

import pytest
from hilkit import wait_for
from raess import e2e
from raess.bus import Received
from raess.replay import decode_log

pytestmark = pytest.mark.timeout(90)


def test_host_sees_the_firmware_heartbeat(fw_link, transport: str) -> None:
    _, link, _ = fw_link
    first = wait_for(link, lambda r: r.name == "FwStatus", 5.0)
    second = wait_for(link, lambda r: r.name == "FwStatus", 5.0)
    period = (second.signals["UptimeMs"] - first.signals["UptimeMs"]) / 1000
    assert period == pytest.approx(0.100, abs=0.02)
    assert second.signals["FwState"] == "RUN"
    wait_for(link, lambda r: r.name == "SafetyState", 2.0)
    got = wait_for(link, lambda r: r.name == "SafetyState", 2.0)
    assert link.state("SafetyState") is e2e.ReceiverState.VALID
    # fresh when it arrived, by the sender-clock model. Over the pty, within the catalogue's 50 ms timeout;
    # in the TCG VM (vcan) Python runs ~40x slower and frames wait in the socket queue for tens of ms before
    # this process reads them -- there the model must still give the age of a frame that is current (< 1 s),
    # but a 50 ms judgement would measure the emulator, not the link
    limit = link.cfg.timeout_s("SafetyState") if transport == "pty" else 1.0
    assert link.age("SafetyState", now=got.rx_time) <= limit, link.age("SafetyState", now=got.rx_time)
    # a reset starts in the stop state with the permit low (the safety logic's first rule)
    st = link.latest("SafetyState")
    assert st and st.signals["State"] == "STOP" and st.signals["RunPermit"] == 0


def _ack_for(link, data_msg, timeout=5.0) -> Received:
    counter = data_msg.data[1] & 0x0F
    return wait_for(
        link,
        lambda r: r.name == "CmdAck" and r.signals["AckedId"] == data_msg.arbitration_id
        and r.signals["AckedCounter"] == counter,
        timeout,
    )  # fmt: skip


def test_configuration_is_acked_and_out_of_range_refused(fw_link) -> None:
    _, link, _ = fw_link
    wait_for(link, lambda r: r.name == "FwStatus", 5.0)
    data, _ = link.send_command("ConfigCmd", ParamId="PEDAL_DEBOUNCE_MS", PedalDebounceMs=25)
    ack = _ack_for(link, data)
    assert ack.signals["Result"] == "OK" and ack.signals["ParamId"] == "PEDAL_DEBOUNCE_MS"
    # 500 ms fits on the wire but not in the schema's range (1..200): the firmware must refuse it
    data, _ = link.send_command("ConfigCmd", ParamId="PEDAL_DEBOUNCE_MS", PedalDebounceMs=500)
    assert _ack_for(link, data).signals["Result"] == "OUT_OF_RANGE"


def test_recorded_log_replays_to_the_same_values(fw_link) -> None:
    _, link, session = fw_link
    seen = []
    deadline = time.monotonic() + 1.0
    while time.monotonic() < deadline:
        r = wait_for(link, lambda r: True, 2.0)
        seen.append((r.name, r.signals))
    data, _ = link.send_command("ConfigCmd", ParamId="HOST_TIMEOUT_MS", HostTimeoutMs=150)
    ack = _ack_for(link, data)
    assert ack.signals["Result"] == "OK"
    link.close()
    session.close()
    replayed = [(n, s) for _, n, s in decode_log(session.dir / "bus.log")]
    fw_frames = [x for x in replayed if x[0] in ("FwStatus", "SafetyState", "CmdAck")]
    assert all(isinstance(s, dict) for _, s in replayed), [s for _, s in replayed if not isinstance(s, dict)]
    for item in seen:
        assert item in replayed
    assert ("CmdAck", ack.signals) in fw_frames
    assert any(n == "ConfigCmd" and s["HostTimeoutMs"] == 150 for n, s in replayed)
    assert any(n == "HostHeartbeat" for n, s in replayed)
