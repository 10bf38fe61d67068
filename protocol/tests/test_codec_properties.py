"""Property tests of the catalogue codec and of E2E (hypothesis)."""

from __future__ import annotations

import math

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from raess import e2e
from raess.codec import Codec
from raess.protocol import E2E_COUNTER, E2E_CRC, ProtocolError, load_dbc

codec = Codec()
MESSAGES = sorted(load_dbc().messages, key=lambda m: m.frame_id)


def raw_bounds(sig) -> tuple[int, int]:
    lo_b = -(1 << (sig.length - 1)) if sig.is_signed else 0
    hi_b = (1 << (sig.length - 1)) - 1 if sig.is_signed else (1 << sig.length) - 1
    lo = math.ceil((sig.minimum - sig.offset) / sig.scale - 1e-9)
    hi = math.floor((sig.maximum - sig.offset) / sig.scale + 1e-9)
    return max(lo, lo_b), min(hi, hi_b)


def payload_signals(msg, selector=None):
    return [
        s
        for s in msg.signals
        if s.name not in (E2E_CRC, E2E_COUNTER) and (not s.multiplexer_ids or selector in s.multiplexer_ids)
    ]


@st.composite
def message_values(draw):
    msg = draw(st.sampled_from(MESSAGES))
    mux = next((s for s in msg.signals if s.is_multiplexer), None)
    selector = draw(st.sampled_from(sorted(mux.choices))) if mux else None
    values = {}
    for sig in payload_signals(msg, selector):
        if sig is mux:
            values[sig.name] = selector
            continue
        lo, hi = raw_bounds(sig)
        values[sig.name] = draw(st.integers(lo, hi)) * sig.scale + sig.offset
    return msg, values, draw(st.integers(0, 14))


@settings(max_examples=400, deadline=None)
@given(message_values())
def test_every_message_round_trips(case) -> None:
    msg, values, counter = case
    data = codec.encode(msg.name, values, counter)
    assert len(data) == msg.length
    assert e2e.Checker(msg.frame_id).check(data) is e2e.Status.OK
    _, decoded = codec.decode(msg.frame_id, data, choices=False)
    assert decoded[E2E_COUNTER] == counter
    for name, value in values.items():
        sig = msg.get_signal_by_name(name)
        assert decoded[name] == pytest.approx(value, abs=sig.scale * 1e-6), name


@st.composite
def out_of_range(draw):
    msg = draw(st.sampled_from([m for m in MESSAGES if not any(s.is_multiplexer for s in m.signals)]))
    sigs = payload_signals(msg)
    target = draw(st.sampled_from(sigs))
    values = {s.name: (s.minimum if s.minimum is not None else 0) for s in sigs}
    above = draw(st.booleans())
    step = draw(st.floats(min_value=target.scale, max_value=1e6, allow_nan=False))
    values[target.name] = (target.maximum + step) if above else (target.minimum - step)
    return msg, values, target


@settings(max_examples=300, deadline=None)
@given(out_of_range())
def test_out_of_range_is_rejected_not_clipped(case) -> None:
    msg, values, target = case
    with pytest.raises(ProtocolError) as exc:
        codec.encode(msg.name, values, 0)
    assert msg.name in str(exc.value) and target.name in str(exc.value)


def test_nan_and_unknown_signal_rejected() -> None:
    with pytest.raises(ProtocolError, match="finite"):
        codec.encode("Force", {"Fx": float("nan")}, 0)
    with pytest.raises(ProtocolError, match="no signal"):
        codec.encode("Force", {"Fw": 1.0}, 0)


frames = st.tuples(
    st.sampled_from([m.frame_id for m in MESSAGES]), st.binary(min_size=8, max_size=8), st.integers(0, 14)
)


def protected(frame_id: int, data: bytes, counter: int) -> bytes:
    return bytes(e2e.protect(bytearray(data), frame_id, counter))


