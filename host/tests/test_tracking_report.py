"""The tracking report (paper 1 Table 4) charges the robot only for its own error: the ideal tip is placed
around the world's true instrument shaft, not around the host's nostril fit (an estimate, measured up to
5 deg off, which would add up to D_IE x 5 deg = 0.87 mm of target offset at D_IE = 10 mm)."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest
from raess.config import load_config
from raess.scenarios.report import ReportError, tracking_errors
from raess.tracking.target import hold_azimuth_reference, strategy_from_config, target_pose

pytestmark = pytest.mark.timeout(30)
TRUE_AXIS = np.array([0.0, 0.0, -1.0])


def _session(tmp_path: Path, fitted_normal: np.ndarray, truth: bool) -> Path:
    session, world = tmp_path / "session", tmp_path / "session" / "world"
    world.mkdir(parents=True)
    (session / "events.jsonl").write_text(json.dumps({"kind": "nostril", "normal": fitted_normal.tolist()}) + "\n")
    (world / "world_events.jsonl").write_text(json.dumps({"kind": "pedal", "which": "left", "pressed": True, "t": 0.0})
                                              + "\n")  # fmt: skip
    if truth:
        (world / "scene_truth.json").write_text(json.dumps({"nasal_axis": TRUE_AXIS.tolist()}))
    strategy = strategy_from_config(load_config()["tracking"])
    lines = ["t,instr_x,instr_y,instr_z,tip_x,tip_y,tip_z"]
    for k in range(300):  # the robot holding the strategy exactly around the true shaft
        t = 2.5 + k * 0.01
        inst = np.array([-480.0 + 5 * math.sin(t), -110.0 + 3 * math.cos(t), 240.0])
        side = inst + np.array([0.0, -7.0, 7.0])
        tip = target_pose(strategy, inst, TRUE_AXIS, hold_azimuth_reference(inst, TRUE_AXIS, side)).tip_mm
        lines.append(",".join(f"{x:.6f}" for x in (t, *inst, *tip)))
    (world / "world.csv").write_text("\n".join(lines) + "\n")
    return session


def test_the_ideal_tip_is_placed_around_the_true_shaft_not_the_fit(tmp_path: Path) -> None:
    # a fit 5 deg off, tilted in the plane of the scope's offset (where a tilt moves the ideal tip most)
    tilted = np.array([0.0, math.sin(math.radians(5)), -math.cos(math.radians(5))])
    _, errs = tracking_errors(_session(tmp_path, tilted, truth=True))
    assert np.abs(errs).max() < 1e-4  # the robot was exactly where it should be


def test_without_a_simulated_world_the_fit_is_what_there_is(tmp_path: Path) -> None:
    tilted = np.array([0.0, math.sin(math.radians(5)), -math.cos(math.radians(5))])
    _, errs = tracking_errors(_session(tmp_path, tilted, truth=False))
    assert np.linalg.norm(errs, axis=1).min() > 0.8  # D_IE x 5 deg: why the truth is preferred


def test_an_unreadable_world_truth_is_an_error_not_a_fall_back_to_the_fit(tmp_path: Path) -> None:
    session = _session(tmp_path, TRUE_AXIS, truth=True)
    (session / "world" / "scene_truth.json").write_text('{"nasal_axis": [0, 0]')  # torn
    with pytest.raises(ReportError, match=r"scene_truth\.json: no usable nasal_axis"):
        tracking_errors(session)
