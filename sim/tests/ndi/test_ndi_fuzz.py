"""Garbage, malformed commands and vanishing clients never crash the simulator: afterwards the real
client still connects and tracks (brief: "bad input -> ERRORxx or disconnect, never a crash")."""

from __future__ import annotations

import os
import random
import select
import socket
import struct
import time

import pytest
from raess_sim.ndi.crc import crc16
from raess_sim.ndi.protocol import encode_command
from test_ndi_client_pty import assert_tracks, polaris
from test_ndi_client_tcp import vega

from conftest import loopback


def malformed(rng: random.Random) -> bytes:
    """One hostile chunk: random bytes, an overlong line, a bad CRC, wrong modes, bad handles."""
    kind = rng.randrange(8)
    if kind == 0:
        return rng.randbytes(rng.randrange(1, 300))
    if kind == 1:
        return b"A" * rng.randrange(1025, 5000) + b"\r"
    if kind == 2:
        good = bytearray(encode_command(rng.choice(["INIT", "PHRQ", "BX", "TSTART", "PVWR"]), "0801"))
        good[-2] = ord("0") if good[-2] != ord("0") else ord("1")
        return bytes(good)
    if kind == 3:
        return encode_command(rng.choice(["PINIT", "PENA", "PHF", "PVWR"]), f"{rng.randrange(256):02X}D")
    if kind == 4:
        return encode_command(rng.choice(["BX", "TX", "TSTOP", "TSTART"]), rng.choice(["", "0801", "zz", "1"]))
    if kind == 5:
        return bytes(rng.choice(b"\r\n\x00\xff:") for _ in range(rng.randrange(1, 50)))
    if kind == 6:
        return encode_command("PHRQ", "*********1****") + encode_command("PVWR", "01" + "0000" + "G" * 128)
    return rng.randbytes(rng.randrange(1, 40)).replace(b"\r", b"") + b"\r"


def check_replies(data: bytes) -> int:
    """Count the well-formed text replies in a reply stream (CRC checked); no binary replies expected."""
    lines = [line for line in data.split(b"\r") if line]
    for line in lines:
        assert len(line) >= 5 and crc16(line[:-4]) == int(line[-4:], 16), line
    return len(lines)


@pytest.mark.timeout(90)
def test_pty_survives_garbage(pty_server, run_client, roms) -> None:
    sim, link = pty_server()
    rng = random.Random(1234)
    fd = os.open(link.link, os.O_RDWR | os.O_NOCTTY | os.O_NONBLOCK)
    received = bytearray()
    try:
        for _ in range(300):
            os.write(fd, malformed(rng))
            while select.select([fd], [], [], 0.002)[0]:
                received += os.read(fd, 65536)
        os.write(fd, b"PHRQ:*****")  # a half command left behind by a vanished host
        time.sleep(0.3)
        while select.select([fd], [], [], 0.05)[0]:
            received += os.read(fd, 65536)
    finally:
        os.close(fd)
    assert received.count(b"ERROR") > 100
    assert link._threads[0].is_alive()
    assert_tracks(sim, run_client(polaris(link.link, roms[:2]), frames=5), 2)


@pytest.mark.timeout(60)
def test_pty_host_vanishing_while_tracking(pty_server, run_client, roms) -> None:
    sim, link = pty_server()
    fd = os.open(link.link, os.O_RDWR | os.O_NOCTTY)
    for cmd in (encode_command("INIT"), encode_command("PHRQ", "*********1****"), encode_command("PINIT", "01"),
                encode_command("PENA", "01D"), encode_command("TSTART"), encode_command("BX", "0801")):  # fmt: skip
        os.write(fd, cmd)
        time.sleep(0.02)
    os.close(fd)  # gone, leaving the device tracking with a BX reply unread
    assert_tracks(sim, run_client(polaris(link.link, roms[:2]), frames=5), 2)


def _abort(sock: socket.socket) -> None:
    """Close with RST, like a crashed client."""
    sock.setsockopt(socket.SOL_SOCKET, socket.SO_LINGER, struct.pack("ii", 1, 0))
    sock.close()


@pytest.mark.timeout(90)
def test_tcp_survives_garbage_and_vanishing_clients(tcp_server, run_client, roms) -> None:
    sim, server = tcp_server()
    rng = random.Random(99)
    for round_ in range(20):
        sock = socket.create_connection(server.address, timeout=5)
        received = bytearray()
        for _ in range(rng.randrange(1, 30)):
            sock.sendall(malformed(rng))
            while select.select([sock], [], [], 0.002)[0]:
                chunk = sock.recv(65536)
                if not chunk:
                    break
                received += chunk
        if round_ % 2:
            _abort(sock)  # mid-stream, replies unread
        else:
            sock.sendall(b"TSTA")  # half a command
            sock.close()
    sock = socket.create_connection(server.address, timeout=5)
    sock.sendall(b"\x00\xff" * 10 + b"\rINIT:E3A5\r")
    time.sleep(0.2)
    assert check_replies(sock.recv(4096)) == 2
    sock.close()
    assert_tracks(sim, run_client(vega(server.address, roms), frames=5), 3)


@pytest.mark.timeout(90)
def test_cli_tcp_survives_garbage(cli_server, run_client, roms) -> None:
    from raess_sim.ndi import NDISim

    proc, line = cli_server("--tcp", f"{loopback()}:0", "--model", "vega")
    host, port = line.removeprefix("ndi tcp: ").rsplit(":", 1)
    rng = random.Random(5)
    for _ in range(10):
        sock = socket.create_connection((host, int(port)), timeout=5)
        for _ in range(20):
            sock.sendall(malformed(rng))
        _abort(sock)
    assert proc.poll() is None
    assert_tracks(NDISim(model="vega"), run_client(vega((host, int(port)), roms), frames=5), 3)
    assert proc.poll() is None
