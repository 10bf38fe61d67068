"""Fixtures for the NDI simulator tests: servers (in-process threads or the CLI in a subprocess) and the
real scikit-surgerynditracker client, run in a subprocess (ndicapi holds the GIL; its TCP socket has
no read timeout, so a subprocess with a timeout is the only way a hung client fails instead of hanging).
Every server and process started here is stopped at test end.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from raess_sim.ndi import NDISim, PtyTransport, TcpTransport

HERE = Path(__file__).resolve().parent
PYTHON = sys.executable
_next_ip = [20]


def loopback() -> str:
    """A fresh 127.0.0.x for each server, so parallel tests never share an address."""
    _next_ip[0] += 1
    return f"127.0.0.{_next_ip[0] % 200 + 20}"


@pytest.fixture
def roms(tmp_path: Path) -> list[str]:
    """Three ROM files with arbitrary bytes (the simulator maps tools by PHRQ order)."""
    paths = []
    for i, name in enumerate(("instrument", "endoscope", "reference")):
        path = tmp_path / f"{name}.rom"
        path.write_bytes(bytes((i * 37 + k) % 256 for k in range(752)))
        paths.append(str(path))
    return paths


ClientRunner = Callable[..., dict[str, Any]]


@pytest.fixture
def run_client(tmp_path: Path) -> ClientRunner:
    """``run_client(config, frames=10, period=0.05, timeout=30)`` -> the ndi_client.py result dict."""
    counter = [0]

    def run(config: dict[str, Any], frames: int = 10, period: float = 0.05, timeout: float = 30) -> dict[str, Any]:
        counter[0] += 1
        out = tmp_path / f"client{counter[0]}.json"
        proc = subprocess.run(
            [
                PYTHON,
                str(HERE / "ndi_client.py"),
                json.dumps(config),
                str(out),
                f"--frames={frames}",
                f"--period={period}",
            ],
            capture_output=True,
            timeout=timeout,
            check=False,
        )
        if not out.exists():
            raise AssertionError(f"client wrote no result (rc {proc.returncode}): {proc.stderr.decode()[-2000:]}")
        result: dict[str, Any] = json.loads(out.read_text())
        return result

    return run


@pytest.fixture
def pty_server(tmp_path: Path) -> Iterator[Callable[..., tuple[NDISim, PtyTransport]]]:
    """``pty_server(**NDISim kwargs)`` -> (sim, transport) served in-process on a pty at tmp_path/ndi.pty."""
    started: list[PtyTransport] = []

    def start(**kw: Any) -> tuple[NDISim, PtyTransport]:
        sim = NDISim(**kw)
        link = tmp_path / f"ndi{len(started)}.pty"
        transport = PtyTransport(sim, link).start()
        started.append(transport)
        return sim, transport

    yield start
    for transport in started:
        transport.stop()


@pytest.fixture
def tcp_server() -> Iterator[Callable[..., tuple[NDISim, TcpTransport]]]:
    """``tcp_server(**NDISim kwargs)`` -> (sim, transport) on a fresh 127.0.0.x, OS-chosen port."""
    started: list[TcpTransport] = []

    def start(**kw: Any) -> tuple[NDISim, TcpTransport]:
        kw.setdefault("model", "vega")
        sim = NDISim(**kw)
        transport = TcpTransport(sim, loopback(), 0).start()
        started.append(transport)
        return sim, transport

    yield start
    for transport in started:
        transport.stop()


@pytest.fixture
def cli_server() -> Iterator[Callable[..., tuple[subprocess.Popen[bytes], str]]]:
    """``cli_server(*args)`` runs ``python -m raess_sim.ndi *args`` -> (process, its ready line)."""
    procs: list[subprocess.Popen[bytes]] = []

    def start(*args: str) -> tuple[subprocess.Popen[bytes], str]:
        proc = subprocess.Popen(
            [PYTHON, "-m", "raess_sim.ndi", *args, "--exit-on-stdin-eof"],
            stdin=subprocess.PIPE,
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            env={**os.environ, "PYTHONUNBUFFERED": "1"},
        )
        procs.append(proc)
        assert proc.stdout is not None
        line = proc.stdout.readline().decode().strip()
        if not line.startswith("ndi "):
            proc.kill()
            raise AssertionError(f"simulator did not start: {line!r} {proc.communicate()[1].decode()[-2000:]}")
        return proc, line

    yield start
    for proc in procs:
        if proc.poll() is None:
            proc.terminate()
            try:
                proc.wait(5)
            except subprocess.TimeoutExpired:
                proc.kill()
                proc.wait(5)
        for stream in (proc.stdin, proc.stdout, proc.stderr):
            if stream is not None:
                stream.close()


def rotation_angle_deg(a: np.ndarray, b: np.ndarray) -> float:
    """Angle of the rotation taking a to b (3x3 or 4x4), degrees."""
    r = np.asarray(a)[:3, :3].T @ np.asarray(b)[:3, :3]
    return float(np.degrees(np.arccos(np.clip((np.trace(r) - 1) / 2, -1.0, 1.0))))


def pose_errors(sim: NDISim, result: dict[str, Any], tools: list[str]) -> tuple[list[float], list[float]]:
    """Position (mm) and rotation (deg) errors of every valid pose in a client result against the truth
    at the frame's measurement time."""
    pos_err, rot_err = [], []
    for frame in result["frames"]:
        for i, name in enumerate(tools):
            m = np.array(frame["tracking"][i])
            if np.isnan(m).any():
                continue
            truth = sim.pose_source(name, sim.time_of_frame(int(frame["frame"][i])))
            assert truth is not None
            pos_err.append(float(np.linalg.norm(m[:3, 3] - truth[:3, 3])))
            rot_err.append(rotation_angle_deg(m, truth))
    return pos_err, rot_err
