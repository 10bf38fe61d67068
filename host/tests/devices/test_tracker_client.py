"""The host's tracker client (real scikit-surgerynditracker in a child process) against the NDI simulator."""

from __future__ import annotations

import itertools
import time
from pathlib import Path

import numpy as np
import pytest
from raess.devices.tracker import TrackerClient, TrackerError
from raess_sim.ndi.device import NDISim
from raess_sim.ndi.transport import PtyTransport

pytestmark = pytest.mark.timeout(90)
NAMES = ["instrument", "endoscope", "reference"]


HIDDEN: set[str] = set()


def truth(name: str, t: float) -> np.ndarray | None:
    if name in HIDDEN:
        return None
    m = np.eye(4)
    m[:3, 3] = {"instrument": (10.0, 20.0, -1000.0), "endoscope": (40.0, 0.0, -1050.0), "reference": (0, -50, -980)}[
        name
    ]
    if name == "instrument":
        m[0, 3] += 5.0 * np.sin(t)
    return m


@pytest.fixture
def sim_pty(tmp_path: Path):
    HIDDEN.clear()
    sim = NDISim(NAMES, truth, seed=4)
    with PtyTransport(sim, tmp_path / "ndi.pty") as transport:
        yield sim, transport


def roms(tmp_path: Path) -> list[str]:
    out = []
    for i, n in enumerate(NAMES):
        p = tmp_path / f"{n}.rom"
        p.write_bytes(bytes((i + k) % 256 for k in range(300)))
        out.append(str(p))
    return out


def test_three_visible_tools_track_over_tx_with_freshness_from_the_frame_counter(sim_pty, tmp_path: Path) -> None:
    _, transport = sim_pty
    cfg = {"tracker type": "polaris", "serial port": transport.slave_name, "romfiles": roms(tmp_path)}
    client = TrackerClient(cfg, NAMES).start()
    try:
        assert client.capture == "TX:0801"
        frames = []
        deadline = time.monotonic() + 1.5
        while time.monotonic() < deadline:
            frames += client.poll()
            time.sleep(0.01)
        assert len(frames) >= 15, len(frames)  # ~20 Hz poses
        assert all(b.frame > a.frame for a, b in itertools.pairwise(frames))
        pose, _ = client.latest("endoscope")
        assert np.linalg.norm(pose[:3, 3] - (40.0, 0.0, -1050.0)) < 1.5
        assert client.is_fresh("instrument", 0.2)
        HIDDEN.add("instrument")  # occluded: the instrument goes stale while the others stay fresh
        deadline = time.monotonic() + 0.6
        while time.monotonic() < deadline:
            client.poll()
            time.sleep(0.01)
        assert not client.is_fresh("instrument", 0.2)
        assert client.is_fresh("reference", 0.2)
    finally:
        client.stop()


def test_a_vanished_tracker_is_an_error_and_stale(sim_pty, tmp_path: Path) -> None:
    _, transport = sim_pty
    cfg = {"tracker type": "polaris", "serial port": transport.slave_name, "romfiles": roms(tmp_path)}
    client = TrackerClient(cfg, NAMES).start()
    try:
        time.sleep(0.3)
        client.poll()
        assert client.is_fresh("reference", 0.2)
        transport.stop()
        deadline = time.monotonic() + 5
        while time.monotonic() < deadline and client.error is None:
            client.poll()
            time.sleep(0.05)
        assert not client.is_fresh("reference", 0.2)
    finally:
        client.stop()


def test_no_tracker_is_a_clear_error(tmp_path: Path) -> None:
    cfg = {"tracker type": "polaris", "serial port": str(tmp_path / "nothing"), "romfiles": roms(tmp_path)}
    with pytest.raises(TrackerError, match="failed to start"):
        TrackerClient(cfg, NAMES).start(timeout=30)


def test_a_pulled_cable_is_lost_at_once_and_reconnected_when_it_is_back(sim_pty, tmp_path: Path) -> None:
    """The cable is out for 1.5 s: the client reports the tracker lost (every pose stale) within its stall
    time, reconnects by itself once the device answers again, and keeps no pose from before the loss."""
    _, transport = sim_pty
    cfg = {"tracker type": "polaris", "serial port": transport.slave_name, "romfiles": roms(tmp_path)}
    client = TrackerClient(cfg, NAMES, stall_s=0.5, reconnect_after_s=0.5).start()
    try:
        time.sleep(0.3)
        client.poll()
        assert client.is_fresh("reference", 0.2)
        transport.disconnect(1.5)
        t0 = time.monotonic()
        while client.error is None and time.monotonic() - t0 < 3.0:
            client.poll()
            time.sleep(0.01)
        lost_after = time.monotonic() - t0
        assert client.error is not None and lost_after < 1.5, f"lost after {lost_after:.2f} s: {client.error}"
        assert not client.is_fresh("reference", 10.0)
        while client.error is not None and time.monotonic() - t0 < 30.0:
            client.poll()
            time.sleep(0.01)
        assert client.error is None and client.reconnects >= 1, f"not reconnected: {client.error}"
        assert all(rx > t0 + 1.5 for _, _, rx in client._latest.values()), "a pose from before the loss was kept"
        deadline = time.monotonic() + 2.0
        while not client.is_fresh("reference", 0.2) and time.monotonic() < deadline:
            client.poll()
            time.sleep(0.01)
        assert client.is_fresh("reference", 0.2)
    finally:
        client.stop()
