"""The shared vectors (protocol/vectors/) agree with the Python codec, E2E, and PyPI autosar-e2e."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
from e2e.p11 import E2E_P11_DATAID_BOTH, e2e_p11_check, e2e_p11_protect
from raess import e2e
from raess.codec import Codec
from raess.protocol import load_dbc

VEC = Path(__file__).resolve().parents[1] / "vectors"
FRAMES = json.loads((VEC / "frames.json").read_text())
E2E = json.loads((VEC / "e2e.json").read_text())
codec = Codec()


def test_every_message_has_vectors() -> None:
    assert {f["message"] for f in FRAMES["frames"]} == {m.name for m in load_dbc().messages}


@pytest.mark.parametrize("vec", FRAMES["frames"], ids=lambda v: v["message"])
def test_frame_vector_round_trips(vec: dict) -> None:
    msg = codec.message(vec["id"])
    data = bytes.fromhex(vec["data"])
    assert msg.encode(vec["raw"], scaling=False, strict=False) == data
    assert {k: v for k, v in codec.decode_raw(vec["id"], data).items() if k in vec["raw"]} == vec["raw"]
    assert e2e_p11_check(bytearray(data), vec["id"], data_id_mode=E2E_P11_DATAID_BOTH)


@pytest.mark.parametrize("vec", E2E["crc"], ids=lambda v: f"{v['data_id']:#x}-{v['data'][:6]}")
def test_crc_vector_matches_autosar_e2e(vec: dict) -> None:
    data = bytearray.fromhex(vec["data"])
    assert e2e.crc8_p11(vec["data_id"], data) == vec["crc"]
    ref = bytearray(data)
    e2e_p11_protect(ref, vec["data_id"], data_id_mode=E2E_P11_DATAID_BOTH, increment_counter=False)
    assert ref[0] == vec["crc"]


def test_check_values_from_protocols_note() -> None:
    assert e2e.crc8_p11(0x123, bytes(8)) == 0xCC
    assert e2e.crc8_p11(0x123, bytes([0, 1, 0, 0, 0, 0, 0, 0])) == 0x91


@pytest.mark.parametrize("seq", E2E["sequences"], ids=lambda s: f"len{len(s['steps'])}")
def test_receiver_sequences(seq: dict) -> None:
    ck = e2e.Checker(seq["data_id"], 8, seq["max_delta"])
    sm = e2e.StateMachine(**E2E["state_machine"])
    for step in seq["steps"]:
        data = bytearray(8)
        data[1] = step["counter"]
        data[0] = e2e.crc8_p11(seq["data_id"], data) ^ (0 if step["crc_ok"] else 0x5A)
        status = ck.check(data)
        assert status.value == step["expect"], step
        assert sm.feed(status).value == step["state"], step


def test_vectors_are_from_this_dbc() -> None:
    import hashlib

    dbc = Path(__file__).resolve().parents[1] / "raess.dbc"
    assert FRAMES["dbc_sha256"] == hashlib.sha256(dbc.read_bytes()).hexdigest(), "run `make vectors`"
