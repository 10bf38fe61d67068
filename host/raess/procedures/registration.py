"""Tracker-to-robot registration by hand-eye calibration of the endoscope marker (eqs. 4-11, Fig. 11).

The robot visits planned poses around its current one (rotation-diverse, marker facing the camera); at
each it dwells while the tracker's endoscope-marker pose is averaged. OpenCV's hand-eye solution gives
both the marker in the TCP frame and the camera in the robot base; FRE-like residuals per pose and a TRE
estimate from paired-point registration of the same points are reported.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

import cv2  # noqa: F401 -- loaded with the procedures: loading it mid-procedure holds the GIL ~35-75 ms
import numpy as np

from raess.geometry import rotvec_to_matrix, transform
from raess.procedures.service import ProcedureError, Service
from raess.registration.hand_eye import calibrate_marker_to_tcp, plan_hand_eye_poses
from raess.registration.paired_point import register_points


@dataclass(frozen=True)
class TrackerRegistration:
    robot_from_tracker: np.ndarray  # 4x4, tracker (camera) mm -> robot base mm
    tcp_from_marker: np.ndarray
    residual_mm: list[float]
    fre_mm: float
    tre_mm: float | None

    def save(self, path: Path) -> None:
        path.write_text(json.dumps({
            "robot_from_tracker": self.robot_from_tracker.tolist(), "tcp_from_marker": self.tcp_from_marker.tolist(),
            "residual_mm": self.residual_mm, "fre_mm": self.fre_mm, "tre_mm": self.tre_mm}, indent=1))  # fmt: skip

    @classmethod
    def load(cls, path: Path) -> TrackerRegistration:
        d = json.loads(path.read_text())
        return cls(np.array(d["robot_from_tracker"]), np.array(d["tcp_from_marker"]), d["residual_mm"], d["fre_mm"],
                   d.get("tre_mm"))  # fmt: skip


def register_tracker(svc: Service, n_poses: int = 10, marker: str = "endoscope") -> TrackerRegistration:
    start = svc.state()
    centre = transform(rotvec_to_matrix(start.tcp_pose[3:]), start.tcp_pose[:3] * 1000.0)
    pairs = []
    for k, pose in enumerate(plan_hand_eye_poses(centre, n_poses=n_poses, tilt_deg=15.0, offset_mm=25.0)):
        svc.move_to(pose, f"hand-eye pose {k + 1}/{n_poses}")
        svc.wait(0.3)  # the servo settles before the marker is averaged
        reached = svc.state()
        g = transform(rotvec_to_matrix(reached.tcp_pose[3:]), reached.tcp_pose[:3] * 1000.0)
        pairs.append((g, svc.mean_pose(marker)))
    svc.move_to(centre, "hand-eye: back to the start")
    return _solve(pairs, centre)  # ~100 ms, in this thread: the loop keeps the heartbeat meanwhile


def _solve(pairs: list[tuple[np.ndarray, np.ndarray]], centre: np.ndarray) -> TrackerRegistration:
    try:
        he = calibrate_marker_to_tcp(pairs)
    except ValueError as exc:
        raise ProcedureError(f"hand-eye calibration failed: {exc}") from None
    # the same marker positions as a paired-point registration (eqs. 4-10): FRE and the TRE estimate
    robot_pts = np.array([(g @ he.T_tcp_marker)[:3, 3] for g, _ in pairs])
    tracker_pts = np.array([m[:3, 3] for _, m in pairs])
    pp = register_points(tracker_pts, robot_pts)
    tre = pp.tre_mm(centre[:3, 3])  # expected error at the working point (the scope tip's start)
    return TrackerRegistration(he.T_base_world, he.T_tcp_marker, he.residual_mm.round(4).tolist(), float(pp.fre_mm),
                               float(tre))  # fmt: skip
