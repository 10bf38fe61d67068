"""The serial link carries the catalogue's budget at the configured baud rate (protocol/README.md)."""

from __future__ import annotations

import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tools"))

import catalogue
from raess.config import load_config


def test_budget_fits_with_margin_at_configured_baud() -> None:
    b = catalogue.link_budget(load_config()["bus"]["serial_baud"])
    assert b["fw_to_host_fps"] <= 0.5 * b["capacity_fps"], b
    assert b["host_to_fw_fps"] <= 0.5 * b["capacity_fps"], b


def test_115200_would_not_leave_the_margin() -> None:
    # why the UNO link runs at 500000 baud (docs/architecture.md, timing budget)
    b = catalogue.link_budget(115200)
    assert b["fw_to_host_fps"] > 0.5 * b["capacity_fps"]
