"""Paper scenarios (quick forms) on the whole simulated OR: the host registers, fits the nostril, follows,
and the report computed from the session holds the Table 4 statistics."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
from fault_report import Catalogue
from hilkit import run_scenario_prepared

pytestmark = pytest.mark.timeout(480)  # a stopped preparation is run once more (hilkit)


def test_tracking_quick_reports_table4_and_the_robot_really_followed(tmp_path: Path) -> None:
    out = run_scenario_prepared(
        "tracking", tmp_path / "report", quick=True, session_root=str(tmp_path / "sessions"), robot_host="127.0.0.60"
    )
    summary = json.loads((out / "summary.json").read_text())
    assert summary["registration"]["fre_mm"] < 1.0
    stats = summary["tracking_error_mm"]
    assert set(stats) == {"x", "y", "z"} and all(set(s) == {"max", "min", "mean", "mse"} for s in stats.values())
    assert summary["validity"]["valid"], summary["validity"]
    # the robot followed: the quick run's mean error below 1 mm per axis (the aim of a full run is 0.5 mm; the
    # paper's means are 1.6 / 2.1 / 0.8 mm)
    assert all(stats[a]["mean"] < 1.0 for a in "xyz"), stats
    session = Path(summary["session"])
    commands = (session / "commands.jsonl").read_text().splitlines()
    assert sum('"servoL"' in c for c in commands) > 500
    assert (out / "tracking_error.png").stat().st_size > 10_000


def test_fixture_orientation_quick_holds_phi_within_theta_and_the_angular_speed_law(tmp_path: Path) -> None:
    """Paper 1 Fig. 8 on the world's ground truth (the robot's own record against the true nasal axis)."""
    from raess.scenarios.fixture_orientation import PHI_TOLERANCE_DEG, SPEED_TOLERANCE_RAD_S

    out = run_scenario_prepared("fixture-orientation", tmp_path / "report", quick=True,
                       session_root=str(tmp_path / "sessions"), robot_host="127.0.0.82")  # fmt: skip
    s = json.loads((out / "summary.json").read_text())
    assert s["validity"]["valid"], s["validity"]
    theta_k2 = s["theta_deg"] * s["k2"]
    assert s["max_phi_deg"] > s["theta_deg"] * s["k1"], s  # the scope really turned into the buffer layer
    assert s["max_phi_deg"] <= theta_k2 + PHI_TOLERANCE_DEG, s  # ... and no further than the outer layer
    assert s["samples_beyond_k1_outward"] > 50, s
    assert s["max_omega_excess_rad_s"] <= SPEED_TOLERANCE_RAD_S, s  # the speed law holds the rotation back
    # the command itself never above the allowed speed (the record rounds w to 1e-5 rad/s)
    assert s["commanded_max_excess_rad_s"] <= 1e-5, s
    assert (out / "orientation.png").stat().st_size > 10_000


# a servo that lags its reference by ~v * lookahead lets the measured tip pass k_2 by a little (20 mm/s falls to
# V_lim = 1 mm/s at k_2; 1 mm/s x 0.1 s over R(z) ~ 7 mm is ~0.015)
K2_OVERSHOOT = 0.03


def test_a_target_far_outside_the_fixture_is_followed_only_to_its_outer_layer(
    tmp_path: Path, catalogue: Catalogue
) -> None:
    """The fault "the instrument leaving the fixture" as paper 1 Fig. 9 drives it: the target is set 30 mm
    outward, far beyond R(z); on the robot's own record the scope slows across the buffer layer and stops at
    the outer layer (k <= k_2), never beyond."""
    out = run_scenario_prepared("fixture-position", tmp_path / "report", quick=True,
                       session_root=str(tmp_path / "sessions"), robot_host="127.0.0.63")  # fmt: skip
    s = json.loads((out / "summary.json").read_text())
    assert s["validity"]["valid"], s["validity"]
    ok = s["samples"] > 0 and s["max_k"] is not None and s["max_k"] <= s["k2"] + K2_OVERSHOOT
    catalogue.add("target leaving the fixture (30 mm beyond R(z), Fig. 9)", "slowed across the buffer; held at k <= k2",
                  None, None, ok, f"max k {s['max_k']:.3f} (k2 {s['k2']})")  # fmt: skip
    assert s["samples"] > 0, s
    assert s["max_k"] > s["k1"], f"the scope never reached the buffer layer: {s}"
    assert s["max_k"] <= s["k2"] + K2_OVERSHOOT, f"the scope went beyond the outer layer: {s}"