@settings(max_examples=300, deadline=None)
@given(frames, st.integers(0, 63))
def test_every_single_bit_error_is_detected(frame, bit) -> None:
    fid, data, counter = frame
    good = bytearray(protected(fid, data, counter))
    good[bit // 8] ^= 1 << (bit % 8)
    assert e2e.Checker(fid).check(good) is e2e.Status.ERROR


@settings(max_examples=500, deadline=None)
@given(frames, st.integers(1, 8), st.integers(0, 63), st.integers(0, 255))
def test_every_burst_error_up_to_8_bits_is_detected(frame, length, start, pattern) -> None:
    """A burst of length L <= 8 (first and last bit of the span flipped, anything in between) within the
    CRC's own input, in the order it is read -- bytes 1..7, each most significant bit first, as CAN also
    sends them -- or within the CRC byte: a CRC-8 detects every such burst.

    Not claimed (and not true): a burst in little-endian bit numbering that crosses a byte boundary (bit 7
    of a byte and bit 0 of the next are 15 bits apart in the CRC's input), or one across the CRC byte and
    byte 1 (the CRC byte ends the codeword, it does not precede byte 1). Hypothesis found both."""
    fid, data, counter = frame
    mask = 1 | (1 << (length - 1))
    if length > 2:
        mask |= (pattern << 1) & ((1 << (length - 1)) - 1)
    # inside the CRC byte, or inside bytes 1..7 read MSB first
    first = min(start, 8 - length) if start < 8 else 8 + min(start - 8, 56 - length)
    bad = bytearray(protected(fid, data, counter))
    for k in range(length):
        if mask >> k & 1:
            pos = first + k  # wire order: byte pos // 8, bit 7 - pos % 8
            bad[pos // 8] ^= 0x80 >> (pos % 8)
    assert e2e.Checker(fid).check(bytes(bad)) is e2e.Status.ERROR


@given(st.integers(0, 14), st.integers(0, 14), st.integers(1, 14))
def test_counter_wrap_repeat_and_skip(first, second, max_delta) -> None:
    ck = e2e.Checker(0x40, max_delta=max_delta)
    assert ck.check(protected(0x40, bytes(8), first)) is e2e.Status.OK
    delta = (second - first) % 15
    expected = e2e.Status.REPEATED if delta == 0 else e2e.Status.OK if delta <= max_delta else e2e.Status.WRONGSEQUENCE
    assert ck.check(protected(0x40, bytes(8), second)) is expected


def test_counter_15_and_wrong_length_are_errors() -> None:
    data = bytearray(8)
    data[1] = 15
    data[0] = e2e.crc8_p11(0x40, data)
    assert e2e.Checker(0x40).check(data) is e2e.Status.ERROR
    assert e2e.Checker(0x40).check(protected(0x40, bytes(8), 0)[:7]) is e2e.Status.ERROR


def test_state_machine_needs_valid_run_and_falls_on_errors() -> None:
    sm = e2e.StateMachine(window_size=8, min_ok_init=2, min_ok_invalid=4, max_error_valid=1)
    assert sm.feed(e2e.Status.ERROR) is e2e.ReceiverState.NODATA
    assert sm.feed(e2e.Status.OK) is e2e.ReceiverState.INIT
    assert sm.feed(e2e.Status.OK) is e2e.ReceiverState.VALID
    assert sm.feed(e2e.Status.ERROR) is e2e.ReceiverState.VALID
    assert sm.feed(e2e.Status.WRONGSEQUENCE) is e2e.ReceiverState.INVALID
    for _ in range(3):
        assert sm.feed(e2e.Status.OK) is e2e.ReceiverState.INVALID
    # four OKs in the window, but two errors still in it: stays INVALID until they age out
    for _ in range(3):
        sm.feed(e2e.Status.OK)
    assert sm.feed(e2e.Status.OK) is e2e.ReceiverState.VALID
