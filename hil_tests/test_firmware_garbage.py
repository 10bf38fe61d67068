"""Arbitrary bytes into the firmware's SLCAN pty (hypothesis): no crash, no hang, only valid frames acted on.

Garbage is written through a second file descriptor on the pty slave, between the host's own frames.
Mixed in are well-formed SLCAN lines with random payloads and bit-flipped copies of valid commands; every
CmdAck the firmware sends must name a command frame whose E2E CRC was valid, and a valid command sent
after the garbage must still be acknowledged.
"""

from __future__ import annotations

import os
import time
from pathlib import Path

import pytest
from hilkit import wait_for
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from raess import e2e
from raess.bus import Link, Received, open_bus
from raess.config import load_config
from raess.firmware import FirmwareProcess
from raess.protocol import load_dbc

pytestmark = pytest.mark.timeout(300)
IDS = sorted(m.frame_id for m in load_dbc().messages)


@pytest.fixture(scope="module")
def rig(tmp_path_factory: pytest.TempPathFactory):
    tmp = tmp_path_factory.mktemp("garbage")
    fw = FirmwareProcess(Path(tmp))
    link = Link(open_bus(fw.spec()), load_config())
    raw = os.open(fw.pty, os.O_WRONLY | os.O_NOCTTY)
    yield fw, link, raw
    os.close(raw)
    link.close()
    fw.stop()


def slcan_line(frame_id: int, data: bytes) -> bytes:
    return f"t{frame_id:03X}{len(data)}{data.hex().upper()}\r".encode()


chunk = st.one_of(
    st.binary(min_size=1, max_size=64),
    st.tuples(st.sampled_from(IDS), st.binary(min_size=0, max_size=8)).map(lambda t: slcan_line(*t)),
    st.tuples(st.sampled_from([0x80, 0x81]), st.binary(min_size=8, max_size=8)).map(lambda t: slcan_line(*t)),
    st.integers(0, 63).map(lambda bit: ("flip", bit)),
)


def fw_status(link: Link) -> Received:
    return wait_for(link, lambda r: r.name == "FwStatus", 3.0)


@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(st.lists(chunk, min_size=1, max_size=12))
def test_garbage_never_crashes_and_is_never_acted_on(rig, chunks) -> None:
    fw, link, raw = rig
    before = fw_status(link)
    valid_cmds: set[tuple[int, int]] = set()  # (id, counter) of command frames with a valid CRC
    for c in chunks:
        if isinstance(c, tuple):  # a valid ConfigCmd data frame with one bit flipped
            good = bytearray(link.codec.encode("ConfigCmd", {"ParamId": 5, "PedalDebounceMs": 20}, 3))
            good[c[1] // 8] ^= 1 << (c[1] % 8)
            c = slcan_line(0x80, bytes(good))
        else:
            text = c.decode("latin-1")
            if text.startswith("t") and text.endswith("\r") and len(text) == 22:
                fid, data = int(text[1:4], 16), bytes.fromhex(text[5:21])
                if data[0] == e2e.crc8_p11(fid, data) and (data[1] & 0x0F) < 15:
                    valid_cmds.add((fid, data[1] & 0x0F))
        os.write(raw, c + b"\r")
    time.sleep(0.06)  # let any pending command's 50 ms auth window run out
    # a valid command after the garbage is still understood
    data_msg, _ = link.send_command("ConfigCmd", ParamId="PEDAL_DEBOUNCE_MS", PedalDebounceMs=21)
    ours = (0x80, data_msg.data[1] & 0x0F)
    acks = []
    deadline = time.monotonic() + 2.0
    while time.monotonic() < deadline:
        r = link.poll(0.01)
        if isinstance(r, Received) and r.name == "CmdAck":
            acks.append((r.signals["AckedId"], r.signals["AckedCounter"], r.signals["Result"]))
            if acks[-1][:2] == ours and acks[-1][2] == "OK":
                break
    assert (ours[0], ours[1], "OK") in acks, acks
    for acked_id, counter, result in acks:
        assert (acked_id, counter) in valid_cmds | {ours}, f"ack {result} for a frame with a bad CRC"
    after = fw_status(link)
    assert fw.alive
    assert after.signals["UptimeMs"] > before.signals["UptimeMs"]
