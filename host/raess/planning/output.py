"""The planned path as files (the planner's output step): JSON (everything) and CSV (one row per path point), in CT
millimetres and voxel indices (x, y, z), with the clearance along it, and in robot coordinates when a
CT -> robot transform is given."""

from __future__ import annotations

import csv
import json
from pathlib import Path
from typing import Any

import numpy as np

from raess.planning.planner import Plan
from raess.planning.transform import apply


def plan_record(plan: Plan, T_robot_ct: np.ndarray | None = None) -> dict[str, Any]:
    v, o = plan.volume, plan.options
    vox = plan.path_voxels_xyz
    rec: dict[str, Any] = {
        "ct": {
            "source": v.name,
            "shape_xyz": list(v.shape_xyz),
            "spacing_mm": list(v.spacing),
            "origin_mm": list(v.origin),
        },
        "options": {
            "scope_diameter_mm": o.scope_diameter_mm,
            "threshold_hu": o.threshold_hu,
            "clearance_cost_weight": o.cost_weight,
            "clearance_cost_margin_mm": o.cost_margin_mm,
            "savgol_window": o.window,
            "savgol_order": o.order,
        },
        "start": {"voxel": list(plan.start_xyz), "mm": plan.raw_mm[0].tolist()},
        "target": {"voxel": list(plan.target_xyz), "mm": plan.raw_mm[-1].tolist()},
        "length_mm": plan.length_mm,
        "raw_length_mm": plan.search.length_mm,
        "min_clearance_mm": plan.min_clearance_mm,
        "scope_radius_mm": o.radius_mm,
        "restored_raw_points": plan.restored_points,
        "search": {
            "expanded": plan.search.expanded,
            "seconds": plan.search.seconds,
            "peak_bytes": plan.search.peak_bytes,
        },
        "collision_check": {
            "method": "bounding spheres every D/2 (paper 2, eqs. 15-21)",
            "samples": len(plan.check.samples_mm),
            "collisions": len(plan.check.colliding),
        },
        "timings_s": plan.timings_s,
        "path": {
            "mm": plan.path_mm.tolist(),
            "voxel": vox.tolist(),
            "clearance_mm": plan.clearance_along_mm.tolist(),
        },
        "raw_path": {"mm": plan.raw_mm.tolist(), "voxel": plan.raw_voxels_xyz.tolist()},
    }
    if T_robot_ct is not None:
        rec["robot"] = {
            "T_robot_ct": np.asarray(T_robot_ct).tolist(),
            "path_mm": apply(T_robot_ct, plan.path_mm).tolist(),
        }
    return rec


def write_plan(plan: Plan, out_dir: str | Path, T_robot_ct: np.ndarray | None = None) -> dict[str, Path]:
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    rec = plan_record(plan, T_robot_ct)
    files = {"json": out / "path.json", "csv": out / "path.csv"}
    files["json"].write_text(json.dumps(rec, indent=1) + "\n")
    robot = apply(T_robot_ct, plan.path_mm) if T_robot_ct is not None else None
    with files["csv"].open("w", newline="") as f:
        w = csv.writer(f)
        head = ["index", "x_mm", "y_mm", "z_mm", "i", "j", "k", "clearance_mm"]
        w.writerow(head + (["robot_x_mm", "robot_y_mm", "robot_z_mm"] if robot is not None else []))
        for n, (p, ijk, c) in enumerate(zip(plan.path_mm, plan.path_voxels_xyz, plan.clearance_along_mm, strict=True)):
            row = [n, *(f"{x:.4f}" for x in p), *(int(x) for x in ijk), f"{c:.4f}"]
            if robot is not None:
                row += [f"{x:.4f}" for x in robot[n]]
            w.writerow(row)
    return files
