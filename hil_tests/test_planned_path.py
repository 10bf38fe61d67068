"""Planned-path execution end to end (paper 2's C->D stage): `raess plan` on the synthetic nasal CT,
the world's phantom built from the same CT, the CT registered by fiducials, the path loaded over the
operator socket and executed under the dead-man pedal. Checked on the world's own record (the UR5's
ur5_truth.csv), not on what the host believes."""

from __future__ import annotations

import csv
import json
from pathlib import Path

import numpy as np
import pytest
from hilkit import run_scenario_prepared
from raess.planning.collision import TissueMap, sample_polyline
from raess.planning.grid import build_grid
from raess.planning.loaders import load_ct

pytestmark = pytest.mark.timeout(600)  # a stopped preparation is run once more (hilkit)
TOLERANCE_MM = 1.0  # executed tip vs the plan where the world put the CT (registration + servo lag)


def test_the_robot_follows_the_plan_within_tolerance_and_never_below_the_scope_radius(tmp_path: Path) -> None:
    out = run_scenario_prepared(
        "planned-path", tmp_path / "report", quick=True, session_root=str(tmp_path / "s"), robot_host="127.0.0.90"
    )
    summary = json.loads((out / "summary.json").read_text())
    session = Path(summary["session"])
    replies = {r["case"]: r for r in summary["load_path_replies"]}
    assert not replies["missing file"]["ok"] and "cannot read the path file" in replies["missing file"]["reply"]
    assert replies["plan"]["ok"], replies["plan"]

    # the world's record, independently of the report's code
    ep = json.loads((session / "world" / "endpoints.json").read_text())
    T = np.asarray(ep["phantom"]["world_from_ct"])
    plan = json.loads((session / "plan" / "path.json").read_text())
    plan_ct = np.asarray(plan["path"]["mm"])
    dense_ct, _ = sample_polyline(plan_ct, 0.05)
    dense_w = dense_ct @ T[:3, :3].T + T[:3, 3]
    with open(session / "world" / "robot" / "ur5_truth.csv") as f:
        tip = np.array([[float(r[k]) * 1000 for k in "xyz"] for r in csv.DictReader(f)])
    d_start = np.linalg.norm(tip - dense_w[0], axis=1)
    first = int(np.argmax(d_start < 0.5))  # the robot reaches C ...
    last = int(np.argmin(np.linalg.norm(tip - dense_w[-1], axis=1)))  # ... and D
    assert d_start[first] < 0.5 and np.linalg.norm(tip[last] - dense_w[-1]) < 0.5, "C or D never reached"
    run = tip[first : last + 1]
    dev = np.array([np.linalg.norm(dense_w - p, axis=1).min() for p in run[::5]])
    assert dev.max() < TOLERANCE_MM, f"max deviation {dev.max():.3f} mm"
    vol = load_ct(Path(plan["ct"]["source"]))
    radius = plan["scope_radius_mm"]
    airway = build_grid(vol, tuple(plan["start"]["voxel"][::-1]), plan["options"]["threshold_hu"]).airway
    run_ct = (run - T[:3, 3]) @ T[:3, :3]
    assert TissueMap(vol, ~airway).distance(run_ct, radius + 1.0).min() >= radius, "below the scope radius"

    # the report agrees, and the dead-man held the robot while released
    assert summary["deviation_mm"]["max"] < TOLERANCE_MM and summary["clearance"]["met"]
    assert summary["reached_target"] and summary["dead_man"]["releases"] == 1
    assert max(summary["dead_man"]["moved_while_released_mm"]) < 0.1
    assert summary["speed_mm_s"]["max_measured"] <= 1.2 * summary["speed_mm_s"]["configured"]  # over 0.2 s
    assert summary["registration"]["ct_error_vs_world_on_path_mm"]["max_mm"] < 1.0
    assert summary["max_contact_force_n"] < 0.5
    for png in ("path_projections.png", "deviation_along_path.png"):
        assert (out / png).stat().st_size > 10_000
