"""Fixtures for the end-to-end suites: the real native firmware binary and the host's bus layer."""

from __future__ import annotations

import os
import socket
from collections.abc import Iterator
from pathlib import Path

import pytest
from fault_report import Catalogue
from raess.bus import Link, open_bus
from raess.config import load_config
from raess.firmware import FirmwareProcess
from raess.session import Session

CI = os.environ.get("CI") == "true"


def have_vcan(iface: str = "vcan0") -> str | None:
    """None if ``iface`` is usable, else why not."""
    try:
        s = socket.socket(socket.AF_CAN, socket.SOCK_RAW, socket.CAN_RAW)
    except OSError as exc:
        return f"no AF_CAN in this kernel ({exc}); run through tools/vm/with-vcan.sh (make hil-vcan)"
    try:
        s.bind((iface,))
    except OSError as exc:
        return f"{iface} not available ({exc})"
    finally:
        s.close()
    return None


def require_vcan() -> None:
    why = have_vcan()
    if why:
        if CI:
            pytest.fail(f"CI=true: {why}")
        pytest.skip(why)


@pytest.fixture(params=["pty", pytest.param("vcan", marks=pytest.mark.vcan)])
def transport(request: pytest.FixtureRequest) -> str:
    if request.param == "vcan":
        require_vcan()
    return request.param


@pytest.fixture
def fw_link(transport: str, tmp_path: Path) -> Iterator[tuple[FirmwareProcess, Link, Session]]:
    """The firmware on ``transport`` and the host's Link to it, recording to a session in tmp_path."""
    cfg = load_config()
    if transport == "pty":
        fw = FirmwareProcess(tmp_path)
        spec = fw.spec(cfg["bus"]["serial_baud"], cfg["bus"]["can_bitrate"])
    else:
        fw = FirmwareProcess(tmp_path, pty=False, can="vcan0")
        # Python in the VM runs ~40x slower than here: subscribe (in the kernel) to what the suite checks
        spec = "socketcan:vcan0?ids=0x10,0x90,0x100"
    try:
        session = Session(tmp_path / "session")
        link = Link(open_bus(spec), cfg, session=session)
        try:
            yield fw, link, session
        finally:
            link.close()
            session.close()
    finally:
        fw.stop()  # whatever failed above, never leave a firmware process behind


@pytest.fixture(scope="session")
def catalogue(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Catalogue]:
    """Rows of the fault catalogue report, written when the session ends (hil_tests/fault_report.py)."""
    cat = Catalogue()
    yield cat
    out = Path(os.environ.get("RAESS_HIL_REPORT") or tmp_path_factory.getbasetemp() / "fault-catalogue")
    if (written := cat.write(out)) is not None:
        print(f"\nfault catalogue: {written / 'fault_catalogue.md'}")
