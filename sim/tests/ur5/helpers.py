"""Shared helpers for the UR5 simulator tests: a raw RTDE client and polling utilities."""

from __future__ import annotations

import socket
import struct
import time
from collections.abc import Callable


def wait_for(cond: Callable[[], bool], timeout: float, period: float = 0.005) -> bool:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if cond():
            return True
        time.sleep(period)
    return cond()


class RawRTDE:
    """A minimal RTDE client written from the RTDE Guide, independent of the simulator's code."""

    def __init__(self, host: str, port: int = 30004, timeout: float = 2.0) -> None:
        self.sock = socket.create_connection((host, port), timeout=timeout)
        self.buf = b""

    def send(self, ptype: str, payload: bytes = b"") -> None:
        self.sock.sendall(struct.pack(">HB", 3 + len(payload), ord(ptype)) + payload)

    def recv(self) -> tuple[str, bytes]:
        while True:
            if len(self.buf) >= 3:
                size, ptype = struct.unpack_from(">HB", self.buf)
                if len(self.buf) >= size:
                    payload, self.buf = self.buf[3:size], self.buf[size:]
                    return chr(ptype), payload
            data = self.sock.recv(65536)
            if not data:
                raise ConnectionError("closed")
            self.buf += data

    def request(self, ptype: str, payload: bytes = b"") -> bytes:
        self.send(ptype, payload)
        while True:
            t, p = self.recv()
            if t == ptype:
                return p

    def setup_outputs(self, names: list[str], freq: float) -> tuple[int, list[str]]:
        p = self.request("O", struct.pack(">d", freq) + ",".join(names).encode())
        return p[0], p[1:].decode().split(",")

    def setup_inputs(self, names: list[str]) -> tuple[int, list[str]]:
        p = self.request("I", ",".join(names).encode())
        return p[0], p[1:].decode().split(",")

    def close(self) -> None:
        self.sock.close()


def dashboard(host: str, lines: list[str], timeout: float = 2.0) -> list[str]:
    """Send dashboard lines, return the banner followed by one reply per line."""
    with socket.create_connection((host, 29999), timeout=timeout) as s:
        f = s.makefile("rwb")
        out = [f.readline().decode().rstrip("\n")]
        for line in lines:
            f.write(line.encode() + b"\n")
            f.flush()
            out.append(f.readline().decode().rstrip("\n"))
        return out
