"""The firmware's SipHash-2-4 MAC and freshness window (firmware/src/secoc.c) against the host's
(raess.secoc, on PyPI siphash24) and the SipHash paper's reference vector (Aumasson & Bernstein 2012,
appendix A: key 00..0f, message 00..0e -> a129ca6149be45e5)."""

from __future__ import annotations

import ctypes as C

import pytest
from fw_core import lib
from hypothesis import given, settings
from hypothesis import strategies as st
from raess import secoc

SECOC_OK, AUTH_FAILED, REPLAYED, AHEAD = 0, 1, 2, 3
WINDOW = 64


class Secoc(C.Structure):
    _fields_ = [("floor", C.c_uint32), ("reserved", C.c_uint32), ("want", C.c_uint32)]


@pytest.fixture(scope="module")
def L() -> C.CDLL:
    L = lib()
    L.secoc_mac.restype = C.c_uint32
    L.secoc_mac.argtypes = [C.c_char_p, C.c_uint16, C.c_char_p, C.c_uint32]
    L.siphash24.argtypes = [C.c_char_p, C.c_char_p, C.c_uint8, C.c_char_p]
    L.secoc_verify.restype = C.c_int
    L.secoc_verify.argtypes = [C.c_void_p, C.c_char_p, C.c_uint16, C.c_char_p, C.c_uint16, C.c_uint32]
    L.secoc_init.argtypes = [C.c_void_p, C.c_uint32]
    return L


def c_siphash(L: C.CDLL, key: bytes, msg: bytes) -> int:
    out = C.create_string_buffer(8)
    L.siphash24(key, msg, len(msg), out)
    return int.from_bytes(out.raw, "little")


def test_the_paper_vector(L: C.CDLL) -> None:
    key, msg = bytes(range(16)), bytes(range(15))
    assert c_siphash(L, key, msg) == secoc.siphash(key, msg) == 0xA129CA6149BE45E5


@settings(max_examples=300, deadline=None)
@given(key=st.binary(min_size=16, max_size=16), msg=st.binary(max_size=40))
def test_siphash_agrees_with_pypi(L: C.CDLL, key: bytes, msg: bytes) -> None:
    assert c_siphash(L, key, msg) == secoc.siphash(key, msg)


@settings(max_examples=300, deadline=None)
@given(
    key=st.binary(min_size=16, max_size=16),
    data_id=st.integers(0, 0x7FF),
    payload=st.binary(min_size=8, max_size=8),
    fresh=st.integers(0, 2**32 - 1),
)
def test_command_mac_agrees_with_the_host(L: C.CDLL, key: bytes, data_id: int, payload: bytes, fresh: int) -> None:
    assert L.secoc_mac(key, data_id, payload, fresh) == secoc.mac(key, data_id, payload, fresh)


@settings(max_examples=200, deadline=None)
@given(floor=st.integers(0, 2**31), step=st.integers(-70000, 70000))
def test_freshness_window(L: C.CDLL, floor: int, step: int) -> None:
    """Accepted exactly when floor < value <= reserved; authentic older values are replays; a changed
    freshness under the same MAC fails."""
    key, payload = bytes(range(16)), bytes(8)
    s = Secoc()
    L.secoc_init(C.byref(s), floor)
    s.reserved = floor + WINDOW  # as after the boot-time write
    value = (floor + step) % 2**32
    mac = secoc.mac(key, 0x80, payload, value)
    r = L.secoc_verify(C.byref(s), key, 0x80, payload, value & 0xFFFF, mac)
    if 0 < step <= WINDOW:
        assert r == SECOC_OK and s.floor == value
    elif step <= 0 and step > -0x8000:
        assert r == REPLAYED and s.floor == floor
    elif WINDOW < step <= 0x8000:
        assert r == AHEAD and s.floor == floor and s.want == value + WINDOW
    else:
        assert r != SECOC_OK and s.floor == floor  # too far either way: never accepted
    assert L.secoc_verify(C.byref(s), key, 0x80, payload, (value + 1) & 0xFFFF, mac) != SECOC_OK
