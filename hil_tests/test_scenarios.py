"""Paper scenarios (quick forms) on the whole simulated OR: the host registers, fits the nostril, follows,
and the report computed from the session holds the Table 4 statistics."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
from raess.scenarios.runner import run_scenario

pytestmark = pytest.mark.timeout(240)


def test_tracking_quick_reports_table4_and_the_robot_really_followed(tmp_path: Path) -> None:
    out = run_scenario(
        "tracking", tmp_path / "report", quick=True, session_root=str(tmp_path / "sessions"), robot_host="127.0.0.60"
    )
    summary = json.loads((out / "summary.json").read_text())
    assert summary["registration"]["fre_mm"] < 1.0
    stats = summary["tracking_error_mm"]
    assert set(stats) == {"x", "y", "z"} and all(set(s) == {"max", "min", "mean", "mse"} for s in stats.values())
    # the robot followed: errors stay near the paper's (1.6 / 2.1 / 0.8 mm means), far below standing still
    assert all(stats[a]["mean"] < 3.0 for a in "xyz"), stats
    session = Path(summary["session"])
    commands = (session / "commands.jsonl").read_text().splitlines()
    assert sum('"servoL"' in c for c in commands) > 500
    assert (out / "tracking_error.png").stat().st_size > 10_000
