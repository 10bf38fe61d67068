"""Malformed RTDE and dashboard input never takes the simulator down; protocol refusals as the controller's."""

from __future__ import annotations

import socket
import struct
from collections.abc import Iterator

import pytest
import rtde_receive
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as hs
from raess_sim.ur5.process import UR5SimProcess

from .helpers import RawRTDE, dashboard

HOST = "127.0.0.24"
FUZZ_HOST = "127.0.0.26"  # the dashboard fuzz's own controller (below)


@pytest.fixture(scope="module")
def sim() -> Iterator[UR5SimProcess]:
    with UR5SimProcess(HOST, "3.15") as s:
        yield s


@pytest.fixture(scope="module")
def fuzzed_sim() -> Iterator[UR5SimProcess]:
    """Fuzzed dashboard lines may be valid commands: Hypothesis draws text from the literals of the code under
    test, so "power off" (dashboard.py) does come up (a CI run: the shared simulator then said POWER_OFF to
    the tests that expect RUNNING). Those lines go to a controller of their own."""
    with UR5SimProcess(FUZZ_HOST, "3.15") as s:
        yield s


def _blast(port: int, data: bytes, host: str = HOST) -> None:
    with socket.create_connection((host, port), timeout=1.0) as s:
        s.setsockopt(socket.SOL_SOCKET, socket.SO_LINGER, struct.pack("ii", 1, 0))  # vanish with a RST
        try:
            s.sendall(data)
            s.settimeout(0.02)
            s.recv(4096)
        except OSError:
            pass


def _assert_serves(sim: UR5SimProcess) -> None:
    raw = RawRTDE(HOST)
    try:
        assert raw.request("V", b"\x00\x02") == b"\x01"
        rid, types = raw.setup_outputs(["timestamp", "actual_q"], 125.0)
        assert rid >= 1 and types == ["DOUBLE", "VECTOR6D"]
    finally:
        raw.close()
    assert dashboard(HOST, ["robotmode"]) == ["Connected: Universal Robots Dashboard Server", "Robotmode: RUNNING"]


packet_types = hs.sampled_from([ord(c) for c in "VvOISPUM"] + [0, 255])
packets = hs.one_of(
    hs.binary(max_size=300),  # random bytes
    hs.builds(lambda t, p: struct.pack(">HB", 3 + len(p), t) + p, packet_types, hs.binary(max_size=200)),
    hs.builds(
        lambda sz, t, p: struct.pack(">HB", sz, t) + p, hs.integers(0, 65535), packet_types, hs.binary(max_size=64)
    ),
)


@pytest.mark.timeout(120)
@settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(hs.lists(packets, min_size=1, max_size=4))
def test_fuzzed_rtde_input_never_crashes(sim: UR5SimProcess, data: list[bytes]) -> None:
    _blast(30004, b"".join(data))


@pytest.mark.timeout(120)
@settings(max_examples=100, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(hs.lists(hs.one_of(hs.text(max_size=80), hs.binary(max_size=80).map(lambda b: b.decode("latin-1"))), max_size=5))
def test_fuzzed_dashboard_lines_never_crash(fuzzed_sim: UR5SimProcess, lines: list[str]) -> None:
    _blast(29999, "".join(line.replace("\n", " ") + "\n" for line in lines).encode("utf-8", "replace"), FUZZ_HOST)
    assert dashboard(FUZZ_HOST, ["robotmode"])[1].startswith("Robotmode: ")  # it still answers


@pytest.mark.timeout(30)
def test_still_serves_after_fuzzing(sim: UR5SimProcess) -> None:
    _blast(30004, struct.pack(">HB", 60000, ord("O")) + b"x" * 100)  # huge size, then gone
    _blast(30004, struct.pack(">HB", 1, ord("V")))  # size below the header
    _blast(29999, b"x" * 100000)  # a line that never ends
    _assert_serves(sim)
    r = rtde_receive.RTDEReceiveInterface(HOST)  # and the real client still connects
    try:
        assert len(r.getActualQ()) == 6
    finally:
        r.disconnect()


@pytest.mark.timeout(30)
def test_unknown_output_name_is_not_found(sim: UR5SimProcess) -> None:
    raw = RawRTDE(HOST)
    try:
        raw.request("V", b"\x00\x02")
        rid, types = raw.setup_outputs(["timestamp", "no_such_variable", "ft_raw_wrench"], 125.0)
        assert rid == 0
        assert types == ["DOUBLE", "NOT_FOUND", "NOT_FOUND"]  # ft_raw_wrench is e-Series only
        assert raw.request("S") == b"\x00"
    finally:
        raw.close()


@pytest.mark.timeout(30)
def test_input_registers_in_use_by_another_client(sim: UR5SimProcess) -> None:
    a, b = RawRTDE(HOST), RawRTDE(HOST)
    try:
        for c in (a, b):
            c.request("V", b"\x00\x02")
        assert a.setup_inputs(["input_int_register_5", "input_double_register_5"]) == (1, ["INT32", "DOUBLE"])
        assert a.setup_inputs(["input_int_register_5"]) == (2, ["INT32"])  # same client may reuse
        assert b.setup_inputs(["input_double_register_5", "input_int_register_6"]) == (0, ["IN_USE", "INT32"])
        a.close()
        import time

        time.sleep(0.3)  # released when the owner disconnects
        assert b.setup_inputs(["input_double_register_5"]) == (1, ["DOUBLE"])
    finally:
        a.close()
        b.close()


@pytest.mark.timeout(30)
def test_dashboard_replies(sim: UR5SimProcess) -> None:
    out = dashboard(
        HOST,
        [
            "PolyscopeVersion",
            "is in remote control",
            "robotmode",
            "safetystatus",
            "get serial number",
            "stop",
            "play",
            "power on",
            "brake release",
            "close safety popup",
            "unlock protective stop",
            "hello",
        ],
    )
    assert out[0] == "Connected: Universal Robots Dashboard Server"
    assert out[1].startswith("URSoftware 3.15.")
    assert out[2:] == [
        "true",
        "Robotmode: RUNNING",
        "Safetystatus: NORMAL",
        "2019300000",
        "Failed to execute: stop",
        "Failed to execute: play",
        "Powering on",
        "Brake releasing",
        "closing safety popup",
        "Protective stop releasing",
        "could not understand: 'hello'",
    ]


def test_an_rtde_cable_out_for_a_negative_or_endless_time_is_refused() -> None:
    from raess_sim.ur5.sim import UR5Sim

    sim = UR5Sim("127.0.0.45", "3.15")  # not started: the fault hook checks before it cuts anything
    for bad in (-1.0, float("nan"), 1e6):
        with pytest.raises(ValueError, match="rtde_drop seconds must be in"):
            sim.drop_rtde_clients(bad)
    assert sim.drop_rtde_clients(0.0) == 0
